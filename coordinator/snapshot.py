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
A checkpoint pruned or rewritten between the two steps (the running
coordinator keeps ``checkpoint.keep_last`` files) makes the attempt start
again from a new backup; after ``attempts`` tries the snapshot fails and
leaves nothing under the output's name.

The snapshot is itself a run folder: ``duo run --resume RUN --run-dir OUT``
resumes from it, at any path, on any machine with the same code.
"""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

from coordinator.checkpoint import CheckpointError
from coordinator.store import StorageError, Store
from coordinator.store.store import DB_NAME, store_path

#: files of a run folder a resume reads besides its checkpoints
RUN_FILES = ("config.json", "versions.json")
#: marks a half-written snapshot folder as this module's, so a later call may remove it
PARTIAL_MARK = ".duo-snapshot-partial"


@dataclass(frozen=True)
class SnapshotResult:
    """What a snapshot holds.

    Attributes:
        out: the snapshot folder (a run folder: ``OUT/duo.sqlite`` and run folders).
        runs: runs in the snapshot.
        checkpoints: checkpoint files copied and verified.
        bytes: total size of the files written [bytes].
        attempts: backups taken until one's checkpoints were all copied (1 when
            nothing changed under it).
    """

    out: Path
    runs: int
    checkpoints: int
    bytes: int
    attempts: int


class _Moved(Exception):
    """A checkpoint the backup records changed or vanished before it was copied."""


def online_copy(db: Path, dest: Path, busy_timeout_s: float = 30.0) -> None:
    """SQLite's online backup of ``db`` into the new file ``dest``: a
    consistent copy even while another process writes (a plain file copy of a
    live WAL database can tear it).

    Raises:
        sqlite3.DatabaseError: the source is unreadable or busy for longer than
            ``busy_timeout_s``; ``dest`` may be partly written.
    """
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=busy_timeout_s) as src:
        dst = sqlite3.connect(dest)
        try:
            src.backup(dst)
        finally:
            dst.close()
    src.close()


def _file_sha256(path: Path) -> tuple[int, str]:
    h = hashlib.sha256()
    size = 0
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
            size += len(block)
    return size, h.hexdigest()


def _copy_runs(src_root: Path, partial: Path) -> tuple[int, int, int]:
    """Copy every run folder's JSON files and live checkpoints that the backup
    at ``partial`` records; (runs, checkpoints, bytes). Raises _Moved."""
    n_ckpt = n_bytes = 0
    with Store(partial, readonly=True) as copy:
        runs = copy.list_runs()
        records = {run.id: copy.checkpoints(run.id) for run in runs}
    for run in runs:
        folder = partial / run.id
        folder.mkdir(parents=True, exist_ok=True)
        for name in RUN_FILES:
            src = src_root / run.id / name
            if src.is_file():
                shutil.copy2(src, folder / name)
                n_bytes += (folder / name).stat().st_size
        for rec in records[run.id]:
            src, dst = src_root / rec.path, partial / rec.path
            dst.parent.mkdir(parents=True, exist_ok=True)
            try:
                shutil.copy2(src, dst)
            except FileNotFoundError:
                raise _Moved(f"{rec.path} is gone (pruned since the backup)") from None
            size, digest = _file_sha256(dst)
            if size != rec.size_bytes or digest != rec.sha256:
                raise _Moved(
                    f"{rec.path}: {size} bytes with SHA-256 {digest[:12]}…, the store "
                    f"recorded {rec.size_bytes} bytes, {rec.sha256[:12]}…"
                )
            n_ckpt += 1
            n_bytes += size
    return len(runs), n_ckpt, n_bytes


def snapshot_store(
    run_dir: Path | str, out: Path | str, attempts: int = 3, retry_wait_s: float = 1.0
) -> SnapshotResult:
    """Write a resumable, verified copy of the store at ``run_dir`` to the new folder ``out``.

    Args:
        run_dir: a run folder (holding ``duo.sqlite``) or the ``.sqlite`` file.
        out: the snapshot folder to create; it must not exist. Written as
            ``OUT.partial`` and renamed when complete, so ``out`` is either
            absent or whole.
        attempts: backups to try when checkpoints change under the copy.
        retry_wait_s: pause between attempts [s].

    Raises:
        StorageError: no store at ``run_dir``, ``out`` exists, the database
            cannot be read, or a file cannot be written.
        CheckpointError: after ``attempts`` tries a recorded checkpoint is
            still missing or does not match its record (the source store is
            damaged: ``duo db check`` and the message name the file).
    """
    db = store_path(run_dir)
    out = Path(out)
    if attempts < 1:
        raise ValueError(f"attempts must be at least 1, got {attempts}")
    if not db.is_file():
        raise StorageError(f"no run store at {db}")
    if out.exists():
        raise StorageError(f"{out} exists; a snapshot is written to a new folder")
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        if not (partial / PARTIAL_MARK).is_file():
            raise StorageError(f"{partial} exists and is not a snapshot in progress; move it away")
        shutil.rmtree(partial)
    last: Exception | None = None
    try:
        for attempt in range(1, attempts + 1):
            shutil.rmtree(partial, ignore_errors=True)
            partial.mkdir(parents=True)
            (partial / PARTIAL_MARK).touch()
            try:
                online_copy(db, partial / DB_NAME)
                runs, n_ckpt, n_bytes = _copy_runs(db.parent, partial)
            except (_Moved, sqlite3.OperationalError) as err:
                # a busy or changing source: a later backup sees a newer, consistent state
                last = err
                if attempt < attempts:
                    time.sleep(retry_wait_s)
                continue
            except sqlite3.DatabaseError as err:
                raise StorageError(f"{db} cannot be backed up: {err}") from err
            n_bytes += (partial / DB_NAME).stat().st_size
            (partial / PARTIAL_MARK).unlink()
            partial.rename(out)
            return SnapshotResult(out, runs, n_ckpt, n_bytes, attempt)
    except OSError as err:
        shutil.rmtree(partial, ignore_errors=True)
        raise StorageError(f"snapshot to {out} failed: {err}") from err
    shutil.rmtree(partial, ignore_errors=True)
    if isinstance(last, sqlite3.OperationalError):
        raise StorageError(f"{db} cannot be backed up ({attempts} attempts): {last}")
    raise CheckpointError(
        f"no consistent snapshot of {db} in {attempts} attempts: {last}. If no run is "
        "writing to the store, it is damaged: run `duo db check` on it"
    )
