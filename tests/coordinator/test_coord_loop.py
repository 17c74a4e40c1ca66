"""The iteration loop in-process: end to end, failures, interruption + exact resume, refusals."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from support.coord_support import assert_same_data, result_rows

from coordinator.checkpoint import CheckpointError
from coordinator.config import load_config
from coordinator.lock import RunLock
from coordinator.loop import resume_run, start_run
from coordinator.progress import RunProgress
from coordinator.read_api import (
    best_evaluations,
    evaluation_arrays,
    iteration_stats,
    list_runs,
    load_optimizer,
    run_progress,
)
from coordinator.report import mean_pairwise_distance, pca_2d, write_report
from coordinator.store import StorageError, Store
from workers import InProcessEvaluator

FAST_DUO = "optimizer.options={denoiser_steps = 120, surrogate_steps = 60}"


def _config(tmp_path, *extra, duo=True):
    return load_config(
        overrides=[
            f"run_dir={str(tmp_path)!r}",
            "name=t",
            "seed=3",
            "torch_threads=1",
            "optimizer.preset=test",
            *([FAST_DUO] if duo else []),
            "dispatch.backend=inprocess",
            "dispatch.batch_size=3",
            "budget.iterations=2",
            "budget.evals_per_iteration=8",
            "budget.initial_evals=10",
            "objective.name=ackley",
            "objective.dim=4",
            *extra,
        ]
    )


def _quiet(cfg) -> RunProgress:
    return RunProgress(cfg.budget.total_evals, quiet=True)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted run that the interrupted ones must reproduce exactly."""
    root = tmp_path_factory.mktemp("reference")
    cfg = _config(root)
    return root, start_run(cfg, progress=_quiet(cfg)), cfg


def test_end_to_end_run_store_read_api_and_report(reference):
    root, result, cfg = reference
    assert result.evaluations == cfg.budget.total_evals == 26 and result.failed == 0
    its = iteration_stats(root, result.run_id)
    assert [it.index for it in its] == [0, 1, 2] and all(it.phase == "COMPLETE" for it in its)
    assert its[0].train_s == 0.0 and all(it.train_s > 0 for it in its[1:])
    a = evaluation_arrays(root, result.run_id)
    assert a.controls.shape == (26, 4) and set(a.status) == {"COMPLETE"}
    best = np.maximum.accumulate([it.y_max for it in its])
    np.testing.assert_array_equal([it.best_so_far for it in its], best)
    assert result.best_y == best[-1] == a.y.max()
    p = run_progress(root, result.run_id)
    assert (p.run.status, p.evals_done, p.evals_pending, p.iterations_done) == (
        "COMPLETE",
        26,
        0,
        3,
    )
    assert [r.id for r in list_runs(root)] == [result.run_id]
    assert best_evaluations(root, result.run_id, k=1)[0].y == a.y.max()
    assert (root / result.run_id / "config.json").is_file()

    loaded = load_optimizer(root, result.run_id)
    assert type(loaded.optimizer).__name__ == "DUO" and loaded.checkpoint.phase == "TOLD"
    u, y = loaded.optimizer.data
    np.testing.assert_array_equal(u, a.controls)
    np.testing.assert_array_equal(y, a.y)
    assert loaded.objective == cfg.objective
    with Store(root, readonly=True) as s:
        assert len(s.checkpoints(result.run_id)) == cfg.checkpoint.keep_last

    index = write_report(root, result.run_id)
    for name in ("progress.png", "pca.png", "timings.png"):
        assert (index.parent / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "best y" in index.read_text()


def test_pca_projection_is_orthogonal_and_ranked():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 5)) * np.array([5.0, 2.0, 0.1, 0.1, 0.1])
    scores, ratio = pca_2d(x)
    assert ratio[0] > ratio[1] > 0 and ratio.sum() > 0.95
    assert abs(np.corrcoef(scores.T)[0, 1]) < 1e-8
    assert pca_2d(x[:1])[0].shape == (1, 2)
    u = np.random.default_rng(1).uniform(-1, 1, size=(400, 300))
    assert abs(mean_pairwise_distance(u) - np.sqrt(2 / 3)) < 0.01  # E|u-v|^2 = 2d/3
    assert mean_pairwise_distance(np.zeros((3, 4))) == 0.0


