"""``duo db snapshot``: a copy of a live store that resumes, anywhere, to the
uninterrupted run's data (real CLI, real SQLite, a run writing while the
snapshot is taken)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys

import pytest
from support.coord_support import subprocess_env
from support.kill_resume import (
    assert_identical,
    duo_cli,
    reference_arrays,
    resume,
    wait_for,
    write_config,
)

from coordinator import snapshot as snap
from coordinator.checkpoint import CheckpointError, load_checkpoint
from coordinator.config import load_config
from coordinator.loop import start_run
from coordinator.progress import RunProgress
from coordinator.read_api import list_runs, run_progress
from coordinator.store import StorageError, Store


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return reference_arrays(tmp_path_factory.mktemp("ref"))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished small run's folder (in-process) and its run id."""
    root = tmp_path_factory.mktemp("finished")
    cfg = load_config(write_config(root, "inprocess", 0.0), overrides=[f"run_dir={str(root)!r}"])
    result = start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True))
    return root, result.run_id


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *args], env=subprocess_env(),
                          capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(300)
def test_a_snapshot_taken_while_the_run_writes_resumes_elsewhere_to_the_same_data(
    tmp_path, reference
):
    cfg = write_config(tmp_path, "inprocess", 0.1)
    src = tmp_path / "runs"
    db = src / "duo.sqlite"
    proc = duo_cli("run", "--config", str(cfg), "--run-dir", str(src), "--quiet")
    try:
        # iteration 2 is being evaluated: some of its results are in, some are not
        wait_for(
            proc,
            db,
            "SELECT 1 FROM evaluations WHERE iteration = 2 GROUP BY iteration "
            "HAVING SUM(status = 'PENDING') > 0 AND SUM(status = 'COMPLETE') > 0",
        )
        res = snap.snapshot_store(src, tmp_path / "snap")
        assert proc.poll() is None  # taken while the coordinator was still writing
    finally:
        proc.kill()
        proc.wait(30)
    assert res.runs == 1 and res.checkpoints > 0
    shutil.rmtree(src)  # the machine is gone: only the snapshot is left
    moved = tmp_path / "elsewhere" / "restored"
    moved.parent.mkdir()
    shutil.move(str(tmp_path / "snap"), moved)
    (run,) = list_runs(moved)
    p = run_progress(moved, run.id)
    # the snapshot holds the run's work mid-iteration; the resume continues it
    assert run.status != "COMPLETE" and p.current_iteration == 2
    assert 24 < p.evals_done < 36
    assert not (moved / run.id / "coordinator.lock").exists()
    resume(moved, run.id)
    assert_identical(moved, run.id, reference)


def test_every_live_checkpoint_is_copied_and_verifies(finished, tmp_path):
    root, run_id = finished
    res = snap.snapshot_store(root, tmp_path / "s")
    with Store(root, readonly=True) as a, Store(tmp_path / "s", readonly=True) as b:
        recs = b.checkpoints(run_id)
        assert [(c.iteration, c.phase) for c in recs] == [
            (c.iteration, c.phase) for c in a.checkpoints(run_id)
        ]
        assert len(recs) == res.checkpoints > 0 and res.runs == 1 and res.attempts == 1
        for rec in recs:
            load_checkpoint(b.root, rec)  # size, SHA-256 and content check
    for name in snap.RUN_FILES:
        assert (tmp_path / "s" / run_id / name).read_bytes() == (root / run_id / name).read_bytes()
    assert not (tmp_path / "s.partial").exists()
    assert not (tmp_path / "s" / snap.PARTIAL_MARK).exists()


