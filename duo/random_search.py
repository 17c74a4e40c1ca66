"""Uniform random search on [-1, 1]^d: the reference every method must beat."""

from __future__ import annotations

from typing import Any

import numpy as np

from duo.base import Optimizer


class RandomSearch(Optimizer):
    """Proposes i.i.d. uniform candidates; keeps the evaluated data.

    Failed evaluations (NaN) are kept in the data and ignored by ``best``.
    """

    def __init__(self, dim: int, seed: int = 0) -> None:
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        self.dim = dim
        self._rng = np.random.default_rng(seed)
        self._u = np.zeros((0, dim))
        self._y = np.zeros(0)

    def ask(self, n: int) -> np.ndarray:
        if n < 1:
            raise ValueError(f"ask: n must be >= 1, got {n}")
        return self._rng.uniform(-1.0, 1.0, size=(n, self.dim))

    def tell(self, controls: np.ndarray, values: np.ndarray) -> None:
        u, y = self.check_told(controls, values, self.dim)
        self._u = np.concatenate([self._u, u])
        self._y = np.concatenate([self._y, y])

    def best(self) -> tuple[np.ndarray, float]:
        """(control (d,), value) of the best successful evaluation so far."""
        if not np.any(np.isfinite(self._y)):
            raise ValueError("best: no successful evaluation yet")
        i = int(np.nanargmax(self._y))
        return self._u[i].copy(), float(self._y[i])

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self._rng.bit_generator.state, "u": self._u.copy(), "y": self._y.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state["rng"]
        self._u = np.asarray(state["u"], dtype=np.float64)
        self._y = np.asarray(state["y"], dtype=np.float64)
