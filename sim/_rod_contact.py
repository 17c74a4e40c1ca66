"""Contact kernels: rod–plane with anisotropic Coulomb friction, rod–rod penalty.

Both follow PyElastica 1.0.0 (``RodPlaneContactWithAnisotropicFriction``,
``RodRodContact``; Gazzola et al. 2018, eq. 4.8) operation for operation, so
that the forces are the same bits. Both read the internal and external forces
already present on the rod, so they must be called after the loads that
precede them in the model's order. Layout and packed rows: see
:mod:`sim._rod_kernels` and :mod:`sim._rod_layout`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim._rod_layout import (
    C_K,
    C_KIN_B,
    C_KIN_F,
    C_KIN_S,
    C_NU,
    C_SLIP_TOL,
    C_ST_B,
    C_ST_F,
    C_ST_S,
    C_SURF_TOL,
    P_MASS,
    PL_NORMAL,
    PL_ORIGIN,
    W_C_AXIAL,
    W_C_FA,
    W_C_FB,
    W_C_FD,
    W_C_NMAG,
    W_C_OFF,
    W_C_ROLL,
    W_C_SLIPAX,
    W_C_SLIPROLL,
    W_LEN,
    W_RAD,
    W_TAN,
)


@njit(cache=True, error_model="numpy", inline="always")
def _elements_to_nodes(ws, row, ext_f, ne):
    """ext_f += half of the element vector ws[row:row+3] on each of its two nodes,
    component-major as PyElastica (node k gets element k-1's share first)."""
    for i in range(3):
        for k in range(ne):
            half = 0.5 * ws[row + i, k]
            ext_f[i, k] += half
            ext_f[i, k + 1] += half


@njit(cache=True, error_model="numpy")
def _element_totals(int_f, ext_f, ws, row, ne):
    """ws[row:row+3, :ne] = PyElastica ``_node_to_element_mass_or_force`` of int_f + ext_f."""
    for i in range(3):
        for k in range(ne):
            ws[row + i, k] = 0.5 * (
                (int_f[i, k] + ext_f[i, k]) + (int_f[i, k + 1] + ext_f[i, k + 1])
            )
        ws[row + i, 0] += 0.5 * (int_f[i, 0] + ext_f[i, 0])
        ws[row + i, ne - 1] += 0.5 * (int_f[i, ne] + ext_f[i, ne])


@njit(cache=True, error_model="numpy", inline="always")
def _slip_function(speed, tol):
    """1 below the slip tolerance, falling linearly to 0 at twice it [-]."""
    if np.fabs(speed) > tol:
        return np.fabs(1.0 - min(1.0, speed / tol - 1.0))
    return 1.0


@njit(cache=True, error_model="numpy")
def plane_contact(x, v, Q, w, prm, ws, int_f, int_t, ext_f, ext_t, plane, contact, with_friction):
    """Rod–plane contact (normal spring-damper + no-penetration response) and, when
    ``with_friction``, anisotropic kinetic and static Coulomb friction.

    x, v: (3, n+1) [m], [m/s]; Q: (3, 3, n); w: (3, n) [rad/s]; prm, ws: packed
    rod arrays (ws geometry of this step: W_LEN, W_TAN, W_RAD); int_f (3, n+1)
    [N], int_t (3, n) [N m]: internal loads of this step; ext_f (3, n+1) [N],
    ext_t (3, n) [N m]: external loads, updated in place. plane: (6,) origin
    [m] + unit normal; contact: (10,) packed (k, nu, slip tol, kinetic μ
    forward/backward/sideways, static μ forward/backward/sideways, surface tol).
    Without friction this is PyElastica's ``RodPlaneContact``; with it,
    ``RodPlaneContactWithAnisotropicFriction``.
    """
    ne = Q.shape[2]
    o0 = plane[PL_ORIGIN]
    o1 = plane[PL_ORIGIN + 1]
    o2 = plane[PL_ORIGIN + 2]
    nx = plane[PL_NORMAL]
    ny = plane[PL_NORMAL + 1]
    nz = plane[PL_NORMAL + 2]
    k_c = contact[C_K]
    nu_c = contact[C_NU]
    surf_tol = contact[C_SURF_TOL]
    # ---- normal response (PyElastica _calculate_contact_forces_rod_plane) ----
    _element_totals(int_f, ext_f, ws, W_C_FB, ne)
    for k in range(ne):
        f0 = ws[W_C_FB + 0, k]
        f1 = ws[W_C_FB + 1, k]
        f2 = ws[W_C_FB + 2, k]
        fn = nx * f0 + ny * f1 + nz * f2
        if fn > 0.0:
            r0 = 0.0
            r1 = 0.0
            r2 = 0.0
        else:
            r0 = -(nx * fn)
            r1 = -(ny * fn)
            r2 = -(nz * fn)
        p0 = 0.5 * (x[0, k + 1] + x[0, k])
        p1 = 0.5 * (x[1, k + 1] + x[1, k])
        p2 = 0.5 * (x[2, k + 1] + x[2, k])
        dist = nx * (p0 - o0) + ny * (p1 - o1) + nz * (p2 - o2)
        gap = dist - ws[W_RAD, k]
        pen = min(gap, 0.0)
        m0 = prm[P_MASS, k]
        m1 = prm[P_MASS, k + 1]
        msum = m1 + m0
        ev0 = (m1 * v[0, k + 1] + m0 * v[0, k]) / msum
        ev1 = (m1 * v[1, k + 1] + m0 * v[1, k]) / msum
        ev2 = (m1 * v[2, k + 1] + m0 * v[2, k]) / msum
        vn = nx * ev0 + ny * ev1 + nz * ev2
        # this element's totals are read: FB now keeps its velocity for friction
        ws[W_C_FB + 0, k] = ev0
        ws[W_C_FB + 1, k] = ev1
        ws[W_C_FB + 2, k] = ev2
        if gap > surf_tol:
            ws[W_C_OFF, k] = 1.0
            ws[W_C_NMAG, k] = 0.0
            ws[W_C_FA + 0, k] = 0.0
            ws[W_C_FA + 1, k] = 0.0
            ws[W_C_FA + 2, k] = 0.0
        else:
            ws[W_C_OFF, k] = 0.0
            ws[W_C_NMAG, k] = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            ws[W_C_FA + 0, k] = (r0 + (-k_c) * (nx * pen)) + (-nu_c) * (nx * vn)
            ws[W_C_FA + 1, k] = (r1 + (-k_c) * (ny * pen)) + (-nu_c) * (ny * vn)
            ws[W_C_FA + 2, k] = (r2 + (-k_c) * (nz * pen)) + (-nu_c) * (nz * vn)
    _elements_to_nodes(ws, W_C_FA, ext_f, ne)
    if not with_friction:
        return
    _plane_friction(x, v, Q, w, prm, ws, int_f, int_t, ext_f, ext_t, nx, ny, nz, contact, ne)


@njit(cache=True, error_model="numpy")
def _plane_friction(x, v, Q, w, prm, ws, int_f, int_t, ext_f, ext_t, nx, ny, nz, contact, ne):
    """Kinetic then static friction of PyElastica's anisotropic plane contact."""
    slip_tol = contact[C_SLIP_TOL]
    kin_f = contact[C_KIN_F]
    kin_b = contact[C_KIN_B]
    kin_s = contact[C_KIN_S]
    st_f = contact[C_ST_F]
    st_b = contact[C_ST_B]
    st_s = contact[C_ST_S]
    # ---- kinetic friction: axial force -> FA, rolling force -> FD ----------
    for k in range(ne):
        t0 = ws[W_TAN + 0, k]
        t1 = ws[W_TAN + 1, k]
        t2 = ws[W_TAN + 2, k]
        tn = nx * t0 + ny * t1 + nz * t2
        tp0 = t0 - nx * tn
        tp1 = t1 - ny * tn
        tp2 = t2 - nz * tn
        inv = 1 / (np.sqrt(tp0 * tp0 + tp1 * tp1 + tp2 * tp2) + 1e-14)
        a0 = inv * tp0
        a1 = inv * tp1
        a2 = inv * tp2
        ws[W_C_AXIAL + 0, k] = a0
        ws[W_C_AXIAL + 1, k] = a1
        ws[W_C_AXIAL + 2, k] = a2
        ev0 = ws[W_C_FB + 0, k]
        ev1 = ws[W_C_FB + 1, k]
        ev2 = ws[W_C_FB + 2, k]
        va = ev0 * a0 + ev1 * a1 + ev2 * a2
        vax0 = va * a0
        vax1 = va * a1
        vax2 = va * a2
        sgn = np.sign(va)
        kin_mu = 0.5 * (kin_f * (1 + sgn) + kin_b * (1 - sgn))
        slip_ax = _slip_function(np.sqrt(vax0 * vax0 + vax1 * vax1 + vax2 * vax2), slip_tol)
        ws[W_C_SLIPAX, k] = slip_ax
        # rolling direction = axial × normal
        rd0 = a1 * nz - a2 * ny
        rd1 = a2 * nx - a0 * nz
        rd2 = a0 * ny - a1 * nx
        ws[W_C_ROLL + 0, k] = rd0
        ws[W_C_ROLL + 1, k] = rd1
        ws[W_C_ROLL + 2, k] = rd2
        rad = ws[W_RAD, k]
        arm0 = -nx * rad
        arm1 = -ny * rad
        arm2 = -nz * rad
        vr = ev0 * rd0 + ev1 * rd1 + ev2 * rd2
        # rotation velocity Qᵀ (ω × (Q arm))
        qa0 = Q[0, 0, k] * arm0 + Q[0, 1, k] * arm1 + Q[0, 2, k] * arm2
        qa1 = Q[1, 0, k] * arm0 + Q[1, 1, k] * arm1 + Q[1, 2, k] * arm2
        qa2 = Q[2, 0, k] * arm0 + Q[2, 1, k] * arm1 + Q[2, 2, k] * arm2
        w0 = w[0, k]
        w1 = w[1, k]
        w2 = w[2, k]
        c0 = w1 * qa2 - w2 * qa1
        c1 = w2 * qa0 - w0 * qa2
        c2 = w0 * qa1 - w1 * qa0
        rv0 = Q[0, 0, k] * c0 + Q[1, 0, k] * c1 + Q[2, 0, k] * c2
        rv1 = Q[0, 1, k] * c0 + Q[1, 1, k] * c1 + Q[2, 1, k] * c2
        rv2 = Q[0, 2, k] * c0 + Q[1, 2, k] * c1 + Q[2, 2, k] * c2
        slip_mag = vr + (rv0 * rd0 + rv1 * rd1 + rv2 * rd2)
        sr0 = slip_mag * rd0
        sr1 = slip_mag * rd1
        sr2 = slip_mag * rd2
        slip_roll = _slip_function(np.sqrt(sr0 * sr0 + sr1 * sr1 + sr2 * sr2), slip_tol)
        ws[W_C_SLIPROLL, k] = slip_roll
        u0 = sr0 + vax0
        u1 = sr1 + vax1
        u2 = sr2 + vax2
        un0 = u0 + 1e-14
        un1 = u1 + 1e-14
        un2 = u2 + 1e-14
        unorm = np.sqrt(un0 * un0 + un1 * un1 + un2 * un2)
        u0 /= unorm
        u1 /= unorm
        u2 /= unorm
        nmag = ws[W_C_NMAG, k]
        if ws[W_C_OFF, k] != 0.0:
            for i in range(3):
                ws[W_C_FA + i, k] = 0.0
                ws[W_C_FD + i, k] = 0.0
        else:
            sa = (((1.0 - slip_ax) * kin_mu) * nmag) * (u0 * a0 + u1 * a1 + u2 * a2)
            ws[W_C_FA + 0, k] = -(sa * a0)
            ws[W_C_FA + 1, k] = -(sa * a1)
            ws[W_C_FA + 2, k] = -(sa * a2)
            sr = (((1.0 - slip_roll) * kin_s) * nmag) * (u0 * rd0 + u1 * rd1 + u2 * rd2)
            ws[W_C_FD + 0, k] = -(sr * rd0)
            ws[W_C_FD + 1, k] = -(sr * rd1)
            ws[W_C_FD + 2, k] = -(sr * rd2)
    _elements_to_nodes(ws, W_C_FA, ext_f, ne)
    _elements_to_nodes(ws, W_C_FD, ext_f, ne)
    # ---- static friction: axial -> FA, rolling -> FB ----------------------
    # element totals go to FB first; each element reads its own before writing
    _element_totals(int_f, ext_f, ws, W_C_FB, ne)
    for k in range(ne):
        # kinetic rolling torque of this element first (it is what PyElastica's
        # static rolling friction reads), then the element totals for statics
        _add_arm_torque(Q, ws, W_C_FD, ext_t, nx, ny, nz, k)
        f0 = ws[W_C_FB + 0, k]
        f1 = ws[W_C_FB + 1, k]
        f2 = ws[W_C_FB + 2, k]
        a0 = ws[W_C_AXIAL + 0, k]
        a1 = ws[W_C_AXIAL + 1, k]
        a2 = ws[W_C_AXIAL + 2, k]
        fa = f0 * a0 + f1 * a1 + f2 * a2
        sgn = np.sign(fa)
        st_mu = 0.5 * (st_f * (1 + sgn) + st_b * (1 - sgn))
        nmag = ws[W_C_NMAG, k]
        max_f = (ws[W_C_SLIPAX, k] * st_mu) * nmag
        mag = min(np.fabs(fa), max_f) * sgn
        rd0 = ws[W_C_ROLL + 0, k]
        rd1 = ws[W_C_ROLL + 1, k]
        rd2 = ws[W_C_ROLL + 2, k]
        tt0 = int_t[0, k] + ext_t[0, k]
        tt1 = int_t[1, k] + ext_t[1, k]
        tt2 = int_t[2, k] + ext_t[2, k]
        tl0 = Q[0, 0, k] * tt0 + Q[1, 0, k] * tt1 + Q[2, 0, k] * tt2
        tl1 = Q[0, 1, k] * tt0 + Q[1, 1, k] * tt1 + Q[2, 1, k] * tt2
        tl2 = Q[0, 2, k] * tt0 + Q[1, 2, k] * tt1 + Q[2, 2, k] * tt2
        torque_ax = tl0 * a0 + tl1 * a1 + tl2 * a2
        fr = f0 * rd0 + f1 * rd1 + f2 * rd2
        rad = ws[W_RAD, k]
        noslip = -((rad * fr - 2.0 * torque_ax) / 3.0 / rad)
        max_r = (ws[W_C_SLIPROLL, k] * st_s) * nmag
        mag_r = min(np.fabs(noslip), max_r) * np.sign(noslip)
        if ws[W_C_OFF, k] != 0.0:
            for i in range(3):
                ws[W_C_FA + i, k] = 0.0
                ws[W_C_FB + i, k] = 0.0
        else:
            ws[W_C_FA + 0, k] = -(mag * a0)
            ws[W_C_FA + 1, k] = -(mag * a1)
            ws[W_C_FA + 2, k] = -(mag * a2)
            ws[W_C_FB + 0, k] = mag_r * rd0
            ws[W_C_FB + 1, k] = mag_r * rd1
            ws[W_C_FB + 2, k] = mag_r * rd2
    _elements_to_nodes(ws, W_C_FA, ext_f, ne)
    _elements_to_nodes(ws, W_C_FB, ext_f, ne)
    _add_arm_torques(Q, ws, ext_t, nx, ny, nz, ne)


@njit(cache=True, error_model="numpy", inline="always")
def _add_arm_torque(Q, ws, row, ext_t, nx, ny, nz, k):
    """ext_t[:, k] += Q (arm × F) for the element force F in ws[row:row+3, k], with
    arm = -normal · radius (the contact point)."""
    rad = ws[W_RAD, k]
    arm0 = -nx * rad
    arm1 = -ny * rad
    arm2 = -nz * rad
    f0 = ws[row + 0, k]
    f1 = ws[row + 1, k]
    f2 = ws[row + 2, k]
    c0 = arm1 * f2 - arm2 * f1
    c1 = arm2 * f0 - arm0 * f2
    c2 = arm0 * f1 - arm1 * f0
    for i in range(3):
        ext_t[i, k] += Q[i, 0, k] * c0 + Q[i, 1, k] * c1 + Q[i, 2, k] * c2


@njit(cache=True, error_model="numpy")
def _add_arm_torques(Q, ws, ext_t, nx, ny, nz, ne):
    """ext_t[:, k] += Q (arm × F_B) for every element."""
    for k in range(ne):
        _add_arm_torque(Q, ws, W_C_FB, ext_t, nx, ny, nz, k)


@njit(cache=True, error_model="numpy", inline="always")
def _clip(x, low, high):
    return max(low, min(x, high))


@njit(cache=True, error_model="numpy", inline="always")
def _norm3(a0, a1, a2):
    return np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)


