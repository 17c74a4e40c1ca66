"""Resumable snapshots of a run store, taken while runs write to it.

A store's runs live in two places: the SQLite file (every evaluation, every
iteration's state) and each run's folder (``RUN/config.json``,
``RUN/versions.json`` and the optimizer checkpoints a resume loads). Copying
the folder with ``cp`` while a run writes can tear the database (a WAL file
copied at another moment than the main file) and can copy a checkpoint the
copied database does not know yet, or miss the one it points to.

:func:`snapshot_store` makes a copy that is one consistent moment of the
store: SQLite's online backup of the database (as if the machine had stopped
at that instant, which the coordinator resumes exactly), then, for every run
in *that copy*, the run folder's two JSON files and every live checkpoint the
copy records, each verified against the size and SHA-256 the copy records.
A checkpoint file is always in place before its row is committed
(:func:`coordinator.checkpoint.save_checkpoint` renames, then the loop
records), so the backup never names a file that is not there yet. A
run's *latest* checkpoint is what a resume loads: each run's is copied
first, right after the backup, and if one is gone or changed the attempt
starts again from a new backup (files already copied and still recorded are
kept). Between the backup and the copy the running coordinator may also
prune older checkpoints (``checkpoint.keep_last``): an older one found gone
or changed is marked deleted in the copy, which is what the pruning commits
a moment later; nothing reads it.

The snapshot is written to a private hidden folder beside ``out`` and
renamed to ``out`` when complete (files and folders fsynced first), so
``out`` is absent or whole, and two snapshots never write into each other's
folder. The snapshot is itself a run folder: ``duo run --resume RUN
--run-dir OUT`` resumes from it, at any path, on any machine with the same
code.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import os
import re
import shutil
import sqlite3
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from coordinator.checkpoint import CheckpointError, checkpoint_relpath
from coordinator.store import StorageError
from coordinator.store.records import TOLD, CheckpointPhase
from coordinator.store.store import DB_NAME, store_path

#: files of a run folder copied besides its checkpoints (a resume reads versions.json)
RUN_FILES = ("config.json", "versions.json")
#: run ids as :func:`coordinator.loop.new_run_id` writes them
RUN_ID = re.compile(r"[\w-]+")
PHASES = frozenset(p.value for p in CheckpointPhase)


@dataclass(frozen=True)
class SnapshotResult:
    """What a snapshot holds.

    Attributes:
        out: the snapshot folder (a run folder: ``OUT/duo.sqlite`` and run folders).
        runs: runs in the snapshot.
        checkpoints: checkpoint files copied and verified.
        bytes: total size of the files in the snapshot [bytes].
        attempts: backups taken until every run's latest checkpoint was copied.
        dropped: older checkpoints (relative paths) gone or changed since the
            backup, marked deleted in the snapshot (pruned by the running
            coordinator in the meantime, or damaged in the source).
        unresumable: runs kept with their data that cannot be resumed from the
            snapshot: their latest checkpoint was already deleted in the
            source, or (only with ``skip_unresumable``) could not be copied.
    """

    out: Path
    runs: int
    checkpoints: int
    bytes: int
    attempts: int
    dropped: tuple[str, ...] = field(default=())
    unresumable: tuple[str, ...] = field(default=())


class _LatestMoved(Exception):
    """Runs whose latest checkpoint, as the backup records it, is gone or changed."""

    def __init__(self, why: dict[str, str]) -> None:
        super().__init__("; ".join(f"run {r}: latest checkpoint {w}" for r, w in why.items()))
        self.runs = tuple(why)


def readonly_uri(db: Path) -> str:
    """SQLite's read-only URI of ``db``, percent-encoded ('?', '#', '%' in names)."""
    return f"{db.resolve().as_uri()}?mode=ro"


def online_copy(db: Path, dest: Path, busy_timeout_s: float = 30.0) -> None:
    """SQLite's online backup of ``db`` into the new file ``dest``: a
    consistent copy even while another process writes (a plain file copy of a
    live WAL database can tear it).

    Raises:
        sqlite3.DatabaseError: the source is unreadable or busy for longer than
            ``busy_timeout_s``; ``dest`` may be partly written.
    """
    src_conn = sqlite3.connect(readonly_uri(db), uri=True, timeout=busy_timeout_s)
    with contextlib.closing(src_conn) as src:
        with contextlib.closing(sqlite3.connect(dest)) as dst:
            src.backup(dst)


