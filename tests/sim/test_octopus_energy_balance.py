"""The CyberOctopus's energy balance over a crawl: what the muscles put in is
what the robot stores plus what its loads dissipate.

Over a window of the reference gait at ``fast`` (muscles, suckers gripping,
floor friction, water drag, the mantle on the floor; 0.45–0.65 s of the
cycle: the front arms' TM push and the rear arms' grip) the whole robot, 8
arms and the mantle, is stepped by the compiled loop's step written out
(``support.octopus_energy.Replica``; its final state equals the compiled
loop's bit for bit), so that every load can be read between the kernels.
The balance is

    ΔE = W_muscle + W_drag + W_friction + W_floor,normal + W_mantle floor
         + W_adhesion + W_grip + W_damping + W_joint dampers + W_arm contact
         + W_elastic,nc + W_rot.inertia + W_penalty radius  (+ residual R)

with, written from the physics (``sim.rod.energy``, Gazzola et al. 2018;
constants from the preset):

* E = kinetic (½ Σ m v² + ½ Σ ω·(J/e) ω, the mantle ½ M v² + ½ J ω²) +
  elastic (shear/stretch ½ Σ Δσ·SΔσ l̂, bend/twist ½ Σ Δκ·BΔκ D̂, PyElastica's
  definitions) + gravity (−Σ m g·x) + the penalties' stored energy (floor
  ½ k min(z_mid − r, 0)² per element, mantle ½ k (R − z)², joints
  ½ k |x_base − x_attach|² + ½ k_t θ²).
* Work of a step = a load's impulse on the step's mean velocity
  (v_n + v_n+1)/2 (nodes, element ω, the mantle), so that the kinetic
  energy's change of a step is exactly the sum of the impulses' work (with
  the elements' inertia J/e of the step's mid pose). The
  loads' power: muscles −Σ l̂ n·σ̇ − Σ D̂ τ·κ̇ᵈ (the active stresses n, τ on the
  strain rates the discrete loads work against: σ̇ = QΔv/l̂ − ω × (σ + d3),
  κ̇ᵈ = Δω/D̂ + κ × ω̄); drag the Morison force on the elements' velocity;
  damping (c − 1) m v* on v̄; the joints' dampers on the relative
  velocities; the floor's normal response less the penalty, the friction,
  the mantle's floor response less its penalty, sucker adhesion and
  arm-arm contact from the loop's loads, their power computed here; the
  sucker grip from the velocity change it made (nodes, and its moment on
  the elements).
* Three terms the discrete model adds to the continuum balance, each from
  its formula: W_elastic,nc, the part of the elastic loads' work that is
  not the elastic energy's change (the scheme's stiffness follows the
  current cross-section, n/e and τ/ε³, and its couple stencil is κ̇ᵈ, not the
  exact κ̇; sim.rod.energy.elastic_nonconservative_power); W_rot.inertia,
  ½ ω·Jω ė/e² (the angular momentum (J/e) ω of a stretching element);
  W_penalty radius, −k pen ṙ (the floor penalty acts at the current radius).

**Tolerance, from the integrator's order.** Position Verlet evaluates the
loads at the mid pose: the conservative loads' work is the midpoint rule of
their energy's change, second order (a bounded, oscillating shadow-energy
error). The torque's inertia terms (Jω/e) × ω and (Jω/e) ė/e are taken at
the step's start velocities (explicit), first order. So the residual shrinks
at least linearly with dt (measured max |R| over the window 3.05e-7,
1.38e-7, 6.83e-8 J at dt 2e-4, 1e-4, 5e-5 s: ratios 0.45, 0.49), and its
part without those terms (R less their work as the step does it minus the
continuum value) quadratically (2.35e-7, 6.58e-8, 1.62e-8 J: 0.28, 0.25).
A load missing from the balance or with a wrong sign would not shrink with
dt. The bound: max |R| ≤ 2e-5 of the muscle work at dt 2e-4 s (4× the
measured 5.3e-6), with the halved-dt ratios ≤ 0.6 (at least first order) and
≤ 0.35 (the second-order part); every load in the window does more than 10×
the bound's work (the smallest, the rotational inertia term, 31×), so leaving
out any one, or flipping its sign, fails it.

**Broken variants, each seen to fail once**: the friction's sign flipped in
the balance (max |R| = 2 |W_friction| = 1.1e-2 J, 9,500× the bound); the
grip's moment left out (the default grip taken for a centre-line damper:
5.0e-3 J, 4,400×); the simulated shear or bending stiffness 1 % above the
balance's (2.3e-4 / 2.2e-4 J, 200×: the elastic energy is checked, not only
the dissipation); the simulated drag doubled while the balance keeps the
preset's (``test_a_load_the_balance_does_not_know_breaks_it``: R is the drag
work it missed).

**What the balance measures** (docs/simulator.md "Energy balance"): the
default sucker grip damps the centre-line velocity but applies its force at
the ventral surface, and its moment does positive work (+5.0e-3 J against
−2.5e-2 J by the nodal damping in the window, +1.2e-2 against −4.4e-2 J over
the whole cycle); it is dissipative over the crawl (its running work from
the cycle's start never rises above +1e-8 J), not at every step: its work is
positive in 18 of the window's 1,000 steps and 575 of the whole cycle's
5,000, and in 249 of the cycle's steps its update itself raises the kinetic
energy. The ``sucker_grip_ventral``
variant's work is negative at every step.
Arm-arm contact (PyElastica's RodRodContact) does positive net work in a
collision (``test_arm_arm_contact_is_in_the_balance``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.octopus_energy import at_dt, balance, rotate_arms_toward_each_other

from sim.octopus import _loop as LP
from sim.octopus.gaits import reference_gait
from sim.octopus.model import build_model
from sim.octopus.presets import FAST
from sim.rod.construction import make_tapered_rod
from sim.rod.energy import cosserat_geometry, strain_rates, stress_power

WINDOW_S = (0.45, 0.65)
DT_S = 2.0e-4
#: max |ΔE − ΣW| over the window at DT_S, relative to the muscle work (4× measured)
RESIDUAL_REL_TOL = 2.0e-5
#: halving dt must shrink max |R| at least this much (first order: 0.5) ...
FIRST_ORDER_RATIO = 0.6
#: ... and its part without the explicit rotational inertia terms this much (second: 0.25)
SECOND_ORDER_RATIO = 0.35
#: every load in the window does at least this many times the bound's work
LOAD_OVER_TOL = 10.0
#: the loads the window exercises (arm-arm contact: the launched collision)
WINDOW_LOADS = ("muscle", "drag", "friction", "floor_normal", "body_floor", "adhesion",
                "grip_nodes", "grip_moment", "damping", "joint_dampers",
                "elastic_nonconservative", "rotational_inertia", "floor_penalty_radius")
#: the launched collision: arms 1 and 2 turned toward each other about the mantle
LAUNCH_RAD_S = 16.0
LAUNCH_WINDOW_S = (0.0, 0.05)
#: max |R| of the collision relative to its initial kinetic energy (3× measured)
LAUNCH_REL_TOL = 3.0e-4


@pytest.fixture(scope="module")
def crawl():
    """The window's balance at DT_S and DT_S / 2 (default grip)."""
    u = reference_gait()[None]
    return {dt: balance(at_dt(FAST, dt), u, *WINDOW_S) for dt in (DT_S, DT_S / 2)}


