"""The loop on real Ray actors (2 CPUs) and a real SQLite file: failures and a lost worker."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from coordinator.config import load_config
from coordinator.loop import start_run
from coordinator.progress import RunProgress
from coordinator.read_api import evaluations, iteration_stats
from workers import make_evaluator


class _KillWorkerDuringDispatch(RunProgress):
    """SIGKILLs one actor's process when iteration 1's first batch result arrives.

    At that moment the other batches of the iteration are queued or running
    on both actors, so the kill always hits work in flight.
    """

    def __init__(self, total, pid):
        super().__init__(total, quiet=True)
        self.pid, self.killed = pid, False

    def evaluated(self, n, best):
        if self._label.startswith("iteration 1/") and not self.killed:
            os.kill(self.pid, signal.SIGKILL)
            self.killed = True
        super().evaluated(n, best)


# slow (about 25 s idle): worker loss is in the default suite through the evaluator
# (test_workers_evaluators.py) and the SIGKILL resume tests
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ray_run_survives_a_killed_worker_and_records_failures(tmp_path, ray_local):
    cfg = load_config(
        overrides=[
            f"run_dir={str(tmp_path)!r}",
            "torch_threads=1",
            "optimizer.preset=test",
            "optimizer.options={denoiser_steps = 120, surrogate_steps = 60}",
            "dispatch.backend=ray",
            "dispatch.num_workers=2",
            "dispatch.batch_size=2",
            "dispatch.max_restarts=2",
            "dispatch.max_task_retries=2",
            "budget.iterations=2",
            "budget.evals_per_iteration=12",
            "objective.kind=python",
            "objective.factory='support.coord_objectives:faulty'",
            "objective.kwargs={threshold = 0.4, delay_s = 0.1}",
        ]
    )
    with make_evaluator(cfg.objective, cfg.dispatch) as ev:
        pids = ev.worker_pids()
        progress = _KillWorkerDuringDispatch(cfg.budget.total_evals, pids[0])
        result = start_run(cfg, evaluator=ev, progress=progress)
        assert progress.killed
        assert pids[0] not in ev.worker_pids()  # the actor was restarted in a new process
    rows = evaluations(tmp_path, result.run_id)
    assert len(rows) == 36 and len({(r.iteration, r.candidate) for r in rows}) == 36
    assert all(r.status in ("COMPLETE", "FAILED") for r in rows)
    # only the controls the objective rejects failed; the lost worker's batch was retried
    for r in rows:
        assert (r.status == "FAILED") == (r.control[0] > 0.4), r
        assert r.status == "COMPLETE" or r.reason.startswith("diverged")
    assert {r.worker.split("@")[0] for r in rows} == {"w0", "w1"}
    its = iteration_stats(tmp_path, result.run_id)
    assert all(it.phase == "COMPLETE" for it in its)
    assert sum(it.n_failed for it in its) == result.failed > 0
    ok = [r.y for r in rows if r.status == "COMPLETE"]
    assert result.best_y == max(ok) and np.isfinite(result.best_y)


def _hang_spec(tmp_path, **kwargs):
    from coordinator.config import PythonObjective

    return PythonObjective(
        factory="support.coord_objectives:hangs_once",
        kwargs={"dim": 4, "marker": str(tmp_path / "hung"), "hang_s": 600.0, **kwargs},
    )


@pytest.mark.timeout(300)
def test_a_hung_worker_is_replaced_and_its_batch_resubmitted(tmp_path, ray_local):
    """A task that never returns (ray.wait used to have no timeout, so a hung
    actor hung the run unnoticed) is detected by task_timeout_s: the actor is
    killed and replaced and the batch comes back evaluated, not lost. Each
    replacement takes longer to start (6 s) than task_timeout_s (4 s), and
    the batch hangs on the first replacement too: a replacement's clock
    starts when it has started, and restarts then. Failed when the clock ran
    from the send (each replacement was killed while starting until the batch
    came back as an infrastructure failure), and with the clock never
    restarted (the second hang was caught only at start_timeout_s, 120 s)."""
    import time

    from workers.ray_pool import RayEvaluator

    spec = _hang_spec(tmp_path, start_s=6.0, hangs=2)
    u = np.random.default_rng(0).uniform(-1, 1, (8, 4))
    # one worker: the resubmitted batch must go to the replacement
    with RayEvaluator(spec, num_workers=1, task_timeout_s=4.0, max_in_flight=1,
                      start_timeout_s=120.0) as ev:
        before = set(ev.worker_pids())
        t0 = time.monotonic()
        results = list(ev.map_batches((i, u[2 * i : 2 * i + 2]) for i in range(4)))
        took = time.monotonic() - t0
        after = set(ev.worker_pids())
    assert (tmp_path / "hung.0").exists() and (tmp_path / "hung.1").exists()
    assert sorted(r.key for r in results) == [0, 1, 2, 3]
    assert not any(r.infrastructure for r in results)
    assert all(r.result.status.tolist() == [0, 0] for r in results)
    assert [r.attempts for r in sorted(results, key=lambda r: r.key)] == [3, 1, 1, 1]
    assert not before & after  # the one actor was replaced
    assert took < 100


@pytest.mark.timeout(300)
def test_a_replacement_that_never_starts_is_bounded_by_start_timeout(tmp_path, ray_local):
    """A replacement whose start-up never ends (600 s) holds the batch sent
    to it for start_timeout_s only: it is replaced in turn, and after the
    resubmits the batch comes back as an infrastructure failure (PENDING for
    the loop), within seconds. Failed with the start bound removed (the map
    waited for the 600 s start-up: the test's timeout fired)."""
    import time

    from workers.ray_pool import RayEvaluator

    spec = _hang_spec(tmp_path, start_s=600.0)
    u = np.random.default_rng(0).uniform(-1, 1, (2, 4))
    with RayEvaluator(spec, num_workers=1, task_timeout_s=3.0, max_in_flight=1) as ev:
        # the initial actor started within the default bound; replacements
        # get a short one
        ev.start_timeout_s = 5.0
        t0 = time.monotonic()
        (res,) = list(ev.map_batches([(0, u)]))
        took = time.monotonic() - t0
    assert res.infrastructure and res.attempts == 3
    assert took < 60


@pytest.mark.timeout(300)
def test_infrastructure_failures_stay_pending_and_resume_evaluates_them(tmp_path, ray_local):
    """A batch whose worker dies on every attempt is not the objective's
    failure: it stays PENDING (it used to be stored FAILED and trained on as
    the worst value), the run stops with a clear error after its dispatch
    rounds, and a resume evaluates it."""
    from coordinator.loop import InfrastructureError, resume_run
    from coordinator.read_api import list_runs

    marker = tmp_path / "death"
    cfg = load_config(
        overrides=[
            f"run_dir={str(tmp_path)!r}",
            "optimizer.method=random",
            "dispatch.backend=ray",
            "dispatch.num_workers=1",
            "dispatch.batch_size=4",
            "dispatch.max_restarts=5",
            "dispatch.max_task_retries=0",
            "dispatch.resubmits=0",
            "dispatch.infra_rounds=1",
            "budget.iterations=1",
            "budget.evals_per_iteration=4",
            "budget.initial_evals=4",
            "objective.kind=python",
            "objective.factory='support.coord_objectives:dies_first'",
            f"objective.kwargs={{n = 2, marker = {str(marker)!r}}}",
        ]
    )
    with pytest.raises(InfrastructureError, match="stay PENDING"):
        start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True))
    assert (tmp_path / "death.0").exists() and (tmp_path / "death.1").exists()
    (run,) = list_runs(tmp_path)
    rows = evaluations(tmp_path, run.id)
    assert [r.status for r in rows] == ["PENDING"] * 4  # none FAILED, none lost
    assert run.status == "FAILED" and "InfrastructureError" in (run.error or "")
    result = resume_run(tmp_path, run.id, progress=RunProgress(8, quiet=True))
    rows = evaluations(tmp_path, result.run_id)
    assert len(rows) == 8 and {r.status for r in rows} == {"COMPLETE"}


