"""The run store: one SQLite file ``<run_dir>/duo.sqlite`` for all runs under a folder.

Only the coordinator writes (the ``Store`` opened with ``readonly=False``);
the API, ``duo runs`` and reports open it read-only. Writes that could be
repeated after a crash or a Ray retry are idempotent: candidates are keyed by
(run, iteration, candidate) and a result is written only over a PENDING row.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import fields
from datetime import UTC, datetime
from pathlib import Path
from typing import TypeVar

import numpy as np
from sqlalchemy import Integer, func, select, update

from contract.objective import EvalStatus, EvaluationBatch
from coordinator.store.db import SessionFactory, StorageError, check_schema, make_engine, upgrade
from coordinator.store.records import (
    COMPLETE,
    DISPATCHING,
    FAILED,
    ITERATION_COMPLETE,
    PENDING,
    PROPOSED,
    RUNNING,
    TOLD,
    TRAINING,
    CheckpointRecord,
    EvaluationArrays,
    EvaluationRecord,
    IterationRecord,
    RunRecord,
    control_from_bytes,
    control_to_bytes,
)
from coordinator.store.tables import CheckpointRow, EvaluationRow, IterationRow, RunRow

_R = TypeVar("_R")

DB_NAME = "duo.sqlite"
# Extras that have their own columns; every other info key goes to info_json.
_COLUMN_EXTRAS = ("dx_m", "dy_m", "dphi_rad")


class NotFoundError(StorageError, KeyError):
    """A run (or another record) that the store does not hold."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


def store_path(root: Path | str) -> Path:
    """The SQLite file of a run folder (``ROOT/duo.sqlite``), or ``root`` itself
    when it names a ``.sqlite`` file; its parent is the store's root."""
    root = Path(root)
    return root if root.suffix == ".sqlite" else root / DB_NAME


def now() -> datetime:
    """UTC wall clock, naive (SQLite has no time zones; the store is UTC throughout)."""
    return datetime.now(UTC).replace(tzinfo=None)


def _opt_float(value: float) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


