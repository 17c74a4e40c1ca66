"""The CyberOctopus's energy balance over a stretch of crawl (what
tests/sim/test_octopus_energy_balance.py checks; docs/simulator.md "Energy
balance").

:class:`Replica` steps one robot with the compiled loop's step
(``sim.octopus._loop.run_batch``) written out in Python: the same kernels in
the same order, so the loads of each kind can be read between the calls.
:func:`balance` checks that its final state equals the compiled loop's bit
for bit, so the balance is the simulator's.

:class:`Physics` evaluates the stored energy E at the ends and the work of
every non-conservative load step by step, with formulas written here and in
:mod:`sim.rod.energy` from the physics (Gazzola et al. 2018; the preset's
constants). The loads the formulas do not reproduce (friction, the floor's
normal response, arm-arm contact, sucker adhesion and grip) are read from the
loop; their power is computed here. Work of a step = the load's impulse on
the step's mean velocity ``(v_n + v_n+1) / 2`` (nodes; ω and the mantle
alike), which makes the kinetic-energy change of a step exactly the sum of
the impulses' work; the conservative loads (elasticity, gravity, the
penalties of the floor and the mantle, the joints' springs) are not read at
all: their work is minus the change of their energy.

Run ``PYTHONPATH=tests:. python -m support.octopus_energy`` for the figures
of docs/simulator.md (a few minutes).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from sim._libm import arccos, exp
from sim.octopus import _loop as LP
from sim.octopus.body import arm_body_joint_lane, body_floor_contact
from sim.octopus.gaits import reference_gait
from sim.octopus.medium import arm_drag_lanes, body_drag
from sim.octopus.model import OctopusModel, build_model
from sim.octopus.modifiers import PlantModifiers
from sim.octopus.muscles import ML_ROWS, lanes_geometry, muscle_loads_lanes
from sim.octopus.presets import FAST, MEDIUM, OctopusPreset
from sim.octopus.simulate import State, _advance, pulses, settled_state
from sim.octopus.suckers import SL_ROWS, sucker_grip_lanes, sucker_grip_ventral, sucker_loads_lanes
from sim.rod import kernels as RK
from sim.rod.energy import (
    _cross,
    _dot,
    cosserat_geometry,
    elastic_energies,
    elastic_nonconservative_power,
    elastic_stresses,
    kinetic_energies,
    strain_rates,
    stress_power,
)
from sim.rod.joints import sphere_gravity, sphere_half_drift, sphere_kick
from sim.rod.layout import DAMP_NONE, DAMP_UNIFORM, N_WS
from sim.rod.rod_contact import rod_rod_contact_lanes

#: the floor's contact tolerance (PyElastica's surface tolerance, sim.octopus.model.floor_spec)
FLOOR_SURFACE_TOL_M = 1.0e-4


def arms(a: np.ndarray, na: int, cols: int | None = None) -> np.ndarray:
    """Chunk rows (r, nn na), column k na + m -> (na, r, nn), the first ``cols`` columns."""
    out = a.reshape(a.shape[0], -1, na).transpose(2, 0, 1)
    return out if cols is None else out[..., :cols]


def arms_q(q: np.ndarray, na: int, ne: int) -> np.ndarray:
    """Chunk directors (9, nn na) -> (na, 3, 3, ne)."""
    return q.reshape(3, 3, -1, na).transpose(3, 0, 1, 2)[..., :ne]


@dataclass
class Step:
    """What one step's accounting needs, captured between the kernel calls
    (chunk layout; the mantle's arrays (3,) / (3, 3))."""

    v0: np.ndarray
    w0: np.ndarray
    sv0: np.ndarray
    sw0: np.ndarray
    xh: np.ndarray  # the pose the loads are evaluated at (after the first half drift)
    qh: np.ndarray
    sxh: np.ndarray
    sqh: np.ndarray
    muscle_n: np.ndarray
    muscle_tau: np.ndarray
    int_f: np.ndarray
    int_t: np.ndarray
    #: name -> (arm forces (3, ·), arm torques (3, ·), mantle force (3,), mantle torque (3,))
    loads: dict = field(default_factory=dict)
    v_kick: np.ndarray | None = None
    w_kick: np.ndarray | None = None
    v_damp: np.ndarray | None = None
    w_damp: np.ndarray | None = None
    sv_kick: np.ndarray | None = None
    sw_kick: np.ndarray | None = None


@dataclass
class Motion:
    """One step's velocities (per arm: (8, 3, ·)) and poses, shared by the
    accounting: start, mean ``(v_n + v_n+1) / 2`` (vb, wb; the mantle's svb,
    swb), the mid pose (xh, qh, its geometry g) and the strain rates at it
    for the mean and the start velocities; the geometries of the step's
    start and end poses."""

    cap: Step
    s1: State
    na: int
    v0: np.ndarray
    w0: np.ndarray
    vb: np.ndarray
    wb: np.ndarray
    svb: np.ndarray
    swb: np.ndarray
    xh: np.ndarray
    qh: np.ndarray
    g: object
    rates: object
    rates0: object
    g_start: object
    g_end: object


class Replica:
    """One robot stepped by ``run_batch``'s loop body (B = 1), written out."""

    def __init__(self, model: OctopusModel, state: State, amp, width, peak, t0: float):
        self.cst = model.cst.copy()
        self.cst[LP.K_T0] = t0
        (self.prm, geom, self.fibre_element, tm_fmax, self.sucker_len, self.attach,
         self.rest_rot, self.joint, self.zero_joint, self.sprm, self.plane, self.contact,
         self.gravity, self.body_gravity, self.contact_k0) = model.packed()
        x, v, Q, w = state.x[0], state.v[0], state.Q[0], state.w[0]
        na = self.na = x.shape[0]
        ne = self.ne = Q.shape[3]
        nnl = (ne + 1) * na
        self.L, self.une = np.uint64(na), np.uint64(ne)
        self.prml = np.empty((self.prm.shape[0], nnl))
        for k in range(ne + 1):
            for m in range(na):
                self.prml[:, k * na + m] = self.prm[:, k]
        self.geoml, self.tm_fmaxl = lanes_geometry(geom, tm_fmax, na)
        self.xl, self.vl, self.wl = (np.zeros((3, nnl)) for _ in range(3))
        self.ql = np.zeros((9, nnl))
        RK.to_chunk(x, self.xl, na)
        RK.to_chunk(v, self.vl, na)
        RK.to_chunk(np.ascontiguousarray(Q.reshape(na, 9, ne)), self.ql, na)
        RK.to_chunk(w, self.wl, na)
        self.ql3 = self.ql.reshape(3, 3, nnl)
        self.wsl = np.zeros((N_WS, nnl))
        (self.int_f, self.ext_f, self.int_t, self.ext_t, self.muscle_n, self.muscle_tau,
         self.drag_f) = (np.zeros((3, nnl)) for _ in range(7))
        self.grip = np.zeros(nnl)  # the suckers' element damping on the lanes [N s/m]
        self.slanes = np.zeros((SL_ROWS, nnl))
        self.sucker_lenl = np.empty((2, nnl))
        for r in range(2):
            for k in range(ne):
                self.sucker_lenl[r, k * na : (k + 1) * na] = self.sucker_len[r, k]
        self.mlanes = np.zeros((ML_ROWS, nnl))
        self.boxes = np.zeros((na, 6))
        self.act = np.zeros((na, 9))
        self.amp, self.width, self.peak = amp[0], width[0], peak[0]
        self.sx, self.sv = state.sx[0].copy(), state.sv[0].copy()
        self.sQ, self.sw = state.sQ[0].copy(), state.sw[0].copy()
        self.sf, self.st = np.zeros(3), np.zeros(3)
        self.no_clamp = np.zeros(na, np.bool_)
        self.step_index = 0

    def state(self) -> State:
        na, ne = self.na, self.ne
        x = np.zeros((1, na, 3, ne + 1))
        v = np.zeros_like(x)
        Q = np.zeros((1, na, 3, 3, ne))
        w = np.zeros((1, na, 3, ne))
        RK.from_chunk(self.xl, x[0], na)
        RK.from_chunk(self.vl, v[0], na)
        RK.from_chunk(self.ql, Q[0].reshape(na, 9, ne), na)
        RK.from_chunk(self.wl, w[0], na)
        return State(x, v, Q, w, self.sx[None].copy(), self.sv[None].copy(),
                     self.sQ[None].copy(), self.sw[None].copy(), np.zeros(1))

    def _mark(self):
        return self.ext_f.copy(), self.ext_t.copy(), self.sf.copy(), self.st.copy()

    def _since(self, cap, name, mark):
        f0, t0, sf0, st0 = mark
        cap.loads[name] = (self.ext_f - f0, self.ext_t - t0, self.sf - sf0, self.st - st0)

    def _arm_contact(self, ext_f, k_c, nu_c):
        """Step 4 of the loop (arm-arm contact of the distal parts) into ext_f."""
        xl, vl, wsl, na, k0 = self.xl, self.vl, self.wsl, self.na, self.contact_k0
        for m in range(na):
            LP._aabb_lane(xl, wsl, m, na, k0, self.boxes)
        for m1 in range(na - 1):
            for m2 in range(m1 + 1, na):
                if not LP._boxes_overlap_lane(self.boxes, m1, m2):
                    continue
                i0, i1 = LP._elements_in_box_lane(xl, wsl, m1, na, k0, self.boxes, m2)
                if i0 < 0:
                    continue
                j0, j1 = LP._elements_in_box_lane(xl, wsl, m2, na, k0, self.boxes, m1)
                if j0 < 0:
                    continue
                rod_rod_contact_lanes(xl, vl, self.int_f, ext_f, wsl, m1 + i0 * na, i1 - i0 + 1,
                                      m2 + j0 * na, j1 - j0 + 1, na, k_c, nu_c)

    def step(self) -> Step:
        """One step of run_batch's loop body; returns what it captured."""
        c = self.cst
        dt = c[LP.K_DT]
        half = 0.5 * dt
        na, L, une = self.na, self.L, self.une
        xl, vl, ql, wl, wsl = self.xl, self.vl, self.ql, self.wl, self.wsl
        t_mid = c[LP.K_T0] + (self.step_index + 0.5) * dt
        LP._activations(self.amp, self.width, self.peak, t_mid, c[LP.K_CYCLE], c[LP.K_ACT_END],
                        self.act)
        v0, w0, sv0, sw0 = vl.copy(), wl.copy(), self.sv.copy(), self.sw.copy()
        RK.half_drift(xl, vl, ql, wl, half, wsl, L, une, self.step_index == 0)
        sphere_half_drift(self.sx, self.sv, self.sQ, self.sw, half)
        RK.update_geometry(xl, ql, self.prml, wsl, L, une)
        muscle_loads_lanes(wsl, self.prml, self.geoml, self.fibre_element, self.tm_fmaxl,
                           self.act, self.mlanes, self.muscle_n, self.muscle_tau, L, une)
        RK.internal_loads(xl, vl, ql, wl, self.prml, wsl, self.int_f, self.int_t, L, une,
                          self.muscle_n, self.muscle_tau)
        cap = Step(v0=v0, w0=w0, sv0=sv0, sw0=sw0, xh=xl.copy(), qh=ql.copy(),
                   sxh=self.sx.copy(), sqh=self.sQ.copy(), muscle_n=self.muscle_n.copy(),
                   muscle_tau=self.muscle_tau.copy(), int_f=self.int_f.copy(),
                   int_t=self.int_t.copy())
        mark = self._mark()
        sphere_gravity(self.sprm, self.body_gravity, self.sf)
        RK.add_gravity(self.prml, self.gravity, self.ext_f, L, une)
        self._since(cap, "gravity", mark)
        mark = self._mark()
        sucker_loads_lanes(xl, ql, wsl, self.sucker_lenl, self.act, c[LP.K_CAPTURE],
                           c[LP.K_ADHESION], c[LP.K_SUCKER_DAMP], self.ext_f, self.ext_t,
                           self.grip, self.slanes, L, une)
        self._since(cap, "adhesion", mark)
        mark = self._mark()
        arm_drag_lanes(vl, wsl, c[LP.K_DRAG_N], c[LP.K_DRAG_T], self.ext_f, self.drag_f, L, une)
        self._since(cap, "drag", mark)
        mark = self._mark()
        for m in range(na):
            arm_body_joint_lane(self.sx, self.sv, self.sQ, self.sw, self.sf, self.st,
                                self.attach, xl, vl, ql, wl, self.ext_f, self.ext_t, self.joint,
                                self.zero_joint, self.rest_rot, m)
        self._since(cap, "joints", mark)
        # (diagnostic, on a copy) the contact's reaction term alone: k = nu = 0
        ef = self.ext_f.copy()
        self._arm_contact(ef, 0.0, 0.0)
        cap.loads["arm_contact_reaction"] = (ef - self.ext_f, 0.0 * ef, np.zeros(3), np.zeros(3))
        mark = self._mark()
        self._arm_contact(self.ext_f, c[LP.K_ARM_K], c[LP.K_ARM_NU])
        self._since(cap, "arm_contact", mark)
        # the floor's normal response alone (on copies), then the loop's call
        ef, et, ws2 = self.ext_f.copy(), self.ext_t.copy(), wsl.copy()
        RK.plane_contact(xl, vl, ql, wl, self.prml, ws2, self.int_f, self.int_t, ef, et,
                         self.plane, self.contact, False, L, une)
        cap.loads["floor_normal"] = (ef - self.ext_f, et - self.ext_t, np.zeros(3), np.zeros(3))
        mark = self._mark()
        RK.plane_contact(xl, vl, ql, wl, self.prml, wsl, self.int_f, self.int_t, self.ext_f,
                         self.ext_t, self.plane, self.contact, True, L, une)
        self._since(cap, "floor", mark)
        mark = self._mark()
        body_floor_contact(self.sx, self.sv, self.sQ, self.sw, self.sf, self.st,
                           c[LP.K_BODY_R], c[LP.K_BODY_K], c[LP.K_BODY_NU], c[LP.K_BODY_MU])
        self._since(cap, "body_floor", mark)
        mark = self._mark()
        body_drag(self.sv, c[LP.K_DRAG_BODY], self.sf)
        self._since(cap, "body_drag", mark)
        # the kick alone (on copies), then the loop's kick with its damping
        vk, wk = vl.copy(), wl.copy()
        RK.kick_and_damp(vk, wk, self.int_f, self.ext_f, self.int_t, self.ext_t, self.prml, wsl,
                         dt, L, une, self.no_clamp, DAMP_NONE)
        cap.v_kick, cap.w_kick = vk, wk
        RK.kick_and_damp(vl, wl, self.int_f, self.ext_f, self.int_t, self.ext_t, self.prml, wsl,
                         dt, L, une, self.no_clamp, DAMP_UNIFORM)
        cap.v_damp, cap.w_damp = vl.copy(), wl.copy()
        e_end = self.ne * na
        if c[LP.K_GRIP_VENTRAL] > 0.0:
            for m in range(na):
                sucker_grip_ventral(vl[:, m::na], wl[:, m:e_end:na], self.ql3[:, :, m:e_end:na],
                                    self.prm, wsl[:, m::na], self.grip[m:e_end:na], dt)
        else:
            sucker_grip_lanes(vl, wl, ql, self.prml, wsl, self.grip, dt, self.slanes, L, une)
        RK.half_drift(xl, vl, ql, wl, half, wsl, L, une, True)
        RK.zero(self.ext_f)
        RK.zero(self.ext_t)
        sphere_kick(self.sv, self.sw, self.sf, self.st, self.sprm, dt)
        cap.sv_kick, cap.sw_kick = self.sv.copy(), self.sw.copy()
        for i in range(3):
            self.sv[i] *= c[LP.K_BODY_DAMP_V]
            self.sw[i] *= c[LP.K_BODY_DAMP_W]
        sphere_half_drift(self.sx, self.sv, self.sQ, self.sw, half)
        self.sf[:] = 0.0
        self.st[:] = 0.0
        self.step_index += 1
        return cap


# ---- energies and powers, from the physics ------------------------------------------


class Physics:
    """The robot's stored energy and the work of its non-conservative loads
    (the formulas of the docstring of tests/sim/test_octopus_energy_balance.py),
    from the preset's constants and the robot's geometry."""

    def __init__(self, model: OctopusModel):
        p = model.preset
        self.rod = model.rods[0]  # the 8 arms share every parameter but the pose
        self.ne = p.n_elements
        self.dt = p.dt_s
        g = p.gravity_m_s2
        buoy = p.buoyancy * p.water_density_kg_m3
        self.g_arm = np.array([0.0, 0.0, -g * (1.0 - buoy / p.arm_density_kg_m3)])
        self.g_body = np.array([0.0, 0.0, -g * (1.0 - buoy / p.body_density_kg_m3)])
        self.m_body = 4.0 / 3.0 * np.pi * p.body_radius_m**3 * p.body_density_kg_m3
        self.j_body = 0.4 * self.m_body * p.body_radius_m**2
        self.R = p.body_radius_m
        self.k_floor, self.nu_floor = p.floor_k_n_m, p.floor_nu_ns_m
        self.k_body = p.body_floor_k_n_m
        self.k_joint, self.nu_joint = p.joint_k_n_m, p.joint_nu_ns_m
        self.kt_joint, self.nut_joint = p.joint_kt_nm_rad, p.joint_nut_nms_rad
        self.attach = model.attach  # (8, 3) attachment points, body frame
        self.rest_rot = model.rest_rot  # (8, 3, 3) rest relative rotations
        rho = p.water_density_kg_m3
        self.drag_n = 0.5 * rho * p.drag_normal
        self.drag_t = 0.5 * rho * p.drag_tangential * (np.pi if p.drag_tangential_wetted else 1.0)
        self.drag_b = 0.5 * rho * p.drag_body * np.pi * p.body_radius_m**2
        self.c_v = float(exp(-p.damping_translational_1_s * p.dt_s))
        self.c_w = float(exp(-p.damping_rotational_1_s * p.dt_s))

    def energy(self, s: State, g=None) -> dict[str, float]:
        """E [J] of the state s (B = 1) by kind, and ``total``; g: its
        :func:`cosserat_geometry`, if at hand."""
        rod = self.rod
        x, v, Q, w = s.x[0], s.v[0], s.Q[0], s.w[0]
        sx, sv, sQ, sw = s.sx[0], s.sv[0], s.sQ[0], s.sw[0]
        g = cosserat_geometry(rod, x, Q) if g is None else g
        trans, rot = kinetic_energies(rod, v, w, g.e)
        shear, bend = elastic_energies(rod, g)
        # the floor z = 0: penalty on the element centre's gap z_mid - r
        pen = np.minimum(0.5 * (x[:, 2, 1:] + x[:, 2, :-1]) - g.r, 0.0)
        # joints: the spring between the attachment point x_b + Q_bᵀ a and the
        # base node, and the rotational spring on the angle of Q_arm0 Q_bᵀ C*
        d = x[:, :, 0] - (sx[None, :] + self.attach @ sQ)
        dev = np.einsum("mij,jk,mkl->mil", Q[:, :, :, 0], sQ.T, self.rest_rot)
        ang = arccos(np.clip(0.5 * np.trace(dev, axis1=1, axis2=2) - 0.5, -1.0, 1.0))
        out = {
            "kinetic_arms": float(trans.sum() + rot.sum()),
            "kinetic_body": 0.5 * self.m_body * float(sv @ sv)
            + 0.5 * self.j_body * float(sw @ sw),
            "elastic": float(shear.sum() + bend.sum()),
            "gravity": float(-np.sum(rod.mass * (self.g_arm @ x)))
            - self.m_body * float(self.g_body @ sx),
            "floor_penalty": 0.5 * self.k_floor * float(np.sum(pen * pen)),
            "body_floor_penalty": 0.5 * self.k_body * max(self.R - sx[2], 0.0) ** 2,
            "joint_springs": 0.5 * self.k_joint * float(np.sum(d * d))
            + 0.5 * self.kt_joint * float(np.sum(ang * ang)),
        }
        out["total"] = sum(out.values())
        return out

    def motion(self, cap: Step, s1: State, g_start) -> Motion:
        """The step ``cap`` that ended in s1, from the pose of geometry g_start."""
        rod, ne = self.rod, self.ne
        na = s1.x.shape[1]
        v0, w0 = arms(cap.v0, na), arms(cap.w0, na, ne)
        vb, wb = 0.5 * (v0 + s1.v[0]), 0.5 * (w0 + s1.w[0])
        xh, qh = arms(cap.xh, na), arms_q(cap.qh, na, ne)
        g = cosserat_geometry(rod, xh, qh)
        return Motion(
            cap=cap, s1=s1, na=na, v0=v0, w0=w0, vb=vb, wb=wb,
            svb=0.5 * (cap.sv0 + s1.sv[0]), swb=0.5 * (cap.sw0 + s1.sw[0]), xh=xh, qh=qh, g=g,
            rates=strain_rates(rod, g, qh, vb, wb), rates0=strain_rates(rod, g, qh, v0, w0),
            g_start=g_start, g_end=cosserat_geometry(rod, s1.x[0], s1.Q[0]))

    def work(self, mo: Motion) -> tuple[dict[str, float], dict[str, float]]:
        """(work [J] of each non-conservative load over the step, diagnostics
        [J] outside the balance)."""
        rod, ne, dt = self.rod, self.ne, self.dt
        cap, s1, na = mo.cap, mo.s1, mo.na
        J, mass = rod.inertia, rod.mass
        v0, w0, vb, wb, svb, swb = mo.v0, mo.w0, mo.vb, mo.wb, mo.svb, mo.swb
        v1, w1 = s1.v[0], s1.w[0]
        sv0, sw0 = cap.sv0, cap.sw0
        xh, qh, g, rates, rates0 = mo.xh, mo.qh, mo.g, mo.rates, mo.rates0
        e = g.e
        out, diag = {}, {}
        # muscles: the stresses n, τ they add (the loop is handed e n and ε³ τ)
        n_m = arms(cap.muscle_n, na, ne) / e[:, None, :]
        tau_m = arms(cap.muscle_tau, na, ne - 1) / (g.eps**3)[:, None, :]
        out["muscle"] = dt * float(stress_power(rod, rates, n_m, tau_m).sum())
        out["elastic_nonconservative"] = dt * float(
            elastic_nonconservative_power(rod, g, rates).sum())
        n_el, _ = elastic_stresses(rod, g)
        diag["elastic_nonconservative_shear"] = dt * float(np.sum(
            rod.rest_lengths * (1.0 - 1.0 / e) * _dot(n_el, rates.sigma_dot)))
        # the angular momentum (J/e) ω of a stretching element: ½ ω·Jω ė/e²
        out["rotational_inertia"] = dt * float(np.sum(0.5 * _dot(wb, J * wb) * rates.e_dot / e**2))
        # (diagnostic) that work as the explicit step does it: the torque's
        # inertia terms (Jω/e) × ω + (Jω/e) ė/e at the start velocities on ω̄,
        # and J/e changing between the step's poses
        jw = J * w0 / e[:, None, :]
        gyro = _cross(jw, w0)
        e_a, e_b = mo.g_start.e, mo.g_end.e
        diag["rotational_inertia_explicit"] = (
            dt * float(np.sum((gyro + jw * (rates0.e_dot / e)[:, None, :]) * wb))
            + 0.5 * float(np.sum(_dot(w1, J * w1) * (1.0 / e_b - 1.0 / e)))
            + 0.5 * float(np.sum(_dot(w0, J * w0) * (1.0 / e - 1.0 / e_a))))
        diag["gyroscopic_explicit"] = dt * float(np.sum(gyro * wb))
        # water drag (Morison) at the start velocities and the mid pose
        vm = 0.5 * (v0[..., 1:] + v0[..., :-1])
        vt = _dot(vm, g.t)
        vn = vm - vt[:, None, :] * g.t
        area = 2.0 * g.r * g.l
        fe = -area[:, None, :] * (self.drag_n * np.sqrt(_dot(vn, vn))[:, None, :] * vn
                                  + self.drag_t * np.abs(vt)[:, None, :] * vt[:, None, :] * g.t)
        fb = -self.drag_b * np.sqrt(sv0 @ sv0) * sv0
        out["drag"] = dt * (float(np.sum(fe * 0.5 * (vb[..., 1:] + vb[..., :-1])))
                            + float(fb @ svb))

        def load_work(F, T, f, t):
            return dt * (float(np.sum(arms(F, na) * vb)) + float(np.sum(arms(T, na, ne) * wb))
                         + float(f @ svb) + float(t @ swb))

        out["adhesion"] = load_work(*cap.loads["adhesion"])
        out["arm_contact"] = load_work(*cap.loads["arm_contact"])
        diag["arm_contact_reaction"] = load_work(*cap.loads["arm_contact_reaction"])
        # floor: the normal response less the penalty -k pen (whose energy is
        # stored), and the friction (the rest of the floor's loads)
        gap = 0.5 * (xh[:, 2, 1:] + xh[:, 2, :-1]) - g.r
        pen = np.minimum(gap, 0.0)
        f_pen = np.zeros((na, 3, ne + 1))
        f_pen[:, 2, :-1] -= 0.5 * self.k_floor * pen
        f_pen[:, 2, 1:] -= 0.5 * self.k_floor * pen
        Fn, Tn, _, _ = cap.loads["floor_normal"]
        out["floor_normal"] = load_work(Fn, Tn, np.zeros(3), np.zeros(3)) - dt * float(
            np.sum(f_pen * vb))
        Ff, Tf, _, _ = cap.loads["floor"]
        out["friction"] = load_work(Ff - Fn, Tf - Tn, np.zeros(3), np.zeros(3))
        m0, m1 = mass[:-1], mass[1:]
        vz = (m1 * v0[:, 2, 1:] + m0 * v0[:, 2, :-1]) / (m0 + m1)
        f_damp = np.where(gap <= FLOOR_SURFACE_TOL_M, -self.nu_floor * vz, 0.0)
        diag["floor_normal_damping"] = dt * float(np.sum(
            f_damp * 0.5 * (vb[:, 2, 1:] + vb[:, 2, :-1])))
        # the penalty acts on the element centre at the current radius r, which
        # changes with the length (r ∝ l^-1/2): its work is -ΔU - ∫ k pen ṙ
        out["floor_penalty_radius"] = dt * float(np.sum(
            self.k_floor * pen * 0.5 * g.r * rates.e_dot / e))
        # mantle on the floor: its response less the penalty k (R - z)
        _, _, fbf, tbf = cap.loads["body_floor"]
        pen_b = max(self.R - cap.sxh[2], 0.0)
        out["body_floor"] = dt * (float(fbf @ svb) - self.k_body * pen_b * svb[2]
                                  + float(tbf @ swb))
        # the joints' dampers: ν on the base node's velocity relative to the
        # attachment point, ν_t on the relative angular velocity
        sQh = cap.sqh
        r = self.attach @ sQh
        om_b0, om_bb = sQh.T @ sw0, sQh.T @ swb
        fd = self.nu_joint * (v0[:, :, 0] - (sv0[None, :] + np.cross(om_b0[None, :], r)))
        w_t = float(np.sum(fd * (svb[None, :] + np.cross(om_bb[None, :], r) - vb[:, :, 0])))
        q0 = qh[:, :, :, 0]
        om_a0 = np.einsum("mji,mj->mi", q0, w0[:, :, 0])
        om_ab = np.einsum("mji,mj->mi", q0, wb[:, :, 0])
        td = -self.nut_joint * (om_a0 - om_b0[None, :])
        out["joint_dampers"] = dt * (w_t + float(np.sum(td * (om_ab - om_bb[None, :]))))
        # damping: v *= c_v, ω *= c_ω after the kick (the mantle: c_v on both)
        vk, wk = arms(cap.v_kick, na), arms(cap.w_kick, na, ne)
        out["damping"] = (
            float(np.sum(mass * _dot((self.c_v - 1.0) * vk, vb)))
            + float(np.sum(_dot((self.c_w - 1.0) * J * wk, wb) / e))
            + self.m_body * (self.c_v - 1.0) * float(cap.sv_kick @ svb)
            + self.j_body * (self.c_v - 1.0) * float(cap.sw_kick @ swb))
        # sucker grip: the velocity change it made, nodes and (its moment) elements
        vd, wd = arms(cap.v_damp, na), arms(cap.w_damp, na, ne)
        out["grip_nodes"] = float(np.sum(mass * _dot(v1 - vd, vb)))
        out["grip_moment"] = float(np.sum(_dot(J * (w1 - wd), wb) / e))
        diag["grip_update_dke"] = (
            0.5 * float(np.sum(mass * (_dot(v1, v1) - _dot(vd, vd))))
            + 0.5 * float(np.sum((_dot(w1, J * w1) - _dot(wd, J * wd)) / e)))
        return out, diag

    def internal_power(self, mo: Motion) -> tuple[float, float]:
        """(the loop's internal loads on the step's mean velocities, the same
        from the stress-power formulas) [W]: elastic + muscle stresses and the
        torque's inertia terms. Equal to round-off when the formulas are the
        loads the engine applies."""
        rod, ne, na, cap, g = self.rod, self.ne, mo.na, mo.cap, mo.g
        engine = (float(np.sum(arms(cap.int_f, na) * mo.vb))
                  + float(np.sum(arms(cap.int_t, na, ne) * mo.wb)))
        n, tau = elastic_stresses(rod, g)
        n = (n + arms(cap.muscle_n, na, ne)) / g.e[:, None, :]
        tau = (tau + arms(cap.muscle_tau, na, ne - 1)) / (g.eps**3)[:, None, :]
        ours = float(stress_power(rod, mo.rates, n, tau).sum())
        jw = rod.inertia * mo.w0 / g.e[:, None, :]
        ours += float(np.sum((_cross(jw, mo.w0) + jw * (mo.rates0.e_dot / g.e)[:, None, :])
                             * mo.wb))
        return engine, ours


# ---- the balance ----------------------------------------------------------------------


@dataclass
class Balance:
    """The balance over a window: E at its ends, the work of each load (and
    diagnostics) summed, and per-step series (``t``, each work and
    diagnostic, ``residual`` = the running ΔE − ΣW)."""

    energy_start: dict
    energy_end: dict
    work: dict
    diag: dict
    series: dict
    steps: int
    dt: float
    internal_error: float  # max |engine - formulas| of the internal loads' power [W]
    internal_scale: float  # max |engine| [W]

    @property
    def delta_e(self) -> float:
        return self.energy_end["total"] - self.energy_start["total"]

    @property
    def residual(self) -> float:
        """ΔE − ΣW at the window's end [J]."""
        return self.delta_e - sum(self.work.values())

    @property
    def max_residual(self) -> float:
        """max over the window's steps of |running ΔE − ΣW| [J]."""
        return float(np.abs(self.series["residual"]).max())

    @property
    def second_order_residual(self) -> np.ndarray:
        """The running residual less its part from the explicit rotational
        inertia terms (their work as the step does it, less its continuum value)."""
        s = self.series
        return s["residual"] - np.cumsum(s["rotational_inertia_explicit"]
                                         - s["rotational_inertia"])

    @property
    def grip(self) -> float:
        return self.work["grip_nodes"] + self.work["grip_moment"]


def start_state(model: OctopusModel, controls: np.ndarray, t_start: float):
    """The settled robot driven by ``controls`` (1, 216) with the compiled loop
    up to ``t_start`` [s]; returns (state, amp, width, peak, t0)."""
    p = model.preset
    amp, width, peak = pulses(controls, p, PlantModifiers())
    state = settled_state(model)
    n0 = int(round(t_start / p.dt_s))
    if n0:
        status, _, _ = _advance(model, state, amp, width, peak, n0, t0=0.0)
        assert status[0] == 0, "the crawl diverged before the window"
    return state, amp, width, peak, n0 * p.dt_s


def balance(preset: OctopusPreset, controls: np.ndarray, t_start: float, t_stop: float,
            model: OctopusModel | None = None, launch=None, replica_check: bool = True,
            physics: Physics | None = None) -> Balance:
    """The balance over [t_start, t_stop] [s] of the crawl of ``controls``
    (1, 216) from the settled pose. ``model``: the simulated plant (default
    ``build_model(preset)``); the balance's formulas are ``physics`` (default
    from ``preset``), so a plant that differs from the preset is a broken
    variant. ``launch(state)``: changes the state at t_start, in place.
    ``replica_check``: the final state must equal the compiled loop's."""
    model = model or build_model(preset)
    p = model.preset
    state, amp, width, peak, t0 = start_state(model, controls, t_start)
    if launch is not None:
        launch(state)
    n = int(round((t_stop - t_start) / p.dt_s))
    rep = Replica(model, state, amp, width, peak, t0)
    phys = physics or Physics(build_model(preset))
    s0 = rep.state()
    g_start = cosserat_geometry(phys.rod, s0.x[0], s0.Q[0])
    e0 = phys.energy(s0, g_start)
    work: dict[str, float] = {}
    diag: dict[str, float] = {}
    series: dict[str, list] = {"t": [], "residual": []}
    err = scale = 0.0
    e_prev, running = e0["total"], 0.0
    for i in range(n):
        cap = rep.step()
        s1 = rep.state()
        mo = phys.motion(cap, s1, g_start)
        g_start = mo.g_end
        wk, dg = phys.work(mo)
        engine, ours = phys.internal_power(mo)
        err, scale = max(err, abs(engine - ours)), max(scale, abs(engine))
        for total, step in ((work, wk), (diag, dg)):
            for k, val in step.items():
                total[k] = total.get(k, 0.0) + val
                series.setdefault(k, []).append(val)
        e1 = phys.energy(s1, mo.g_end)["total"]
        running += (e1 - e_prev) - sum(wk.values())
        e_prev = e1
        series["t"].append(t0 + (i + 1) * p.dt_s)
        series["residual"].append(running)
    final = rep.state()
    if replica_check:
        ref = State(*(a.copy() for a in state.astuple()))
        status, _, _ = _advance(model, ref, amp, width, peak, n, t0=t0)
        assert status[0] == 0
        for name in ("x", "v", "Q", "w", "sx", "sv", "sQ", "sw"):
            np.testing.assert_array_equal(getattr(final, name), getattr(ref, name),
                                          err_msg=f"the written-out step is not the loop's: {name}")
    return Balance(e0, phys.energy(final), work, diag, {k: np.array(v) for k, v in series.items()},
                   n, p.dt_s, err, scale)


def at_dt(preset: OctopusPreset, dt: float) -> OctopusPreset:
    """``preset`` at time step dt (a variant with a name of its own)."""
    return preset.with_(name=f"{preset.name}-dt{dt:g}", dt_s=dt)


def rotate_arms_toward_each_other(omega: float, pair=(0, 1)):
    """A ``launch``: arms ``pair`` (0-based, neighbours) turned rigidly about the
    mantle's vertical axis toward each other at omega [rad/s] (nodes and
    elements), so that they collide."""
    def launch(s: State) -> None:
        c = s.sx[0]
        for m, sgn in zip(pair, (1.0, -1.0), strict=True):
            r = s.x[0, m] - c[:, None]
            s.v[0, m, 0] = -sgn * omega * r[1]
            s.v[0, m, 1] = sgn * omega * r[0]
            s.v[0, m, 2] = 0.0
            s.w[0, m] = np.einsum("ijk,j->ik", s.Q[0, m], np.array([0.0, 0.0, sgn * omega]))
    return launch


def _report(label: str, b: Balance) -> None:
    w, d = b.work, b.diag
    print(f"{label}: dt {b.dt:g} s, {b.steps} steps; ΔE {b.delta_e:+.4e} J, "
          f"muscle {w['muscle']:+.4e} J; residual end {b.residual:+.2e}, "
          f"max {b.max_residual:.2e} J ({b.max_residual / abs(w['muscle']):.1e} of the "
          f"muscle work), second-order part max {np.abs(b.second_order_residual).max():.2e}")
    print("   work: " + ", ".join(f"{k} {v:+.3e}" for k, v in w.items()))
    s = b.series
    g = s["grip_nodes"] + s["grip_moment"]
    print("   diag: " + ", ".join(f"{k} {v:+.3e}" for k, v in d.items())
          + f"; grip work > 0 in {int((g > 0).sum())} of {len(g)} steps (max {g.max() / b.dt:.3g}"
          f" W), grip update raised the KE in {int((s['grip_update_dke'] > 0).sum())}, "
          f"running grip work max {np.cumsum(g).max():+.2e} J", flush=True)


def main(argv: list[str]) -> None:
    """The figures of docs/simulator.md "Energy balance"."""
    u = reference_gait()[None]
    tic = time.perf_counter()
    for dt in (2e-4, 1e-4, 5e-5):
        _report("fast, window 0.45-0.65 s", balance(at_dt(FAST, dt), u, 0.45, 0.65))
    _report("fast, ventral grip", balance(FAST.with_(name="fast-ventral", sucker_grip_ventral=True),
                                          u, 0.45, 0.65))
    launch = rotate_arms_toward_each_other(16.0)
    for dt in (2e-4, 1e-4, 5e-5):
        _report("fast, arms 1 and 2 launched at 16 rad/s, 0-0.05 s",
                balance(at_dt(FAST, dt), u, 0.0, 0.05, launch=launch))
    doubled = build_model(FAST)
    cst = doubled.cst.copy()
    for k in (LP.K_DRAG_N, LP.K_DRAG_T, LP.K_DRAG_BODY):
        cst[k] *= 2.0
    _report("broken: the simulated drag doubled",
            balance(FAST, u, 0.45, 0.5, model=dataclasses.replace(doubled, cst=cst)))
    for base in (FAST, MEDIUM):
        for dt in (2e-4, 1e-4):
            _report(f"{base.name}, whole cycle", balance(at_dt(base, dt), u, 0.0, 1.0))
        _report(f"{base.name}, whole cycle, ventral grip",
                balance(base.with_(name=f"{base.name}-ventral", sucker_grip_ventral=True), u,
                        0.0, 1.0))
    print(f"{time.perf_counter() - tic:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
