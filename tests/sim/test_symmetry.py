"""Algebra of P^gamma, A_delta and u_phi (paper, "Radial symmetry reduction").

The simulator-level symmetry tests live in test_octopus_symmetry.py.
"""

import numpy as np
import pytest

from sim.control import ARM_DIM, DIM
from sim.symmetry import DPHI_RAD, blend, direction_control, permute, split_direction


@pytest.fixture
def u():
    return np.random.default_rng(2).uniform(-1, 1, (3, DIM))


def test_permute_moves_arm_blocks(u):
    pu = permute(u, 1)
    # P [u1..u8] = [u8, u1, ..., u7]
    np.testing.assert_array_equal(pu[:, :ARM_DIM], u[:, 7 * ARM_DIM :])
    np.testing.assert_array_equal(pu[:, ARM_DIM : 2 * ARM_DIM], u[:, :ARM_DIM])


def test_permute_group_laws(u):
    np.testing.assert_array_equal(permute(u, 8), u)
    np.testing.assert_array_equal(permute(permute(u, 3), 2), permute(u, 5))
    np.testing.assert_array_equal(permute(u, -1), permute(u, 7))
    np.testing.assert_array_equal(permute(u[0], 3), permute(u, 3)[0])


def test_blend_endpoints_and_box(u):
    np.testing.assert_array_equal(blend(u, 0.0), u)
    np.testing.assert_allclose(blend(u, DPHI_RAD), permute(u, 1))
    np.testing.assert_allclose(blend(u, -DPHI_RAD), permute(u, -1))
    b = blend(u, 0.3 * DPHI_RAD)
    np.testing.assert_allclose(b, 0.7 * u + 0.3 * permute(u, 1))
    assert b.min() >= -1 and b.max() <= 1
    with pytest.raises(ValueError):
        blend(u, 1.1 * DPHI_RAD)


def test_boundary_equivalence(u):
    # P A_{-dphi/2} = A_{+dphi/2}: the two sector boundaries are one evaluation.
    np.testing.assert_allclose(permute(blend(u, -DPHI_RAD / 2), 1), blend(u, DPHI_RAD / 2))


@pytest.mark.parametrize("phi_deg", [0, 10, -10, 22.4, 45, 100, 180, 359, -90, 720 + 30])
def test_split_direction(phi_deg):
    gamma, delta = split_direction(np.deg2rad(phi_deg))
    assert 0 <= gamma < 8 and -DPHI_RAD / 2 <= delta < DPHI_RAD / 2
    assert np.cos(gamma * DPHI_RAD + delta) == pytest.approx(np.cos(np.deg2rad(phi_deg)))
    assert np.sin(gamma * DPHI_RAD + delta) == pytest.approx(np.sin(np.deg2rad(phi_deg)))


def test_direction_control_at_symmetry_directions(u):
    for g in range(8):
        np.testing.assert_allclose(direction_control(u, g * DPHI_RAD), permute(u, g))
    np.testing.assert_allclose(
        direction_control(u, 30 * np.pi / 180), blend(permute(u, 1), -15 * np.pi / 180)
    )
