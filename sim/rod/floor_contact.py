"""Rod–plane (floor) contact of the rod kernels, with anisotropic kinetic and static friction
(PyElastica's ``RodPlaneContact(WithAnisotropicFriction)``).

Part of the kernels of :mod:`sim.rod.kernels` (see its module doc)."""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.rod.arithmetic import _JIT, _THIRD, _div, _sign
from sim.rod.layout import (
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
    P_INV_MSUM,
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
    W_RAD,
    W_TAN,
)


@njit(**_JIT, inline="always")
def _slip_function(speed, tol, rcp_tol):
    """1 below the slip tolerance, falling linearly to 0 at twice it [-];
    rcp_tol = 1 / tol."""
    return np.fabs(1.0 - min(1.0, _div(speed, tol, rcp_tol) - 1.0)) if np.fabs(speed) > tol else 1.0


@njit(**_JIT)
def _elements_to_nodes(ws, row, ext_f, L, ne):
    """ext_f += half of element vector ws[row:row+3] on each of its two nodes, in
    PyElastica's order (node k: + half of element k-1, then of k)."""
    nel = ne * L
    for i in range(3):
        for j in range(L):
            ext_f[i, j] += 0.5 * ws[row + i, j]
        for j in range(L, nel):
            ext_f[i, j] = (ext_f[i, j] + 0.5 * ws[row + i, j - L]) + 0.5 * ws[row + i, j]
        for j in range(nel, nel + L):
            ext_f[i, j] += 0.5 * ws[row + i, j - L]


@njit(**_JIT)
def _elements_to_nodes2(ws, row_a, row_b, ext_f, L, ne):
    """:func:`_elements_to_nodes` of ws[row_a:row_a+3], then of ws[row_b:row_b+3], in
    one pass (each node's four additions in the same order, so the same bits)."""
    nel = ne * L
    for i in range(3):
        for j in range(L):
            ext_f[i, j] = (ext_f[i, j] + 0.5 * ws[row_a + i, j]) + 0.5 * ws[row_b + i, j]
        for j in range(L, nel):
            ext_f[i, j] = (
                ((ext_f[i, j] + 0.5 * ws[row_a + i, j - L]) + 0.5 * ws[row_a + i, j])
                + 0.5 * ws[row_b + i, j - L]
            ) + 0.5 * ws[row_b + i, j]
        for j in range(nel, nel + L):
            ext_f[i, j] = (ext_f[i, j] + 0.5 * ws[row_a + i, j - L]) + 0.5 * ws[row_b + i, j - L]


@njit(**_JIT, inline="always")
def _element_total(int_f, ext_f, i, j, L, nel):
    """PyElastica's ``_node_to_element_mass_or_force`` of int_f + ext_f, component i of
    element column j: :func:`_element_totals`' value there, same operations."""
    a = int_f[i, j] + ext_f[i, j]
    b = int_f[i, j + L] + ext_f[i, j + L]
    t = 0.5 * (a + b)
    t = t + 0.5 * a if j < L else t
    return t + 0.5 * b if j >= nel - L else t


@njit(**_JIT)
def _element_totals(int_f, ext_f, ws, row, L, ne):
    """ws[row:row+3] = PyElastica's ``_node_to_element_mass_or_force`` of int_f + ext_f."""
    nel = ne * L
    for i in range(3):
        for j in range(nel):
            ws[row + i, j] = 0.5 * (
                (int_f[i, j] + ext_f[i, j]) + (int_f[i, j + L] + ext_f[i, j + L])
            )
        for j in range(L):
            ws[row + i, j] += 0.5 * (int_f[i, j] + ext_f[i, j])
        for j in range(nel - L, nel):
            ws[row + i, j] += 0.5 * (int_f[i, j + L] + ext_f[i, j + L])


