"""Failure classes in the loop: a bad proposal stops the run at once; the
machine's failures keep candidates PENDING, within a time bound; versions per
iteration and the refusal of a changed simulator; the heartbeat counter; a
full disk leaves no temporary checkpoint."""

from __future__ import annotations

import errno
import json
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from support.broken_proposals import ProposesNaN

import coordinator.loop as loop
from coordinator import versions
from coordinator.config import load_config
from coordinator.loop import (
    CodeChangeError,
    InfrastructureError,
    LivenessWatch,
    ProposalError,
    liveness,
    resume_run,
    start_run,
)
from coordinator.progress import RunProgress
from coordinator.read_api import evaluations, get_run, iteration_stats, list_runs, run_progress
from workers.evaluator import InProcessEvaluator


def _config(tmp_path, *extra):
    return load_config(overrides=[
        f"run_dir={str(tmp_path)!r}", "seed=2", "optimizer.method=random",
        "dispatch.backend=inprocess", "dispatch.batch_size=2", "budget.iterations=2",
        "budget.evals_per_iteration=4", "budget.initial_evals=4", *extra,
    ])


def _quiet(cfg) -> RunProgress:
    return RunProgress(cfg.budget.total_evals, quiet=True)


class _Counting(InProcessEvaluator):
    def __init__(self, spec):
        super().__init__(spec)
        self.batches = 0

    def map_batches(self, batches):
        for res in super().map_batches(batches):
            self.batches += 1
            yield res


def test_a_nan_proposal_stops_the_run_with_a_clear_error_and_no_retry(tmp_path, monkeypatch):
    """Failed against the old loop: the NaN batch was stored PENDING and sent
    to the workers (9 times under Ray, then InfrastructureError, and every
    resume replayed it); with the check removed here it is stored and
    dispatched (the evaluator then counts 4 batches)."""
    monkeypatch.setattr(loop, "build_optimizer", lambda config, dim: ProposesNaN(dim, seed=1))
    cfg = _config(tmp_path)
    ev = _Counting(cfg.objective)
    with pytest.raises(ProposalError, match=r"optimizer 'random' at iteration 1 proposed "
                                            r"non-finite controls .* 1 of 4 candidates"):
        start_run(cfg, evaluator=ev, progress=_quiet(cfg))
    assert ev.batches == 2  # D_0 only: nothing of the bad batch was dispatched
    (run,) = list_runs(tmp_path)
    assert run.status == "FAILED" and run.error.startswith("ProposalError: ")
    assert "non-finite" in run.error
    assert {r.iteration for r in evaluations(tmp_path, run.id)} == {0}  # nothing stored


@pytest.mark.parametrize("value", [2.5, np.inf])
def test_out_of_box_and_inf_proposals_are_refused(value):
    with pytest.raises(ProposalError):
        loop.check_proposal(np.array([[0.0, value]]), 1, 2, method="m", index=3)
    with pytest.raises(ProposalError, match=r"shape \(1, 3\)"):
        loop.check_proposal(np.zeros((1, 3)), 1, 2, method="m", index=3)


def _oom_config(tmp_path, *extra, n=1):
    return _config(
        tmp_path, "objective.kind=python", "objective.factory='support.coord_objectives:oom_first'",
        f"objective.kwargs={{n = {n}, marker = {str(tmp_path / 'oom')!r}}}", *extra,
    )


def test_memory_error_leaves_candidates_pending_and_they_are_redispatched(tmp_path):
    """MemoryError used to become FAILED rows (trained on as the worst value):
    three MemoryErrors in a row (the batch, then each control alone) made 2
    FAILED rows under the old evaluate_safely (checked). Here the run goes
    on: the lost batch is dispatched again each round and every row ends
    COMPLETE."""
    cfg = _oom_config(tmp_path, "dispatch.infra_rounds=3", n=3)
    result = start_run(cfg, progress=_quiet(cfg))
    assert (tmp_path / "oom.2").exists()  # the MemoryErrors did happen
    rows = evaluations(tmp_path, result.run_id)
    assert len(rows) == 12 and {r.status for r in rows} == {"COMPLETE"} and result.failed == 0


