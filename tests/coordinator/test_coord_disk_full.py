"""A full disk stops `duo run` with a clear message and a recorded status, and
nothing stored before is lost: ENOSPC injected in process (the checkpoint's
file write; SQLite's SQLITE_FULL on the store's writes), and a real small
file system (a tmpfs mounted for the test, where the process may mount one)
filled while the run goes on; `duo run` through Click's runner, then a
resume gives the data of an uninterrupted run."""

from __future__ import annotations

import builtins
import errno
import os
import sqlite3

import pytest
from sqlalchemy import event
from sqlalchemy.engine import Engine
from support.coord_support import assert_same_data
from typer.testing import CliRunner

import coordinator.checkpoint as checkpoint
from coordinator.cli import app
from coordinator.config import load_config
from coordinator.loop import DiskReserve, resume_run, start_run
from coordinator.progress import RunProgress
from coordinator.read_api import evaluation_arrays, get_run, list_runs

pytestmark = pytest.mark.timeout(120)

CONFIG = """
name = "full"
seed = 4
torch_threads = 1
[objective]
kind = "benchmark"
name = "ackley"
dim = 4
[optimizer]
method = "cma"
[budget]
iterations = 2
evals_per_iteration = 8
initial_evals = 8
[dispatch]
backend = "inprocess"
batch_size = 2
"""


def _config_file(folder):
    path = folder / "full.toml"
    path.write_text(CONFIG)
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run."""
    root = tmp_path_factory.mktemp("ref")
    cfg = load_config(_config_file(root), overrides=[f"run_dir={str(root)!r}"])
    result = start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True))
    return root, result.run_id


def _duo_run(tmp_path):
    root = tmp_path / "runs"
    out = CliRunner().invoke(app, ["run", "--config", str(_config_file(tmp_path)),
                                   "--run-dir", str(root), "--quiet"])
    return root, out


def _stored(root, run_id):
    a = evaluation_arrays(root, run_id)
    return {(int(i), int(c)): (s, y) for i, c, s, y in zip(a.iteration, a.candidate, a.status,
                                                         a.y, strict=True)}


def _check_kept_and_resume(root, run_id, reference):
    """Every finished evaluation stored before the full disk is the reference's,
    nothing is left behind (temporary checkpoint, disk reserve), and a resume
    finishes the run with exactly the reference's data."""
    got, ref = _stored(root, run_id), _stored(*reference)
    done = {k: v for k, v in got.items() if v[0] != "PENDING"}
    assert done and all(ref[k] == v for k, v in done.items())
    assert not list(root.rglob("*.tmp")) and not list(root.rglob(DiskReserve.NAME))
    resume_run(root, run_id, progress=RunProgress(16 + 8, quiet=True))
    assert get_run(root, run_id).status == "COMPLETE"
    assert_same_data(root, run_id, *reference)
    return done


def test_a_full_disk_at_a_checkpoint_marks_the_run_failed(tmp_path, monkeypatch, reference):
    """The disk fills while iteration 1's post-``tell`` checkpoint is written
    (ENOSPC after part of the file): `duo run` exits 1 with one line saying
    so (no traceback), the run is FAILED with the reason, iterations 0 and 1
    (16 evaluations) are kept, and the resume gives the reference's data.

    Failed on the code before this change: the OSError escaped as a
    traceback (exit 1, no "error: disk full" line; the run was FAILED with
    "OSError: [Errno 28] ...")."""
    writes = []

    def full_open(path, mode="r", *args, **kwargs):
        fh = builtins.open(path, mode, *args, **kwargs)
        if "w" in mode and str(path).endswith(".pt.tmp"):
            writes.append(path)
            if len(writes) == 4:  # it0 PROPOSED, it0 TOLD, it1 PROPOSED, it1 TOLD
                fh.write(b"\0" * 100)
                fh.close()
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return fh

    monkeypatch.setattr(checkpoint, "open", full_open, raising=False)
    root, out = _duo_run(tmp_path)
    monkeypatch.undo()
    (run,) = list_runs(root)
    assert out.exit_code == 1, out.output
    assert out.exception is None or isinstance(out.exception, SystemExit), repr(out.exception)
    assert out.output.startswith("error: disk full: writing checkpoint "
                                 f"{run.id}/checkpoints/it0001-told.pt failed: "
                                 "[Errno 28] No space left on device"), out.output
    assert f"Run {run.id} is marked FAILED" in out.output
    assert f"`duo run --resume {run.id}`" in out.output
    assert run.status == "FAILED" and run.error.startswith("disk full: writing checkpoint")
    done = _check_kept_and_resume(root, run.id, reference)
    assert len(done) == 16


