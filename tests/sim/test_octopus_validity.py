"""Checks that can fail: the divergence bounds each fire on their own cause, the
fold diagnostics see a shear fold the directors do not, the grip's moment at
the ventral surface, the drag against the formula for an oblique element.

Each test names, in its docstring, the broken variant of the code it was
checked to catch (the code was broken once by hand and the test failed).
"""

import numpy as np
import pytest

from sim.control import DIM
from sim.octopus import _loop as L
from sim.octopus import initial_state, run_cycles
from sim.octopus.medium import arm_drag_lanes
from sim.octopus.model import build_model
from sim.octopus.presets import FAST
from sim.octopus.simulate import DIAG_NAMES, fold_violation
from sim.octopus.suckers import SL_ROWS, sucker_grip_lanes
from sim.rod.layout import N_WS, P_JINV, P_MASS, W_DIL, W_KAPPA, W_LEN, W_RAD, W_TAN

ZERO = -np.ones((1, DIM))


# --- divergence bounds -------------------------------------------------------


#: five steps of ``fast``: the bounds are checked at the end, before a
#: deformed state has had time to spring back or to speed up
SHORT = FAST.with_(name="fast_short", cycle_time_s=1.0e-3)


def test_the_stretch_bound_fires_on_a_stretched_element():
    """An element pulled to 3.5x its rest length (beyond the dilatation bound 3,
    every node at rest, nothing else wrong) is diverged by the strain bound
    in its arm, and a zero control next to it is not. Broken variant caught:
    the dilatation loop of ``_loop._check`` removed (the run then completes)."""
    state = initial_state(2, SHORT)
    x = state.x[1, 5]
    seg = x[:, 8] - x[:, 7]
    x[:, 8:] += 2.5 * seg[:, None]  # element 7 becomes 3.5 x as long
    r = run_cycles(state, np.repeat(ZERO, 2, axis=0), SHORT)
    assert r.status == ("ok", "diverged")
    assert "stretch beyond the strain bound" in r.reasons[1] and "arm 6" in r.reasons[1]


def _rotation(axis, angle):
    a = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * k @ k


def test_the_bend_bound_fires_on_a_kinked_arm():
    """The distal part of an arm (nodes and directors together, so no shear)
    turned up by 90 degrees about the material d2 at node 4: a kink of 90 deg
    over one Voronoi length, |kappa| r about 1.2 there, beyond the bound 1.
    It diverges by the curvature bound in that arm. Broken variant caught:
    ``_check``'s curvature loop removed (the run then completes)."""
    state = initial_state(2, SHORT)
    x, Q = state.x[1, 2], state.Q[1, 2]
    R = _rotation(Q[1, :, 4], -np.pi / 2)  # d3 -> -d1: up, away from the floor
    pivot = x[:, 4].copy()
    x[:, 5:] = pivot[:, None] + R @ (x[:, 5:] - pivot[:, None])
    for k in range(4, Q.shape[2]):
        Q[:, :, k] = Q[:, :, k] @ R.T
    r = run_cycles(state, np.repeat(ZERO, 2, axis=0), SHORT)
    assert r.status == ("ok", "diverged")
    assert "a bend tighter than the cross-section" in r.reasons[1] and "arm 3" in r.reasons[1]


# --- fold diagnostics --------------------------------------------------------


def _zigzag_arm(n=10, amp=0.3, shear=True):
    """Lanes of one arm (na = 1) along x with nodes displaced +-amp·l in z
    alternately; directors either along the segments (a bend: kappa sees it)
    or all straight along x (a shear fold: kappa is 0)."""
    lk = 0.01
    xs = np.zeros((3, n + 1))
    xs[0] = np.arange(n + 1) * lk
    xs[2, 1::2] = amp * lk
    q = np.zeros((3, 3, n + 1))
    ws = np.zeros((N_WS, n + 1))
    ws[W_RAD, :n] = 0.005
    ws[W_DIL, :n] = 1.0
    for k in range(n):
        t = xs[:, k + 1] - xs[:, k]
        t /= np.linalg.norm(t)
        d3 = np.array([1.0, 0.0, 0.0]) if shear else t
        d2 = np.array([0.0, 1.0, 0.0])
        q[0, :, k] = np.cross(d2, d3)
        q[1, :, k] = d2
        q[2, :, k] = d3
    return xs, q, ws


