"""Rod–rod penalty contact (PyElastica 1.0.0 ``RodRodContact``; Gazzola et al.
2018, eq. 4.8), operation for operation, so that the forces are the same bits.

It reads the internal and external forces already present on the rods, so it
must be called after the loads that precede it in the model's order. Rods in
PyElastica's layout, x (3, n+1), ws (N_WS, n+1) (:mod:`sim.rod.layout`);
the rod–plane contact is in :mod:`sim.rod.kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.rod.layout import W_LEN, W_RAD, W_TAN

#: the pair pre-test of :func:`rod_rod_contact` (squared distance against the
#: squared reach, widened by 1e-12 relative, far above the rounding of the
#: product); not used for reaches so small that their square could underflow
_FAR = 1.0 + 1.0e-12
_TINY_REACH = 1.0e-100
#: the margin of the lanes kernel's box pruning (:func:`_beyond_reach`)
_BOX_FAR = 1.0 + 1.0e-9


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
            reach = radii_sum + length_sum
            dist2 = dx0 * dx0 + dx1 * dx1 + dx2 * dx2
            # clearly out of reach without the square root: dist2 > reach² (1 +
            # 1e-12) computed implies sqrt(dist2) > reach exactly, so the
            # correctly rounded root is >= reach too (same decision, same bits)
            if reach > _TINY_REACH and dist2 > (reach * reach) * _FAR:
                continue
            if np.sqrt(dist2) >= reach:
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


@njit(cache=True, error_model="numpy", inline="always")
def _col_max(a, row, c, count, step):
    """np.max of a[row, c : c + count step : step] as numba computes it (the first
    NaN if any, else the first largest), without making the view."""
    m = a[row, c]
    if np.isnan(m):
        return m
    for i in range(1, count):
        v = a[row, c + i * step]
        if np.isnan(v):
            return v
        if v > m:
            m = v
    return m


@njit(cache=True, error_model="numpy", inline="always")
def _col_min(a, row, c, count, step):
    """np.min of a[row, c : c + count step : step] as numba computes it."""
    m = a[row, c]
    if np.isnan(m):
        return m
    for i in range(1, count):
        v = a[row, c + i * step]
        if np.isnan(v):
            return v
        if v < m:
            m = v
    return m


@njit(cache=True, error_model="numpy", inline="always")
def _beyond_reach(p0, p1, p2, reach, b):
    """Whether point p is certainly farther than ``reach`` from every point of the
    finite box b = (lo0, hi0, lo1, hi1, lo2, hi2): its squared distance to the box
    exceeds reach² by the relative margin ``_BOX_FAR``. False for a non-finite
    point or reach, and for reaches whose square could underflow."""
    if not (np.isfinite(p0) and np.isfinite(p1) and np.isfinite(p2) and np.isfinite(reach)
            and reach > _TINY_REACH):
        return False
    g0 = b[0] - p0
    if p0 - b[1] > g0:
        g0 = p0 - b[1]
    g1 = b[2] - p1
    if p1 - b[3] > g1:
        g1 = p1 - b[3]
    g2 = b[4] - p2
    if p2 - b[5] > g2:
        g2 = p2 - b[5]
    g0 = max(g0, 0.0)
    g1 = max(g1, 0.0)
    g2 = max(g2, 0.0)
    return g0 * g0 + g1 * g1 + g2 * g2 > (reach * reach) * _BOX_FAR


@njit(cache=True, error_model="numpy", inline="always")
def _finite_box(b):
    ok = True
    for i in range(6):
        if not np.isfinite(b[i]):
            ok = False
    return ok


@njit(cache=True, error_model="numpy")
def rod_rod_contact_lanes(x, v, int_f, ext_f, ws, c1, n1, c2, n2, step, k_c, nu_c):
    """:func:`rod_rod_contact` between two rods stored as columns of the same
    arrays (a chunk's rows, :mod:`sim.rod.kernels`): rod 1's node or element i
    is column ``c1 + i step``, i < n1 elements (n1 + 1 nodes), rod 2's
    ``c2 + j step``; the rods' columns must not overlap. The same operations
    in the same order on every element pair that gets past the distance
    pre-test, without array views (inside a time step each view costs a
    reference-count update). Returns True when the AABB test pruned the pair.

    Pruning (the same pairs reach the contact force, in the same order, so
    the same bits): before the element pairs, rod 2's elements whose start
    node is certainly out of reach of rod 1's node box (grown by the largest
    reach any element of rod 1 can add, :func:`_beyond_reach`) are cut from
    the ends of the inner loop, and a row i of rod 1 whose start node is
    certainly out of reach of rod 2's node box is skipped whole: every pair
    so skipped fails the squared-distance pre-test, whose node distance is
    at least the distance to the other rod's box and whose reach
    (r_i + r_j) + (l_i + l_j) is at most r_i + l_i + max r + max l. The
    margin 1e-9 is far above the rounding of either computation; nothing
    is skipped where a value involved is not finite (NaN compares false:
    such pairs reach the kernel as before)."""
    grow1 = _col_max(ws, W_RAD, c1, n1, step) + _col_max(ws, W_LEN, c1, n1, step)
    grow2 = _col_max(ws, W_RAD, c2, n2, step) + _col_max(ws, W_LEN, c2, n2, step)
    box1 = (_col_min(x, 0, c1, n1 + 1, step), _col_max(x, 0, c1, n1 + 1, step),
            _col_min(x, 1, c1, n1 + 1, step), _col_max(x, 1, c1, n1 + 1, step),
            _col_min(x, 2, c1, n1 + 1, step), _col_max(x, 2, c1, n1 + 1, step))
    box2 = (_col_min(x, 0, c2, n2 + 1, step), _col_max(x, 0, c2, n2 + 1, step),
            _col_min(x, 1, c2, n2 + 1, step), _col_max(x, 1, c2, n2 + 1, step),
            _col_min(x, 2, c2, n2 + 1, step), _col_max(x, 2, c2, n2 + 1, step))
    for i in range(3):
        lo1 = box1[2 * i] - grow1
        hi1 = box1[2 * i + 1] + grow1
        lo2 = box2[2 * i] - grow2
        hi2 = box2[2 * i + 1] + grow2
        if hi2 < lo1 or lo2 > hi1:
            return True
    j_first = 0
    j_end = n2
    if _finite_box(box1):
        while j_first < n2:
            q = c2 + j_first * step
            if not _beyond_reach(x[0, q], x[1, q], x[2, q], (ws[W_RAD, q] + ws[W_LEN, q]) + grow1,
                                 box1):
                break
            j_first += 1
        while j_end > j_first:
            q = c2 + (j_end - 1) * step
            if not _beyond_reach(x[0, q], x[1, q], x[2, q], (ws[W_RAD, q] + ws[W_LEN, q]) + grow1,
                                 box1):
                break
            j_end -= 1
    rows = _finite_box(box2)
    for i in range(n1):
        p = c1 + i * step
        pn = p + step
        if rows and _beyond_reach(x[0, p], x[1, p], x[2, p], (ws[W_RAD, p] + ws[W_LEN, p]) + grow2,
                                  box2):
            continue
        l1 = ws[W_LEN, p]
        xa = (x[0, p], x[1, p], x[2, p])
        ea = (l1 * ws[W_TAN + 0, p], l1 * ws[W_TAN + 1, p], l1 * ws[W_TAN + 2, p])
        for j in range(j_first, j_end):
            q = c2 + j * step
            qn = q + step
            l2 = ws[W_LEN, q]
            radii_sum = ws[W_RAD, p] + ws[W_RAD, q]
            length_sum = l1 + l2
            dx0 = x[0, p] - x[0, q]
            dx1 = x[1, p] - x[1, q]
            dx2 = x[2, p] - x[2, q]
            reach = radii_sum + length_sum
            dist2 = dx0 * dx0 + dx1 * dx1 + dx2 * dx2
            if reach > _TINY_REACH and dist2 > (reach * reach) * _FAR:
                continue
            if np.sqrt(dist2) >= reach:
                continue
            xb = (x[0, q], x[1, q], x[2, q])
            eb = (l2 * ws[W_TAN + 0, q], l2 * ws[W_TAN + 1, q], l2 * ws[W_TAN + 2, q])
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
                f_one = 0.5 * (((ext_f[c, p] + ext_f[c, pn]) + int_f[c, p]) + int_f[c, pn])
                f_two = 0.5 * (((ext_f[c, q] + ext_f[c, qn]) + int_f[c, q]) + int_f[c, qn])
                dc = d0 if c == 0 else (d1 if c == 1 else d2)
                normal_force += (-f_one + f_two) * dc
                iv = 0.5 * ((v[c, p] + v[c, pn]) - (v[c, q] + v[c, qn]))
                closing += iv * dc
            normal_force = abs(min(normal_force, 0.0))
            mask = (gamma > 0.0) * 1.0
            damping = nu_c * closing
            mag = normal_force + 0.5 * mask * (damping + k_c * gamma)
            fc = (mag * d0, mag * d1, mag * d2)
            for c in range(3):
                if i == 0:
                    ext_f[c, p] -= fc[c] * 2 / 3
                    ext_f[c, pn] -= fc[c] * 4 / 3
                elif i == n1 - 1:
                    ext_f[c, p] -= fc[c] * 4 / 3
                    ext_f[c, pn] -= fc[c] * 2 / 3
                else:
                    ext_f[c, p] -= fc[c]
                    ext_f[c, pn] -= fc[c]
                if j == 0:
                    ext_f[c, q] += fc[c] * 2 / 3
                    ext_f[c, qn] += fc[c] * 4 / 3
                elif j == n2 - 1:
                    ext_f[c, q] += fc[c] * 4 / 3
                    ext_f[c, qn] += fc[c] * 2 / 3
                else:
                    ext_f[c, q] += fc[c]
                    ext_f[c, qn] += fc[c]
    return False
