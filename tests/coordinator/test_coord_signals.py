"""Real coordinator processes (`duo run`) stopped by signals: SIGKILL reads
STALE by the heartbeat counter; SIGTERM and SIGINT mark the run INTERRUPTED
and `duo run --resume` finishes it with the data of an uninterrupted run."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.coord_support import assert_same_data, subprocess_env
from support.kill_resume import write_config

from coordinator.config import load_config
from coordinator.loop import LivenessWatch, liveness, resume_run, start_run
from coordinator.progress import RunProgress
from coordinator.read_api import get_run, list_runs

CONFIG = """
name = "sig"
seed = 5
torch_threads = 1
[objective]
kind = "benchmark"
name = "ackley"
dim = 4
delay_s = {delay}
[optimizer]
method = "cma"
[budget]
iterations = 2
evals_per_iteration = 8
initial_evals = 8
[dispatch]
backend = "{backend}"
num_workers = 2
local_num_cpus = 2
batch_size = 2
"""


def _write(folder: Path, backend: str, delay: float) -> Path:
    return write_config(folder, backend, delay, CONFIG)


def _sigint_default() -> None:
    # a child inheriting an ignored SIGINT (some test runners ignore it) would
    # keep ignoring it: Python installs its KeyboardInterrupt handler only over
    # the default disposition
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _duo(*args: str, heartbeat_s: float | None = None) -> subprocess.Popen:
    env = subprocess_env()
    if heartbeat_s is not None:
        env["DUO_HEARTBEAT_S"] = str(heartbeat_s)
    return subprocess.Popen([sys.executable, "-m", "coordinator.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_sigint_default)


def _wait_for(proc: subprocess.Popen, db: Path, sql: str, timeout_s: float = 240.0) -> None:
    """Until ``sql`` returns a row (generous: a loaded 2-core machine starts
    Python, torch and Ray slowly; the test only needs the point reached)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended before the signal point:\n{proc.stdout.read()}")
        try:
            with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
                if conn.execute(sql).fetchall():
                    return
        except sqlite3.OperationalError:
            pass
        time.sleep(0.05)
    proc.kill()
    pytest.fail("signal point not reached in time")


DISPATCHING_1 = ("SELECT 1 FROM evaluations WHERE iteration = 1 GROUP BY iteration "
                 "HAVING SUM(status = 'PENDING') > 0 AND SUM(status = 'COMPLETE') > 0")


@pytest.mark.timeout(400)
def test_a_sigkilled_coordinator_reads_stale_by_its_counter(tmp_path):
    """A real `duo run` (heartbeat every 0.5 s) is SIGKILLed mid-dispatch: a
    watching reader sees its counter advance while it lives and STALE within
    5 beats (plus polling slack) after. No SQL backdating. Failed with a
    liveness that ignores the watch and the period (the run read RUNNING for
    the 150 s of the old fixed rule, past this test's 60 s)."""
    root = tmp_path / "runs"
    proc = _duo("run", "--config", str(_write(tmp_path, "inprocess", 0.3)), "--run-dir",
                str(root), "--quiet", heartbeat_s=0.5)
    _wait_for(proc, root / "duo.sqlite", DISPATCHING_1)
    (run,) = list_runs(root)
    watch = LivenessWatch()
    assert liveness(run, watch=watch) == "RUNNING"
    t0 = time.monotonic()
    while get_run(root, run.id).heartbeat_seq <= run.heartbeat_seq:  # it beats
        assert time.monotonic() - t0 < 60, "no heartbeat in 60 s"
        time.sleep(0.1)
    assert liveness(get_run(root, run.id), watch=watch) == "RUNNING"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    killed_at = time.monotonic()
    while (verdict := liveness(get_run(root, run.id), watch=watch)) != "STALE":
        assert verdict == "RUNNING"
        assert time.monotonic() - killed_at < 60, "the dead run never read STALE"
        time.sleep(0.1)
    rec = get_run(root, run.id)
    assert rec.status == "RUNNING" and rec.heartbeat_interval_s == 0.5  # stored: still RUNNING


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run (in-process; the delay does not change values)."""
    root = tmp_path_factory.mktemp("ref")
    cfg = load_config(_write(root, "inprocess", 0.0), overrides=[f"run_dir={str(root)!r}"])
    result = start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True))
    return root, result.run_id


@pytest.mark.parametrize("backend", ["ray", "inprocess"])
@pytest.mark.timeout(600)
def test_sigterm_marks_the_run_interrupted_and_resume_finishes_it(tmp_path, reference, backend):
    """SIGTERM during dispatch: the process exits 143 with the run
    INTERRUPTED (under Ray it used to stay RUNNING: Ray's driver handler
    raised SystemExit); `duo run --resume` then finishes it with exactly the
    reference's data. Failed with the SIGTERM handler not installed (Ray:
    status RUNNING; in-process: killed by the signal, status RUNNING)."""
    root = tmp_path / "runs"
    proc = _duo("run", "--config", str(_write(tmp_path, backend, 0.3)), "--run-dir", str(root),
                "--quiet")
    _wait_for(proc, root / "duo.sqlite", DISPATCHING_1)
    os.kill(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, out
    (run,) = list_runs(root)
    assert run.status == "INTERRUPTED" and run.error.startswith("RunInterrupted: received SIGTERM")
    assert liveness(run) == "INTERRUPTED"
    assert not list(root.rglob("*.tmp"))
    resume = _duo("run", "--resume", run.id, "--run-dir", str(root), "--quiet")
    out, _ = resume.communicate(timeout=300)
    assert resume.returncode == 0, out
    assert get_run(root, run.id).status == "COMPLETE"
    assert_same_data(root, run.id, *reference)


@pytest.mark.timeout(400)
def test_sigint_marks_the_run_interrupted_and_resume_finishes_it(tmp_path, reference):
    """SIGINT (Ctrl-C) during dispatch of a real in-process `duo run`: the
    process exits 130 saying it was interrupted, the run is INTERRUPTED with
    the reason, no temporary file is left, and a resume finishes it with
    exactly the reference's data (14 s at load 7 on the 2 cores; resuming
    with a second `duo run` process instead took 28 s). Failed with
    KeyboardInterrupt handled as before: the run's status was written back
    as RUNNING (error "KeyboardInterrupt: "), and the process exited 130
    without a word."""
    root = tmp_path / "runs"
    proc = _duo("run", "--config", str(_write(tmp_path, "inprocess", 0.3)), "--run-dir", str(root),
                "--quiet")
    _wait_for(proc, root / "duo.sqlite", DISPATCHING_1)
    os.kill(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGINT, out
    (run,) = list_runs(root)
    assert run.status == "INTERRUPTED", (run.status, run.error)
    assert run.error.startswith("KeyboardInterrupt: received SIGINT"), run.error
    assert "interrupted: received SIGINT" in out and "Traceback" not in out, out
    assert liveness(run) == "INTERRUPTED"
    assert not list(root.rglob("*.tmp"))
    # resumed in this process (a second `duo run` start would double the time;
    # the SIGTERM test above resumes with the command)
    resume_run(root, run.id, progress=RunProgress(run.evals_planned, quiet=True))
    assert get_run(root, run.id).status == "COMPLETE"
    assert_same_data(root, run.id, *reference)