def test_fold_diagnostics_see_a_shear_fold_the_directors_miss():
    """A zig-zag of nodes with straight directors: the centre-line curvature
    (turning angle over Voronoi length, times radius) and the shear angle
    are large, the director curvature kappa (here 0) is not. Expected values
    from the geometry: turning angle 2 atan(2 amp) at every inner node, shear
    angle atan(amp). Broken variant caught: the centre-line curvature taken
    from the directors' kappa (it then reads 0)."""
    amp = 0.3
    xs, q, ws = _zigzag_arm(amp=amp)
    diag = np.zeros(L.N_DIAG)
    L._diagnose(xs, np.zeros_like(xs), q, ws, 1, diag)
    lk = 0.01
    seg = lk * np.hypot(1.0, amp)
    turn = 2.0 * np.arctan(amp)
    np.testing.assert_allclose(diag[L.D_CENTRE_CURV], turn / seg * 0.005, rtol=1e-12)
    np.testing.assert_allclose(diag[L.D_SHEAR], np.arctan(amp), rtol=1e-12)
    assert diag[L.D_DIRECTOR_CURV] == 0.0  # ws carries no kappa: the directors are straight
    # directors along the segments: no shear
    xs, q, ws = _zigzag_arm(amp=amp, shear=False)
    diag = np.zeros(L.N_DIAG)
    L._diagnose(xs, np.zeros_like(xs), q, ws, 1, diag)
    assert diag[L.D_SHEAR] < 1e-7
    np.testing.assert_allclose(diag[L.D_CENTRE_CURV], turn / seg * 0.005, rtol=1e-12)


def test_fold_diagnostics_speed_and_stretch():
    """Node speed, stretch and squeeze are the maxima of |v|, e and 1/e.
    Broken variant caught: the squeeze recorded as e instead of 1/e (it
    then reads 1.7 instead of 2)."""
    xs, q, ws = _zigzag_arm(amp=0.0)
    v = np.zeros_like(xs)
    v[:, 4] = [0.3, 0.4, 0.0]
    ws[W_DIL, 2] = 1.7
    ws[W_DIL, 6] = 0.5
    diag = np.zeros(L.N_DIAG)
    L._diagnose(xs, v, q, ws, 1, diag)
    np.testing.assert_allclose(diag[[L.D_NODE_SPEED, L.D_STRETCH, L.D_SQUEEZE]], [0.5, 1.7, 2.0])
    assert diag[L.D_CENTRE_CURV] == 0.0 and diag[L.D_SHEAR] == 0.0


def test_the_fold_check_is_off_by_default_and_reads_only():
    """With ``fold_check`` the same run is reported diverged once a bound is
    below what it reached; without, it is not; the displacement of the run
    with the check off is the same bits either way. Broken variant caught:
    ``fold_check`` ignored by ``run_cycles``."""
    from sim.octopus import evaluate_batch
    from sim.octopus.gaits import reference_gait

    u = reference_gait()[None]
    plain = evaluate_batch(u, "fast")
    assert plain.status == ("ok",) and set(plain.diagnostics) == set(DIAG_NAMES)
    assert not FAST.fold_check
    strict = FAST.with_(name="fast_strict", fold_check=True,
                        fold_shear_deg=0.5 * float(plain.diagnostics["shear_deg"][0]))
    r = evaluate_batch(u, strict)
    assert r.status == ("diverged",) and "a shear angle beyond the fold bound" in r.reasons[0]
    loose = FAST.with_(name="fast_loose", fold_check=True, fold_shear_deg=90.0,
                       fold_centre_curvature=10.0, fold_node_speed_m_s=10.0, fold_stretch=3.0)
    ok = evaluate_batch(u, loose)
    assert ok.status == ("ok",) and ok.dx_m[0] == plain.dx_m[0]
    assert fold_violation(plain.diagnostics, loose) == [""]


# --- the grip's moment at the ventral surface ---------------------------------


