"""Editing: constraints hold exactly; edits beat the merely clipped control."""

import numpy as np
import pytest
from support.duo_toys import TOY_D as D
from support.duo_toys import TOY_H as H
from support.duo_toys import toy_f


@pytest.fixture(scope="module")
def trained(toy_model):
    return toy_model


@pytest.mark.timeout(120)
def test_edit_satisfies_equality_exactly_and_beats_clipping(trained):
    opt, u0, rng = trained
    mask = np.zeros(D, bool)
    mask[:H] = True
    vals = np.zeros((64, D))
    vals[:, :H] = rng.uniform(-1, 1, (64, H))
    clipped = np.where(mask, vals, u0)
    edited = opt.edit(u0, mask, values=vals, noise_level=32, resample_steps=4, jump=4, seed=0)
    assert np.array_equal(edited[:, mask], vals[:, mask])  # exact, not approximate
    assert np.abs(edited).max() <= 1
    f_c, f_e = toy_f(clipped), toy_f(edited)
    # clipped loses ~0.66 on average; editing must recover at least 3/4 of that
    assert f_e.mean() > f_c.mean() + 0.75 * (toy_f(u0).mean() - f_c.mean())
    assert (f_e > f_c).mean() > 0.85


def test_edit_bounds_and_per_row_mask(trained):
    opt, u0, _ = trained
    b = 16
    mask = np.zeros((b, D), bool)
    mask[::2, 0] = True
    mask[1::2, 5] = True
    upper = np.full((b, D), -0.5)
    out = opt.edit(u0[:b], mask, upper=upper, noise_level=16, seed=1)
    assert np.all(out[mask] <= -0.5)
    lower = np.full(D, 0.25)
    out2 = opt.edit(u0[:b], mask, lower=lower, upper=np.full(D, 0.5), seed=1)
    assert np.all((out2[mask] >= 0.25) & (out2[mask] <= 0.5))


def test_edit_is_reproducible_with_a_seed(trained):
    opt, u0, _ = trained
    mask = np.zeros(D, bool)
    mask[2] = True
    a = opt.edit(u0[:5], mask, values=np.zeros(D), seed=3)
    b = opt.edit(u0[:5], mask, values=np.zeros(D), seed=3)
    assert np.array_equal(a, b)


def test_jump_auto_resamples_at_small_noise_levels(trained):
    """With j = 4 > k0 no segment is revisited, so at k0 = 2 the default
    edit is plain SDEdit whatever r is; jump=None picks j = k0 // 2 and does
    resample (and keeps the constraint exact)."""
    opt, u0, _ = trained
    mask = np.zeros(D, bool)
    mask[:H] = True
    vals = np.zeros((16, D))
    kw = dict(values=vals, noise_level=2, seed=4)
    plain = opt.edit(u0[:16], mask, resample_steps=1, jump=4, **kw)
    j4 = opt.edit(u0[:16], mask, resample_steps=4, jump=4, **kw)
    auto = opt.edit(u0[:16], mask, resample_steps=4, jump=None, **kw)
    assert np.array_equal(plain, j4)  # r had no effect
    assert not np.array_equal(auto, j4)
    assert np.array_equal(auto[:, mask], vals[:, mask])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({}, "values or lower/upper"),
        ({"values": np.zeros(D), "upper": np.zeros(D)}, "not both"),
        ({"values": np.full(D, 2.0)}, "must lie in"),
        ({"lower": np.full(D, 0.5), "upper": np.full(D, 0.0)}, "lower bound above"),
        ({"values": np.zeros(D), "noise_level": 0}, "noise_level"),
        ({"values": np.zeros(3)}, "shape"),
    ],
)
def test_edit_rejects_bad_requests(trained, kwargs, match):
    opt, u0, _ = trained
    mask = np.zeros(D, bool)
    mask[0] = True
    with pytest.raises(ValueError, match=match):
        opt.edit(u0[:2], mask, **kwargs)


def test_edit_rejects_non_boolean_mask(trained):
    opt, u0, _ = trained
    with pytest.raises(ValueError, match="boolean"):
        opt.edit(u0[:2], np.zeros(D), values=np.zeros(D))
