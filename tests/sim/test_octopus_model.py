"""The CyberOctopus set-up: presets, modifiers, rest pose, muscle and sucker geometry."""

import numpy as np
import pytest

from sim.octopus import PRESETS, PlantModifiers, get_preset
from sim.octopus.model import ARM_ANGLES_RAD, build_model
from sim.octopus.muscles import G_INV_LAM0, G_OX, G_OY, hill_force_length, muscle_geometry
from sim.octopus.suckers import sucker_lengths


def test_presets_named_and_valid():
    assert set(PRESETS) == {"paper", "medium40", "medium", "fast"}
    assert get_preset("fast").n_elements < get_preset("paper").n_elements
    assert get_preset("paper").dt_s < get_preset("fast").dt_s
    with pytest.raises(ValueError):
        get_preset("slow")
    with pytest.raises(ValueError):
        get_preset("fast").with_(dt_s=0.01)
    with pytest.raises(ValueError):
        get_preset("fast").with_(n_elements=2)


def test_modifiers_validate():
    m = PlantModifiers(disabled_arms=(7, 1, 3, 5))
    assert m.disabled_arms == (1, 3, 5, 7)
    np.testing.assert_array_equal(m.arm_gain(), [0, 1, 0, 1, 0, 1, 0, 1])
    for bad in (
        dict(muscle_scale=-1),
        dict(suction_scale=np.nan),
        dict(disabled_arms=(0,)),
        dict(disabled_arms=(2, 2)),
        dict(friction=(0.1, 0.2)),
        dict(friction=(0.1, -1, 0.1)),
    ):
        with pytest.raises(ValueError):
            PlantModifiers(**bad)


def test_hill_law_matches_coomm_polynomial():
    for lam in (0.7, 0.9, 1.0, 1.3, 1.7):
        expected = max(0.0, 3.06 * lam**3 - 13.64 * lam**2 + 18.01 * lam - 6.44)
        assert hill_force_length(lam) == pytest.approx(expected, rel=1e-12)
    assert hill_force_length(1.0) == pytest.approx(0.99)
    assert hill_force_length(0.3) == 0.0 and hill_force_length(2.1) == 0.0


def test_rest_pose_arms_radial_on_the_floor():
    p = get_preset("fast")
    model = build_model(p)
    assert np.allclose(ARM_ANGLES_RAD, np.deg2rad(22.5 + 45 * np.arange(8)))
    for m, rod in enumerate(model.rods):
        tip = rod.position[:, -1] - rod.position[:, 0]
        assert np.arctan2(tip[1], tip[0]) == pytest.approx(
            np.arctan2(np.sin(ARM_ANGLES_RAD[m]), np.cos(ARM_ANGLES_RAD[m]))
        )
        mid_z = 0.5 * (rod.position[2, 1:] + rod.position[2, :-1])
        np.testing.assert_allclose(mid_z, rod.radius, atol=1e-12)  # every element touches z = 0
        assert rod.directors[0, 2, 0] < -0.99  # d1 ventral
        # d2 points counter-clockwise
        assert (
            np.cross(
                [np.cos(ARM_ANGLES_RAD[m]), np.sin(ARM_ANGLES_RAD[m]), 0], rod.directors[1, :, 0]
            )[2]
            > 0.99
        )
        # base on the mantle's surface
        assert np.linalg.norm(rod.position[:, 0] - model.body_rest) == pytest.approx(
            p.body_radius_m
        )


def test_muscle_geometry_coomm_ratios():
    p = get_preset("paper")
    r = np.linspace(p.arm_base_radius_m, p.arm_tip_radius_m, p.n_elements)
    geom, elem, tm_fmax = muscle_geometry(p, r)
    # COOMM: 4 LM fibres, then 4 OM+ and 4 OM- fibres at 0/90/180/270 deg
    assert list(elem) == [0, 1, 2, 3, 5, 5, 5, 5, 6, 6, 6, 6]
    lm_off = np.hypot(geom[:4, G_OX], geom[:4, G_OY])
    np.testing.assert_allclose(lm_off, 7.5 / 12)
    om_off = np.hypot(geom[4:, G_OX], geom[4:, G_OY])
    np.testing.assert_allclose(om_off, 11.25 / 12)
    # LM2 on the d2 side, LM3 dorsal
    assert geom[1, G_OY, 0] == pytest.approx(7.5 / 12) and geom[2, G_OX, 0] == pytest.approx(
        -7.5 / 12
    )
    # OM+ winds 6 turns one way, OM- the other
    ang_p = np.unwrap(np.arctan2(geom[4, G_OY], geom[4, G_OX]))
    ang_m = np.unwrap(np.arctan2(geom[8, G_OY], geom[8, G_OX]))
    start = np.arctan2(geom[4:8, G_OY, 0], geom[4:8, G_OX, 0]) - np.arctan2(
        geom[4, G_OY, 0], geom[4, G_OX, 0]
    )
    np.testing.assert_allclose(np.mod(start, 2 * np.pi), [0, np.pi / 2, np.pi, 3 * np.pi / 2],
                               atol=1e-12)
    turns = (ang_p[-1] - ang_p[0]) / (2 * np.pi) * p.n_elements / (p.n_elements - 1)
    assert turns == pytest.approx(6.0, rel=1e-6)
    assert (ang_m[-1] - ang_m[0]) == pytest.approx(-(ang_p[-1] - ang_p[0]))
    assert np.all(geom[:, G_INV_LAM0] <= 1.0)  # helices are longer than the arm
    # TM strength at the base: 25 kPa (ours, calibrated) over COOMM's annulus
    area = np.pi * r[0] ** 2 * ((4.5 / 12) ** 2 - (2 / 12) ** 2)
    assert tm_fmax[0] == pytest.approx(25e3 * area)
    # full strength over the proximal 60 %, falling linearly to 0 at the tip
    s = (np.arange(p.n_elements) + 0.5) / p.n_elements
    ratio = tm_fmax / (25e3 * np.pi * r**2 * ((4.5 / 12) ** 2 - (2 / 12) ** 2))
    np.testing.assert_allclose(ratio, np.clip((1 - s) / 0.4, 0, 1), rtol=1e-12)


def test_sucker_ranges():
    p = get_preset("fast")
    lens = sucker_lengths(p)
    assert lens.shape == (2, p.n_elements)
    L = p.arm_length_m
    assert lens[0].sum() == pytest.approx(0.3 * L) and lens[1].sum() == pytest.approx(0.3 * L)
    assert lens[0, 0] == 0.0 and lens[1, -1] == 0.0