class Store:
    """Access to ``<root>/duo.sqlite``.

    Args:
        root: the run folder (``RunConfig.run_dir``); a path ending in
            ``.sqlite`` is taken as the database file itself.
        create: create the database (at the current schema) if absent.
        readonly: refuse writes (``PRAGMA query_only``); for readers.

    Raises:
        StorageError: missing database (and not ``create``), not a store, or
            another schema revision; the message says what to do.
    """

    def __init__(self, root: Path | str, create: bool = False, readonly: bool = False) -> None:
        self.path = store_path(root)
        self.root = self.path.parent
        self.readonly = readonly
        create = create and not readonly
        if not self.path.exists():
            if not create:
                raise StorageError(
                    f"no run store at {self.path} (start a run with `duo run` first)"
                )
            self.root.mkdir(parents=True, exist_ok=True)
            initialised = False
        else:
            probe = make_engine(self.path, readonly=True)
            try:
                initialised = check_schema(probe, self.path)
            finally:
                probe.dispose()
        if not initialised and not create:
            raise StorageError(f"{self.path} is empty: no duo run store there")
        self.engine = make_engine(self.path, readonly=readonly)
        if not initialised:
            try:
                upgrade(self.engine)
            except BaseException:
                self.engine.dispose()
                raise
        self.session = SessionFactory(self.engine, self.path)

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _writable(self) -> None:
        if self.readonly:
            raise StorageError(f"store {self.path} is open read-only")

    # ------------------------------------------------------------------ runs

    def create_run(
        self,
        run_id: str,
        config_json: str,
        *,
        name: str | None,
        objective: str,
        method: str,
        dim: int,
        seed: int,
        iterations_planned: int,
        evals_planned: int,
        code_version: str,
    ) -> RunRecord:
        self._writable()
        stamp = now()
        with self.session() as s:
            if s.get(RunRow, run_id) is not None:
                raise StorageError(f"run {run_id} already exists in {self.path}")
            s.add(
                RunRow(
                    id=run_id,
                    name=name,
                    status=RUNNING,
                    config_json=config_json,
                    objective=objective,
                    method=method,
                    dim=dim,
                    seed=seed,
                    iterations_planned=iterations_planned,
                    evals_planned=evals_planned,
                    code_version=code_version,
                    error=None,
                    created_at=stamp,
                    updated_at=stamp,
                )
            )
        return self.get_run(run_id)

    def set_run_status(self, run_id: str, status: str, error: str | None = None) -> None:
        self._writable()
        with self.session() as s:
            row = self._run_row(s, run_id)
            row.status, row.error, row.updated_at = status, error, now()

    def extend_run(
        self, run_id: str, config_json: str, *, iterations_planned: int, evals_planned: int
    ) -> None:
        """Give the run a larger budget (``duo run --resume RUN --extend-to L``):
        its stored configuration and plan change, its data do not; the run is
        RUNNING again until the new last iteration is told. The caller
        (:func:`coordinator.loop.resume_run`) has refused a budget that is not
        larger before anything was written."""
        self._writable()
        with self.session() as s:
            row = self._run_row(s, run_id)
            row.config_json = config_json
            row.iterations_planned, row.evals_planned = iterations_planned, evals_planned
            row.status, row.error, row.updated_at = RUNNING, None, now()

    def heartbeat(self, run_id: str, interval_s: float | None = None) -> int:
        """Record that the run's coordinator is alive: ``updated_at`` = the
        writer's clock, ``heartbeat_seq`` + 1 (and the beat period); returns
        the new counter."""
        self._writable()
        with self.session() as s:
            row = self._run_row(s, run_id)
            row.updated_at = now()
            row.heartbeat_seq = (row.heartbeat_seq or 0) + 1
            if interval_s is not None:
                row.heartbeat_interval_s = float(interval_s)
            return row.heartbeat_seq

    def set_iteration_versions(
        self, run_id: str, index: int, versions: dict[str, str | None]
    ) -> None:
        """Record the code versions (``coordinator.versions``) on an iteration row."""
        self._writable()
        with self.session() as s:
            row = s.scalars(select(IterationRow).filter_by(run_id=run_id, index=index)).one()
            for key in ("package_version", "sim_digest", "git_describe", "deps_digest"):
                setattr(row, key, versions.get(key))

    def list_runs(self) -> list[RunRecord]:
        with self.session() as s:
            rows = s.scalars(select(RunRow).order_by(RunRow.created_at, RunRow.id)).all()
            return [_run_record(r) for r in rows]

    def get_run(self, run_id: str) -> RunRecord:
        with self.session() as s:
            return _run_record(self._run_row(s, run_id))

    def _run_row(self, s, run_id: str) -> RunRow:
        row = s.get(RunRow, run_id)
        if row is None:
            known = s.scalars(select(RunRow.id).order_by(RunRow.created_at.desc()).limit(5)).all()
            hint = f"; recent runs: {', '.join(known)}" if known else "; the store holds no runs"
            raise NotFoundError(f"no run {run_id!r} in {self.path}{hint}")
        return row

    # ------------------------------------------------------------ iterations

    def begin_iteration(self, run_id: str, index: int, n_candidates: int) -> None:
        """Mark iteration ``index`` as TRAINING (again, after a crash during training)."""
        self._writable()
        with self.session() as s:
            self._run_row(s, run_id).updated_at = now()
            row = s.scalars(
                select(IterationRow).filter_by(run_id=run_id, index=index)
            ).one_or_none()
            if row is None:
                s.add(
                    IterationRow(
                        run_id=run_id,
                        index=index,
                        phase=TRAINING,
                        n_candidates=n_candidates,
                        started_at=now(),
                    )
                )
            elif row.phase != TRAINING:
                raise StorageError(f"run {run_id} iteration {index} is already {row.phase}")

    def add_candidates(
        self,
        run_id: str,
        index: int,
        controls: np.ndarray,
        *,
        train_s: float,
        propose_s: float,
        checkpoint: CheckpointRecord | None,
    ) -> None:
        """Persist the iteration's candidates as PENDING, with the post-``ask`` checkpoint.

        One transaction: after a crash either both the candidates and the
        checkpoint that produced them are in the store, or neither is.
        """
        self._writable()
        stamp = now()
        with self.session() as s:
            it = s.scalars(select(IterationRow).filter_by(run_id=run_id, index=index)).one()
            if it.phase != TRAINING:
                raise StorageError(f"run {run_id} iteration {index}: candidates already stored")
            s.add_all(
                EvaluationRow(
                    run_id=run_id,
                    iteration=index,
                    candidate=i,
                    control=control_to_bytes(u),
                    status=PENDING,
                    created_at=stamp,
                )
                for i, u in enumerate(np.asarray(controls, dtype=np.float64))
            )
            if checkpoint is not None:
                s.add(_checkpoint_row(checkpoint))
            it.phase, it.n_candidates, it.train_s, it.propose_s = (
                DISPATCHING,
                len(controls),
                train_s,
                propose_s,
            )

    def record_results(
        self,
        run_id: str,
        index: int,
        candidates: Sequence[int],
        result: EvaluationBatch,
        *,
        worker: str,
        wall_s: float,
        attempts: int = 1,
    ) -> int:
        """Write one batch's results over PENDING rows; return how many rows changed.

        A row that already holds a result is left alone, so a duplicated
        delivery (a Ray retry, a resumed dispatch) cannot write twice.
        """
        self._writable()
        if len(candidates) != len(result):
            raise ValueError(f"{len(candidates)} candidates but {len(result)} results")
        stamp = now()
        per_control_s = wall_s / max(len(candidates), 1)
        written = 0
        with self.session() as s:
            for j, cand in enumerate(candidates):
                ok = int(result.status[j]) == EvalStatus.OK
                cols = {
                    k: _opt_float(result.info[k][j]) if k in result.info else None
                    for k in _COLUMN_EXTRAS
                }
                extras = {
                    k: _opt_float(v[j]) for k, v in result.info.items() if k not in _COLUMN_EXTRAS
                }
                res = s.execute(
                    update(EvaluationRow)
                    .where(
                        EvaluationRow.run_id == run_id,
                        EvaluationRow.iteration == index,
                        EvaluationRow.candidate == int(cand),
                        EvaluationRow.status == PENDING,
                    )
                    .values(
                        status=COMPLETE if ok else FAILED,
                        reason=None if ok else (result.reasons[j] or "failed"),
                        y=_opt_float(result.values[j]) if ok else None,
                        info_json=json.dumps(extras) if extras else None,
                        worker=worker,
                        attempts=attempts,
                        wall_s=per_control_s,
                        finished_at=stamp,
                        **cols,
                    )
                )
                written += res.rowcount
        return written

    def finish_iteration(
        self,
        run_id: str,
        index: int,
        *,
        simulate_s: float,
        persist_s: float,
        checkpoint_s: float,
        checkpoint: CheckpointRecord,
    ) -> IterationRecord:
        """Close an iteration: its statistics, its timings and the post-``tell`` checkpoint."""
        self._writable()
        with self.session() as s:
            it = s.scalars(select(IterationRow).filter_by(run_id=run_id, index=index)).one()
            ys = s.execute(
                select(EvaluationRow.y, EvaluationRow.status).filter_by(
                    run_id=run_id, iteration=index
                )
            ).all()
            if any(st == PENDING for _, st in ys):
                raise StorageError(f"run {run_id} iteration {index} still has PENDING evaluations")
            ok = np.array([y for y, st in ys if st == COMPLETE], dtype=np.float64)
            prev = s.scalar(
                select(func.max(EvaluationRow.y)).where(
                    EvaluationRow.run_id == run_id,
                    EvaluationRow.iteration < index,
                    EvaluationRow.status == COMPLETE,
                )
            )
            best = max(
                [v for v in (prev, ok.max() if ok.size else None) if v is not None], default=None
            )
            it.n_ok, it.n_failed = int(ok.size), len(ys) - int(ok.size)
            it.y_min = float(ok.min()) if ok.size else None
            it.y_max = float(ok.max()) if ok.size else None
            it.y_mean = float(ok.mean()) if ok.size else None
            it.best_so_far = None if best is None else float(best)
            it.simulate_s, it.persist_s, it.checkpoint_s = simulate_s, persist_s, checkpoint_s
            it.phase, it.finished_at = ITERATION_COMPLETE, now()
            s.add(_checkpoint_row(checkpoint))
            self._run_row(s, run_id).updated_at = now()
        return [r for r in self.iterations(run_id) if r.index == index][0]

    def iterations(self, run_id: str) -> list[IterationRecord]:
        with self.session() as s:
            self._run_row(s, run_id)
            rows = s.scalars(
                select(IterationRow).filter_by(run_id=run_id).order_by(IterationRow.index)
            )
            return [_iteration_record(r) for r in rows]

    # ----------------------------------------------------------- evaluations

    def evaluations(
        self, run_id: str, iteration: int | None = None, status: str | None = None
    ) -> list[EvaluationRecord]:
        with self.session() as s:
            self._run_row(s, run_id)
            q = select(EvaluationRow).filter_by(run_id=run_id)
            if iteration is not None:
                q = q.filter_by(iteration=iteration)
            if status is not None:
                q = q.filter_by(status=status)
            rows = s.scalars(q.order_by(EvaluationRow.iteration, EvaluationRow.candidate))
            return [_evaluation_record(r) for r in rows]

    def arrays(self, run_id: str) -> EvaluationArrays:
        """All of a run's evaluations as arrays (for reports and the optimizer's data)."""
        with self.session() as s:
            run = self._run_row(s, run_id)
            rows = s.execute(
                select(
                    EvaluationRow.iteration,
                    EvaluationRow.candidate,
                    EvaluationRow.control,
                    EvaluationRow.y,
                    EvaluationRow.status,
                )
                .filter_by(run_id=run_id)
                .order_by(EvaluationRow.iteration, EvaluationRow.candidate)
            ).all()
            dim = run.dim
        n = len(rows)
        controls = np.empty((n, dim))
        for i, r in enumerate(rows):
            controls[i] = np.frombuffer(r.control, dtype="<f8")
        return EvaluationArrays(
            iteration=np.array([r.iteration for r in rows], dtype=np.int64),
            candidate=np.array([r.candidate for r in rows], dtype=np.int64),
            controls=controls,
            y=np.array([np.nan if r.y is None else r.y for r in rows], dtype=np.float64),
            status=np.array([r.status for r in rows], dtype=object),
        )

    def evaluations_version(self, run_id: str) -> tuple[int, int, int, int]:
        """(rows, largest row id, COMPLETE rows, FAILED rows) of the run's
        evaluations: one indexed query that changes whenever a candidate is
        added or a result is written (results are only written over PENDING
        rows, so a stored value never changes under the same version). For
        readers that cache what they derive from :meth:`arrays`."""
        with self.session() as s:
            self._run_row(s, run_id)
            n, last, done, failed = s.execute(
                select(
                    func.count(),
                    func.max(EvaluationRow.id),
                    # typed: a sum of a comparison is read back as a Boolean otherwise
                    func.sum(EvaluationRow.status == COMPLETE, type_=Integer),
                    func.sum(EvaluationRow.status == FAILED, type_=Integer),
                ).filter_by(run_id=run_id)
            ).one()
            return int(n), int(last or 0), int(done or 0), int(failed or 0)

    def status_counts(self, run_id: str) -> dict[str, int]:
        with self.session() as s:
            self._run_row(s, run_id)
            rows = s.execute(
                select(EvaluationRow.status, func.count())
                .filter_by(run_id=run_id)
                .group_by(EvaluationRow.status)
            ).all()
            counts = {PENDING: 0, COMPLETE: 0, FAILED: 0}
            counts.update({st: int(c) for st, c in rows})
            return counts

    # ----------------------------------------------------------- checkpoints

    def checkpoints(self, run_id: str, include_deleted: bool = False) -> list[CheckpointRecord]:
        """A run's checkpoints, oldest first (by iteration, PROPOSED before TOLD)."""
        with self.session() as s:
            self._run_row(s, run_id)
            q = select(CheckpointRow).filter_by(run_id=run_id)
            if not include_deleted:
                q = q.filter_by(deleted=False)
            rows = [_checkpoint_record(r) for r in s.scalars(q)]
        return sorted(rows, key=lambda c: (c.iteration, c.phase == TOLD))

    def latest_checkpoint(self, run_id: str) -> CheckpointRecord | None:
        rows = self.checkpoints(run_id, include_deleted=True)
        return rows[-1] if rows else None

    def replace_checkpoint_digest(self, record: CheckpointRecord) -> None:
        """Record a rewritten checkpoint file's new SHA-256 and size (same key)."""
        self._writable()
        with self.session() as s:
            s.execute(
                update(CheckpointRow)
                .filter_by(run_id=record.run_id, iteration=record.iteration, phase=record.phase)
                .values(sha256=record.sha256, size_bytes=record.size_bytes)
            )

    def mark_checkpoints_deleted(self, run_id: str, keys: Sequence[tuple[int, str]]) -> None:
        self._writable()
        with self.session() as s:
            for iteration, phase in keys:
                s.execute(
                    update(CheckpointRow)
                    .filter_by(run_id=run_id, iteration=iteration, phase=phase)
                    .values(deleted=True)
                )