def _second_order(b) -> float:
    return float(np.abs(b.second_order_residual).max())


def test_energy_balance_of_a_crawl_closes(crawl):
    b, half = crawl[DT_S], crawl[DT_S / 2]
    w = b.work
    tol = RESIDUAL_REL_TOL * abs(w["muscle"])
    print(f"ΔE {b.delta_e:+.4e} J, muscle {w['muscle']:+.4e} J, max |R| {b.max_residual:.2e} J"
          f" (dt/2: {half.max_residual:.2e}), tolerance {tol:.2e} J")
    print("work [J]:", {k: f"{v:+.3e}" for k, v in w.items()})
    # the stress-power formulas are the engine's internal loads (to round-off)
    assert b.internal_error <= 1e-10 * b.internal_scale
    # the muscles did work, the robot stored some of it
    assert w["muscle"] > 0.0 and b.delta_e > 0.0
    # every load is in play: leaving one out or flipping its sign breaks the bound
    for name in WINDOW_LOADS:
        assert abs(w[name]) > LOAD_OVER_TOL * tol, name
    # dissipative loads dissipate
    for name in ("drag", "friction", "damping", "joint_dampers", "grip_nodes", "body_floor"):
        assert w[name] < 0.0, name
    assert b.max_residual <= tol
    # the residual is the integrator's: at least first order in dt, second
    # order without the explicit rotational inertia terms
    assert half.max_residual <= FIRST_ORDER_RATIO * b.max_residual
    assert _second_order(half) <= SECOND_ORDER_RATIO * _second_order(b)
    assert half.max_residual <= RESIDUAL_REL_TOL * abs(half.work["muscle"])


