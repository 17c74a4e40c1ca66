"""Muscles of one arm: COOMM's geometry, Hill force–length law and resultants.

Paper eq. (main_muscle_model): an element's contractile force is
``f = nu h(l)``, its force resultant ``n = f t`` along the fibre tangent and
its couple ``m = x × n`` with ``x`` the fibre's cross-sectional offset; both
are added to the rod's internal resultants. Geometry, strengths and the
discrete formulas follow the lab's public octopus-arm model COOMM (Chang et
al., "Energy shaping control of a CyberOctopus soft arm", CDC 2020, and
"Controlling a CyberOctopus soft arm with muscle-like actuation", CDC 2021;
repository ``hanson-hschang/COOMM``, ``coomm/actuations``): fibre offsets are
fractions of the local radius, fibre areas fractions of the local
cross-section, maximum stresses LM 10 kPa, TM (ours, calibrated, see the
preset) and OM 100 kPa.

Fibres, in the material frame (d1 ventral = toward the floor at rest, d2 the
arm's counter-clockwise side, d3 along the arm):

* LM1..LM4: straight, at 0°, 90°, 180°, 270° from d1, offset 7.5/12 r.
  A contracting LM pulls the arm toward its side (LM1 ventral, LM2 CCW,
  LM3 dorsal, LM4 CW).
* TM: central; it squeezes the cross-section, which at constant volume
  lengthens the arm, so its axial resultant is a push (negative tension).
* OM+ / OM-: helices of ±6 turns over the arm at offset 11.25/12 r, four
  fibres per group starting at 0°, 90°, 180°, 270° (COOMM): the group's
  bending couples cancel, leaving the twist.

Discrete formulas (COOMM, per fibre; ``r`` current element radius, ``p = r x̂``
the offset, Voronoi quantities between elements k and k+1):

* strain ``s_k = (sigma_k + d3) + Q[kappa × avg(p) + Δp / (D̂ ε)]_k`` where
  ``Q`` is PyElastica's quadrature kernel (Voronoi -> elements, half weights
  at the two end elements); Hill argument ``|s| / |s|_rest`` (the rest-state
  value of the same formula; TM: the radius ratio ``1/sqrt(|sigma + d3|)``,
  COOMM's TransverseMuscle);
* force ``n_k = nu sigma_max A_k h / e_k · s_k / |s_k|`` (A_k the rest fibre
  area; TM with the sign of a push);
* couple at the Voronoi points ``tau_j = (p_j × n_j + p_{j+1} × n_{j+1}) / 2``.

COOMM turns ``(n, tau)`` into loads with ``Δ(Q^T n)`` and ``Δ(tau) +
Q((kappa × tau) D̂) + (Q (e t) × n) l̂``, with no rescaling by the
dilatations. The engine divides its internal resultants by ``e`` (forces) and
``ε³`` (couples) as PyElastica does for the passive stresses, so this module
hands it ``e n`` and ``ε³ tau``: the loads are then exactly COOMM's (to
round-off; tests/sim/test_octopus_muscles.py checks it against an independent
implementation of COOMM's formulas).

Hill force–length law at full activation (COOMM polynomial):
``h(l) = 3.06 l³ − 13.64 l² + 18.01 l − 6.44``, clipped at 0 and zero for l > 2.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.octopus.presets import OctopusPreset
from sim.rod.layout import (
    P_REST_VOR,
    W_DIL,
    W_KAPPA,
    W_RAD,
    W_SIGMA,
    W_VDIL,
    fill_lanes,
    zeros_aligned,
    zeros_aligned3,
)

#: control elements of the straight and helical fibres (indices into ELEMENTS)
LM_ELEMENTS = (0, 1, 2, 3)
TM_ELEMENT = 4
OMP_ELEMENT = 5
OMM_ELEMENT = 6

# rows of the per-fibre geometry array (N_FIBRES, G_ROWS, n)
G_OX = 0  # offset direction × ratio, d1 component (times the current radius) [-]
G_OY = 1  # offset direction × ratio, d2 component [-]
G_INV_LAM0 = 2  # 1 / rest fibre strain length |s|_rest [-]
G_FMAX = 3  # maximum force sigma_max × rest fibre area [N]
G_ROWS = 4


@njit(cache=True, error_model="numpy")
def hill_force_length(lam):
    """COOMM force–length weight h(lambda) at full activation [-]."""
    h = ((3.06 * lam - 13.64) * lam + 18.01) * lam - 6.44
    # branch-free form (selects), so the element loops that call it vectorise
    h = max(h, 0.0)
    return h if lam <= 2.0 else 0.0


def fibre_strain_rest(ox, oy, radius, rest_voronoi):
    """|s| of a fibre on the straight rest arm (kappa = 0, sigma = 0, ε = 1), (n,)."""
    px, py = radius * ox, radius * oy
    vx = np.diff(px) / rest_voronoi
    vy = np.diff(py) / rest_voronoi
    qx = np.zeros_like(px)
    qy = np.zeros_like(py)
    qx[:-1] += 0.5 * vx
    qx[1:] += 0.5 * vx
    qy[:-1] += 0.5 * vy
    qy[1:] += 0.5 * vy
    return np.sqrt(qx**2 + qy**2 + 1.0)


def muscle_geometry(preset: OctopusPreset, rest_radius_m: np.ndarray):
    """Fibre geometry of one arm.

    Args:
        preset: model constants.
        rest_radius_m: (n,) rest element radii [m].

    Returns:
        ``(geom (12, G_ROWS, n) float64, fibre_element (12,) int64, tm_fmax (n,) [N])``:
        4 LM fibres, then 4 OM+ and 4 OM- fibres.
    """
    n = preset.n_elements
    L = preset.arm_length_m
    r = np.asarray(rest_radius_m, dtype=np.float64)
    if r.shape != (n,):
        raise ValueError(f"rest_radius_m must have shape ({n},), got {r.shape}")
    s_mid = (np.arange(n) + 0.5) / n  # element midpoints, fraction of L
    rest_vor = np.full(n - 1, L / n)
    if not 0.0 < preset.muscle_full_extent <= 1.0:
        raise ValueError(f"muscle_full_extent must be in (0, 1], got {preset.muscle_full_extent}")
    if preset.muscle_full_extent < 1.0:
        envelope = np.clip((1.0 - s_mid) / (1.0 - preset.muscle_full_extent), 0.0, 1.0)
    else:
        envelope = np.ones(n)
    area = np.pi * r**2 * envelope
    specs = []  # (element, ratio, theta(s), sigma_max × area ratio)
    for j, el in enumerate(LM_ELEMENTS):
        specs.append(
            (el, preset.lm_offset_ratio, np.full(n, 0.5 * np.pi * j),
             preset.lm_max_stress_pa * preset.lm_area_ratio)
        )
    for el, sense in ((OMP_ELEMENT, 1.0), (OMM_ELEMENT, -1.0)):
        for j in range(4):
            th = 0.5 * np.pi * j + sense * 2.0 * np.pi * preset.om_turns * s_mid
            specs.append(
                (el, preset.om_offset_ratio, th, preset.om_max_stress_pa * preset.om_area_ratio)
            )
    geom = np.zeros((len(specs), G_ROWS, n))
    elem = np.zeros(len(specs), dtype=np.int64)
    for f, (el, ratio, th, stress_area) in enumerate(specs):
        geom[f, G_OX] = ratio * np.cos(th)
        geom[f, G_OY] = ratio * np.sin(th)
        geom[f, G_INV_LAM0] = 1.0 / fibre_strain_rest(geom[f, G_OX], geom[f, G_OY], r, rest_vor)
        geom[f, G_FMAX] = stress_area * area
        elem[f] = el
    tm_fmax = preset.tm_max_stress_pa * preset.tm_area_ratio * area
    return geom, elem, tm_fmax


@njit(cache=True, error_model="numpy")
def lanes_geometry(geom, tm_fmax, na):
    """The fibre geometry in the lanes layout of the loop (column k na + m for
    element k of arm m; the 8 arms share one geometry): (NF, G_ROWS, n na)
    and tm_fmax (n na,)."""
    n = geom.shape[2]
    gl = zeros_aligned3(geom.shape[0], geom.shape[1], n * na)
    tl = zeros_aligned(n * na)
    for k in range(n):
        for m in range(na):
            for f in range(geom.shape[0]):
                for r in range(geom.shape[1]):
                    gl[f, r, k * na + m] = geom[f, r, k]
            tl[k * na + m] = tm_fmax[k]
    return gl, tl


#: rows of the lanes muscle scratch (ML_ROWS, (n+1) L)
ML_PX = 0  # 2 rows: fibre offset p at the elements (d1, d2) [m]
ML_V = 2  # 3 rows: half of kappa × avg(p) + Δp / (D̂ ε) at the Voronoi points [-]
ML_COUPLE = 5  # 3 rows: muscle couple p × n at the elements [N m]
ML_ACT = 8  # (n L) this fibre's activation of each lane's arm [-]
ML_ROWS = 9


@njit(cache=True, error_model="numpy")
def muscle_loads_lanes(ws, prml, gl, fibre_element, tml, act, scratch, extra_n, extra_tau,
                       L, ne):
    """Muscle resultants of the L arms of one chunk at once (lanes layout, column
    k L + m for element k of arm m), written (not added) into the extra buffers:
    extra_n = e n [N] at the elements and extra_tau = ε³ tau [N m] at the
    Voronoi points, material frame (the module doc's formulas; the engine
    divides them back). With L = 1 this is one arm in PyElastica's layout.

    ws, prml: the chunk's workspace and packed parameters; gl, tml: from
    :func:`lanes_geometry`; act (L, 9) activations; scratch (ML_ROWS, ≥ ne L);
    extra_n (3, ≥ ne L) and extra_tau (3, ≥ (ne - 1) L), written; L, ne as
    np.uint64; act entries 7, 8 (the suckers) are unused here, the plant's
    muscle scale is folded in by the caller. Each arm performs the operations
    of the straightforward arm-by-arm computation in its order, fibre by
    fibre (tests/sim/test_octopus_lanes.py holds the bits to one written out
    there): per fibre the offsets p = r x̂, the Voronoi values, the
    quadrature (0.0 + half of Voronoi point k-1) + half of point k, the Hill
    force along the strain and the couple p × n; TM last. A fibre of an arm
    that is off (activation <= 0, skipped arm by arm) adds an exact +0.0
    (selected, so also where the other terms are not finite), which leaves
    every sum unchanged: the sums start at +0.0 and so are never -0.0. A
    fibre off in every arm is skipped.
    """
    nel = ne * L
    nvl = nel - L
    na = act.shape[0]
    idle = True
    for m in range(na):
        for el in range(7):
            if not act[m, el] <= 0.0:
                idle = False
    if idle:
        # nothing on (the rest phase): what the passes below give with every
        # fibre and TM skipped, 0.0 e and (0.5 (0.0 + 0.0)) ε³
        for i in range(3):
            for j in range(nel):
                extra_n[i, j] = 0.0 * ws[W_DIL, j]
        for j in range(nvl):
            eps = ws[W_VDIL, j]
            c3 = eps * eps * eps
            for i in range(3):
                extra_tau[i, j] = 0.0 * c3
        return
    for i in range(3):
        for j in range(nel):
            extra_n[i, j] = 0.0
            scratch[ML_COUPLE + i, j] = 0.0
    held = -1  # the element whose activations the ML_ACT row holds
    for f in range(gl.shape[0]):
        el = fibre_element[f]
        on = False
        for m in range(na):
            if not act[m, el] <= 0.0:
                on = True
        if not on:
            continue
        if el != held:
            fill_lanes(scratch, ML_ACT, act, el, L, nel)
            held = el
        for j in range(nel):
            rad = ws[W_RAD, j]
            scratch[ML_PX + 0, j] = rad * gl[f, G_OX, j]
            scratch[ML_PX + 1, j] = rad * gl[f, G_OY, j]
        for j in range(nvl):
            jn = j + L
            px0 = scratch[ML_PX + 0, j]
            py0 = scratch[ML_PX + 1, j]
            px1 = scratch[ML_PX + 0, jn]
            py1 = scratch[ML_PX + 1, jn]
            ax = 0.5 * (px0 + px1)
            ay = 0.5 * (py0 + py1)
            kx = ws[W_KAPPA + 0, j]
            ky = ws[W_KAPPA + 1, j]
            kz = ws[W_KAPPA + 2, j]
            dvor = prml[P_REST_VOR, j] * ws[W_VDIL, j]
            # the half that the quadrature gives each neighbouring element,
            # 0.5 v, computed once per point (the same value for both)
            scratch[ML_V + 0, j] = 0.5 * (-kz * ay + (px1 - px0) / dvor)
            scratch[ML_V + 1, j] = 0.5 * (kz * ax + (py1 - py0) / dvor)
            scratch[ML_V + 2, j] = 0.5 * (kx * ay - ky * ax)
        for j in range(nel):
            # quadrature: (0.0 + half of Voronoi point k-1) + half of point k,
            # in the arm-by-arm order of accumulation
            if j < L:
                qx = 0.0 + scratch[ML_V + 0, j]
                qy = 0.0 + scratch[ML_V + 1, j]
                qz = 0.0 + scratch[ML_V + 2, j]
            elif j < nvl:
                qx = (0.0 + scratch[ML_V + 0, j - L]) + scratch[ML_V + 0, j]
                qy = (0.0 + scratch[ML_V + 1, j - L]) + scratch[ML_V + 1, j]
                qz = (0.0 + scratch[ML_V + 2, j - L]) + scratch[ML_V + 2, j]
            else:
                qx = 0.0 + scratch[ML_V + 0, j - L]
                qy = 0.0 + scratch[ML_V + 1, j - L]
                qz = 0.0 + scratch[ML_V + 2, j - L]
            ex = ws[W_SIGMA + 0, j] + qx
            ey = ws[W_SIGMA + 1, j] + qy
            ez = ws[W_SIGMA + 2, j] + 1.0 + qz
            lam = np.sqrt(ex * ex + ey * ey + ez * ez)
            h = hill_force_length(lam * gl[f, G_INV_LAM0, j])
            a = scratch[ML_ACT, j]
            fl = a * gl[f, G_FMAX, j] * h / ws[W_DIL, j] / lam
            fx = fl * ex
            fy = fl * ey
            fz = fl * ez
            ox = scratch[ML_PX + 0, j]
            oy = scratch[ML_PX + 1, j]
            live = not a <= 0.0
            extra_n[0, j] += fx if live else 0.0
            extra_n[1, j] += fy if live else 0.0
            extra_n[2, j] += fz if live else 0.0
            scratch[ML_COUPLE + 0, j] += oy * fz if live else 0.0
            scratch[ML_COUPLE + 1, j] -= ox * fz if live else 0.0
            scratch[ML_COUPLE + 2, j] += ox * fy - oy * fx if live else 0.0
    on = False
    for m in range(na):
        if act[m, TM_ELEMENT] > 0.0:
            on = True
    if on:
        fill_lanes(scratch, ML_ACT, act, TM_ELEMENT, L, nel)
        for j in range(nel):
            sx = ws[W_SIGMA + 0, j]
            sy = ws[W_SIGMA + 1, j]
            sz = ws[W_SIGMA + 2, j] + 1.0
            lam = np.sqrt(sx * sx + sy * sy + sz * sz)
            a_tm = scratch[ML_ACT, j]
            fl = a_tm * tml[j] / ws[W_DIL, j] * hill_force_length(1.0 / np.sqrt(lam)) / lam
            live = a_tm > 0.0
            extra_n[0, j] -= fl * sx if live else 0.0
            extra_n[1, j] -= fl * sy if live else 0.0
            extra_n[2, j] -= fl * sz if live else 0.0
    for i in range(3):
        for j in range(nel):
            extra_n[i, j] *= ws[W_DIL, j]
    for j in range(nvl):
        eps = ws[W_VDIL, j]
        c3 = eps * eps * eps
        for i in range(3):
            extra_tau[i, j] = (
                0.5 * (scratch[ML_COUPLE + i, j] + scratch[ML_COUPLE + i, j + L])
            ) * c3
