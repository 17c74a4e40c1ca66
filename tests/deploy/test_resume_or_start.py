"""deploy/resume_or_start.py: a restarted job resumes its run instead of starting over.

End to end with the real ``duo run`` CLI and SQLite store: a coordinator is
killed with SIGKILL mid-run (what a lost head pod does to it), the same
command line is run again through the wrapper, and the *same* run completes
with every evaluation present and no second run created.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from deploy_helpers import DEPLOY

from coordinator.read_api import list_runs, run_progress
from coordinator.store import StorageError

WRAPPER = DEPLOY / "resume_or_start.py"

# A benchmark objective with an artificial latency per control, so that the
# run is still going when it is killed; random search, in-process dispatch.
TINY = """
name = "deploy-resume"
seed = {seed}
[objective]
kind = "benchmark"
name = "ackley"
dim = 4
delay_s = {delay_s}
[optimizer]
method = "random"
[budget]
iterations = 3
evals_per_iteration = 4
[dispatch]
backend = "inprocess"
"""


def _load_wrapper():
    spec = importlib.util.spec_from_file_location("resume_or_start", WRAPPER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(tmp_path: Path, seed: int = 0, delay_s: float = 0.0) -> Path:
    path = tmp_path / f"tiny-{seed}-{delay_s}.toml"
    path.write_text(TINY.format(seed=seed, delay_s=delay_s))
    return path


def _env() -> dict[str, str]:
    # `duo` must be the one of this interpreter's environment.
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _command(config: Path, runs: Path) -> list[str]:
    return ["duo", "run", "--config", str(config), "--run-dir", str(runs), "--quiet"]


def test_plan_starts_when_there_is_no_store(tmp_path):
    command = _command(_config(tmp_path), tmp_path / "runs")
    final, reason = _load_wrapper().plan(command)
    assert final == command
    assert "no store" in reason


def test_plan_refuses_what_is_not_duo_run_or_a_bad_config(tmp_path):
    wrapper = _load_wrapper()
    with pytest.raises(ValueError, match="duo run"):
        wrapper.plan(["python", "-c", "print(1)"])
    with pytest.raises(ValueError, match="iteratons"):
        wrapper.plan(["duo", "run", "--preset", "local", "--set", "budget.iteratons=3"])


@pytest.mark.timeout(150)
def test_killed_run_is_resumed_not_restarted(tmp_path):
    runs = tmp_path / "runs"
    slow = _config(tmp_path, delay_s=0.25)
    command = [sys.executable, str(WRAPPER), *_command(slow, runs)]
    first = subprocess.Popen(command, env=_env(), stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        run_id = None
        while time.monotonic() < deadline and first.poll() is None:
            try:
                (record,) = list_runs(runs)
                run_id = record.id
                if run_progress(runs, run_id).evals_done >= 4:
                    break
            except (StorageError, ValueError):
                pass  # the coordinator is still creating the store or the run
            time.sleep(0.2)
        assert first.poll() is None, "the run finished before it could be killed"
        assert run_id is not None, "the run did not start in time"
        # The wrapper exec'd `duo run`: this PID is the coordinator itself.
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    killed = run_progress(runs, run_id)
    assert killed.run.status == "RUNNING"
    assert 0 < killed.evals_done < killed.evals_planned

    second = subprocess.run(command, env=_env(), capture_output=True, text=True, timeout=120)
    assert second.returncode == 0, second.stderr
    assert f"resuming run {run_id}" in second.stderr
    (record,) = list_runs(runs)  # no second run
    done = run_progress(runs, run_id)
    assert record.id == run_id and done.run.status == "COMPLETE"
    assert done.evals_done == done.evals_planned == 4 + 3 * 4
    assert done.evals_pending == 0

    # Finished: the same command line now means a new run.
    final, reason = _load_wrapper().plan(_command(slow, runs))
    assert final == _command(slow, runs) and "starting a new run" in reason


def test_unfinished_run_of_another_configuration_is_not_resumed(tmp_path):
    from coordinator.config import load_config
    from coordinator.store import Store

    runs = tmp_path / "runs"
    other = load_config(_config(tmp_path, seed=1), None, [f"run_dir={str(runs)!r}"])
    with Store(runs, create=True) as store:
        store.create_run("other-seed", other.to_json(), name=other.name, objective="ackley-4d",
                         method="random", dim=4, seed=1, iterations_planned=3, evals_planned=16,
                         code_version="test")
    wrapper = _load_wrapper()
    command = _command(_config(tmp_path, seed=0), runs)
    final, reason = wrapper.plan(command)
    assert final == command and "no unfinished run" in reason
    # ... while the one with the same configuration (any dispatch) is.
    final, reason = wrapper.plan(
        _command(_config(tmp_path, seed=1), runs) + ["--address", "auto", "--report"]
    )
    assert final == ["duo", "run", "--resume", "other-seed", "--run-dir", str(runs), "--quiet",
                     "--address", "auto", "--report"]
    assert "resuming run other-seed" in reason


def test_wrapper_knows_the_real_duo_run_options():
    """The options the wrapper reads or drops still exist in `duo run`, taking a value."""
    import typer.main

    from coordinator.cli import app

    run = typer.main.get_command(app).commands["run"]
    takes_value = {opt for p in run.params if not getattr(p, "is_flag", False) for opt in p.opts}
    wrapper = _load_wrapper()
    assert set(wrapper.CONFIG_OPTIONS) <= takes_value
    assert {"--run-dir", "--resume", "--address"} <= takes_value
