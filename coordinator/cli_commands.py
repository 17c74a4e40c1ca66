"""``duo run``, ``duo runs [show RUN]``, ``duo report RUN`` and ``duo db upgrade|check``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from coordinator.config import ConfigError
from coordinator.optimizers import METHODS, baseline_methods
from coordinator.store import RunState, StorageError

RunDir = Annotated[
    Path | None,
    typer.Option(
        "--run-dir", help="folder holding duo.sqlite and the runs (default: $DUO_RUN_DIR or ./runs)"
    ),
]


def _fail(err: Exception, code: int) -> None:
    typer.echo(f"error: {err}", err=True)
    raise typer.Exit(code)


def _console():
    """Rich console; wide when not on a terminal so tables stay unwrapped in files and pipes."""
    from rich.console import Console

    con = Console()
    return con if con.is_terminal else Console(width=160)


def _root(run_dir: Path | None) -> Path:
    from coordinator.loop import default_root

    return run_dir if run_dir is not None else default_root()


def run(
    config: Annotated[
        Path | None, typer.Option("--config", "-c", help="TOML or YAML run configuration")
    ] = None,
    preset: Annotated[
        str | None,
        typer.Option("--preset", "-p", help="base settings: local | workstation | paper"),
    ] = None,
    address: Annotated[
        str | None,
        typer.Option(
            "--address", help="join a Ray cluster: auto | HOST:PORT (default: start Ray here)"
        ),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", "-w", help="simulation actors")
    ] = None,
    overrides: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            "-s",
            help="override a setting: section.key=value (repeatable); optimizer.method is one "
            f"of {', '.join(METHODS)}",
        ),
    ] = None,
    resume: Annotated[
        str | None, typer.Option("--resume", help="continue the interrupted run RUN")
    ] = None,
    extend_to: Annotated[
        int | None,
        typer.Option(
            "--extend-to",
            help="with --resume: raise the run's budget to this many iterations and go on "
            "(a complete run too); the data equal a run started with that budget",
            min=1,
        ),
    ] = None,
    accept_code_change: Annotated[
        bool,
        typer.Option(
            "--accept-code-change",
            help="with --resume: go on although the simulator's sources changed since the "
            "run's last iteration (the change is recorded per iteration)",
        ),
    ] = False,
    run_dir: RunDir = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress output")] = False,
    with_report: Annotated[
        bool, typer.Option("--report", help="write the figures when the run is done")
    ] = False,
    baseline: Annotated[
        str | None,
        typer.Option(
            "--baseline",
            help=f"then run this method ({', '.join(baseline_methods())}) as a baseline: same "
            "objective, budget and seed; the report draws both",
        ),
    ] = None,
) -> None:
    """Run an optimisation (or resume one); results go to RUN_DIR/duo.sqlite."""
    from coordinator.loop import (
        INTERRUPTED_BY_SIGINT,
        InfrastructureError,
        ProposalError,
        RunInterrupted,
        disk_full,
        load_run_config,
        resume_run,
        start_run,
    )
    from coordinator.progress import RunProgress

    items = list(overrides or [])
    ctl = None
    if baseline is not None and baseline not in baseline_methods():
        _fail(ConfigError(f"--baseline must be one of {', '.join(baseline_methods())}, "
                          f"got {baseline!r}"), 2)
    if baseline is not None and resume is not None:
        _fail(ConfigError("--baseline applies to a new run, not to --resume"), 2)
    if extend_to is not None and resume is None:
        _fail(ConfigError("--extend-to continues a stored run: give --resume RUN"), 2)
    if accept_code_change and resume is None:
        _fail(ConfigError("--accept-code-change applies to --resume RUN"), 2)
    dispatch = []
    if address is not None:
        dispatch += ["dispatch.backend=ray", f"dispatch.address={address!r}"]
    if workers is not None:
        dispatch.append(f"dispatch.num_workers={workers}")
    try:
        if resume is not None:
            if config is not None or preset is not None or items:
                raise ConfigError(
                    "--resume continues a stored run: --config, --preset and --set do not apply "
                    "(only --address/--workers may change where it runs)"
                )
            root = _root(run_dir)
            from coordinator.read_api import get_run

            run_record = get_run(root, resume)
            if run_record.status == RunState.COMPLETE and extend_to is None:
                # nothing to do is not an error (it used to exit 2)
                typer.echo(f"run {resume} is already complete; nothing to resume "
                           "(--extend-to L gives it a larger budget)")
                return
            progress = RunProgress(run_record.evals_planned, quiet=quiet) if quiet else None
            result = resume_run(root, resume, dispatch_overrides=tuple(dispatch),
                                progress=progress, extend_to=extend_to,
                                accept_code_change=accept_code_change)
        else:
            if config is None and preset is None and not items:
                raise ConfigError(
                    "give --config FILE and/or --preset NAME (local | workstation | paper), "
                    "or --resume RUN"
                )
            if run_dir is not None:
                items.append(f"run_dir={str(run_dir)!r}")
            cfg = load_run_config(config, preset, tuple(items + dispatch))
            progress = RunProgress(cfg.budget.total_evals, quiet=quiet) if quiet else None
            if baseline is not None:
                from coordinator.baseline_run import BaselineRun, baseline_config

                ctl = BaselineRun(baseline_config(cfg, baseline))
            try:
                result = start_run(cfg, progress=progress,
                                   on_iteration=ctl.on_iteration if ctl else None)
            except BaseException:
                if ctl is not None and ctl.stop():
                    typer.echo(f"baseline run {ctl.run_id} stopped; it resumes with "
                               f"`duo run --resume {ctl.run_id}`", err=True)
                raise
    except ConfigError as err:
        _fail(err, 2)
    except (StorageError, ProposalError, InfrastructureError) as err:
        _fail(err, 1)
    except RunInterrupted as err:
        typer.echo(f"interrupted: {err}", err=True)
        raise typer.Exit(128 + err.signum) from None
    except KeyboardInterrupt:
        # SIGINT: a run being driven is marked INTERRUPTED (coordinator.loop)
        typer.echo(f"interrupted: {INTERRUPTED_BY_SIGINT}", err=True)
        raise typer.Exit(128 + 2) from None
    except OSError as err:
        # a full disk before the run is driven (its versions file): a run being
        # driven reports it as DiskFullError (a StorageError, above)
        if disk_full(err) is None:
            raise
        _fail(StorageError(f"disk full: {err}. The run was not started or resumed; free "
                           "space and run the command again"), 1)
    typer.echo(
        f"run {result.run_id}: {result.evaluations} evaluations ({result.failed} failed), "
        f"best y {result.best_y}"
    )
    typer.echo(f"store: {result.store_path}")
    typer.echo(f"checkpoints: {result.run_folder / 'checkpoints'}")
    baseline_id = None
    if ctl is not None:
        where = (f"beside the run since its D_0 (log {ctl.log_path})" if ctl.log_path
                 else "after the run")
        typer.echo(f"baseline: {baseline} search, same objective, budget and seed, {where}")
        try:
            cres = ctl.wait(result, progress=progress)
        except (ConfigError, StorageError, RuntimeError) as err:
            _fail(err, 1)
        if ctl.child_rc:
            typer.echo(f"(its child process had exited with {ctl.child_rc}, see the log; "
                       "it was carried on here)")
        from coordinator.baseline_run import copied_count

        typer.echo(f"baseline: {copied_count(result.store_path.parent, cres.run_id)} of its "
                   f"{cres.evaluations} evaluations copied from the run (equal controls)")
        baseline_id = cres.run_id
        typer.echo(f"baseline run {cres.run_id}: {cres.evaluations} evaluations, "
                   f"best y {cres.best_y}")
        _print_versus(result, cres)
    if with_report:
        from coordinator.report import write_report

        index = write_report(result.store_path.parent, result.run_id, baseline_id=baseline_id)
        typer.echo(f"figures: {index.parent}")
    else:
        typer.echo(f"figures: duo report {result.run_id} --run-dir {result.store_path.parent}")


def _print_versus(result, baseline) -> None:
    """Best so far after each iteration, the run beside its baseline."""
    from coordinator.read_api import iteration_stats

    root = result.store_path.parent
    a = iteration_stats(root, result.run_id)
    b = iteration_stats(root, baseline.run_id)
    typer.echo("best so far after each iteration (evaluations: run | baseline):")
    n_a = n_b = 0
    for ia, ib in zip(a, b, strict=False):
        n_a += ia.n_candidates
        n_b += ib.n_candidates
        fa = "—" if ia.best_so_far is None else f"{ia.best_so_far:+.4f}"
        fb = "—" if ib.best_so_far is None else f"{ib.best_so_far:+.4f}"
        typer.echo(f"  {ia.index:>3}  {n_a:>6} evals  {fa:>9}  |  {n_b:>6} evals  {fb:>9}")
    lead = (result.best_y or float("nan")) - (baseline.best_y or float("nan"))
    typer.echo(f"final lead of the run over its baseline: {lead:+.4f}")


runs_app = typer.Typer(
    help="List stored runs, or show one.", no_args_is_help=False, invoke_without_command=True
)


@runs_app.callback()
def runs_list(ctx: typer.Context, run_dir: RunDir = None) -> None:
    """List the runs in the store."""
    if ctx.invoked_subcommand is not None:
        return
    from rich.table import Table

    from coordinator.read_api import list_runs, run_progress

    root = _root(run_dir)
    try:
        records = list_runs(root)
        table = Table(title=f"runs in {root}")
        for col in (
            "run",
            "status",
            "objective",
            "method",
            "iterations",
            "evals",
            "failed",
            "best y",
            "created",
        ):
            table.add_column(col)
        from coordinator.loop import liveness

        for r in records:
            p = run_progress(root, r.id)
            table.add_row(
                r.id,
                liveness(r),
                r.objective,
                r.method,
                f"{max(p.iterations_done - 1, 0)}/{r.iterations_planned}",
                f"{p.evals_done}/{r.evals_planned}",
                str(p.evals_failed),
                "—" if p.best_y is None else f"{p.best_y:.5g}",
                f"{r.created_at:%Y-%m-%d %H:%M}",
            )
    except StorageError as err:
        _fail(err, 1)
    _console().print(table)


@runs_app.command("show")
def runs_show(
    run_id: Annotated[str, typer.Argument(help="run id")], run_dir: RunDir = None
) -> None:
    """Show one run: status, configuration, per-iteration statistics and timings."""
    from rich.table import Table

    from coordinator.read_api import iteration_stats, run_progress

    root = _root(run_dir)
    try:
        p = run_progress(root, run_id)
        its = iteration_stats(root, run_id)
    except StorageError as err:
        _fail(err, 1)
    from coordinator.loop import STALE_AFTER_S, STALE_BEATS, liveness

    con = _console()
    r = p.run
    status = liveness(r)
    if status == "STALE":
        limit = STALE_BEATS * r.heartbeat_interval_s if r.heartbeat_interval_s else STALE_AFTER_S
        status += (f" (no heartbeat for over {limit:.0f} s: its coordinator died; "
                   f"`duo run --resume {r.id}` takes it over)")
    elif status == "INTERRUPTED":
        status += f" (stopped by a signal; `duo run --resume {r.id}` continues it)"
    con.print(
        f"[bold]{r.id}[/bold] {status}  objective {r.objective}  method {r.method}  seed {r.seed}"
    )
    if p.versions is not None:
        v = p.versions
        con.print(
            f"code {v['package_version']}  git {v['git_describe'] or '-'}  sim "
            f"{(v['sim_digest'] or '-')[:12]}  deps {(v['deps_digest'] or '-')[:12]}"
            + (f"  ({len(p.version_changes)} code versions in this run's data)"
               if len(p.version_changes) > 1 else "")
        )
    con.print(
        f"evaluations {p.evals_done}/{p.evals_planned} "
        f"({p.evals_failed} failed, {p.evals_pending} pending)"
        f"  best y {p.best_y}"
    )
    if r.error:
        con.print(f"[red]error:[/red] {r.error}")
    table = Table()
    for col in (
        "it",
        "phase",
        "n",
        "ok",
        "min y",
        "max y",
        "mean y",
        "best",
        "train s",
        "propose s",
        "simulate s",
        "persist s",
    ):
        table.add_column(col, justify="right")

    def f(v: float | None, fmt: str = ".4g") -> str:
        return "—" if v is None else format(v, fmt)

    for it in its:
        table.add_row(
            str(it.index),
            it.phase,
            str(it.n_candidates),
            f(it.n_ok, "d"),
            f(it.y_min),
            f(it.y_max),
            f(it.y_mean),
            f(it.best_so_far),
            f(it.train_s, ".2f"),
            f(it.propose_s, ".2f"),
            f(it.simulate_s, ".2f"),
            f(it.persist_s, ".3f"),
        )
    con.print(table)
    con.print("configuration:")
    con.print_json(r.config_json)


def report(
    run_id: Annotated[str, typer.Argument(help="run id")],
    run_dir: RunDir = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="output folder (default RUN_DIR/RUN/report)")
    ] = None,
) -> None:
    """Write PNG figures and an HTML page for a run."""
    from coordinator.report import write_report

    try:
        index = write_report(_root(run_dir), run_id, out)
    except StorageError as err:
        _fail(err, 1)
    typer.echo(f"report: {index}")


db_app = typer.Typer(help="The run store: check, back up, snapshot, upgrade.", no_args_is_help=True)


def _db_file(path: Path) -> Path:
    db = path if path.suffix == ".sqlite" else path / "duo.sqlite"
    if not db.is_file():
        _fail(StorageError(f"no store at {db}"), 1)
    return db


@db_app.command("check")
def db_check(path: Annotated[Path, typer.Argument(help="duo.sqlite or its folder")]) -> None:
    """Check a store: SQLite's full integrity check, the schema revision, then
    every live checkpoint file against its recorded size and SHA-256 (when
    PATH is a run folder or its duo.sqlite; a database file apart from its
    folder is checked alone). Exits 1 on any problem."""
    import sqlite3
    from contextlib import closing

    from coordinator.snapshot import checkpoint_problems, readonly_uri
    from coordinator.store import Store, head_revision
    from coordinator.store.store import DB_NAME

    db = _db_file(path)
    try:
        with closing(sqlite3.connect(readonly_uri(db), uri=True, timeout=30)) as conn:
            problems = [row[0] for row in conn.execute("PRAGMA integrity_check")]
    except sqlite3.DatabaseError as err:
        _fail(StorageError(f"{db}: not a readable SQLite database: {err}"), 1)
    if problems != ["ok"]:
        _fail(StorageError(f"{db}: integrity check failed: " + "; ".join(problems[:10])), 1)
    try:
        Store(path, readonly=True).close()
    except StorageError as err:
        _fail(err, 1)
    if db.name != DB_NAME:
        typer.echo(f"{db}: integrity ok; schema revision {head_revision()} (current); "
                   "checkpoints not checked (a database file apart from its run folders)")
        return
    try:
        n_ok, problems = checkpoint_problems(db)
    except (StorageError, sqlite3.DatabaseError) as err:
        _fail(StorageError(f"{db}: {err}"), 1)
    if problems:
        _fail(StorageError(f"{db}: {len(problems)} checkpoint problem(s):\n  "
                           + "\n  ".join(problems)), 1)
    typer.echo(f"{db}: integrity ok; schema revision {head_revision()} (current); "
               f"{n_ok} checkpoint(s) match their records")


@db_app.command("backup")
def db_backup(
    path: Annotated[Path, typer.Argument(help="duo.sqlite or its folder")],
    out: Annotated[Path, typer.Argument(help="the backup file to write")],
) -> None:
    """A consistent copy of a store, even while a run writes to it (SQLite's
    online backup API; copying a live WAL database file can tear it)."""
    import sqlite3

    from coordinator.snapshot import online_copy

    db = _db_file(path)
    if out.exists():
        _fail(StorageError(f"{out} exists; choose a new file"), 1)
    tmp = out.with_name(out.name + ".partial")
    try:
        online_copy(db, tmp)
        tmp.replace(out)
    except sqlite3.DatabaseError as err:
        tmp.unlink(missing_ok=True)
        _fail(StorageError(f"backup of {db} failed: {err}"), 1)
    typer.echo(f"{db} -> {out}")


@db_app.command("snapshot")
def db_snapshot(
    path: Annotated[Path, typer.Argument(help="the run folder (duo.sqlite or its folder)")],
    out: Annotated[Path, typer.Argument(help="the new folder to write the snapshot to")],
    skip_unresumable: Annotated[
        bool,
        typer.Option(
            "--skip-unresumable",
            help="copy a run whose latest checkpoint is missing or altered without it "
            "(its data kept, not resumable) instead of refusing the snapshot",
        ),
    ] = False,
) -> None:
    """A resumable copy of a store, even while runs write to it: the database
    (SQLite's online backup) plus each run's config, versions and live
    checkpoints, verified against their recorded SHA-256. Resume from it with
    `duo run --resume RUN --run-dir OUT`, at any path. Exit codes: 0 written,
    1 refused (nothing written), 3 written with runs that cannot be resumed."""
    import signal
    import sys

    from coordinator.snapshot import snapshot_store

    def _stop(signum, _frame):  # unwind, so that the half-written copy is removed
        sys.exit(128 + signum)

    db = _db_file(path)
    before = {sig: signal.signal(sig, _stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        res = snapshot_store(db, out, skip_unresumable=skip_unresumable)
    except StorageError as err:
        _fail(err, 1)
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    for rel in res.dropped:
        typer.echo(f"note: {rel} was pruned or altered since the backup: marked deleted "
                   "in the snapshot (not a latest checkpoint; nothing reads it)", err=True)
    for run_id in res.unresumable:
        typer.echo(f"warning: run {run_id} copied without a usable latest checkpoint: "
                   "not resumable from the snapshot", err=True)
    typer.echo(f"{db} -> {res.out}: {res.runs} run(s), {res.checkpoints} checkpoint(s), "
               f"{res.bytes / 1e6:.1f} MB")
    if res.unresumable:
        raise typer.Exit(3)


@db_app.command("upgrade")
def db_upgrade(path: Annotated[Path, typer.Argument(help="duo.sqlite or its folder")]) -> None:
    """Migrate a store to this code's schema revision (back it up first)."""
    from coordinator.store import head_revision, upgrade
    from coordinator.store.db import make_engine

    db = _db_file(path)
    engine = make_engine(db)
    try:
        upgrade(engine)
    except StorageError as err:
        _fail(err, 1)
    finally:
        engine.dispose()
    typer.echo(f"{db}: now at schema revision {head_revision()}")


@db_app.command("upgrade-checkpoints")
def db_upgrade_checkpoints(
    path: Annotated[Path, typer.Argument(help="duo.sqlite or its folder")],
    trust: Annotated[
        bool, typer.Option("--trust", help="confirm the store is trusted: old files are unpickled")
    ] = False,
) -> None:
    """Rewrite checkpoints of format 1 (full pickles) as weights-only format 2."""
    from coordinator.checkpoint import upgrade_checkpoint
    from coordinator.store import Store

    db = _db_file(path)
    if not trust:
        _fail(StorageError(
            "upgrade-checkpoints unpickles the old files, which can run code: "
            "pass --trust for a store you trust"
        ), 2)
    done = 0
    with Store(db.parent) as store:
        for run in store.list_runs():
            for record in store.checkpoints(run.id):
                try:
                    new = upgrade_checkpoint(store.root, record)
                except StorageError as err:
                    _fail(err, 1)
                if new is not None:
                    store.replace_checkpoint_digest(new)
                    done += 1
    typer.echo(f"{db}: {done} checkpoint(s) rewritten as format 2")


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.add_typer(runs_app, name="runs")
    app.command("report")(report)
    app.add_typer(db_app, name="db")