def test_a_checkpoint_pruned_during_the_copy_is_retried_from_a_new_backup(
    finished, tmp_path, monkeypatch
):
    root, run_id = finished
    work = tmp_path / "src"
    shutil.copytree(root, work)
    real = snap.online_copy
    calls = []

    def backup_then_prune(db, dest, busy_timeout_s=30.0):
        real(db, dest, busy_timeout_s)
        calls.append(dest)
        if len(calls) == 1:  # what the coordinator's keep_last pruning does, after the backup
            with Store(work) as s:
                oldest = s.checkpoints(run_id)[0]
                s.mark_checkpoints_deleted(run_id, [(oldest.iteration, oldest.phase)])
            (work / oldest.path).unlink()

    monkeypatch.setattr(snap, "online_copy", backup_then_prune)
    res = snap.snapshot_store(work, tmp_path / "s", retry_wait_s=0.0)
    assert res.attempts == 2 and len(calls) == 2
    with Store(work, readonly=True) as a, Store(tmp_path / "s", readonly=True) as b:
        assert len(b.checkpoints(run_id)) == len(a.checkpoints(run_id)) == res.checkpoints
        for rec in b.checkpoints(run_id):
            load_checkpoint(b.root, rec)


def test_a_damaged_source_fails_and_leaves_nothing(finished, tmp_path):
    root, run_id = finished
    work = tmp_path / "src"
    shutil.copytree(root, work)
    with Store(work, readonly=True) as s:
        rec = s.latest_checkpoint(run_id)
    path = work / rec.path
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: same size, another SHA-256
    path.write_bytes(bytes(data))
    assert hashlib.sha256(bytes(data)).hexdigest() != rec.sha256
    with pytest.raises(CheckpointError, match=r"damaged.*duo db check"):
        snap.snapshot_store(work, tmp_path / "s", attempts=2, retry_wait_s=0.0)
    assert not (tmp_path / "s").exists() and not (tmp_path / "s.partial").exists()
    path.unlink()  # a missing checkpoint file: the same refusal
    with pytest.raises(CheckpointError, match="is gone"):
        snap.snapshot_store(work, tmp_path / "s", attempts=1)
    assert not (tmp_path / "s").exists()


def test_edges_refuse_clearly_and_touch_nothing(finished, tmp_path):
    root, _ = finished
    with pytest.raises(StorageError, match="no run store"):
        snap.snapshot_store(tmp_path / "empty", tmp_path / "s")
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("x")
    with pytest.raises(StorageError, match="exists"):
        snap.snapshot_store(root, tmp_path / "taken")
    assert (tmp_path / "taken" / "keep.txt").read_text() == "x"
    # a folder that happens to be named like a partial snapshot is not removed
    (tmp_path / "s.partial").mkdir()
    (tmp_path / "s.partial" / "mine.txt").write_text("y")
    with pytest.raises(StorageError, match="not a snapshot in progress"):
        snap.snapshot_store(root, tmp_path / "s")
    assert (tmp_path / "s.partial" / "mine.txt").read_text() == "y"
    # one left by an interrupted snapshot is
    shutil.rmtree(tmp_path / "s.partial")
    (tmp_path / "t.partial").mkdir()
    (tmp_path / "t.partial" / snap.PARTIAL_MARK).touch()
    assert snap.snapshot_store(root, tmp_path / "t").runs == 1
    assert not (tmp_path / "t.partial").exists()
    with pytest.raises(ValueError, match="attempts"):
        snap.snapshot_store(root, tmp_path / "u", attempts=0)


def test_the_cli_writes_a_snapshot_or_exits_1_with_the_reason(finished, tmp_path):
    root, run_id = finished
    r = _cli("db", "snapshot", str(root), str(tmp_path / "s"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 run(s)" in r.stdout and (tmp_path / "s" / run_id / "config.json").is_file()
    (tmp_path / "taken").mkdir()
    r = _cli("db", "snapshot", str(root), str(tmp_path / "taken"))
    assert r.returncode == 1 and "exists" in r.stderr
    r = _cli("db", "snapshot", str(tmp_path / "nothing"), str(tmp_path / "s"))
    assert r.returncode == 1 and "no store" in r.stderr