def test_the_default_grip_is_dissipative_over_the_crawl_not_at_every_step(crawl):
    """The default grip damps the centre-line velocity and applies its force at
    the ventral surface: its moment does positive work and at some steps the
    grip's work is positive. The ventral-point variant's is negative at every
    step, and the balance closes for it too."""
    b = crawl[DT_S]
    g = b.series["grip_nodes"] + b.series["grip_moment"]
    print(f"default grip: nodes {b.work['grip_nodes']:+.3e} J, moment "
          f"{b.work['grip_moment']:+.3e} J, positive in {(g > 0).sum()} of {g.size} steps")
    assert b.grip < 0.0 and np.cumsum(g).max() <= 1e-8
    assert b.work["grip_moment"] > 0.1 * abs(b.work["grip_nodes"])
    assert (g > 0.0).any()
    ventral = FAST.with_(name="fast-ventral-grip", sucker_grip_ventral=True)
    v = balance(ventral, reference_gait()[None], *WINDOW_S)
    gv = v.series["grip_nodes"] + v.series["grip_moment"]
    print(f"ventral grip: nodes {v.work['grip_nodes']:+.3e} J, moment "
          f"{v.work['grip_moment']:+.3e} J, max step work {gv.max():+.2e} J")
    assert v.max_residual <= RESIDUAL_REL_TOL * abs(v.work["muscle"])
    assert np.all(gv <= 0.0) and np.mean(gv < 0.0) > 0.9
    assert np.all(v.series["grip_update_dke"] <= 0.0)


def test_arm_arm_contact_is_in_the_balance():
    """Arms 1 and 2 launched toward each other (16 rad/s about the mantle)
    collide during 0.026–0.034 s; the balance with the contact's work closes
    (first order: the launched elements spin, so the explicit rotational
    inertia terms dominate R). The contact does positive net work
    (+6.9e-3 J, a tenth of the collision's kinetic energy)."""
    u = reference_gait()[None]
    launch = rotate_arms_toward_each_other(LAUNCH_RAD_S)
    b, half = (balance(at_dt(FAST, dt), u, *LAUNCH_WINDOW_S, launch=launch)
               for dt in (DT_S, DT_S / 2))
    ke0 = b.energy_start["kinetic_arms"] + b.energy_start["kinetic_body"]
    tol = LAUNCH_REL_TOL * ke0
    print(f"KE0 {ke0:.4e} J, contact {b.work['arm_contact']:+.3e} J, max |R| "
          f"{b.max_residual:.2e} J (dt/2: {half.max_residual:.2e}), tolerance {tol:.2e} J")
    assert np.count_nonzero(b.series["arm_contact"]) > 10
    assert abs(b.work["arm_contact"]) > LOAD_OVER_TOL * tol
    assert b.max_residual <= tol
    assert half.max_residual <= FIRST_ORDER_RATIO * b.max_residual
    assert _second_order(half) <= SECOND_ORDER_RATIO * _second_order(b)


