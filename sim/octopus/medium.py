"""The medium: hydrodynamic drag of sea water on the arms and the mantle (our model).

A crawling octopus moves through water, so nothing it launches can glide:
every arm element and the mantle feel quadratic (Morison-form) drag against
their velocity through still water.

* Arm element k (current radius r, length l, unit tangent t, velocity v the
  mean of its two nodes): the velocity splits into the tangential part
  ``v_t = (v·t) t`` and the normal part ``v_n = v - v_t``, and

      F = -1/2 rho_w (2 r l) [C_n |v_n| v_n + C_t |v_t| v_t]

  split equally between the element's two nodes. ``C_n`` is the cross-flow
  coefficient of a circular cylinder (about 1.1 for Re 1e2–1e4; arm
  elements see Re = 2 r |v| / nu_w of roughly 10–2000), ``C_t = C_n / 50``
  after Yekutieli et al. 2005 (J Neurophysiol 94:1443), who measured the
  octopus arm's perpendicular drag coefficient at about 50 times its
  tangential one. Both terms act on the diameter area ``2 r l`` per
  element, so the drag does not depend on the number of elements.
  **Not COOMM's numbers**: COOMM's ``DragForce`` (Chang et al.) is
  ``-1/2 rho_w C_per (2 r l) |v_i| v_i`` for each of the two normal
  material components i = 1, 2 separately (ours: ``|v_n| v_n`` on the
  normal part as a whole: the same for motion along d1 or d2, √2 more
  for motion diagonal to them) and ``-1/2 rho_w C_tan (pi 2 r l) |v_3| v_3``
  on the *wetted* area for the tangential one, π times ours at the same
  coefficient. The preset's ``drag_tangential_wetted`` switches the
  tangential term to the wetted area (measured in docs/simulator.md
  "Medium"; off by default in this round).
* Mantle (sphere of radius R): ``F = -1/2 rho_w C_d pi R² |v| v`` with the
  sphere's C_d = 0.47 (Re 1e3–1e5).

Rotational drag and added mass are left out (the arms rotate slowly about
their own axis; added mass slows accelerations but changes no rest state).
The explicit step is stable for the drag: per unit length its rate is
``dt 2 C_n |v| / (pi r)`` relative to the mass, 0.1 at 1 m/s on the 1.2 mm tip
at ``dt = 2e-4 s``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.rod.layout import W_LEN, W_RAD, W_TAN


@njit(cache=True, error_model="numpy")
def arm_drag_lanes(v, ws, half_rho_cn, half_rho_ct, ext_f, fe, L, ne):
    """Add the water's drag on the L arms of one chunk to ext_f (3, (ne+1) L) [N, lab
    frame], all arms at once (lanes layout; L = 1: one arm in PyElastica's layout).

    v: node velocities [m/s]; ws: the chunk's workspace after
    ``update_geometry`` (tangent, radius, length of this step); half_rho_cn =
    rho_w C_n / 2, half_rho_ct = rho_w C_t / 2 [kg/m³]; fe (3, ≥ ne L) scratch
    for the element forces; L, ne np.uint64. Each element's force (on its mean
    velocity, the module doc's formula) goes half to each node; each node takes
    the half force of its element k-1, then of k, as an arm-by-arm loop over the
    elements adds them (tests/sim/test_octopus_lanes.py holds the bits to one)."""
    nel = ne * L
    for j in range(nel):
        jn = j + L
        vx = 0.5 * (v[0, j] + v[0, jn])
        vy = 0.5 * (v[1, j] + v[1, jn])
        vz = 0.5 * (v[2, j] + v[2, jn])
        tx = ws[W_TAN + 0, j]
        ty = ws[W_TAN + 1, j]
        tz = ws[W_TAN + 2, j]
        vt = vx * tx + vy * ty + vz * tz
        nx = vx - vt * tx
        ny = vy - vt * ty
        nz = vz - vt * tz
        vn = np.sqrt(nx * nx + ny * ny + nz * nz)
        d_l = 2.0 * ws[W_RAD, j] * ws[W_LEN, j]
        cn = -half_rho_cn * d_l * vn
        ct = -half_rho_ct * d_l * abs(vt)
        fe[0, j] = 0.5 * (cn * nx + ct * vt * tx)
        fe[1, j] = 0.5 * (cn * ny + ct * vt * ty)
        fe[2, j] = 0.5 * (cn * nz + ct * vt * tz)
    for i in range(3):
        for j in range(L):
            ext_f[i, j] += fe[i, j]
        for j in range(L, nel):
            ext_f[i, j] = (ext_f[i, j] + fe[i, j - L]) + fe[i, j]
        for j in range(nel, nel + L):
            ext_f[i, j] += fe[i, j - L]


@njit(cache=True, error_model="numpy")
def body_drag(sv, coeff, sf):
    """Add the mantle's drag ``-coeff |v| v`` to sf (3,) [N]; coeff = rho_w C_d pi R² / 2."""
    s = np.sqrt(sv[0] * sv[0] + sv[1] * sv[1] + sv[2] * sv[2])
    for i in range(3):
        sf[i] -= coeff * s * sv[i]
