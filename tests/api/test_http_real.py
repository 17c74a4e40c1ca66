"""End to end over real HTTP (uvicorn on a loopback port) and in-process, against the
model of a small real coordinator run, its store and the real simulator."""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest
from api_fakes import KEY
from fastapi.testclient import TestClient
from support.polling import wait_for

from api.app import create_app
from sim.control import DIM, constraint_preset

pytestmark = pytest.mark.timeout(300)

ARM = 27
DPHI_DEG = 45.0


def _restored(real_run):
    """The run's latest checkpoint restored independently of the API."""
    from coordinator.checkpoint import load_checkpoint
    from coordinator.store import Store
    from duo import DUO

    root, run_id = real_run
    with Store(root, readonly=True) as store:
        ckpt = [c for c in store.checkpoints(run_id) if not c.deleted][-1]
        return DUO.from_state_dict(load_checkpoint(store.root, ckpt), device="cpu"), ckpt.iteration


def _a_delta_p_gamma(u: np.ndarray, phi_deg: float) -> np.ndarray:
    """u_phi = A_delta P^gamma u written out from the paper, independently of sim.symmetry."""
    k = math.floor(phi_deg / DPHI_DEG + 0.5)
    gamma, delta = k % 8, phi_deg - k * DPHI_DEG
    blocks = u.reshape(-1, 8, ARM)
    # P maps [u1..u8] to [u8, u1, ..., u7]: arm m gets arm m-1's block
    p_gamma = np.concatenate([blocks[:, 8 - gamma :], blocks[:, : 8 - gamma]], axis=1)
    shift = 1 if delta > 0 else 7  # P^{sgn delta}; P^{-1} = P^7
    p_next = np.concatenate([p_gamma[:, 8 - shift :], p_gamma[:, : 8 - shift]], axis=1)
    w = abs(delta) / DPHI_DEG
    return ((1 - w) * p_gamma + w * p_next).reshape(-1, DIM)


def test_health_ready_models(http, real_run):
    assert http.get("/v1/health", headers={"X-API-Key": ""}).json()["status"] == "ok"
    ready = http.get("/v1/ready")
    assert ready.status_code == 200, ready.text
    assert {c["name"] for c in ready.json()["checks"]} == {"model", "store"}
    model, iteration = _restored(real_run)
    (info,) = httpx.get(f"{http.base_url}/v1/models").json()["models"]  # no key needed
    assert info["run"] == real_run[1] and info["iteration"] == iteration
    assert (info["y_min"], info["y_max"]) == model.served().y_range  # the range it was trained on
    assert info["objective"] == "octopus-fast" and info["preset"] == "test" and info["dim"] == DIM
    assert info["observations"] == 12 and info["diffusion_steps"] == 64


def test_auth_over_http(real_server):
    body = {"n": 1, "seed": 0}
    assert httpx.post(f"{real_server}/v1/samples", json=body).status_code == 401
    for wrong in ("duo-dev-key", KEY[:-1], KEY + "0", "x" * 200):
        r = httpx.post(f"{real_server}/v1/samples", json=body, headers={"X-API-Key": wrong})
        assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
    assert httpx.get(f"{real_server}/v1/runs").status_code == 401
    ok = httpx.post(f"{real_server}/v1/samples", json=body, headers={"X-API-Key": KEY}, timeout=60)
    assert ok.status_code == 200


