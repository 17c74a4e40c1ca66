"""Behaviour embeddings of recorded CyberOctopus trajectories (for AutoQD).

AutoQD (Hedayatian & Nikolaidis, ICLR 2026, arXiv:2506.05634) describes a
policy by its occupancy measure, the distribution of the state-action pairs
it visits, and embeds that distribution with random Fourier features (RFF,
Rahimi & Recht 2007): ``psi(pi) = mean_t phi(z_t)`` with
``phi(z) = sqrt(2/D) cos(W z + b)``, ``W ~ N(0, I / sigma^2)``,
``b ~ U[0, 2 pi)``, so that ``|psi(pi) - psi(pi')|`` approximates the maximum
mean discrepancy between the two occupancy measures under a Gaussian kernel
of bandwidth sigma. The map (W, b) is fixed by a seed, so every worker
embeds every evaluation in the same space.

What a state-action sample ``z_t`` is here (our choice; the paper's tasks
are MDPs with given state vectors), one per recorded frame, 28 numbers:

* the mantle's displacement from its start, x and y, in arm lengths (2);
* its heading change as (cos, sin) (2);
* each arm tip's position relative to the mantle, in the mantle's own
  frame (rotated by the heading), x and y, in arm lengths (16);
* each arm's mean activation over its 9 muscle channels, in [0, 1] (8),
  the "action" (the control is open loop, so this is a function of time).

Frames are the simulator's recording (``evaluate_batch(record=True)``, at
the preset's ``frame_rate_hz``), the rest phase included, uniformly
weighted (a finite-horizon, undiscounted occupancy measure).
"""

from __future__ import annotations

import numpy as np

from sim._libm import arctan2

#: numbers per state-action sample (see the module docstring)
SAMPLE_DIM = 28
#: default embedding size D and kernel bandwidth sigma (in the units of z)
DEFAULT_EMBED_DIM = 64
DEFAULT_BANDWIDTH = 1.0
DEFAULT_EMBED_SEED = 20260616


def state_action_samples(frames: dict, arm_length_m: float) -> np.ndarray:
    """The state-action samples of recorded trajectories.

    Args:
        frames: ``CycleResult.frames``: ``body`` (B, F, 12) position [m] and
            director rows, ``arms`` (B, F, 8, 3, n+1) node positions [m],
            ``activation`` (B, F, 8, 9) in [0, 1].
        arm_length_m: the unit of length [m] (the rest arm length L0).

    Returns:
        (B, F, 28) float64 (see the module docstring).
    """
    if arm_length_m <= 0:
        raise ValueError(f"arm_length_m must be positive, got {arm_length_m}")
    body = np.asarray(frames["body"], dtype=np.float64)
    arms = np.asarray(frames["arms"], dtype=np.float64)
    act = np.asarray(frames["activation"], dtype=np.float64)
    if body.ndim != 3 or body.shape[2] != 12:
        raise ValueError(f"frames['body'] must have shape (B, F, 12), got {body.shape}")
    b, f = body.shape[:2]
    if arms.shape[:3] != (b, f, 8) or arms.shape[3] != 3:
        raise ValueError(f"frames['arms'] must have shape (B, F, 8, 3, n+1), got {arms.shape}")
    if act.shape[:3] != (b, f, 8):
        raise ValueError(f"frames['activation'] must have shape (B, F, 8, 9), got {act.shape}")
    pos = body[..., :2]
    q = body[..., 3:].reshape(b, f, 3, 3)
    yaw = arctan2(q[..., 0, 1], q[..., 0, 0])
    dyaw = yaw - yaw[:, :1]
    disp = (pos - pos[:, :1]) / arm_length_m
    c, s = np.cos(yaw), np.sin(yaw)
    rel = arms[:, :, :, :2, -1] - pos[:, :, None, :]  # (B, F, 8, 2) world frame
    tip_x = (c[..., None] * rel[..., 0] + s[..., None] * rel[..., 1]) / arm_length_m
    tip_y = (-s[..., None] * rel[..., 0] + c[..., None] * rel[..., 1]) / arm_length_m
    tips = np.stack([tip_x, tip_y], axis=-1).reshape(b, f, 16)
    return np.concatenate(
        [disp, np.cos(dyaw)[..., None], np.sin(dyaw)[..., None], tips, act.mean(axis=-1)],
        axis=-1,
    )


def rff_map(in_dim: int, embed_dim: int = DEFAULT_EMBED_DIM,
            bandwidth: float = DEFAULT_BANDWIDTH,
            seed: int = DEFAULT_EMBED_SEED) -> tuple[np.ndarray, np.ndarray]:
    """The fixed random Fourier feature map: W (in_dim, D) ~ N(0, 1/sigma^2), b (D,)."""
    if in_dim < 1 or embed_dim < 1:
        raise ValueError(f"in_dim and embed_dim must be >= 1, got {in_dim}, {embed_dim}")
    if not (np.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"bandwidth must be positive, got {bandwidth}")
    rng = np.random.default_rng(seed)
    w = rng.normal(0.0, 1.0 / bandwidth, size=(in_dim, embed_dim))
    b = rng.uniform(0.0, 2.0 * np.pi, size=embed_dim)
    return w, b


def rff_embedding(samples: np.ndarray, embed_dim: int = DEFAULT_EMBED_DIM,
                  bandwidth: float = DEFAULT_BANDWIDTH,
                  seed: int = DEFAULT_EMBED_SEED) -> np.ndarray:
    """Mean RFF features of each trajectory's samples: (B, T, k) -> (B, D).

    The distance between two rows approximates the MMD between the two
    trajectories' sample distributions (Gaussian kernel, bandwidth sigma).
    Non-finite samples (a diverged run) give a NaN row.
    """
    z = np.asarray(samples, dtype=np.float64)
    if z.ndim != 3:
        raise ValueError(f"samples must have shape (B, T, k), got {z.shape}")
    w, b = rff_map(z.shape[2], embed_dim, bandwidth, seed)
    phi = np.sqrt(2.0 / embed_dim) * np.cos(z @ w + b)
    return phi.mean(axis=1)
