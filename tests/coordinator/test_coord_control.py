"""The control run's child process (coordinator.control): started at SCHED_IDLE
after the main run's D_0, stopped and carried on in the parent when the main run
ends first, carried on here when it fails, run here when it cannot run beside."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coordinator.config import load_config
from coordinator.control import ControlRun, _lowest_priority, control_config, copied_count
from coordinator.loop import RunResult, start_run
from coordinator.progress import RunProgress
from coordinator.read_api import evaluation_arrays, run_progress
from coordinator.store import NotFoundError, Store

TESTS = Path(__file__).resolve().parents[1]


def _cfg(root, *extra):
    return load_config(overrides=[
        f"run_dir={str(root)!r}", "name=m", "optimizer.method=random",
        "dispatch.backend=inprocess", "dispatch.batch_size=2",
        "budget.iterations=3", "budget.initial_evals=6", "budget.evals_per_iteration=6",
        "objective.kind=python", "objective.factory='support.coord_objectives:faulty'",
        "objective.kwargs={threshold = 0.3, delay_s = 0.1}", *extra,
    ])


def _quiet(cfg):
    return RunProgress(cfg.budget.total_evals, quiet=True)


def _same_data(root_a, run_a, root_b, run_b):
    a, b = evaluation_arrays(root_a, run_a), evaluation_arrays(root_b, run_b)
    for x, y in zip((a.iteration, a.candidate, a.controls, a.y, a.status),
                    (b.iteration, b.candidate, b.controls, b.y, b.status), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.fixture
def child_env(monkeypatch):
    # the child imports the tests' objectives as the Ray workers do
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get(
        "PYTHONPATH", "")]))


def test_a_control_still_running_when_the_run_ends_is_carried_on_here(tmp_path, child_env):
    """The child is stopped (SIGINT) mid-run and its run resumed in this process:
    the data equal an uninterrupted control's."""
    root, fresh = tmp_path / "a", tmp_path / "b"
    cfg = _cfg(root)
    main = start_run(cfg, progress=_quiet(cfg))
    ctl = ControlRun(control_config(cfg, "cma"), idle=False)
    ctl.on_iteration(main.run_id, 0)
    deadline = time.monotonic() + 120
    while True:  # until the child has stored part of its run
        try:
            if run_progress(root, ctl.run_id).evals_done >= 8:
                break
        except NotFoundError:
            pass
        assert time.monotonic() < deadline, (root / main.run_id / "control.log").read_text()
        time.sleep(0.1)
    result = ctl.wait(main, progress=_quiet(cfg), stall_s=0)  # hand it over now
    assert ctl.child_rc is None  # it was stopped, not finished
    assert result.evaluations == 24
    ref_cfg = control_config(_cfg(fresh), "cma")
    ref = start_run(ref_cfg, progress=_quiet(ref_cfg))
    _same_data(root, result.run_id, fresh, ref.run_id)


def test_a_child_that_keeps_storing_results_is_left_to_finish(tmp_path, child_env):
    root, fresh = tmp_path / "a", tmp_path / "b"
    cfg = _cfg(root, "objective.kwargs={threshold = 0.3}")  # no delay needed here
    main = start_run(cfg, progress=_quiet(cfg))
    ctl = ControlRun(control_config(cfg, "cma"), idle=False)
    ctl.on_iteration(main.run_id, 0)
    result = ctl.wait(main, progress=_quiet(cfg), stall_s=60)
    assert ctl.child_rc == 0 and result.evaluations == 24
    assert "control run" in (root / main.run_id / "control.log").read_text()
    ref_cfg = control_config(_cfg(fresh, "objective.kwargs={threshold = 0.3}"), "cma")
    _same_data(root, result.run_id, fresh, start_run(ref_cfg, progress=_quiet(ref_cfg)).run_id)


def test_a_failing_child_is_carried_on_here_where_its_error_shows(tmp_path, child_env):
    """The child fails (its donor does not exist): `wait` carries the control on
    in this process, where the same error is raised; the child's log is kept in
    the main run's folder. (At normal priority: an idle child on a busy test
    machine would only wait.)"""
    root = tmp_path / "runs"
    (root / "nope").mkdir(parents=True)
    ctl = ControlRun(_cfg(root), idle=False)
    ctl.on_iteration("nope", 0)
    assert ctl._proc.wait(timeout=120) == 1  # the child's own end
    main = RunResult("nope", root / "duo.sqlite", root / "nope", None, 0, 0)
    with pytest.raises(ValueError, match="no run 'nope'"):
        ctl.wait(main)
    assert ctl.child_rc == 1
    assert "no run 'nope'" in (root / "nope" / "control.log").read_text()


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="Linux scheduling policy")
def test_the_child_is_put_at_sched_idle_before_it_can_start_ray(tmp_path):
    """`_lowest_priority` on a freshly started process, as `on_iteration` does;
    what that process starts later inherits the policy."""
    proc = subprocess.Popen([sys.executable, "-c",
                             "import subprocess, time; time.sleep(1); "
                             "subprocess.run(['sleep', '5'])"])
    try:
        assert _lowest_priority(proc.pid)
        assert os.sched_getscheduler(proc.pid) == os.SCHED_IDLE
        deadline = time.monotonic() + 30
        while not (kids := Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text()
                   .split()):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert os.sched_getscheduler(int(kids[0])) == os.SCHED_IDLE
    finally:
        proc.kill()
        proc.wait()


def test_with_a_cluster_address_the_control_runs_after_the_run_and_copies_what_it_can(
    tmp_path,
):
    """No child beside a cluster run: `wait` runs the control here. A random-search
    control of a random-search run at the same seed copies every evaluation."""
    root = tmp_path / "runs"
    cfg = _cfg(root, "objective.kwargs={threshold = 0.3}")
    main = start_run(cfg, progress=_quiet(cfg))
    on_cluster = cfg.model_copy(update={"dispatch": cfg.dispatch.model_copy(
        update={"backend": "ray", "address": "auto"})})
    ctl = ControlRun(control_config(on_cluster, "random"))
    ctl.on_iteration(main.run_id, 0)
    assert ctl.log_path is None and ctl._proc is None
    ctl.config = control_config(cfg, "random")  # then run it in-process here
    result = ctl.wait(main, progress=_quiet(cfg))
    assert copied_count(root, result.run_id) == result.evaluations == 24
    assert result.failed > 0  # failed rows are copied as failed, with their reasons
    _same_data(root, result.run_id, root, main.run_id)
    fields = ("y", "status", "reason", "dx_m", "dy_m", "dphi_rad", "info", "attempts", "wall_s")
    with Store(root, readonly=True) as store:
        rows = [[tuple(getattr(r, f) for f in fields) for r in store.evaluations(run)]
                for run in (main.run_id, result.run_id)]
    assert rows[0] == rows[1] and any(r[6] for r in rows[0])  # the info extras too
