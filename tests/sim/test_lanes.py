"""The batch-innermost engine (sim._lane_system) against the rod-major one: the same
bits on batches that fill chunks partly, with every feature the lanes take, and
with diverging candidates; plus its layout helpers and set-up errors."""

from __future__ import annotations

import numpy as np
import pytest

from sim._lane_system import from_lanes, lanes_for, to_lanes
from sim.rod_system import DampingSpec, JointSpec, PlaneSpec, RodSystem, SphereSpec
from sim.rods import make_tapered_rod

N = 12
FRICTION = PlaneSpec(k=1.0, nu=1e-3, slip_tol_m_s=1e-4, kinetic_mu=(1.0, 1.5, 2.0),
                     static_mu=(2.0, 3.0, 4.0))


def _rods(m):
    out = []
    for j in range(m):
        phi = 2 * np.pi * j / m
        d = (float(np.cos(phi)), float(np.sin(phi)), 0.0)
        out.append(make_tapered_rod(N, 0.2, 0.012, 0.0012, 1050.0, 1e4,
                                    start_m=(0.03 * d[0], 0.03 * d[1], 0.0108), direction=d))
    return out


def _pair(rods, batch, seed, lanes=4, **kw):
    """The same system and random start for both engines."""
    rng = np.random.default_rng(seed)
    systems = {e: RodSystem(rods, 1e-4, engine=e, lanes=lanes, **kw) for e in ("rods", "lanes")}
    state = systems["rods"].initial_state(batch)
    state.rods.v[:] = rng.normal(size=state.rods.v.shape) * 0.03
    state.rods.w[:] = rng.normal(size=state.rods.w.shape) * 1.0
    return systems, {e: state.copy() for e in systems}


def _assert_same(states):
    a, b = states["rods"].rods, states["lanes"].rods
    for f in ("x", "v", "Q", "w"):
        np.testing.assert_array_equal(getattr(b, f), getattr(a, f), err_msg=f)


def test_lanes_equal_rods_bitwise_with_friction_and_padding():
    # 3 candidates x 2 rods = 6 rods in chunks of 4 lanes: the second chunk is
    # half padding
    systems, states = _pair(_rods(2), 3, seed=1, plane=FRICTION,
                            damping=DampingSpec(uniform_per_s=0.5))
    results = {e: systems[e].run(states[e], 600, threads=2) for e in systems}
    assert systems["lanes"].engine_for(3) == "lanes"
    _assert_same(states)
    for e in results:
        assert not results[e].diverged.any()
        np.testing.assert_array_equal(results[e].steps, [600, 600, 600])
    # the rods really slid on the floor (the friction path ran)
    assert states["lanes"].rods.x[:, :, 2].min() < 0.012


def test_lanes_equal_rods_with_clamp_loads_and_physical_damping():
    rods = _rods(3)
    rng = np.random.default_rng(5)
    force = rng.normal(size=(2, 3, 3, N + 1)) * 1e-3
    torque = rng.normal(size=(2, 3, 3, N)) * 1e-6
    systems, states = _pair(rods, 2, seed=2, lanes=3, clamp_base=(True, False, True),
                            damping=DampingSpec(translational=0.01, rotational=1e-5),
                            plane=PlaneSpec(k=1.0, nu=1e-3, friction=False))
    for e in systems:
        systems[e].run(states[e], 400, force=force, torque=torque, threads=1)
    _assert_same(states)
    np.testing.assert_array_equal(states["lanes"].rods.x[:, 0, :, 0],
                                  np.tile(rods[0].position[:, 0], (2, 1)))


def test_diverging_candidate_stops_alone_in_both_engines():
    systems, states = _pair(_rods(2), 5, seed=3, plane=FRICTION, check_every=5, bound_m=1.0)
    for e in states:
        states[e].rods.v[2, 1] = 1e3  # candidate 2 flies off
    results = {e: systems[e].run(states[e], 300, threads=2) for e in systems}
    for e, res in results.items():
        np.testing.assert_array_equal(res.diverged, [False, False, True, False, False], err_msg=e)
        assert res.steps[2] < 300 and res.steps[2] % 5 == 0
    np.testing.assert_array_equal(results["lanes"].steps, results["rods"].steps)
    np.testing.assert_array_equal(results["lanes"].status, results["rods"].status)
    # the healthy candidates, and the diverged one's state when it was stopped
    _assert_same(states)


def test_engine_choice_and_errors():
    rods = _rods(2)
    auto = RodSystem(rods, 1e-4)
    assert auto.engine_for(1) == "rods" and auto.engine_for(2) == "lanes"
    sphere = SphereSpec(center_m=(0.0, 0.0, 0.1), radius_m=0.02, density_kg_m3=1000.0)
    joined = RodSystem(rods, 1e-4, sphere=sphere, joints=(JointSpec(rod=0, k=1.0, nu=0.0, kt=0.0),))
    assert joined.engine_for(64) == "rods"
    with pytest.raises(ValueError, match="independent rods"):
        RodSystem(rods, 1e-4, sphere=sphere, engine="lanes")
    with pytest.raises(ValueError, match="engine must be"):
        RodSystem(rods, 1e-4, engine="gpu")
    with pytest.raises(ValueError, match="lanes must be"):
        RodSystem(rods, 1e-4, lanes=0)


def test_lane_layout_round_trip():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(7, 3, 5))
    lanes = lanes_for(2, 3)
    assert lanes == 4
    # chunks hold whole candidates, and no more lanes than the batch needs
    assert lanes_for(8, 8) == 8 and lanes_for(3, 8) == 9 and lanes_for(8, 16, candidates=1) == 8
    packed = to_lanes(a, lanes, 6)
    assert packed.shape == (2, 3, 6 * lanes)
    # column k * lanes + l of chunk c is column k of rod c * lanes + l
    assert packed[1, 2, 3 * lanes + 1] == a[5, 2, 3]
    np.testing.assert_array_equal(from_lanes(packed, 7, lanes, 5), a)


def test_reciprocal_division_is_correctly_rounded():
    """_div (reciprocal + two Markstein corrections) gives the bits of x / y: on
    random operands over 80 binades and on mantissa patterns near powers of two."""
    from numba import njit

    from sim._lane_kernels import _div

    @njit
    def divide_all(x, y, out):
        for j in range(x.shape[0]):
            out[j] = _div(x[j], y[j], 1.0 / y[j])

    rng = np.random.default_rng(7)
    n = 2_000_000
    x = rng.normal(size=n) * np.exp(rng.uniform(-28, 28, n))
    y = rng.normal(size=n) * np.exp(rng.uniform(-28, 28, n))
    yy = np.ldexp(1.0 + rng.integers(0, 2**20, n) * 2.0**-52, rng.integers(-30, 30, n))
    xx = np.ldexp(2.0 - rng.integers(0, 2**20, n) * 2.0**-52, rng.integers(-30, 30, n))
    for a, b in ((x, y), (xx, yy), (xx, -yy)):
        out = np.empty(n)
        divide_all(a, b, out)
        np.testing.assert_array_equal(out, a / b)
    # a plain product with the reciprocal would not do: it differs often
    assert np.count_nonzero(x * (1.0 / y) != x / y) > n // 10
