"""Position-Verlet time integration of a Cosserat rod: the kinematic half drift
(positions and directors), the kick with PyElastica's ``AnalyticalLinearDamper``,
and clamped bases (``OneEndFixedBC``).

Part of the kernels of :mod:`sim.rod.kernels` (see its module doc for the
layout, the order of one step and the exactness argument)."""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.rod.arithmetic import _JIT, _div
from sim.rod.layout import (
    DAMP_PHYSICAL,
    DAMP_UNIFORM,
    P_DAMP_V,
    P_DAMP_W,
    P_INV_MASS,
    P_JINV,
    P_MASS,
    W_DIL,
    W_ROT,
)


@njit(**_JIT)
def half_drift(x, v, Q, w, half_dt, ws, L, ne, recompute):
    """Kinematic half step of every lane: ``x += half_dt v`` and
    ``Q <- R(half_dt ω) Q`` (Rodrigues). half_dt [s]; ws rows W_ROT.. cache R;
    ``recompute=False`` reuses the cached R (valid only when ω has not changed
    since the last drift). L, ne: lanes and elements as np.uint64."""
    nnl = (ne + np.uint64(1)) * L
    nel = ne * L
    for i in range(3):
        for j in range(nnl):
            x[i, j] += half_dt * v[i, j]
    if recompute:
        for j in range(nel):
            v0 = w[0, j]
            v1 = w[1, j]
            v2 = w[2, j]
            theta = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            den = theta + 1e-14
            rcp = 1.0 / den
            v0 = _div(v0, den, rcp)
            v1 = _div(v1, den, rcp)
            v2 = _div(v2, den, rcp)
            theta *= half_dt
            ws[W_ROT + 0, j] = v0
            ws[W_ROT + 1, j] = v1
            ws[W_ROT + 2, j] = v2
            ws[W_ROT + 3, j] = theta
        # libm calls: scalar, in a loop of their own
        for j in range(nel):
            theta = ws[W_ROT + 3, j]
            ws[W_ROT + 4, j] = np.sin(theta)
            ws[W_ROT + 5, j] = 1.0 - np.cos(theta)
        # the rotation, cached for the next drift, and applied to Q in the same pass
        for j in range(nel):
            v0 = ws[W_ROT + 0, j]
            v1 = ws[W_ROT + 1, j]
            v2 = ws[W_ROT + 2, j]
            s = ws[W_ROT + 4, j]
            c1 = ws[W_ROT + 5, j]
            r00 = 1.0 - c1 * (v1 * v1 + v2 * v2)
            r11 = 1.0 - c1 * (v0 * v0 + v2 * v2)
            r22 = 1.0 - c1 * (v0 * v0 + v1 * v1)
            r01 = s * v2 + c1 * v0 * v1
            r10 = -s * v2 + c1 * v0 * v1
            r02 = -s * v1 + c1 * v0 * v2
            r20 = s * v1 + c1 * v0 * v2
            r12 = s * v0 + c1 * v1 * v2
            r21 = -s * v0 + c1 * v1 * v2
            ws[W_ROT + 0, j] = r00
            ws[W_ROT + 1, j] = r01
            ws[W_ROT + 2, j] = r02
            ws[W_ROT + 3, j] = r10
            ws[W_ROT + 4, j] = r11
            ws[W_ROT + 5, j] = r12
            ws[W_ROT + 6, j] = r20
            ws[W_ROT + 7, j] = r21
            ws[W_ROT + 8, j] = r22
            q00 = Q[0, j]
            q01 = Q[1, j]
            q02 = Q[2, j]
            q10 = Q[3, j]
            q11 = Q[4, j]
            q12 = Q[5, j]
            q20 = Q[6, j]
            q21 = Q[7, j]
            q22 = Q[8, j]
            Q[0, j] = r00 * q00 + r01 * q10 + r02 * q20
            Q[1, j] = r00 * q01 + r01 * q11 + r02 * q21
            Q[2, j] = r00 * q02 + r01 * q12 + r02 * q22
            Q[3, j] = r10 * q00 + r11 * q10 + r12 * q20
            Q[4, j] = r10 * q01 + r11 * q11 + r12 * q21
            Q[5, j] = r10 * q02 + r11 * q12 + r12 * q22
            Q[6, j] = r20 * q00 + r21 * q10 + r22 * q20
            Q[7, j] = r20 * q01 + r21 * q11 + r22 * q21
            Q[8, j] = r20 * q02 + r21 * q12 + r22 * q22
        return
    for j in range(nel):
        q00 = Q[0, j]
        q01 = Q[1, j]
        q02 = Q[2, j]
        q10 = Q[3, j]
        q11 = Q[4, j]
        q12 = Q[5, j]
        q20 = Q[6, j]
        q21 = Q[7, j]
        q22 = Q[8, j]
        for i in range(3):
            r0 = ws[W_ROT + 3 * i, j]
            r1 = ws[W_ROT + 3 * i + 1, j]
            r2 = ws[W_ROT + 3 * i + 2, j]
            Q[3 * i + 0, j] = r0 * q00 + r1 * q10 + r2 * q20
            Q[3 * i + 1, j] = r0 * q01 + r1 * q11 + r2 * q21
            Q[3 * i + 2, j] = r0 * q02 + r1 * q12 + r2 * q22


@njit(**_JIT)
def kick_and_damp(v, w, int_f, ext_f, int_t, ext_t, prm, ws, dt, L, ne, clamp, damp_mode):
    """``v += dt F / m``; ``ω += dt J⁻¹ τ e``; clamped lanes' base rates set to 0;
    then ``AnalyticalLinearDamper``: v *= c_v; ω *= c_ω (DAMP_UNIFORM) or
    c_ω ** e (DAMP_PHYSICAL); nothing for DAMP_NONE. clamp (L,) bool."""
    nnl = (ne + np.uint64(1)) * L
    nel = ne * L
    for i in range(3):
        for j in range(nnl):
            v[i, j] += dt * _div(int_f[i, j] + ext_f[i, j], prm[P_MASS, j], prm[P_INV_MASS, j])
    for i in range(3):
        for j in range(nel):
            w[i, j] += dt * ((prm[P_JINV + i, j] * (int_t[i, j] + ext_t[i, j])) * ws[W_DIL, j])
    for j in range(L):
        if clamp[j]:
            for i in range(3):
                v[i, j] = 0.0
                w[i, j] = 0.0
    if damp_mode != DAMP_UNIFORM and damp_mode != DAMP_PHYSICAL:
        return
    for i in range(3):
        for j in range(nnl):
            v[i, j] *= prm[P_DAMP_V, j]
    if damp_mode == DAMP_UNIFORM:
        for i in range(3):
            for j in range(nel):
                w[i, j] *= prm[P_DAMP_W + i, j]
    else:
        for i in range(3):
            for j in range(nel):
                w[i, j] *= prm[P_DAMP_W + i, j] ** ws[W_DIL, j]


@njit(**_JIT)
def fix_base_values(x, Q, clamp, clamp_x, clamp_Q, L):
    """Clamped lanes: node 0 at clamp_x (3, L), element 0's directors clamp_Q (9, L)."""
    for j in range(L):
        if clamp[j]:
            for i in range(3):
                x[i, j] = clamp_x[i, j]
            for i in range(9):
                Q[i, j] = clamp_Q[i, j]
