"""The kernels of the Cosserat-rod engine (PyElastica 1.0.0's scheme), for L rods
at once ("lanes"); with L = 1 the layout is PyElastica's own.

Every function is ``@njit(cache=True, error_model="numpy")`` (no division-by-
zero checks; the bits are unchanged), writes into preallocated outputs and
never allocates, so that a compiled loop can call it inside ``prange``. Both
engines of :mod:`sim.rod_system` and the CyberOctopus loop compose them.

Layout. A *chunk* holds L rods (lanes) of the same n. Every per-node,
per-element or per-Voronoi quantity of a chunk is one row of ``nn * L``
float64 (nn = n + 1), column ``j = k * L + l`` for node/element k of lane l:

* the same operation on the L lanes of one element is L consecutive values,
  and a kernel's loop runs over ``j`` (elements × lanes) as one flat loop;
* a neighbour (k + 1) of column j is column ``j + L``.

State rows: x (3, nn L) [m], v (3, nn L) [m/s], Q (9, nn L) with director
component (i, j) at row 3 i + j (director d_i in lab coordinates), ω (3, nn L)
[rad/s, material frame]; parameters ``prm`` (N_PRM, nn L) and workspace
``ws`` (N_WS, nn L) use the row numbers of :mod:`sim._rod_layout`; element
rows may be ne L long. With L = 1 this is one rod in PyElastica's layout:
x (3, n+1), Q (3, 3, n) viewed as (9, n), prm and ws (N, n+1).

One Position-Verlet step (PyElastica ``PositionVerlet``), in this order::

    half_drift(x, v, Q, w, dt/2, ws, L, ne, recompute)   # x += dt/2 v; Q <- R Q
    (fix_base_values)
    update_geometry(...)                  # l, t, r, e, ε, σ, κ
    internal_loads(..., extra_n, extra_tau)
    external loads in the model's fixed order, each adding into ext_f / ext_t:
        add_loads, add_gravity, (joints, rod–rod contact), plane_contact
    kick_and_damp(...)                    # kick, clamped rates, damping
    half_drift(..., recompute=True); (fix_base_values); zero(ext_f); zero(ext_t)

Contact kernels read the forces already present, so the order of external
loads is part of the model. The second half drift of a step and the first of
the next share ω, so the first drift of every step but the very first passes
``recompute=False`` and reuses the cached rotation (same bits, one sin/cos
fewer per element-step).

Vectorisation: the flat loops over consecutive lanes are what LLVM
vectorises (one AVX instruction does the same operation for 4 lanes), while
PyElastica's rod-major order keeps a rod's neighbour differences scalar. Two
things make it happen, each measured (docs/engine.md): unsigned loop indices
(numba's negative-index handling of signed ones blocks the vectoriser), and
a larger budget for LLVM's run-time no-alias checks
(``-runtime-memory-check-threshold``, set below through llvmlite's public
``set_option``): numba cannot tell LLVM that its array arguments do not
overlap, so LLVM versions each loop on a run-time overlap test, and a kernel
reading ~30 rows needs more tests than LLVM's default budget of 8 allows.

Exactness: every lane performs PyElastica's floating-point operations in
PyElastica's order (no fastmath, no FMA contraction); vector +, -, ×, ÷ and √
are IEEE-exact per lane, and the libm calls (sin, cos, arccos, pow) stay
scalar in loops of their own. Products with the zero off-diagonals of the
diagonal S, B, J, J⁻¹ are skipped (adding an exact zero keeps the sum). So
trajectories agree with PyElastica bit for bit (tests/sim/test_rod_pyelastica.py,
tests/sim/test_lanes.py). (A "fast" mode of series for the libm calls and
products with reciprocals, 1.3x faster and within ~1e-11, was removed in
issue 15: the robot never used it, and it could not keep PyElastica's bits.)

Division. The divider is what bounds these kernels (about 50 divisions per
element-step; a 4-wide vector division occupies it for 8 cycles). Where
PyElastica divides by a constant (rest lengths, masses, π, 3, the slip
tolerance) or divides several numerators by one value, :func:`_div` computes
the quotient from the divisor's correctly rounded reciprocal and two
Markstein corrections with fused multiply-adds: q = x r; q += (x - q y) r,
twice. By Markstein's theorem (Muller et al., *Handbook of Floating-Point
Arithmetic*, 2018, §4.7) the result is the correctly rounded x / y, i.e. the
same bits as the division, for finite operands away from under- and overflow
(tests/sim/test_lanes.py checks 10⁷ random pairs). Differences: the sign of
a zero quotient (x = -0) and non-finite inputs give NaN where the division
gives ±inf, which only a diverged rod reaches.
"""

