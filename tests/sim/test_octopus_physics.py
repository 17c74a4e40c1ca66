"""The well-posed crawl: windowed cycles measured at rest, a medium,
dt-independent suckers, COOMM's muscle loads, divergence bounds.

Each test states its bound; the measured values are in docs/simulator.md.
"""

import numpy as np
import pytest

from sim.control import DIM, channel_index
from sim.objective import CrawlObjective
from sim.octopus import PlantModifiers, evaluate_batch, initial_state, run_cycles
from sim.octopus.gaits import reference_gait
from sim.octopus.model import build_model
from sim.octopus.muscles import (
    G_INV_LAM0,
    G_OX,
    G_OY,
    ML_ROWS,
    muscle_loads_lanes,
)
from sim.octopus.presets import get_preset
from sim.octopus.suckers import SL_ROWS, sucker_grip_lanes
from sim.rod import kernels as RK
from sim.rod.construction import pack_params
from sim.rod.layout import N_WS, P_REST_LEN, P_REST_VOR, W_DIL, W_KAPPA, W_RAD, W_SIGMA, W_VDIL
from sim.symmetry import direction_control

L0 = 0.2
#: stated bounds (what the crawl must show)
LEAN_MAX_MOVE_L0 = 0.02
REST_SPEED_M_S = 1e-3
COAST_TIME_S = 1.0
THIRD_CYCLE_MIN_L0 = 0.15
THIRD_CYCLE_MAX_JANG_DEG = 5.0
THIRD_CYCLE_MAX_DPHI_RAD = 0.05


def tonic(arms, elements, phase):
    """Full amplitude, widest pulse at ``phase`` (unit) on the given arms/elements."""
    u = -np.ones(DIM)
    for a in arms:
        for e in elements:
            u[channel_index(a, e, "amp")] = 1.0
            u[channel_index(a, e, "width")] = 1.0
            u[channel_index(a, e, "phase")] = 2.0 * phase - 1.0
    return u


def test_tonic_lean_is_not_locomotion():
    """Front arms' four LMs and both sucker groups on (a held lean): with the
    displacement read after the rest phase, it moves the mantle < 0.02 L0 at
    every phase (it moved 0.8-1.3 cm when read at t = T with the pulses on)."""
    phases = (0.0, 0.25, 0.5, 0.75, 1.0)
    u = np.stack(
        [tonic((1, 8, 2, 7), ("LM1", "LM2", "LM3", "LM4", "Sp", "Sm"), ph) for ph in phases]
    )
    r = evaluate_batch(u, "fast")
    assert all(s == "ok" for s in r.status)
    move = np.hypot(r.dx_m, r.dy_m)
    print("lean |dp| [L0] per phase:", np.round(move / L0, 4))
    assert np.all(move < LEAN_MAX_MOVE_L0 * L0)
    # the evaluation ends at rest
    assert np.all(r.rest_speed_m_s < REST_SPEED_M_S)
    # an asymmetric lean (the front arms bent CCW by LM2 while gripping, a
    # turning posture): measured 0.0044-0.0052 L0 at fast; the mirror-symmetric
    # families (all arms LM1, TM or OM+ with the suckers) move 0 by symmetry
    # and are not worth a run
    u2 = np.stack([tonic((1, 8, 2, 7), ("LM2", "Sp", "Sm"), ph) for ph in (0.25, 0.5, 0.75)])
    r2 = evaluate_batch(u2, "fast")
    assert all(s == "ok" for s in r2.status)
    assert np.all(np.hypot(r2.dx_m, r2.dy_m) < LEAN_MAX_MOVE_L0 * L0)
    assert np.all(r2.rest_speed_m_s < REST_SPEED_M_S)


def rms_speed(model, state, b=0):
    """The robot's kinetic-energy speed sqrt(2 KE / M) [m/s] (arms' nodes and mantle)."""
    from sim.rod.layout import P_MASS, S_MASS

    m_node = model.prm[P_MASS]
    ke = 0.5 * np.sum(m_node * np.sum(state.v[b] ** 2, axis=1))
    m_body = model.sprm[S_MASS]
    ke += 0.5 * m_body * np.sum(state.sv[b] ** 2)
    return np.sqrt(2.0 * ke / (8 * m_node.sum() + m_body))


