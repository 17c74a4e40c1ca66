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
G_LAM0 = 4  # rest fibre stretch |d3 + dx/ds| [-]
G_FMAX = 5  # maximum force sigma_max × rest fibre area [N]
G_ROWS = 6


@njit(cache=True)
def hill_force_length(lam):
    """COOMM force–length weight h(lambda) at full activation [-]."""
    if lam > 2.0:
        return 0.0
    h = ((3.06 * lam - 13.64) * lam + 18.01) * lam - 6.44
    return h if h > 0.0 else 0.0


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
        geom[f, G_LAM0] = np.sqrt(1.0 + geom[f, G_DX] ** 2 + geom[f, G_DY] ** 2)
        geom[f, G_FMAX] = stress_area * area
        elem[f] = el
    tm_fmax = preset.tm_max_stress_pa * preset.tm_area_ratio * area
    return geom, elem, tm_fmax


@njit(cache=True)
def muscle_loads(ws, geom, fibre_element, tm_fmax, act, extra_n, extra_tau):
    """Muscle resultants of one arm, written (not added) into the extra buffers.

    ws: (N_WS, n+1) rod workspace after ``update_geometry`` (sigma, kappa,
    radius, dilatation of this step); geom (NF, G_ROWS, n), fibre_element
    (NF,) int, tm_fmax (n,) [N]: from :func:`muscle_geometry`; act: (9,)
    activations of the arm's elements [0, 1] (entries 7, 8 are the suckers,
    unused here; the plant's muscle scale is folded in by the caller).
    Outputs: extra_n (3, n)
    [N] and extra_tau (3, n-1) [N m], both in the material frame.
    """
    n = extra_n.shape[1]
    nf = geom.shape[0]
    pc0 = 0.0
    pc1 = 0.0
    pc2 = 0.0
    for k in range(n):
        # curvature at the element: mean of the neighbouring Voronoi points
        if k == 0:
            kx = ws[W_KAPPA + 0, 0]
            ky = ws[W_KAPPA + 1, 0]
            kz = ws[W_KAPPA + 2, 0]
        elif k == n - 1:
            kx = ws[W_KAPPA + 0, n - 2]
            ky = ws[W_KAPPA + 1, n - 2]
            kz = ws[W_KAPPA + 2, n - 2]
        else:
            kx = 0.5 * (ws[W_KAPPA + 0, k - 1] + ws[W_KAPPA + 0, k])
            ky = 0.5 * (ws[W_KAPPA + 1, k - 1] + ws[W_KAPPA + 1, k])
            kz = 0.5 * (ws[W_KAPPA + 2, k - 1] + ws[W_KAPPA + 2, k])
        sx = ws[W_SIGMA + 0, k]
        sy = ws[W_SIGMA + 1, k]
        sz = ws[W_SIGMA + 2, k] + 1.0
        inv_e = 1.0 / ws[W_DIL, k]
        rad = ws[W_RAD, k]
        n0 = 0.0
        n1 = 0.0
        n2 = 0.0
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        for f in range(nf):
            a = act[fibre_element[f]]
            if a <= 0.0:
                continue
            ox = rad * geom[f, G_OX, k]
            oy = rad * geom[f, G_OY, k]
            # (sigma + d3) + kappa × (ox, oy, 0) + dx/ds
            ex = sx - kz * oy + geom[f, G_DX, k]
            ey = sy + kz * ox + geom[f, G_DY, k]
            ez = sz + kx * oy - ky * ox
            lam = np.sqrt(ex * ex + ey * ey + ez * ez)
            h = hill_force_length(lam / geom[f, G_LAM0, k])
            if h <= 0.0:
                continue
            # force along the unit tangent e / lam
            fl = a * geom[f, G_FMAX, k] * inv_e * h / lam
            fx = fl * ex
            fy = fl * ey
            fz = fl * ez
            n0 += fx
            n1 += fy
            n2 += fz
            # couple x × n with x = (ox, oy, 0)
            c0 += oy * fz
            c1 -= ox * fz
            c2 += ox * fy - oy * fx
        a_tm = act[4]
        if a_tm > 0.0:
            fl = a_tm * tm_fmax[k] * inv_e * hill_force_length(np.sqrt(inv_e))
            fl /= np.sqrt(sx * sx + sy * sy + sz * sz)
            n0 -= fl * sx
            n1 -= fl * sy
            n2 -= fl * sz
        extra_n[0, k] = n0
        extra_n[1, k] = n1
        extra_n[2, k] = n2
        if k > 0:
            extra_tau[0, k - 1] = 0.5 * (pc0 + c0)
            extra_tau[1, k - 1] = 0.5 * (pc1 + c1)
            extra_tau[2, k - 1] = 0.5 * (pc2 + c2)
        pc0 = c0
        pc1 = c1
        pc2 = c2
