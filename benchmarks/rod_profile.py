"""Where the rod engine's time goes: each kernel of one step, timed alone.

    python -m benchmarks.rod_profile [--quick] [--json PATH]

The benchmark case of ``benchmarks.rod_engine`` (50-element tapered arms on a
frictional plane, 8 rods per candidate) is run 100 steps, then the
candidate's 8 rods are laid out as the 8 lanes of one chunk, as both
``RodSystem`` and the robot's loop (its 8 arms) run them, and each kernel is
called repeatedly on it, on one thread. Figures are ns per element-step (one
element of one rod for one step). A kernel repeated alone keeps its data hot
in cache, so the sum is a lower bound of the full step, which is timed last
(``RodSystem.run`` of the same candidate) for the comparison. The libm line
times the four scalar calls of a step (sin, cos in the drift; arccos, sin in
the curvature) by themselves.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from benchmarks._common import emit, parser
from benchmarks.rod_engine import (
    DAMPING,
    DT,
    LENGTH,
    PLANE,
    R_BASE,
    R_TIP,
    RHO,
    E,
    N,
    _directions,
    _initial,
)
from sim.rod import kernels as RK
from sim.rod.construction import make_tapered_rod
from sim.rod.layout import N_WS, W_C_FA, W_C_FB
from sim.rod.system import RodSystem


@njit(cache=True)
def _t_drift(reps, x, v, Q, w, ws, L, ne, recompute):
    for _ in range(reps):
        RK.half_drift(x, v, Q, w, 0.0, ws, L, ne, recompute)


@njit(cache=True)
def _t_geometry(reps, x, Q, prm, ws, L, ne):
    for _ in range(reps):
        RK.update_geometry(x, Q, prm, ws, L, ne)


@njit(cache=True)
def _t_internal(reps, x, v, Q, w, prm, ws, intf, intt, L, ne):
    for _ in range(reps):
        RK.internal_loads(x, v, Q, w, prm, ws, intf, intt, L, ne)


@njit(cache=True)
def _t_normal(reps, x, v, Q, w, prm, ws, intf, intt, extf, extt, plane, contact, L, ne):
    for _ in range(reps):
        RK.plane_contact(x, v, Q, w, prm, ws, intf, intt, extf, extt, plane, contact, False, L,
                         ne)


@njit(cache=True)
def _t_kinetic(reps, Q, w, ws, plane, contact, L, ne):
    for _ in range(reps):
        RK._kinetic_friction(Q, w, ws, plane[3], plane[4], plane[5], contact, L, ne)


@njit(cache=True)
def _t_static(reps, Q, ws, intf, extf, intt, extt, plane, contact, L, ne):
    for _ in range(reps):
        RK._static_friction(Q, ws, intf, extf, intt, extt, plane[3], plane[4], plane[5], contact,
                            L, ne)


@njit(cache=True)
def _t_spread(reps, intf, extf, ws, L, ne):
    # friction's force bookkeeping: 2 two-row element->node spreads (the element
    # totals and the rolling torque are inside the contact and static passes)
    for _ in range(reps):
        for _k in range(2):
            RK._elements_to_nodes2(ws, W_C_FA, W_C_FB, extf, L, ne)


@njit(cache=True)
def _t_kick(reps, v, w, intf, extf, intt, extt, prm, ws, L, ne, clamp):
    for _ in range(reps):
        RK.kick_and_damp(v, w, intf, extf, intt, extt, prm, ws, 0.0, L, ne, clamp, 1)


@njit(cache=True)
def _t_libm(reps, a, b, out):
    for _ in range(reps):
        for j in range(a.shape[0]):
            out[j] = np.sin(a[j]) + np.cos(a[j]) + np.sin(np.arccos(b[j]))


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    m = 8
    rods = [make_tapered_rod(N, LENGTH, R_BASE, R_TIP, RHO, E,
                             start_m=(0.03 * d[0], 0.03 * d[1], R_BASE), direction=d)
            for d in _directions(m)]
    system = RodSystem(rods, DT, damping=DAMPING, plane=PLANE)
    lanes = m  # one candidate's rods are the lanes of one chunk
    state = system.initial_state(1)
    v0, w0 = _initial(m)
    state.rods.v[:] = v0
    state.rods.w[:] = w0
    system.run(state, 100, threads=1)
    nn = N + 1

    def chunk(a, rows):
        out = np.zeros((rows, nn * lanes))
        RK.to_chunk(np.ascontiguousarray(a.reshape(lanes, rows, -1)), out, lanes)
        return out

    x = chunk(state.rods.x[0], 3)
    v = chunk(state.rods.v[0], 3)
    q = chunk(state.rods.Q[0], 9)
    w = chunk(state.rods.w[0], 3)
    prm = chunk(system.prm, system.prm.shape[1])
    ws = np.zeros((N_WS, nn * lanes))
    intf, intt, extf, extt = (np.zeros((3, nn * lanes)) for _ in range(4))
    L = np.uint64(lanes)
    ne = np.uint64(N)
    clamp = np.zeros(lanes, np.bool_)
    RK.update_geometry(x, q, prm, ws, L, ne)
    RK.internal_loads(x, v, q, w, prm, ws, intf, intt, L, ne)
    pl, ct = system.plane, system.contact
    rng = np.random.default_rng(0)
    angles = rng.uniform(1e-5, 1e-3, N * lanes)
    cosines = 1.0 - rng.uniform(1e-9, 1e-5, N * lanes)
    out = np.zeros(N * lanes)
    cases = [
        ("half drift, rotation recomputed", _t_drift, (x, v, q, w, ws, L, ne, True)),
        ("half drift, rotation cached", _t_drift, (x, v, q, w, ws, L, ne, False)),
        ("geometry (lengths, strains, curvature)", _t_geometry, (x, q, prm, ws, L, ne)),
        ("internal forces and torques", _t_internal, (x, v, q, w, prm, ws, intf, intt, L, ne)),
        ("plane contact, normal part", _t_normal,
         (x, v, q, w, prm, ws, intf, intt, extf, extt, pl, ct, L, ne)),
        ("kinetic friction", _t_kinetic, (q, w, ws, pl, ct, L, ne)),
        ("static friction", _t_static, (q, ws, intf, extf, intt, extt, pl, ct, L, ne)),
        ("friction force spreading", _t_spread, (intf, extf, ws, L, ne)),
        ("kick and damping", _t_kick, (v, w, intf, extf, intt, extt, prm, ws, L, ne, clamp)),
    ]
    reps = 300 if args.quick else 3000
    figures: dict = {"lanes": lanes, "ns_per_element_step": {}}
    print(f"rod engine profile: {N}-element arms, {lanes} rods as the lanes of one chunk, "
          "1 thread")
    total = 0.0
    for name, fn, fargs in cases:
        fn(1, *fargs)
        t0 = time.perf_counter()
        fn(reps, *fargs)
        ns = (time.perf_counter() - t0) / (reps * N * lanes) * 1e9
        total += ns
        figures["ns_per_element_step"][name] = ns
        print(f"  {name:40s} {ns:6.2f} ns")
    _t_libm(1, angles, cosines, out)
    t0 = time.perf_counter()
    _t_libm(reps, angles, cosines, out)
    libm = (time.perf_counter() - t0) / (reps * N * lanes) * 1e9
    figures["libm_sin_cos_arccos_sin"] = libm
    print(f"  {'(of which libm: sin, cos, arccos, sin)':40s} {libm:6.2f} ns")
    print(f"  {'sum of the kernels':40s} {total:6.2f} ns")
    system.run(state.copy(), 1, threads=1)
    step = system.run(state.copy(), reps, threads=1).wall_s / (reps * N * lanes) * 1e9
    figures["sum_of_kernels"] = total
    figures["full_step"] = step
    print(f"  {'full step (RodSystem.run)':40s} {step:6.2f} ns = {1e9 / step:.3e} element-steps/s")
    emit(figures, args.json)


if __name__ == "__main__":
    main()