@njit(**_JIT)
def plane_contact(x, v, Q, w, prm, ws, int_f, int_t, ext_f, ext_t, plane, contact,
                  with_friction, L, ne):
    """Rod–plane contact and, with_friction, anisotropic Coulomb friction
    (PyElastica's ``RodPlaneContact`` / ``RodPlaneContactWithAnisotropicFriction``).

    plane: (6,) origin [m] + unit normal; contact: (10,) packed (k, nu, slip
    tol, kinetic μ forward/backward/sideways, static μ forward/backward/
    sideways, surface tol); int_f, int_t: this step's internal loads; ext_f,
    ext_t updated in place."""
    nel = ne * L
    o0 = plane[PL_ORIGIN]
    o1 = plane[PL_ORIGIN + 1]
    o2 = plane[PL_ORIGIN + 2]
    nx = plane[PL_NORMAL]
    ny = plane[PL_NORMAL + 1]
    nz = plane[PL_NORMAL + 2]
    k_c = contact[C_K]
    nu_c = contact[C_NU]
    surf_tol = contact[C_SURF_TOL]
    for j in range(nel):
        jn = j + L
        # the element's share of the node forces (_element_totals, in this pass)
        f0 = _element_total(int_f, ext_f, 0, j, L, nel)
        f1 = _element_total(int_f, ext_f, 1, j, L, nel)
        f2 = _element_total(int_f, ext_f, 2, j, L, nel)
        fn = nx * f0 + ny * f1 + nz * f2
        pos = fn > 0.0
        r0 = 0.0 if pos else -(nx * fn)
        r1 = 0.0 if pos else -(ny * fn)
        r2 = 0.0 if pos else -(nz * fn)
        p0 = 0.5 * (x[0, jn] + x[0, j])
        p1 = 0.5 * (x[1, jn] + x[1, j])
        p2 = 0.5 * (x[2, jn] + x[2, j])
        dist = nx * (p0 - o0) + ny * (p1 - o1) + nz * (p2 - o2)
        gap = dist - ws[W_RAD, j]
        pen = min(gap, 0.0)
        m0 = prm[P_MASS, j]
        m1 = prm[P_MASS, jn]
        msum = m1 + m0
        rcp_m = prm[P_INV_MSUM, j]
        ev0 = _div(m1 * v[0, jn] + m0 * v[0, j], msum, rcp_m)
        ev1 = _div(m1 * v[1, jn] + m0 * v[1, j], msum, rcp_m)
        ev2 = _div(m1 * v[2, jn] + m0 * v[2, j], msum, rcp_m)
        vn = nx * ev0 + ny * ev1 + nz * ev2
        ws[W_C_FB + 0, j] = ev0
        ws[W_C_FB + 1, j] = ev1
        ws[W_C_FB + 2, j] = ev2
        off = gap > surf_tol
        ws[W_C_OFF, j] = 1.0 if off else 0.0
        ws[W_C_NMAG, j] = 0.0 if off else np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        ws[W_C_FA + 0, j] = 0.0 if off else (r0 + (-k_c) * (nx * pen)) + (-nu_c) * (nx * vn)
        ws[W_C_FA + 1, j] = 0.0 if off else (r1 + (-k_c) * (ny * pen)) + (-nu_c) * (ny * vn)
        ws[W_C_FA + 2, j] = 0.0 if off else (r2 + (-k_c) * (nz * pen)) + (-nu_c) * (nz * vn)
    _elements_to_nodes(ws, W_C_FA, ext_f, L, ne)
    if with_friction:
        _kinetic_friction(Q, w, ws, nx, ny, nz, contact, L, ne)
        _elements_to_nodes2(ws, W_C_FA, W_C_FD, ext_f, L, ne)
        # (the element totals of the forces so far, and the rolling force's
        # torque, inside the static friction's pass)
        _static_friction(Q, ws, int_f, ext_f, int_t, ext_t, nx, ny, nz, contact, L, ne)
        _elements_to_nodes2(ws, W_C_FA, W_C_FB, ext_f, L, ne)