def test_a_load_the_balance_does_not_know_breaks_it():
    """The simulated plant's drag doubled (cst), the balance's drag from the
    preset: the residual is the drag work it missed, far beyond the bound."""
    model = build_model(FAST)
    cst = model.cst.copy()
    for k in (LP.K_DRAG_N, LP.K_DRAG_T, LP.K_DRAG_BODY):
        cst[k] *= 2.0
    b = balance(FAST, reference_gait()[None], 0.55, 0.6, model=dataclasses.replace(model, cst=cst))
    tol = RESIDUAL_REL_TOL * abs(b.work["muscle"])
    print(f"drag {b.work['drag']:+.3e} J, residual {b.residual:+.3e} J, tolerance {tol:.2e} J")
    assert abs(b.residual) > LOAD_OVER_TOL * tol
    assert abs(b.residual - b.work["drag"]) <= tol


def test_the_curvature_rate_is_the_rate_of_the_curvature():
    """sim.rod.energy's exact κ̇ (the SO(3) Jacobian) against a central
    difference of κ along the motion, on a bent, twisted arm (σ̇ likewise);
    κ̇ᵈ (the stencil) differs from it at finite bend angles; the stress
    power of an arbitrary stress equals the work it does through the
    discrete loads written out (F = Δ(Qᵀn), T = Δτ + A(κ×τ)D̂ + ((σ+d3)×n) l̂).
    Broken variant caught: the Jacobian's ½ [θ]× term with the wrong sign."""
    rng = np.random.default_rng(3)
    n = 12
    rod = make_tapered_rod(n, 0.2, 0.012, 0.003, 1050.0, 1e4)
    x = rod.position + rng.normal(scale=2e-3, size=rod.position.shape)
    Q = rod.directors.copy()
    w_lab = rng.normal(scale=0.6, size=(3, n))  # rotation vectors that bend and twist the arm

    def rotate(Q, phi):
        """Directors turned by the lab rotation vectors phi (3, n) (Rodrigues)."""
        out = np.empty_like(Q)
        for k in range(Q.shape[2]):
            a = np.linalg.norm(phi[:, k])
            K = np.cross(np.eye(3), phi[:, k] / a)
            R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
            out[:, :, k] = Q[:, :, k] @ R.T
        return out

    Q = rotate(Q, w_lab)
    v = rng.normal(scale=0.05, size=x.shape)
    w_mat = rng.normal(scale=2.0, size=(3, n))
    om_lab = np.einsum("ijk,ik->jk", Q, w_mat)  # ω_lab = Qᵀ ω
    h = 1e-6
    gp = cosserat_geometry(rod, x + h * v, rotate(Q, h * om_lab))
    gm = cosserat_geometry(rod, x - h * v, rotate(Q, -h * om_lab))
    g = cosserat_geometry(rod, x, Q)
    rates = strain_rates(rod, g, Q, v, w_mat)
    np.testing.assert_allclose(rates.kappa_dot, (gp.kappa - gm.kappa) / (2 * h), rtol=0,
                               atol=1e-6 * np.abs(rates.kappa_dot).max())
    np.testing.assert_allclose(rates.sigma_dot, (gp.sigma - gm.sigma) / (2 * h), rtol=0,
                               atol=1e-6 * np.abs(rates.sigma_dot).max())
    assert np.abs(rates.kappa_dot - rates.kappa_dot_stencil).max() > 1e-3 * np.abs(
        rates.kappa_dot).max()
    # the stress power identity, with the loads written out
    nst = rng.normal(size=(3, n))
    tau = rng.normal(scale=1e-3, size=(3, n - 1))
    cstress = np.einsum("ijk,ik->jk", Q, nst)  # Qᵀ n
    F = np.zeros_like(x)
    F[:, :-1] += cstress
    F[:, 1:] -= cstress
    kxt = np.cross(g.kappa.T, tau.T).T * rod.rest_voronoi_lengths
    T = np.zeros((3, n))
    T[:, :-1] += tau + 0.5 * kxt
    T[:, 1:] += -tau + 0.5 * kxt
    T += np.cross((g.sigma + np.array([[0.0], [0.0], [1.0]])).T, nst.T).T * rod.rest_lengths
    np.testing.assert_allclose(stress_power(rod, rates, nst, tau),
                               np.sum(F * v) + np.sum(T * w_mat), rtol=1e-12)