@njit(cache=True, error_model="numpy")
def _segment_distance(x1, e1, x2, e2):
    """Shortest vector between segments (x1, x1+e1) and (x2, x2+e2), PyElastica's
    ``_find_min_dist``. x1, e1, x2, e2: tuples of 3 floats. Returns the vector
    from segment one to segment two as a 3-tuple."""
    e1e1 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]
    e1e2 = e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]
    e2e2 = e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]
    x1e1 = x1[0] * e1[0] + x1[1] * e1[1] + x1[2] * e1[2]
    x1e2 = x1[0] * e2[0] + x1[1] * e2[1] + x1[2] * e2[2]
    x2e1 = e1[0] * x2[0] + e1[1] * x2[1] + e1[2] * x2[2]
    x2e2 = x2[0] * e2[0] + x2[1] * e2[1] + x2[2] * e2[2]
    s = 0.0
    t = 0.0
    if abs(1.0 - e1e2 * e1e2 / (e1e1 * e2e2)) < 1e-6:
        t = _clip((x2e1 - x1e1) / e1e1, 0.0, 1.0)
        s = _clip((x1e2 + t * e1e2 - x2e2) / e2e2, 0.0, 1.0)
    else:
        s = (e1e1 * (x1e2 - x2e2) + e1e2 * (x2e1 - x1e1)) / (e1e1 * e2e2 - e1e2 * e1e2)
        t = (e1e2 * s + x2e1 - x1e1) / e1e1
        if s < 0.0 or s > 1.0 or t < 0.0 or t > 1.0:
            s = 0.0
            t = _clip((x2e1 - x1e1) / e1e1, 0.0, 1.0)
            best = _norm3(
                x1[0] + e1[0] * t - x2[0], x1[1] + e1[1] * t - x2[1], x1[2] + e1[2] * t - x2[2]
            )
            pt = _clip((x2e1 + e1e2 - x1e1) / e1e1, 0.0, 1.0)
            d = _norm3(
                x1[0] + e1[0] * pt - x2[0] - e2[0],
                x1[1] + e1[1] * pt - x2[1] - e2[1],
                x1[2] + e1[2] * pt - x2[2] - e2[2],
            )
            if d < best:
                s = 1.0
                t = pt
                best = d
            ps = _clip((x1e2 - x2e2) / e2e2, 0.0, 1.0)
            d = _norm3(
                x2[0] + ps * e2[0] - x1[0], x2[1] + ps * e2[1] - x1[1], x2[2] + ps * e2[2] - x1[2]
            )
            if d < best:
                s = ps
                t = 0.0
                best = d
            ps = _clip((x1e2 + e1e2 - x2e2) / e2e2, 0.0, 1.0)
            d = _norm3(
                x2[0] + ps * e2[0] - x1[0] - e1[0],
                x2[1] + ps * e2[1] - x1[1] - e1[1],
                x2[2] + ps * e2[2] - x1[2] - e1[2],
            )
            if d < best:
                s = ps
                t = 1.0
    return (
        x2[0] + s * e2[0] - x1[0] - t * e1[0],
        x2[1] + s * e2[1] - x1[1] - t * e1[1],
        x2[2] + s * e2[2] - x1[2] - t * e1[2],
    )


