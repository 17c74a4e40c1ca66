"""Random search on [-1, 1]^d: the reference every method must beat.

Uniform by default; with ``sigma`` = σ every candidate is drawn from
N(0, σ² I) clipped to the box, the law of a centre-started CMA-ES's first
generation (x0 = 0, σ0 = σ) held fixed: the control for an optimizer that
is given the prior that good controls lie near the centre (DUO's
``initial_sigma``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from duo.base import Optimizer, check_centre_sigma, draw_in_box


class RandomSearch(Optimizer):
    """Proposes i.i.d. candidates, uniform or (``sigma``) clipped-Gaussian
    about the centre; keeps the evaluated data.

    Failed evaluations (NaN) are kept in the data and ignored by ``best``.
    """

    def __init__(self, dim: int, seed: int = 0, sigma: float | None = None) -> None:
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        check_centre_sigma("sigma", sigma)
        self.dim = dim
        self.sigma = None if sigma is None else float(sigma)
        self._rng = np.random.default_rng(seed)
        self._u = np.zeros((0, dim))
        self._y = np.zeros(0)

    def ask(self, n: int) -> np.ndarray:
        if n < 1:
            raise ValueError(f"ask: n must be >= 1, got {n}")
        return draw_in_box(self._rng, n, self.dim, self.sigma)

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
