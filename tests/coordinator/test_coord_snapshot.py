"""``duo db snapshot``: a copy of a live store that resumes, anywhere, to the
uninterrupted run's data (real CLI, real SQLite, a run writing while the
snapshot is taken), and every way a source or a destination can go wrong."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
import threading

import numpy as np
import pytest
from support.kill_resume import (
    assert_identical,
    duo_cli,
    resume,
    run_in_process,
    wait_for,
    write_config,
)
from typer.testing import CliRunner

from coordinator import snapshot as snap
from coordinator.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from coordinator.cli import app
from coordinator.read_api import evaluation_arrays, list_runs, run_progress
from coordinator.store import StorageError, Store


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """The uninterrupted small run (in-process): its folder, run id and data."""
    root = tmp_path_factory.mktemp("finished")
    run_id = run_in_process(root)
    return root, run_id, evaluation_arrays(root, run_id)


@pytest.fixture
def work(finished, tmp_path):
    """A private copy of the finished store to damage; (root, run id)."""
    root, run_id, _ = finished
    shutil.copytree(root, tmp_path / "src")
    return tmp_path / "src", run_id


def _cli(*args: str):
    """``duo ARGS`` in this process (the real typer app): exit_code and output."""
    return CliRunner().invoke(app, list(args), catch_exceptions=False)


def _only(folder, *names):
    """The folder holds exactly these entries (hidden partial folders included)."""
    return sorted(p.name for p in folder.iterdir()) == sorted(names)


def _all_load(root, run_id):
    with Store(root, readonly=True) as s:
        recs = s.checkpoints(run_id)
        for rec in recs:
            load_checkpoint(s.root, rec)  # size, SHA-256 and content check
    return recs


@pytest.mark.timeout(300)
def test_a_snapshot_taken_while_the_run_writes_resumes_elsewhere_to_the_same_data(
    tmp_path, finished
):
    *_, reference = finished
    # 0.3 s per evaluation: iteration 2's 12 evaluations take about 3.6 s
    cfg = write_config(tmp_path, "inprocess", 0.3)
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
    finally:
        proc.kill()
        proc.wait(30)
    assert res.runs == 1 and res.checkpoints > 0 and not res.unresumable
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
    root, run_id, _ = finished
    res = snap.snapshot_store(root, tmp_path / "s")
    recs = _all_load(tmp_path / "s", run_id)
    with Store(root, readonly=True) as a:
        assert [(c.iteration, c.phase) for c in recs] == [
            (c.iteration, c.phase) for c in a.checkpoints(run_id)
        ]
    assert len(recs) == res.checkpoints > 0 and res.runs == 1 and res.attempts == 1
    assert res.dropped == () and res.unresumable == ()
    for name in snap.RUN_FILES:
        assert (tmp_path / "s" / run_id / name).read_bytes() == (root / run_id / name).read_bytes()
    assert _only(tmp_path, "s")  # no partial folder left beside it
    assert not list((tmp_path / "s").rglob("*.lock"))


def _after_the_first_backup(monkeypatch, action):
    """Run ``action`` right after the snapshot's first database backup, as a
    writer would between the backup and the copy; returns the backups taken."""
    real = snap.online_copy
    calls = []

    def backup_then_act(db, dest, busy_timeout_s=30.0):
        real(db, dest, busy_timeout_s)
        calls.append(dest)
        if len(calls) == 1:
            action()

    monkeypatch.setattr(snap, "online_copy", backup_then_act)
    return calls


def _rewrite_latest(root, run_id):
    """A run's latest checkpoint file and its record change, as upgrade-checkpoints does."""
    with Store(root) as s:
        rec = s.latest_checkpoint(run_id)
        state = load_checkpoint(s.root, rec)
        state["rewritten"] = 1
        new = save_checkpoint(s.root, run_id, rec.iteration, rec.phase, "duo", state)
        assert new.sha256 != rec.sha256
        s.replace_checkpoint_digest(new)


def _count_copies(monkeypatch) -> list[str]:
    """The destinations of every file the snapshot copies, in order."""
    copied = []
    real_copy = snap.shutil.copyfile

    def counting_copy(src, dst, *a, **k):
        copied.append(str(dst))
        return real_copy(src, dst, *a, **k)

    monkeypatch.setattr(snap.shutil, "copyfile", counting_copy)
    return copied


