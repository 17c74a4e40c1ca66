"""Standard test functions on [-1, 1]^d, negated so that higher is better.

Each function is evaluated on its usual domain [lo, hi]^d (Surjanovic &
Bingham, "Virtual Library of Simulation Experiments"), reached by the affine
map x = lo + (u + 1)(hi - lo)/2, and the value is -f(x), so the optimum is 0:
  * Ackley,     [-32.768, 32.768], a = 20, b = 0.2, c = 2π; optimum x = 0 (u = 0)
  * Rastrigin,  [-5.12, 5.12];  optimum x = 0 (u = 0)
  * Rosenbrock, [-5, 10];       optimum x = 1 (u = -0.2)
  * Levy,       [-10, 10];      optimum x = 1 (u = 0.1)
"""

from __future__ import annotations

import numpy as np

from duo.problem import BatchObjective, EvalStatus, EvaluationBatch


def ackley(x: np.ndarray) -> np.ndarray:
    """(B, d) -> (B,) Ackley function (minimum 0 at x = 0)."""
    d = x.shape[1]
    s1 = np.sqrt((x**2).sum(axis=1) / d)
    s2 = np.cos(2.0 * np.pi * x).sum(axis=1) / d
    return -20.0 * np.exp(-0.2 * s1) - np.exp(s2) + 20.0 + np.e


def rastrigin(x: np.ndarray) -> np.ndarray:
    """(B, d) -> (B,) Rastrigin function (minimum 0 at x = 0)."""
    return 10.0 * x.shape[1] + (x**2 - 10.0 * np.cos(2.0 * np.pi * x)).sum(axis=1)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    """(B, d) -> (B,) Rosenbrock function (minimum 0 at x = 1); d >= 2."""
    return (100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2).sum(axis=1)


def levy(x: np.ndarray) -> np.ndarray:
    """(B, d) -> (B,) Levy function (minimum 0 at x = 1)."""
    w = 1.0 + (x - 1.0) / 4.0
    head = np.sin(np.pi * w[:, 0]) ** 2
    mid = ((w[:, :-1] - 1.0) ** 2 * (1.0 + 10.0 * np.sin(np.pi * w[:, :-1] + 1.0) ** 2)).sum(axis=1)
    tail = (w[:, -1] - 1.0) ** 2 * (1.0 + np.sin(2.0 * np.pi * w[:, -1]) ** 2)
    return head + mid + tail


#: name -> (function, domain low, domain high, minimum dimension)
BENCHMARKS = {
    "ackley": (ackley, -32.768, 32.768, 1),
    "rastrigin": (rastrigin, -5.12, 5.12, 1),
    "rosenbrock": (rosenbrock, -5.0, 10.0, 2),
    "levy": (levy, -10.0, 10.0, 1),
}


class Benchmark(BatchObjective):
    """A negated test function on [-1, 1]^d (see the module docstring)."""

    def __init__(self, name: str, dim: int) -> None:
        if name not in BENCHMARKS:
            raise ValueError(f"unknown benchmark {name!r}; choose one of {sorted(BENCHMARKS)}")
        _, lo, hi, min_dim = BENCHMARKS[name]
        if not isinstance(dim, (int, np.integer)) or dim < min_dim:
            raise ValueError(f"{name}: dim must be an integer >= {min_dim}, got {dim!r}")
        self.dim = int(dim)
        self.name = name
        self.low, self.high = lo, hi

    def to_domain(self, controls: np.ndarray) -> np.ndarray:
        """(B, d) controls in [-1, 1] -> (B, d) points of the function's domain."""
        return self.low + (np.asarray(controls) + 1.0) * (self.high - self.low) / 2.0

    def evaluate(self, controls: np.ndarray) -> EvaluationBatch:
        u = self.check_controls(controls)
        values = -BENCHMARKS[self.name][0](self.to_domain(u))
        n = len(u)
        return EvaluationBatch(
            values=values.astype(np.float64),
            status=np.full(n, EvalStatus.OK, dtype=np.int8),
            reasons=("",) * n,
        )


def make_benchmark(name: str, dim: int) -> BatchObjective:
    """The negated benchmark ``name`` ("ackley", "rastrigin", "rosenbrock", "levy") at ``dim``."""
    return Benchmark(name.lower(), dim)