def test_memory_error_without_rounds_left_stops_resumable_with_rows_pending(tmp_path):
    cfg = _oom_config(tmp_path, "dispatch.infra_rounds=0")
    with pytest.raises(InfrastructureError, match="MemoryError"):
        start_run(cfg, progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    statuses = [r.status for r in evaluations(tmp_path, run.id)]
    assert "FAILED" not in statuses and statuses.count("PENDING") == 2  # the lost batch
    resume_run(tmp_path, run.id, progress=_quiet(cfg))
    assert {r.status for r in evaluations(tmp_path, run.id)} == {"COMPLETE"}


def test_infrastructure_retries_are_bounded_in_time(tmp_path):
    """With rounds left but infra_budget_s spent, the run stops (a variant
    without the time check runs all 50 rounds: the marker count shows it)."""
    cfg = _config(
        tmp_path, "objective.kind=python", "objective.factory='support.coord_objectives:oom_first'",
        f"objective.kwargs={{n = 50, marker = {str(tmp_path / 'oom')!r}}}",
        "dispatch.infra_rounds=50", "dispatch.infra_budget_s=0.000001",
    )
    with pytest.raises(InfrastructureError, match="infra_budget_s"):
        start_run(cfg, progress=_quiet(cfg))
    # D_0's 2 batches: both lost in round 1, then the budget was spent: no round 2
    assert len(list(tmp_path.glob("oom.*"))) == 2


def test_each_iteration_records_its_versions_and_the_run_view_shows_them(tmp_path):
    cfg = _config(tmp_path)
    result = start_run(cfg, progress=_quiet(cfg))
    its = iteration_stats(tmp_path, result.run_id)
    now = versions.current_versions()
    assert all(it.versions == now for it in its) and len(now["sim_digest"]) == 64
    assert now["package_version"] and len(now["deps_digest"]) == 64
    view = run_progress(tmp_path, result.run_id)
    assert view.versions == now and view.version_changes == ((0, now),)
    assert view.liveness == "COMPLETE"


def _interrupted_sim_run(tmp_path):
    """A run of a python objective (it may use sim/) stopped during iteration 1."""
    cfg = _config(tmp_path, "objective.kind=python",
                  "objective.factory='support.coord_objectives:faulty'")

    class Crash(InProcessEvaluator):
        calls = 0

        def map_batches(self, batches):
            Crash.calls += 1
            if Crash.calls == 2:
                raise KeyboardInterrupt("simulated crash")
            yield from super().map_batches(batches)

    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=Crash(cfg.objective), progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    return cfg, run


def test_a_changed_simulator_is_refused_on_resume_unless_accepted(tmp_path, monkeypatch):
    """An edit under sim/ (simulated by a changed digest) refuses the resume,
    nothing written; `--accept-code-change` goes on and the change shows per
    iteration. Failed with check_code_change reduced to `return []` (the
    resume then went through)."""
    from typer.testing import CliRunner

    from coordinator.cli import app

    cfg, run = _interrupted_sim_run(tmp_path)
    before = (tmp_path / run.id / "versions.json").read_text()
    real = versions.current_versions()
    edited = {**real, "sim_digest": "e" * 64}
    monkeypatch.setattr(versions, "current_versions", lambda fresh=False: dict(edited))
    with pytest.raises(CodeChangeError, match=r"simulator's sources changed .* "
                                              r"--accept-code-change"):
        resume_run(tmp_path, run.id, progress=_quiet(cfg))
    out = CliRunner().invoke(app, ["run", "--resume", run.id, "--run-dir", str(tmp_path), "-q"])
    assert out.exit_code == 1 and "accept-code-change" in out.output
    assert (tmp_path / run.id / "versions.json").read_text() == before  # nothing written
    assert get_run(tmp_path, run.id).status == "INTERRUPTED"  # as the crash left it
    out = CliRunner().invoke(app, ["run", "--resume", run.id, "--run-dir", str(tmp_path), "-q",
                                   "--accept-code-change"])
    assert out.exit_code == 0, out.output
    history = json.loads((tmp_path / run.id / "versions.json").read_text())
    assert history[-1]["what"] == "resume under changed code (accepted)"
    assert history[-1]["changes"][0].startswith("sim_digest: ")
    view = run_progress(tmp_path, run.id)
    assert view.run.status == "COMPLETE"
    assert [i for i, _ in view.version_changes] == [0, 1]  # iteration 1 was finished by new code
    assert view.version_changes[1][1]["sim_digest"] == "e" * 64


def test_a_real_edit_of_a_file_under_sim_refuses_a_real_resume(tmp_path):
    """A file under sim/ really edited: a copy of the simulator package, first
    on the path of a real `duo run --resume` process (so the process imports
    and digests the copy), with a comment appended to one of its files. The
    unedited copy has the run's digest; edited, the resume is refused (exit 1,
    the message names ``--accept-code-change``), nothing is written and the
    run stays INTERRUPTED. (About 5 s: one process start.)

    Failed with check_code_change reduced to ``return []``: the process
    resumed the run (exit 0, COMPLETE)."""
    import shutil
    import subprocess
    import sys

    from support.coord_support import subprocess_env

    from sim._nbcache import sources_digest

    cfg, run = _interrupted_sim_run(tmp_path / "runs")
    root = tmp_path / "runs"
    before = (root / run.id / "versions.json").read_text()
    src = tmp_path / "src"
    shutil.copytree(versions.sim_sources_dir(), src / "sim",
                    ignore=shutil.ignore_patterns("__pycache__"))
    assert sources_digest(src / "sim") == versions.current_versions()["sim_digest"]
    edited = src / "sim" / "octopus" / "presets.py"
    edited.write_text(edited.read_text() + "\n# an edit\n")
    env = subprocess_env()
    env["PYTHONPATH"] = f"{src}:{env['PYTHONPATH']}"  # before the checkout (cwd elsewhere)
    out = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "--resume", run.id,
                          "--run-dir", str(root), "-q"], env=env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    print(out.stdout + out.stderr)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "accept-code-change" in out.stdout + out.stderr
    assert (root / run.id / "versions.json").read_text() == before
    assert get_run(root, run.id).status == "INTERRUPTED"