def test_samples_are_duos_samples(http, real_run):
    model, _ = _restored(real_run)
    y_min, y_max = model.served().y_range
    r = http.post(
        "/v1/samples", json={"n": 6, "seed": 11, "target_fraction": 0.75, "guidance_scale": 1.5}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["target"] == pytest.approx(y_min + 0.75 * (y_max - y_min))
    got = np.array([s["control"] for s in body["samples"]])
    # the served samples: the best 6 of a pool of 4 x 6 by the served ranking
    from coordinator.bundles import BUNDLE_TOP
    from duo.served import serve_samples

    out = serve_samples(model.served(best=BUNDLE_TOP), 6, body["target"], 1.5, 11)
    want = out["u"]
    np.testing.assert_array_equal(got, want)  # JSON round-trips float64 exactly
    pool = model.sample(24, body["target"], guidance_scale=1.5, seed=11)
    assert all(any(np.array_equal(g, p) for p in pool) for g in got)
    np.testing.assert_array_equal([s["rank_score"] for s in body["samples"]], out["score"])
    assert np.all(np.diff(out["score"]) <= 0)  # best first
    mu, sigma = model.predict(want)
    np.testing.assert_array_equal([s["prediction"]["mean"] for s in body["samples"]], mu)
    np.testing.assert_array_equal([s["prediction"]["std"] for s in body["samples"]], sigma)
    assert np.all(np.abs(got) <= 1.0)


@pytest.mark.parametrize("phi_deg", [0.0, 30.0, 45.0, 100.0, -60.0, 200.5, 337.5])
def test_sampled_direction_controls_are_a_delta_p_gamma(http, phi_deg):
    base = http.post("/v1/samples", json={"n": 4, "seed": 5}).json()
    r = http.post("/v1/samples", json={"n": 4, "seed": 5, "direction_deg": phi_deg}).json()
    canonical = np.array([s["control"] for s in base["samples"]])
    np.testing.assert_array_equal(np.array([s["control"] for s in r["samples"]]), canonical)
    u_phi = np.array([s["control_phi"] for s in r["samples"]])
    # equal up to the rounding of the blend weight |delta|/dphi (degrees here, radians in the API)
    np.testing.assert_allclose(u_phi, _a_delta_p_gamma(canonical, phi_deg), rtol=0, atol=1e-12)
    assert abs(r["delta_deg"]) <= DPHI_DEG / 2
    assert math.remainder(r["gamma"] * DPHI_DEG + r["delta_deg"] - phi_deg, 360.0) == pytest.approx(
        0, abs=1e-9
    )
    s0 = r["samples"][0]
    assert s0["structured"]["arm3"]["OM+"]["width"] == s0["control_phi"][2 * ARM + 5 * 3 + 1]


@pytest.mark.parametrize("preset", ["muscles_x0.75", "suction_x0.25", "arms_1357_off"])
def test_edits_satisfy_presets_exactly(http, preset):
    originals = [
        s["control"] for s in http.post("/v1/samples", json={"n": 3, "seed": 2}).json()["samples"]
    ]
    r = http.post(
        "/v1/edits", json={"controls": originals, "preset": preset, "seed": 4, "resample_steps": 2}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    u = np.array(originals)
    mask, values = constraint_preset(preset, u)
    edited = np.array([c["edited"] for c in body["controls"]])
    np.testing.assert_array_equal(edited[:, mask], values[:, mask])  # exact, not approximately
    np.testing.assert_array_equal(
        np.array([c["constrained"] for c in body["controls"]])[:, mask], values[:, mask]
    )
    assert np.all(np.abs(edited) <= 1.0)
    assert not np.array_equal(edited[:, ~mask], u[:, ~mask])  # the free channels were re-generated
    assert all(c["max_violation"] == 0.0 for c in body["controls"])
    assert len(body["constrained_channels"]) == int(mask.sum())


def test_edit_with_channel_bounds_and_values(http):
    originals = [
        s["control"] for s in http.post("/v1/samples", json={"n": 2, "seed": 8}).json()["samples"]
    ]
    r = http.post(
        "/v1/edits",
        json={
            "controls": originals,
            "seed": 1,
            "noise_level": 0.25,
            "resample_steps": 1,
            "constraints": [
                {"channels": ["arm3.*.amp"], "value": -1.0},
                {"channels": ["arm*.LM?.phase"], "lower": -0.25, "upper": 0.25},
                {"channels": [0, 1], "upper": -0.5},
            ],
        },
    )
    assert r.status_code == 200, r.text
    edited = np.array([c["edited"] for c in r.json()["controls"]])
    amp3 = [2 * ARM + 3 * e for e in range(9)]
    assert np.all(edited[:, amp3] == -1.0)
    lm_phase = [m * ARM + 3 * e + 2 for m in range(8) for e in range(4)]
    assert np.all(np.abs(edited[:, lm_phase]) <= 0.25)
    assert np.all(edited[:, :2] <= -0.5)


def _evaluate(http, controls, modifiers=None) -> dict:
    """POST an evaluation job and wait for it; returns the finished job."""
    body = {"controls": [list(map(float, c)) for c in controls]}
    if modifiers is not None:
        body["modifiers"] = modifiers
    r = http.post("/v1/evaluations", json=body)
    assert r.status_code == 202 and r.json()["status"] in ("queued", "running"), r.text
    location = r.headers["location"]
    deadline = time.monotonic() + 120
    while (job := http.get(location, params={"wait_s": 5}).json())["status"] not in (
        "done",
        "failed",
    ):
        assert time.monotonic() < deadline
    assert job["status"] == "done", job
    return job


def test_evaluate_job_matches_the_simulator(http):
    from sim.objective import CrawlObjective
    from sim.octopus import PlantModifiers

    u = [
        s["control_phi"]
        for s in http.post("/v1/samples", json={"n": 2, "seed": 9}).json()["samples"]
    ]
    mods = {"suction_scale": 0.25, "disabled_arms": [3]}
    job = _evaluate(http, u, mods)
    assert job["sim_preset"] == "fast" and job["modifiers"]["disabled_arms"] == [3]
    direct = CrawlObjective(
        "fast", PlantModifiers(suction_scale=0.25, disabled_arms=(3,)), lam=0.8
    ).evaluate(np.array(u))
    got = [res["value"] for res in job["results"]]
    np.testing.assert_array_equal(got, direct.values)  # same simulator, deterministic
    assert job["results"][0]["info"]["dx_m"] == direct.info["dx_m"][0]


def test_a_running_job_is_cancelled_over_http_and_the_next_one_runs(http):
    """The real server runs jobs in a child process (a thread cannot interrupt the
    simulator's compiled code): DELETE on a running
    job kills it (cancelled, within seconds), and the next job gets a fresh
    process and completes."""
    u = np.random.default_rng(5).uniform(-1, 1, (4, 216)).tolist()
    r = http.post("/v1/evaluations", json={"controls": u})
    location = r.headers["location"]
    deadline = time.monotonic() + 120
    while http.get(location).json()["status"] == "queued":
        assert time.monotonic() < deadline
        time.sleep(0.02)
    t0 = time.monotonic()
    gone = http.delete(location)
    assert gone.status_code == 200 and gone.json()["status"] == "cancelled", gone.text
    assert time.monotonic() - t0 < 6.0
    assert http.get(location).json()["status"] == "cancelled"
    job = _evaluate(http, u[:1])
    assert job["results"][0]["status"] == "ok"


@pytest.mark.parametrize(
    "mods, plant",
    [
        ({"muscle_scale": 0.75}, {"muscle_scale": 0.75}),
        ({"friction": 2.0}, {"friction": (0.2, 0.2, 0.3)}),  # 2 x the nominal kinetic
    ],
)
def test_every_modifier_completes_and_matches_the_simulator(http, mods, plant):
    """Friction through the API once always failed (one number against three
    coefficients); each modifier now completes and equals a direct simulation."""
    from sim.objective import CrawlObjective
    from sim.octopus import PlantModifiers, get_preset

    assert get_preset("fast").floor_kinetic == (0.10, 0.10, 0.15)
    u = [s["control_phi"] for s in http.post("/v1/samples", json={"n": 1, "seed": 5}).json()[
        "samples"]]
    job = _evaluate(http, u, mods)
    want = CrawlObjective("fast", PlantModifiers(**plant), lam=0.8).evaluate(np.array(u))
    got = [res["value"] for res in job["results"]]
    np.testing.assert_allclose(got, want.values, rtol=0, atol=1e-12)
    nominal = CrawlObjective("fast", lam=0.8).evaluate(np.array(u)).values
    assert not np.allclose(got, nominal)  # the modifier changed the crawl


def test_evaluations_use_the_runs_lambda_and_equal_its_store(http, real_run):
    """The run was made with λ = 0.8: the API's values for the run's own controls
    are the store's values bit for bit (with λ = 0.5 they would differ)."""
    from coordinator.read_api import evaluation_arrays
    from sim.objective import CrawlObjective

    root, run_id = real_run
    arrays = evaluation_arrays(root, run_id)
    ok = np.flatnonzero(np.isfinite(arrays.y))[:3]
    job = _evaluate(http, arrays.controls[ok])
    got = np.array([res["value"] for res in job["results"]])
    np.testing.assert_array_equal(got, arrays.y[ok])
    default_lam = CrawlObjective("fast").evaluate(arrays.controls[ok]).values
    assert not np.allclose(default_lam, arrays.y[ok])  # the test can tell λ apart


def test_runs_over_http(http, real_run):
    runs = http.get("/v1/runs").json()["runs"]
    assert [r["run"] for r in runs] == [real_run[1]]
    detail = http.get(f"/v1/runs/{real_run[1]}").json()
    assert detail["summary"]["evaluations_done"] == 12 and detail["summary"]["status"] == "COMPLETE"
    assert [i["iteration"] for i in detail["iterations"]] == [0, 1]
    assert detail["iterations"][1]["n_candidates"] == 4
    by_name = http.get("/v1/runs/api-e2e").json()
    assert by_name["summary"]["run"] == real_run[1]
    r = http.get("/v1/runs/nope")
    assert r.status_code == 404 and "no run" in r.json()["detail"]


def test_in_process_client_same_answers(real_settings, http):
    body = {"n": 3, "seed": 21, "direction_deg": 12.5}
    with TestClient(create_app(real_settings), headers={"X-API-Key": KEY}) as client:
        local = client.post("/v1/samples", json=body).json()
    assert local == http.post("/v1/samples", json=body).json()


@pytest.fixture
def anyio_backend():
    return "asyncio"


@pytest.mark.anyio
async def test_asgi_transport(real_settings):
    app = create_app(real_settings)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://api") as client:
            r = await client.post("/v1/samples", json={"n": 2}, headers={"X-API-Key": KEY})
            assert r.status_code == 200 and len(r.json()["samples"]) == 2
            r = await client.post("/v1/samples", json={"n": 65}, headers={"X-API-Key": KEY})
            assert r.status_code == 422 and "limit of 64" in r.json()["detail"]


def _rss_mb() -> float:
    """Resident memory of this process [MB] (Linux)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def _chunks(total: int, size: int = 1 << 20):
    sent = 0
    while sent < total:
        n = min(size, total - sent)
        sent += n
        yield b"[" + b"0," * (n // 2 - 1) + b"0]" if n >= 4 else b" " * n


def test_an_unauthenticated_or_oversized_chunked_body_is_refused_unread(real_server):
    """A 64 MB chunked body without a key was read and parsed (5.3 s,
    +390 MB) before the key was checked, and Content-Length was the only size
    check. Now the key is checked first and the body is counted as it comes."""
    import httpx

    big = 64 * 2**20
    # the server runs in this process (serve_in_thread): its resident memory is ours
    rss_before = _rss_mb()
    with httpx.Client(base_url=real_server, timeout=60.0) as client:
        t0 = time.monotonic()
        r = client.post("/v1/samples", content=_chunks(big),
                        headers={"content-type": "application/json"})
        no_key_s = time.monotonic() - t0
        assert r.status_code == 401 and r.headers["content-type"].startswith(
            "application/problem+json")
        assert r.headers["www-authenticate"] == "ApiKey"
        grew_mb = _rss_mb() - rss_before
        # a liveness probe during it answers
        assert client.get("/v1/health").status_code == 200
        r = client.post("/v1/samples", content=_chunks(big),
                        headers={"content-type": "application/json", "X-API-Key": KEY})
        assert r.status_code == 413 and "above the limit" in r.json()["detail"]
        # a normal request still works after both
        ok = client.post("/v1/samples", json={"n": 1, "seed": 1}, headers={"X-API-Key": KEY})
        assert ok.status_code == 200, ok.text
    print(f"refused a 64 MB chunked body without a key in {no_key_s:.3f} s; "
          f"resident memory grew {grew_mb:.1f} MB")
    assert no_key_s < 1.0, no_key_s  # 0.14 s measured on the loaded 2-core machine
    assert grew_mb < 20, grew_mb


def test_samples_and_edits_whose_client_left_while_queued_never_run(real_settings, monkeypatch,
                                                                    caplog):
    """Over real HTTP with the real model: sample A holds the model (held at
    the start of its sampling by the test), then a sample B and an edit E
    queue for the model's lock, each on a raw socket that the client then
    closes. Both leave the lock's line within 1 s (measured 0.05 s) and
    the model never runs for them: once A is let go and answered, sample C
    and edit F run next, and the model saw A, C and F only; no sample or
    edit is left in progress and the lock is free.

    Failed with the cancellation removed (``ServedModel.locked`` passing
    ``cancelled=None`` to the lock): "B and E still waiting 1 s after their
    clients closed"; they stayed in the line until A ended and were then
    sampled and edited for nobody (the model ran for A, B, E, C, F). Each
    left as a ClientGone, logged once (so not through some other error)."""
    import logging

    import duo.served
    from api.server import serve_in_thread

    real_sample = duo.served.serve_samples
    seen: list[str] = []
    go = threading.Event()

    def spy_sample(model, n, target, guidance_scale, seed):
        seen.append(f"sample {seed}")
        if len(seen) == 1:
            assert go.wait(60)
        return real_sample(model, n, target, guidance_scale, seed)

    monkeypatch.setattr(duo.served, "serve_samples", spy_sample)
    headers = {"X-API-Key": KEY}

    def edit_body(seed: int) -> dict:
        return {"controls": [[0.1] * DIM], "preset": "muscles_x0.75", "seed": seed,
                "resample_steps": 2}

    app = create_app(real_settings)
    caplog.set_level(logging.INFO, logger="api.errors")
    try:
        with serve_in_thread(app) as url, ThreadPoolExecutor(1) as pool:
            served = app.state.services.models.get(None)
            real_edit = served.model.edit

            def spy_edit(*args, **kwargs):
                seen.append(f"edit {kwargs['seed']}")
                return real_edit(*args, **kwargs)

            monkeypatch.setattr(served.model, "edit", spy_edit)
            lock, queues = served.lock, app.state.key_queues
            a = pool.submit(httpx.post, f"{url}/v1/samples", json={"n": 2, "seed": 1},
                            headers=headers, timeout=120)
            assert wait_for(lambda: seen == ["sample 1"], 60), seen
            host, _, port = url.removeprefix("http://").partition(":")
            socks = []
            try:
                for path, body in (("/v1/samples", {"n": 2, "seed": 2}),
                                   ("/v1/edits", edit_body(5))):
                    data = json.dumps(body).encode()
                    sock = socket.create_connection((host, int(port)))
                    socks.append(sock)
                    sock.sendall(f"POST {path} HTTP/1.1\r\nHost: t\r\nX-API-Key: {KEY}\r\n"
                                 f"Content-Type: application/json\r\nContent-Length: "
                                 f"{len(data)}\r\n\r\n".encode() + data)
                    assert wait_for(lambda n=len(socks): len(lock._waiting) == n, 10)
            finally:
                for sock in socks:
                    sock.close()
            t0 = time.monotonic()
            left = wait_for(lambda: not lock._waiting, 1.0)
            left_s = time.monotonic() - t0
            go.set()
            assert a.result(120).status_code == 200
            c = httpx.post(f"{url}/v1/samples", json={"n": 2, "seed": 3}, headers=headers,
                           timeout=120)
            f = httpx.post(f"{url}/v1/edits", json=edit_body(6), headers=headers, timeout=120)
            in_progress = [queues.in_progress(kind, KEY) for kind in ("samples", "edits")]
            free = not lock.locked()
    finally:
        go.set()
    print(f"B and E {'left the line' if left else 'still waiting'} {left_s * 1000:.0f} ms "
          f"after their clients closed; the model ran: {seen}")
    assert left, "B and E still waiting 1 s after their clients closed"
    assert c.status_code == 200, c.text
    assert f.status_code == 200, f.text
    assert seen == ["sample 1", "sample 3", "edit 6"]
    assert in_progress == [0, 0] and free
    gone = [r.getMessage() for r in caplog.records if "closed the connection" in r.getMessage()]
    assert len(gone) == 2 and {m.split(":")[0] for m in gone} == {
        "POST /v1/samples", "POST /v1/edits"}, gone
