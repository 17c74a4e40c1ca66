"""The iteration loop: train → propose → persist PENDING → dispatch → collect → tell → checkpoint.

Crash safety rests on two commit points per iteration, each one SQLite
transaction that also records the checkpoint file written just before it:

* **proposed** — the candidates (PENDING rows) together with the optimizer's
  state *after* ``ask``. A crash before it repeats the iteration from the
  previous TOLD checkpoint; ``ask`` is deterministic given the state, so the
  same candidates come out.
* **told** — the iteration's statistics together with the state *after*
  ``tell``. A crash between the two resumes from PROPOSED: the candidates are
  read back from the store and only the PENDING ones are dispatched again.

Results are written one batch at a time in completion order, each over a
PENDING row only (idempotent). ``tell`` is called once per iteration with
all candidates in candidate order and y read back from the store, so an
interrupted and an uninterrupted run feed the optimizer identical data.
"""

from __future__ import annotations

import errno
import json
import logging
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from contract.objective import EvalStatus, EvaluationBatch
from contract.threads import set_torch_threads
from coordinator import versions
from coordinator.checkpoint import delete_checkpoint_file, load_checkpoint, save_checkpoint
from coordinator.config import (
    ConfigError,
    RunConfig,
    apply_override,
    default_run_dir,
    load_config,
    parse_override,
    validate,
)
from coordinator.lock import RunLock
from coordinator.optimizers import build_optimizer, objective_dim, restore_optimizer
from coordinator.progress import RunProgress
from coordinator.store import (
    COMPLETE,
    FAILED,
    PENDING,
    PROPOSED,
    TOLD,
    NotFoundError,
    RunRecord,
    StorageError,
    Store,
)
from coordinator.store.records import RUN_COMPLETE, RUN_FAILED, RUN_INTERRUPTED, RUNNING
from duo.base import Optimizer
from workers import Evaluator, make_evaluator

log = logging.getLogger(__name__)

__all__ = ["RunContext", "RunResult", "objective_label", "resume_run", "run_folder", "start_run"]


@dataclass(frozen=True)
class RunResult:
    """What a finished (or resumed-to-completion) run produced."""

    run_id: str
    store_path: Path
    run_folder: Path
    best_y: float | None
    evaluations: int
    failed: int


@dataclass
class RunContext:
    """What one run's loop works with, built once by :func:`start_run` or
    :func:`resume_run` and handed to every iteration.

    ``evaluator`` and ``progress`` may be None when built; :func:`_drive`
    then makes them (and closes the evaluator it made). ``donor`` is the run
    whose results are reused (``start_run(reuse_from=…)``), if any."""

    store: Store
    run_id: str
    config: RunConfig
    optimizer: Optimizer
    evaluator: Evaluator | None = None
    progress: RunProgress | None = None
    donor: str | None = None
    #: d of the objective (the store's ``runs.dim`` when None)
    dim: int | None = None

    @property
    def root(self) -> Path:
        """The store's root folder (run folders and checkpoints live under it)."""
        return self.store.root


def objective_label(config: RunConfig) -> str:
    spec = config.objective
    if spec.kind == "octopus":
        return f"octopus-{spec.preset}"
    if spec.kind == "benchmark":
        return f"{spec.name}-{spec.dim}d"
    return spec.factory


def run_folder(config_root: Path, run_id: str) -> Path:
    return Path(config_root) / run_id


def new_run_id(config: RunConfig) -> str:
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    label = "".join(c if c.isalnum() or c in "-_" else "-" for c in (config.name or "run"))[:40]
    return f"{label}-{stamp}-{secrets.token_hex(2)}"


def _code_version() -> str:
    """The package version with the git commit (``duo.served.code_version``)."""
    from duo.served import code_version

    return code_version()


def _physics_version(config: RunConfig) -> str | None:
    if config.objective.kind != "octopus":
        return None
    from sim import PHYSICS_VERSION

    return PHYSICS_VERSION


def record_versions(
    folder: Path, config: RunConfig, resuming: bool, what: str | None = None,
    changes: list[str] | None = None,
) -> None:
    """Append this start's code and simulator physics versions to
    ``RUN/versions.json`` (without it a resumed run could mix simulator
    versions unrecorded); a resume under another physics version is refused,
    since the run's values would mix two robots."""
    path = folder / "versions.json"
    history = json.loads(path.read_text()) if path.is_file() else []
    physics = _physics_version(config)
    if resuming and history and history[0].get("physics_version") != physics:
        raise StorageError(
            f"the run was started against simulator physics {history[0].get('physics_version')!r}"
            f" and this simulator is {physics!r}: resuming would mix two robots in one run's "
            "data; start a new run (or check out the code it was started with)"
        )
    entry = {
        "at": datetime.now(UTC).isoformat(timespec="seconds"),
        "what": what or ("resume" if resuming else "start"),
        "code_version": _code_version(),
        "physics_version": physics,
        **versions.current_versions(),
    }
    if changes:
        entry["changes"] = list(changes)
    history.append(entry)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(history, indent=1))
    tmp.replace(path)


