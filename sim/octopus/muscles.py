"""Muscles of one arm: geometry, Hill force–length law, internal resultants.

Paper eq. (main_muscle_model): an element's contractile force is
``f = nu h(l)``, its force resultant ``n = f t`` along the fibre tangent and
its couple ``m = x × n`` with ``x`` the fibre's cross-sectional offset; both
are added to the rod's passive internal resultants. Geometry and strengths
follow the lab's public octopus-arm model COOMM (Chang et al., "Energy
shaping control of a CyberOctopus soft arm", 2020; repository
``hanson-hschang/coomm``): fibre offsets are fractions of the local radius,
fibre areas fractions of the local cross-section, maximum stresses LM 10 kPa,
TM 15 kPa, OM 100 kPa. Ours: the strength falls linearly to zero over the
distal part of the arm (``muscle_full_extent``, see the preset).

Fibres, in the material frame (d1 ventral = toward the floor at rest, d2 the
arm's counter-clockwise side, d3 along the arm):

* LM1..LM4: straight, at 0°, 90°, 180°, 270° from d1, offset 7.5/12 r.
  A contracting LM pulls the arm toward its side (LM1 ventral, LM2 CCW,
  LM3 dorsal, LM4 CW).
* TM: central; it squeezes the cross-section, which at constant volume
  lengthens the arm, so its axial resultant is a push (negative tension).
* OM+ / OM-: helices of ±6 turns over the arm at offset 11.25/12 r. Each
  group has two diametrically opposed fibres (ours: the pair's bending
  couples cancel, leaving the twist), so OM+ and OM- twist in opposite senses.

Muscle strain (COOMM): the fibre's stretch vector per unit rest arc length is
``(sigma + d3) + kappa × x + dx/ds`` (material frame); its length divided by
the rest value is the Hill argument. TM's argument is the radius ratio
``1/sqrt(e)``. Force-length law at full activation (COOMM polynomial):
``h(l) = 3.06 l³ − 13.64 l² + 18.01 l − 6.44``, clipped at 0 and zero for l > 2.
The fibre area follows the element's volume-conserving cross-section (A/e).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim._rod_layout import W_DIL, W_KAPPA, W_RAD, W_SIGMA
from sim.octopus.presets import OctopusPreset

#: control elements of the straight and helical fibres (indices into ELEMENTS)
LM_ELEMENTS = (0, 1, 2, 3)
TM_ELEMENT = 4
OMP_ELEMENT = 5
OMM_ELEMENT = 6

# rows of the per-fibre geometry array (N_FIBRES, G_ROWS, n)
G_OX = 0  # offset direction × ratio, d1 component (times the current radius) [-]
G_OY = 1  # offset direction × ratio, d2 component [-]
G_DX = 2  # d(offset)/ds at rest, d1 component [-]
G_DY = 3  # d(offset)/ds at rest, d2 component [-]
G_INV_LAM0 = 4  # 1 / rest fibre stretch |d3 + dx/ds| [-]
G_FMAX = 5  # maximum force sigma_max × rest fibre area [N]
G_ROWS = 6


@njit(cache=True, error_model="numpy")
def hill_force_length(lam):
    """COOMM force–length weight h(lambda) at full activation [-]."""
    h = ((3.06 * lam - 13.64) * lam + 18.01) * lam - 6.44
    # branch-free form (selects), so the element loops that call it vectorise
    h = max(h, 0.0)
    return h if lam <= 2.0 else 0.0


def muscle_geometry(preset: OctopusPreset, rest_radius_m: np.ndarray):
    """Fibre geometry of one arm.

    Args:
        preset: model constants.
        rest_radius_m: (n,) rest element radii [m].

    Returns:
        ``(geom (8, G_ROWS, n) float64, fibre_element (8,) int64, tm_fmax (n,) [N])``.
    """
    n = preset.n_elements
    L = preset.arm_length_m
    r = np.asarray(rest_radius_m, dtype=np.float64)
    if r.shape != (n,):
        raise ValueError(f"rest_radius_m must have shape ({n},), got {r.shape}")
    s = (np.arange(n) + 0.5) * L / n
    drds = np.gradient(r, s) if n > 1 else np.zeros(n)
    if not 0.0 < preset.muscle_full_extent <= 1.0:
        raise ValueError(f"muscle_full_extent must be in (0, 1], got {preset.muscle_full_extent}")
    if preset.muscle_full_extent < 1.0:
        envelope = np.clip((1.0 - s / L) / (1.0 - preset.muscle_full_extent), 0.0, 1.0)
    else:
        envelope = np.ones(n)
    area = np.pi * r**2 * envelope
    specs = []  # (element, ratio, theta(s), dtheta/ds, fmax)
    for j, el in enumerate(LM_ELEMENTS):
        th = np.full(n, 0.5 * np.pi * j)
        specs.append(
            (
                el,
                preset.lm_offset_ratio,
                th,
                np.zeros(n),
                preset.lm_max_stress_pa * preset.lm_area_ratio,
            )
        )
    wave = 2.0 * np.pi * preset.om_turns / L
    for el, sense in ((OMP_ELEMENT, 1.0), (OMM_ELEMENT, -1.0)):
        for start in (0.0, np.pi):
            th = start + sense * wave * s
            specs.append(
                (
                    el,
                    preset.om_offset_ratio,
                    th,
                    np.full(n, sense * wave),
                    preset.om_max_stress_pa * preset.om_area_ratio,
                )
            )
    geom = np.zeros((len(specs), G_ROWS, n))
    elem = np.zeros(len(specs), dtype=np.int64)
    for f, (el, ratio, th, dth, stress_area) in enumerate(specs):
        c, sn = np.cos(th), np.sin(th)
        geom[f, G_OX] = ratio * c
        geom[f, G_OY] = ratio * sn
        geom[f, G_DX] = ratio * (drds * c - r * dth * sn)
        geom[f, G_DY] = ratio * (drds * sn + r * dth * c)
        geom[f, G_INV_LAM0] = 1.0 / np.sqrt(1.0 + geom[f, G_DX] ** 2 + geom[f, G_DY] ** 2)
        geom[f, G_FMAX] = stress_area * area
        elem[f] = el
    tm_fmax = preset.tm_max_stress_pa * preset.tm_area_ratio * area
    return geom, elem, tm_fmax


#: rows of the per-arm muscle scratch (MS_ROWS, n)
MS_KAPPA = 0  # 3 rows: curvature at the elements [1/m]
MS_COUPLE = 3  # 3 rows: muscle couple at the elements [N m]
MS_INV_E = 6  # 1 / dilatation at the elements [-]
MS_ROWS = 7


@njit(cache=True, error_model="numpy")
def muscle_loads(ws, geom, fibre_element, tm_fmax, act, scratch, extra_n, extra_tau):
    """Muscle resultants of one arm, written (not added) into the extra buffers.

    ws: (N_WS, n+1) rod workspace after ``update_geometry`` (sigma, kappa,
    radius, dilatation of this step); geom (NF, G_ROWS, n), fibre_element
    (NF,) int, tm_fmax (n,) [N]: from :func:`muscle_geometry`; act: (9,)
    activations of the arm's elements [0, 1] (entries 7, 8 are the suckers,
    unused here; the plant's muscle scale is folded in by the caller);
    scratch: (MS_ROWS, n). Outputs: extra_n (3, n) [N] and extra_tau (3, n-1)
    [N m], both in the material frame.

    Loops run fibre by fibre over all elements (the inner loop over elements
    has no indirection, so it vectorises).
    """
    n = extra_n.shape[1]
    for i in range(3):
        # curvature at the element: mean of the neighbouring Voronoi points
        scratch[MS_KAPPA + i, 0] = ws[W_KAPPA + i, 0]
        for k in range(1, n - 1):
            scratch[MS_KAPPA + i, k] = 0.5 * (ws[W_KAPPA + i, k - 1] + ws[W_KAPPA + i, k])
        scratch[MS_KAPPA + i, n - 1] = ws[W_KAPPA + i, n - 2]
        for k in range(n):
            extra_n[i, k] = 0.0
            scratch[MS_COUPLE + i, k] = 0.0
    for k in range(n):
        scratch[MS_INV_E, k] = 1.0 / ws[W_DIL, k]
    for f in range(geom.shape[0]):
        a = act[fibre_element[f]]
        if a <= 0.0:
            continue
        for k in range(n):
            kx = scratch[MS_KAPPA + 0, k]
            ky = scratch[MS_KAPPA + 1, k]
            kz = scratch[MS_KAPPA + 2, k]
            rad = ws[W_RAD, k]
            ox = rad * geom[f, G_OX, k]
            oy = rad * geom[f, G_OY, k]
            # (sigma + d3) + kappa × (ox, oy, 0) + dx/ds
            ex = ws[W_SIGMA + 0, k] - kz * oy + geom[f, G_DX, k]
            ey = ws[W_SIGMA + 1, k] + kz * ox + geom[f, G_DY, k]
            ez = ws[W_SIGMA + 2, k] + 1.0 + kx * oy - ky * ox
            lam = np.sqrt(ex * ex + ey * ey + ez * ez)
            h = hill_force_length(lam * geom[f, G_INV_LAM0, k])
            # force along the unit tangent e / lam
            fl = a * geom[f, G_FMAX, k] * scratch[MS_INV_E, k] * h / lam
            fx = fl * ex
            fy = fl * ey
            fz = fl * ez
            extra_n[0, k] += fx
            extra_n[1, k] += fy
            extra_n[2, k] += fz
            # couple x × n with x = (ox, oy, 0)
            scratch[MS_COUPLE + 0, k] += oy * fz
            scratch[MS_COUPLE + 1, k] -= ox * fz
            scratch[MS_COUPLE + 2, k] += ox * fy - oy * fx
    a_tm = act[TM_ELEMENT]
    if a_tm > 0.0:
        for k in range(n):
            e = ws[W_DIL, k]
            sx = ws[W_SIGMA + 0, k]
            sy = ws[W_SIGMA + 1, k]
            sz = ws[W_SIGMA + 2, k] + 1.0
            fl = a_tm * tm_fmax[k] / e * hill_force_length(1.0 / np.sqrt(e))
            fl /= np.sqrt(sx * sx + sy * sy + sz * sz)
            extra_n[0, k] -= fl * sx
            extra_n[1, k] -= fl * sy
            extra_n[2, k] -= fl * sz
    for i in range(3):
        for k in range(n - 1):
            extra_tau[i, k] = 0.5 * (scratch[MS_COUPLE + i, k] + scratch[MS_COUPLE + i, k + 1])