def _rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``, never over an existing ``dst`` (POSIX
    ``rename`` replaces an empty folder): Linux's ``renameat2`` with
    ``RENAME_NOREPLACE``, else a check just before ``os.rename``.

    Raises:
        FileExistsError: ``dst`` exists.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        renameat2 = None
    if renameat2 is not None:
        at_fdcwd, rename_noreplace = -100, 1
        if renameat2(at_fdcwd, os.fsencode(src), at_fdcwd, os.fsencode(dst), rename_noreplace) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.ENOSYS, errno.EINVAL):  # EINVAL: the file system lacks the flag
            raise OSError(err, os.strerror(err), str(dst))
    if dst.exists() or dst.is_symlink():
        raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(dst))
    os.rename(src, dst)


def _sha256(path: Path) -> tuple[int, str]:
    h = hashlib.sha256()
    size = 0
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
            size += len(block)
    return size, h.hexdigest()


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _check_tables(db: Path) -> None:
    """Refuse a SQLite file without the store's tables before copying it."""
    with contextlib.closing(sqlite3.connect(readonly_uri(db), uri=True, timeout=30)) as conn:
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if not {"runs", "checkpoints"} <= names:
        raise StorageError(f"{db} is not a duo run store (no runs and checkpoints tables)")


def _records(db: Path, readonly: bool = True) -> tuple[list[str], dict[str, list[tuple]]]:
    """Run ids and, per run, checkpoint rows (iteration, phase, path, sha256,
    size, deleted) in resume order (plain SQL on columns every schema
    revision has), read in one transaction: a live store's two queries see
    the same moment. ``readonly=False`` for the snapshot's own copy: a
    read-only connection would leave its WAL files in the snapshot."""
    target, uri = (readonly_uri(db), True) if readonly else (str(db), False)
    try:
        with contextlib.closing(sqlite3.connect(target, uri=uri, timeout=30)) as conn:
            conn.execute("BEGIN")
            runs = [r[0] for r in conn.execute("SELECT id FROM runs ORDER BY created_at, id")]
            rows = conn.execute(
                "SELECT run_id, iteration, phase, path, sha256, size_bytes, deleted "
                "FROM checkpoints"
            ).fetchall()
    except sqlite3.DatabaseError as err:
        raise StorageError(f"not a duo run store ({err})") from None
    for run_id in runs:
        _check_run_id(run_id)
    per_run: dict[str, list[tuple]] = {run: [] for run in runs}
    for run_id, iteration, phase, *rest in rows:
        _check_run_id(run_id)
        if type(iteration) is not int or iteration < 0 or phase not in PHASES:
            raise StorageError(
                f"run {run_id}: checkpoint row ({iteration!r}, {phase!r}) is not the coordinator's"
            )
        per_run.setdefault(run_id, []).append((iteration, phase, *rest))
    for recs in per_run.values():
        recs.sort(key=lambda r: (r[0], r[1] == TOLD))
    return runs, per_run


def _check_run_id(run_id: object) -> None:
    """A run id names a folder in the snapshot: letters, digits, '-' and '_'
    only (what the coordinator generates), never a path."""
    if not isinstance(run_id, str) or not RUN_ID.fullmatch(run_id):
        raise StorageError(f"run id {run_id!r} is not the coordinator's; not copied")


def _copy_checkpoint(
    src_root: Path, partial: Path, run_id: str, rec: tuple, verified: dict[Path, tuple[int, str]]
) -> str | None:
    """Copy one recorded checkpoint into the snapshot and verify it; None when
    done, else why it cannot be (gone, or not what the store recorded).
    ``verified`` (file -> (size, SHA-256)) carries what earlier attempts copied."""
    iteration, phase, rel, sha, size, _ = rec
    dst = partial / rel
    if rel != checkpoint_relpath(run_id, iteration, phase) or not dst.resolve().is_relative_to(
        partial.resolve()
    ):
        raise StorageError(f"run {run_id}: checkpoint path {rel!r} is not the coordinator's")
    if verified.get(dst) == (size, sha) and dst.is_file():
        return None  # copied by an earlier attempt, still what the store records
    verified.pop(dst, None)
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        shutil.copyfile(src_root / rel, dst)
    except FileNotFoundError:
        dst.unlink(missing_ok=True)
        return f"{rel} is gone"
    got = _sha256(dst)
    if got != (size, sha):
        dst.unlink()
        return (f"{rel}: {got[0]} bytes with SHA-256 {got[1][:12]}…, the store recorded "
                f"{size} bytes, {sha[:12]}…")
    _fsync(dst)
    verified[dst] = got
    return None


