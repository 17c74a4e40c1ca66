"""Suckers: capture-distance adhesion and tangential damping (our model).

The paper (Fig. 2g) says only: "within the capture distance, sucker adhesion
attracts the arm to the floor while tangential damping suppresses slip".
No public model exists, so ours is (all constants in the preset, ours):

* Two groups per arm on the ventral side (director d1): proximal S_p and
  mid-arm S_m over fixed arc-length ranges; each element carries the length
  of its overlap with a group [m].
* The ventral surface height of element k is ``h = z_mid + r d1_z`` (the
  suckers face the floor only when d1 points down, so a twisted arm lets go).
  Capture weight ``c = clip((d_c - h) / d_c, 0, 1)``: full at contact, falling
  linearly to zero at the capture distance d_c, so the force is continuous.
* Adhesion: a downward force ``nu q c l_g`` (q [N/m] per unit length at full
  activation). Added before the floor contact, it raises the normal load the
  floor reacts to, and with it the Coulomb friction.
* Tangential damping: a force opposing the element's horizontal velocity with
  coefficient ``b = nu beta c l_g`` [N s/m]. It is applied as the exact
  exponential decay over one step, ``F = -(m/dt)(1 - exp(-b dt/m)) v``, which
  never reverses the velocity, so a strong grip cannot make the explicit
  step unstable.
Each element's force is split equally between its two nodes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim._rod_layout import P_MASS, W_RAD
from sim.octopus.presets import OctopusPreset


def sucker_lengths(preset: OctopusPreset) -> np.ndarray:
    """(2, n) overlap of each element with the S_p and S_m ranges [m]."""
    n = preset.n_elements
    L = preset.arm_length_m
    edges = np.linspace(0.0, L, n + 1)
    out = np.zeros((2, n))
    for g, (a, b) in enumerate((preset.sp_range, preset.sm_range)):
        if not 0.0 <= a < b <= 1.0:
            raise ValueError(f"sucker range must satisfy 0 <= start < end <= 1, got {(a, b)}")
        lo = np.maximum(edges[:-1], a * L)
        hi = np.minimum(edges[1:], b * L)
        out[g] = np.clip(hi - lo, 0.0, None)
    return out


@njit(cache=True, error_model="numpy")
def sucker_loads(
    x, v, Q, prm, ws, lengths, a_p, a_m, capture_m, adhesion_n_m, damping_ns_m2, dt, ext_f
):
    """Add the suckers' adhesion and tangential damping of one arm to ext_f.

    x, v: (3, n+1) [m], [m/s]; Q: (3, 3, n); prm, ws: packed rod arrays (ws
    radius of this step); lengths: (2, n) group overlaps [m]; a_p, a_m:
    activations of S_p and S_m [0, 1] (times the suction scale); capture_m
    [m]; adhesion_n_m [N/m]; damping_ns_m2 [N s/m²]; dt [s]; ext_f (3, n+1)
    [N], updated. The floor is the plane z = 0.
    """
    n = Q.shape[2]
    if a_p <= 0.0 and a_m <= 0.0:
        return
    for k in range(n):
        lg = a_p * lengths[0, k] + a_m * lengths[1, k]
        if lg <= 0.0:
            continue
        h = 0.5 * (x[2, k] + x[2, k + 1]) + ws[W_RAD, k] * Q[0, 2, k]
        cap = (capture_m - h) / capture_m
        if cap <= 0.0:
            continue
        if cap > 1.0:
            cap = 1.0
        w = cap * lg
        fz = -adhesion_n_m * w
        m = 0.5 * (prm[P_MASS, k] + prm[P_MASS, k + 1])
        decay = (m / dt) * (1.0 - np.exp(-damping_ns_m2 * w * dt / m))
        vx = 0.5 * (v[0, k] + v[0, k + 1])
        vy = 0.5 * (v[1, k] + v[1, k + 1])
        fx = -decay * vx
        fy = -decay * vy
        ext_f[0, k] += 0.5 * fx
        ext_f[1, k] += 0.5 * fy
        ext_f[2, k] += 0.5 * fz
        ext_f[0, k + 1] += 0.5 * fx
        ext_f[1, k + 1] += 0.5 * fy
        ext_f[2, k + 1] += 0.5 * fz