class FullStore:
    """SQLITE_FULL for every write to an SQLite store under ``runs`` after its
    ``after``-th result write (an UPDATE of evaluations); with
    ``reserve_helps``, writes go through again once a disk reserve that was
    there when the disk filled has been removed (its space is free)."""

    def __init__(self, runs, after: int, reserve_helps: bool) -> None:
        self.runs, self.after, self.reserve_helps = runs, after, reserve_helps
        self.results, self.refused, self.reserve_when_full = 0, 0, None

    def _reserve(self) -> bool:
        return any(self.runs.rglob(DiskReserve.NAME))

    def __call__(self, conn, cursor, statement, parameters, context, executemany):
        verb = statement.lstrip().split(" ", 1)[0].upper()
        if statement.lstrip().upper().startswith("UPDATE EVALUATIONS"):
            self.results += 1
        if verb not in ("INSERT", "UPDATE", "DELETE") or self.results <= self.after:
            return
        if self.reserve_when_full is None:
            self.reserve_when_full = self._reserve()
        if self.reserve_helps and self.reserve_when_full and not self._reserve():
            return
        self.refused += 1
        raise sqlite3.OperationalError("database or disk is full")


@pytest.mark.parametrize("reserve_helps", [True, False])
def test_a_full_store_marks_the_run_interrupted_or_says_it_could_not(
    tmp_path, monkeypatch, reference, reserve_helps
):
    """The store fills up in iteration 1 (its 11th result write: 8 for the
    initial design, 2 for iteration 1's first batch): `duo run` exits 1 with
    one line. Where freeing the run's disk reserve (1 MiB) makes room, the
    run is INTERRUPTED with the reason; where nothing can be written, the
    line says the status could not be recorded, and the store still says
    RUNNING. Either way the 10 finished evaluations are kept and the resume
    gives the reference's data.

    Failed on the code before this change (no reserve): the run stayed
    RUNNING and the line was the store's error ("error: store ...:
    OperationalError: (sqlite3.OperationalError) database or disk is full
    [SQL: UPDATE ...]"), saying nothing of the run's status; and with the
    reserve's release removed (``_record_stop`` not freeing it before its
    second try) the first case said the status could not be recorded
    (RUNNING), not INTERRUPTED."""
    full = FullStore(tmp_path / "runs", after=10, reserve_helps=reserve_helps)
    event.listen(Engine, "before_cursor_execute", full)
    try:
        root, out = _duo_run(tmp_path)
    finally:
        event.remove(Engine, "before_cursor_execute", full)
    (run,) = list_runs(root)
    assert out.exit_code == 1, out.output
    assert full.refused >= 1
    assert out.output.startswith(f"error: disk full: the run store {root / 'duo.sqlite'} "
                                 "could not be written (database or disk is full)"), out.output
    assert f"`duo run --resume {run.id}`" in out.output
    if reserve_helps:
        assert f"Run {run.id} is marked INTERRUPTED" in out.output
        assert run.status == "INTERRUPTED" and run.error.startswith("disk full: the run store")
    else:
        assert "status could not be recorded either" in out.output
        assert f"the store still says RUNNING for run {run.id}" in out.output
        assert run.status == "RUNNING"
    assert full.reserve_when_full  # the run had its reserve when the disk filled
    done = _check_kept_and_resume(root, run.id, reference)
    assert len(done) == 10


# --- a real full file system: a small tmpfs, filled while the run goes on ---