@njit(**_JIT)
def _kinetic_friction(Q, w, ws, nx, ny, nz, contact, L, ne):
    """Kinetic friction: axial element force -> FA, rolling -> FD; writes the
    axial and rolling directions and slip functions for the statics."""
    slip_tol = contact[C_SLIP_TOL]
    rcp_tol = 1.0 / slip_tol
    kin_f = contact[C_KIN_F]
    kin_b = contact[C_KIN_B]
    kin_s = contact[C_KIN_S]
    nel = ne * L
    for j in range(nel):
        t0 = ws[W_TAN + 0, j]
        t1 = ws[W_TAN + 1, j]
        t2 = ws[W_TAN + 2, j]
        tn = nx * t0 + ny * t1 + nz * t2
        tp0 = t0 - nx * tn
        tp1 = t1 - ny * tn
        tp2 = t2 - nz * tn
        inv = 1 / (np.sqrt(tp0 * tp0 + tp1 * tp1 + tp2 * tp2) + 1e-14)
        a0 = inv * tp0
        a1 = inv * tp1
        a2 = inv * tp2
        ws[W_C_AXIAL + 0, j] = a0
        ws[W_C_AXIAL + 1, j] = a1
        ws[W_C_AXIAL + 2, j] = a2
        ev0 = ws[W_C_FB + 0, j]
        ev1 = ws[W_C_FB + 1, j]
        ev2 = ws[W_C_FB + 2, j]
        va = ev0 * a0 + ev1 * a1 + ev2 * a2
        vax0 = va * a0
        vax1 = va * a1
        vax2 = va * a2
        sgn = _sign(va)
        kin_mu = 0.5 * (kin_f * (1 + sgn) + kin_b * (1 - sgn))
        slip_ax = _slip_function(np.sqrt(vax0 * vax0 + vax1 * vax1 + vax2 * vax2), slip_tol,
                                 rcp_tol)
        ws[W_C_SLIPAX, j] = slip_ax
        rd0 = a1 * nz - a2 * ny
        rd1 = a2 * nx - a0 * nz
        rd2 = a0 * ny - a1 * nx
        ws[W_C_ROLL + 0, j] = rd0
        ws[W_C_ROLL + 1, j] = rd1
        ws[W_C_ROLL + 2, j] = rd2
        rad = ws[W_RAD, j]
        arm0 = -nx * rad
        arm1 = -ny * rad
        arm2 = -nz * rad
        vr = ev0 * rd0 + ev1 * rd1 + ev2 * rd2
        q00, q01, q02 = Q[0, j], Q[1, j], Q[2, j]
        q10, q11, q12 = Q[3, j], Q[4, j], Q[5, j]
        q20, q21, q22 = Q[6, j], Q[7, j], Q[8, j]
        qa0 = q00 * arm0 + q01 * arm1 + q02 * arm2
        qa1 = q10 * arm0 + q11 * arm1 + q12 * arm2
        qa2 = q20 * arm0 + q21 * arm1 + q22 * arm2
        w0 = w[0, j]
        w1 = w[1, j]
        w2 = w[2, j]
        c0 = w1 * qa2 - w2 * qa1
        c1 = w2 * qa0 - w0 * qa2
        c2 = w0 * qa1 - w1 * qa0
        rv0 = q00 * c0 + q10 * c1 + q20 * c2
        rv1 = q01 * c0 + q11 * c1 + q21 * c2
        rv2 = q02 * c0 + q12 * c1 + q22 * c2
        slip_mag = vr + (rv0 * rd0 + rv1 * rd1 + rv2 * rd2)
        sr0 = slip_mag * rd0
        sr1 = slip_mag * rd1
        sr2 = slip_mag * rd2
        slip_roll = _slip_function(np.sqrt(sr0 * sr0 + sr1 * sr1 + sr2 * sr2), slip_tol,
                                   rcp_tol)
        ws[W_C_SLIPROLL, j] = slip_roll
        u0 = sr0 + vax0
        u1 = sr1 + vax1
        u2 = sr2 + vax2
        un0 = u0 + 1e-14
        un1 = u1 + 1e-14
        un2 = u2 + 1e-14
        unorm = np.sqrt(un0 * un0 + un1 * un1 + un2 * un2)
        rcp_u = 1.0 / unorm
        u0 = _div(u0, unorm, rcp_u)
        u1 = _div(u1, unorm, rcp_u)
        u2 = _div(u2, unorm, rcp_u)
        nmag = ws[W_C_NMAG, j]
        off = ws[W_C_OFF, j] != 0.0
        sa = (((1.0 - slip_ax) * kin_mu) * nmag) * (u0 * a0 + u1 * a1 + u2 * a2)
        sr = (((1.0 - slip_roll) * kin_s) * nmag) * (u0 * rd0 + u1 * rd1 + u2 * rd2)
        ws[W_C_FA + 0, j] = 0.0 if off else -(sa * a0)
        ws[W_C_FA + 1, j] = 0.0 if off else -(sa * a1)
        ws[W_C_FA + 2, j] = 0.0 if off else -(sa * a2)
        ws[W_C_FD + 0, j] = 0.0 if off else -(sr * rd0)
        ws[W_C_FD + 1, j] = 0.0 if off else -(sr * rd1)
        ws[W_C_FD + 2, j] = 0.0 if off else -(sr * rd2)