from __future__ import annotations

import llvmlite.binding as _llvm
import numpy as np
from llvmlite import ir as _ir
from numba import njit, types
from numba.extending import intrinsic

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
    DAMP_PHYSICAL,
    DAMP_UNIFORM,
    DIV_NONFINITE,
    DIV_OK,
    DIV_OUT_OF_BOUNDS,
    P_BEND,
    P_DAMP_V,
    P_DAMP_W,
    P_INV_MASS,
    P_INV_MSUM,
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
    W_COUPLE,
    W_CSTRESS,
    W_DIL,
    W_DILRATE,
    W_KAPPA,
    W_LEN,
    W_RAD,
    W_RCP_DIL,
    W_RCP_LEN,
    W_ROT,
    W_SIGMA,
    W_STRESS,
    W_TAN,
    W_TMP,
    W_TWIST2D,
    W_TWIST3D,
    W_VDIL,
)

# LLVM's budget of run-time overlap checks per loop (default 8); see module doc.
MEMORY_CHECK_THRESHOLD = 4096
_llvm.set_option("", f"-runtime-memory-check-threshold={MEMORY_CHECK_THRESHOLD}")
_llvm.set_option("", f"-vectorize-memory-check-threshold={MEMORY_CHECK_THRESHOLD}")

_U0 = np.uint64(0)

_JIT = dict(cache=True, error_model="numpy")

@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM's llvm.fma.f64; vectorisable)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = _ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], _ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@njit(**_JIT, inline="always")
def _div(x, y, r):
    """x / y correctly rounded, from r = RN(1 / y) (see the module doc)."""
    q = x * r
    q = fma(fma(-q, y, x), r, q)
    return fma(fma(-q, y, x), r, q)


_THIRD = 1.0 / 3.0
_RCP_PI = 1.0 / np.pi


@njit(**_JIT, inline="always")
def _sign(a):
    """np.sign for floats (1, -1, 0, NaN), written as selects."""
    return 1.0 if a > 0.0 else (-1.0 if a < 0.0 else (0.0 if a == 0.0 else a))


@njit(**_JIT, inline="always")
def _slip_function(speed, tol, rcp_tol):
    """1 below the slip tolerance, falling linearly to 0 at twice it [-];
    rcp_tol = 1 / tol."""
    return np.fabs(1.0 - min(1.0, _div(speed, tol, rcp_tol) - 1.0)) if np.fabs(speed) > tol else 1.0