def test_the_grip_turns_the_element_by_its_ventral_moment():
    """An arm along x with d1 down (the suckers on the floor), d2 = +y,
    d3 = +x; nodes sliding along +x and +y, grips unequal. After one implicit
    grip step the force on each node is m (v - v*) / dt; each element takes
    the share of each node's force that its own coefficient contributed
    (half of it, over the node's total), and turns by the moment (r d1) x F
    of that share at its ventral surface, in the material frame:
    dw = dt J^-1 (Q (r d1 x F)) e. Computed here with numpy cross products.
    Broken variant caught: the moment's sign flipped (``t1 = r f3``)."""
    n = 4
    dt = 2e-4
    m = 5e-3
    prm = np.zeros((40, n + 1))
    prm[P_MASS] = m
    jinv = np.array([2.0e5, 3.0e5, 1.0e5])
    prm[P_JINV:P_JINV + 3, :n] = jinv[:, None]
    ws = np.zeros((N_WS, n + 1))
    r = np.array([0.010, 0.008, 0.006, 0.004])
    e = np.array([1.0, 1.1, 0.9, 1.2])
    ws[W_RAD, :n] = r
    ws[W_DIL, :n] = e
    d1, d2, d3 = np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0])
    Q = np.zeros((3, 3, n))
    for k in range(n):
        Q[0, :, k], Q[1, :, k], Q[2, :, k] = d1, d2, d3
    grip = np.array([40.0, 0.0, 20.0, 30.0])
    v0 = np.zeros((3, n + 1))
    v0[0] = [0.02, 0.03, -0.01, 0.04, 0.05]
    v0[1] = [0.01, -0.02, 0.03, 0.0, 0.02]
    v0[2] = 0.01
    v = v0.copy()
    w = np.zeros((3, n))
    # one arm: the loop's kernel on a chunk of one lane (PyElastica's layout)
    sucker_grip_lanes(v, w, Q.reshape(9, n), prm, ws, grip, dt, np.zeros((SL_ROWS, n + 1)),
                      np.uint64(1), np.uint64(n))
    node_b = np.zeros(n + 1)
    node_b[:n] += 0.5 * grip
    node_b[1:] += 0.5 * grip
    # the implicit law on the horizontal velocity, z untouched
    np.testing.assert_allclose(v[:2], v0[:2] / (1.0 + dt * node_b / m), rtol=1e-13)
    np.testing.assert_array_equal(v[2], v0[2])
    f_node = m * (v - v0) / dt
    for k in range(n):
        if grip[k] == 0.0:
            np.testing.assert_array_equal(w[:, k], 0.0)
            continue
        share = 0.5 * grip[k] * (f_node[:, k] / node_b[k] + f_node[:, k + 1] / node_b[k + 1])
        moment_lab = np.cross(r[k] * d1, share)
        moment_mat = Q[:, :, k] @ moment_lab
        np.testing.assert_allclose(w[:, k], dt * jinv * moment_mat * e[k], rtol=1e-12, atol=1e-300)
    assert np.abs(w).max() > 0.0


# --- drag --------------------------------------------------------------------


def test_drag_on_an_oblique_element_is_the_morison_formula():
    """Two elements of different radius and length, tilted out of every axis,
    nodes moving with different velocities: the force on each node is half of
    its elements' -1/2 rho_w (2 r l) [C_n |v_n| v_n + C_t |v_t| v_t], v the
    element's mean velocity split on its own tangent. The coefficients enter
    through ``build_model`` (rho_w C / 2 from the preset), and the wetted
    variant multiplies the tangential term by pi. Broken variant caught:
    |v| in place of |v_n| in the normal term."""
    p = FAST
    rho, cn, ct = p.water_density_kg_m3, p.drag_normal, p.drag_tangential
    cst = build_model(p).cst
    assert cst[L.K_DRAG_N] == pytest.approx(0.5 * rho * cn, rel=1e-15)
    wet = build_model(p.with_(name="fast_wetted", drag_tangential_wetted=True)).cst
    assert wet[L.K_DRAG_T] == pytest.approx(np.pi * cst[L.K_DRAG_T], rel=1e-15)
    assert wet[L.K_DRAG_N] == cst[L.K_DRAG_N]
    rng = np.random.default_rng(4)
    n = 2
    ws = np.zeros((N_WS, n + 1))
    radius = np.array([0.007, 0.003])
    length = np.array([0.012, 0.008])
    ws[W_RAD, :n] = radius
    ws[W_LEN, :n] = length
    tangents = rng.normal(size=(3, n))
    tangents /= np.linalg.norm(tangents, axis=0)
    ws[W_TAN:W_TAN + 3, :n] = tangents
    v = rng.normal(scale=0.2, size=(3, n + 1))
    f = np.zeros((3, n + 1))
    # one arm: the loop's kernel on a chunk of one lane (PyElastica's layout)
    arm_drag_lanes(v, ws, cst[L.K_DRAG_N], cst[L.K_DRAG_T], f, np.zeros((3, n + 1)),
                   np.uint64(1), np.uint64(n))
    expected = np.zeros((3, n + 1))
    for k in range(n):
        vm = 0.5 * (v[:, k] + v[:, k + 1])
        t = tangents[:, k]
        vt = (vm @ t) * t
        vn = vm - vt
        area = 2.0 * radius[k] * length[k]
        fk = -0.5 * rho * area * (cn * np.linalg.norm(vn) * vn + ct * np.linalg.norm(vt) * vt)
        expected[:, k] += 0.5 * fk
        expected[:, k + 1] += 0.5 * fk
    np.testing.assert_allclose(f, expected, rtol=1e-12)