def test_an_older_checkpoint_pruned_after_the_backup_is_marked_deleted_in_the_copy(
    work, tmp_path, monkeypatch
):
    root, run_id = work
    pruned = []

    def prune():  # what the coordinator's keep_last pruning does, after the backup
        with Store(root) as s:
            oldest = s.checkpoints(run_id)[0]
            s.mark_checkpoints_deleted(run_id, [(oldest.iteration, oldest.phase)])
        (root / oldest.path).unlink()
        pruned.append(oldest.path)

    _after_the_first_backup(monkeypatch, prune)
    res = snap.snapshot_store(root, tmp_path / "s", retry_wait_s=0.0)
    assert res.attempts == 1 and res.dropped == tuple(pruned)
    recs = _all_load(tmp_path / "s", run_id)  # the pruned one is no longer live there
    with Store(root, readonly=True) as a:
        assert [c.path for c in recs] == [c.path for c in a.checkpoints(run_id)]
    assert not (tmp_path / "s" / pruned[0]).exists()


def test_a_latest_checkpoint_rewritten_after_the_backup_is_retried_from_a_new_backup(
    work, tmp_path, monkeypatch
):
    root, run_id = work
    calls = _after_the_first_backup(monkeypatch, lambda: _rewrite_latest(root, run_id))
    copied = _count_copies(monkeypatch)
    # --skip-unresumable changes nothing here: only the last attempt gives up
    res = snap.snapshot_store(root, tmp_path / "s", retry_wait_s=0.0, skip_unresumable=True)
    assert res.attempts == 2 and len(calls) == 2 and res.dropped == () and res.unresumable == ()
    ckpts = [c for c in copied if "/checkpoints/" in c]
    # the first attempt stops at the changed latest file, before the older ones;
    # the second copies the new latest and each older file once
    assert len(ckpts) == len(set(ckpts)) + 1
    recs = _all_load(tmp_path / "s", run_id)
    assert load_checkpoint(tmp_path / "s", recs[-1])["rewritten"] == 1


def test_a_retry_keeps_what_it_copied_of_the_other_runs(work, tmp_path, monkeypatch):
    work, run_id = work
    second = run_in_process(work)
    with Store(work, readonly=True) as s:  # the one whose latest changes is copied second
        assert [r.id for r in s.list_runs()][-1] == second
        first_latest = s.latest_checkpoint(run_id).path
    _after_the_first_backup(monkeypatch, lambda: _rewrite_latest(work, second))
    copied = _count_copies(monkeypatch)
    res = snap.snapshot_store(work, tmp_path / "s", retry_wait_s=0.0)
    assert res.attempts == 2 and res.runs == 2
    assert sum(c.endswith(first_latest) for c in copied) == 1  # not copied again
    _all_load(tmp_path / "s", run_id)
    _all_load(tmp_path / "s", second)


def _flip_a_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: same size, another SHA-256
    path.write_bytes(bytes(data))


def test_a_damaged_latest_checkpoint_refuses_and_leaves_nothing(work, tmp_path):
    root, run_id = work
    with Store(root, readonly=True) as s:
        rec = s.latest_checkpoint(run_id)
    _flip_a_byte(root / rec.path)
    with pytest.raises(CheckpointError, match=rf"{run_id}: latest checkpoint .*SHA-256.*damaged"):
        snap.snapshot_store(root, tmp_path / "s", attempts=2, retry_wait_s=0.0)
    assert _only(tmp_path, "src")
    (root / rec.path).unlink()  # a missing file: the same refusal
    with pytest.raises(CheckpointError, match="is gone"):
        snap.snapshot_store(root, tmp_path / "s", attempts=1)
    assert _only(tmp_path, "src")
    # on request the run's data is kept without it, flagged, and not resumable
    res = snap.snapshot_store(root, tmp_path / "s", attempts=1, skip_unresumable=True)
    assert res.unresumable == (run_id,)
    assert len(evaluation_arrays(tmp_path / "s", run_id).y) == 36
    db = tmp_path / "s" / "duo.sqlite"
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    r = _cli("run", "--resume", run_id, "--run-dir", str(tmp_path / "s"), "--extend-to", "3",
             "--quiet")
    assert r.exit_code == 1 and "marked deleted" in r.output and "duo db snapshot" in r.output
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before  # refused, nothing written
    # and a snapshot of that snapshot says so without being asked
    again = snap.snapshot_store(tmp_path / "s", tmp_path / "s2", attempts=1)
    assert again.unresumable == (run_id,)