def test_failed_controls_are_recorded_and_the_run_goes_on(tmp_path):
    cfg = load_config(
        overrides=[
            f"run_dir={str(tmp_path)!r}",
            "torch_threads=1",
            "optimizer.preset=test",
            FAST_DUO,
            "dispatch.backend=inprocess",
            "budget.iterations=1",
            "budget.evals_per_iteration=8",
            "objective.kind=python",
            "objective.factory='support.coord_objectives:faulty'",
            "objective.kwargs={threshold = 0.3}",
        ]
    )
    result = start_run(cfg, progress=_quiet(cfg))
    with Store(tmp_path, readonly=True) as s:
        rows = s.evaluations(result.run_id)
    failed = [r for r in rows if r.status == "FAILED"]
    assert failed and result.failed == len(failed) and result.evaluations == 16
    assert all(
        r.control[0] > 0.3 and r.reason.startswith("diverged") and r.y is None for r in failed
    )
    assert all(r.control[0] <= 0.3 for r in rows if r.status == "COMPLETE")
    _, y = load_optimizer(tmp_path, result.run_id).optimizer.data
    assert np.isnan(y).sum() == len(failed)


class _Killed(BaseException):  # noqa: N818 - stands for a SIGKILL, not an error
    """Ends a run the way a SIGKILL does, as far as the store sees it: neither an
    error (FAILED) nor an interruption (INTERRUPTED), so the row stays RUNNING."""


class _CrashAfter(InProcessEvaluator):
    """Raises (like a crash; ``crash``, a KeyboardInterrupt by default) after
    ``n`` batches of iteration ``it`` were delivered."""

    def __init__(self, spec, it: int, n: int, crash: type[BaseException] = KeyboardInterrupt):
        super().__init__(spec)
        self.it, self.n, self.calls, self.iteration = it, n, 0, -1
        self.crash = crash

    def map_batches(self, batches):
        self.iteration += 1
        for res in super().map_batches(batches):
            if self.iteration == self.it and self.calls == self.n:
                raise self.crash("simulated crash during dispatch")
            self.calls += self.iteration == self.it
            yield res


class _CrashInTraining(RunProgress):
    def phase(self, label, what):
        if label.startswith("iteration 2/") and what == "training":
            raise KeyboardInterrupt("simulated crash during training")
        super().phase(label, what)