@njit(cache=True, error_model="numpy")
def _rods_far_apart(x1, ws1, x2, ws2):
    """PyElastica's AABB pruning: boxes around all nodes grown by max radius + max
    element length. True when the boxes do not intersect."""
    ne1 = x1.shape[1] - 1
    ne2 = x2.shape[1] - 1
    grow1 = np.max(ws1[W_RAD, :ne1]) + np.max(ws1[W_LEN, :ne1])
    grow2 = np.max(ws2[W_RAD, :ne2]) + np.max(ws2[W_LEN, :ne2])
    for i in range(3):
        lo1 = np.min(x1[i]) - grow1
        hi1 = np.max(x1[i]) + grow1
        lo2 = np.min(x2[i]) - grow2
        hi2 = np.max(x2[i]) + grow2
        if hi2 < lo1 or lo2 > hi1:
            return True
    return False


@njit(cache=True, error_model="numpy")
def rod_rod_contact(x1, v1, int_f1, ext_f1, ws1, x2, v2, int_f2, ext_f2, ws2, k_c, nu_c):
    """Penalty contact between the elements of two rods (PyElastica ``RodRodContact``).

    x*, v*: (3, n*+1) [m], [m/s]; int_f*, ext_f*: (3, n*+1) [N] (ext_f*
    updated); ws*: packed workspaces with this step's W_LEN, W_TAN, W_RAD;
    k_c [N/m], nu_c [N s/m]. The rods may have different n. Element pairs are
    visited in PyElastica's order and each pair sees the forces added by the
    pairs before it. Returns True when the AABB test pruned the pair of rods.
    """
    if _rods_far_apart(x1, ws1, x2, ws2):
        return True
    n1 = x1.shape[1] - 1
    n2 = x2.shape[1] - 1
    for i in range(n1):
        l1 = ws1[W_LEN, i]
        xa = (x1[0, i], x1[1, i], x1[2, i])
        ea = (l1 * ws1[W_TAN + 0, i], l1 * ws1[W_TAN + 1, i], l1 * ws1[W_TAN + 2, i])
        for j in range(n2):
            l2 = ws2[W_LEN, j]
            radii_sum = ws1[W_RAD, i] + ws2[W_RAD, j]
            length_sum = l1 + l2
            dx0 = x1[0, i] - x2[0, j]
            dx1 = x1[1, i] - x2[1, j]
            dx2 = x1[2, i] - x2[2, j]
            if _norm3(dx0, dx1, dx2) >= radii_sum + length_sum:
                continue
            xb = (x2[0, j], x2[1, j], x2[2, j])
            eb = (l2 * ws2[W_TAN + 0, j], l2 * ws2[W_TAN + 1, j], l2 * ws2[W_TAN + 2, j])
            d0, d1, d2 = _segment_distance(xa, ea, xb, eb)
            dlen = _norm3(d0, d1, d2)
            d0 /= dlen
            d1 /= dlen
            d2 /= dlen
            gamma = radii_sum - dlen
            if gamma < -1e-5:
                continue
            normal_force = 0.0
            closing = 0.0
            for c in range(3):
                f_one = 0.5 * (
                    ((ext_f1[c, i] + ext_f1[c, i + 1]) + int_f1[c, i]) + int_f1[c, i + 1]
                )
                f_two = 0.5 * (
                    ((ext_f2[c, j] + ext_f2[c, j + 1]) + int_f2[c, j]) + int_f2[c, j + 1]
                )
                dc = d0 if c == 0 else (d1 if c == 1 else d2)
                normal_force += (-f_one + f_two) * dc
                iv = 0.5 * ((v1[c, i] + v1[c, i + 1]) - (v2[c, j] + v2[c, j + 1]))
                closing += iv * dc
            normal_force = abs(min(normal_force, 0.0))
            mask = (gamma > 0.0) * 1.0
            damping = nu_c * closing
            mag = normal_force + 0.5 * mask * (damping + k_c * gamma)
            fc = (mag * d0, mag * d1, mag * d2)
            for c in range(3):
                if i == 0:
                    ext_f1[c, i] -= fc[c] * 2 / 3
                    ext_f1[c, i + 1] -= fc[c] * 4 / 3
                elif i == n1 - 1:
                    ext_f1[c, i] -= fc[c] * 4 / 3
                    ext_f1[c, i + 1] -= fc[c] * 2 / 3
                else:
                    ext_f1[c, i] -= fc[c]
                    ext_f1[c, i + 1] -= fc[c]
                if j == 0:
                    ext_f2[c, j] += fc[c] * 2 / 3
                    ext_f2[c, j + 1] += fc[c] * 4 / 3
                elif j == n2 - 1:
                    ext_f2[c, j] += fc[c] * 4 / 3
                    ext_f2[c, j + 1] += fc[c] * 2 / 3
                else:
                    ext_f2[c, j] += fc[c]
                    ext_f2[c, j + 1] += fc[c]
    return False