def start_run(
    config: RunConfig,
    *,
    evaluator: Evaluator | None = None,
    progress: RunProgress | None = None,
    run_id: str | None = None,
    reuse_from: str | None = None,
    on_iteration: Callable[[str, int], None] | None = None,
) -> RunResult:
    """Create a run in ``config.run_dir`` and drive it to completion.

    Everything that can be refused (optimizer options, the store's schema) is
    checked before the run is created, so a bad configuration leaves nothing
    behind. ``evaluator`` overrides the one ``config.dispatch`` describes (and
    is then not closed here).

    ``reuse_from`` names a run of the same store and the same objective whose
    results are copied instead of simulated wherever this run proposes,
    at the same iteration and candidate index, a bitwise equal control: the
    simulator is deterministic, so the copy is the value a simulation would
    give (tested). A baseline run (``duo run --baseline``) shares its D_0 with
    the run it is compared with this way; rows so filled name ``reused:RUN`` as
    their worker. ``on_iteration(run_id, index)`` is called after each
    iteration is stored (``coordinator.baseline_run`` starts a baseline run there).
    """
    dim = objective_dim(config.objective)
    optimizer = build_optimizer(config, dim)
    store = Store(config.run_dir, create=True)
    try:
        if reuse_from is not None:
            _check_donor(store, reuse_from, config)
        run_id = run_id or new_run_id(config)
        folder = run_folder(store.root, run_id)
        with RunLock(folder):
            (folder / "config.json").write_text(config.to_json())
            record_versions(folder, config, resuming=False)
            run = store.create_run(
                run_id,
                config.to_json(),
                name=config.name,
                objective=objective_label(config),
                method=config.optimizer.method,
                dim=dim,
                seed=config.seed,
                iterations_planned=config.budget.iterations,
                evals_planned=config.budget.total_evals,
                code_version=_code_version(),
            )
            ctx = RunContext(store, run.id, config, optimizer, evaluator, progress,
                             donor=reuse_from, dim=dim)
            return _drive(ctx, None, on_iteration=on_iteration)
    finally:
        store.close()


def _check_donor(store: Store, donor: str, config: RunConfig) -> None:
    """Refuse a ``reuse_from`` run that is missing, has another objective or was
    made by another code version (whose simulator may give other numbers)."""
    try:
        record = store.get_run(donor)
    except NotFoundError as err:
        raise ConfigError(f"reuse_from: {err}") from err
    if record.config.objective.model_dump() != config.objective.model_dump():
        raise ConfigError(
            f"reuse_from: run {donor} has another objective ({record.objective}); "
            "its results are not this run's"
        )
    if record.code_version != _code_version():
        raise ConfigError(
            f"reuse_from: run {donor} was made by code {record.code_version}, this is "
            f"{_code_version()}; its results are not reused"
        )


def _reuse_results(
    store: Store, run_id: str, index: int, controls: np.ndarray, pending: np.ndarray, donor: str,
    progress: RunProgress,
) -> np.ndarray:
    """Copy the donor's finished results for the pending candidates whose control
    equals (bitwise) the donor's at the same iteration and index; return the
    candidates still to simulate."""
    stored = {r.candidate: r for r in store.evaluations(donor, iteration=index)}
    left = []
    for cand in pending:
        r = stored.get(int(cand))
        if (
            r is None
            or r.status not in (COMPLETE, FAILED)
            or r.control.tobytes() != np.ascontiguousarray(controls[cand], np.float64).tobytes()
        ):
            left.append(int(cand))
            continue
        ok = r.status == COMPLETE
        info = {k: np.array([v], np.float64) for k, v in r.info.items()}
        for k in ("dx_m", "dy_m", "dphi_rad"):
            if getattr(r, k) is not None:
                info[k] = np.array([getattr(r, k)], np.float64)
        batch = EvaluationBatch(
            values=np.array([r.y if ok else np.nan], np.float64),
            status=np.array([EvalStatus.OK if ok else EvalStatus.FAILED], np.int8),
            reasons=("" if ok else (r.reason or "failed"),),
            info=info,
        )
        store.record_results(
            run_id, index, [int(cand)], batch, worker=f"reused:{donor}",
            wall_s=r.wall_s or 0.0, attempts=r.attempts or 1,
        )
        progress.evaluated(1, r.y if ok else None)
    return np.array(left, dtype=np.int64)


class CodeChangeError(StorageError):
    """A resume under simulator sources other than those the run's last
    iteration was made with (refused unless accepted: the run's data would
    mix two simulators unannounced)."""


