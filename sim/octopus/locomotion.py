"""What a crawling control does beyond its one-cycle score: gait families,
crawling in any direction, and following waypoints (paper, Fig. 4a–e).

* :func:`activation_patterns` — each control's activation ν(φ) of every
  muscle and sucker over one cycle, the representation in which the paper
  compares coordination modes (Fig. 4c–e).
* :func:`gait_clusters` — the controls within a fraction of the best value,
  clustered by their activation patterns (average linkage); how many
  distinct gaits lie near the optimum.
* :func:`direction_sweep` — ``u_phi = A_delta P^gamma u`` (:mod:`sim.symmetry`)
  for evenly spaced directions, one cycle each: J_rad, J_ang and J_rot per
  direction (Fig. 4a).
* waypoints (Fig. 4b) are :func:`sim.waypoints.track_waypoints`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim._libm import arctan2, exp
from sim.control import DIM, N_ARMS, N_ELEMENTS, pulse_parameters, window
from sim.octopus.modifiers import PlantModifiers
from sim.octopus.simulate import evaluate_batch
from sim.symmetry import direction_control

#: phase samples per cycle of an activation pattern
N_PHASE = 32
#: clustering threshold as a fraction of the median pattern distance of two
#: independent uniform random controls (ours): two gaits are one family when
#: their patterns are on average closer than half of what unrelated
#: controls are
CLUSTER_FRACTION = 0.5


def activation_patterns(controls: np.ndarray, n_phase: int = N_PHASE) -> np.ndarray:
    """Activation of every element over one cycle, flattened.

    Args:
        controls: (B, 216) or (216,) controls in [-1, 1].
        n_phase: phase samples φ in (0, 1), cell centres.

    Returns:
        (B, 8 · 9 · n_phase) activations in [0, 1] (arm-major, element, phase).
    """
    u = np.atleast_2d(np.asarray(controls, dtype=np.float64))
    if u.ndim != 2 or u.shape[1] != DIM:
        raise ValueError(f"controls must have shape (B, {DIM}), got {u.shape}")
    if n_phase < 2:
        raise ValueError(f"n_phase must be >= 2, got {n_phase}")
    amp, width, peak = pulse_parameters(u, 1.0)
    phi = (np.arange(n_phase) + 0.5) / n_phase
    d = phi[None, None, None, :] - peak[..., None]
    nu = amp[..., None] * exp(-0.5 * (d / width[..., None]) ** 2) * window(phi)
    return nu.reshape(u.shape[0], N_ARMS * N_ELEMENTS * n_phase)


def pattern_distance(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """RMS difference between activation patterns: (N, M) for rows of a and b
    (b = a when omitted); 0 = the same activations at every phase, in units of
    activation."""
    a = np.asarray(a, dtype=np.float64)
    b = a if b is None else np.asarray(b, dtype=np.float64)
    sq = (a**2).sum(1)[:, None] + (b**2).sum(1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(sq, 0.0) / a.shape[1])


def random_pattern_distance(n: int = 256, seed: int = 0) -> float:
    """Median pattern distance between independent uniform controls (fixed seed)."""
    u = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, DIM))
    d = pattern_distance(activation_patterns(u))
    return float(np.median(d[np.triu_indices(n, 1)]))


@dataclass
class GaitClusters:
    """Controls near the best value and their gait families.

    ``index``: rows of the input within ``within`` of the best (best first);
    ``label``: their cluster (0 = the best control's family, then by best
    member); ``best_of_cluster``: for each cluster its best row of the input;
    ``threshold``: the cut distance [activation RMS]; ``centre_distance``:
    (C, C) pattern distance between the clusters' best members.
    """

    index: np.ndarray
    values: np.ndarray
    label: np.ndarray
    best_of_cluster: np.ndarray
    threshold: float
    centre_distance: np.ndarray

    @property
    def n_clusters(self) -> int:
        return len(self.best_of_cluster)


def near_best(values: np.ndarray, within: float = 0.1) -> np.ndarray:
    """Rows whose value is at least ``best - within·|best|`` (NaN excluded), best first."""
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    if not ok.any():
        return np.zeros(0, dtype=np.int64)
    best = float(v[ok].max())
    keep = np.flatnonzero(ok & (v >= best - within * abs(best)))
    return keep[np.argsort(-v[keep], kind="stable")]


def gait_clusters(
    controls: np.ndarray,
    values: np.ndarray,
    within: float = 0.1,
    threshold: float | None = None,
    max_controls: int = 500,
) -> GaitClusters:
    """Cluster the controls whose value lies within ``within`` (a fraction of
    |best|) of the best by their activation patterns.

    Average-linkage agglomerative clustering on :func:`pattern_distance`, cut
    at ``threshold`` (default ``CLUSTER_FRACTION`` times the median distance
    of random controls). At most ``max_controls`` of the best are clustered.
    """
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    u = np.atleast_2d(np.asarray(controls, dtype=np.float64))
    v = np.asarray(values, dtype=np.float64)
    if len(u) != len(v):
        raise ValueError(f"{len(u)} controls but {len(v)} values")
    if not within >= 0:
        raise ValueError(f"within must be >= 0, got {within}")
    idx = near_best(v, within)[:max_controls]
    cut = CLUSTER_FRACTION * random_pattern_distance() if threshold is None else float(threshold)
    if len(idx) == 0:
        e = np.zeros(0, dtype=np.int64)
        return GaitClusters(e, np.zeros(0), e, e, cut, np.zeros((0, 0)))
    pats = activation_patterns(u[idx])
    if len(idx) == 1:
        raw = np.ones(1, dtype=np.int64)
    else:
        d = pattern_distance(pats)
        np.fill_diagonal(d, 0.0)
        z = linkage(squareform(0.5 * (d + d.T), checks=False), method="average")
        raw = fcluster(z, t=cut, criterion="distance")
    # relabel: clusters ordered by their best member (idx is sorted best first)
    order: dict[int, int] = {}
    for r in raw:
        order.setdefault(int(r), len(order))
    label = np.array([order[int(r)] for r in raw], dtype=np.int64)
    first = np.array([np.flatnonzero(label == c)[0] for c in range(len(order))])
    centres = pattern_distance(pats[first])
    return GaitClusters(idx, v[idx], label, idx[first], cut, centres)


def _wrap(a):
    return arctan2(np.sin(a), np.cos(a))


@dataclass
class DirectionSweep:
    """Per control (rows) and direction (columns): ``phi_rad`` (D,), J_rad
    ``progress_m`` [m], ``j_ang_rad``, ``j_rot_rad`` (C, D), and ``ok``."""

    phi_rad: np.ndarray
    progress_m: np.ndarray
    j_ang_rad: np.ndarray
    j_rot_rad: np.ndarray
    ok: np.ndarray


def direction_sweep(
    controls: np.ndarray,
    n_directions: int = 16,
    preset: str = "medium",
    modifiers: PlantModifiers | None = None,
) -> DirectionSweep:
    """One cycle (and rest) of ``u_phi`` for ``n_directions`` evenly spaced
    directions phi = 2πk/D of each control (C, 216), all in one batch."""
    u = np.atleast_2d(np.asarray(controls, dtype=np.float64))
    if n_directions < 1:
        raise ValueError(f"n_directions must be >= 1, got {n_directions}")
    phi = 2.0 * np.pi * np.arange(n_directions) / n_directions
    batch = np.stack([direction_control(c, p) for c in u for p in phi])
    res = evaluate_batch(batch, preset, modifiers)
    shape = (len(u), n_directions)
    dx, dy = res.dx_m.reshape(shape), res.dy_m.reshape(shape)
    prog = np.cos(phi) * dx + np.sin(phi) * dy
    ang = np.abs(_wrap(arctan2(dy, dx) - phi))
    rot = np.abs(res.dphi_rad.reshape(shape))
    return DirectionSweep(phi, prog, ang, rot, res.ok.reshape(shape))