#: the small file system's size: the store, the checkpoints and the 1 MiB
#: disk reserve fit with room to spare, until the test fills the rest
SMALL_FS = "8m"


@pytest.fixture
def small_fs(tmp_path):
    """A folder on a tmpfs of :data:`SMALL_FS`, mounted for the test (skipped
    where this process may not mount one: it needs root or CAP_SYS_ADMIN)."""
    import subprocess

    folder = tmp_path / "small"
    folder.mkdir()
    try:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={SMALL_FS}", "tmpfs",
                                  str(folder)], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"cannot mount a small tmpfs to fill for real here: {err}")
    if mounted.returncode != 0:
        pytest.skip("cannot mount a small tmpfs to fill for real here (needs root or "
                    f"CAP_SYS_ADMIN): {mounted.stderr.strip() or mounted.returncode}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True, timeout=30)


def _fill(folder, stop) -> int:
    """Write ``folder/filler`` until the file system says it is full (or
    ``stop``); the bytes written."""
    written, block = 0, b"\0" * 65536
    with open(folder / "filler", "wb", buffering=0) as fh:
        while not stop.is_set():
            try:
                written += fh.write(block)
            except OSError as err:
                assert err.errno in (errno.ENOSPC, errno.EDQUOT), err
                return written
    return written


def test_a_really_full_file_system_stops_the_run_cleanly(tmp_path, small_fs, reference):
    """The run's folder on a real 8 MiB tmpfs (mounted for the test; skipped
    where it cannot be), its objective slowed to 0.2 s per evaluation: once
    iteration 1 has a stored result, the test fills the file system to its
    last byte. The kernel's own ENOSPC (or SQLite's SQLITE_FULL) reaches the
    run: `duo run` exits 1 with one "error: disk full" line, the run is
    marked FAILED or INTERRUPTED (its disk reserve freed to record that), no
    temporary checkpoint or reserve is left, every finished evaluation is
    the reference's; with the filler removed, the resume gives the
    reference's data.

    Measured: the filler took 6.6 MiB; SQLite's write failed first
    (SQLITE_FULL), the run was marked INTERRUPTED; 6 s for the test.

    Failed with the disk reserve never made (``DiskReserve.make`` a no-op):
    the status could not be recorded and the store still said RUNNING."""
    import sqlite3
    import threading

    slow = tmp_path / "slow.toml"
    slow.write_text(CONFIG.replace('dim = 4\n', 'dim = 4\ndelay_s = 0.2\n'))
    root = small_fs / "runs"
    stop, filled = threading.Event(), []

    def fill_when_iteration_1_has_a_result() -> None:
        db = root / "duo.sqlite"
        while not stop.is_set():
            try:
                with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
                    if conn.execute("SELECT 1 FROM evaluations WHERE iteration = 1 "
                                    "AND status = 'COMPLETE'").fetchall():
                        filled.append(_fill(small_fs, stop))
                        return
            except sqlite3.OperationalError:
                pass
            stop.wait(0.02)

    filler = threading.Thread(target=fill_when_iteration_1_has_a_result, daemon=True)
    filler.start()
    try:
        out = CliRunner().invoke(app, ["run", "--config", str(slow), "--run-dir", str(root),
                                       "--quiet"])
    finally:
        stop.set()
        filler.join(30)
    (run,) = list_runs(root)
    print(f"filled with {filled[0] / 2**20:.1f} MiB; exit {out.exit_code}: {out.output!r}; "
          f"stored: {run.status} {run.error!r}")
    assert filled, "the run ended before iteration 1 had a result"
    assert out.exit_code == 1, out.output
    assert out.exception is None or isinstance(out.exception, SystemExit), repr(out.exception)
    assert out.output.startswith("error: disk full: "), out.output
    assert run.status in ("FAILED", "INTERRUPTED"), (run.status, run.error)
    assert f"Run {run.id} is marked {run.status}" in out.output
    assert run.error.startswith("disk full: ")
    (small_fs / "filler").unlink()
    done = _check_kept_and_resume(root, run.id, reference)
    assert len(done) >= 9  # the initial design and iteration 1's first result
