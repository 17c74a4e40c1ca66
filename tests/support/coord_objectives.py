"""Objectives for the coordinator/worker tests, loaded through ``kind = "python"``.

They must be importable by Ray workers, so the Ray fixture puts tests/ on
PYTHONPATH before starting Ray (support.coord_support).
"""

from __future__ import annotations

import time

import numpy as np

from contract.objective import BatchObjective, EvalStatus, EvaluationBatch
from duo.bbo_functions import make_benchmark


class Faulty(BatchObjective):
    """Ackley on [-1, 1]^d, except controls with u[0] > threshold misbehave.

    mode "failed": they come back FAILED with a divergence reason (the contract);
    mode "raise": evaluate raises for a batch containing them (a buggy objective);
    mode "nan": they come back OK with a NaN value (a silently broken objective).
    """

    def __init__(
        self, dim: int = 4, threshold: float = 0.6, mode: str = "failed", delay_s: float = 0.0
    ) -> None:
        self.dim, self.threshold, self.mode, self.delay_s = dim, threshold, mode, delay_s
        self.name = f"faulty-{mode}"
        self.inner = make_benchmark("ackley", dim)

    def evaluate(self, controls: np.ndarray) -> EvaluationBatch:
        u = self.check_controls(controls)
        time.sleep(self.delay_s * len(u))
        bad = u[:, 0] > self.threshold
        if self.mode == "raise" and bad.any():
            raise FloatingPointError(f"overflow at u[0]={u[bad][0, 0]:.3f}")
        res = self.inner.evaluate(u)
        values = res.values.copy()
        status = res.status.copy()
        reasons = list(res.reasons)
        for i in np.flatnonzero(bad):
            values[i] = np.nan
            if self.mode == "failed":
                status[i] = EvalStatus.FAILED
                reasons[i] = f"diverged: |x| > bound at u[0]={u[i, 0]:.3f}"
        info = {"dx_m": values * 0.01, "sim_s": np.zeros(len(u))}
        return EvaluationBatch(values=values, status=status, reasons=tuple(reasons), info=info)


def faulty(
    dim: int = 4, threshold: float = 0.6, mode: str = "failed", delay_s: float = 0.0
) -> Faulty:
    return Faulty(dim, threshold, mode, delay_s)


class HangsOnce(BatchObjective):
    """Ackley, except that the first ``hangs`` non-zero batches evaluated
    anywhere hang (sleep ``hang_s``), counted with marker files
    ``<marker>.<i>``; every later call does not. An objective built once
    ``<marker>.0`` exists (a replacement worker's) takes ``start_s`` to
    build: a slow start-up."""

    def __init__(
        self,
        dim: int = 4,
        marker: str = "",
        hang_s: float = 600.0,
        start_s: float = 0.0,
        hangs: int = 1,
    ) -> None:
        import os

        self.dim, self.marker, self.hang_s, self.hangs = dim, marker, hang_s, hangs
        self.name = "hangs-once"
        self.inner = make_benchmark("ackley", dim)
        if start_s > 0 and os.path.exists(f"{marker}.0"):
            time.sleep(start_s)

    def evaluate(self, controls: np.ndarray) -> EvaluationBatch:
        u = self.check_controls(controls)
        if np.any(u != 0) and _claim_marker(self.marker, self.hangs) is not None:
            time.sleep(self.hang_s)
        return self.inner.evaluate(u)


def hangs_once(
    dim: int = 4, marker: str = "", hang_s: float = 600.0, start_s: float = 0.0, hangs: int = 1
) -> HangsOnce:
    return HangsOnce(dim, marker, hang_s, start_s, hangs)


def _claim_marker(marker: str, n: int) -> int | None:
    """The first of the marker files ``<marker>.0`` … ``<marker>.<n-1>`` this
    call creates (atomically, across processes), or None when all exist."""
    import os

    for i in range(n):
        try:
            fd = os.open(f"{marker}.{i}", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            continue
        os.close(fd)
        return i
    return None


class DiesFirst(BatchObjective):
    """Ackley, except that the first ``n`` non-zero batches evaluated anywhere
    kill their worker process (``os._exit``), counted with marker files
    ``<marker>.<i>`` (a lost worker: an infrastructure failure)."""

    def __init__(self, dim: int = 4, n: int = 2, marker: str = "") -> None:
        self.dim, self.n, self.marker = dim, n, marker
        self.name = "dies-first"
        self.inner = make_benchmark("ackley", dim)

    def evaluate(self, controls: np.ndarray) -> EvaluationBatch:
        import os

        u = self.check_controls(controls)
        if np.any(u != 0) and _claim_marker(self.marker, self.n) is not None:
            os._exit(1)
        return self.inner.evaluate(u)


def dies_first(dim: int = 4, n: int = 2, marker: str = "") -> DiesFirst:
    return DiesFirst(dim, n, marker)


class OomFirst(BatchObjective):
    """Ackley, except that the first ``n`` non-zero batches evaluated anywhere
    raise ``MemoryError`` (counted with marker files ``<marker>.<i>``): a
    worker out of memory, an infrastructure failure, not the controls'."""

    def __init__(self, dim: int = 4, n: int = 1, marker: str = "") -> None:
        self.dim, self.n, self.marker = dim, n, marker
        self.name = "oom-first"
        self.inner = make_benchmark("ackley", dim)

    def evaluate(self, controls: np.ndarray) -> EvaluationBatch:
        u = self.check_controls(controls)
        i = _claim_marker(self.marker, self.n) if np.any(u != 0) else None
        if i is not None:
            raise MemoryError(f"simulated: cannot allocate the rod state (batch {i})")
        return self.inner.evaluate(u)


def oom_first(dim: int = 4, n: int = 1, marker: str = "") -> OomFirst:
    return OomFirst(dim, n, marker)


class Slow(BatchObjective):
    """Ackley that sleeps ``delay_s`` per control (a batch in flight long
    enough to be stopped by a signal)."""

    def __init__(self, dim: int = 4, delay_s: float = 0.5) -> None:
        self.dim, self.delay_s = dim, delay_s
        self.name = "slow"
        self.inner = make_benchmark("ackley", dim)

    def evaluate(self, controls: np.ndarray) -> EvaluationBatch:
        u = self.check_controls(controls)
        if np.any(u != 0):
            time.sleep(self.delay_s * len(u))
        return self.inner.evaluate(u)


def slow(dim: int = 4, delay_s: float = 0.5) -> Slow:
    return Slow(dim, delay_s)
