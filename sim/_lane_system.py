"""The batch-innermost ("lanes") engine behind :class:`sim.rod_system.RodSystem`.

Used for systems of independent rods (gravity, damping, plane contact with or
without friction, user loads, clamped bases; no sphere, joints or rod–rod
contact, which couple rods). The B × R rods of a batch are dealt into chunks
of L lanes (L a multiple of R, so that a candidate's rods share a chunk);
``prange`` runs over chunks and each chunk advances its lanes with the
vectorised kernels of :mod:`sim._lane_kernels`, which the rod-major engine
runs with one lane, so the results are the same bits.

Candidates of a partly filled last chunk are padded with copies of the first
candidate (computed and discarded). A diverged candidate's state is saved at
the check that finds it, and its lanes then continue as copies of a healthy
candidate's lanes so that no NaN or runaway values remain in the chunk.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from sim import _lane_kernels as LK
from sim._rod_layout import DIV_OK, N_WS

DEFAULT_MIN_LANES = 8
"""Lanes per chunk (rounded up to a multiple of the rods per candidate); 8
measured fastest on the 2-core AVX-512 Xeon of docs/engine.md (16: 3 %, 32:
10 % slower: a chunk's ~120 rows then no longer stay in the near caches)."""


def lanes_for(rods_per_candidate: int, min_lanes: int = DEFAULT_MIN_LANES,
              candidates: int | None = None) -> int:
    """Lanes per chunk: the smallest multiple of rods_per_candidate >= min_lanes,
    but no more than the batch needs (``candidates`` × rods_per_candidate)."""
    r = int(rods_per_candidate)
    lanes = r * max(1, -(-int(min_lanes) // r))
    if candidates is not None:
        lanes = min(lanes, r * max(1, int(candidates)))
    return lanes


def to_lanes(a: np.ndarray, lanes: int, n_cols: int) -> np.ndarray:
    """(N, rows, cols) per-rod arrays -> (C, rows, n_cols * lanes) chunk rows with
    column k * lanes + l for column k of rod c * lanes + l; N is padded to a multiple
    of lanes by repeating leading rods, and cols to n_cols with zeros."""
    n, rows, cols = a.shape
    chunks = -(-n // lanes)
    idx = np.arange(chunks * lanes) % n
    padded = np.zeros((chunks * lanes, rows, n_cols))
    padded[:, :, :cols] = a[idx]
    return np.ascontiguousarray(
        padded.reshape(chunks, lanes, rows, n_cols).transpose(0, 2, 3, 1)
    ).reshape(chunks, rows, n_cols * lanes)


def from_lanes(a: np.ndarray, n: int, lanes: int, cols: int) -> np.ndarray:
    """Inverse of :func:`to_lanes`: (C, rows, n_cols * lanes) -> (n, rows, cols)."""
    chunks, rows, width = a.shape
    n_cols = width // lanes
    out = a.reshape(chunks, rows, n_cols, lanes).transpose(0, 3, 1, 2)
    return out.reshape(chunks * lanes, rows, n_cols)[:n, :, :cols]


@njit(cache=True, error_model="numpy")
def _lane_step(x, v, Q, w, prm, ws, intf, intt, extf, extt, uf, ut, has_loads, clamp,
               clamp_x, clamp_Q, plane, contact, has_plane, friction, gravity, has_gravity,
               damp_mode, dt, recompute, L, ne):
    """One Position-Verlet step of one chunk (the order of rod_system's module doc)."""
    half = 0.5 * dt
    LK.half_drift(x, v, Q, w, half, ws, L, ne, recompute)
    LK.fix_base_values(x, Q, clamp, clamp_x, clamp_Q, L)
    LK.update_geometry(x, Q, prm, ws, L, ne)
    LK.internal_loads(x, v, Q, w, prm, ws, intf, intt, L, ne)
    if has_loads:
        LK.add_loads(uf, ut, extf, extt, L, ne)
    if has_gravity:
        LK.add_gravity(prm, gravity, extf, L, ne)
    if has_plane:
        LK.plane_contact(x, v, Q, w, prm, ws, intf, intt, extf, extt, plane, contact, friction,
                         L, ne)
    LK.kick_and_damp(v, w, intf, extf, intt, extt, prm, ws, dt, L, ne, clamp, damp_mode)
    LK.half_drift(x, v, Q, w, half, ws, L, ne, True)
    LK.fix_base_values(x, Q, clamp, clamp_x, clamp_Q, L)
    LK.zero(extf)
    LK.zero(extt)


@njit(cache=True, error_model="numpy")
def _copy_lane(src, dst, ls, ld, L):
    """dst[:, k L + ld] = src[:, k L + ls] for every row and column block k."""
    for r in range(src.shape[0]):
        for k in range(src.shape[1] // L):
            dst[r, k * L + ld] = src[r, k * L + ls]


@njit(cache=True, parallel=True)
def run_lanes(x, v, Q, w, prm, uf, ut, has_loads, clamp, clamp_x, clamp_Q, plane, contact,
              has_plane, friction, gravity, has_gravity, damp_mode, dt, n_steps, bound,
              check_every, lanes, rods, xo, vo, Qo, wo, codes, steps):
    """Advance every chunk n_steps or until all its candidates diverged.

    x, v, Q, w, prm, uf, ut: (C, rows, nn L) chunk arrays (x... updated);
    clamp (C, L) bool, clamp_x (C, 3, L), clamp_Q (C, 9, L); xo, vo, Qo, wo:
    outputs like x... holding each candidate's final (or divergence-time) state;
    codes (C, L) int8 divergence code per lane; steps (C, L // rods) int64 steps
    completed per candidate.
    """
    n_chunks = x.shape[0]
    nnl = x.shape[2]
    L = np.uint64(lanes)
    ne = np.uint64(nnl // lanes - 1)
    groups = lanes // rods
    for c in prange(n_chunks):
        ws = np.zeros((N_WS, nnl))
        intf = np.zeros((3, nnl))
        intt = np.zeros((3, nnl))
        extf = np.zeros((3, nnl))
        extt = np.zeros((3, nnl))
        code = np.zeros(lanes, np.int8)
        alive = np.ones(groups, np.bool_)
        n_alive = groups
        done = 0
        for s in range(n_steps):
            _lane_step(x[c], v[c], Q[c], w[c], prm[c], ws, intf, intt, extf, extt, uf[c],
                       ut[c], has_loads, clamp[c], clamp_x[c], clamp_Q[c], plane, contact,
                       has_plane, friction, gravity, has_gravity, damp_mode, dt, s == 0, L, ne)
            done = s + 1
            if done % check_every != 0 and done != n_steps:
                continue
            LK.divergence_codes(x[c], v[c], w[c], bound, L, ne, code)
            died = False
            for g in range(groups):
                if not alive[g]:
                    continue
                bad = False
                for m in range(rods):
                    if code[g * rods + m] != DIV_OK:
                        bad = True
                if bad:
                    alive[g] = False
                    n_alive -= 1
                    died = True
                    steps[c, g] = done
                    for m in range(rods):
                        lane = g * rods + m
                        codes[c, lane] = code[lane]
                        _copy_lane(x[c], xo[c], lane, lane, lanes)
                        _copy_lane(v[c], vo[c], lane, lane, lanes)
                        _copy_lane(Q[c], Qo[c], lane, lane, lanes)
                        _copy_lane(w[c], wo[c], lane, lane, lanes)
            if n_alive == 0:
                break
            if died:
                # dead lanes continue as copies of a healthy candidate's lanes
                g0 = 0
                while not alive[g0]:
                    g0 += 1
                for g in range(groups):
                    if alive[g]:
                        continue
                    for m in range(rods):
                        src = g0 * rods + m
                        dst = g * rods + m
                        _copy_lane(x[c], x[c], src, dst, lanes)
                        _copy_lane(v[c], v[c], src, dst, lanes)
                        _copy_lane(Q[c], Q[c], src, dst, lanes)
                        _copy_lane(w[c], w[c], src, dst, lanes)
                        _copy_lane(ws, ws, src, dst, lanes)
        for g in range(groups):
            if alive[g]:
                steps[c, g] = done
                for m in range(rods):
                    lane = g * rods + m
                    codes[c, lane] = DIV_OK
                    _copy_lane(x[c], xo[c], lane, lane, lanes)
                    _copy_lane(v[c], vo[c], lane, lane, lanes)
                    _copy_lane(Q[c], Qo[c], lane, lane, lanes)
                    _copy_lane(w[c], wo[c], lane, lane, lanes)