def test_a_damaged_older_checkpoint_is_dropped_and_named(work, tmp_path):
    root, run_id = work
    with Store(root, readonly=True) as s:
        oldest = s.checkpoints(run_id)[0]
    _flip_a_byte(root / oldest.path)
    res = snap.snapshot_store(root, tmp_path / "s", attempts=1)
    assert res.dropped == (oldest.path,) and res.unresumable == ()
    assert oldest.path not in [c.path for c in _all_load(tmp_path / "s", run_id)]


def test_edges_refuse_clearly_and_touch_nothing(finished, tmp_path):
    root, *_ = finished
    with pytest.raises(StorageError, match="no run store"):
        snap.snapshot_store(tmp_path / "empty", tmp_path / "s")
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("x")
    with pytest.raises(StorageError, match="exists"):
        snap.snapshot_store(root, tmp_path / "taken")
    assert (tmp_path / "taken" / "keep.txt").read_text() == "x"
    with pytest.raises(StorageError, match="create it first"):
        snap.snapshot_store(root, tmp_path / "no" / "such" / "s")
    with pytest.raises(ValueError, match="attempts"):
        snap.snapshot_store(root, tmp_path / "u", attempts=0)
    other = tmp_path / "other"
    other.mkdir()
    with sqlite3.connect(other / "duo.sqlite") as c:
        c.execute("CREATE TABLE t (x)")
    with pytest.raises(StorageError, match="not a duo run store"):
        snap.snapshot_store(other, tmp_path / "s")
    assert _only(tmp_path, "taken", "other")


@pytest.mark.parametrize(
    "sql",
    [
        "UPDATE runs SET id = '../evil'",  # a run id that is a path
        "UPDATE checkpoints SET phase = '/../../x' WHERE id = (SELECT max(id) FROM checkpoints)",
        "UPDATE checkpoints SET path = '../../x.pt' WHERE id = (SELECT max(id) FROM checkpoints)",
        "UPDATE checkpoints SET iteration = 'one' WHERE id = (SELECT max(id) FROM checkpoints)",
    ],
)
def test_rows_that_are_not_the_coordinators_are_refused(work, tmp_path, sql):
    root, _ = work
    with sqlite3.connect(root / "duo.sqlite") as c:
        c.execute("PRAGMA foreign_keys = OFF")
        c.execute(sql)
    with pytest.raises(StorageError, match="not the coordinator's"):
        snap.snapshot_store(root, tmp_path / "s")
    assert _only(tmp_path, "src")  # nothing written beside the snapshot either


def test_a_snapshot_inside_the_store_folder_copies_the_runs_only(work):
    root, run_id = work
    first = snap.snapshot_store(root, root / "snap-1")
    second = snap.snapshot_store(root, root / "snap-2")  # the first one is not copied into it
    assert first.runs == second.runs == 1 and second.checkpoints == first.checkpoints
    assert sorted(p.name for p in (root / "snap-2").iterdir()) == ["duo.sqlite", run_id]
    _all_load(root / "snap-2", run_id)


