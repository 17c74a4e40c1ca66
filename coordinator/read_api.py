"""The read API of runs: what the HTTP API, ``duo runs`` and reports use.

Every function opens the store read-only (it never writes, so it is safe
while a coordinator is running: SQLite WAL lets readers and the single
writer proceed together) and returns frozen records, never ORM objects.

``root`` is a run folder (``RunConfig.run_dir``, default ``runs``) or the
path of its ``duo.sqlite``. Errors are :class:`~coordinator.store.StorageError`
(:class:`~coordinator.store.NotFoundError` for an unknown run, which is also a
``KeyError``; map it to 404).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.checkpoint import CheckpointError, load_checkpoint
from coordinator.config import ObjectiveSpec, RunConfig
from coordinator.store import (
    COMPLETE,
    FAILED,
    PENDING,
    CheckpointRecord,
    EvaluationArrays,
    EvaluationRecord,
    IterationRecord,
    RunRecord,
    Store,
)
from coordinator.store.records import ITERATION_COMPLETE
from duo.base import Optimizer

__all__ = [
    "LoadedRun",
    "RunProgressInfo",
    "best_evaluations",
    "evaluation_arrays",
    "evaluations",
    "evaluations_version",
    "get_run",
    "iteration_stats",
    "list_runs",
    "load_optimizer",
    "run_progress",
]


@dataclass(frozen=True)
class RunProgressInfo:
    """Where a run stands.

    Attributes:
        run: the run record (status RUNNING / COMPLETE / FAILED; ``error`` if failed).
        evals_done: COMPLETE + FAILED evaluations; ``evals_failed`` of them FAILED.
        evals_pending: candidates stored but not yet evaluated.
        evals_planned: evaluations of the whole run.
        iterations_done: completed iterations, counting the initial dataset as iteration 0.
        iterations_planned: L (plus the initial dataset, iteration 0).
        current_iteration, current_phase: the latest iteration and its phase
            (TRAINING / DISPATCHING / COMPLETE), None before the first.
        best_y: best successful value so far (None if none yet).
        versions: the code versions of the latest iteration
            (``coordinator.versions.FIELDS``: package version, simulator source
            digest, ``git describe --dirty``, dependency digest; None values for
            iterations stored before the store recorded them).
        version_changes: ``(first iteration, versions)`` for the first
            iteration and each one whose versions differ from the previous
            recorded one: more than one entry means the run's data were made
            by more than one code version.
        liveness: RUNNING / STALE / the stored status (``coordinator.loop.liveness``).
    """

    run: RunRecord
    evals_done: int
    evals_failed: int
    evals_pending: int
    evals_planned: int
    iterations_done: int
    iterations_planned: int
    current_iteration: int | None
    current_phase: str | None
    best_y: float | None
    versions: dict[str, str | None] | None = None
    version_changes: tuple[tuple[int, dict[str, str | None]], ...] = ()
    liveness: str | None = None

    @property
    def fraction_done(self) -> float:
        return self.evals_done / self.evals_planned if self.evals_planned else 0.0


@dataclass(frozen=True)
class LoadedRun:
    """A run's optimizer restored from its latest checkpoint.

    Attributes:
        optimizer: the restored optimizer (a ``duo.DUO`` for DUO runs), in the
            state right after ``checkpoint`` (its data D, trained models, RNG).
        objective: the run's objective spec (build it with
            ``workers.objectives.build_objective`` or evaluate through
            ``workers.make_evaluator``).
        config: the run's full configuration.
        checkpoint: the checkpoint it came from.
    """

    optimizer: Optimizer
    objective: ObjectiveSpec
    config: RunConfig
    checkpoint: CheckpointRecord


def _store(root: Path | str) -> Store:
    return Store(root, readonly=True)


def list_runs(root: Path | str) -> list[RunRecord]:
    """All runs in the store, oldest first."""
    with _store(root) as s:
        return s.list_runs()


def get_run(root: Path | str, run_id: str) -> RunRecord:
    with _store(root) as s:
        return s.get_run(run_id)


def run_progress(root: Path | str, run_id: str) -> RunProgressInfo:
    with _store(root) as s:
        run = s.get_run(run_id)
        counts = s.status_counts(run_id)
        its = s.iterations(run_id)
    done = [it for it in its if it.phase == ITERATION_COMPLETE]
    bests = [it.best_so_far for it in done if it.best_so_far is not None]
    return RunProgressInfo(
        run=run,
        evals_done=counts[COMPLETE] + counts[FAILED],
        evals_failed=counts[FAILED],
        evals_pending=counts[PENDING],
        evals_planned=run.evals_planned,
        iterations_done=len(done),
        iterations_planned=run.iterations_planned,
        current_iteration=its[-1].index if its else None,
        current_phase=its[-1].phase if its else None,
        best_y=max(bests) if bests else None,
        versions=its[-1].versions if its else None,
        version_changes=_version_changes(its),
        liveness=_liveness(run),
    )


def _version_changes(its: list[IterationRecord]) -> tuple[tuple[int, dict], ...]:
    out: list[tuple[int, dict]] = []
    for it in its:
        v = it.versions
        if all(x is None for x in v.values()):
            continue
        if not out or out[-1][1] != v:
            out.append((it.index, v))
    return tuple(out)


def _liveness(run: RunRecord) -> str:
    from coordinator.loop import liveness

    return liveness(run)


def iteration_stats(root: Path | str, run_id: str) -> list[IterationRecord]:
    """Per-iteration timings [s] and y statistics (min, max, mean, best so far)."""
    with _store(root) as s:
        return s.iterations(run_id)


def evaluations(
    root: Path | str, run_id: str, iteration: int | None = None, status: str | None = None
) -> list[EvaluationRecord]:
    """Evaluations ordered by (iteration, candidate), optionally filtered."""
    with _store(root) as s:
        return s.evaluations(run_id, iteration=iteration, status=status)


def evaluation_arrays(root: Path | str, run_id: str) -> EvaluationArrays:
    """All evaluations as arrays: controls (N, d), y (N,), iteration, candidate, status."""
    with _store(root) as s:
        return s.arrays(run_id)


def evaluations_version(root: Path | str, run_id: str) -> tuple[int, int, int, int]:
    """A key that changes whenever the run's evaluations change (a candidate
    added, a result written): ``Store.evaluations_version``. Cheap next to
    :func:`evaluation_arrays`, so a reader can cache what it derives from them."""
    with _store(root) as s:
        return s.evaluations_version(run_id)


def best_evaluations(root: Path | str, run_id: str, k: int = 10) -> list[EvaluationRecord]:
    """The k best successful evaluations, best first."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    with _store(root) as s:
        arrays = s.arrays(run_id)
        ok = np.flatnonzero(arrays.status == COMPLETE)
        top = ok[np.argsort(-arrays.y[ok], kind="stable")[:k]]
        wanted = {(int(arrays.iteration[i]), int(arrays.candidate[i])) for i in top}
        rows = [
            r
            for r in s.evaluations(run_id, status=COMPLETE)
            if (r.iteration, r.candidate) in wanted
        ]
    return sorted(rows, key=lambda r: -r.y)


def load_optimizer(root: Path | str, run_id: str, device: str | None = None) -> LoadedRun:
    """The run's optimizer restored from its latest checkpoint, and its objective spec.

    Args:
        device: for DUO, load on another torch device than the run used
            (e.g. ``"cpu"`` for a run trained on CUDA); None keeps the run's.

    Raises:
        CheckpointError: the run has no checkpoint yet, or it is missing/corrupt.
    """
    with _store(root) as s:
        run = s.get_run(run_id)
        record = s.latest_checkpoint(run_id)
        store_root = s.root
    if record is None:
        raise CheckpointError(
            f"run {run_id} has no checkpoint yet (it has not finished iteration 0)"
        )
    state: dict[str, Any] = load_checkpoint(store_root, record)
    config = run.config
    if config.optimizer.method == "duo":
        from duo import DUO

        optimizer: Optimizer = DUO.from_state_dict(state, device=device)
    else:
        from coordinator.optimizers import restore_optimizer

        optimizer = restore_optimizer(config, run.dim, state)
    return LoadedRun(
        optimizer=optimizer, objective=config.objective, config=config, checkpoint=record
    )