def test_a_launched_robot_comes_to_rest():
    """0.3 m/s forward on every node and the mantle, no activation: the mantle
    and the robot as a whole (its kinetic-energy speed) are at rest (< 1 mm/s)
    within 1 s; the coast is printed (and in docs/simulator.md)."""
    from sim.octopus.simulate import _advance

    p = get_preset("fast")
    model = build_model(p)
    state = initial_state(1, "fast")
    state.v[:, :, 0, :] += 0.3
    state.sv[:, 0] += 0.3
    x0 = state.sx[0, 0]
    steps = int(round(0.05 / p.dt_s))
    zeros = np.zeros((1, 8, 9))
    t_rest = None
    for i in range(20):
        status, _, _ = _advance(model, state, zeros, zeros + 0.1, zeros, steps, 0.0)
        assert status[0] == 0
        v = max(np.linalg.norm(state.sv[0]), rms_speed(model, state))
        if t_rest is None and v < REST_SPEED_M_S:
            t_rest = 0.05 * (i + 1)
    tip = np.linalg.norm(state.v[0], axis=1).max()
    print(f"coast {100 * (state.sx[0, 0] - x0):.2f} cm, at rest after {t_rest} s; "
          f"fastest node at 1 s {1e3 * tip:.1f} mm/s")
    assert t_rest is not None and t_rest <= COAST_TIME_S


def test_reference_gait_third_cycle_all_directions():
    """A continued crawl (chained windowed cycles): the third cycle makes
    >= 0.15 L0 toward each of the 8 directions, J_ang < 5 deg, |dPhi| < 0.05 rad."""
    phi = np.deg2rad(45.0 * np.arange(8))
    u = np.stack([direction_control(reference_gait(), ph) for ph in phi])
    state = initial_state(8, "fast")
    for _ in range(3):
        res = run_cycles(state, u, "fast", None, 1)
    assert all(s == "ok" for s in res.status)
    j_rad = np.cos(phi) * res.dx_m + np.sin(phi) * res.dy_m
    bearing = np.arctan2(res.dy_m, res.dx_m)
    j_ang = np.rad2deg(np.abs(np.angle(np.exp(1j * (bearing - phi)))))
    print("third cycle J_rad [L0]:", np.round(j_rad / L0, 3), "J_ang [deg]:", np.round(j_ang, 2))
    assert np.all(j_rad >= THIRD_CYCLE_MIN_L0 * L0)
    assert np.all(j_ang < THIRD_CYCLE_MAX_JANG_DEG)
    assert np.all(np.abs(res.dphi_rad) < THIRD_CYCLE_MAX_DPHI_RAD)


@pytest.mark.slow
def test_reference_gait_fast_agrees_with_paper():
    """fast and paper agree within 10 % on the reference gait's displacement,
    nominal and under suction_x0.25 and muscles_x0.75."""
    mods = (None, PlantModifiers(suction_scale=0.25), PlantModifiers(muscle_scale=0.75))
    for m in mods:
        fast = evaluate_batch(reference_gait()[None], "fast", m).dx_m[0]
        paper = evaluate_batch(reference_gait()[None], "paper", m).dx_m[0]
        print(m, "fast", fast, "paper", paper)
        assert abs(fast - paper) <= 0.10 * abs(paper)


# --- COOMM's muscle loads, independently ---------------------------------


def _avg(a):
    return 0.5 * (a[:, 1:] + a[:, :-1])


def _quad(a):
    """PyElastica's quadrature kernel (n-1 -> n, half weights at the ends)."""
    out = np.zeros((a.shape[0], a.shape[1] + 1))
    out[:, :-1] += 0.5 * a
    out[:, 1:] += 0.5 * a
    return out


def _diff(a):
    """PyElastica's difference kernel (n -> n+1)."""
    out = np.zeros((a.shape[0], a.shape[1] + 1))
    out[:, :-1] += a
    out[:, 1:] -= a
    return out