def uses_simulator(config: RunConfig) -> bool:
    """Whether the run's values come from code under ``sim/`` (all but the
    analytic benchmark functions: a ``python`` objective may wrap the simulator)."""
    return config.objective.kind != "benchmark"


def check_code_change(
    store: Store, run_id: str, config: RunConfig, accept: bool
) -> list[str]:
    """Compare this process's versions with the run's last recorded iteration;
    return the changes (``field: old → new``), refusing a simulator change.

    Raises:
        CodeChangeError: ``sim_digest`` changed, the objective uses the
            simulator, and ``accept`` is False. Nothing was written.
    """
    recorded = [it for it in store.iterations(run_id) if it.sim_digest is not None]
    if not recorded:
        return []
    last = recorded[-1]
    current = versions.current_versions()
    changes = versions.describe_change(last.versions, current)
    if last.sim_digest != current["sim_digest"] and uses_simulator(config) and not accept:
        raise CodeChangeError(
            f"run {run_id}: the simulator's sources changed since its iteration {last.index} "
            f"(sim digest {last.sim_digest[:12]}… then, {current['sim_digest'][:12]}… now); "
            "resuming would mix two simulators in one run's data. Nothing was changed. Check "
            "out the code the run was made with, or resume with --accept-code-change to go on "
            "(the change is recorded in RUN/versions.json and on every iteration row)"
        )
    return changes


def resume_run(
    root: Path | str,
    run_id: str,
    *,
    dispatch_overrides: tuple[str, ...] = (),
    evaluator: Evaluator | None = None,
    progress: RunProgress | None = None,
    extend_to: int | None = None,
    accept_code_change: bool = False,
) -> RunResult:
    """Continue an interrupted run from its latest checkpoint.

    ``dispatch_overrides`` (``"dispatch.address=auto"`` …) may change where
    simulations run; nothing else of the stored configuration can change.
    The checkpoint is loaded and verified before anything is written.

    ``extend_to`` = L' raises the run's budget to L' iterations (larger than
    its stored L; the run may be complete or interrupted) and drives it on.
    No optimizer is told its budget (each proposes from its data and its
    saved state alone), so the data equal those of a run started with
    ``budget.iterations = L'`` (tested for every method); ``RUN/versions.json``
    records the extension.

    The code's versions are compared with those of the run's last iteration
    (:func:`check_code_change`): a change is recorded, a change of the
    simulator's sources is refused unless ``accept_code_change``.
    """
    store = Store(root)
    try:
        run = store.get_run(run_id)
        config = run.config
        for item in dispatch_overrides:
            if parse_override(item)[0][0] != "dispatch":
                raise StorageError(f"resume may only override dispatch.* settings, not {item!r}")
            config = validate(apply_override(config.model_dump(mode="json"), item))
        if extend_to is not None and extend_to <= config.budget.iterations:
            raise StorageError(
                f"run {run_id} plans {config.budget.iterations} iterations; --extend-to must be "
                f"larger (a run cannot be shortened), got {extend_to}"
            )
        if run.status == RUN_COMPLETE and extend_to is None:
            raise StorageError(f"run {run_id} is already complete; nothing to resume")
        folder = run_folder(store.root, run_id)
        with RunLock(folder):
            changes = check_code_change(store, run_id, config, accept_code_change)
            latest = store.latest_checkpoint(run_id)
            if latest is None:
                optimizer = build_optimizer(config, run.dim)
            else:
                optimizer = restore_optimizer(config, run.dim, load_checkpoint(store.root, latest))
            what = "resume" if extend_to is None else f"extend to {extend_to} iterations"
            if changes:
                what += " under changed code" + (" (accepted)" if accept_code_change else "")
            record_versions(folder, config, resuming=True, what=what, changes=changes)
            if extend_to is not None:
                config = validate(apply_override(
                    config.model_dump(mode="json"), f"budget.iterations={int(extend_to)}"
                ))
                store.extend_run(
                    run_id,
                    config.to_json(),
                    iterations_planned=config.budget.iterations,
                    evals_planned=config.budget.total_evals,
                )
                (folder / "config.json").write_text(config.to_json())
            store.set_run_status(run_id, RUNNING)
            return _drive(RunContext(store, run.id, config, optimizer, evaluator, progress,
                                     dim=run.dim), latest)
    finally:
        store.close()


def stored_embeddings(records) -> np.ndarray:
    """The behaviour embeddings (B, D) of stored evaluations, from their ``emb_*``
    extras (NaN where an evaluation has none, e.g. a failed one). D = 0 columns
    when no record carries any."""
    keys = sorted({k for r in records for k in r.info if k.startswith("emb_")})
    return np.array([[r.info.get(k, np.nan) for k in keys] for r in records],
                    dtype=np.float64).reshape(len(records), len(keys))


