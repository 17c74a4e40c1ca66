"""Constraints as arrays: channel selection, presets, bounds, exact imposition."""

import numpy as np
import pytest

from api import schemas
from api.controls import build_constraint, select_channels, structured
from api.errors import InvalidRequest
from sim.control import DIM, channel_index, constraint_preset


def _u(b=3, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (b, DIM))


def test_select_by_index_name_pattern():
    m = select_channels([0, "arm2.TM.width", "arm8.S?.amp"])
    want = {
        0,
        channel_index(2, "TM", "width"),
        channel_index(8, "Sp", "amp"),
        channel_index(8, "Sm", "amp"),
    }
    assert set(np.flatnonzero(m)) == want
    assert select_channels(["arm*.OM+.phase"]).sum() == 8
    with pytest.raises(InvalidRequest):
        select_channels(["arm1.XX.amp"])


@pytest.mark.parametrize("name", ["muscles_x0.75", "suction_x0.25", "arms_1357_off"])
def test_presets_are_the_simulators(name):
    u = _u()
    c = build_constraint(u, name, [])
    mask, values = constraint_preset(name, u)
    np.testing.assert_array_equal(c.mask, mask)
    np.testing.assert_array_equal(c.impose(u)[:, mask], values[:, mask])
    assert np.all(c.violation(c.impose(u)) == 0.0) and np.all(c.violation(u) > 0)


def test_later_constraints_override_and_bounds():
    u = _u()
    cons = [
        schemas.ChannelConstraint(channels=["arm1.*.amp"], value=0.0),
        schemas.ChannelConstraint(channels=["arm1.LM1.amp"], upper=-0.5),
        schemas.ChannelConstraint(channels=["arm3.Sp.amp"], scale=0.5),
    ]
    c = build_constraint(u, None, cons)
    i = channel_index(1, "LM1", "amp")
    assert not c.mask[i] and c.upper[0, i] == -0.5 and c.bounded[i]
    assert c.mask[channel_index(1, "TM", "amp")]
    j = channel_index(3, "Sp", "amp")
    np.testing.assert_allclose(c.values[:, j], 0.5 * (u[:, j] + 1) - 1)
    v = c.impose(u)
    assert np.all(v[:, i] <= -0.5) and np.all(c.violation(v) == 0.0)
    assert c.channels.sum() == 10


def test_structured_view():
    u = np.arange(DIM) / DIM
    s = structured(u)
    assert s["arm3"]["OM-"]["phase"] == u[channel_index(3, "OM-", "phase")]
    assert len(s) == 8 and all(len(a) == 9 for a in s.values())
