"""The compiled CyberOctopus time loop: ``prange`` over candidates, 8 arms + a body each.

Composed from the rod engine's kernels (:mod:`sim.rod.kernels`) in
PyElastica's Position-Verlet order. The 8 arms of a candidate are the 8 lanes
of one chunk, so the rod mechanics run vectorised across the arms, and so do
the muscles, the suckers, the grip and the drag
(:func:`sim.octopus.muscles.muscle_loads_lanes`,
:func:`sim.octopus.suckers.sucker_loads_lanes`,
:func:`sim.octopus.suckers.sucker_grip_lanes`,
:func:`sim.octopus.medium.arm_drag_lanes`: every arm performs the operations
of the arm-by-arm computation in its order); the joints and arm-arm contact
run arm by arm on the arm's columns of the lanes
(:func:`sim.octopus.body.arm_body_joint_lane`,
:func:`sim.rod.rod_contact.rod_rod_contact_lanes`, which index column
``k M + m`` instead of taking array views: inside the step a view costs a
reference-count update, more than most of these kernels' arithmetic). The
results are the same bits as arm by arm (tests/sim/test_octopus_lanes.py:
each of these kernels against a per-arm reference) and, with the couplings
off, as the rod engine's (tests/sim/test_octopus_step_is_the_rod_step.py).
Where the time goes: ``python -m benchmarks.octopus_profile``. One step of
one candidate::

    half drift (arms, body)
    per arm: geometry -> muscle resultants (muscle_n, muscle_tau: the internal
    force and couple the muscles add) -> internal loads
    external loads, in this fixed order (contact kernels read what is present):
        1. gravity (arms, body)
        2. sucker adhesion (at the ventral surface, with its moment)
        3. water drag (arms, body)
        3b. arm-body joints
        4. arm-arm contact (distal parts; pairs pruned by bounding boxes, then
           each arm cut to the elements that reach into the other's box)
        5. floor contact + anisotropic friction of the arms
        6. floor contact of the body
    kick, damping, implicit sucker grip (tangential damping, backward Euler,
    its moment at the ventral surface), second half drift, zero the external loads

Every candidate integrates independently inside its own ``prange`` iteration,
so a diverging candidate stops only itself: divergence is checked every
``CHECK_EVERY`` steps and at the end, and the candidate's loop ends there.
Divergence is NaN/inf, a node beyond the arena bound, or a finite blow-up:
a node or the mantle faster than the speed bound, an element's dilatation
outside the strain bound, or a bend tighter than the cross-section.
All kernels use ``error_model="numpy"``: a division by zero yields inf/NaN,
which the divergence check reports for that candidate, instead of raising
an exception that would abort the whole batch (and it lets loops vectorise).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sim.octopus.body import arm_body_joint_lane, body_floor_contact
from sim.octopus.medium import arm_drag_lanes, body_drag
from sim.octopus.muscles import ML_ROWS, lanes_geometry, muscle_loads_lanes
from sim.octopus.suckers import (
    SL_ROWS,
    sucker_grip_lanes,
    sucker_grip_ventral,
    sucker_loads_lanes,
)
from sim.rod import kernels as RK
from sim.rod.joints import sphere_gravity, sphere_half_drift, sphere_kick
from sim.rod.layout import (
    DAMP_UNIFORM,
    DIV_CURVATURE,
    DIV_NONFINITE,
    DIV_OK,
    DIV_OUT_OF_BOUNDS,
    DIV_SPEED,
    DIV_STRAIN,
    N_WS,
    W_DIL,
    W_KAPPA,
    W_LEN,
    W_RAD,
    zeros_aligned,
    zeros_aligned2,
)
from sim.rod.rod_contact import rod_rod_contact_lanes

CHECK_EVERY = 50

# rows of the scalar constants array ``cst``
K_DT = 0
K_T0 = 1  # activation time at the first step [s]
K_CYCLE = 2  # cycle time T [s]
K_BODY_R = 3
K_BODY_K = 4
K_BODY_NU = 5
K_BODY_MU = 6
K_CAPTURE = 7
K_ADHESION = 8
K_SUCKER_DAMP = 9
K_ARM_K = 10
K_ARM_NU = 11
K_BOUND = 12
K_BODY_DAMP_V = 13  # per-step velocity factor of the body [-]
K_BODY_DAMP_W = 14
K_ACT_END = 15  # activations are zero from this time on (the rest phase) [s]
K_DRAG_N = 16  # rho_w C_n / 2 [kg/m³]
K_DRAG_T = 17  # rho_w C_t / 2 [kg/m³]
K_DRAG_BODY = 18  # rho_w C_d pi R² / 2 [kg/m]
K_MAX_SPEED = 19  # [m/s]
K_MAX_STRETCH = 20  # dilatation bound x: e in [1/x, x]
K_MAX_CURV = 21  # bound on |kappa| r
K_GRIP_VENTRAL = 22  # 1: the grip damps the ventral point's velocity (suckers.sucker_grip_ventral)
N_CST = 23

# columns of the per-candidate fold diagnostics ``diag`` (B, N_DIAG): running
# maxima over the divergence checks (read-only: they never change the dynamics)
D_CENTRE_CURV = 0  # max centre-line curvature x radius, from node positions [-]
D_SHEAR = 1  # max angle between d3 and the centre-line tangent [rad]
D_NODE_SPEED = 2  # max node speed of any arm [m/s]
D_STRETCH = 3  # max dilatation e [-]
D_SQUEEZE = 4  # max 1/e [-]
D_DIRECTOR_CURV = 5  # max |kappa| r of the directors [-]
# the same over the proximal, muscled part of the arm (elements k < PROX_FRACTION n)
D_CENTRE_CURV_PROX = 6
D_SHEAR_PROX = 7
D_NODE_SPEED_PROX = 8
D_CENTRE_CURV_AT = 9  # where the max centre-line curvature is, fraction of the elements [-]
D_SHEAR_AT = 10  # where the max shear angle is [-]
N_DIAG = 11
#: the proximal part of the diagnostics: the default preset's fully muscled
#: 60 % (``muscle_full_extent``); distal of it the thin passive tip whips
PROX_FRACTION = 0.6


#: pulses are cut where they fall below 1e-4 of their amplitude, |d| > 4.29 w
#: (ours): the muscle and sucker kernels then skip the element entirely
PULSE_CUT_Z2 = 2.0 * math.log(1.0e4)


@njit(cache=True, error_model="numpy")
def _activations(amp, width, peak, t, cycle, t_end, act):
    """act[m, e] = amp exp(-((t' - peak)/w)²/2) (1 - (2 t'/T - 1)^8), t' = t mod T
    (sim.control.activation); 0 beyond the cut and from ``t_end`` on."""
    if t >= t_end:
        for m in range(amp.shape[0]):
            for e in range(amp.shape[1]):
                act[m, e] = 0.0
        return
    tc = t % cycle
    x = 2.0 * tc / cycle - 1.0
    x2 = x * x
    x4 = x2 * x2
    win = 1.0 - x4 * x4
    for m in range(amp.shape[0]):
        for e in range(amp.shape[1]):
            a = amp[m, e]
            if a <= 0.0:
                act[m, e] = 0.0
                continue
            d = tc - peak[m, e]
            z2 = (d / width[m, e]) ** 2
            act[m, e] = a * np.exp(-0.5 * z2) * win if z2 < PULSE_CUT_Z2 else 0.0


@njit(cache=True, error_model="numpy")
def _aabb_lane(xl, wsl, m, na, k0, boxes):
    """Bounding box of arm m's nodes k0.. (column k na + m of the chunk) grown by its
    max radius + max element length, into boxes[m] (6,) (no array views)."""
    ne = xl.shape[1] // na - 1
    grow = 0.0
    for k in range(k0, ne):
        j = k * na + m
        g = wsl[W_RAD, j] + wsl[W_LEN, j]
        if g > grow:
            grow = g
    for i in range(3):
        lo = xl[i, k0 * na + m]
        hi = xl[i, k0 * na + m]
        for k in range(k0 + 1, ne + 1):
            xi = xl[i, k * na + m]
            if xi < lo:
                lo = xi
            if xi > hi:
                hi = xi
        boxes[m, 2 * i] = lo - grow
        boxes[m, 2 * i + 1] = hi + grow


@njit(cache=True, error_model="numpy")
def _boxes_overlap_lane(boxes, m1, m2):
    """Whether boxes[m1] and boxes[m2] intersect."""
    for i in range(3):
        if boxes[m1, 2 * i + 1] < boxes[m2, 2 * i] or boxes[m2, 2 * i + 1] < boxes[m1, 2 * i]:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _elements_in_box_lane(xl, wsl, m, na, k0, boxes, mb):
    """First and last element (>= k0) of arm m whose grown segment box meets
    boxes[mb]; (-1, -1) if none (no array views)."""
    ne = xl.shape[1] // na - 1
    first = -1
    last = -1
    for k in range(k0, ne):
        j = k * na + m
        g = wsl[W_RAD, j] + wsl[W_LEN, j]
        inside = True
        for i in range(3):
            lo = min(xl[i, j], xl[i, j + na]) - g
            hi = max(xl[i, j], xl[i, j + na]) + g
            if hi < boxes[mb, 2 * i] or lo > boxes[mb, 2 * i + 1]:
                inside = False
                break
        if inside:
            if first < 0:
                first = k
            last = k
    return first, last


@njit(cache=True, error_model="numpy")
def _record(f, xl, na, act, sx, sQ, tr_x, tr_act, tr_body):
    """Store frame f: arm nodes (M, 3, n+1) from the lanes xl (3, (n+1) M),
    activations (M, 9), body (12,) = x, Q rows."""
    nn = xl.shape[1] // na
    for m in range(na):
        for i in range(3):
            for k in range(nn):
                tr_x[f, m, i, k] = xl[i, k * na + m]
        for e in range(act.shape[1]):
            tr_act[f, m, e] = act[m, e]
    for i in range(3):
        tr_body[f, i] = sx[i]
        for j in range(3):
            tr_body[f, 3 + 3 * i + j] = sQ[i, j]


@njit(cache=True, error_model="numpy")
def _check(xl, vl, wl, wsl, L, ne, codes, sx, sv, cst):
    """(code, arm) of the first diverged arm, arm = -1 for the body.

    NaN/inf or a node beyond the arena bound first (the engine's check), then
    the physical bounds: node speed, element dilatation, |kappa| r.
    """
    bound = cst[K_BOUND]
    RK.divergence_codes(xl, vl, wl, bound, L, ne, codes)
    for m in range(codes.shape[0]):
        if codes[m] != DIV_OK:
            return codes[m], m
    for i in range(3):
        if not (np.isfinite(sx[i]) and np.isfinite(sv[i])):
            return DIV_NONFINITE, -1
        if abs(sx[i]) > bound:
            return DIV_OUT_OF_BOUNDS, -1
    vmax2 = cst[K_MAX_SPEED] ** 2
    if sv[0] ** 2 + sv[1] ** 2 + sv[2] ** 2 > vmax2:
        return DIV_SPEED, -1
    na = codes.shape[0]
    nn = xl.shape[1] // na
    nel = nn - 1
    hi = cst[K_MAX_STRETCH]
    lo = 1.0 / hi
    cmax = cst[K_MAX_CURV]
    for m in range(na):
        for k in range(nn):
            j = k * na + m
            if vl[0, j] ** 2 + vl[1, j] ** 2 + vl[2, j] ** 2 > vmax2:
                return DIV_SPEED, m
        for k in range(nel):
            e = wsl[W_DIL, k * na + m]
            if e > hi or e < lo:
                return DIV_STRAIN, m
        for k in range(nel - 1):
            j = k * na + m
            r = 0.5 * (wsl[W_RAD, j] + wsl[W_RAD, j + na])
            kap2 = wsl[W_KAPPA, j] ** 2 + wsl[W_KAPPA + 1, j] ** 2 + wsl[W_KAPPA + 2, j] ** 2
            if kap2 * r * r > cmax * cmax:
                return DIV_CURVATURE, m
    return DIV_OK, 0


@njit(cache=True, error_model="numpy")
def _diagnose(xl, vl, ql3, wsl, na, diag):
    """Raise the running maxima of ``diag`` (N_DIAG,) by the state now (read only).

    Centre-line curvature at inner node k: the turning angle between the
    segments k-1 and k over the Voronoi length, times the mean radius (a
    fold made by shear, invisible to the directors' kappa, shows here);
    shear angle: acos(d3 . t) per element."""
    nn = xl.shape[1] // na
    nel = nn - 1
    kp = int(PROX_FRACTION * nel)
    for m in range(na):
        for k in range(nn):
            j = k * na + m
            s2 = vl[0, j] ** 2 + vl[1, j] ** 2 + vl[2, j] ** 2
            if s2 > diag[D_NODE_SPEED] ** 2:
                diag[D_NODE_SPEED] = np.sqrt(s2)
            if k <= kp and s2 > diag[D_NODE_SPEED_PROX] ** 2:
                diag[D_NODE_SPEED_PROX] = np.sqrt(s2)
        px = 0.0
        py = 0.0
        pz = 0.0
        pl = 0.0
        for k in range(nel):
            j = k * na + m
            jn = j + na
            tx = xl[0, jn] - xl[0, j]
            ty = xl[1, jn] - xl[1, j]
            tz = xl[2, jn] - xl[2, j]
            ll = np.sqrt(tx * tx + ty * ty + tz * tz)
            tx /= ll
            ty /= ll
            tz /= ll
            e = wsl[W_DIL, j]
            if e > diag[D_STRETCH]:
                diag[D_STRETCH] = e
            if 1.0 / e > diag[D_SQUEEZE]:
                diag[D_SQUEEZE] = 1.0 / e
            c = ql3[2, 0, j] * tx + ql3[2, 1, j] * ty + ql3[2, 2, j] * tz
            c = min(max(c, -1.0), 1.0)
            a = np.arccos(c)
            if a > diag[D_SHEAR]:
                diag[D_SHEAR] = a
                diag[D_SHEAR_AT] = (k + 0.5) / nel
            if k < kp and a > diag[D_SHEAR_PROX]:
                diag[D_SHEAR_PROX] = a
            if k > 0:
                c = min(max(px * tx + py * ty + pz * tz, -1.0), 1.0)
                r = 0.5 * (wsl[W_RAD, j - na] + wsl[W_RAD, j])
                kc = np.arccos(c) / (0.5 * (pl + ll)) * r
                if kc > diag[D_CENTRE_CURV]:
                    diag[D_CENTRE_CURV] = kc
                    diag[D_CENTRE_CURV_AT] = k / nel
                if k < kp and kc > diag[D_CENTRE_CURV_PROX]:
                    diag[D_CENTRE_CURV_PROX] = kc
                kd = np.sqrt(wsl[W_KAPPA, j - na] ** 2 + wsl[W_KAPPA + 1, j - na] ** 2
                             + wsl[W_KAPPA + 2, j - na] ** 2) * r
                if kd > diag[D_DIRECTOR_CURV]:
                    diag[D_DIRECTOR_CURV] = kd
            px = tx
            py = ty
            pz = tz
            pl = ll


@njit(cache=True, parallel=True, error_model="numpy")
def run_batch(state, scratch, pulses, model, cst, n_steps, rec_every, frames, status, fail_step,
              fail_arm, diag):
    """Advance B candidates by ``n_steps`` steps, in place.

    Arguments are packed by job:

    * ``state`` = (x, v, Q, w, sx, sv, sQ, sw): per candidate b and arm m,
      x, v (B, M, 3, n+1) [m], [m/s]; Q (B, M, 3, 3, n); w (B, M, 3, n)
      [rad/s]; the body's sx, sv, sw (B, 3), sQ (B, 3, 3)
      (``simulate.State.astuple()``).
    * ``scratch`` = (sf (B, 3), st (B, 3), act (B, M, 9), boxes (B, M, 6)); the
      rod workspace, the muscle and sucker scratch and the load buffers are
      per candidate, in the lanes layout, inside.
    * ``pulses`` = (amp, width [s], peak [s]), each (B, M, 9).
    * ``model`` = ``OctopusModel.packed()``: (prm (N_PRM, n+1); geom,
      fibre_element, tm_fmax (muscles); sucker_len (2, n); attach (M, 3)
      [m, body frame]; rest_rot (M, 3, 3); joint, zero_joint (4,); sprm (7,);
      plane (6,); contact (10,); gravity (3,) on the arms and body_gravity (3,)
      on the mantle (buoyancy folded in) [m/s²]; contact_k0, the first element
      in arm-arm contact).
    * ``cst`` (N_CST,): the model's constants with this call's start time
      and activation end; ``n_steps``; ``rec_every``: steps between frames.
    * ``frames`` = (tr_x (B, F, M, 3, n+1), tr_act (B, F, M, 9),
      tr_body (B, F, 12)), F may be 0.
    * Outputs, written: ``status`` (B,) DIV_* code, ``fail_step`` (B,),
      ``fail_arm`` (B,), -1 = body; candidates with status != DIV_OK on entry
      are skipped; ``diag`` (B, N_DIAG) running maxima of the fold
      diagnostics (:func:`_diagnose`), raised at every check. (Kept as
      separate arguments: packed in a tuple, the element writes made
      inside the ``prange`` body were lost; measured by
      tests/sim/test_octopus_sim.py::test_divergence_is_isolated.)
    """
    x, v, Q, w, sx, sv, sQ, sw = state
    sf, st, act, boxes = scratch
    amp, width, peak = pulses
    (prm, geom, fibre_element, tm_fmax, sucker_len, attach, rest_rot, joint, zero_joint,
     sprm, plane, contact, gravity, body_gravity, contact_k0) = model
    tr_x, tr_act, tr_body = frames
    nb = x.shape[0]
    na = x.shape[1]
    dt = cst[K_DT]
    half = 0.5 * dt
    t0 = cst[K_T0]
    cycle = cst[K_CYCLE]
    t_end = cst[K_ACT_END]
    n_frames = tr_x.shape[1]
    # the arms of a candidate are the lanes of one chunk (sim.rod.kernels):
    # the rod kernels, muscles, suckers, grip and drag run vectorised across
    # the 8 arms; the joints and the arm-arm contact per arm on its columns
    ne = Q.shape[4]
    nn = ne + 1
    L = np.uint64(na)
    une = np.uint64(ne)
    nnl = nn * na
    prml = zeros_aligned2(prm.shape[0], nnl)
    for r in range(prm.shape[0]):
        for k in range(nn):
            for m in range(na):
                prml[r, k * na + m] = prm[r, k]
    # the sucker groups' overlaps on the lanes (every arm has the same)
    sucker_lenl = zeros_aligned2(2, nnl)
    for r in range(2):
        for k in range(ne):
            for m in range(na):
                sucker_lenl[r, k * na + m] = sucker_len[r, k]
    no_clamp = np.zeros(na, np.bool_)
    geoml, tm_fmaxl = lanes_geometry(geom, tm_fmax, na)
    for b in prange(nb):
        if status[b] != DIV_OK:
            continue
        xl = zeros_aligned2(3, nnl)
        vl = zeros_aligned2(3, nnl)
        ql = zeros_aligned2(9, nnl)
        wl = zeros_aligned2(3, nnl)
        RK.to_chunk(x[b], xl, na)
        RK.to_chunk(v[b], vl, na)
        RK.to_chunk(Q[b].reshape(na, 9, ne), ql, na)
        RK.to_chunk(w[b], wl, na)
        # (3, 3, ·) views for the fold diagnostics and the ventral-grip variant
        ql3 = ql.reshape(3, 3, nnl)
        e_end = ne * na
        wsl = zeros_aligned2(N_WS, nnl)
        int_force = zeros_aligned2(3, nnl)
        ext_force = zeros_aligned2(3, nnl)
        int_torque = zeros_aligned2(3, nnl)
        ext_torque = zeros_aligned2(3, nnl)
        # the muscles' extra internal force n [N, material frame, elements] and
        # couple τ [N m, material frame, Voronoi points] (internal_loads' extra_n,
        # extra_tau), next to the external loads ext_force / ext_torque
        muscle_n = zeros_aligned2(3, nnl)
        muscle_tau = zeros_aligned2(3, nnl)
        codes = np.zeros(na, np.int8)
        grip = zeros_aligned(nnl)  # the suckers' element damping on the lanes [N s/m]
        slanes = zeros_aligned2(SL_ROWS, nnl)
        mlanes = zeros_aligned2(ML_ROWS, nnl)
        drag_f = zeros_aligned2(3, nnl)
        # this candidate's views, made once: inside the step a view costs a
        # reference count update, more than most of the couplings' arithmetic
        amp_b, width_b, peak_b, act_b = amp[b], width[b], peak[b], act[b]
        sx_b, sv_b, sQ_b, sw_b, sf_b, st_b = sx[b], sv[b], sQ[b], sw[b], sf[b], st[b]
        boxes_b = boxes[b]
        for step in range(n_steps):
            t_mid = t0 + (step + 0.5) * dt
            _activations(amp_b, width_b, peak_b, t_mid, cycle, t_end, act_b)
            if n_frames > 0 and step % rec_every == 0 and step // rec_every < n_frames:
                _record(step // rec_every, xl, na, act_b, sx_b, sQ_b, tr_x[b], tr_act[b],
                        tr_body[b])
            RK.half_drift(xl, vl, ql, wl, half, wsl, L, une, step == 0)
            sphere_half_drift(sx_b, sv_b, sQ_b, sw_b, half)
            RK.update_geometry(xl, ql, prml, wsl, L, une)
            muscle_loads_lanes(wsl, prml, geoml, fibre_element, tm_fmaxl, act_b, mlanes,
                               muscle_n, muscle_tau, L, une)
            RK.internal_loads(xl, vl, ql, wl, prml, wsl, int_force, int_torque, L, une, muscle_n,
                              muscle_tau)
            # 1. gravity
            sphere_gravity(sprm, body_gravity, sf_b)
            RK.add_gravity(prml, gravity, ext_force, L, une)
            # 2. suckers (all arms at once, each as arm by arm)
            sucker_loads_lanes(xl, ql, wsl, sucker_lenl, act_b, cst[K_CAPTURE], cst[K_ADHESION],
                               cst[K_SUCKER_DAMP], ext_force, ext_torque, grip, slanes, L, une)
            # 3. drag (all arms at once: each arm's after its suckers and before
            # its joint, as arm by arm), 3b. joints
            arm_drag_lanes(vl, wsl, cst[K_DRAG_N], cst[K_DRAG_T], ext_force, drag_f, L, une)
            for m in range(na):
                arm_body_joint_lane(sx_b, sv_b, sQ_b, sw_b, sf_b, st_b, attach, xl, vl, ql, wl,
                                    ext_force, ext_torque, joint, zero_joint, rest_rot, m)
            # 4. arm-arm contact between the distal parts
            for m in range(na):
                _aabb_lane(xl, wsl, m, na, contact_k0, boxes_b)
            for m1 in range(na - 1):
                for m2 in range(m1 + 1, na):
                    if not _boxes_overlap_lane(boxes_b, m1, m2):
                        continue
                    # only the elements of each arm that reach into the other's box
                    i0, i1 = _elements_in_box_lane(xl, wsl, m1, na, contact_k0, boxes_b, m2)
                    if i0 < 0:
                        continue
                    j0, j1 = _elements_in_box_lane(xl, wsl, m2, na, contact_k0, boxes_b, m1)
                    if j0 < 0:
                        continue
                    rod_rod_contact_lanes(xl, vl, int_force, ext_force, wsl, m1 + i0 * na,
                                          i1 - i0 + 1, m2 + j0 * na, j1 - j0 + 1, na,
                                          cst[K_ARM_K], cst[K_ARM_NU])
            # 5. floor under the arms, 6. floor under the body
            RK.plane_contact(xl, vl, ql, wl, prml, wsl, int_force, int_torque, ext_force,
                             ext_torque, plane, contact, True, L, une)
            body_floor_contact(
                sx_b,
                sv_b,
                sQ_b,
                sw_b,
                sf_b,
                st_b,
                cst[K_BODY_R],
                cst[K_BODY_K],
                cst[K_BODY_NU],
                cst[K_BODY_MU],
            )
            body_drag(sv_b, cst[K_DRAG_BODY], sf_b)
            RK.kick_and_damp(vl, wl, int_force, ext_force, int_torque, ext_torque, prml, wsl, dt,
                             L, une, no_clamp, DAMP_UNIFORM)
            if cst[K_GRIP_VENTRAL] > 0.0:
                # the preset variant (off by default): views of arm m's columns
                for m in range(na):
                    sucker_grip_ventral(vl[:, m::na], wl[:, m:e_end:na], ql3[:, :, m:e_end:na],
                                        prm, wsl[:, m::na], grip[m:e_end:na], dt)
            else:
                sucker_grip_lanes(vl, wl, ql, prml, wsl, grip, dt, slanes, L, une)
            RK.half_drift(xl, vl, ql, wl, half, wsl, L, une, True)
            RK.zero(ext_force)
            RK.zero(ext_torque)
            sphere_kick(sv_b, sw_b, sf_b, st_b, sprm, dt)
            for i in range(3):
                sv_b[i] *= cst[K_BODY_DAMP_V]
                sw_b[i] *= cst[K_BODY_DAMP_W]
            sphere_half_drift(sx_b, sv_b, sQ_b, sw_b, half)
            for i in range(3):
                sf_b[i] = 0.0
                st_b[i] = 0.0
            if (step + 1) % CHECK_EVERY == 0 or step == n_steps - 1:
                _diagnose(xl, vl, ql3, wsl, na, diag[b])
                code, arm = _check(xl, vl, wl, wsl, L, une, codes, sx_b, sv_b, cst)
                if code != DIV_OK:
                    status[b] = code
                    fail_step[b] = step
                    fail_arm[b] = arm
                    break
        RK.from_chunk(xl, x[b], na)
        RK.from_chunk(vl, v[b], na)
        RK.from_chunk(ql, Q[b].reshape(na, 9, ne), na)
        RK.from_chunk(wl, w[b], na)
