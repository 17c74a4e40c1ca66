"""Suckers: capture-distance adhesion and tangential damping (our model).

The paper (Fig. 2g) says only: "within the capture distance, sucker adhesion
attracts the arm to the floor while tangential damping suppresses slip".
No public model exists, so ours is (all constants in the preset, ours):

* Two groups per arm on the ventral side (director d1): proximal S_p and
  mid-arm S_m over fixed arc-length ranges; each element carries the length
  of its overlap with a group [m].
* The ventral surface point of element k is ``x_v = x_mid + r d1`` and its
  height ``h = z_mid + r d1_z`` (the suckers face the floor only when d1
  points down, so a twisted arm lets go). Capture weight
  ``c = clip((d_c - h) / d_c, 0, 1)``: full at contact, falling linearly to
  zero at the capture distance d_c, so the force is continuous.
* Adhesion: a downward force ``nu q c l_g`` (q [N/m] per unit length at full
  activation) applied at the ventral surface point, so it carries its moment
  ``(r d1) × F`` about the centreline. Added before the floor contact, it
  raises the normal load the floor reacts to, and with it the Coulomb friction.
* Tangential damping: a viscous grip ``F = -b v_h`` on the horizontal
  velocity with ``b = nu beta c l_g`` [N s/m], integrated **implicitly**
  (backward Euler) after the kick: the gripped nodes' horizontal velocity
  becomes ``v* / (1 + dt b / m)``, where ``v*`` already carries every other
  force of the step. Under a steady tangential load F the slip speed is then
  exactly ``F / b`` at every time step (the same physical law at every dt;
  an explicit damper is unstable for ``b dt / m > 2``, and the former
  one-step exponential saturated at ``m / dt``, so the grip depended on dt).
  The force so applied, ``m (v - v*) / dt``, acts at the ventral surface:
  its moment ``(r d1) × F`` is given to the element's angular velocity in
  the same step.
Each element's force is split equally between its two nodes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.octopus.presets import OctopusPreset
from sim.rod.layout import P_JINV, P_MASS, W_DIL, W_RAD, fill_lanes


def sucker_lengths(preset: OctopusPreset) -> np.ndarray:
    """(2, n) overlap of each element with the S_p and S_m ranges [m]."""
    n = preset.n_elements
    L = preset.arm_length_m
    edges = np.linspace(0.0, L, n + 1)
    out = np.zeros((2, n))
    for g, (a, b) in enumerate((preset.sp_range, preset.sm_range)):
        if not 0.0 <= a < b <= 1.0:
            raise ValueError(f"sucker range must satisfy 0 <= start < end <= 1, got {(a, b)}")
        lo = np.maximum(edges[:-1], a * L)
        hi = np.minimum(edges[1:], b * L)
        out[g] = np.clip(hi - lo, 0.0, None)
    return out


@njit(cache=True, error_model="numpy")
def sucker_grip_ventral(v, w, Q, prm, ws, grip, dt):
    """Implicit grip on the velocity of the point where its force acts (a
    preset variant, ``sucker_grip_ventral``; the default is :func:`sucker_grip_lanes`).

    Element by element (in order, each solve with the others' results), the
    horizontal velocity of the ventral surface point
    ``u = (v_k + v_k+1)/2 + r (w3 d2 - w2 d3)`` (centre-line velocity plus
    omega x r d1) is damped by ``F = -b u`` in backward Euler: with the
    point's mobility under a horizontal force at it,
    ``G = (1/m_k + 1/m_k+1)/4 I + e r² (J3^-1 d2 d2^T + J2^-1 d3 d3^T)``
    (the force split equally between the nodes, its moment (r d1) x F on
    the element), ``u_new = (I + dt b G_hh)^-1 u_h`` and F = -b u_new, which
    is then applied to the nodes and, by its moment, to the element. Each
    element's step removes kinetic energy (an implicit damper on the point
    it acts at), so the grip is dissipative whatever the element's roll.
    """
    n = grip.shape[0]
    for k in range(n):
        b = grip[k]
        if b <= 0.0:
            continue
        r = ws[W_RAD, k]
        e = ws[W_DIL, k]
        j2 = prm[P_JINV + 1, k]
        j3 = prm[P_JINV + 2, k]
        # horizontal lab components of d2, d3 (rows of Q)
        d2x, d2y = Q[1, 0, k], Q[1, 1, k]
        d3x, d3y = Q[2, 0, k], Q[2, 1, k]
        ux = 0.5 * (v[0, k] + v[0, k + 1]) + r * (w[2, k] * d2x - w[1, k] * d3x)
        uy = 0.5 * (v[1, k] + v[1, k + 1]) + r * (w[2, k] * d2y - w[1, k] * d3y)
        mt = 0.25 * (1.0 / prm[P_MASS, k] + 1.0 / prm[P_MASS, k + 1])
        rot = e * r * r
        gxx = mt + rot * (j3 * d2x * d2x + j2 * d3x * d3x)
        gyy = mt + rot * (j3 * d2y * d2y + j2 * d3y * d3y)
        gxy = rot * (j3 * d2x * d2y + j2 * d3x * d3y)
        c = dt * b
        axx = 1.0 + c * gxx
        ayy = 1.0 + c * gyy
        axy = c * gxy
        det = axx * ayy - axy * axy
        nx = (ayy * ux - axy * uy) / det
        ny = (axx * uy - axy * ux) / det
        fx = -b * nx
        fy = -b * ny
        dv0 = 0.5 * dt * fx
        dv1 = 0.5 * dt * fy
        v[0, k] += dv0 / prm[P_MASS, k]
        v[1, k] += dv1 / prm[P_MASS, k]
        v[0, k + 1] += dv0 / prm[P_MASS, k + 1]
        v[1, k + 1] += dv1 / prm[P_MASS, k + 1]
        f2 = d2x * fx + d2y * fy
        f3 = d3x * fx + d3y * fy
        w[1, k] += dt * j2 * (-r * f3) * e
        w[2, k] += dt * j3 * (r * f2) * e


#: rows of the suckers' lanes scratch (SL_ROWS, (n+1) L)
SL_AP = 0  # S_p activation of each lane's arm [-]
SL_AM = 1  # S_m activation [-]
SL_FZ = 2  # half the element's adhesion force, 0.5 fz [N] (where it holds)
SL_ON = 3  # 1.0 where the element holds (adhesion applied), else 0.0
SL_FX = 4  # 2 rows: the grip's node force (x, y) [N] (0.0 where the node is not gripped)
SL_ROWS = 6


@njit(cache=True, error_model="numpy")
def sucker_loads_lanes(xl, ql, wsl, lengthsl, act, capture_m, adhesion_n_m, damping_ns_m2,
                       ext_f, ext_t, grip, scratch, L, ne):
    """Adhesion of the L arms of a chunk at once (added to ext_f, ext_t) and their grip
    coefficients (lanes layout: column k L + m for node or element k of arm m;
    L = 1: one arm in PyElastica's layout).

    xl (3, ·) [m]; ql (9, ·) the directors' rows; wsl the workspace (radius of
    this step); lengthsl (2, ≥ ne L) the S_p and S_m overlaps on the lanes [m],
    the same for every arm (lane 0's decide which elements are visited);
    act (L, 9): entries 7, 8 are S_p, S_m (times the suction scale);
    capture_m [m], adhesion_n_m [N/m], damping_ns_m2 [N s/m²]; ext_f [N, lab]
    and ext_t [N m, material frame] updated; grip (≥ ne L,) the element
    damping b [N s/m], written (0.0 where the element does not grip); scratch
    (SL_ROWS, ≥ (ne + 1) L); L, ne np.uint64. The floor is the plane z = 0.
    Each arm performs the operations of the arm-by-arm loop over its elements
    (tests/sim/test_octopus_lanes.py holds the bits to one): an element with
    lg = a_p l_p + a_m l_m <= 0 or out of capture is skipped; else the force
    fz = -q c lg (c the capture weight) goes half to each node (node k takes
    element k-1's half, then k's) and its moment (r d1) × F to the element.
    Where an element is skipped the loads keep their value (a select of the
    old value, not an added zero). An arm with both activations <= 0 is
    skipped there as a whole: here each of its elements has lg <= 0 (the
    overlaps are >= 0), the same. Only the
    elements from the first to the last that overlap a group are visited
    (elsewhere lg = 0), unless an activation is not finite."""
    nel = ne * L
    # every arm with both activations <= 0 is skipped arm by arm: only the grip
    # is written (0.0)
    idle = True
    for m in range(act.shape[0]):
        if not (act[m, 7] <= 0.0 and act[m, 8] <= 0.0):
            idle = False
    if idle:
        for j in range(nel):
            grip[j] = 0.0
        return
    # the elements that overlap a group (the others have lg = 0: never on, grip 0),
    # unless an activation is not finite (then lg is NaN there, as arm by arm)
    k0 = ne
    k1 = np.uint64(0)
    for k in range(ne):
        if lengthsl[0, k * L] != 0.0 or lengthsl[1, k * L] != 0.0:
            k0 = min(k0, k)
            k1 = k + np.uint64(1)
    for m in range(act.shape[0]):
        if not (np.isfinite(act[m, 7]) and np.isfinite(act[m, 8])):
            k0 = np.uint64(0)
            k1 = ne
    if k1 <= k0:
        k0 = np.uint64(0)
        k1 = np.uint64(0)
    j0 = k0 * L
    j1 = k1 * L
    for j in range(j0):
        grip[j] = 0.0
    for j in range(j1, nel):
        grip[j] = 0.0
    fill_lanes(scratch, SL_AP, act, 7, L, nel)
    fill_lanes(scratch, SL_AM, act, 8, L, nel)
    for j in range(j0, j1):
        lg = scratch[SL_AP, j] * lengthsl[0, j] + scratch[SL_AM, j] * lengthsl[1, j]
        r = wsl[W_RAD, j]
        h = 0.5 * (xl[2, j] + xl[2, j + L]) + r * ql[2, j]
        cap = (capture_m - h) / capture_m
        on = not lg <= 0.0 and not cap <= 0.0
        cap = 1.0 if cap > 1.0 else cap
        w = cap * lg
        fz = -adhesion_n_m * w
        scratch[SL_FZ, j] = 0.5 * fz
        scratch[SL_ON, j] = 1.0 if on else 0.0
        # _ventral_torque(Q, k, r, 0, 0, fz, ext_t)
        f2 = ql[3, j] * 0.0 + ql[4, j] * 0.0 + ql[5, j] * fz
        f3 = ql[6, j] * 0.0 + ql[7, j] * 0.0 + ql[8, j] * fz
        t1 = ext_t[1, j]
        t2 = ext_t[2, j]
        ext_t[1, j] = t1 - r * f3 if on else t1
        ext_t[2, j] = t2 + r * f2 if on else t2
        grip[j] = damping_ns_m2 * w if on else 0.0
    if j1 == j0:
        return
    # each node: the half force of element k-1, then of k, as arm by arm
    for j in range(j0, j0 + L):
        f = ext_f[2, j]
        ext_f[2, j] = f + scratch[SL_FZ, j] if scratch[SL_ON, j] != 0.0 else f
    for j in range(j0 + L, j1):
        f = ext_f[2, j]
        f = f + scratch[SL_FZ, j - L] if scratch[SL_ON, j - L] != 0.0 else f
        ext_f[2, j] = f + scratch[SL_FZ, j] if scratch[SL_ON, j] != 0.0 else f
    for j in range(j1, j1 + L):
        f = ext_f[2, j]
        ext_f[2, j] = f + scratch[SL_FZ, j - L] if scratch[SL_ON, j - L] != 0.0 else f


@njit(cache=True, error_model="numpy")
def sucker_grip_lanes(vl, wl, ql, prml, wsl, grip, dt, scratch, L, ne):
    """Implicit (backward Euler) grip of the L arms of a chunk, after the kick, in
    place (lanes layout as :func:`sucker_loads_lanes`; L = 1: one arm).

    vl (3, ·) node velocities [m/s]; wl (3, ·) element angular velocities
    (material frame) [rad/s]; ql, prml, wsl: the chunk's directors, packed
    parameters and workspace (radius, dilatation); grip (≥ ne L,) [N s/m] from
    :func:`sucker_loads_lanes`; dt [s]; scratch (SL_ROWS, ≥ (ne + 1) L). Each
    node's horizontal velocity becomes ``v / (1 + dt b_node / m)`` with
    ``b_node`` half of each neighbouring element's coefficient; the resulting
    force's moment about the centreline at the ventral surface of each
    gripping element, from the share of its two nodes' forces that its own
    coefficient contributed, turns that element. The same bits as the
    arm-by-arm loop over the nodes (tests/sim/test_octopus_lanes.py holds
    them to one): here first every node's velocity and force, then every
    element's moment (the moments read no velocity, the velocities no
    moment). Where a node or element is not gripped, its velocity or rate
    keeps its value (a select); an arm without any grip > 0 is left alone
    arm by arm, and here each of its nodes has b <= 0 (or NaN) and each
    element grip <= 0: the same."""
    nel = ne * L
    nnl = nel + L
    any_grip = False
    for j in range(nel):
        if grip[j] > 0.0:
            any_grip = True
            break
    if not any_grip:
        return
    inv_dt = 1.0 / dt
    for j in range(nnl):
        # b = 0.0; (node > 0) b += 0.5 grip[k-1]; (node < n) b += 0.5 grip[k]
        if j < L:
            b = 0.0 + 0.5 * grip[j]
        elif j < nel:
            b = (0.0 + 0.5 * grip[j - L]) + 0.5 * grip[j]
        else:
            b = 0.0 + 0.5 * grip[j - L]
        mass = prml[P_MASS, j]
        keep = 1.0 / (1.0 + dt * b / mass)
        v0 = vl[0, j]
        v1 = vl[1, j]
        vx = v0 * keep
        vy = v1 * keep
        held = b > 0.0
        scratch[SL_FX + 0, j] = mass * (vx - v0) * inv_dt if held else 0.0
        scratch[SL_FX + 1, j] = mass * (vy - v1) * inv_dt if held else 0.0
        vl[0, j] = vx if held else v0
        vl[1, j] = vy if held else v1
    for j in range(nel):
        g = grip[j]
        # the element takes the share of both nodes' forces from its own coefficient
        if j < L:
            bl = 0.0 + 0.5 * g
        else:
            bl = 0.5 * grip[j - L] + 0.5 * g
        if j < nel - L:
            br = 0.5 * g + 0.5 * grip[j + L]
        else:
            br = 0.5 * g
        sl = 0.5 * g / bl
        sr = 0.5 * g / br
        ex = sl * scratch[SL_FX + 0, j] + sr * scratch[SL_FX + 0, j + L]
        ey = sl * scratch[SL_FX + 1, j] + sr * scratch[SL_FX + 1, j + L]
        r = wsl[W_RAD, j]
        f2 = ql[3, j] * ex + ql[4, j] * ey
        f3 = ql[6, j] * ex + ql[7, j] * ey
        t1 = -r * f3
        t2 = r * f2
        e = wsl[W_DIL, j]
        w1 = wl[1, j]
        w2 = wl[2, j]
        gripping = g > 0.0
        wl[1, j] = w1 + dt * (prml[P_JINV + 1, j] * t1) * e if gripping else w1
        wl[2, j] = w2 + dt * (prml[P_JINV + 2, j] * t2) * e if gripping else w2