def test_a_benchmark_run_is_not_refused_for_a_simulator_change(tmp_path, monkeypatch):
    cfg = _config(tmp_path)

    class Crash(InProcessEvaluator):
        def map_batches(self, batches):
            raise KeyboardInterrupt("simulated crash")
            yield

    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=Crash(cfg.objective), progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    edited = {**versions.current_versions(), "sim_digest": "e" * 64}
    monkeypatch.setattr(versions, "current_versions", lambda fresh=False: dict(edited))
    resume_run(tmp_path, run.id, progress=_quiet(cfg))
    history = json.loads((tmp_path / run.id / "versions.json").read_text())
    assert history[-1]["what"] == "resume under changed code"


def test_staleness_follows_the_writers_counter_not_the_readers_clock(tmp_path):
    """A watch judges by heartbeat_seq and its own monotonic clock: a writer
    clock hours off either way changes nothing once the counter is watched.
    Failed with liveness ignoring the watch (the skewed rows read STALE)."""
    from dataclasses import replace

    cfg = _config(tmp_path)
    result = start_run(cfg, progress=_quiet(cfg))
    done = get_run(tmp_path, result.run_id)
    assert done.heartbeat_seq >= 1 and done.heartbeat_interval_s == loop.HEARTBEAT_S
    t = [100.0]
    watch = LivenessWatch(clock=lambda: t[0])
    # a live writer whose clock is an hour behind the reader's
    rec = replace(done, status="RUNNING", heartbeat_interval_s=1.0,
                  updated_at=datetime.now(UTC) - timedelta(hours=1))
    assert liveness(rec) == "STALE"  # the one-shot fallback trusts the clocks
    liveness(rec, watch=watch)  # first look
    for seq in range(2, 10):  # beats keep coming: RUNNING whatever its clock says
        t[0] += 1.0
        assert liveness(replace(rec, heartbeat_seq=seq), watch=watch) == "RUNNING"
    # the writer stops; its clock is an hour *ahead*: the counter still tells
    ahead = replace(rec, heartbeat_seq=9, updated_at=datetime.now(UTC) + timedelta(hours=1))
    t[0] += 4.0
    assert liveness(ahead, watch=watch) == "RUNNING"  # 4 s < 5 beats
    t[0] += 2.0
    assert liveness(ahead, watch=watch) == "STALE"


def test_a_full_disk_leaves_no_temporary_checkpoint(tmp_path, monkeypatch):
    """Failed against the old save_checkpoint (it left itNNNN-*.pt.tmp)."""
    import coordinator.checkpoint as ckpt

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ckpt.os, "fsync", full)
    with pytest.raises(OSError, match="No space"):
        ckpt.save_checkpoint(tmp_path, "r", 0, "TOLD", "random", {"u": np.ones(3)})
    assert list(tmp_path.rglob("*.tmp")) == []


def test_an_interrupt_wrapped_by_a_c_extension_is_an_interruption(tmp_path):
    """SIGINT while Ray's ``ray.wait`` runs comes out of it as "SystemError:
    <cyfunction CoreWorker.wait> returned a result with an exception set",
    caused by the KeyboardInterrupt (seen on a real `duo run`): the run is
    INTERRUPTED, not FAILED, and the KeyboardInterrupt is what the caller
    sees. Failed before the unwrap: FAILED with the SystemError's text."""
    cfg = _config(tmp_path)

    class Wrapped(InProcessEvaluator):
        def map_batches(self, batches):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as inner:
                raise SystemError("<cyfunction CoreWorker.wait> returned a result with an "
                                  "exception set") from inner
            yield

    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=Wrapped(cfg.objective), progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    assert run.status == "INTERRUPTED"
    # a SystemError of its own stays a failure
    cfg2 = _config(tmp_path / "b")

    class Broken(InProcessEvaluator):
        def map_batches(self, batches):
            raise SystemError("a real bug")
            yield

    with pytest.raises(SystemError):
        start_run(cfg2, evaluator=Broken(cfg2.objective), progress=_quiet(cfg2))
    (run2,) = list_runs(tmp_path / "b")
    assert run2.status == "FAILED"