# ---------------------------------------------------------------------------
# kinematics
# ---------------------------------------------------------------------------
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
        for j in range(nel):
            v0 = ws[W_ROT + 0, j]
            v1 = ws[W_ROT + 1, j]
            v2 = ws[W_ROT + 2, j]
            s = ws[W_ROT + 4, j]
            c1 = ws[W_ROT + 5, j]
            ws[W_ROT + 0, j] = 1.0 - c1 * (v1 * v1 + v2 * v2)
            ws[W_ROT + 4, j] = 1.0 - c1 * (v0 * v0 + v2 * v2)
            ws[W_ROT + 8, j] = 1.0 - c1 * (v0 * v0 + v1 * v1)
            ws[W_ROT + 1, j] = s * v2 + c1 * v0 * v1
            ws[W_ROT + 3, j] = -s * v2 + c1 * v0 * v1
            ws[W_ROT + 2, j] = -s * v1 + c1 * v0 * v2
            ws[W_ROT + 6, j] = s * v1 + c1 * v0 * v2
            ws[W_ROT + 5, j] = s * v0 + c1 * v1 * v2
            ws[W_ROT + 7, j] = -s * v0 + c1 * v1 * v2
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
def update_geometry(x, Q, prm, ws, L, ne):
    """Lengths, tangents, radius, dilatations, strains σ and κ of the current pose.

    Writes ws rows W_LEN (l + PyElastica's 1e-14), W_TAN, W_RAD (volume
    conserving, r = sqrt(V / (π l))), W_DIL, W_VDIL, W_SIGMA, W_KAPPA, and the
    reciprocals W_RCP_LEN, W_RCP_DIL."""
    nel = ne * L
    nvl = nel - L
    for j in range(nel):
        d0 = x[0, j + L] - x[0, j]
        d1 = x[1, j + L] - x[1, j]
        d2 = x[2, j + L] - x[2, j]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + 1e-14
        rcp = 1.0 / length
        t0 = _div(d0, length, rcp)
        t1 = _div(d1, length, rcp)
        t2 = _div(d2, length, rcp)
        ws[W_RAD, j] = np.sqrt(_div(_div(prm[P_VOLUME, j], length, rcp), np.pi, _RCP_PI))
        e = _div(length, prm[P_REST_LEN, j], prm[P_INV_REST_LEN, j])
        ws[W_RCP_LEN, j] = rcp
        ws[W_RCP_DIL, j] = 1.0 / e
        ws[W_LEN, j] = length
        ws[W_TAN + 0, j] = t0
        ws[W_TAN + 1, j] = t1
        ws[W_TAN + 2, j] = t2
        ws[W_DIL, j] = e
        ws[W_SIGMA + 0, j] = e * (Q[0, j] * t0 + Q[1, j] * t1 + Q[2, j] * t2) - 0.0
        ws[W_SIGMA + 1, j] = e * (Q[3, j] * t0 + Q[4, j] * t1 + Q[5, j] * t2) - 0.0
        ws[W_SIGMA + 2, j] = e * (Q[6, j] * t0 + Q[7, j] * t1 + Q[8, j] * t2) - 1.0
    for j in range(nvl):
        ws[W_VDIL, j] = _div(0.5 * (ws[W_LEN, j + L] + ws[W_LEN, j]), prm[P_REST_VOR, j],
                             prm[P_INV_REST_VOR, j])
    for j in range(nvl):
        jn = j + L
        p00, p01, p02 = Q[0, j], Q[1, j], Q[2, j]
        p10, p11, p12 = Q[3, j], Q[4, j], Q[5, j]
        p20, p21, p22 = Q[6, j], Q[7, j], Q[8, j]
        q00, q01, q02 = Q[0, jn], Q[1, jn], Q[2, jn]
        q10, q11, q12 = Q[3, jn], Q[4, jn], Q[5, jn]
        q20, q21, q22 = Q[6, jn], Q[7, jn], Q[8, jn]
        a00 = q00 * p00 + q01 * p01 + q02 * p02
        a11 = q10 * p10 + q11 * p11 + q12 * p12
        a22 = q20 * p20 + q21 * p21 + q22 * p22
        a21 = q20 * p10 + q21 * p11 + q22 * p12
        a12 = q10 * p20 + q11 * p21 + q12 * p22
        a02 = q00 * p20 + q01 * p21 + q02 * p22
        a20 = q20 * p00 + q21 * p01 + q22 * p02
        a10 = q10 * p00 + q11 * p01 + q12 * p02
        a01 = q00 * p10 + q01 * p11 + q02 * p12
        ws[W_KAPPA + 0, j] = a21 - a12
        ws[W_KAPPA + 1, j] = a02 - a20
        ws[W_KAPPA + 2, j] = a10 - a01
        trace = (a00 + a11) + a22
        trace = min(trace, 3.0)
        trace = max(trace, -1.0)
        cos_theta = 0.5 * trace - 0.5
        ws[W_TMP, j] = cos_theta
    # libm calls: scalar, in a loop of their own (W_TWIST2D row as scratch;
    # internal_loads overwrites it)
    for j in range(nvl):
        cos_theta = ws[W_TMP, j]
        theta = np.arccos(cos_theta) + 1e-14
        ws[W_TWIST2D, j] = -0.5 * theta / np.sin(theta)
    for i in range(3):
        for j in range(nvl):
            ws[W_KAPPA + i, j] = _div(ws[W_KAPPA + i, j] * ws[W_TWIST2D, j],
                                      prm[P_REST_VOR, j], prm[P_INV_REST_VOR, j])


