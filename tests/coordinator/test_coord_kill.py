"""SIGKILL the coordinator process (real CLI, real SQLite, real Ray), resume, compare.

The finished data of a killed-and-resumed run must equal, bit for bit, those
of an uninterrupted run with the same seed: same candidates, same values,
nothing lost, nothing duplicated.
"""

from __future__ import annotations

import pytest
from support.kill_resume import (
    assert_identical,
    duo_cli,
    kill_when,
    query,
    reference_arrays,
    resume,
    write_config,
)

from coordinator.read_api import list_runs, run_progress


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return reference_arrays(tmp_path_factory.mktemp("ref"))


@pytest.mark.slow  # 80 s; the in-process SIGKILL below and tests/coordinator/test_coord_ray.py
# (a killed worker, infrastructure failures left pending and resumed) stay in the default suite
@pytest.mark.timeout(420)
def test_sigkill_during_dispatch_with_ray_then_resume(tmp_path, reference):
    cfg = write_config(tmp_path, "ray", 0.25)
    db = tmp_path / "runs" / "duo.sqlite"
    proc = duo_cli("run", "--config", str(cfg), "--run-dir", str(db.parent), "--quiet")
    # iteration 1 is being dispatched: some of its results are in, some are not
    kill_when(
        proc,
        db,
        "SELECT 1 FROM evaluations WHERE iteration = 1 GROUP BY iteration "
        "HAVING SUM(status = 'PENDING') > 0 AND SUM(status = 'COMPLETE') > 0",
    )
    (run,) = list_runs(db.parent)
    before = run_progress(db.parent, run.id)
    assert before.current_iteration == 1 and before.current_phase == "DISPATCHING"
    assert 0 < before.evals_pending < 12
    resume(db.parent, run.id)
    assert_identical(db.parent, run.id, reference)


@pytest.mark.timeout(300)
def test_sigkill_during_training_then_resume(tmp_path, reference):
    cfg = write_config(tmp_path, "inprocess", 0.0)
    db = tmp_path / "runs" / "duo.sqlite"
    proc = duo_cli("run", "--config", str(cfg), "--run-dir", str(db.parent), "--quiet")
    kill_when(proc, db, "SELECT 1 FROM iterations WHERE \"index\" = 2 AND phase = 'TRAINING'")
    (run,) = list_runs(db.parent)
    p = run_progress(db.parent, run.id)
    # killed before iteration 2 proposed anything: its candidates are not stored
    assert p.current_iteration == 2 and p.current_phase == "TRAINING" and p.evals_done == 24
    assert not query(db, "SELECT 1 FROM evaluations WHERE iteration = 2")
    resume(db.parent, run.id)
    assert_identical(db.parent, run.id, reference)