def test_two_snapshots_to_one_name_never_mix(finished, tmp_path, monkeypatch):
    root, run_id, reference = finished
    results, errors = [], []
    first_is_copying = threading.Event()
    real = snap._copy_checkpoint

    both_in = threading.Event()

    def slow_copy(*args):  # the first snapshot is mid-copy when the second starts
        first_is_copying.set()
        both_in.wait(30)
        return real(*args)

    monkeypatch.setattr(snap, "_copy_checkpoint", slow_copy)
    folders = []
    real_attempt = snap._attempt

    def spy(db, partial, *rest):
        folders.append(partial)
        if len(folders) == 2:
            both_in.set()
        return real_attempt(db, partial, *rest)

    monkeypatch.setattr(snap, "_attempt", spy)

    def take(wait: bool):
        if wait:
            first_is_copying.wait(30)
        try:
            results.append(snap.snapshot_store(root, tmp_path / "s"))
        except StorageError as err:
            errors.append(err)

    threads = [threading.Thread(target=take, args=(w,)) for w in (False, True)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(results) == 1 and len(errors) == 1
    # each wrote into a folder of its own, so neither could remove or rename the other's
    assert len(folders) == 2 and folders[0] != folders[1]
    assert len(_all_load(tmp_path / "s", run_id)) == results[0].checkpoints
    with sqlite3.connect(tmp_path / "s" / "duo.sqlite") as c:
        assert c.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    got = evaluation_arrays(tmp_path / "s", run_id)
    for name in ("iteration", "candidate", "controls", "y"):
        np.testing.assert_array_equal(getattr(got, name), getattr(reference, name))
    assert _only(tmp_path, "s")


def test_the_cli_writes_a_snapshot_or_exits_1_with_the_reason(work, tmp_path):
    root, run_id = work
    r = _cli("db", "snapshot", str(root), str(tmp_path / "s"))
    assert r.exit_code == 0, r.output
    assert "1 run(s)" in r.output and (tmp_path / "s" / run_id / "config.json").is_file()
    r = _cli("db", "snapshot", str(root), str(tmp_path / "s"))
    assert r.exit_code == 1 and "exists" in r.output
    r = _cli("db", "snapshot", str(tmp_path / "nothing"), str(tmp_path / "t"))
    assert r.exit_code == 1 and "no store" in r.output
    with Store(root, readonly=True) as s:
        (root / s.latest_checkpoint(run_id).path).unlink()
    r = _cli("db", "snapshot", str(root), str(tmp_path / "t"))
    assert r.exit_code == 1 and "--skip-unresumable" in r.output
    r = _cli("db", "snapshot", str(root), str(tmp_path / "t"), "--skip-unresumable")
    assert r.exit_code == 3 and f"run {run_id} copied without a usable latest" in r.output
    assert (tmp_path / "t" / "duo.sqlite").is_file()


def test_db_check_verifies_every_live_checkpoint_against_its_record(work, tmp_path):
    root, run_id = work
    r = _cli("db", "check", str(root))
    with Store(root, readonly=True) as s:
        recs = s.checkpoints(run_id)
    assert r.exit_code == 0 and f"{len(recs)} checkpoint(s) match their records" in r.output
    _flip_a_byte(root / recs[0].path)
    r = _cli("db", "check", str(root))
    assert r.exit_code == 1 and "SHA-256" in r.output
    assert f"checkpoint {recs[0].path} is" in r.output
    (root / recs[-1].path).unlink()
    r = _cli("db", "check", str(root / "duo.sqlite"))
    assert r.exit_code == 1 and "2 checkpoint problem(s)" in r.output
    assert f"checkpoint {recs[-1].path} is missing" in r.output
    # a database file apart from its folders: its checkpoints cannot be looked for
    shutil.copyfile(root / "duo.sqlite", tmp_path / "copy.sqlite")
    r = _cli("db", "check", str(tmp_path / "copy.sqlite"))
    assert r.exit_code == 0 and "checkpoints not checked" in r.output


@pytest.mark.parametrize("libc", ["renameat2", "no renameat2 (the fallback check)"])
def test_the_final_rename_never_replaces_a_folder_that_appeared(tmp_path, monkeypatch, libc):
    if libc != "renameat2":
        def no_libc(*_a, **_k):
            raise OSError("no libc")

        monkeypatch.setattr(snap.ctypes, "CDLL", no_libc)
    (tmp_path / "done").mkdir()
    (tmp_path / "done" / "f").write_text("x")
    (tmp_path / "out").mkdir()  # empty: POSIX rename would silently replace it
    with pytest.raises(FileExistsError):
        snap._rename_noreplace(tmp_path / "done", tmp_path / "out")
    assert (tmp_path / "done" / "f").read_text() == "x" and not list((tmp_path / "out").iterdir())
    snap._rename_noreplace(tmp_path / "done", tmp_path / "new")
    assert (tmp_path / "new" / "f").read_text() == "x" and not (tmp_path / "done").exists()