@pytest.mark.timeout(500)
def test_a_sigstopped_actor_is_replaced_and_its_batch_redispatched(tmp_path, ray_local):
    """A real actor process frozen by SIGSTOP (a wedged node: alive to the OS,
    never answering) while it holds a batch: task_timeout_s takes it as hung,
    the actor is killed and replaced and the batch comes back evaluated on
    the replacement. Failed with task_timeout_s=None (the map never returns:
    the test's 300 s timeout fires)."""
    import time

    from coordinator.config import PythonObjective
    from workers.ray_pool import RayEvaluator

    spec = PythonObjective(factory="support.coord_objectives:slow",
                           kwargs={"dim": 4, "delay_s": 0.5})
    u = np.random.default_rng(1).uniform(-1, 1, (12, 4))
    stopped = None
    try:
        # the timeout must exceed a 1 s batch on a loaded machine (a
        # replacement's start-up is not counted) and stay far below the limit
        with RayEvaluator(spec, num_workers=2, task_timeout_s=8.0, max_in_flight=1) as ev:
            pids = set(ev.worker_pids())
            results = []
            t0 = time.monotonic()
            for res in ev.map_batches((i, u[2 * i : 2 * i + 2]) for i in range(6)):
                results.append(res)
                if stopped is None:
                    # the other actor holds a batch right now: freeze it
                    me = int(res.worker.rsplit(":", 1)[1])
                    (stopped,) = pids - {me}
                    os.kill(stopped, signal.SIGSTOP)
            took = time.monotonic() - t0
            after = set(ev.worker_pids())
    finally:
        if stopped is not None:
            try:
                os.kill(stopped, signal.SIGCONT)
            except ProcessLookupError:
                pass
    assert sorted(r.key for r in results) == list(range(6))
    assert all(r.result.status.tolist() == [0, 0] and not r.infrastructure for r in results)
    # the frozen actor's batch was sent again
    assert max(r.attempts for r in results) >= 2
    assert stopped not in after and len(after) == 2
    assert took < 350


