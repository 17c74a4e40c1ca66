"""The ask/tell optimizer contract that every method in ``duo`` implements.

The coordinator drives DUO, its ablations and the baselines through this one
interface, so it can persist, dispatch and resume them all the same way.
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np


class Optimizer(abc.ABC):
    """Maximise a batched black-box objective on ``[-1, 1]^d`` by ask/tell.

    Contract:
      * ``ask(n)`` returns an (n, d) float64 array in [-1, 1]. Calling ``ask``
        again before ``tell`` is allowed and returns new candidates.
      * ``tell(u, y)`` appends evaluated pairs: u (B, d), y (B,) float64 where
        NaN marks a failed evaluation. What a method does with failures is its
        documented rule (it must not crash on them).
      * ``state_dict()`` returns everything needed to continue *exactly*: data,
        model weights, RNG streams, counters. It must be picklable with
        ``torch.save`` (tensors, numpy arrays, python scalars, dicts, lists).
        ``load_state_dict`` on a freshly constructed optimizer with the same
        config restores it so that the next ``ask`` gives the same candidates as
        the uninterrupted optimizer would.
    """

    dim: int
    #: True for a method whose ``tell`` takes ``embeddings=`` (B, D): each
    #: evaluation's behaviour embedding (AutoQD); the coordinator passes the
    #: ``emb_*`` extras of the stored evaluations.
    wants_embeddings: bool = False

    @abc.abstractmethod
    def ask(self, n: int) -> np.ndarray:
        """Propose n candidates, (n, d) float64 in [-1, 1]."""

    @abc.abstractmethod
    def tell(self, controls: np.ndarray, values: np.ndarray) -> None:
        """Report evaluated candidates; NaN values are failed evaluations."""

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """A picklable snapshot from which ``load_state_dict`` resumes exactly."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a snapshot produced by ``state_dict``."""

    @staticmethod
    def check_told(
        controls: np.ndarray, values: np.ndarray, dim: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Validate a ``tell`` and return (u (B, d) float64, y (B,) float64)."""
        u = np.asarray(controls, dtype=np.float64)
        y = np.asarray(values, dtype=np.float64).reshape(-1)
        if u.ndim != 2 or u.shape[1] != dim:
            raise ValueError(f"tell: controls must have shape (B, {dim}), got {u.shape}")
        if len(y) != len(u):
            raise ValueError(f"tell: {len(u)} controls but {len(y)} values")
        return u, y

    @classmethod
    def check_box_told(
        cls, controls: np.ndarray, values: np.ndarray, dim: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`check_told` for methods that keep their data: controls must be
        finite and in [-1, 1] (clipped to it exactly), non-finite values become
        NaN (failed)."""
        u, y = cls.check_told(controls, values, dim)
        if not np.all(np.isfinite(u)):
            raise ValueError("tell: controls contain NaN or inf")
        if u.size and (u.min() < -1.0 - 1e-9 or u.max() > 1.0 + 1e-9):
            raise ValueError("tell: controls must lie in [-1, 1]")
        return np.clip(u, -1.0, 1.0), np.where(np.isfinite(y), y, np.nan)

    @staticmethod
    def best_told(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
        """The best told pair (a copy of u (d,), y) of data u (N, d), y (N,) with
        NaN failures; raises ``ValueError`` when nothing succeeded yet."""
        if not np.any(np.isfinite(y)):
            raise ValueError("best: no successful evaluation yet")
        i = int(np.nanargmax(y))
        return u[i].copy(), float(y[i])

    @staticmethod
    def restored_data(state: dict[str, Any], dim: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of a state's data (``u`` (N, d), ``y`` (N,)), shape checked."""
        u = np.asarray(state["u"], dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != dim:
            raise ValueError(f"load_state_dict: data has shape {u.shape}, expected (N, {dim})")
        return u.copy(), np.asarray(state["y"], dtype=np.float64).copy()


def check_centre_sigma(name: str, sigma: object) -> None:
    """Raise ValueError unless ``sigma`` is None (a uniform design) or a number in (0, 1]."""
    if sigma is not None and not (
            isinstance(sigma, (int, float)) and not isinstance(sigma, bool)
            and 0.0 < sigma <= 1.0):
        raise ValueError(f"{name} must be None (uniform) or a number in (0, 1], got {sigma!r}")


def draw_in_box(rng: np.random.Generator, n: int, dim: int,
                sigma: float | None = None) -> np.ndarray:
    """n i.i.d. controls (n, dim) in the box [-1, 1]^dim from ``rng``: uniform,
    or with ``sigma`` = σ, N(0, σ² I) clipped to the box (the first generation
    of a CMA-ES started at the centre with σ0 = σ, its bound handling aside)."""
    if sigma is None:
        return rng.uniform(-1.0, 1.0, size=(n, dim))
    return np.clip(rng.normal(0.0, float(sigma), size=(n, dim)), -1.0, 1.0)
