"""The mantle: floor contact of the rigid sphere and the arm–body joints.

The engine's ``fixed_joint`` couples two frames at their origins. An arm
attaches to the sphere's surface, not its centre, so the translational
spring here acts between the attachment point ``p = x_b + Q_bᵀ a`` (``a`` in
the body frame) and the arm's base node, and its moment about the centre,
``(p - x_b) × F``, turns the body. The rotational spring/damper is the
engine's ``fixed_joint`` with zero translational constants.

Floor contact of the sphere (ours): penalty normal force ``k p - nu v_z``
(never pulling) at penetration ``p = R - z``, and regularised kinetic
Coulomb friction ``-mu F_n v_c / sqrt(|v_c|² + v_eps²)`` at the contact
point (velocity ``v_c`` includes the spin), with its moment about the centre.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.rod.joints import _rotation_vector
from sim.rod.layout import J_K, J_KT, J_NU, J_NUT

#: velocity scale of the regularised Coulomb friction [m/s]
BODY_SLIP_EPS_M_S = 1.0e-3


@njit(cache=True, error_model="numpy")
def _lab_omega(sQ, sw):
    """Angular velocity in the lab frame, Qᵀ ω."""
    return (
        sQ[0, 0] * sw[0] + sQ[1, 0] * sw[1] + sQ[2, 0] * sw[2],
        sQ[0, 1] * sw[0] + sQ[1, 1] * sw[1] + sQ[2, 1] * sw[2],
        sQ[0, 2] * sw[0] + sQ[1, 2] * sw[1] + sQ[2, 2] * sw[2],
    )


@njit(cache=True, error_model="numpy")
def _add_lab_torque(sQ, st, c0, c1, c2):
    """st += Q c (lab-frame torque into the body's material frame)."""
    for i in range(3):
        st[i] += sQ[i, 0] * c0 + sQ[i, 1] * c1 + sQ[i, 2] * c2


@njit(cache=True, error_model="numpy")
def body_floor_contact(sx, sv, sQ, sw, sf, st, radius_m, k_n_m, nu_ns_m, mu):
    """Floor (z = 0) contact of the sphere; adds to sf (3,) [N] and st (3,) [N m, body frame]."""
    pen = radius_m - sx[2]
    if pen <= 0.0:
        return
    fn = k_n_m * pen - nu_ns_m * sv[2]
    if fn <= 0.0:
        return
    wx, wy, wz = _lab_omega(sQ, sw)
    # contact point offset r = (0, 0, -R); v_c = v + ω × r
    vcx = sv[0] + wy * (-radius_m)
    vcy = sv[1] - wx * (-radius_m)
    slip = np.sqrt(vcx * vcx + vcy * vcy + BODY_SLIP_EPS_M_S * BODY_SLIP_EPS_M_S)
    fx = -mu * fn * vcx / slip
    fy = -mu * fn * vcy / slip
    sf[0] += fx
    sf[1] += fy
    sf[2] += fn
    # r × F with r = (0, 0, -R)
    _add_lab_torque(sQ, st, radius_m * fy, -radius_m * fx, 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def _dev_lane(sQ, ql, rest_rot, m, i, j):
    """fixed_joint's dev[i, j] for Q1 = sQ, Q2 = the directors of column m of the
    chunk rows ql (9, ·), C* = rest_rot[m] (joints._dev_entry, same operations)."""
    d0 = (sQ[0, 0] * ql[3 * i, m] + sQ[0, 1] * ql[3 * i + 1, m]) + sQ[0, 2] * ql[3 * i + 2, m]
    d1 = (sQ[1, 0] * ql[3 * i, m] + sQ[1, 1] * ql[3 * i + 1, m]) + sQ[1, 2] * ql[3 * i + 2, m]
    d2 = (sQ[2, 0] * ql[3 * i, m] + sQ[2, 1] * ql[3 * i + 1, m]) + sQ[2, 2] * ql[3 * i + 2, m]
    return (d0 * rest_rot[m, 0, j] + d1 * rest_rot[m, 1, j]) + d2 * rest_rot[m, 2, j]


@njit(cache=True, error_model="numpy", inline="always")
def _torque_lane(sQ, sw, ql, wl, m, r0, r1, r2, kt, nut, i):
    """joints._torque_component for Q1 = sQ, ω1 = sw and the arm's column m."""
    rv_in = (ql[i, m] * r0 + ql[3 + i, m] * r1) + ql[6 + i, m] * r2
    om2 = (ql[i, m] * wl[0, m] + ql[3 + i, m] * wl[1, m]) + ql[6 + i, m] * wl[2, m]
    om1 = (sQ[0, i] * sw[0] + sQ[1, i] * sw[1]) + sQ[2, i] * sw[2]
    return kt * rv_in - nut * (om2 - om1)


@njit(cache=True, error_model="numpy")
def arm_body_joint_lane(
    sx, sv, sQ, sw, sf, st, attach, xl, vl, ql, wl, ext_f, ext_t, joint, zero_joint, rest_rot, m
):
    """Couple arm m's base to the body, read and written in place.

    sx, sv, sQ, sw, sf, st: body position (3,) [m], velocity (3,) [m/s],
    directors (3, 3), ω (3,) [rad/s, body frame], force and torque buffers;
    the arm's base node and first element are column m of the chunk rows xl,
    vl, ext_f (3, ·), ql (9, ·), wl, ext_t (3, ·); attach (M, 3) attachment
    points in the body frame [m]; joint: (4,) = k [N/m], nu [N s/m], kt
    [N m/rad], nut [N m s/rad]; zero_joint: (4,) the same with k = nu = 0;
    rest_rot (M, 3, 3): rest Q_b Q_arm0ᵀ. The offset spring between the
    attachment point and the base node (its moment turning the body), then
    the engine's ``fixed_joint`` of zero translational constants between the
    body and the arm's base frame, its operations in its order
    (tests/sim/test_octopus_lanes.py holds the bits to ``fixed_joint`` on
    views). No array views are made (each costs a reference count update,
    more than the joint's arithmetic)."""
    k = joint[0]
    nu = joint[1]
    r0 = sQ[0, 0] * attach[m, 0] + sQ[1, 0] * attach[m, 1] + sQ[2, 0] * attach[m, 2]
    r1 = sQ[0, 1] * attach[m, 0] + sQ[1, 1] * attach[m, 1] + sQ[2, 1] * attach[m, 2]
    r2 = sQ[0, 2] * attach[m, 0] + sQ[1, 2] * attach[m, 1] + sQ[2, 2] * attach[m, 2]
    wx, wy, wz = _lab_omega(sQ, sw)
    pv0 = sv[0] + wy * r2 - wz * r1
    pv1 = sv[1] + wz * r0 - wx * r2
    pv2 = sv[2] + wx * r1 - wy * r0
    f0 = k * (xl[0, m] - (sx[0] + r0)) + nu * (vl[0, m] - pv0)
    f1 = k * (xl[1, m] - (sx[1] + r1)) + nu * (vl[1, m] - pv1)
    f2 = k * (xl[2, m] - (sx[2] + r2)) + nu * (vl[2, m] - pv2)
    sf[0] += f0
    sf[1] += f1
    sf[2] += f2
    ext_f[0, m] -= f0
    ext_f[1, m] -= f1
    ext_f[2, m] -= f2
    _add_lab_torque(sQ, st, r1 * f2 - r2 * f1, r2 * f0 - r0 * f2, r0 * f1 - r1 * f0)
    # fixed_joint(body, arm base, zero_joint, rest_rot[m]) (sim.rod.joints)
    kj = zero_joint[J_K]
    nuj = zero_joint[J_NU]
    kt = zero_joint[J_KT]
    nut = zero_joint[J_NUT]
    for i in range(3):
        fc = kj * (xl[i, m] - sx[i]) + nuj * (vl[i, m] - sv[i])
        sf[i] += fc
        ext_f[i, m] -= fc
    q0, q1, q2 = _rotation_vector(
        _dev_lane(sQ, ql, rest_rot, m, 0, 0),
        _dev_lane(sQ, ql, rest_rot, m, 1, 0),
        _dev_lane(sQ, ql, rest_rot, m, 2, 0),
        _dev_lane(sQ, ql, rest_rot, m, 0, 1),
        _dev_lane(sQ, ql, rest_rot, m, 1, 1),
        _dev_lane(sQ, ql, rest_rot, m, 2, 1),
        _dev_lane(sQ, ql, rest_rot, m, 0, 2),
        _dev_lane(sQ, ql, rest_rot, m, 1, 2),
        _dev_lane(sQ, ql, rest_rot, m, 2, 2),
    )
    tq0 = _torque_lane(sQ, sw, ql, wl, m, q0, q1, q2, kt, nut, 0)
    tq1 = _torque_lane(sQ, sw, ql, wl, m, q0, q1, q2, kt, nut, 1)
    tq2 = _torque_lane(sQ, sw, ql, wl, m, q0, q1, q2, kt, nut, 2)
    for i in range(3):
        st[i] -= (sQ[i, 0] * tq0 + sQ[i, 1] * tq1) + sQ[i, 2] * tq2
        ext_t[i, m] += (ql[3 * i, m] * tq0 + ql[3 * i + 1, m] * tq1) + ql[3 * i + 2, m] * tq2