def _train(optimizer: Optimizer) -> float:
    """Fit the optimizer's models if it has any and its data changed; wall time [s].

    Splitting ``fit`` from ``ask`` only serves the time breakdown: DUO's
    ``ask`` fits when its data changed, so this is the same computation.
    """
    fit = getattr(optimizer, "fit", None)
    if fit is None or getattr(optimizer, "is_fitted", True):
        return 0.0
    try:
        optimizer.y_range  # noqa: B018 - raises while there is nothing successful to learn from
    except ValueError:
        return 0.0
    t0 = time.perf_counter()
    fit()
    return time.perf_counter() - t0


def _prune(store: Store, run_id: str, keep_last: int) -> None:
    if keep_last <= 0:
        return
    live = store.checkpoints(run_id)
    old = live[:-keep_last]
    if old:
        store.mark_checkpoints_deleted(run_id, [(c.iteration, c.phase) for c in old])
        for c in old:
            delete_checkpoint_file(store.root, c)


def _drive(
    ctx: RunContext,
    resume_from,
    on_iteration: Callable[[str, int], None] | None = None,
) -> RunResult:
    """Run the iterations left from ``resume_from`` (a checkpoint record, or
    None for a new run) to the end of the budget."""
    store, run_id, root, config = ctx.store, ctx.run_id, ctx.root, ctx.config
    set_torch_threads(config.torch_threads)
    budget = config.budget
    counts = store.status_counts(run_id)
    ctx.progress = progress = ctx.progress or RunProgress(
        budget.total_evals, done_evals=counts[COMPLETE] + counts[FAILED]
    )
    progress.say(f"run [bold]{run_id}[/bold] → store {store.path}")
    progress.say(config.to_json(), markup=False)
    prior_best = [it.best_so_far for it in store.iterations(run_id) if it.best_so_far is not None]
    progress.best = max(prior_best) if prior_best else None

    if resume_from is None:
        first, has_candidates = 0, False
    elif resume_from.phase == TOLD:
        first, has_candidates = resume_from.iteration + 1, False
    else:
        first, has_candidates = resume_from.iteration, True

    owns_evaluator = ctx.evaluator is None
    beat = Heartbeat(root, run_id)
    sigterm = _SigtermGuard()
    reserve = DiskReserve(run_folder(root, run_id))
    try:
        reserve.make()
        sigterm.install()
        if owns_evaluator and first <= budget.iterations:
            progress.say(f"starting {config.dispatch.backend} evaluator …")
            ctx.evaluator = make_evaluator(config.objective, config.dispatch)
            sigterm.install()  # ray.init sets its own handler (sys.exit): ours wins
            for info in getattr(ctx.evaluator, "worker_info", []):
                progress.say(
                    f"worker {info['label']} on node {info['node'][:12]} "
                    f"warm in {info['warm_s']:.1f} s"
                )
            progress.restart_clock()
        for index in range(first, budget.iterations + 1):
            _iteration(ctx, index, resume=has_candidates and index == first)
            if on_iteration is not None:
                on_iteration(run_id, index)
        store.set_run_status(run_id, RUN_COMPLETE)
    except BaseException as caught:
        # A signal handler that raises inside a C extension's call (Ray's
        # ray.wait polls for signals) comes out as a SystemError whose cause
        # is the handler's exception: classify and re-raise that one.
        err = _signal_cause(caught) or caught
        # An exception is a failure (FAILED, with the reason); SIGTERM
        # (RunInterrupted) and SIGINT (KeyboardInterrupt: Ctrl-C, or a parent
        # stopping a baseline child) are interruptions (INTERRUPTED); all
        # resume with `duo run --resume`. Anything else that ends the process
        # (SIGKILL, a lost machine) leaves it RUNNING without heartbeats:
        # readers report STALE, and a resume takes it over.
        error = f"{type(err).__name__}: {err}"
        full = disk_full(err)
        if full is not None:
            # the run store (INTERRUPTED: the run did nothing wrong and nothing
            # stored is lost) or a checkpoint (FAILED, with the reason) could
            # not be written; _record_stop frees the reserve if it must
            status = RUN_INTERRUPTED if full.where == "store" else RUN_FAILED
            error = full.reason(run_id)
        elif isinstance(err, Exception):
            status = RUN_FAILED
        elif isinstance(err, KeyboardInterrupt):
            status = RUN_INTERRUPTED
            error = f"KeyboardInterrupt: {INTERRUPTED_BY_SIGINT}"
        elif isinstance(err, RunInterrupted) or (
            # SIGTERM in the instant between ray.init and our handler's
            # reinstallation: Ray's driver handler calls sys.exit(SIGTERM)
            isinstance(err, SystemExit) and err.code == _SIGTERM
        ):
            status = RUN_INTERRUPTED
        else:
            status = RUNNING
        recorded = _record_stop(store, run_id, status, error, reserve)
        if full is not None:
            raise DiskFullError(full.message(run_id, status, recorded, root)) from err
        if err is not caught:
            raise err from caught
        raise
    finally:
        reserve.free()
        sigterm.restore()
        beat.stop()
        if owns_evaluator and ctx.evaluator is not None:
            ctx.evaluator.close()
    counts = store.status_counts(run_id)
    its = store.iterations(run_id)
    best = its[-1].best_so_far if its else None
    progress.say(
        f"run {run_id} complete: best y {best}, store {store.path}, folder {root / run_id}"
    )
    return RunResult(
        run_id,
        store.path,
        root / run_id,
        best,
        counts[COMPLETE] + counts[FAILED],
        counts[FAILED],
    )