def test_interrupted_dispatch_resumes_to_identical_data(tmp_path, reference):
    cfg = _config(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=_CrashAfter(cfg.objective, it=1, n=1), progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    p = run_progress(tmp_path, run.id)
    assert p.current_iteration == 1 and p.current_phase == "DISPATCHING" and p.evals_pending == 5
    with pytest.raises(StorageError, match="may only override dispatch"):
        resume_run(tmp_path, run.id, dispatch_overrides=("seed=4",))
    # where and how batches run may change on resume; the data may not
    result = resume_run(
        tmp_path, run.id, dispatch_overrides=("dispatch.batch_size=5",), progress=_quiet(cfg)
    )
    assert result.evaluations == 26
    assert_same_data(tmp_path, run.id, reference[0], reference[1].run_id)
    assert run_progress(tmp_path, run.id).run.status == "COMPLETE"
    with pytest.raises(StorageError, match="already complete"):
        resume_run(tmp_path, run.id)


def test_interrupted_training_resumes_to_identical_data(tmp_path, reference):
    cfg = _config(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, progress=_CrashInTraining(cfg.budget.total_evals, quiet=True))
    (run,) = list_runs(tmp_path)
    assert run_progress(tmp_path, run.id).evals_done == 18
    resume_run(tmp_path, run.id, progress=_quiet(cfg))
    assert_same_data(tmp_path, run.id, reference[0], reference[1].run_id)


def test_resume_refuses_corrupt_checkpoint_and_a_second_coordinator(tmp_path):
    cfg = _config(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=_CrashAfter(cfg.objective, it=1, n=0), progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    with Store(tmp_path, readonly=True) as s:
        latest = s.latest_checkpoint(run.id)
    ckpt = tmp_path / latest.path
    good = ckpt.read_bytes()
    ckpt.write_bytes(good[:-10] + b"0123456789")
    db = tmp_path / "duo.sqlite"
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    with pytest.raises(CheckpointError, match="it0001-proposed.pt.*is corrupt"):
        resume_run(tmp_path, run.id, progress=_quiet(cfg))
    ckpt.unlink()
    with pytest.raises(CheckpointError, match="is missing"):
        resume_run(tmp_path, run.id, progress=_quiet(cfg))
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    ckpt.write_bytes(good)
    with (
        RunLock(tmp_path / run.id),
        pytest.raises(StorageError, match="in use by another coordinator"),
    ):
        resume_run(tmp_path, run.id, progress=_quiet(cfg))
    assert resume_run(tmp_path, run.id, progress=_quiet(cfg)).evaluations == 26


def test_random_search_runs_through_the_same_loop(tmp_path):
    cfg = _config(tmp_path, "optimizer.method=random", duo=False)
    result = start_run(cfg, progress=_quiet(cfg))
    assert result.evaluations == 26
    assert type(load_optimizer(tmp_path, result.run_id).optimizer).__name__ == "RandomSearch"


def _workers(root, run_id):
    with Store(root, readonly=True) as store:
        return [(r.iteration, r.worker) for r in store.evaluations(run_id)]


def test_a_baseline_run_copies_the_d0_it_shares_and_equals_a_simulated_one(tmp_path):
    """`reuse_from`: a random-search baseline copies the DUO run's D_0 (same seed,
    bitwise equal control vectors) instead of simulating it, and its data equal those
    of the same baseline simulated from scratch; a donor whose D_0 differs (another
    seed) gives nothing, and a donor with another objective is refused."""
    root, fresh = tmp_path / "a", tmp_path / "b"
    main = start_run(_config(root), progress=_quiet(_config(root)))
    other_seed = start_run(_config(root, "seed=4"), progress=_quiet(_config(root)))
    control = _config(root, "optimizer.method=random", "name=c", duo=False)
    copied = start_run(control, progress=_quiet(control), reuse_from=main.run_id)
    alone = _config(fresh, "optimizer.method=random", "name=c", duo=False)
    simulated = start_run(alone, progress=_quiet(alone))
    assert_same_data(root, copied.run_id, fresh, simulated.run_id)
    assert result_rows(root, copied.run_id) == result_rows(fresh, simulated.run_id)
    workers = _workers(root, copied.run_id)
    assert [w for i, w in workers if i == 0] == [f"reused:{main.run_id}"] * 10
    assert not any(w.startswith("reused:") for i, w in workers if i > 0)
    # the broken variant: a donor whose D_0 is another draw copies nothing
    none = start_run(control, progress=_quiet(control), reuse_from=other_seed.run_id)
    assert_same_data(root, none.run_id, fresh, simulated.run_id)
    assert not any(w.startswith("reused:") for _, w in _workers(root, none.run_id))
    n_runs = len(list_runs(root))
    with pytest.raises(ValueError, match="another objective"):
        start_run(_config(root, "optimizer.method=random", "objective.dim=5", duo=False),
                  reuse_from=main.run_id)
    with pytest.raises(ValueError, match="no run"):
        start_run(control, reuse_from="nope")
    assert len(list_runs(root)) == n_runs


@pytest.mark.parametrize(
    "method, cls",
    [("cma", "CMAES"), ("multi_cma", "MultiCMAES"), ("diffbbo", "DiffBBO"), ("dibo", "DiBO"),
     ("autoqd", "AutoQD")],
)
def test_baseline_methods_run_and_resume_exactly(tmp_path, method, cls):
    """CMA-ES, Multi-CMA-ES and Diff-BBO through the same loop: an interrupted
    dispatch resumes to the same data as an uninterrupted run."""
    extra = (f"optimizer.method={method}",)
    if method == "multi_cma":
        extra += ("optimizer.options={n_instances = 2}",)
    if method == "dibo":
        extra += ("optimizer.options={epochs = 20, posterior_steps = 4}",)
    duo = method == "diffbbo"
    ref_root = tmp_path / "ref"
    cfg = _config(ref_root, *extra, duo=duo)
    ref = start_run(cfg, progress=_quiet(cfg))
    assert ref.evaluations == 26
    assert type(load_optimizer(ref_root, ref.run_id).optimizer).__name__ == cls
    root = tmp_path / "killed"
    cfg = _config(root, *extra, duo=duo)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=_CrashAfter(cfg.objective, it=1, n=1), progress=_quiet(cfg))
    (run,) = list_runs(root)
    resume_run(root, run.id, progress=_quiet(cfg))
    assert_same_data(root, run.id, ref_root, ref.run_id)
    # a complete run of one iteration, extended to two, is the two-iteration run
    short_root = tmp_path / "extended"
    cfg = _config(short_root, *extra, "budget.iterations=1", duo=duo)
    short = start_run(cfg, progress=_quiet(cfg))
    assert short.evaluations == 18
    resume_run(short_root, short.run_id, progress=_quiet(cfg), extend_to=2)
    assert_same_data(short_root, short.run_id, ref_root, ref.run_id)


def test_a_complete_run_extended_equals_a_run_started_with_the_larger_budget(tmp_path, reference):
    """`duo run --resume RUN --extend-to L`: DUO told nothing of its budget, so a
    finished one-iteration run driven on to two iterations holds the reference
    run's data bit for bit; its plan, status and versions say so, and a budget
    that is not larger is refused before anything is written."""
    import json

    cfg = _config(tmp_path, "budget.iterations=1")
    short = start_run(cfg, progress=_quiet(cfg))
    assert run_progress(tmp_path, short.run_id).run.status == "COMPLETE"
    db = tmp_path / "duo.sqlite"
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    for bad in (1, 0):
        with pytest.raises(StorageError, match="must be larger"):
            resume_run(tmp_path, short.run_id, progress=_quiet(cfg), extend_to=bad)
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    result = resume_run(tmp_path, short.run_id, progress=_quiet(cfg), extend_to=2)
    assert result.evaluations == 26
    assert_same_data(tmp_path, short.run_id, reference[0], reference[1].run_id)
    p = run_progress(tmp_path, short.run_id)
    assert p.run.status == "COMPLETE"
    assert (p.iterations_planned, p.evals_planned) == (2, 26)
    assert p.run.config.budget.iterations == 2
    folder = tmp_path / short.run_id
    assert json.loads((folder / "config.json").read_text())["budget"]["iterations"] == 2
    whats = [v["what"] for v in json.loads((folder / "versions.json").read_text())]
    assert whats == ["start", "extend to 2 iterations"]
    # the control: without the extension the same run would have stayed short
    with pytest.raises(StorageError, match="already complete"):
        resume_run(tmp_path, short.run_id)


def test_a_dead_coordinator_shows_as_stale_and_resume_takes_it_over(tmp_path):
    """A run whose coordinator died stays RUNNING in the store; without a
    heartbeat it reads STALE in `duo runs` (it used to say RUNNING for ever),
    while a live one, beating, reads RUNNING."""
    import sqlite3
    import time

    from typer.testing import CliRunner

    from coordinator.cli import app
    from coordinator.loop import STALE_AFTER_S, Heartbeat, liveness
    from coordinator.read_api import get_run

    cfg = _config(tmp_path, "optimizer.method=random", duo=False)
    with pytest.raises(_Killed):
        start_run(cfg, evaluator=_CrashAfter(cfg.objective, it=1, n=1, crash=_Killed),
                  progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    assert run.status == "RUNNING" and liveness(run) == "RUNNING"  # just died: not yet stale
    with sqlite3.connect(tmp_path / "duo.sqlite") as conn:
        conn.execute("UPDATE runs SET updated_at = datetime('now', '-1 hour')")
    old = get_run(tmp_path, run.id)
    assert liveness(old) == "STALE"
    out = CliRunner().invoke(app, ["runs", "--run-dir", str(tmp_path)], terminal_width=250)
    assert "STALE" in out.output, out.output
    # a live coordinator's heartbeat keeps it RUNNING
    beat = Heartbeat(tmp_path, run.id, interval_s=0.05)
    time.sleep(0.5)
    beat.stop()
    fresh = get_run(tmp_path, run.id)
    assert fresh.updated_at > old.updated_at and liveness(fresh) == "RUNNING"
    assert liveness(fresh, stale_after_s=-1.0) == "STALE" and STALE_AFTER_S >= 60
    resume_run(tmp_path, run.id, progress=_quiet(cfg))
    assert liveness(get_run(tmp_path, run.id)) == "COMPLETE"


def test_every_start_records_its_versions_and_a_resume_under_other_physics_is_refused(tmp_path):
    import json

    from coordinator.store import StorageError

    cfg = _config(tmp_path, "optimizer.method=random", duo=False)
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, evaluator=_CrashAfter(cfg.objective, it=1, n=1), progress=_quiet(cfg))
    (run,) = list_runs(tmp_path)
    path = tmp_path / run.id / "versions.json"
    (first,) = json.loads(path.read_text())
    assert first["what"] == "start" and first["code_version"].startswith("0.1.0")
    assert first["physics_version"] is None  # a test function: no simulator
    assert run.code_version == first["code_version"]
    # the run as if started by a simulator of other dynamics: resume refuses
    path.write_text(json.dumps([{**first, "physics_version": "0-old"}]))
    with pytest.raises(StorageError, match="mix two robots"):
        resume_run(tmp_path, run.id, progress=_quiet(cfg))
    path.write_text(json.dumps([first]))
    resume_run(tmp_path, run.id, progress=_quiet(cfg))
    assert [v["what"] for v in json.loads(path.read_text())] == ["start", "resume"]
