"""A small DUO run driven through the real CLI, stopped at a chosen point,
and the uninterrupted run it must equal: shared by the SIGKILL and the
snapshot tests."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coordinator.config import load_config
from coordinator.loop import start_run
from coordinator.progress import RunProgress
from coordinator.read_api import evaluation_arrays
from support.coord_support import subprocess_env

#: 12 evaluations of D_0, then 2 iterations of 12: 36 in all
CONFIG = """
name = "kill"
seed = 11
torch_threads = 1
[objective]
kind = "benchmark"
name = "ackley"
dim = 6
delay_s = {delay}
[optimizer]
method = "duo"
preset = "test"
options = {{ denoiser_steps = 400, surrogate_steps = 200 }}
[budget]
iterations = 2
evals_per_iteration = 12
initial_evals = 12
[dispatch]
backend = "{backend}"
num_workers = 2
local_num_cpus = 2
batch_size = 2
"""
TOTAL_EVALS = 36


def write_config(folder: Path, backend: str, delay: float, template: str = CONFIG) -> Path:
    """``template`` with its backend and per-evaluation delay [s], as FOLDER/BACKEND.toml."""
    path = folder / f"{backend}.toml"
    path.write_text(template.format(backend=backend, delay=delay))
    return path


def duo_cli(*args: str) -> subprocess.Popen:
    """``duo ARGS`` in a subprocess (stdout and stderr together, text)."""
    return subprocess.Popen(
        [sys.executable, "-m", "coordinator.cli", *args],
        env=subprocess_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def query(db: Path, sql: str) -> list[tuple]:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
            return conn.execute(sql).fetchall()
    except sqlite3.OperationalError:  # not created yet
        return []


def wait_for(proc: subprocess.Popen, db: Path, sql: str, timeout_s: float = 150.0) -> None:
    """Return once ``sql`` finds a row in the store, while ``proc`` still runs."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended before the point was reached:\n{proc.stdout.read()}")
        if query(db, sql):
            return
        time.sleep(0.02)
    proc.kill()
    pytest.fail("point not reached in time")


def kill_when(proc: subprocess.Popen, db: Path, sql: str, timeout_s: float = 150.0) -> None:
    """SIGKILL ``proc`` as soon as ``sql`` finds a row in the store."""
    wait_for(proc, db, sql, timeout_s)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)


def resume(root: Path, run_id: str) -> str:
    proc = duo_cli("run", "--resume", run_id, "--run-dir", str(root), "--quiet")
    out, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, out
    assert f"{TOTAL_EVALS} evaluations (0 failed)" in out, out
    return out


def run_in_process(root: Path) -> str:
    """The uninterrupted run, in-process, into the store at ``root``; its run id."""
    cfg = load_config(write_config(root, "inprocess", 0.0), overrides=[f"run_dir={str(root)!r}"])
    return start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True)).run_id


def reference_arrays(root: Path):
    """The uninterrupted run's data: same seed, same data (delay does not change values)."""
    return evaluation_arrays(root, run_in_process(root))


def assert_identical(root: Path, run_id: str, ref) -> None:
    got = evaluation_arrays(root, run_id)
    assert len(got.y) == TOTAL_EVALS and set(got.status) == {"COMPLETE"}
    pairs = list(zip(got.iteration.tolist(), got.candidate.tolist(), strict=True))
    assert len(set(pairs)) == len(pairs)  # nothing duplicated
    for name in ("iteration", "candidate", "controls", "y"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
