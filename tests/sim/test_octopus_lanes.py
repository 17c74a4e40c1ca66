"""The octopus step's fused 8-arm ("lanes") kernels against per-arm references: the same bits.

The loop (``sim.octopus._loop.run_batch``) keeps a candidate's 8 arms as the
8 lanes of one chunk (column ``k L + m`` for node or element k of arm m) and
runs the muscles, suckers, grip and drag for all arms in one vectorised pass
(``muscle_loads_lanes``, ``sucker_loads_lanes``, ``sucker_grip_lanes``,
``arm_drag_lanes``), the joints and the arm-arm contact arm by arm on the
chunk's columns (``arm_body_joint_lane``, ``rod_rod_contact_lanes``). Their
claim is that every arm performs the operations of the straightforward
per-arm model in the same order, so that the loop's bits are the per-arm
model's bits. Each test here runs one of them on a random 8-arm chunk (the
rest pose of a preset's arms, bent, twisted and stretched at random, random
velocities and loads already present; random activations with arms and
fibres off) and compares every output with a per-arm reference written here
element by element in the model's order of operations (the contact against
the rod engine's own ``rod_rod_contact``, the joint against one composed of
the engine's ``fixed_joint``), bit for bit: the same float64 values, signs
of zero included (NaN compared as NaN, its payload is not part of the
model).

Checked to fail (the lanes kernel broken once by hand, the test then
failed): ``muscle_loads_lanes`` with the sign of its couple's d2 term
flipped (``scratch[ML_COUPLE + 1, j] -= ox * fz`` as ``+=``) fails
``test_muscles`` (39 of 117 couple values differ in arm 0). Also checked:
``sucker_grip_lanes`` with the two nodes' shares swapped fails
``test_grip``; ``sucker_loads_lanes`` adding a node's two halves in the
other order (element k before k-1, a last-bit difference in 2 of 123
forces) fails ``test_suckers``; the contact pruning's margin set to 0.5
fails ``test_contact_pruning_is_conservative_and_tight`` (the crossing arms
of ``test_arm_contact`` alone do not see it: their touching pairs are far
inside the pruning bound).
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from sim.octopus import _loop as LP
from sim.octopus.body import arm_body_joint_lane
from sim.octopus.medium import arm_drag_lanes
from sim.octopus.model import build_model
from sim.octopus.muscles import (
    G_FMAX,
    G_INV_LAM0,
    G_OX,
    G_OY,
    ML_ROWS,
    TM_ELEMENT,
    hill_force_length,
    lanes_geometry,
    muscle_loads_lanes,
)
from sim.octopus.presets import get_preset
from sim.octopus.suckers import SL_ROWS, sucker_grip_lanes, sucker_loads_lanes
from sim.rod import kernels as RK
from sim.rod.joints import fixed_joint
from sim.rod.layout import (
    N_WS,
    P_JINV,
    P_MASS,
    P_REST_VOR,
    W_DIL,
    W_KAPPA,
    W_LEN,
    W_RAD,
    W_SIGMA,
    W_TAN,
    W_VDIL,
)
from sim.rod.rod_contact import rod_rod_contact, rod_rod_contact_lanes

_JIT = dict(cache=False, error_model="numpy")


# --- per-arm references: one arm in PyElastica's layout, the model's order ----------


@njit(**_JIT)
def _muscle_loads_arm(ws, prm, geom, fibre_element, tm_fmax, act, extra_n, extra_tau):
    """The muscles of one arm (COOMM's discrete formulas, docs of sim.octopus.muscles),
    fibre by fibre: strain at the elements with the quadrature of the Voronoi
    values, Hill force e n along it, couple p x n averaged to the Voronoi points
    times ε³; TM last. Fibres with activation <= 0 skipped."""
    n = extra_n.shape[1]
    couple = np.zeros((3, n))
    px = np.zeros(n)
    py = np.zeros(n)
    q = np.zeros((3, n))
    for i in range(3):
        for k in range(n):
            extra_n[i, k] = 0.0
    for f in range(geom.shape[0]):
        a = act[fibre_element[f]]
        if a <= 0.0:
            continue
        for k in range(n):
            px[k] = ws[W_RAD, k] * geom[f, G_OX, k]
            py[k] = ws[W_RAD, k] * geom[f, G_OY, k]
            q[0, k] = 0.0
            q[1, k] = 0.0
            q[2, k] = 0.0
        for j in range(n - 1):
            ax = 0.5 * (px[j] + px[j + 1])
            ay = 0.5 * (py[j] + py[j + 1])
            dvor = prm[P_REST_VOR, j] * ws[W_VDIL, j]
            vx = -ws[W_KAPPA + 2, j] * ay + (px[j + 1] - px[j]) / dvor
            vy = ws[W_KAPPA + 2, j] * ax + (py[j + 1] - py[j]) / dvor
            vz = ws[W_KAPPA + 0, j] * ay - ws[W_KAPPA + 1, j] * ax
            q[0, j] += 0.5 * vx
            q[1, j] += 0.5 * vy
            q[2, j] += 0.5 * vz
            q[0, j + 1] += 0.5 * vx
            q[1, j + 1] += 0.5 * vy
            q[2, j + 1] += 0.5 * vz
        for k in range(n):
            ex = ws[W_SIGMA + 0, k] + q[0, k]
            ey = ws[W_SIGMA + 1, k] + q[1, k]
            ez = ws[W_SIGMA + 2, k] + 1.0 + q[2, k]
            lam = np.sqrt(ex * ex + ey * ey + ez * ez)
            h = hill_force_length(lam * geom[f, G_INV_LAM0, k])
            fl = a * geom[f, G_FMAX, k] * h / ws[W_DIL, k] / lam
            extra_n[0, k] += fl * ex
            extra_n[1, k] += fl * ey
            extra_n[2, k] += fl * ez
            couple[0, k] += py[k] * (fl * ez)
            couple[1, k] -= px[k] * (fl * ez)
            couple[2, k] += px[k] * (fl * ey) - py[k] * (fl * ex)
    a_tm = act[TM_ELEMENT]
    if a_tm > 0.0:
        for k in range(n):
            sx = ws[W_SIGMA + 0, k]
            sy = ws[W_SIGMA + 1, k]
            sz = ws[W_SIGMA + 2, k] + 1.0
            lam = np.sqrt(sx * sx + sy * sy + sz * sz)
            fl = a_tm * tm_fmax[k] / ws[W_DIL, k] * hill_force_length(1.0 / np.sqrt(lam)) / lam
            extra_n[0, k] -= fl * sx
            extra_n[1, k] -= fl * sy
            extra_n[2, k] -= fl * sz
    for k in range(n):
        for i in range(3):
            extra_n[i, k] *= ws[W_DIL, k]
    for j in range(n - 1):
        eps = ws[W_VDIL, j]
        for i in range(3):
            extra_tau[i, j] = (0.5 * (couple[i, j] + couple[i, j + 1])) * (eps * eps * eps)


@njit(**_JIT)
def _drag_arm(v, ws, half_rho_cn, half_rho_ct, ext_f):
    """Morison drag of one arm's elements, half on each node."""
    n = v.shape[1] - 1
    for k in range(n):
        vx = 0.5 * (v[0, k] + v[0, k + 1])
        vy = 0.5 * (v[1, k] + v[1, k + 1])
        vz = 0.5 * (v[2, k] + v[2, k + 1])
        tx = ws[W_TAN + 0, k]
        ty = ws[W_TAN + 1, k]
        tz = ws[W_TAN + 2, k]
        vt = vx * tx + vy * ty + vz * tz
        nx = vx - vt * tx
        ny = vy - vt * ty
        nz = vz - vt * tz
        vn = np.sqrt(nx * nx + ny * ny + nz * nz)
        d_l = 2.0 * ws[W_RAD, k] * ws[W_LEN, k]
        cn = -half_rho_cn * d_l * vn
        ct = -half_rho_ct * d_l * abs(vt)
        fx = 0.5 * (cn * nx + ct * vt * tx)
        fy = 0.5 * (cn * ny + ct * vt * ty)
        fz = 0.5 * (cn * nz + ct * vt * tz)
        ext_f[0, k] += fx
        ext_f[1, k] += fy
        ext_f[2, k] += fz
        ext_f[0, k + 1] += fx
        ext_f[1, k + 1] += fy
        ext_f[2, k + 1] += fz


@njit(**_JIT)
def _suckers_arm(x, Q, ws, lengths, a_p, a_m, capture_m, adhesion, damping, ext_f, ext_t, grip):
    """Adhesion of one arm at the ventral surface (with its moment) and its grip
    coefficients; elements out of the groups or of capture skipped."""
    n = Q.shape[2]
    for k in range(n):
        grip[k] = 0.0
    if a_p <= 0.0 and a_m <= 0.0:
        return
    for k in range(n):
        lg = a_p * lengths[0, k] + a_m * lengths[1, k]
        if lg <= 0.0:
            continue
        r = ws[W_RAD, k]
        h = 0.5 * (x[2, k] + x[2, k + 1]) + r * Q[0, 2, k]
        cap = (capture_m - h) / capture_m
        if cap <= 0.0:
            continue
        if cap > 1.0:
            cap = 1.0
        w = cap * lg
        fz = -adhesion * w
        ext_f[2, k] += 0.5 * fz
        ext_f[2, k + 1] += 0.5 * fz
        # Q ((r d1) x F) for F = (0, 0, fz)
        f2 = Q[1, 0, k] * 0.0 + Q[1, 1, k] * 0.0 + Q[1, 2, k] * fz
        f3 = Q[2, 0, k] * 0.0 + Q[2, 1, k] * 0.0 + Q[2, 2, k] * fz
        ext_t[1, k] -= r * f3
        ext_t[2, k] += r * f2
        grip[k] = damping * w


@njit(**_JIT)
def _grip_arm(v, w, Q, prm, ws, grip, dt):
    """Implicit grip of one arm, node by node; each gripping element turned by the
    moment of its share of its two nodes' forces."""
    n = grip.shape[0]
    any_grip = False
    for k in range(n):
        if grip[k] > 0.0:
            any_grip = True
    if not any_grip:
        return
    inv_dt = 1.0 / dt
    prev_fx = 0.0
    prev_fy = 0.0
    for i in range(n + 1):
        b = 0.0
        if i > 0:
            b += 0.5 * grip[i - 1]
        if i < n:
            b += 0.5 * grip[i]
        fx = 0.0
        fy = 0.0
        if b > 0.0:
            m = prm[P_MASS, i]
            keep = 1.0 / (1.0 + dt * b / m)
            vx = v[0, i] * keep
            vy = v[1, i] * keep
            fx = m * (vx - v[0, i]) * inv_dt
            fy = m * (vy - v[1, i]) * inv_dt
            v[0, i] = vx
            v[1, i] = vy
        if i > 0 and grip[i - 1] > 0.0:
            k = i - 1
            bl = 0.0 if k == 0 else 0.5 * grip[k - 1]
            bl += 0.5 * grip[k]
            br = 0.5 * grip[k]
            if k + 1 < n:
                br += 0.5 * grip[k + 1]
            sl = 0.5 * grip[k] / bl
            sr = 0.5 * grip[k] / br
            ex = sl * prev_fx + sr * fx
            ey = sl * prev_fy + sr * fy
            r = ws[W_RAD, k]
            f2 = Q[1, 0, k] * ex + Q[1, 1, k] * ey
            f3 = Q[2, 0, k] * ex + Q[2, 1, k] * ey
            e = ws[W_DIL, k]
            w[1, k] += dt * (prm[P_JINV + 1, k] * (-r * f3)) * e
            w[2, k] += dt * (prm[P_JINV + 2, k] * (r * f2)) * e
        prev_fx = fx
        prev_fy = fy


def _joint_arm(sx, sv, sQ, sw, sf, st, attach, x, v, Q, w, ext_f, ext_t, joint, zero_joint,
               rest_rot):
    """The arm-body joint of one arm: the offset spring between the attachment point on
    the sphere and the base node (its moment turning the body), then the engine's
    ``fixed_joint`` of zero translational constants between the body and the base."""
    k, nu = joint[0], joint[1]
    r0 = sQ[0, 0] * attach[0] + sQ[1, 0] * attach[1] + sQ[2, 0] * attach[2]
    r1 = sQ[0, 1] * attach[0] + sQ[1, 1] * attach[1] + sQ[2, 1] * attach[2]
    r2 = sQ[0, 2] * attach[0] + sQ[1, 2] * attach[1] + sQ[2, 2] * attach[2]
    wx = sQ[0, 0] * sw[0] + sQ[1, 0] * sw[1] + sQ[2, 0] * sw[2]
    wy = sQ[0, 1] * sw[0] + sQ[1, 1] * sw[1] + sQ[2, 1] * sw[2]
    wz = sQ[0, 2] * sw[0] + sQ[1, 2] * sw[1] + sQ[2, 2] * sw[2]
    pv = (sv[0] + wy * r2 - wz * r1, sv[1] + wz * r0 - wx * r2, sv[2] + wx * r1 - wy * r0)
    p = (sx[0] + r0, sx[1] + r1, sx[2] + r2)
    f = [k * (x[i, 0] - p[i]) + nu * (v[i, 0] - pv[i]) for i in range(3)]
    for i in range(3):
        sf[i] += f[i]
        ext_f[i, 0] -= f[i]
    c = (r1 * f[2] - r2 * f[1], r2 * f[0] - r0 * f[2], r0 * f[1] - r1 * f[0])
    for i in range(3):
        st[i] += sQ[i, 0] * c[0] + sQ[i, 1] * c[1] + sQ[i, 2] * c[2]
    fixed_joint(sx, sv, sQ, sw, sf, st, x[:, 0], v[:, 0], Q[:, :, 0], w[:, 0], ext_f[:, 0],
                ext_t[:, 0], zero_joint, rest_rot)


# --- random 8-arm chunks ----------------------------------------------------------------


def _same_bits(a, b, what):
    """a and b hold the same float64 values, sign of zero included (NaN as NaN)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    assert a.shape == b.shape, what
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    assert np.array_equal(nan_a, nan_b), f"{what}: NaN in different places"
    same = a.view(np.uint64) == b.view(np.uint64)
    bad = ~(same | nan_a)
    assert not bad.any(), (f"{what}: {int(bad.sum())} of {a.size} values differ, first at "
                           f"{np.argwhere(bad)[0]}: {a[bad][0]!r} vs {b[bad][0]!r}")


def _rotations(rng, n, scale):
    """n random rotation matrices of angle ~ scale [rad] (Rodrigues)."""
    out = np.empty((n, 3, 3))
    for i in range(n):
        a = rng.normal(size=3)
        th = scale * np.linalg.norm(a)
        a /= np.linalg.norm(a)
        kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        out[i] = np.eye(3) + np.sin(th) * kx + (1.0 - np.cos(th)) * kx @ kx
    return out


class Chunk:
    """One candidate's 8 arms at a random deformed state, in both layouts: the lanes
    (``xl`` (3, (n+1) L) ...) and per arm (``arm(m)`` the arm's columns, copied)."""

    def __init__(self, preset: str, seed: int):
        rng = np.random.default_rng(seed)
        self.model = model = build_model(get_preset(preset))
        self.na = na = len(model.rods)
        self.n = n = model.n
        self.L, self.ne = np.uint64(na), np.uint64(n)
        nnl = (n + 1) * na
        s = np.linspace(0.0, 1.0, n + 1)
        x = np.stack([rod.position for rod in model.rods])
        Q = np.stack([rod.directors for rod in model.rods])
        for m in range(na):
            # bend up or down by a few mm, stretch or squeeze a few %, noise
            x[m, 2] += rng.normal(scale=4e-3) * s**2
            x[m] *= 1.0 + rng.normal(scale=0.03)
            x[m] += rng.normal(scale=3e-4, size=x[m].shape)
            Q[m] = np.einsum("kij,jlk->ilk", _rotations(rng, n, 0.15), Q[m])
        self.x, self.Q = x, Q
        v = rng.normal(scale=0.05, size=x.shape)
        w = rng.normal(scale=2.0, size=(na, 3, n))
        self.xl, self.vl = np.zeros((3, nnl)), np.zeros((3, nnl))
        self.ql, self.wl = np.zeros((9, nnl)), np.zeros((3, nnl))
        RK.to_chunk(np.ascontiguousarray(x), self.xl, na)
        RK.to_chunk(v, self.vl, na)
        RK.to_chunk(np.ascontiguousarray(Q.reshape(na, 9, n)), self.ql, na)
        RK.to_chunk(w, self.wl, na)
        self.prml = np.empty((model.prm.shape[0], nnl))
        for r in range(model.prm.shape[0]):
            self.prml[r] = np.repeat(model.prm[r], na)
        self.wsl = np.zeros((N_WS, nnl))
        RK.update_geometry(self.xl, self.ql, self.prml, self.wsl, self.L, self.ne)
        self.rng = rng

    def cols(self, m, count):
        return slice(m, m + count * self.na, self.na)

    def arm(self, m):
        """Arm m's x, v (3, n+1), Q (3, 3, n), w (3, n), prm, ws (·, n+1): copies."""
        n, c = self.n, self.cols
        q = self.ql[:, c(m, n)].reshape(3, 3, n).copy()
        return (self.xl[:, c(m, n + 1)].copy(), self.vl[:, c(m, n + 1)].copy(), q,
                self.wl[:, c(m, n)].copy(), self.prml[:, c(m, n + 1)].copy(),
                self.wsl[:, c(m, n + 1)].copy())

    def loads(self, scale):
        """Random loads already present, (3, (n+1) L), and their per-arm columns."""
        return self.rng.normal(scale=scale, size=(3, (self.n + 1) * self.na))

    def activations(self, off_arms=(2, 5), off_elements=(3,)):
        """(8, 9) activations in [0, 1]: a quarter of the entries 0, the listed arms
        entirely off, the listed muscle elements off in every arm."""
        act = self.rng.uniform(0.05, 1.0, size=(self.na, 9))
        act[self.rng.uniform(size=act.shape) < 0.25] = 0.0
        act[list(off_arms)] = 0.0
        act[:, list(off_elements)] = 0.0
        return act


SEEDS = (1, 2, 3)


@pytest.fixture(scope="module", params=[("medium40", s) for s in SEEDS] + [("fast", 4)],
                ids=lambda p: f"{p[0]}-{p[1]}")
def chunk(request):
    return Chunk(*request.param)


def test_muscles(chunk):
    model, na, n = chunk.model, chunk.na, chunk.n
    act = chunk.activations()
    act[0, :7] = 1.0  # every fibre on in one arm
    geoml, tml = lanes_geometry(model.geom, model.tm_fmax, na)
    nnl = (n + 1) * na
    exn, ext = np.zeros((3, nnl)), np.zeros((3, nnl))
    muscle_loads_lanes(chunk.wsl, chunk.prml, geoml, model.fibre_element, tml, act,
                       np.zeros((ML_ROWS, nnl)), exn, ext, chunk.L, chunk.ne)
    assert np.abs(exn).max() > 0.0 and np.abs(ext).max() > 0.0
    for m in range(na):
        _, _, _, _, prm, ws = chunk.arm(m)
        rn, rt = np.zeros((3, n)), np.zeros((3, n - 1))
        _muscle_loads_arm(ws, prm, model.geom, model.fibre_element, model.tm_fmax, act[m], rn,
                          rt)
        _same_bits(exn[:, chunk.cols(m, n)], rn, f"muscle force, arm {m}")
        _same_bits(ext[:, chunk.cols(m, n - 1)], rt, f"muscle couple, arm {m}")


def test_muscles_at_rest_and_all_off(chunk):
    """Activations all zero (the rest phase): both outputs written as exact +0.0."""
    na, n = chunk.na, chunk.n
    model = chunk.model
    geoml, tml = lanes_geometry(model.geom, model.tm_fmax, na)
    nnl = (n + 1) * na
    exn, ext = np.full((3, nnl), 7.0), np.full((3, nnl), 7.0)
    muscle_loads_lanes(chunk.wsl, chunk.prml, geoml, model.fibre_element, tml,
                       np.zeros((na, 9)), np.zeros((ML_ROWS, nnl)), exn, ext, chunk.L, chunk.ne)
    _same_bits(exn[:, : n * na], np.zeros((3, n * na)), "muscle force")
    _same_bits(ext[:, : (n - 1) * na], np.zeros((3, (n - 1) * na)), "muscle couple")


def test_drag(chunk):
    na, n = chunk.na, chunk.n
    cst = chunk.model.cst
    f = chunk.loads(1e-3)
    ref = f.copy()
    arm_drag_lanes(chunk.vl, chunk.wsl, cst[LP.K_DRAG_N], cst[LP.K_DRAG_T], f,
                   np.zeros((3, (n + 1) * na)), chunk.L, chunk.ne)
    for m in range(na):
        _, v, _, _, _, ws = chunk.arm(m)
        fm = ref[:, chunk.cols(m, n + 1)].copy()
        _drag_arm(v, ws, cst[LP.K_DRAG_N], cst[LP.K_DRAG_T], fm)
        _same_bits(f[:, chunk.cols(m, n + 1)], fm, f"drag, arm {m}")


def _lanes_lengths(chunk):
    lengths = chunk.model.sucker_len
    out = np.zeros((2, (chunk.n + 1) * chunk.na))
    for r in range(2):
        out[r, : chunk.n * chunk.na] = np.repeat(lengths[r], chunk.na)
    return out


def _suckers(chunk, act):
    """(ext_f, ext_t, grip) after sucker_loads_lanes on random loads, and the start."""
    cst = chunk.model.cst
    nnl = (chunk.n + 1) * chunk.na
    f, t = chunk.loads(1e-3), chunk.loads(1e-5)
    f0, t0 = f.copy(), t.copy()
    grip = np.full(nnl, 7.0)
    sucker_loads_lanes(chunk.xl, chunk.ql, chunk.wsl, _lanes_lengths(chunk), act,
                       cst[LP.K_CAPTURE], cst[LP.K_ADHESION], cst[LP.K_SUCKER_DAMP], f, t, grip,
                       np.zeros((SL_ROWS, nnl)), chunk.L, chunk.ne)
    return f, t, grip, f0, t0


@pytest.mark.parametrize("idle", [False, True])
def test_suckers(chunk, idle):
    """Random activations (some arms off), or every sucker off (the rest phase)."""
    na, n = chunk.na, chunk.n
    cst = chunk.model.cst
    act = chunk.activations()
    if idle:
        act[:, 7:] = 0.0
    f, t, grip, f0, t0 = _suckers(chunk, act)
    if not idle:
        assert (grip[: n * na] > 0.0).sum() >= 8  # some elements hold
        assert (grip[: n * na] == 0.0).sum() >= 8  # others do not
    for m in range(na):
        x, _, Q, _, _, ws = chunk.arm(m)
        fm = f0[:, chunk.cols(m, n + 1)].copy()
        tm = t0[:, chunk.cols(m, n)].copy()
        gm = np.full(n, 7.0)
        _suckers_arm(x, Q, ws, chunk.model.sucker_len, act[m, 7], act[m, 8], cst[LP.K_CAPTURE],
                     cst[LP.K_ADHESION], cst[LP.K_SUCKER_DAMP], fm, tm, gm)
        _same_bits(f[:, chunk.cols(m, n + 1)], fm, f"sucker force, arm {m}")
        _same_bits(t[:, chunk.cols(m, n)], tm, f"sucker torque, arm {m}")
        _same_bits(grip[chunk.cols(m, n)], gm, f"grip coefficient, arm {m}")


def test_grip(chunk):
    na, n = chunk.na, chunk.n
    act = chunk.activations()
    _, _, grip, _, _ = _suckers(chunk, act)
    dt = chunk.model.cst[LP.K_DT]
    vl, wl = chunk.vl.copy(), chunk.wl.copy()
    sucker_grip_lanes(vl, wl, chunk.ql, chunk.prml, chunk.wsl, grip, dt,
                      np.zeros((SL_ROWS, (n + 1) * na)), chunk.L, chunk.ne)
    assert not np.array_equal(vl, chunk.vl) and not np.array_equal(wl, chunk.wl)
    for m in range(na):
        _, v, Q, w, prm, ws = chunk.arm(m)
        _grip_arm(v, w, Q, prm, ws, grip[chunk.cols(m, n)].copy(), dt)
        _same_bits(vl[:, chunk.cols(m, n + 1)], v, f"gripped velocity, arm {m}")
        _same_bits(wl[:, chunk.cols(m, n)], w, f"gripped rate, arm {m}")


def test_joints(chunk):
    model, na, n = chunk.model, chunk.na, chunk.n
    rng = chunk.rng
    body = [model.body_rest + rng.normal(scale=1e-3, size=3), rng.normal(scale=0.02, size=3),
            _rotations(rng, 1, 0.1)[0], rng.normal(scale=0.5, size=3),
            rng.normal(scale=1e-2, size=3), rng.normal(scale=1e-4, size=3)]
    f, t = chunk.loads(1e-3), chunk.loads(1e-5)
    lanes_body = [a.copy() for a in body]
    fl, tl = f.copy(), t.copy()
    for m in range(na):
        arm_body_joint_lane(*lanes_body, model.attach, chunk.xl, chunk.vl, chunk.ql, chunk.wl,
                            fl, tl, model.joint, model.zero_joint, model.rest_rot, m)
    for m in range(na):
        x, v, Q, w, _, _ = chunk.arm(m)
        fm = f[:, chunk.cols(m, n + 1)].copy()
        tm = t[:, chunk.cols(m, n)].copy()
        _joint_arm(*body, model.attach[m], x, v, Q, w, fm, tm, model.joint, model.zero_joint,
                   model.rest_rot[m])
        _same_bits(fl[:, chunk.cols(m, n + 1)], fm, f"joint force, arm {m}")
        _same_bits(tl[:, chunk.cols(m, n)], tm, f"joint torque, arm {m}")
    for i, name in ((4, "body force"), (5, "body torque")):
        _same_bits(lanes_body[i], body[i], name)


# --- arm-arm contact -----------------------------------------------------------------


def _crossing(chunk, m1, m2, seed, apart=0.0):
    """Arms m1 and m2 of the chunk laid across each other near their middles (their
    distal parts touch over several element pairs), ``apart`` [m] lifting m2."""
    rng = np.random.default_rng(seed)
    n = chunk.n
    xl = chunk.xl.copy()
    s = np.linspace(0.0, 0.2, n + 1)
    mid = 0.1
    c1 = chunk.cols(m1, n + 1)
    c2 = chunk.cols(m2, n + 1)
    xl[0, c1], xl[1, c1], xl[2, c1] = s - mid, 0.0 * s, 0.004 + 0.0 * s
    xl[0, c2], xl[1, c2], xl[2, c2] = 0.0 * s, s - mid, 0.004 + apart + 0.0 * s
    xl[:, c1] += rng.normal(scale=1e-3, size=(3, n + 1))
    xl[:, c2] += rng.normal(scale=1e-3, size=(3, n + 1))
    wsl = np.zeros_like(chunk.wsl)
    RK.update_geometry(xl, chunk.ql, chunk.prml, wsl, chunk.L, chunk.ne)
    return xl, wsl


@pytest.mark.parametrize("apart", [0.0, 0.05])
def test_arm_contact(chunk, apart):
    """Two arms laid across each other (or 5 cm apart), each cut to a random run of
    elements, as the loop cuts them; against the engine's rod-major kernel on the
    arms' columns copied out. The crossing reaches the contact force (the loads
    change); far apart they do not."""
    n, na = chunk.n, chunk.na
    cst = chunk.model.cst
    k_c, nu_c = cst[LP.K_ARM_K], cst[LP.K_ARM_NU]
    rng = np.random.default_rng(11)
    touched = 0
    for trial in range(6):
        m1, m2 = (0, 3) if trial % 2 == 0 else (5, 1)
        xl, wsl = _crossing(chunk, m1, m2, trial, apart)
        if trial < 2:  # the whole arms
            i0, i1, j0, j1 = 0, n - 1, 0, n - 1
        elif trial < 4:  # random runs around the crossing
            i0, j0 = (int(rng.integers(0, n // 3)) for _ in range(2))
            i1, j1 = (int(rng.integers(2 * n // 3, n)) for _ in range(2))
        else:  # runs that end (arm 1) and start (arm 2) at the crossing's elements
            i0, i1 = int(rng.integers(0, n // 3)), n // 2
            j0, j1 = n // 2 - 1, int(rng.integers(2 * n // 3, n))
        n1, n2 = i1 - i0 + 1, j1 - j0 + 1
        int_f = chunk.loads(1e-2)
        ext_f = chunk.loads(1e-2)
        ref = ext_f.copy()
        rod_rod_contact_lanes(xl, chunk.vl, int_f, ext_f, wsl, m1 + i0 * na, n1, m2 + j0 * na, n2,
                              na, k_c, nu_c)
        a = slice(m1 + i0 * na, m1 + (i1 + 2) * na, na)
        b = slice(m2 + j0 * na, m2 + (j1 + 2) * na, na)
        f1, f2 = ref[:, a].copy(), ref[:, b].copy()
        rod_rod_contact(xl[:, a].copy(), chunk.vl[:, a].copy(), int_f[:, a].copy(), f1,
                        wsl[:, a].copy(), xl[:, b].copy(), chunk.vl[:, b].copy(),
                        int_f[:, b].copy(), f2, wsl[:, b].copy(), k_c, nu_c)
        expected = ref.copy()
        expected[:, a] = f1
        expected[:, b] = f2
        _same_bits(ext_f, expected, f"contact loads, trial {trial}")
        touched += not np.array_equal(ext_f, ref)
    if apart == 0.0:
        assert touched == 6
    else:
        assert touched == 0


def test_contact_pruning_is_conservative_and_tight():
    """``_beyond_reach`` (the row and column pruning of ``rod_rod_contact_lanes``)
    says "beyond" only where the kernel's own pre-test would reject every pair: the
    box's nearest point, at the reach, fails the squared-distance test; and it does
    prune what is 1e-6 beyond the reach (not less, a margin of 1e-9). Never for a
    non-finite point or reach. (With the margin set to 0.5, pruning pairs at 0.8 of
    the reach, this fails.)"""
    from sim.rod.rod_contact import _FAR, _beyond_reach

    rng = np.random.default_rng(3)
    for _ in range(2000):
        lo = rng.normal(scale=0.05, size=3)
        hi = lo + rng.uniform(0.0, 0.05, size=3)
        box = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
        reach = float(rng.uniform(1e-4, 2e-2))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        near = np.clip(lo + rng.uniform(size=3) * (hi - lo), lo, hi)
        for scale in (0.8, 1.0 - 1e-6, 1.0 + 1e-6, 1.3, 3.0):
            p = near + u * reach * scale
            q = np.clip(p, lo, hi)  # the nearest point of the box
            d = p - q
            gap = float(np.sqrt(d @ d))
            beyond = _beyond_reach(p[0], p[1], p[2], reach, box)
            if beyond:
                dist2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                assert dist2 > (reach * reach) * _FAR
            if gap > reach * (1.0 + 1e-6):
                assert beyond
            if gap < reach:
                assert not beyond
    box = (0.0, 1.0, 0.0, 1.0, 0.0, 1.0)
    for bad in (np.nan, np.inf):
        assert not _beyond_reach(bad, 5.0, 5.0, 0.1, box)
        assert not _beyond_reach(5.0, 5.0, 5.0, bad, box)


def test_arm_contact_with_a_nan_node(chunk):
    """A NaN node in one arm: nothing is pruned on its account, the loads come out as
    the rod-major kernel's (NaN where it puts NaN)."""
    n, na = chunk.n, chunk.na
    cst = chunk.model.cst
    xl, wsl = _crossing(chunk, 0, 3, 5)
    xl[1, 3 + 7 * na] = np.nan
    RK.update_geometry(xl, chunk.ql, chunk.prml, wsl, chunk.L, chunk.ne)
    int_f, ext_f = chunk.loads(1e-2), chunk.loads(1e-2)
    ref = ext_f.copy()
    rod_rod_contact_lanes(xl, chunk.vl, int_f, ext_f, wsl, 0, n, 3, n, na, cst[LP.K_ARM_K],
                          cst[LP.K_ARM_NU])
    a, b = slice(0, None, na), slice(3, None, na)
    f1, f2 = ref[:, a].copy(), ref[:, b].copy()
    rod_rod_contact(xl[:, a].copy(), chunk.vl[:, a].copy(), int_f[:, a].copy(), f1,
                    wsl[:, a].copy(), xl[:, b].copy(), chunk.vl[:, b].copy(), int_f[:, b].copy(),
                    f2, wsl[:, b].copy(), cst[LP.K_ARM_K], cst[LP.K_ARM_NU])
    expected = ref.copy()
    expected[:, a], expected[:, b] = f1, f2
    assert np.isnan(ext_f).any()
    _same_bits(ext_f, expected, "contact loads with a NaN node")


def test_fill_lanes_puts_each_rods_value_on_its_whole_lane_and_refuses_a_short_act():
    """``fill_lanes`` writes act[m, el] on every column k L + m of lane m; an
    ``act`` with fewer than L rows is refused. Checked to fail: with the
    row-count check removed, the 7-row call returns and lane 7 keeps the 99.0
    it held before."""
    from sim.rod.layout import fill_lanes

    @njit(cache=False)
    def call(a, act, L, n):
        fill_lanes(a, 0, act, 1, L, n)

    L, nel = 8, 5
    act = np.arange(L * 3, dtype=np.float64).reshape(L, 3)
    a = np.full((2, L * nel), 99.0)
    call(a, act, L, L * nel)
    assert np.array_equal(a[0], np.tile(act[:, 1], nel))
    assert np.all(a[1] == 99.0)
    with pytest.raises(ValueError, match="one row per lane"):
        call(np.full((2, L * nel), 99.0), act[:7], L, L * nel)