def _coomm_loads(x, Q, sigma, kappa, e, eps, radius, rest_len, rest_vor, fibres, tm, act):
    """COOMM's muscle loads (coomm/actuations: Muscle strain, MuscleForce,
    _internal_to_external_load) written out in numpy. Q (3, 3, n), rows d_i.

    fibres: list of (activation, ratio_x (n,), ratio_y (n,), rest |s| (n,), fmax (n,));
    tm: (activation, fmax (n,)). Returns (external force (3, n+1) lab,
    external couple (3, n) material frame)."""
    n = Q.shape[2]
    shear = sigma + np.array([0.0, 0.0, 1.0])[:, None]
    n_tot = np.zeros((3, n))
    c_elem = np.zeros((3, n))
    for a, rx, ry, rest, fmax in fibres:
        p = np.stack([radius * rx, radius * ry, np.zeros(n)])
        dp = np.diff(p, axis=1) / (rest_vor * eps)
        strain = shear + _quad(np.cross(kappa.T, _avg(p).T).T + dp)
        length = np.linalg.norm(strain, axis=0)
        h = _hill_from_the_paper(length / rest)
        force = a * fmax * h / e
        nf = force * strain / length
        n_tot += nf
        c_elem += np.cross(p.T, nf.T).T
    a_tm, fmax_tm = tm
    length = np.linalg.norm(shear, axis=0)
    h = _hill_from_the_paper(1.0 / np.sqrt(length))
    n_tot += -a_tm * fmax_tm * h / e * shear / length
    tau = _avg(c_elem)
    lab_n = np.einsum("ijk,ik->jk", Q, n_tot)  # Q^T n
    f_ext = _diff(lab_n)
    tangents = np.diff(x, axis=1) / np.linalg.norm(np.diff(x, axis=1), axis=0)
    qt = np.einsum("ijk,jk->ik", Q, tangents * e)
    c_ext = (
        _diff(tau)
        + _quad(np.cross(kappa.T, tau.T).T * rest_vor)
        + np.cross(qt.T, n_tot.T).T * rest_len
    )
    return f_ext, c_ext


def _hill_from_the_paper(lam):
    """COOMM's force-length polynomial, written from the paper: clipped at 0, 0 beyond 2."""
    h = 3.06 * lam**3 - 13.64 * lam**2 + 18.01 * lam - 6.44
    return np.where(lam <= 2.0, np.maximum(h, 0.0), 0.0)


def _fibres_from_the_paper(n, length, r_rest, act):
    """The fibres of one arm from COOMM's published geometry, not from the code:
    LM at 7.5/12 r, 0/90/180/270 deg from d1, area (3/12)² of the section,
    10 kPa; OM± at 11.25/12 r on ±6-turn helices starting at 0/90/180/270
    deg, area (0.75/12)², 100 kPa; TM central, area (4.5/12)² - (2/12)²,
    25 kPa (ours); strength full over the proximal 60 % of the arm, falling
    linearly to 0 at the tip. The rest strain length |s|_rest of each fibre
    from the strain formula on the straight rest arm (sigma = kappa = 0,
    D̂ = L/n)."""
    s_mid = (np.arange(n) + 0.5) / n
    env = np.clip((1.0 - s_mid) / 0.4, 0.0, 1.0)
    area = np.pi * r_rest**2 * env
    specs = [(j, 7.5 / 12, np.full(n, 0.5 * np.pi * j), 1.0e4 * (3 / 12) ** 2)
             for j in range(4)]
    for el, sense in ((5, 1.0), (6, -1.0)):
        specs += [(el, 11.25 / 12, 0.5 * np.pi * j + sense * 2 * np.pi * 6 * s_mid,
                   1.0e5 * (0.75 / 12) ** 2) for j in range(4)]
    fibres = []
    for el, ratio, th, stress_area in specs:
        rx, ry = ratio * np.cos(th), ratio * np.sin(th)
        p = np.stack([r_rest * rx, r_rest * ry, np.zeros(n)])
        strain = np.array([0.0, 0.0, 1.0])[:, None] + _quad(np.diff(p, axis=1) / (length / n))
        fibres.append((act[el], rx, ry, np.linalg.norm(strain, axis=0), stress_area * area))
    tm_fmax = 2.5e4 * ((4.5 / 12) ** 2 - (2 / 12) ** 2) * area
    return fibres, tm_fmax


