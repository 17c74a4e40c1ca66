"""Latency and throughput of ``POST /v1/samples`` over loopback HTTP.

Each request samples 64 controls at K = 64 diffusion steps on the CPU (the
real app, real uvicorn, a real DUO at the ``local`` preset's network size),
from 1, 8 and 32 concurrent clients. The reference, measured in the same
run, is the same work called in-process without HTTP or JSON
(``DUO.sample`` + ``DUO.predict`` + the direction rotation); the ratio says
what the service layer costs on top of the model.

    python -m benchmarks.api [--quick] [--json PATH] [--torch-threads N]
    python -m benchmarks.api --frames [--quick] [--json PATH]
    python -m benchmarks.api --refusals [--quick] [--json PATH]

``--frames`` measures ``POST /v1/trajectories`` instead (the studio's frames
endpoint): ms per request for one control at the optimisation preset
``medium`` (the shipped model, real uvicorn), toward 0 degrees (2
simulations, one recorded) and 90 degrees (3), against the same simulations
called in-process.

``--refusals`` measures how fast the service refuses an edit whose channel
pattern is 1 MB long (422, the pattern over its 64-character limit): ms per
request over real HTTP, against ``json.loads`` of the same body in-process
(the least any server must spend on it). The API's tests bound it only by
the 1 s probe timeout; this is where its speed is tracked.

Then the resident memory and load time of serving a paper-size model from a
run's checkpoint against a bundle (``benchmarks.serving_memory``).

The model is trained for a few steps only on Ackley values of random controls:
sampling cost does not depend on how well it is trained, only on its size.
"""

from __future__ import annotations

import math
import threading
import time

import httpx
import numpy as np

from benchmarks._common import emit, parser

N_SAMPLES = 64
KEY = "benchmark-key-0123456789"


def _model(torch_threads: int | None):
    import torch

    from duo import DUO, DUOConfig, make_benchmark
    from sim.control import DIM

    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    cfg = DUOConfig.preset(
        "local", dim=DIM, diffusion_steps=64, denoiser_steps=20, surrogate_steps=20, seed=0
    )
    duo = DUO(cfg)
    u = np.random.default_rng(0).uniform(-1, 1, (256, DIM))
    duo.tell(u, make_benchmark("ackley", DIM).evaluate(u).values)
    duo.fit()
    return duo


def _percentiles(lat_s: list[float]) -> dict[str, float]:
    a = np.asarray(lat_s) * 1e3
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "n": len(a),
    }


