"""Per-rod numba building blocks of the Cosserat-rod engine (PyElastica 1.0.0 scheme).

Every function here is ``@njit(cache=True, error_model="numpy")`` (no
division-by-zero checks; the bits are unchanged), works on the arrays of ONE
rod, writes into preallocated outputs and never allocates, so that another
compiled loop can call it inside ``prange`` over a batch. The batched engine
(:mod:`sim.rod_system`) and the CyberOctopus loop both compose them.

Layout (STYLE.md): nodes (3, n+1), elements (3, n), directors (3, 3, n) with
row i = director d_i in lab coordinates, Voronoi points (3, n-1); float64.
``x[b, m]`` of a (B, M, 3, n+1) batch is such a (3, n+1) view. Parameters and
workspace of one rod are packed row-wise (see :mod:`sim._rod_layout`):
``prm`` (N_PRM, n+1) and ``ws`` (N_WS, n+1).

One Position-Verlet step (PyElastica ``PositionVerlet``), in this order::

    half_drift(x, v, Q, w, dt/2, ws, recompute)   # x += dt/2 v; Q <- R(dt/2 ω) Q
    (constrain values)
    update_geometry(x, Q, prm, ws)                # l, t, r, e, ε, σ, κ
    internal_loads(x, v, Q, w, prm, ws, extra_n, extra_tau, int_f, int_t)
    external loads, in the caller's fixed order:  # each adds into ext_f/ext_t
        add_gravity, fixed_joint, rod_rod_contact, plane_contact, ...
    kick(v, w, int_f, ext_f, int_t, ext_t, prm, ws, dt)
    (constrain rates)
    damp(v, w, prm, ws, mode)
    half_drift(x, v, Q, w, dt/2, ws, True)
    (constrain values)
    zero_loads(ext_f, ext_t)

Contact kernels read the forces already present, so the order of external
loads is part of the model. The second half drift of a step and the first of
the next one use the same ω, so the first drift of every step but the very
first may pass ``recompute_rotation=False`` and reuse the cached matrix (same
bits, one sin/cos fewer per element-step).

Exactness: each kernel performs PyElastica's floating-point operations in
PyElastica's order (no fastmath, no contraction to FMA), so that trajectories
agree bit for bit. Where PyElastica multiplies by the zero off-diagonal
entries of its diagonal S, B, J, J⁻¹ matrices we skip the product: adding an
exact zero does not change the sum. ``half_drift_fast``,
``update_geometry_fast`` and ``internal_loads_fast`` (used together) are the
fast mode: series instead of libm calls and reciprocals instead of repeated
divisions, each within ~1 ulp (docs/engine.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim._rod_contact import plane_contact, rod_rod_contact
from sim._rod_joint import (
    fixed_joint,
    sphere_gravity,
    sphere_half_drift,
    sphere_kick,
)
from sim._rod_layout import (
    DAMP_PHYSICAL,
    DAMP_UNIFORM,
    DIV_NONFINITE,
    DIV_OK,
    DIV_OUT_OF_BOUNDS,
    P_BEND,
    P_DAMP_V,
    P_DAMP_W,
    P_INV_REST_LEN,
    P_INV_REST_VOR,
    P_J,
    P_JINV,
    P_MASS,
    P_REST_KAPPA,
    P_REST_LEN,
    P_REST_SIGMA,
    P_REST_VOR,
    P_SHEAR,
    P_VOLUME,
    W_COUPLE,
    W_CSTRESS,
    W_DIL,
    W_DILRATE,
    W_INV_DIL,
    W_KAPPA,
    W_LEN,
    W_RAD,
    W_ROT,
    W_SIGMA,
    W_STRESS,
    W_TAN,
    W_TMP,
    W_TWIST2D,
    W_TWIST3D,
    W_VDIL,
)

__all__ = [
    "half_drift",
    "half_drift_fast",
    "update_geometry",
    "update_geometry_fast",
    "internal_loads",
    "internal_loads_fast",
    "add_gravity",
    "add_loads",
    "kick",
    "damp",
    "zero_loads",
    "fix_node_values",
    "fix_node_rates",
    "divergence_code",
    "plane_contact",
    "rod_rod_contact",
    "sphere_half_drift",
    "sphere_kick",
    "sphere_gravity",
    "fixed_joint",
]


@njit(cache=True, error_model="numpy")
def half_drift(x, v, Q, w, half_dt, ws, recompute_rotation):
    """Kinematic half step: ``x += half_dt v`` and ``Q <- R(half_dt ω) Q`` (Rodrigues).

    x: (3, n+1) positions [m], updated; v: (3, n+1) velocities [m/s];
    Q: (3, 3, n) directors, updated; w: (3, n) angular velocity in the
    material frame [rad/s]; half_dt [s] (= dt/2); ws: (N_WS, n+1) workspace,
    rows W_ROT.. cache R. ``recompute_rotation=False`` reuses the cached R
    (valid only when ω has not changed since the last drift).
    """
    _half_drift(x, v, Q, w, half_dt, ws, recompute_rotation, False)


@njit(cache=True, error_model="numpy")
def half_drift_fast(x, v, Q, w, half_dt, ws, recompute_rotation):
    """:func:`half_drift` of the fast mode: sin and 1 - cos of small angles by
    their Taylor series (within ~1 ulp, vectorisable) instead of libm calls."""
    _half_drift(x, v, Q, w, half_dt, ws, recompute_rotation, True)


@njit(cache=True, error_model="numpy")
def _half_drift(x, v, Q, w, half_dt, ws, recompute_rotation, fast):
    nn = x.shape[1]
    ne = Q.shape[2]
    for i in range(3):
        for k in range(nn):
            x[i, k] += half_dt * v[i, k]
    if recompute_rotation:
        for k in range(ne):
            v0 = w[0, k]
            v1 = w[1, k]
            v2 = w[2, k]
            theta = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            v0 /= theta + 1e-14
            v1 /= theta + 1e-14
            v2 /= theta + 1e-14
            theta *= half_dt
            if fast and theta < SERIES_MAX_ANGLE:
                s = _sin_series(theta)
                c1 = _one_minus_cos_series(theta)
            else:
                s = np.sin(theta)
                c1 = 1.0 - np.cos(theta)
            ws[W_ROT + 0, k] = 1.0 - c1 * (v1 * v1 + v2 * v2)
            ws[W_ROT + 4, k] = 1.0 - c1 * (v0 * v0 + v2 * v2)
            ws[W_ROT + 8, k] = 1.0 - c1 * (v0 * v0 + v1 * v1)
            ws[W_ROT + 1, k] = s * v2 + c1 * v0 * v1
            ws[W_ROT + 3, k] = -s * v2 + c1 * v0 * v1
            ws[W_ROT + 2, k] = -s * v1 + c1 * v0 * v2
            ws[W_ROT + 6, k] = s * v1 + c1 * v0 * v2
            ws[W_ROT + 5, k] = s * v0 + c1 * v1 * v2
            ws[W_ROT + 7, k] = -s * v0 + c1 * v1 * v2
    for k in range(ne):
        q00 = Q[0, 0, k]
        q01 = Q[0, 1, k]
        q02 = Q[0, 2, k]
        q10 = Q[1, 0, k]
        q11 = Q[1, 1, k]
        q12 = Q[1, 2, k]
        q20 = Q[2, 0, k]
        q21 = Q[2, 1, k]
        q22 = Q[2, 2, k]
        for i in range(3):
            r0 = ws[W_ROT + 3 * i, k]
            r1 = ws[W_ROT + 3 * i + 1, k]
            r2 = ws[W_ROT + 3 * i + 2, k]
            Q[i, 0, k] = r0 * q00 + r1 * q10 + r2 * q20
            Q[i, 1, k] = r0 * q01 + r1 * q11 + r2 * q21
            Q[i, 2, k] = r0 * q02 + r1 * q12 + r2 * q22


@njit(cache=True, error_model="numpy")
def update_geometry(x, Q, prm, ws):
    """Lengths, tangents, radius, dilatations, strains σ and κ of the current pose.

    x: (3, n+1) [m]; Q: (3, 3, n); prm: (N_PRM, n+1); ws: (N_WS, n+1), rows
    W_LEN, W_TAN, W_RAD, W_DIL, W_VDIL, W_SIGMA, W_KAPPA written. The radius is
    volume conserving, r = sqrt(V / (π l)); l carries PyElastica's +1e-14.
    """
    _update_geometry(x, Q, prm, ws, False)


@njit(cache=True, error_model="numpy")
def update_geometry_fast(x, Q, prm, ws):
    """:func:`update_geometry` of the fast mode: the angle between neighbouring
    frames and θ/sin θ from series in 1 - cos θ (within ~1 ulp) instead of arccos
    and sin."""
    _update_geometry(x, Q, prm, ws, True)


@njit(cache=True, error_model="numpy")
def _update_geometry(x, Q, prm, ws, fast):
    ne = Q.shape[2]
    for k in range(ne):
        d0 = x[0, k + 1] - x[0, k]
        d1 = x[1, k + 1] - x[1, k]
        d2 = x[2, k + 1] - x[2, k]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + 1e-14
        if fast:
            # one division, then products with reciprocals (≤ 1 ulp each)
            inv_len = 1.0 / length
            t0 = d0 * inv_len
            t1 = d1 * inv_len
            t2 = d2 * inv_len
            ws[W_RAD, k] = np.sqrt(prm[P_VOLUME, k] * inv_len * _INV_PI)
            e = length * prm[P_INV_REST_LEN, k]
            ws[W_INV_DIL, k] = prm[P_REST_LEN, k] * inv_len
        else:
            t0 = d0 / length
            t1 = d1 / length
            t2 = d2 / length
            ws[W_RAD, k] = np.sqrt(prm[P_VOLUME, k] / length / np.pi)
            e = length / prm[P_REST_LEN, k]
        ws[W_LEN, k] = length
        ws[W_TAN + 0, k] = t0
        ws[W_TAN + 1, k] = t1
        ws[W_TAN + 2, k] = t2
        ws[W_DIL, k] = e
        for i in range(3):
            qt = Q[i, 0, k] * t0 + Q[i, 1, k] * t1 + Q[i, 2, k] * t2
            ws[W_SIGMA + i, k] = e * qt - (1.0 if i == 2 else 0.0)
    nv = ne - 1
    for k in range(nv):
        if fast:
            ws[W_VDIL, k] = (0.5 * (ws[W_LEN, k + 1] + ws[W_LEN, k])) * prm[P_INV_REST_VOR, k]
        else:
            ws[W_VDIL, k] = (0.5 * (ws[W_LEN, k + 1] + ws[W_LEN, k])) / prm[P_REST_VOR, k]
    # rotation vector of Q_{k+1} Q_kᵀ (PyElastica _inv_rotate), then / D̂; the
    # libm calls sit in their own loop so that the two around it vectorise
    for k in range(nv):
        # rows of Q_k (p..) and Q_{k+1} (q..)
        p00, p01, p02 = Q[0, 0, k], Q[0, 1, k], Q[0, 2, k]
        p10, p11, p12 = Q[1, 0, k], Q[1, 1, k], Q[1, 2, k]
        p20, p21, p22 = Q[2, 0, k], Q[2, 1, k], Q[2, 2, k]
        q00, q01, q02 = Q[0, 0, k + 1], Q[0, 1, k + 1], Q[0, 2, k + 1]
        q10, q11, q12 = Q[1, 0, k + 1], Q[1, 1, k + 1], Q[1, 2, k + 1]
        q20, q21, q22 = Q[2, 0, k + 1], Q[2, 1, k + 1], Q[2, 2, k + 1]
        a00 = q00 * p00 + q01 * p01 + q02 * p02
        a11 = q10 * p10 + q11 * p11 + q12 * p12
        a22 = q20 * p20 + q21 * p21 + q22 * p22
        a21 = q20 * p10 + q21 * p11 + q22 * p12
        a12 = q10 * p20 + q11 * p21 + q12 * p22
        a02 = q00 * p20 + q01 * p21 + q02 * p22
        a20 = q20 * p00 + q21 * p01 + q22 * p02
        a10 = q10 * p00 + q11 * p01 + q12 * p02
        a01 = q00 * p10 + q01 * p11 + q02 * p12
        ws[W_KAPPA + 0, k] = a21 - a12
        ws[W_KAPPA + 1, k] = a02 - a20
        ws[W_KAPPA + 2, k] = a10 - a01
        trace = (a00 + a11) + a22
        trace = min(trace, 3.0)
        trace = max(trace, -1.0)
        ws[W_TMP, k] = 0.5 * trace - 0.5
    for k in range(nv):
        cos_theta = ws[W_TMP, k]
        if fast and cos_theta > 1.0 - SERIES_MAX_ONE_MINUS_COS:
            theta = _arccos_near_one(1.0 - cos_theta) + 1e-14
            ws[W_TMP, k] = -0.5 * theta / _sin_series(theta)
        else:
            theta = np.arccos(cos_theta) + 1e-14
            ws[W_TMP, k] = -0.5 * theta / np.sin(theta)
    for i in range(3):
        for k in range(nv):
            if fast:
                ws[W_KAPPA + i, k] = (ws[W_KAPPA + i, k] * ws[W_TMP, k]) * prm[P_INV_REST_VOR, k]
            else:
                ws[W_KAPPA + i, k] = (ws[W_KAPPA + i, k] * ws[W_TMP, k]) / prm[P_REST_VOR, k]


_INV_PI = 1.0 / np.pi
# Fast-mode series: below these bounds the truncated series are within ~1 ulp.
SERIES_MAX_ANGLE = 0.2  # [rad]; first omitted terms ~θ¹⁵/15!, θ¹⁶/16!
SERIES_MAX_ONE_MINUS_COS = 0.03  # y = 1 - cos θ; first omitted term ~0.012 (y/2)⁸

# Taylor coefficients (Horner form; multiplications only, no divisions)
_S3, _S5, _S7, _S9, _S11, _S13 = (-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0,
                                  -1.0 / 39916800.0, 1.0 / 6227020800.0)
_C2, _C4, _C6, _C8, _C10, _C12, _C14 = (0.5, -1.0 / 24.0, 1.0 / 720.0, -1.0 / 40320.0,
                                        1.0 / 3628800.0, -1.0 / 479001600.0,
                                        1.0 / 87178291200.0)


@njit(cache=True, error_model="numpy", inline="always")
def _sin_series(t):
    t2 = t * t
    return t + t * t2 * (_S3 + t2 * (_S5 + t2 * (_S7 + t2 * (_S9 + t2 * (_S11 + t2 * _S13)))))


@njit(cache=True, error_model="numpy", inline="always")
def _one_minus_cos_series(t):
    t2 = t * t
    return t2 * (_C2 + t2 * (_C4 + t2 * (_C6 + t2 * (_C8 + t2 * (_C10 + t2 * (_C12 + t2 * _C14))))))


@njit(cache=True, error_model="numpy", inline="always")
def _arccos_near_one(y):
    """arccos(1 - y) = sqrt(2y) Σ_k C(2k, k) / (4^k (2k+1)) (y/2)^k, for small y >= 0."""
    h = 0.5 * y
    poly = 1.0 + h * (1.0 / 6.0 + h * (3.0 / 40.0 + h * (5.0 / 112.0 + h * (35.0 / 1152.0 + h * (
        63.0 / 2816.0 + h * (231.0 / 13312.0 + h * (143.0 / 10240.0)))))))
    return np.sqrt(2.0 * y) * poly


@njit(cache=True, error_model="numpy")
def internal_loads(x, v, Q, w, prm, ws, extra_n, extra_tau, int_f, int_t):
    """Internal forces on nodes and torques on elements (PyElastica eq. order).

    Requires :func:`update_geometry` on the same (x, Q). x, v: (3, n+1);
    Q: (3, 3, n); w: (3, n) [rad/s, material frame]; extra_n: (3, n) extra
    internal force in the material frame at elements [N] (muscles), zeros when
    unused; extra_tau: (3, n-1) extra internal couple in the material frame at
    Voronoi points [N m], zeros when unused. Outputs: int_f (3, n+1) [N],
    int_t (3, n) [N m, material frame]. Writes ws rows W_STRESS, W_COUPLE,
    W_DILRATE, W_CSTRESS, W_TWIST2D, W_TWIST3D.

    n = S(σ - σ0) + extra_n, F = Δʰ(Qᵀ n / e); τ = B(κ - κ0) + extra_tau,
    torque = Δʰ(τ/ε³) + Aʰ((κ×τ) D̂/ε³) + (Q t × n) l̂ + (Jω/e)×ω + (Jω/e) ė/e.
    """
    _internal_loads(x, v, Q, w, prm, ws, extra_n, extra_tau, int_f, int_t, False)


@njit(cache=True, error_model="numpy")
def internal_loads_fast(x, v, Q, w, prm, ws, extra_n, extra_tau, int_f, int_t):
    """:func:`internal_loads` of the fast mode: products with 1/e instead of
    divisions by e (needs :func:`update_geometry_fast`)."""
    _internal_loads(x, v, Q, w, prm, ws, extra_n, extra_tau, int_f, int_t, True)


@njit(cache=True, error_model="numpy")
def _internal_loads(x, v, Q, w, prm, ws, extra_n, extra_tau, int_f, int_t, fast):
    ne = Q.shape[2]
    nv = ne - 1
    for k in range(ne):
        e = ws[W_DIL, k]
        for i in range(3):
            ws[W_STRESS + i, k] = (
                prm[P_SHEAR + i, k] * (ws[W_SIGMA + i, k] - prm[P_REST_SIGMA + i, k])
                + extra_n[i, k]
            )
        n0 = ws[W_STRESS + 0, k]
        n1 = ws[W_STRESS + 1, k]
        n2 = ws[W_STRESS + 2, k]
        if fast:
            inv_e = ws[W_INV_DIL, k]
            for i in range(3):
                ws[W_CSTRESS + i, k] = (Q[0, i, k] * n0 + Q[1, i, k] * n1 + Q[2, i, k] * n2) * inv_e
        else:
            for i in range(3):
                ws[W_CSTRESS + i, k] = (Q[0, i, k] * n0 + Q[1, i, k] * n1 + Q[2, i, k] * n2) / e
    for i in range(3):
        int_f[i, 0] = ws[W_CSTRESS + i, 0]
        for k in range(1, ne):
            int_f[i, k] = ws[W_CSTRESS + i, k] - ws[W_CSTRESS + i, k - 1]
        int_f[i, ne] = -ws[W_CSTRESS + i, ne - 1]

    for k in range(nv):
        for i in range(3):
            ws[W_COUPLE + i, k] = (
                prm[P_BEND + i, k] * (ws[W_KAPPA + i, k] - prm[P_REST_KAPPA + i, k])
                + extra_tau[i, k]
            )
        eps = ws[W_VDIL, k]
        inv_cube = 1.0 / (eps * eps * eps)
        k0 = ws[W_KAPPA + 0, k]
        k1 = ws[W_KAPPA + 1, k]
        k2 = ws[W_KAPPA + 2, k]
        c0 = ws[W_COUPLE + 0, k]
        c1 = ws[W_COUPLE + 1, k]
        c2 = ws[W_COUPLE + 2, k]
        rvl = prm[P_REST_VOR, k]
        ws[W_TWIST2D + 0, k] = c0 * inv_cube
        ws[W_TWIST2D + 1, k] = c1 * inv_cube
        ws[W_TWIST2D + 2, k] = c2 * inv_cube
        ws[W_TWIST3D + 0, k] = ((k1 * c2 - k2 * c1) * rvl) * inv_cube
        ws[W_TWIST3D + 1, k] = ((k2 * c0 - k0 * c2) * rvl) * inv_cube
        ws[W_TWIST3D + 2, k] = ((k0 * c1 - k1 * c0) * rvl) * inv_cube

    # Δʰ(τ/ε³) + Aʰ((κ×τ) D̂/ε³) with PyElastica's zero padding at both ends,
    # summed first as PyElastica does; the other three terms are added below
    for i in range(3):
        int_t[i, 0] = ws[W_TWIST2D + i, 0] + 0.5 * ws[W_TWIST3D + i, 0]
        for k in range(1, nv):
            int_t[i, k] = (ws[W_TWIST2D + i, k] - ws[W_TWIST2D + i, k - 1]) + 0.5 * (
                ws[W_TWIST3D + i, k] + ws[W_TWIST3D + i, k - 1]
            )
        int_t[i, nv] = -ws[W_TWIST2D + i, nv - 1] + 0.5 * ws[W_TWIST3D + i, nv - 1]
    for k in range(ne):
        rdv = x[0, k] * v[0, k] + x[1, k] * v[1, k] + x[2, k] * v[2, k]
        rdv1 = x[0, k + 1] * v[0, k + 1] + x[1, k + 1] * v[1, k + 1] + x[2, k + 1] * v[2, k + 1]
        r1dv = x[0, k + 1] * v[0, k] + x[1, k + 1] * v[1, k] + x[2, k + 1] * v[2, k]
        rdv_1 = x[0, k] * v[0, k + 1] + x[1, k] * v[1, k + 1] + x[2, k] * v[2, k + 1]
        if fast:
            inv_rl = prm[P_INV_REST_LEN, k]
            ws[W_DILRATE, k] = (rdv + rdv1 - rdv_1 - r1dv) * (ws[W_INV_DIL, k] * inv_rl * inv_rl)
        else:
            ws[W_DILRATE, k] = (rdv + rdv1 - rdv_1 - r1dv) / ws[W_LEN, k] / prm[P_REST_LEN, k]
    for k in range(ne):
        e = ws[W_DIL, k]
        erate = ws[W_DILRATE, k]
        inv_e = ws[W_INV_DIL, k] if fast else 0.0
        t0 = ws[W_TAN + 0, k]
        t1 = ws[W_TAN + 1, k]
        t2 = ws[W_TAN + 2, k]
        qt0 = Q[0, 0, k] * t0 + Q[0, 1, k] * t1 + Q[0, 2, k] * t2
        qt1 = Q[1, 0, k] * t0 + Q[1, 1, k] * t1 + Q[1, 2, k] * t2
        qt2 = Q[2, 0, k] * t0 + Q[2, 1, k] * t1 + Q[2, 2, k] * t2
        n0 = ws[W_STRESS + 0, k]
        n1 = ws[W_STRESS + 1, k]
        n2 = ws[W_STRESS + 2, k]
        rl = prm[P_REST_LEN, k]
        w0 = w[0, k]
        w1 = w[1, k]
        w2 = w[2, k]
        if fast:
            jw0 = (prm[P_J + 0, k] * w0) * inv_e
            jw1 = (prm[P_J + 1, k] * w1) * inv_e
            jw2 = (prm[P_J + 2, k] * w2) * inv_e
            un0 = (jw0 * erate) * inv_e
            un1 = (jw1 * erate) * inv_e
            un2 = (jw2 * erate) * inv_e
        else:
            jw0 = (prm[P_J + 0, k] * w0) / e
            jw1 = (prm[P_J + 1, k] * w1) / e
            jw2 = (prm[P_J + 2, k] * w2) / e
            un0 = (jw0 * erate) / e
            un1 = (jw1 * erate) / e
            un2 = (jw2 * erate) / e
        int_t[0, k] = ((int_t[0, k] + (qt1 * n2 - qt2 * n1) * rl) + (jw1 * w2 - jw2 * w1)) + un0
        int_t[1, k] = ((int_t[1, k] + (qt2 * n0 - qt0 * n2) * rl) + (jw2 * w0 - jw0 * w2)) + un1
        int_t[2, k] = ((int_t[2, k] + (qt0 * n1 - qt1 * n0) * rl) + (jw0 * w1 - jw1 * w0)) + un2


@njit(cache=True, error_model="numpy")
def add_gravity(prm, gravity, ext_f):
    """``ext_f += m g`` on every node. gravity: (3,) [m/s²]; ext_f: (3, n+1) [N]."""
    nn = ext_f.shape[1]
    for i in range(3):
        g = gravity[i]
        for k in range(nn):
            ext_f[i, k] += g * prm[P_MASS, k]


@njit(cache=True, error_model="numpy")
def add_loads(force, torque, ext_f, ext_t):
    """``ext_f += force``, ``ext_t += torque``: user loads, force (3, n+1) [N] in the
    lab frame on nodes, torque (3, n) [N m] in the material frame on elements."""
    for i in range(3):
        for k in range(ext_f.shape[1]):
            ext_f[i, k] += force[i, k]
        for k in range(ext_t.shape[1]):
            ext_t[i, k] += torque[i, k]


@njit(cache=True, error_model="numpy")
def kick(v, w, int_f, ext_f, int_t, ext_t, prm, ws, dt):
    """Dynamic step: ``v += dt (F_int + F_ext) / m``; ``ω += dt J⁻¹ (τ_int + τ_ext) e``.

    v: (3, n+1) [m/s], w: (3, n) [rad/s], updated; int_f, ext_f: (3, n+1) [N];
    int_t, ext_t: (3, n) [N m]; dt [s]. Uses ws[W_DIL] of this step.
    """
    nn = v.shape[1]
    ne = w.shape[1]
    for i in range(3):
        for k in range(nn):
            v[i, k] += dt * ((int_f[i, k] + ext_f[i, k]) / prm[P_MASS, k])
    for i in range(3):
        for k in range(ne):
            w[i, k] += dt * ((prm[P_JINV + i, k] * (int_t[i, k] + ext_t[i, k])) * ws[W_DIL, k])


@njit(cache=True, error_model="numpy")
def damp(v, w, prm, ws, mode):
    """``AnalyticalLinearDamper``: v *= c_v; ω *= c_ω (DAMP_UNIFORM) or c_ω ** e
    (DAMP_PHYSICAL); nothing for DAMP_NONE. Factors from prm rows P_DAMP_V (n+1)
    and P_DAMP_W (3, n); e = ws[W_DIL]."""
    if mode != DAMP_UNIFORM and mode != DAMP_PHYSICAL:
        return
    for i in range(3):
        for k in range(v.shape[1]):
            v[i, k] *= prm[P_DAMP_V, k]
    if mode == DAMP_UNIFORM:
        for i in range(3):
            for k in range(w.shape[1]):
                w[i, k] *= prm[P_DAMP_W + i, k]
    else:
        for i in range(3):
            for k in range(w.shape[1]):
                w[i, k] *= prm[P_DAMP_W + i, k] ** ws[W_DIL, k]


@njit(cache=True, error_model="numpy")
def zero_loads(ext_f, ext_t):
    """Zero the external buffers ext_f (3, n+1) and ext_t (3, n)."""
    for i in range(3):
        for k in range(ext_f.shape[1]):
            ext_f[i, k] = 0.0
        for k in range(ext_t.shape[1]):
            ext_t[i, k] = 0.0


@njit(cache=True, error_model="numpy")
def fix_node_values(x, Q, node, elem, x_fixed, Q_fixed):
    """Clamp one end (PyElastica ``OneEndFixedBC`` values): x[:, node] = x_fixed (3,),
    Q[:, :, elem] = Q_fixed (3, 3)."""
    for i in range(3):
        x[i, node] = x_fixed[i]
        for j in range(3):
            Q[i, j, elem] = Q_fixed[i, j]


@njit(cache=True, error_model="numpy")
def fix_node_rates(v, w, node, elem):
    """Clamp one end (``OneEndFixedBC`` rates): v[:, node] = 0, ω[:, elem] = 0."""
    for i in range(3):
        v[i, node] = 0.0
        w[i, elem] = 0.0


@njit(cache=True, error_model="numpy")
def divergence_code(x, v, w, bound_m):
    """DIV_OK, DIV_NONFINITE (NaN/inf in x, v or ω) or DIV_OUT_OF_BOUNDS (some
    |x_i| > bound_m [m]) for one rod."""
    code = DIV_OK
    for i in range(3):
        for k in range(x.shape[1]):
            xi = x[i, k]
            if not (np.isfinite(xi) and np.isfinite(v[i, k])):
                return DIV_NONFINITE
            if abs(xi) > bound_m:
                code = DIV_OUT_OF_BOUNDS
        for k in range(w.shape[1]):
            if not np.isfinite(w[i, k]):
                return DIV_NONFINITE
    return code