def _attempt(
    db: Path, partial: Path, verified: dict[Path, tuple[int, str]], give_up_on_moved: bool
) -> tuple[int, int, list[str], list[str]]:
    """One backup and the copy of what it records: (runs, checkpoints, dropped,
    unresumable). Each run's latest checkpoint is copied first, right after the
    backup. Raises _LatestMoved (naming every such run) unless
    ``give_up_on_moved``, or sqlite3.OperationalError; both mean retry."""
    snap_db = partial / DB_NAME
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(f"{snap_db}{suffix}").unlink(missing_ok=True)
    online_copy(db, snap_db)
    runs, per_run = _records(snap_db, readonly=False)
    src_root = db.parent
    moved: dict[str, str] = {}
    live = {run_id: [r for r in per_run.get(run_id, []) if not r[5]] for run_id in runs}
    for run_id in runs:  # what a resume loads, while the backup is newest
        recs = per_run.get(run_id, [])
        if recs and not recs[-1][5]:
            why = _copy_checkpoint(src_root, partial, run_id, recs[-1], verified)
            if why is not None:
                moved[run_id] = why
    if moved and not give_up_on_moved:
        raise _LatestMoved(moved)
    dropped: list[str] = []
    dead: list[tuple[str, int, str]] = []  # (run, iteration, phase) to mark deleted in the copy
    for run_id in runs:
        folder = partial / run_id
        folder.mkdir(exist_ok=True)
        for name in RUN_FILES:
            if (src_root / run_id / name).is_file():
                shutil.copyfile(src_root / run_id / name, folder / name)
                _fsync(folder / name)
        recs = per_run.get(run_id, [])
        if run_id in moved:
            dead.append((run_id, recs[-1][0], recs[-1][1]))
        for rec in live[run_id]:
            if rec is recs[-1]:
                continue  # copied above
            if _copy_checkpoint(src_root, partial, run_id, rec, verified) is not None:
                dropped.append(rec[2])
                dead.append((run_id, rec[0], rec[1]))
    dead_paths = {partial / checkpoint_relpath(r, i, ph) for r, i, ph in dead}
    keep = {partial / rec[2] for run_id in runs for rec in live[run_id]} - dead_paths
    for stray in partial.glob("*/checkpoints/*"):
        if stray not in keep:
            stray.unlink()
            verified.pop(stray, None)
    if dead:
        with contextlib.closing(sqlite3.connect(snap_db)) as conn, conn:
            conn.executemany(
                "UPDATE checkpoints SET deleted = 1 WHERE run_id = ? AND iteration = ? "
                "AND phase = ?", dead
            )
    _fsync(snap_db)
    for d in [partial, *(p for p in partial.glob("*") if p.is_dir()),
              *(p for p in partial.glob("*/checkpoints") if p.is_dir())]:
        _fsync(d)
    # a run is not resumable from the snapshot when its latest checkpoint could
    # not be copied, or was already deleted in the source (nothing to resume from)
    unresumable = [r for r in runs if r in moved or (per_run.get(r) and per_run[r][-1][5])]
    return len(runs), len(keep), dropped, unresumable


def checkpoint_problems(db: Path) -> tuple[int, list[str]]:
    """Check every live checkpoint a store records against its file.

    Args:
        db: the store's ``duo.sqlite`` (its run folders beside it).

    Returns:
        (checkpoints verified, problems): one line per live checkpoint whose
        file is missing or whose size or SHA-256 differs from the record, and
        per run whose latest checkpoint is deleted (such a run cannot be
        resumed). Reads every file whole.

    Raises:
        StorageError: not a duo store, or rows that are not the coordinator's.
    """
    _check_tables(db)
    runs, per_run = _records(db)
    ok, problems = 0, []
    for run_id in runs:
        recs = per_run.get(run_id, [])
        if recs and recs[-1][5]:
            problems.append(f"run {run_id}: its latest checkpoint {recs[-1][2]} was deleted; "
                            "the run cannot be resumed")
        for iteration, phase, rel, sha, size, deleted in recs:
            if deleted:
                continue
            path = db.parent / rel
            if rel != checkpoint_relpath(run_id, iteration, phase):
                problems.append(f"run {run_id}: checkpoint path {rel!r} is not the coordinator's")
            elif not path.is_file():
                problems.append(f"run {run_id}: checkpoint {rel} is missing")
            elif (got := _sha256(path)) != (size, sha):
                problems.append(f"run {run_id}: checkpoint {rel} is {got[0]} bytes with SHA-256 "
                                f"{got[1][:12]}…, the store recorded {size} bytes, {sha[:12]}…")
            else:
                ok += 1
    return ok, problems


