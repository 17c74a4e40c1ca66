"""The API over a real store written with the coordinator's ``Store``, in
process (TestClient): ``GET /v1/best-controls/{run}`` of a run in the store is
kept per run and reused until the run's evaluations change, for a bounded
number of runs (the loads of the run's evaluations are counted); ``GET
/v1/runs/{run}`` shows each iteration's code versions (their build details,
over real HTTP, to admin keys only).
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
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


OTHER = "another-catalog-key-5432"


@pytest.fixture
def slow_store(tmp_path, monkeypatch):
    """(start(**settings) -> base URL, loads, gate) over a real HTTP server and
    a store of one run whose evaluation loads are counted and wait for
    ``gate`` (set by default)."""
    import contextlib

    from api.server import serve_in_thread

    root = tmp_path / "runs"
    store = Store(root, create=True)
    _run(store, root, "r1")
    _add(store, "r1", 0, [0.1, 0.5, float("nan"), 0.3])
    loads: list[str] = []
    gate = threading.Event()
    gate.set()
    real = read_api.evaluation_arrays

    def slow(root_, run_id):
        loads.append(run_id)
        assert gate.wait(30)
        time.sleep(0.3)
        return real(root_, run_id)

    monkeypatch.setattr(read_api, "evaluation_arrays", slow)
    stack = contextlib.ExitStack()

    def start(**changes) -> str:
        settings = ApiSettings(api_keys=(KEY, OTHER), runs_dir=root, **changes)
        services = Services(models=ModelRegistry(), catalog=StoreCatalog(root),
                            jobs=JobManager(fake_evaluate, settings))
        stack.callback(services.jobs.shutdown)
        return stack.enter_context(serve_in_thread(create_app(settings, services)))

    try:
        yield start, loads, gate
    finally:
        gate.set()
        stack.close()
        store.close()


def _get_all(url: str, path: str, key: str, n: int) -> list[httpx.Response]:
    with httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=60,
                      limits=httpx.Limits(max_connections=n + 2)) as c, \
            ThreadPoolExecutor(n) as pool:
        return list(pool.map(lambda _: c.get(path), range(n)))


def test_concurrent_misses_of_one_run_share_one_load(slow_store):
    """20 concurrent requests for the best controls of an uncached run (each
    load taking 0.3 s here) all answer 200 with the same answer after one
    load of its evaluations.

    Failed with the single flight removed (each miss loading on its own, as
    before): the 20 requests made 17 loads (the review measured 5 with the
    loads at their real speed)."""
    start, loads, _ = slow_store
    url = start(max_pending_best_controls_per_key=20)
    answers = _get_all(url, "/v1/best-controls/r1", KEY, 20)
    print(f"20 concurrent misses: {len(loads)} loads")
    assert [r.status_code for r in answers] == [200] * 20
    assert all(_values(r) == [0.5, 0.3, 0.1] for r in answers)
    assert loads == ["r1"]


def test_best_controls_are_limited_per_key_off_the_shared_pool(slow_store):
    """With the per-key limit at 2 and the load held, key A's 6 concurrent
    requests: 2 admitted, 4 answered 429 (``Retry-After: 2``) at once; key
    B's ``GET /v1/runs/r1`` answers 200 meanwhile. Released, A's 2 answer 200.

    Failed with the route's work back in the shared pool (no ``run_pooled``:
    ``anyio.to_thread.run_sync`` of it, as a synchronous route): no 429, all
    6 waited for the load and answered 200."""
    start, loads, gate = slow_store
    gate.clear()
    url = start(max_pending_best_controls_per_key=2)
    with ThreadPoolExecutor(1) as one:
        pending = one.submit(_get_all, url, "/v1/best-controls/r1", KEY, 6)
        deadline = time.monotonic() + 10
        while not loads and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.5)  # the others are answered (429) or waiting
        t0 = time.monotonic()
        other = httpx.get(f"{url}/v1/runs/r1", headers={"X-API-Key": OTHER}, timeout=10)
        other_s = time.monotonic() - t0
        gate.set()
        answers = pending.result(60)
    codes = sorted(r.status_code for r in answers)
    print(f"A: {codes}; B's run detail {other.status_code} in {other_s * 1000:.0f} ms")
    assert other.status_code == 200
    assert codes == [200] * 2 + [429] * 4
    assert all(r.headers["retry-after"] == "2" for r in answers if r.status_code == 429)
    assert loads == ["r1"]


def test_not_found_answers_name_no_filesystem_path(served, tmp_path):
    """A run neither in the store by id nor by name is 404 for the runs and
    best-controls endpoints, and the detail names the run but not the store's
    directory (it is logged instead).

    Failed with the old message (``... in {runs_dir}``): the detail held the
    temporary directory's path."""
    client, _, _ = served
    for path in ("/v1/runs/nope", "/v1/best-controls/nope"):
        r = client.get(path)
        assert r.status_code == 404, r.text
        detail = r.json()["detail"]
        assert "'nope'" in detail and "run store" in detail
        assert str(tmp_path) not in detail and "/" not in detail.split("'nope'")[1]
    assert str(tmp_path) not in StoreCatalog(tmp_path / "runs")._no_paths(
        f"no run 'x' in {tmp_path / 'runs' / 'store.db'}; hint")


