"""The API over a real store written with the coordinator's ``Store``, in
process (TestClient): ``GET /v1/best-controls/{run}`` of a run in the store is
kept per run and reused until the run's evaluations change, for a bounded
number of runs (the loads of the run's evaluations are counted); ``GET
/v1/runs/{run}`` shows each iteration's code versions.
"""

from __future__ import annotations

import numpy as np
import pytest
from api_fakes import KEY, fake_evaluate
from fastapi.testclient import TestClient

from api.app import create_app
from api.backends import StoreCatalog
from api.deps import Services
from api.service import JobManager, ModelRegistry
from api.settings import ApiSettings
from contract.objective import EvalStatus, EvaluationBatch
from coordinator import read_api
from coordinator.config import validate
from coordinator.store import Store

pytestmark = pytest.mark.timeout(60)

DIM = 216


def _config(root):
    return validate({
        "name": "cache", "run_dir": str(root), "seed": 1,
        "objective": {"kind": "benchmark", "name": "ackley", "dim": DIM},
        "optimizer": {"method": "random"},
        "budget": {"iterations": 3, "evals_per_iteration": 2, "initial_evals": 4},
        "dispatch": {"backend": "inprocess"},
    })


def _add(store: Store, run_id: str, index: int, ys: list[float | None]) -> np.ndarray:
    """Iteration ``index``: one candidate per ``ys`` entry, PENDING where None, else
    evaluated with that value (a NaN one FAILED)."""
    rng = np.random.default_rng(index)
    controls = rng.uniform(-1, 1, (len(ys), DIM))
    store.begin_iteration(run_id, index, len(ys))
    store.add_candidates(run_id, index, controls, train_s=0.0, propose_s=0.0, checkpoint=None)
    done = [i for i, y in enumerate(ys) if y is not None]
    if done:
        values = np.array([ys[i] for i in done], dtype=np.float64)
        ok = np.isfinite(values)
        store.record_results(run_id, index, done, EvaluationBatch(
            values=values,
            status=np.where(ok, EvalStatus.OK, EvalStatus.FAILED).astype(np.int8),
            reasons=tuple("" if o else "diverged" for o in ok), info={},
        ), worker="test", wall_s=0.0)
    return controls


def _run(store: Store, root, run_id: str) -> None:
    cfg = _config(root)
    store.create_run(run_id, cfg.to_json(), name=f"name-{run_id}", objective="ackley-216d",
                     method="random", dim=DIM, seed=1, iterations_planned=3,
                     evals_planned=8, code_version="test")


@pytest.fixture
def served(tmp_path, monkeypatch):
    """(client, store, load counter) of an app over a store of three runs, whose
    catalog keeps the best controls of at most two."""
    root = tmp_path / "runs"
    store = Store(root, create=True)
    for run_id in ("r1", "r2", "r3"):
        _run(store, root, run_id)
        _add(store, run_id, 0, [0.1, 0.5, float("nan"), 0.3])
    loads: list[str] = []
    real = read_api.evaluation_arrays

    def counted(root_, run_id):
        loads.append(run_id)
        return real(root_, run_id)

    monkeypatch.setattr(read_api, "evaluation_arrays", counted)
    settings = ApiSettings(api_keys=(KEY,), runs_dir=root)
    catalog = StoreCatalog(root, best_cache_runs=2)
    services = Services(models=ModelRegistry(), catalog=catalog,
                        jobs=JobManager(fake_evaluate, settings))
    with TestClient(create_app(settings, services)) as client:
        client.headers["X-API-Key"] = KEY
        yield client, store, loads
    services.jobs.shutdown()
    store.close()


def _values(r) -> list[float]:
    assert r.status_code == 200, r.text
    assert r.json()["source"] == "store"
    return [c["value"] for c in r.json()["controls"]]


def test_best_controls_are_loaded_once_until_the_run_changes(served):
    """The second request (and one by the run's name) is answered without a
    load; a candidate added (PENDING) makes the next request load again with
    the same answer; its result written makes the next load again and
    answer it first.

    Failed on two broken variants: (a) no cache (``best_controls`` loading on
    every request): 3 loads after the first three requests, not 1; (b) the
    entry kept by run id alone (the version not compared): after the rows
    were added still 1 load (so the result written later would never have
    been answered)."""
    client, store, loads = served
    first = client.get("/v1/best-controls/r1")
    assert _values(first) == [0.5, 0.3, 0.1] and loads == ["r1"]
    assert client.get("/v1/best-controls/r1").json() == first.json()
    assert client.get("/v1/best-controls/name-r1").json() == first.json()
    assert loads == ["r1"]

    _add(store, "r1", 1, [None, None])  # rows added, no result yet
    assert _values(client.get("/v1/best-controls/r1")) == [0.5, 0.3, 0.1]
    assert loads == ["r1", "r1"]
    assert _values(client.get("/v1/best-controls/r1")) == [0.5, 0.3, 0.1]
    assert loads == ["r1", "r1"]

    batch = EvaluationBatch(values=np.array([0.9]), status=np.array([EvalStatus.OK], np.int8),
                            reasons=("",), info={})
    store.record_results("r1", 1, [1], batch, worker="test", wall_s=0.0)
    assert _values(client.get("/v1/best-controls/r1")) == [0.9, 0.5, 0.3, 0.1]
    assert loads == ["r1", "r1", "r1"]


def test_the_cache_keeps_a_bounded_number_of_runs(served):
    """With room for two runs, asking for r1, r2, r3 drops r1 (the least
    recently used): r2 and r3 are answered again without a load, r1 is
    loaded again. Unknown runs are 404 and load nothing.

    Failed with the bound removed (no eviction): r1 answered without a
    load, 3 loads in all instead of 4."""
    client, _, loads = served
    for run_id in ("r1", "r2", "r3", "r2", "r3"):
        assert _values(client.get(f"/v1/best-controls/{run_id}")) == [0.5, 0.3, 0.1]
    assert loads == ["r1", "r2", "r3"]
    assert _values(client.get("/v1/best-controls/r1")) == [0.5, 0.3, 0.1]
    assert loads == ["r1", "r2", "r3", "r1"]
    assert client.get("/v1/best-controls/nope").status_code == 404
    assert len(loads) == 4


def test_the_run_detail_shows_each_iterations_versions(served):
    """Iteration 0 recorded its versions (as every iteration since store
    revision 0002 does): the run detail shows them as stored; iteration 1,
    stored without (as before that revision), shows null.

    Failed with the versions left out of ``StoreCatalog.run`` (the field at
    its default): iteration 0's versions were null."""
    client, store, _ = served
    made_with = {"package_version": "0.9.1", "sim_digest": "a" * 64,
                 "git_describe": "v0.9.1-3-gabcdef0-dirty", "deps_digest": "b" * 64}
    store.set_iteration_versions("r2", 0, made_with)
    _add(store, "r2", 1, [0.2, 0.4])
    r = client.get("/v1/runs/r2")
    assert r.status_code == 200, r.text
    its = r.json()["iterations"]
    assert [i["iteration"] for i in its] == [0, 1]
    assert its[0]["versions"] == made_with
    assert its[1]["versions"] is None
    stored = [i.versions for i in read_api.iteration_stats(store.root, "r2")]
    assert stored[0] == made_with and set(stored[1].values()) == {None}