def test_muscle_loads_equal_coomm_on_a_deformed_arm():
    """Bent, twisted, stretched and sheared arm, every muscle on at its own
    level: the engine's load difference (muscles on minus off) equals COOMM's
    formulas written out here, with the fibre geometry, strengths, rest
    strain lengths and the Hill polynomial taken from the published numbers
    (``_fibres_from_the_paper``, ``_hill_from_the_paper``), not from the code
    under test; only sigma, kappa, e, ε and the radius (the rod engine's
    strains, checked against PyElastica elsewhere) come from the engine.
    Broken variants caught: the OM helices' sense swapped between OM+ and
    OM- in ``muscle_geometry``; the Hill polynomial's cubic coefficient 3.06
    changed to 3.6 in ``hill_force_length``."""
    p = get_preset("fast")
    model = build_model(p)
    rod = model.rods[0]
    n = rod.n
    prm = pack_params(rod)
    rng = np.random.default_rng(7)
    s = np.linspace(0.0, 1.0, n + 1)
    x = rod.position.copy()
    # bend up and sideways, stretch 8 %, small noise
    x[2] += 0.02 * s**2
    x[1] += 0.015 * np.sin(2.0 * s)
    x *= 1.08
    x += 1e-4 * rng.standard_normal(x.shape)
    # directors: rest frames twisted about d3 progressively, tilted a little (shear)
    Q = rod.directors.copy()
    for k in range(n):
        th = 0.6 * (k + 0.5) / n
        c, sn = np.cos(th), np.sin(th)
        R = np.array([[c, sn, 0.0], [-sn, c, 0.0], [0.0, 0.0, 1.0]])
        tilt = 0.05 * rng.standard_normal()
        T = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(tilt), np.sin(tilt)],
                      [0.0, -np.sin(tilt), np.cos(tilt)]])
        Q[:, :, k] = T @ R @ rod.directors[:, :, k]
    L = np.uint64(1)
    ne = np.uint64(n)
    xl = np.ascontiguousarray(x)
    ql = np.zeros((9, n + 1))
    ql[:, :n] = Q.reshape(9, n)
    ws = np.zeros((N_WS, n + 1))
    RK.update_geometry(xl, ql, prm, ws, L, ne)
    act = np.array([0.9, 0.3, 0.5, 0.2, 0.7, 0.6, 0.4, 0.0, 0.0])
    exn = np.zeros((3, n + 1))
    ext = np.zeros((3, n + 1))
    # one arm: the loop's kernel on a chunk of one lane (PyElastica's layout)
    muscle_loads_lanes(ws, prm, model.geom, model.fibre_element, model.tm_fmax, act[None],
                       np.zeros((ML_ROWS, n + 1)), exn, ext, L, ne)
    v = 1e-3 * rng.standard_normal((3, n + 1))
    w = 1e-2 * rng.standard_normal((3, n + 1))
    f_on, t_on = np.zeros((3, n + 1)), np.zeros((3, n + 1))
    f_off, t_off = np.zeros((3, n + 1)), np.zeros((3, n + 1))
    RK.internal_loads(xl, v, ql, w, prm, ws, f_on, t_on, L, ne, exn, ext)
    RK.internal_loads(xl, v, ql, w, prm, ws, f_off, t_off, L, ne, 0 * exn, 0 * ext)

    fibres, tm_fmax = _fibres_from_the_paper(n, p.arm_length_m, rod.radius, act)
    f_ref, c_ref = _coomm_loads(
        x, Q, ws[W_SIGMA:W_SIGMA + 3, :n], ws[W_KAPPA:W_KAPPA + 3, : n - 1], ws[W_DIL, :n],
        ws[W_VDIL, : n - 1], ws[W_RAD, :n], prm[P_REST_LEN, :n], prm[P_REST_VOR, : n - 1],
        fibres, (act[4], tm_fmax), act,
    )
    df = f_on - f_off
    dt = (t_on - t_off)[:, :n]
    assert np.abs(f_ref).max() > 1e-3  # the loads are not trivially zero
    np.testing.assert_allclose(df, f_ref, rtol=0, atol=1e-12 * np.abs(f_ref).max())
    np.testing.assert_allclose(dt, c_ref, rtol=0, atol=1e-12 * np.abs(c_ref).max())