def _record_stop(
    store: Store, run_id: str, status: str, error: str, reserve: DiskReserve
) -> bool:
    """Write the status of a run that stopped; whether it could be. A write
    that fails is tried once more after the disk reserve is freed (if it was
    still there). If it cannot be written the row stays RUNNING, the
    heartbeat stops with this process, and readers report STALE (resumable)."""
    for attempt in range(2):
        try:
            store.set_run_status(run_id, status, error=error)
            return True
        except StorageError:
            if attempt or not reserve.free():
                log.exception("could not record the run's status %s", status)
                return False
    return False


#: bytes kept allocated in a driven run's folder (:class:`DiskReserve`)
DISK_RESERVE_BYTES = 1 << 20


class DiskReserve:
    """A file of :data:`DISK_RESERVE_BYTES` allocated in the run's folder while
    the run is driven (``RUN/.disk-reserve``, on the store's file system),
    freed when the disk fills up so that the run's status can still be
    written to the store. Best effort: where the file cannot be made (the
    disk is already full) there is none."""

    NAME = ".disk-reserve"

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / self.NAME

    def make(self) -> None:
        import os

        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.posix_fallocate(fd, 0, DISK_RESERVE_BYTES)
            finally:
                os.close(fd)
        except OSError as err:
            log.warning("no disk reserve at %s: %s", self.path, err)
            self.path.unlink(missing_ok=True)

    def free(self) -> bool:
        """Remove the file; whether there was one."""
        try:
            self.path.unlink()
            return True
        except FileNotFoundError:
            return False


class DiskFullError(StorageError):
    """The run stopped because the disk is full (a checkpoint or the run store
    could not be written). The message says how it was recorded and what to
    do; nothing stored before is lost (each store write is one transaction, a
    checkpoint is written to a temporary file first)."""


#: errno values of a full disk (no space, the user's quota spent)
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT}


@dataclass(frozen=True)
class DiskFull:
    """Where a full disk stopped a run (:func:`disk_full`)."""

    #: ``"store"`` (the SQLite store) or ``"file"`` (a checkpoint, another file)
    where: str
    #: what could not be written, with the system's words
    what: str

    def reason(self, run_id: str) -> str:
        """The stored error of the run."""
        return (f"disk full: {self.what}; free space, then `duo run --resume {run_id}` "
                "continues the run")

    def message(self, run_id: str, status: str, recorded: bool, root: Path) -> str:
        """What ``duo run`` prints."""
        if recorded:
            how = f"Run {run_id} is marked {status} in the store"
        else:
            how = ("The run's status could not be recorded either: the store still says "
                   f"RUNNING for run {run_id} (readers show STALE once this process has "
                   "exited)")
        return (f"disk full: {self.what}. {how}; every result and checkpoint stored before "
                f"is kept. Free space under {root}, then `duo run --resume {run_id}` "
                "continues the run")