@njit(**_JIT)
def internal_loads(x, v, Q, w, prm, ws, int_f, int_t, L, ne, extra_n=None,
                   extra_tau=None):
    """Internal node forces int_f (3, nn L) [N] and element torques int_t (3, nn L)
    [N m, material frame]; requires :func:`update_geometry` on the same (x, Q).
    Writes ws rows W_STRESS, W_COUPLE, W_DILRATE, W_CSTRESS, W_TWIST2D, W_TWIST3D.

    n = S(σ - σ0) + extra_n, F = Δʰ(Qᵀ n / e); τ = B(κ - κ0) + extra_tau,
    torque = Δʰ(τ/ε³) + Aʰ((κ×τ) D̂/ε³) + (Q t × n) l̂ + (Jω/e)×ω + (Jω/e) ė/e.
    extra_n (3, ≥ ne L) [N, material frame, elements] and extra_tau (3, ≥ nv L)
    [N m, material frame, Voronoi points]: extra internal loads (muscles), both
    or neither.
    """
    nel = ne * L
    nvl = nel - L
    has_extra = extra_n is not None
    for j in range(nel):
        n0 = prm[P_SHEAR + 0, j] * (ws[W_SIGMA + 0, j] - prm[P_REST_SIGMA + 0, j])
        n1 = prm[P_SHEAR + 1, j] * (ws[W_SIGMA + 1, j] - prm[P_REST_SIGMA + 1, j])
        n2 = prm[P_SHEAR + 2, j] * (ws[W_SIGMA + 2, j] - prm[P_REST_SIGMA + 2, j])
        if has_extra:
            n0 = n0 + extra_n[0, j]
            n1 = n1 + extra_n[1, j]
            n2 = n2 + extra_n[2, j]
        ws[W_STRESS + 0, j] = n0
        ws[W_STRESS + 1, j] = n1
        ws[W_STRESS + 2, j] = n2
        e = ws[W_DIL, j]
        rcp_e = ws[W_RCP_DIL, j]
        for i in range(3):
            ws[W_CSTRESS + i, j] = _div(Q[i, j] * n0 + Q[3 + i, j] * n1 + Q[6 + i, j] * n2,
                                        e, rcp_e)
    for i in range(3):
        for j in range(L):
            int_f[i, j] = ws[W_CSTRESS + i, j]
        for j in range(L, nel):
            int_f[i, j] = ws[W_CSTRESS + i, j] - ws[W_CSTRESS + i, j - L]
        for j in range(nel, nel + L):
            int_f[i, j] = -ws[W_CSTRESS + i, j - L]

    for j in range(nvl):
        k0 = ws[W_KAPPA + 0, j]
        k1 = ws[W_KAPPA + 1, j]
        k2 = ws[W_KAPPA + 2, j]
        c0 = prm[P_BEND + 0, j] * (k0 - prm[P_REST_KAPPA + 0, j])
        c1 = prm[P_BEND + 1, j] * (k1 - prm[P_REST_KAPPA + 1, j])
        c2 = prm[P_BEND + 2, j] * (k2 - prm[P_REST_KAPPA + 2, j])
        if has_extra:
            c0 = c0 + extra_tau[0, j]
            c1 = c1 + extra_tau[1, j]
            c2 = c2 + extra_tau[2, j]
        ws[W_COUPLE + 0, j] = c0
        ws[W_COUPLE + 1, j] = c1
        ws[W_COUPLE + 2, j] = c2
        eps = ws[W_VDIL, j]
        inv_cube = 1.0 / (eps * eps * eps)
        rvl = prm[P_REST_VOR, j]
        ws[W_TWIST2D + 0, j] = c0 * inv_cube
        ws[W_TWIST2D + 1, j] = c1 * inv_cube
        ws[W_TWIST2D + 2, j] = c2 * inv_cube
        ws[W_TWIST3D + 0, j] = ((k1 * c2 - k2 * c1) * rvl) * inv_cube
        ws[W_TWIST3D + 1, j] = ((k2 * c0 - k0 * c2) * rvl) * inv_cube
        ws[W_TWIST3D + 2, j] = ((k0 * c1 - k1 * c0) * rvl) * inv_cube
    for i in range(3):
        for j in range(L):
            int_t[i, j] = ws[W_TWIST2D + i, j] + 0.5 * ws[W_TWIST3D + i, j]
        for j in range(L, nvl):
            int_t[i, j] = (ws[W_TWIST2D + i, j] - ws[W_TWIST2D + i, j - L]) + 0.5 * (
                ws[W_TWIST3D + i, j] + ws[W_TWIST3D + i, j - L]
            )
        for j in range(nvl, nel):
            int_t[i, j] = -ws[W_TWIST2D + i, j - L] + 0.5 * ws[W_TWIST3D + i, j - L]
    for j in range(nel):
        jn = j + L
        rdv = x[0, j] * v[0, j] + x[1, j] * v[1, j] + x[2, j] * v[2, j]
        rdv1 = x[0, jn] * v[0, jn] + x[1, jn] * v[1, jn] + x[2, jn] * v[2, jn]
        r1dv = x[0, jn] * v[0, j] + x[1, jn] * v[1, j] + x[2, jn] * v[2, j]
        rdv_1 = x[0, j] * v[0, jn] + x[1, j] * v[1, jn] + x[2, j] * v[2, jn]
        erate = _div(_div(rdv + rdv1 - rdv_1 - r1dv, ws[W_LEN, j], ws[W_RCP_LEN, j]),
                     prm[P_REST_LEN, j], prm[P_INV_REST_LEN, j])
        ws[W_DILRATE, j] = erate
        e = ws[W_DIL, j]
        t0 = ws[W_TAN + 0, j]
        t1 = ws[W_TAN + 1, j]
        t2 = ws[W_TAN + 2, j]
        qt0 = Q[0, j] * t0 + Q[1, j] * t1 + Q[2, j] * t2
        qt1 = Q[3, j] * t0 + Q[4, j] * t1 + Q[5, j] * t2
        qt2 = Q[6, j] * t0 + Q[7, j] * t1 + Q[8, j] * t2
        n0 = ws[W_STRESS + 0, j]
        n1 = ws[W_STRESS + 1, j]
        n2 = ws[W_STRESS + 2, j]
        rl = prm[P_REST_LEN, j]
        w0 = w[0, j]
        w1 = w[1, j]
        w2 = w[2, j]
        rcp_e = ws[W_RCP_DIL, j]
        jw0 = _div(prm[P_J + 0, j] * w0, e, rcp_e)
        jw1 = _div(prm[P_J + 1, j] * w1, e, rcp_e)
        jw2 = _div(prm[P_J + 2, j] * w2, e, rcp_e)
        un0 = _div(jw0 * erate, e, rcp_e)
        un1 = _div(jw1 * erate, e, rcp_e)
        un2 = _div(jw2 * erate, e, rcp_e)
        int_t[0, j] = ((int_t[0, j] + (qt1 * n2 - qt2 * n1) * rl) + (jw1 * w2 - jw2 * w1)) + un0
        int_t[1, j] = ((int_t[1, j] + (qt2 * n0 - qt0 * n2) * rl) + (jw2 * w0 - jw0 * w2)) + un1
        int_t[2, j] = ((int_t[2, j] + (qt0 * n1 - qt1 * n0) * rl) + (jw0 * w1 - jw1 * w0)) + un2