@pytest.mark.timeout(300)
def test_memory_error_on_a_ray_worker_stays_pending_and_is_redispatched(tmp_path, ray_local):
    """An objective raising MemoryError inside a real Ray actor: its batch is
    never stored FAILED (the old worker made FAILED rows of it); the loop
    keeps it PENDING, dispatches it again and the run completes. Three
    MemoryErrors in a row (the batch, then each control alone under the old
    per-control isolation) made 2 FAILED rows under the old evaluate_safely."""
    cfg = load_config(
        overrides=[
            f"run_dir={str(tmp_path)!r}",
            "optimizer.method=random",
            "dispatch.backend=ray",
            "dispatch.num_workers=1",
            "dispatch.batch_size=2",
            "dispatch.resubmits=0",
            "dispatch.infra_rounds=3",
            "budget.iterations=1",
            "budget.evals_per_iteration=4",
            "budget.initial_evals=4",
            "objective.kind=python",
            "objective.factory='support.coord_objectives:oom_first'",
            f"objective.kwargs={{n = 3, marker = {str(tmp_path / 'oom')!r}}}",
        ]
    )
    seen = []

    class Watch(RunProgress):
        def say(self, text, markup=True):
            seen.append(text)

    result = start_run(cfg, progress=Watch(cfg.budget.total_evals, quiet=True))
    assert (tmp_path / "oom.2").exists()
    assert any("lost to infrastructure failures" in t and "MemoryError" in t for t in seen), seen
    rows = evaluations(tmp_path, result.run_id)
    assert len(rows) == 8 and {r.status for r in rows} == {"COMPLETE"} and result.failed == 0