def test_rest_fibre_strain_gives_unit_hill_argument():
    """On the straight rest arm every fibre's Hill argument is exactly 1 (COOMM
    sets the rest length from the rest configuration)."""
    p = get_preset("fast")
    model = build_model(p)
    rod = model.rods[0]
    n = rod.n
    prm = pack_params(rod)
    xl = np.ascontiguousarray(rod.position)
    ql = np.zeros((9, n + 1))
    ql[:, :n] = rod.directors.reshape(9, n)
    ws = np.zeros((N_WS, n + 1))
    RK.update_geometry(xl, ql, prm, ws, np.uint64(1), np.uint64(n))
    sigma = ws[W_SIGMA:W_SIGMA + 3, :n]
    kappa = ws[W_KAPPA:W_KAPPA + 3, : n - 1]
    for f in range(model.geom.shape[0]):
        p_ = np.stack([ws[W_RAD, :n] * model.geom[f, G_OX], ws[W_RAD, :n] * model.geom[f, G_OY],
                       np.zeros(n)])
        dp = np.diff(p_, axis=1) / (prm[P_REST_VOR, : n - 1] * ws[W_VDIL, : n - 1])
        strain = sigma + np.array([0, 0, 1.0])[:, None] + _quad(
            np.cross(kappa.T, _avg(p_).T).T + dp)
        lam = np.linalg.norm(strain, axis=0) * model.geom[f, G_INV_LAM0]
        np.testing.assert_allclose(lam, 1.0, atol=1e-9)


# --- suckers, medium ---------------------------------------------------------


@pytest.mark.parametrize("dt", [2e-4, 2e-5])
def test_sucker_grip_is_the_same_law_at_every_dt(dt):
    """A gripped element under a steady tangential load F slips at F / b at
    both presets' time steps (the former explicit decay saturated at m/dt)."""
    n = 4
    m = 5e-3
    prm = np.zeros((40, n + 1))
    from sim.rod.layout import P_JINV, P_MASS

    prm[P_MASS] = m
    prm[P_JINV:P_JINV + 3] = 1.0
    ws = np.zeros((N_WS, n + 1))
    ws[W_RAD] = 0.01
    ws[W_DIL] = 1.0
    Q = np.zeros((3, 3, n))
    for k in range(n):
        Q[:, :, k] = np.eye(3)
    b = 40.0  # N s/m per element: b dt / m = 1.6 at dt = 2e-4 (near the explicit limit)
    grip = np.full(n, b)
    node_b = np.array([0.5 * b] + [b] * (n - 1) + [0.5 * b])
    force = 0.2  # N per node along x
    v = np.zeros((3, n + 1))
    w = np.zeros((3, n + 1))
    for _ in range(int(round(0.5 / dt))):
        v[0] += dt * force / m  # the kick of every other force
        sucker_grip_lanes(v, w, Q.reshape(9, n), prm, ws, grip, dt, np.zeros((SL_ROWS, n + 1)),
                          np.uint64(1), np.uint64(n))
    np.testing.assert_allclose(v[0], force / node_b, rtol=1e-9)


# --- divergence --------------------------------------------------------------


def test_a_finite_blow_up_is_failed_with_its_reason():
    """An arm launched at 20 m/s (finite, far beyond any crawl) is reported as
    diverged by the speed bound, and the objective marks it FAILED."""
    state = initial_state(2, "fast")
    state.v[1, 3, 2, :] += 20.0
    res = run_cycles(state, -np.ones((2, DIM)), "fast", None, 1)
    assert res.status == ("ok", "diverged")
    assert "speed beyond the bound" in res.reasons[1] and "arm 4" in res.reasons[1]
    assert np.isnan(res.dx_m[1]) and np.isfinite(res.dx_m[0])
    # ten-fold muscles on everything: FAILED through the objective, with a reason
    ev = CrawlObjective("fast", PlantModifiers(muscle_scale=10.0)).evaluate(np.ones((1, DIM)))
    assert ev.status[0] != 0 and "diverged" in ev.reasons[0]


def test_objective_units_arm_length_by_default():
    u = reference_gait()[None]
    f_l0 = CrawlObjective("fast").evaluate(u)
    f_m = CrawlObjective("fast", units="m").evaluate(u)
    dx = f_l0.info["dx_m"][0]
    assert f_l0.info["j_rad_m"][0] == pytest.approx(dx)
    # J_rad terms scale by 1/L0; the angular penalties do not
    j = f_l0.info["j_rad_m"][0] + f_l0.info["j_rad_b_m"][0]
    assert f_l0.values[0] - f_m.values[0] == pytest.approx(j / L0 - j, rel=1e-9)
    with pytest.raises(ValueError):
        CrawlObjective("fast", units="furlong")