def snapshot_store(
    run_dir: Path | str,
    out: Path | str,
    attempts: int = 3,
    retry_wait_s: float = 1.0,
    skip_unresumable: bool = False,
) -> SnapshotResult:
    """Write a resumable, verified copy of the store at ``run_dir`` to the new folder ``out``.

    Args:
        run_dir: a run folder (holding ``duo.sqlite``) or the ``.sqlite`` file.
        out: the snapshot folder to create; it must not exist, its parent must.
        attempts: backups to try while a run's latest checkpoint changes under the copy.
        retry_wait_s: pause between attempts [s].
        skip_unresumable: on the last attempt only, keep going when a run's
            latest checkpoint is still gone or altered (that run's data is
            copied, it is listed in ``unresumable`` and cannot be resumed
            from the snapshot); by default that refuses the whole snapshot.
            Earlier attempts retry as without it, so a checkpoint that a live
            run replaced during the copy never makes a healthy run unresumable.

    Raises:
        StorageError: no store at ``run_dir``, not a duo store, ``out`` exists
            or its parent does not, the database cannot be read, or a file
            cannot be written. Nothing is left under ``out``'s name.
        CheckpointError: after ``attempts`` tries a run's latest checkpoint is
            still missing or does not match its record (the message names the run).
    """
    db = store_path(run_dir)
    out = Path(out)
    if attempts < 1:
        raise ValueError(f"attempts must be at least 1, got {attempts}")
    if not db.is_file():
        raise StorageError(f"no run store at {db}")
    if out.exists() or out.is_symlink():
        raise StorageError(f"{out} exists; a snapshot is written to a new folder")
    if not out.parent.is_dir():
        raise StorageError(f"{out.parent} is not a folder; create it first")
    try:
        partial = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    except OSError as err:
        raise StorageError(f"cannot write in {out.parent}: {err}") from err
    try:
        _check_tables(db)
        last: Exception | None = None
        verified: dict[Path, tuple[int, str]] = {}
        for attempt in range(1, attempts + 1):
            give_up = skip_unresumable and attempt == attempts
            try:
                runs, n_ckpt, dropped, unresumable = _attempt(db, partial, verified, give_up)
            except (_LatestMoved, sqlite3.OperationalError) as err:
                last = err  # a busy or changing source: a later backup is newer and consistent
                if attempt < attempts:
                    time.sleep(retry_wait_s)
                continue
            size = sum(p.stat().st_size for p in partial.rglob("*") if p.is_file())
            try:
                _rename_noreplace(partial, out)
            except FileExistsError:
                raise StorageError(
                    f"{out} appeared while the snapshot was written; not replaced"
                ) from None
            _fsync(out.parent)
            return SnapshotResult(out, runs, n_ckpt, size, attempt, tuple(dropped),
                                  tuple(unresumable))
        if isinstance(last, sqlite3.OperationalError):
            raise StorageError(f"{db} cannot be backed up ({attempts} attempts): {last}")
        raise CheckpointError(
            f"no consistent snapshot of {db} in {attempts} attempts: {last}. If no run is "
            "writing to the store, that file is damaged or was deleted (`duo db check` lists "
            "every such file): restore it from a backup, or pass --skip-unresumable to copy "
            "that run's data without it"
        )
    except sqlite3.DatabaseError as err:
        raise StorageError(f"{db} cannot be backed up: {err}") from err
    except OSError as err:
        raise StorageError(f"snapshot of {db} to {out} failed: {err}") from err
    finally:
        if partial.exists():
            shutil.rmtree(partial, ignore_errors=True)
