"""Radial symmetry of the eight-armed robot: P^gamma, A_delta and u_phi.

Paper, "Radial symmetry reduction". ``P`` maps the arm blocks
``[u1, ..., u8]`` to ``[u8, u1, ..., u7]``: after ``P`` arm m does what arm
m-1 did. Arms are numbered counter-clockwise (arm m rests at
``phi_m = (m - 1/2) 45 deg``), so ``P`` turns the whole actuation pattern by
``+45 deg`` and ``P^gamma u`` crawls toward the direction of ``u`` plus
``gamma * 45 deg`` (checked on the simulator in ``tests/sim/test_octopus_symmetry.py``).

Sign convention (ours, fixed once): ``phi = gamma * dphi + delta`` with
``delta in [-dphi/2, dphi/2)``, ``u_phi = A_delta P^gamma u`` with
``A_delta = (1 - |delta|/dphi) I + (|delta|/dphi) P^sgn(delta)``; then ``u_phi``
crawls toward ``phi`` whenever ``u`` crawls toward 0. The paper writes the
equivariance as ``J(P^gamma u; phi - gamma dphi) = J(u; phi)`` and the
boundary term as ``A_{-dphi/2} u`` at ``+dphi/2``, which is the same statement
for the opposite rotation sense of ``P``; with our ``P`` the boundary term is
``A_{+dphi/2} u`` at ``+dphi/2`` (equal, by ``P A_{-dphi/2} = A_{+dphi/2}``, to
``A_{-dphi/2} u`` at ``-dphi/2``).
"""

from __future__ import annotations

import numpy as np

from sim.control import ARM_DIM, DIM, N_ARMS

#: angle between adjacent arms [rad]
DPHI_RAD = 2.0 * np.pi / N_ARMS


def _blocks(u: np.ndarray) -> tuple[np.ndarray, bool]:
    arr = np.asarray(u, dtype=np.float64)
    single = arr.ndim == 1
    arr2 = arr[None, :] if single else arr
    if arr2.ndim != 2 or arr2.shape[1] != DIM:
        raise ValueError(f"controls must have shape ({DIM},) or (B, {DIM}), got {arr.shape}")
    return arr2.reshape(arr2.shape[0], N_ARMS, ARM_DIM), single


def permute(u: np.ndarray, gamma: int) -> np.ndarray:
    """``P^gamma u``: arm m receives arm (m - gamma)'s block; any integer gamma.

    Args:
        u: (216,) or (B, 216) controls.
        gamma: number of arm steps (negative allowed; P^8 = I).
    """
    blocks, single = _blocks(u)
    out = np.roll(blocks, int(gamma), axis=1).reshape(blocks.shape[0], DIM)
    return out[0] if single else out


def blend(u: np.ndarray, delta_rad: float) -> np.ndarray:
    """``A_delta u = (1 - |delta|/dphi) u + (|delta|/dphi) P^sgn(delta) u``, |delta| <= dphi."""
    if not np.isfinite(delta_rad) or abs(delta_rad) > DPHI_RAD + 1e-12:
        raise ValueError(f"|delta_rad| must be at most 2 pi / 8, got {delta_rad}")
    w = abs(float(delta_rad)) / DPHI_RAD
    arr = np.asarray(u, dtype=np.float64)
    if w == 0.0:
        _blocks(arr)
        return arr.copy()
    return (1.0 - w) * arr + w * permute(arr, 1 if delta_rad > 0 else -1)


def split_direction(phi_rad: float) -> tuple[int, float]:
    """``phi = gamma dphi + delta`` with gamma in 0..7 and delta in [-dphi/2, dphi/2)."""
    if not np.isfinite(phi_rad):
        raise ValueError(f"direction must be finite, got {phi_rad}")
    k = np.floor(float(phi_rad) / DPHI_RAD + 0.5)
    delta = float(phi_rad) - k * DPHI_RAD
    return int(k) % N_ARMS, delta


def direction_control(u: np.ndarray, phi_rad: float) -> np.ndarray:
    """``u_phi = A_delta P^gamma u``: the control meant to crawl toward ``phi_rad`` [rad]."""
    gamma, delta = split_direction(phi_rad)
    return blend(permute(u, gamma), delta)