@njit(**_JIT)
def _static_friction(Q, ws, int_f, ext_f, int_t, ext_t, nx, ny, nz, contact, L, ne):
    """Kinetic rolling torque (FD) of each element, then static friction: axial ->
    FA, rolling -> FB, and the rolling force's torque Q (arm × FB) added to ext_t
    (:func:`_add_arm_torques`'s addition, after this one's, as before). The
    element force totals (:func:`_element_totals` of int_f + ext_f) are taken
    in this pass."""
    st_f = contact[C_ST_F]
    st_b = contact[C_ST_B]
    st_s = contact[C_ST_S]
    nel = ne * L
    for j in range(nel):
        q00, q01, q02 = Q[0, j], Q[1, j], Q[2, j]
        q10, q11, q12 = Q[3, j], Q[4, j], Q[5, j]
        q20, q21, q22 = Q[6, j], Q[7, j], Q[8, j]
        rad = ws[W_RAD, j]
        g0, g1, g2 = _arm_torque(Q, ws, W_C_FD, nx, ny, nz, j)
        e0 = ext_t[0, j] + g0
        e1 = ext_t[1, j] + g1
        e2 = ext_t[2, j] + g2
        f0 = _element_total(int_f, ext_f, 0, j, L, nel)
        f1 = _element_total(int_f, ext_f, 1, j, L, nel)
        f2 = _element_total(int_f, ext_f, 2, j, L, nel)
        a0 = ws[W_C_AXIAL + 0, j]
        a1 = ws[W_C_AXIAL + 1, j]
        a2 = ws[W_C_AXIAL + 2, j]
        fa = f0 * a0 + f1 * a1 + f2 * a2
        sgn = _sign(fa)
        st_mu = 0.5 * (st_f * (1 + sgn) + st_b * (1 - sgn))
        nmag = ws[W_C_NMAG, j]
        max_f = (ws[W_C_SLIPAX, j] * st_mu) * nmag
        mag = min(np.fabs(fa), max_f) * sgn
        rd0 = ws[W_C_ROLL + 0, j]
        rd1 = ws[W_C_ROLL + 1, j]
        rd2 = ws[W_C_ROLL + 2, j]
        tt0 = int_t[0, j] + e0
        tt1 = int_t[1, j] + e1
        tt2 = int_t[2, j] + e2
        tl0 = q00 * tt0 + q10 * tt1 + q20 * tt2
        tl1 = q01 * tt0 + q11 * tt1 + q21 * tt2
        tl2 = q02 * tt0 + q12 * tt1 + q22 * tt2
        torque_ax = tl0 * a0 + tl1 * a1 + tl2 * a2
        fr = f0 * rd0 + f1 * rd1 + f2 * rd2
        noslip = -(_div(rad * fr - 2.0 * torque_ax, 3.0, _THIRD) / rad)
        max_r = (ws[W_C_SLIPROLL, j] * st_s) * nmag
        mag_r = min(np.fabs(noslip), max_r) * _sign(noslip)
        off = ws[W_C_OFF, j] != 0.0
        ws[W_C_FA + 0, j] = 0.0 if off else -(mag * a0)
        ws[W_C_FA + 1, j] = 0.0 if off else -(mag * a1)
        ws[W_C_FA + 2, j] = 0.0 if off else -(mag * a2)
        b0 = 0.0 if off else mag_r * rd0
        b1 = 0.0 if off else mag_r * rd1
        b2 = 0.0 if off else mag_r * rd2
        ws[W_C_FB + 0, j] = b0
        ws[W_C_FB + 1, j] = b1
        ws[W_C_FB + 2, j] = b2
        # _add_arm_torques of FB: Q (arm × FB), arm = -normal · radius
        arm0 = -nx * rad
        arm1 = -ny * rad
        arm2 = -nz * rad
        c0 = arm1 * b2 - arm2 * b1
        c1 = arm2 * b0 - arm0 * b2
        c2 = arm0 * b1 - arm1 * b0
        ext_t[0, j] = e0 + (q00 * c0 + q01 * c1 + q02 * c2)
        ext_t[1, j] = e1 + (q10 * c0 + q11 * c1 + q12 * c2)
        ext_t[2, j] = e2 + (q20 * c0 + q21 * c1 + q22 * c2)


@njit(**_JIT, inline="always")
def _arm_torque(Q, ws, row, nx, ny, nz, j):
    """Q (arm × F) at column j for the element force F in ws[row:row+3], with the
    contact point arm = -normal · radius (material frame, 3-tuple)."""
    rad = ws[W_RAD, j]
    arm0 = -nx * rad
    arm1 = -ny * rad
    arm2 = -nz * rad
    f0 = ws[row + 0, j]
    f1 = ws[row + 1, j]
    f2 = ws[row + 2, j]
    c0 = arm1 * f2 - arm2 * f1
    c1 = arm2 * f0 - arm0 * f2
    c2 = arm0 * f1 - arm1 * f0
    return (Q[0, j] * c0 + Q[1, j] * c1 + Q[2, j] * c2,
            Q[3, j] * c0 + Q[4, j] * c1 + Q[5, j] * c2,
            Q[6, j] * c0 + Q[7, j] * c1 + Q[8, j] * c2)


@njit(**_JIT)
def _add_arm_torques(Q, ws, row, ext_t, nx, ny, nz, L, ne):
    """ext_t += Q (arm × F) for the element force F in ws[row:row+3]."""
    nel = ne * L
    for j in range(nel):
        t0, t1, t2 = _arm_torque(Q, ws, row, nx, ny, nz, j)
        ext_t[0, j] += t0
        ext_t[1, j] += t1
        ext_t[2, j] += t2