def test_kappa_rows_are_what_the_diagnostics_read():
    """The director curvature the diagnostics read is |kappa| r at a Voronoi
    point, the bound ``divergence_curvature`` uses (W_KAPPA rows, mean radius
    of the two elements). Broken variant caught: the radius of one element
    instead of the mean."""
    xs, q, ws = _zigzag_arm(amp=0.0)
    ws[W_KAPPA:W_KAPPA + 3, 3] = [30.0, 40.0, 0.0]
    ws[W_RAD, 4] = 0.003
    diag = np.zeros(L.N_DIAG)
    L._diagnose(xs, np.zeros_like(xs), q, ws, 1, diag)
    np.testing.assert_allclose(diag[L.D_DIRECTOR_CURV], 50.0 * 0.5 * (0.005 + 0.003))


def test_the_ventral_grip_variant_is_dissipative_and_damps_the_point():
    """The variant that damps the ventral surface point's velocity: one
    gripping element with d1 down, rolling (w2, w3 != 0) and sliding. After
    the step (i) the kinetic energy ½ Σ m v² + ½ Σ w·J w / e has fallen,
    (ii) the ventral point's horizontal velocity is u_new = u / (1 + dt b
    G) along the mobility, i.e. the force -b u_new is what changed the
    momenta: m Δv and J Δw / e equal dt (F/2 per node, (r d1) x F),
    (iii) vertical velocities are untouched. Broken variant caught: the
    rotational mobility left out of G (the point then overshoots and the
    force no longer matches -b u_new)."""
    from sim.octopus.suckers import sucker_grip_ventral

    n = 1
    dt = 2e-4
    prm = np.zeros((40, n + 1))
    prm[P_MASS] = [4e-3, 6e-3]
    jinv = np.array([2.0e5, 3.0e5, 1.0e5])
    prm[P_JINV:P_JINV + 3, 0] = jinv
    ws = np.zeros((N_WS, n + 1))
    r, e = 0.008, 1.1
    ws[W_RAD, 0], ws[W_DIL, 0] = r, e
    c, s = np.cos(0.4), np.sin(0.4)
    d1 = np.array([0.0, 0.0, -1.0])
    d3 = np.array([c, s, 0.0])
    d2 = np.cross(d3, d1)
    Q = np.zeros((3, 3, n))
    Q[0, :, 0], Q[1, :, 0], Q[2, :, 0] = d1, d2, d3
    v0 = np.array([[0.03, 0.01], [-0.02, 0.015], [0.005, 0.002]])
    w0 = np.array([[0.5], [2.0], [-3.0]])
    b = 60.0
    v, w = v0.copy(), w0.copy()
    sucker_grip_ventral(v, w, Q, prm, ws, np.array([b]), dt)
    m = prm[P_MASS]

    def ke(v_, w_):
        return 0.5 * np.sum(m * np.sum(v_ * v_, axis=0)) + 0.5 * np.sum(w_[:, 0] ** 2 / jinv / e)

    assert ke(v, w) < ke(v0, w0)
    np.testing.assert_array_equal(v[2], v0[2])

    def point(v_, w_):
        om = Q[:, :, 0].T @ w_[:, 0]  # lab angular velocity
        return 0.5 * (v_[:, 0] + v_[:, 1]) + np.cross(om, r * d1)

    f = -b * point(v, w)[:2]
    f3 = np.array([f[0], f[1], 0.0])
    np.testing.assert_allclose(m * (v - v0)[:2], dt * 0.5 * np.stack([f, f], axis=1), rtol=1e-10)
    moment = Q[:, :, 0] @ np.cross(r * d1, f3)
    np.testing.assert_allclose((w - w0)[:, 0] / (jinv * e), dt * moment, rtol=1e-10, atol=1e-18)