def test_build_details_of_a_run_are_for_admin_keys_only(tmp_path):
    """Over real HTTP to a production-mode server with a plain key and an
    admin key (``admin_keys``): ``GET /v1/runs/{run}`` shows the admin key
    each iteration's ``git_describe`` and ``deps_digest`` as stored, and the
    plain key null for both, with the package version and the simulator
    digest (and everything else) the same for both. An iteration stored
    without versions is null for both.

    Failed with the route answering every key the admin's view (the
    ``may_see_build`` check removed): the plain key got
    ``v0.9.1-3-gabcdef0-dirty``."""
    from api.server import serve_in_thread

    root = tmp_path / "runs"
    with Store(root, create=True) as store:
        _run(store, root, "r1")
        _add(store, "r1", 0, [0.1, 0.5])
        made_with = {"package_version": "0.9.1", "sim_digest": "a" * 64,
                     "git_describe": "v0.9.1-3-gabcdef0-dirty", "deps_digest": "b" * 64}
        store.set_iteration_versions("r1", 0, made_with)
        _add(store, "r1", 1, [0.2])
    settings = ApiSettings(mode="production", api_keys=(KEY, OTHER), admin_keys=(OTHER,),
                           runs_dir=root)
    services = Services(models=ModelRegistry(), catalog=StoreCatalog(root), jobs=None)
    with serve_in_thread(create_app(settings, services)) as url:
        plain = httpx.get(f"{url}/v1/runs/r1", headers={"X-API-Key": KEY}, timeout=30)
        admin = httpx.get(f"{url}/v1/runs/r1", headers={"X-API-Key": OTHER}, timeout=30)
    services.close()
    assert plain.status_code == 200 and admin.status_code == 200, (plain.text, admin.text)
    mine, theirs = plain.json(), admin.json()
    assert theirs["iterations"][0]["versions"] == made_with
    assert mine["iterations"][0]["versions"] == {
        **made_with, "git_describe": None, "deps_digest": None}
    assert "abcdef0" not in plain.text and "b" * 64 not in plain.text
    assert [i["versions"] for i in mine["iterations"][1:]] == [None]
    assert [i["versions"] for i in theirs["iterations"][1:]] == [None]
    for view in (mine, theirs):
        for it in view["iterations"]:
            it.pop("versions")
    assert mine == theirs


def test_a_failed_runs_error_names_no_filesystem_path(served, tmp_path):
    """A run's stored error (what the coordinator wrote when it failed) names
    the files it failed on; the runs list and the run detail answer it with
    the store's directory and any other absolute path replaced.

    Failed with the error passed through as stored: both paths were answered."""
    client, store, _ = served
    store.set_run_status("r2", "FAILED", error=(
        f"OSError: [Errno 28] No space left on device: '{tmp_path / 'runs' / 'r2' / 'c.pt'}' "
        "(from /opt/duo/coordinator/loop.py)"))
    listed = {r["run"]: r for r in client.get("/v1/runs").json()["runs"]}
    for error in (listed["r2"]["error"], client.get("/v1/runs/r2").json()["summary"]["error"]):
        assert error.startswith("OSError: [Errno 28] No space left on device"), error
        assert str(tmp_path) not in error and "/opt" not in error and "/" not in error, error
