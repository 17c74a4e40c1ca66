"""J_rad, J_ang, J_rot and f(u) on hand-computed numbers (paper eqs.)."""

import numpy as np
import pytest

from sim.objective import BOUNDARY_RAD, crawl_objective, f_value, j_ang, j_rad, j_rot


def test_j_functions():
    assert j_rad(0.03, 0.04, 0.0) == pytest.approx(0.03)
    assert j_rad(0.03, 0.04, np.pi / 2) == pytest.approx(0.04)
    assert j_ang(1.0, 1.0, 0.0) == pytest.approx(np.pi / 4)
    # wrapped: bearing 179 deg vs direction -179 deg is 2 deg apart
    assert j_ang(
        np.cos(np.deg2rad(179)), np.sin(np.deg2rad(179)), np.deg2rad(-179)
    ) == pytest.approx(np.deg2rad(2))
    assert j_rot(-0.2) == pytest.approx(0.2)


def test_crawl_objective_and_f():
    dx, dy, dphi = 0.05, 0.01, -0.1
    expected = 0.05 - 0.25 * (np.arctan2(0.01, 0.05) + 0.1)
    assert crawl_objective(dx, dy, dphi) == pytest.approx(expected)
    # boundary run that crawls exactly toward +22.5 deg by 4 cm, no rotation
    bx, by = 0.04 * np.cos(BOUNDARY_RAD), 0.04 * np.sin(BOUNDARY_RAD)
    assert f_value(dx, dy, dphi, bx, by, 0.0) == pytest.approx(expected + 0.04)
    assert f_value(dx, dy, dphi, bx, by, 0.0, lam=0.0) == pytest.approx(0.09)