# ---------------------------------------------------------------------------
# simple loads, kick, damping
# ---------------------------------------------------------------------------
@njit(**_JIT)
def add_gravity(prm, gravity, ext_f, L, ne):
    """``ext_f += m g`` on every node; gravity (3,) [m/s²]."""
    nnl = (ne + np.uint64(1)) * L
    for i in range(3):
        g = gravity[i]
        for j in range(nnl):
            ext_f[i, j] += g * prm[P_MASS, j]


@njit(**_JIT)
def add_loads(force, torque, ext_f, ext_t, L, ne):
    """``ext_f += force`` (3, nn L) [N, lab frame], ``ext_t += torque`` (3, nn L)
    [N m, material frame; element columns only]."""
    nnl = (ne + np.uint64(1)) * L
    nel = ne * L
    for i in range(3):
        for j in range(nnl):
            ext_f[i, j] += force[i, j]
        for j in range(nel):
            ext_t[i, j] += torque[i, j]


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


@njit(**_JIT)
def zero(a):
    """Set every entry of a 2-D array to 0."""
    for i in range(a.shape[0]):
        for j in range(np.uint64(a.shape[1])):
            a[i, j] = 0.0


# ---------------------------------------------------------------------------
# plane contact and anisotropic friction
# ---------------------------------------------------------------------------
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
    _element_totals(int_f, ext_f, ws, W_C_FB, L, ne)
    for j in range(nel):
        jn = j + L
        f0 = ws[W_C_FB + 0, j]
        f1 = ws[W_C_FB + 1, j]
        f2 = ws[W_C_FB + 2, j]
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
        _elements_to_nodes(ws, W_C_FA, ext_f, L, ne)
        _elements_to_nodes(ws, W_C_FD, ext_f, L, ne)
        _element_totals(int_f, ext_f, ws, W_C_FB, L, ne)
        _static_friction(Q, ws, int_t, ext_t, nx, ny, nz, contact, L, ne)
        _elements_to_nodes(ws, W_C_FA, ext_f, L, ne)
        _elements_to_nodes(ws, W_C_FB, ext_f, L, ne)
        _add_arm_torques(Q, ws, W_C_FB, ext_t, nx, ny, nz, L, ne)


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
def _static_friction(Q, ws, int_t, ext_t, nx, ny, nz, contact, L, ne):
    """Kinetic rolling torque (FD) of each element, then static friction: axial ->
    FA, rolling -> FB (FB holds the element force totals on entry)."""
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
        ext_t[0, j] = e0
        ext_t[1, j] = e1
        ext_t[2, j] = e2
        f0 = ws[W_C_FB + 0, j]
        f1 = ws[W_C_FB + 1, j]
        f2 = ws[W_C_FB + 2, j]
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
        ws[W_C_FB + 0, j] = 0.0 if off else mag_r * rd0
        ws[W_C_FB + 1, j] = 0.0 if off else mag_r * rd1
        ws[W_C_FB + 2, j] = 0.0 if off else mag_r * rd2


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