def _load(url: str, clients: int, per_client: int) -> dict[str, float]:
    """``clients`` threads, each with its own connection, ``per_client`` requests each."""
    lat: list[float] = []
    errors: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(clients + 1)

    def client(i: int) -> None:
        with httpx.Client(base_url=url, headers={"X-API-Key": KEY}, timeout=600.0) as c:
            c.get("/v1/health")  # connect before the clock starts
            barrier.wait()
            for j in range(per_client):
                t0 = time.perf_counter()
                r = c.post(
                    "/v1/samples",
                    json={"n": N_SAMPLES, "seed": 1000 * i + j, "direction_deg": 30.0},
                )
                dt = time.perf_counter() - t0
                with lock:
                    (lat.append(dt) if r.status_code == 200 else errors.append(r.text[:200]))

    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"{len(errors)} failed requests, first: {errors[0]}")
    return {
        "clients": clients,
        **_percentiles(lat),
        "throughput_req_s": len(lat) / wall,
        "throughput_controls_s": N_SAMPLES * len(lat) / wall,
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch threads of the server (default torch's)",
    )
    p.add_argument(
        "--frames", action="store_true", help="measure POST /v1/trajectories instead"
    )
    p.add_argument(
        "--refusals", action="store_true", help="measure the refusal of a 1 MB channel pattern"
    )
    args = p.parse_args()
    if args.frames:
        _frames(args)
        return
    import torch

    from api.app import create_app
    from api.deps import Services
    from api.server import serve_in_thread
    from api.service import ModelRegistry, ServedModel
    from api.settings import ApiSettings
    from sim.symmetry import direction_control

    duo = _model(args.torch_threads)
    served = ServedModel(
        run="bench",
        iteration=1,
        objective="ackley-216d",
        preset="local",
        observations=256,
        diffusion_steps=64,
        guidance_scale=duo.config.guidance_scale,
        model=duo,
    )
    settings = ApiSettings(api_keys=(KEY,), max_samples=N_SAMPLES)
    app = create_app(settings, Services(models=ModelRegistry([served]), catalog=None, jobs=None))

    if args.refusals:
        _refusals(args, app)
        return
    reps = 5 if args.quick else 20
    y = duo.y_range[1]
    duo.sample(N_SAMPLES, y, seed=0)  # warm-up
    ref = []
    for i in range(reps):
        t0 = time.perf_counter()
        u = duo.sample(N_SAMPLES, y, seed=i)
        duo.predict(u)
        direction_control(u, math.radians(30.0))
        ref.append(time.perf_counter() - t0)
    reference = _percentiles(ref)
    print(
        f"DUO local preset (width {duo.config.denoiser_width}, E = {duo.config.n_denoisers}, "
        f"K = {duo.config.diffusion_steps}), torch threads {torch.get_num_threads()}"
    )
    print(
        f"reference, in-process sample({N_SAMPLES}) + predict + rotate: "
        f"p50 {reference['p50_ms']:.1f} ms, p99 {reference['p99_ms']:.1f} ms"
    )

    per_client = {1: reps, 8: 2 if args.quick else 4, 32: 1 if args.quick else 2}
    rows = []
    with serve_in_thread(app) as url:
        with httpx.Client(base_url=url, headers={"X-API-Key": KEY}, timeout=600.0) as c:
            size = len(c.post("/v1/samples", json={"n": N_SAMPLES, "seed": 0}).content)
        for clients, n in per_client.items():
            row = _load(url, clients, n)
            row["p50_vs_reference"] = row["p50_ms"] / reference["p50_ms"]
            rows.append(row)
            print(
                f"{clients:>3} clients x {n:>2} requests: "
                f"p50 {row['p50_ms']:8.1f} ms  p99 {row['p99_ms']:8.1f} ms  "
                f"{row['throughput_req_s']:6.2f} req/s "
                f"({row['throughput_controls_s']:7.1f} controls/s)  "
                f"p50/reference {row['p50_vs_reference']:.2f}"
            )
    print(
        f"response size: {size / 1e6:.2f} MB for {N_SAMPLES} controls "
        "(flat, rotated, per arm, predictions)"
    )
    from benchmarks.serving_memory import measure

    print("serving a paper-size model (fresh processes):")
    memory = measure(20_000 if args.quick else 180_000)
    emit(
        {
            "benchmark": "api",
            "serving_memory": memory,
            "quick": args.quick,
            "n_samples": N_SAMPLES,
            "diffusion_steps": 64,
            "torch_threads": torch.get_num_threads(),
            "reference": reference,
            "response_bytes": size,
            "concurrency": rows,
        },
        args.json,
    )


def _refusals(args, app) -> None:
    """ms to refuse a 1 MB channel pattern over HTTP, against json.loads of it."""
    import json

    from api.server import serve_in_thread

    pattern = "arm*" + "*?a?z*?" * (2**20 // 7)
    body = json.dumps({"controls": [[0.0] * 216],
                       "constraints": [{"channels": [pattern], "value": 0.0}]}).encode()
    reps = 5 if args.quick else 20
    ref = []
    for _ in range(reps):
        t0 = time.perf_counter()
        json.loads(body)
        ref.append(time.perf_counter() - t0)
    reference = _percentiles(ref)
    lat = []
    with serve_in_thread(app) as url:
        with httpx.Client(base_url=url, headers={"X-API-Key": KEY}, timeout=60.0) as c:
            c.get("/v1/health")  # the connection is open before the clock starts
            for _ in range(reps + 1):
                t0 = time.perf_counter()
                r = c.post("/v1/edits", content=body,
                           headers={"content-type": "application/json"})
                lat.append(time.perf_counter() - t0)
                if r.status_code != 422:
                    raise SystemExit(f"expected 422, got {r.status_code}: {r.text[:200]}")
    row = _percentiles(lat[1:])  # the first request is a warm-up
    ratio = row["p50_ms"] / reference["p50_ms"]
    print(f"1 MB channel pattern ({len(body) / 1e6:.2f} MB body), {reps} requests: refused "
          f"422 in p50 {row['p50_ms']:.1f} ms, p99 {row['p99_ms']:.1f} ms over HTTP; "
          f"json.loads of the body p50 {reference['p50_ms']:.1f} ms; ratio {ratio:.1f}")
    emit({"benchmark": "api_refusals", "quick": args.quick, "body_bytes": len(body),
          "reference_json_loads": reference, "refusal_http": row,
          "p50_vs_reference": ratio}, args.json)


def _frames(args) -> None:
    """ms per ``POST /v1/trajectories`` of one medium control, and the simulations alone."""
    import tempfile

    from api.app import create_app
    from api.server import serve_in_thread
    from api.settings import ApiSettings
    from coordinator.bundles import SHIPPED_MODEL, from_bundle
    from sim.objective import boundary_control
    from sim.octopus import evaluate_batch
    from sim.symmetry import direction_control

    u = from_bundle(SHIPPED_MODEL).model.best_u[:1]
    reps = 3 if args.quick else 10
    evaluate_batch(u, "medium", record=True)  # compile / load the kernels, settle the plant
    sims = {}
    for deg in (0.0, 90.0):
        lat = []
        for _ in range(reps):
            t0 = time.perf_counter()
            if deg:
                evaluate_batch(direction_control(u, math.radians(deg)), "medium", record=True)
                evaluate_batch(u, "medium")
            else:
                evaluate_batch(u, "medium", record=True)
            evaluate_batch(boundary_control(u), "medium")
            lat.append(time.perf_counter() - t0)
        sims[deg] = _percentiles(lat)
    settings = ApiSettings(
        api_keys=(KEY,), serve_models=(SHIPPED_MODEL,), runs_dir=tempfile.mkdtemp(),
        torch_threads=1, eval_isolation="thread",
    )
    rows = []
    with serve_in_thread(create_app(settings)) as url:
        with httpx.Client(base_url=url, headers={"X-API-Key": KEY}, timeout=600.0) as c:
            for deg in (0.0, 90.0):
                body = {"controls": u.tolist(), "sim_preset": "medium", "direction_deg": deg,
                        "max_frames": 60}
                first = c.post("/v1/trajectories", json=body)  # warm-up
                first.raise_for_status()
                lat = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    c.post("/v1/trajectories", json=body).raise_for_status()
                    lat.append(time.perf_counter() - t0)
                row = {"direction_deg": deg, **_percentiles(lat),
                       "simulations": sims[deg], "response_bytes": len(first.content),
                       "frames": first.json()["frames"], "cost": first.json()["cost"]}
                row["p50_vs_simulations"] = row["p50_ms"] / sims[deg]["p50_ms"]
                rows.append(row)
                print(
                    f"POST /v1/trajectories, 1 medium control, {deg:g} deg, {row['frames']} "
                    f"frames: p50 {row['p50_ms']:.0f} ms, p99 {row['p99_ms']:.0f} ms; the "
                    f"simulations alone p50 {sims[deg]['p50_ms']:.0f} ms "
                    f"(x{row['p50_vs_simulations']:.2f}); {len(first.content) / 1e3:.0f} kB, "
                    f"cost {row['cost']:g} medium equivalents"
                )
    emit({"benchmark": "api_frames", "quick": args.quick, "rows": rows}, args.json)


if __name__ == "__main__":
    main()
