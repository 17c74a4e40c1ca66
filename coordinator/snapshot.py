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
records), so the backup never names a file that is not there yet. Between
the backup and the copy the running coordinator may prune its older
checkpoints (``checkpoint.keep_last``): an older one found gone or changed
is marked deleted in the copy, which is what the pruning commits a moment
later; nothing reads it. Only a run's *latest* checkpoint is what a resume
loads: if that one is gone or changed the attempt starts again from a new
backup (files already copied and still recorded are kept).

The snapshot is written to a private hidden folder beside ``out`` and
renamed to ``out`` when complete (files and folders fsynced first), so
``out`` is absent or whole, and two snapshots never write into each other's
folder. The snapshot is itself a run folder: ``duo run --resume RUN
--run-dir OUT`` resumes from it, at any path, on any machine with the same
code.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import sqlite3
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from coordinator.checkpoint import CheckpointError, checkpoint_relpath
from coordinator.store import StorageError
from coordinator.store.records import TOLD
from coordinator.store.store import DB_NAME, store_path

#: files of a run folder copied besides its checkpoints (a resume reads versions.json)
RUN_FILES = ("config.json", "versions.json")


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
        unresumable: runs whose latest checkpoint could not be copied, kept
            with their data but not resumable (only with ``skip_unresumable``).
    """

    out: Path
    runs: int
    checkpoints: int
    bytes: int
    attempts: int
    dropped: tuple[str, ...] = field(default=())
    unresumable: tuple[str, ...] = field(default=())


class _LatestMoved(Exception):
    """A run's latest checkpoint, as the backup records it, is gone or changed."""

    def __init__(self, run_id: str, why: str) -> None:
        super().__init__(f"run {run_id}: {why}")
        self.run_id = run_id


def _ro_uri(db: Path) -> str:
    return f"{db.resolve().as_uri()}?mode=ro"  # percent-encoded: '?', '#', '%' in names


def online_copy(db: Path, dest: Path, busy_timeout_s: float = 30.0) -> None:
    """SQLite's online backup of ``db`` into the new file ``dest``: a
    consistent copy even while another process writes (a plain file copy of a
    live WAL database can tear it).

    Raises:
        sqlite3.DatabaseError: the source is unreadable or busy for longer than
            ``busy_timeout_s``; ``dest`` may be partly written.
    """
    with contextlib.closing(sqlite3.connect(_ro_uri(db), uri=True, timeout=busy_timeout_s)) as src:
        with contextlib.closing(sqlite3.connect(dest)) as dst:
            src.backup(dst)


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


def _records(db: Path) -> tuple[list[str], dict[str, list[tuple]]]:
    """Run ids and, per run, checkpoint rows (iteration, phase, path, sha256,
    size, deleted) in resume order (plain SQL on columns every schema
    revision has)."""
    try:
        with contextlib.closing(sqlite3.connect(db)) as conn:
            runs = [r[0] for r in conn.execute("SELECT id FROM runs ORDER BY created_at, id")]
            rows = conn.execute(
                "SELECT run_id, iteration, phase, path, sha256, size_bytes, deleted "
                "FROM checkpoints"
            ).fetchall()
    except sqlite3.DatabaseError as err:
        raise StorageError(f"not a duo run store ({err})") from None
    per_run: dict[str, list[tuple]] = {run: [] for run in runs}
    for run_id, *rest in rows:
        per_run.setdefault(run_id, []).append(tuple(rest))
    for recs in per_run.values():
        recs.sort(key=lambda r: (r[0], r[1] == TOLD))
    return runs, per_run


def _copy_checkpoint(src_root: Path, partial: Path, run_id: str, rec: tuple) -> str | None:
    """Copy one recorded checkpoint into the snapshot and verify it; None when
    done, else why it cannot be (gone, or not what the store recorded)."""
    iteration, phase, rel, sha, size, _ = rec
    if rel != checkpoint_relpath(run_id, iteration, phase):
        raise StorageError(f"run {run_id}: checkpoint path {rel!r} is not the coordinator's")
    dst = partial / rel
    if dst.is_file() and _sha256(dst) == (size, sha):
        return None  # copied by an earlier attempt, still what the store records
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
    return None


def _attempt(
    db: Path, partial: Path, skip_unresumable: bool
) -> tuple[int, int, list[str], list[str]]:
    """One backup and the copy of what it records: (runs, checkpoints, dropped,
    unresumable). Raises _LatestMoved or sqlite3.OperationalError (retry)."""
    snap_db = partial / DB_NAME
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(f"{snap_db}{suffix}").unlink(missing_ok=True)
    online_copy(db, snap_db)
    runs, per_run = _records(snap_db)
    src_root = db.parent
    dropped: list[str] = []
    unresumable: list[str] = []
    dead: list[tuple[str, int, str]] = []  # (run, iteration, phase) to mark deleted in the copy
    keep: set[Path] = set()
    for run_id in runs:
        folder = partial / run_id
        folder.mkdir(exist_ok=True)
        for name in RUN_FILES:
            if (src_root / run_id / name).is_file():
                shutil.copyfile(src_root / run_id / name, folder / name)
                _fsync(folder / name)
        recs = per_run.get(run_id, [])
        for i, rec in enumerate(recs):
            if rec[5]:  # deleted in the backup: neither copied nor read
                continue
            why = _copy_checkpoint(src_root, partial, run_id, rec)
            if why is None:
                keep.add(partial / rec[2])
            elif i < len(recs) - 1:
                dropped.append(rec[2])
                dead.append((run_id, rec[0], rec[1]))
            elif skip_unresumable:
                unresumable.append(run_id)
                dead.append((run_id, rec[0], rec[1]))
            else:
                raise _LatestMoved(run_id, f"latest checkpoint {why}")
    for stray in partial.glob("*/checkpoints/*"):
        if stray not in keep:
            stray.unlink()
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
    return len(runs), len(keep), dropped, unresumable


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
        skip_unresumable: keep going when a run's latest checkpoint stays gone
            or altered (that run's data is copied, it is listed in
            ``unresumable`` and cannot be resumed from the snapshot); by
            default that refuses the whole snapshot.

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
        last: Exception | None = None
        for attempt in range(1, attempts + 1):
            try:
                runs, n_ckpt, dropped, unresumable = _attempt(db, partial, skip_unresumable)
            except (_LatestMoved, sqlite3.OperationalError) as err:
                last = err  # a busy or changing source: a later backup is newer and consistent
                if attempt < attempts:
                    time.sleep(retry_wait_s)
                continue
            size = sum(p.stat().st_size for p in partial.rglob("*") if p.is_file())
            if out.exists() or out.is_symlink():
                raise StorageError(f"{out} appeared while the snapshot was written; not replaced")
            os.rename(partial, out)
            _fsync(out.parent)
            return SnapshotResult(out, runs, n_ckpt, size, attempt, tuple(dropped),
                                  tuple(unresumable))
        if isinstance(last, sqlite3.OperationalError):
            raise StorageError(f"{db} cannot be backed up ({attempts} attempts): {last}")
        raise CheckpointError(
            f"no consistent snapshot of {db} in {attempts} attempts: {last}. If no run is "
            "writing to the store, it is damaged: `duo db check` it, restore the file, or "
            "pass --skip-unresumable to copy that run's data without its checkpoints"
        )
    except sqlite3.DatabaseError as err:
        raise StorageError(f"{db} cannot be backed up: {err}") from err
    except OSError as err:
        raise StorageError(f"snapshot of {db} to {out} failed: {err}") from err
    finally:
        if partial.exists():
            shutil.rmtree(partial, ignore_errors=True)