# ------------------------------------------------------------------ converters


def _from_row(record_type: type[_R], row: object, **converted: object) -> _R:
    """A frozen record from an ORM row: each field copied from the row's attribute of
    the same name, except those given already ``converted``."""
    values = {
        f.name: converted[f.name] if f.name in converted else getattr(row, f.name)
        for f in fields(record_type)
    }
    return record_type(**values)


def _run_record(r: RunRow) -> RunRecord:
    return _from_row(RunRecord, r)


def _iteration_record(r: IterationRow) -> IterationRecord:
    return _from_row(IterationRecord, r)


def _evaluation_record(r: EvaluationRow) -> EvaluationRecord:
    return _from_row(
        EvaluationRecord,
        r,
        control=control_from_bytes(r.control),
        info=EvaluationRecord.parse_info(r.info_json),
    )


def _checkpoint_record(r: CheckpointRow) -> CheckpointRecord:
    return _from_row(CheckpointRecord, r)


def _checkpoint_row(c: CheckpointRecord) -> CheckpointRow:
    if c.phase not in (PROPOSED, TOLD):
        raise ValueError(f"checkpoint phase must be {PROPOSED} or {TOLD}, got {c.phase!r}")
    return CheckpointRow(
        run_id=c.run_id,
        iteration=c.iteration,
        phase=c.phase,
        path=c.path,
        sha256=c.sha256,
        size_bytes=c.size_bytes,
        deleted=False,
        created_at=c.created_at,
    )