def disk_full(err: BaseException) -> DiskFull | None:
    """The full disk behind ``err`` (it, its causes and contexts), if any: an
    ``OSError`` with ENOSPC or EDQUOT (a file), or SQLite's SQLITE_FULL
    ("database or disk is full", the store)."""
    import sqlite3

    seen: set[int] = set()
    todo: list[BaseException | None] = [err]
    while todo:
        e = todo.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        if isinstance(e, sqlite3.Error) and (
            getattr(e, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL
            or "disk is full" in str(e)
        ):
            # a StorageError's message starts "store PATH: "
            store = next((str(x).split(": ", 1)[0] for x in _chain(err)
                          if isinstance(x, StorageError)), "store")
            return DiskFull("store", f"the run {store} could not be written ({e})")
        if isinstance(e, OSError) and e.errno in _NO_SPACE:
            return DiskFull("file", str(e))
        todo += [e.__cause__, e.__context__, getattr(e, "orig", None)]
    return None


def _chain(err: BaseException) -> list[BaseException]:
    out, e = [], err
    while e is not None and e not in out:
        out.append(e)
        e = e.__cause__ or e.__context__
    return out


class RunInterrupted(BaseException):  # noqa: N818 - like KeyboardInterrupt, not an error
    """The coordinator received SIGTERM: the run is stopped where it is and
    marked INTERRUPTED (resumable). A BaseException, like KeyboardInterrupt,
    so that no ``except Exception`` on the way turns it into a failure."""

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(f"received {signal.Signals(signum).name}: the run is interrupted; "
                         "`duo run --resume RUN` continues it")
        self.signum = signum


_SIGTERM = 15  # signal.SIGTERM on every POSIX system this runs on


def _signal_cause(err: BaseException) -> BaseException | None:
    """The interruption (``KeyboardInterrupt`` or :class:`RunInterrupted`)
    inside ``err`` when ``err`` is the SystemError CPython raises for a C
    function that "returned a result with an exception set": the exception a
    signal handler raised while that function ran (seen with SIGINT in
    ``ray.wait``). None otherwise."""
    seen = err
    for _ in range(8):
        if not isinstance(seen, SystemError):
            break
        inner = seen.__cause__ or seen.__context__
        if inner is None:
            break
        seen = inner
    return seen if seen is not err and isinstance(seen, (KeyboardInterrupt, RunInterrupted)) \
        else None
#: the stored reason of a run stopped by SIGINT (a ``KeyboardInterrupt``)
INTERRUPTED_BY_SIGINT = (
    "received SIGINT (Ctrl-C): the run is interrupted; `duo run --resume RUN` continues it"
)


class _SigtermGuard:
    """SIGTERM raises :class:`RunInterrupted` in the main thread while a run is
    driven (the previous handler is put back afterwards). Nothing is done off
    the main thread (Python delivers signals there only)."""

    def __init__(self) -> None:
        self._previous = None
        self._installed = False

    def install(self) -> None:
        import signal
        import threading

        if threading.current_thread() is not threading.main_thread():
            return
        previous = signal.signal(signal.SIGTERM, self._handle)
        if not self._installed:
            self._previous, self._installed = previous, True

    @staticmethod
    def _handle(signum, frame) -> None:
        raise RunInterrupted(signum)

    def restore(self) -> None:
        import signal

        if self._installed:
            signal.signal(signal.SIGTERM, self._previous or signal.SIG_DFL)
            self._installed = False


class ProposalError(RuntimeError):
    """The optimizer proposed a batch that cannot be evaluated (NaN or inf,
    outside [-1, 1]^d, the wrong shape): an optimizer error, not the
    objective's and not the machine's. Nothing of the batch is stored or
    dispatched; the run stops FAILED with this message (resending the same
    proposal could never succeed)."""


#: tolerance of the box check, the same as ``BatchObjective.check_controls``
_BOX_TOL = 1e-12


def check_proposal(controls: object, n: int, dim: int, *, method: str, index: int) -> np.ndarray:
    """The optimizer's batch as a (n, dim) float64 array, or :class:`ProposalError`."""
    where = f"optimizer {method!r} at iteration {index}"
    try:
        u = np.asarray(controls, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ProposalError(f"{where} proposed something that is not an array: {err}") from None
    if u.shape != (n, dim):
        raise ProposalError(f"{where} proposed an array of shape {u.shape}, asked for ({n}, {dim})")
    bad = ~np.isfinite(u)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise ProposalError(
            f"{where} proposed non-finite controls (NaN or inf) in {len(rows)} of {n} candidates "
            f"(first: candidate {int(rows[0])}); nothing was stored or dispatched. This is a bug "
            "or a numerical breakdown of the optimizer, not a simulation failure"
        )
    out = (u < -1.0 - _BOX_TOL) | (u > 1.0 + _BOX_TOL)
    if out.any():
        rows = np.flatnonzero(out.any(axis=1))
        raise ProposalError(
            f"{where} proposed controls outside [-1, 1]^{dim} in {len(rows)} of {n} candidates "
            f"(first: candidate {int(rows[0])}, range [{u.min():.6g}, {u.max():.6g}]); nothing "
            "was stored or dispatched"
        )
    return u


class InfrastructureError(RuntimeError):
    """Candidates that the workers could not evaluate for reasons of the
    machinery, after every retry: the run stops with them PENDING (resumable)."""


#: seconds between heartbeats of a running coordinator (``$DUO_HEARTBEAT_S`` overrides)
HEARTBEAT_S = 30.0
#: a RUNNING run whose counter has not advanced for this many of its beat
#: periods is reported STALE
STALE_BEATS = 5
#: the STALE threshold for the default period (and for rows without one)
STALE_AFTER_S = STALE_BEATS * HEARTBEAT_S


def heartbeat_interval_s() -> float:
    """The beat period: ``$DUO_HEARTBEAT_S`` when set (tests, faster detection), else 30 s."""
    import os

    raw = os.environ.get("DUO_HEARTBEAT_S")
    if not raw:
        return HEARTBEAT_S
    value = float(raw)
    if not value > 0:
        raise ValueError(f"DUO_HEARTBEAT_S must be > 0, got {raw!r}")
    return value


class Heartbeat:
    """A daemon thread that beats every ``interval_s`` (its own store
    connection): the run's ``heartbeat_seq`` + 1, ``updated_at`` = the
    writer's clock, and the period ``heartbeat_interval_s``. So a run whose
    coordinator died (SIGKILL, a lost machine) can be told from one that
    trains for an hour: see :func:`liveness`. The first beat is written at
    once, so readers learn the period."""

    def __init__(self, root: Path, run_id: str, interval_s: float | None = None) -> None:
        import threading

        interval_s = heartbeat_interval_s() if interval_s is None else float(interval_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._loop, args=(Path(root), run_id, interval_s),
            name=f"heartbeat-{run_id}", daemon=True,
        )
        self._thread.start()

    def _loop(self, root: Path, run_id: str, interval_s: float) -> None:
        try:
            store = Store(root)
        except StorageError:
            log.exception("heartbeat: cannot open the store")
            return
        try:
            while True:
                try:
                    store.heartbeat(run_id, interval_s)
                except StorageError:  # a busy store: the next beat tries again
                    log.warning("heartbeat of %s not written", run_id)
                if self._stop.wait(interval_s):
                    break
        finally:
            store.close()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


def _stale_after(record: RunRecord, stale_after_s: float | None) -> float:
    if stale_after_s is not None:
        return stale_after_s
    return STALE_BEATS * (record.heartbeat_interval_s or HEARTBEAT_S)


def liveness(
    record: RunRecord, stale_after_s: float | None = None, watch: LivenessWatch | None = None
) -> str:
    """The run's status as a user should read it: ``STALE`` for a RUNNING run
    whose coordinator stopped beating (it died; ``duo run --resume`` takes it
    over), else the stored status.

    The rule: a run is STALE when its ``heartbeat_seq`` has not advanced for
    ``stale_after_s`` (default: 5 of the writer's own beat periods,
    ``heartbeat_interval_s``) of the *reader's monotonic* clock. That needs
    two looks: a long-lived reader passes a :class:`LivenessWatch` (the API,
    a ``duo runs`` that refreshes), and no wall clock enters the verdict. A
    reader's first look at a run (and a one-shot reader without a watch)
    falls back to the writer's recorded clock (``updated_at``, UTC) against
    its own: right whenever the two clocks agree within 4 beat periods
    (2 minutes at the default 30 s; NTP keeps hosts within milliseconds).
    """
    if record.status != RUNNING:
        return record.status
    limit = _stale_after(record, stale_after_s)
    if watch is not None:
        verdict = watch.observe(record, limit)
        if verdict is not None:
            return verdict
    updated = record.updated_at
    if updated.tzinfo is None:
        updated = updated.replace(tzinfo=UTC)
    age = (datetime.now(UTC) - updated).total_seconds()
    return "STALE" if age > limit else RUNNING


class LivenessWatch:
    """A reader's memory of each run's heartbeat counter, for :func:`liveness`:
    the counter's last value and when (reader's ``time.monotonic``) it was
    first seen with that value. Thread-safe enough for one reader (a dict)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._seen: dict[str, tuple[int, float]] = {}

    def observe(self, record: RunRecord, stale_after_s: float) -> str | None:
        """RUNNING / STALE by the counter, or None on the first look at the run."""
        now_ = self._clock()
        seq = int(record.heartbeat_seq or 0)
        previous = self._seen.get(record.id)
        if previous is None or previous[0] != seq:
            self._seen[record.id] = (seq, now_)
            # the first look cannot judge a counter: the caller falls back
            return None if previous is None else RUNNING
        return "STALE" if now_ - previous[1] > stale_after_s else RUNNING


def _iteration(ctx: RunContext, index: int, resume: bool) -> None:
    """One iteration: propose (or read back the proposed candidates when
    ``resume``), dispatch the pending ones, tell, checkpoint."""
    store, run_id, root, config = ctx.store, ctx.run_id, ctx.root, ctx.config
    optimizer, evaluator, progress, donor = ctx.optimizer, ctx.evaluator, ctx.progress, ctx.donor
    budget, method = config.budget, config.optimizer.method
    n = budget.n_initial if index == 0 else budget.evals_per_iteration
    label = f"iteration {index}/{budget.iterations}"
    t_start = time.perf_counter()
    persist_s = checkpoint_s = 0.0
    if resume:
        records = store.evaluations(run_id, iteration=index)
        controls = np.stack([r.control for r in records])
        progress.phase(label, f"resumed with {len(records)} stored candidates")
        store.set_iteration_versions(run_id, index, versions.current_versions())
    else:
        progress.phase(label, "training" if index else "initial dataset")
        store.begin_iteration(run_id, index, n)
        store.set_iteration_versions(run_id, index, versions.current_versions())
        train_s = _train(optimizer)
        t0 = time.perf_counter()
        dim = ctx.dim if ctx.dim is not None else store.get_run(run_id).dim
        controls = check_proposal(optimizer.ask(n), n, dim, method=method, index=index)
        propose_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        ckpt = save_checkpoint(root, run_id, index, PROPOSED, method, optimizer.state_dict())
        checkpoint_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        store.add_candidates(
            run_id, index, controls, train_s=train_s, propose_s=propose_s, checkpoint=ckpt
        )
        persist_s += time.perf_counter() - t0
        records = None

    pending = (
        np.arange(len(controls))
        if records is None
        else np.array([r.candidate for r in records if r.status == PENDING], dtype=np.int64)
    )
    if donor is not None and len(pending):
        t0 = time.perf_counter()
        pending = _reuse_results(store, run_id, index, controls, pending, donor, progress)
        persist_s += time.perf_counter() - t0
    size = config.dispatch.batch_size
    progress.start_dispatch(len(controls), len(controls) - len(pending))
    t_dispatch = time.perf_counter()
    result_write_s = 0.0
    lost: list[str] = []
    infra_budget_s = config.dispatch.infra_budget_s
    first_loss: float | None = None  # monotonic time of the iteration's first infrastructure loss

    def over_budget() -> bool:
        return (
            infra_budget_s is not None
            and first_loss is not None
            and time.monotonic() - first_loss > infra_budget_s
        )

    try:
        for round_ in range(config.dispatch.infra_rounds + 1):
            if round_ and over_budget():
                break
            if round_:
                progress.say(
                    f"{label}: {len(pending)} candidates lost to infrastructure failures "
                    f"({lost[-1]}); dispatching them again (round {round_ + 1})"
                )
            chunks = [
                tuple(int(c) for c in pending[i : i + size]) for i in range(0, len(pending), size)
            ]
            kept: list[int] = []
            for res in evaluator.map_batches((chunk, controls[list(chunk)]) for chunk in chunks):
                if res.infrastructure:
                    # not the objective's failure: the candidates stay PENDING
                    kept.extend(res.key)
                    lost.append(res.result.reasons[0] if res.result.reasons else "lost")
                    if first_loss is None:
                        first_loss = time.monotonic()
                    continue
                t0 = time.perf_counter()
                store.record_results(
                    run_id,
                    index,
                    res.key,
                    res.result,
                    worker=res.worker,
                    wall_s=res.wall_s,
                    attempts=res.attempts,
                )
                result_write_s += time.perf_counter() - t0
                ok = np.isfinite(res.result.values)
                progress.evaluated(
                    len(res.key), float(res.result.values[ok].max()) if ok.any() else None
                )
            pending = np.array(sorted(kept), dtype=np.int64)
            if not len(pending):
                break
    finally:
        progress.end_dispatch()
    if len(pending):
        why = (
            f"within dispatch.infra_budget_s = {infra_budget_s:g} s of retries"
            if over_budget()
            else f"after {config.dispatch.infra_rounds + 1} dispatch rounds"
        )
        raise InfrastructureError(
            f"run {run_id} iteration {index}: {len(pending)} candidates could not be evaluated "
            f"{why} ({lost[-1]}); they stay PENDING: fix the cluster and "
            f"`duo run --resume {run_id}`"
        )
    # Results are written while other batches are still simulating; only the
    # coordinator's own write time is subtracted from the dispatch wall time.
    simulate_s = time.perf_counter() - t_dispatch - result_write_s
    persist_s += result_write_s

    stored = store.evaluations(run_id, iteration=index)
    if len(stored) != len(controls) or any(r.status == PENDING for r in stored):
        raise StorageError(f"run {run_id} iteration {index}: evaluations missing after dispatch")
    y = np.array([r.y if r.status == COMPLETE else np.nan for r in stored], dtype=np.float64)
    u = np.stack([r.control for r in stored])
    if optimizer.wants_embeddings:
        optimizer.tell(u, y, embeddings=stored_embeddings(stored))
    else:
        optimizer.tell(u, y)
    t0 = time.perf_counter()
    ckpt = save_checkpoint(root, run_id, index, TOLD, method, optimizer.state_dict())
    checkpoint_s += time.perf_counter() - t0
    it = store.finish_iteration(
        run_id,
        index,
        simulate_s=simulate_s,
        persist_s=persist_s,
        checkpoint_s=checkpoint_s,
        checkpoint=ckpt,
    )
    _prune(store, run_id, config.checkpoint.keep_last)
    progress.iteration_done(index, it.y_max, it.best_so_far, time.perf_counter() - t_start)


def load_run_config(
    path: Path | None, preset_name: str | None, overrides: tuple[str, ...]
) -> RunConfig:
    """CLI helper: the validated configuration of a new run."""
    return load_config(path, preset_name, list(overrides))


def default_root() -> Path:
    """Where the commands look when not told: ``$DUO_RUN_DIR`` or ``./runs``."""
    return default_run_dir()