@njit(**_JIT)
def to_chunk(a, out, L):
    """Per-rod arrays a (L, rows, cols) -> chunk rows out (rows, ≥ cols L), column
    k L + l for column k of rod l (the lanes layout of the module doc)."""
    for m in range(a.shape[0]):
        for i in range(a.shape[1]):
            for k in range(a.shape[2]):
                out[i, k * L + m] = a[m, i, k]


@njit(**_JIT)
def from_chunk(chunk, a, L):
    """Inverse of :func:`to_chunk`: chunk rows -> a (L, rows, cols)."""
    for m in range(a.shape[0]):
        for i in range(a.shape[1]):
            for k in range(a.shape[2]):
                a[m, i, k] = chunk[i, k * L + m]


# ---------------------------------------------------------------------------
# divergence
# ---------------------------------------------------------------------------
@njit(**_JIT)
def divergence_codes(x, v, w, bound_m, L, ne, codes):
    """codes (L,) int8 = DIV_OK / DIV_NONFINITE / DIV_OUT_OF_BOUNDS per lane
    (NaN/inf in x, v or ω; some |x_i| > bound_m [m])."""
    nn = ne + np.uint64(1)
    for l in range(L):
        codes[l] = DIV_OK
    for i in range(3):
        for k in range(nn):
            for l in range(L):
                j = k * L + l
                xi = x[i, j]
                if not (np.isfinite(xi) and np.isfinite(v[i, j])):
                    codes[l] = DIV_NONFINITE
                elif abs(xi) > bound_m and codes[l] == DIV_OK:
                    codes[l] = DIV_OUT_OF_BOUNDS
        for k in range(ne):
            for l in range(L):
                if not np.isfinite(w[i, k * L + l]):
                    codes[l] = DIV_NONFINITE
