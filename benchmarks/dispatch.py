"""Dispatch throughput and the per-iteration time budget of the coordinator.

    python -m benchmarks.dispatch [--quick] [--json PATH]

1. Evaluations per second of the CyberOctopus objective (``fast`` preset)
   in-process with one numba thread (the reference: what one Ray actor
   gets), with 1 Ray worker and with 2 Ray workers, and
   the scaling efficiency rate(2) / (2 rate(1)). Workers are warmed (compiled)
   before timing; every evaluator sees the same controls.
2. A short run of the ``local`` preset (real DUO, real simulator, Ray with 2
   workers, a real SQLite store) and its per-iteration breakdown into
   train, propose, simulate and persist, read back from the store.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks._common import emit, parser
from coordinator.config import OctopusObjective, load_config
from coordinator.loop import start_run
from coordinator.progress import RunProgress
from coordinator.read_api import iteration_stats
from workers import InProcessEvaluator
from workers.ray_pool import RayEvaluator, ensure_ray


def _rate(evaluator, controls: np.ndarray, batch_size: int) -> float:
    """Evaluations per second over ``controls`` [1/s]."""
    t0 = time.perf_counter()
    res = evaluator.evaluate(controls, batch_size=batch_size)
    dt = time.perf_counter() - t0
    if not res.ok.any():
        raise RuntimeError("every benchmark control failed")
    return len(controls) / dt


def throughput(n_controls: int, batch_size: int) -> dict[str, float]:
    spec = OctopusObjective(preset="fast")
    controls = np.random.default_rng(0).uniform(-1, 1, size=(n_controls, 216))
    out: dict[str, float] = {}
    # The reference runs with one numba thread, as each Ray actor does
    # (cpus_per_worker = 1), so the ratio shows the cost of Ray itself.
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        with InProcessEvaluator(spec) as ev:
            out["inprocess_evals_per_s"] = _rate(ev, controls, batch_size)
    finally:
        numba.set_num_threads(threads)
    owns = ensure_ray(None, 2)
    try:
        for workers in (1, 2):
            with RayEvaluator(spec, num_workers=workers, max_in_flight=2) as ev:
                out[f"ray{workers}_evals_per_s"] = _rate(ev, controls, batch_size)
    finally:
        if owns:
            import ray

            ray.shutdown()
    out["scaling_efficiency_2_workers"] = out["ray2_evals_per_s"] / (2 * out["ray1_evals_per_s"])
    out["ray1_vs_inprocess"] = out["ray1_evals_per_s"] / out["inprocess_evals_per_s"]
    return out


def breakdown(quick: bool) -> dict[str, object]:
    """A short run of the ``local`` preset; --quick also shortens DUO's training."""
    if quick:
        settings = [
            "budget.iterations=1",
            "budget.evals_per_iteration=8",
            "budget.initial_evals=8",
            "optimizer.options={denoiser_steps = 200, surrogate_steps = 100}",
        ]
    else:
        settings = ["budget.iterations=2"]
    with tempfile.TemporaryDirectory(prefix="duo-dispatch-") as tmp:
        cfg = load_config(preset_name="local", overrides=[f"run_dir={tmp!r}", *settings])
        t0 = time.perf_counter()
        result = start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True))
        wall = time.perf_counter() - t0
        its = iteration_stats(Path(tmp), result.run_id)
    rows = [
        {
            "iteration": it.index,
            "n": it.n_candidates,
            "train_s": it.train_s,
            "propose_s": it.propose_s,
            "simulate_s": it.simulate_s,
            "persist_s": it.persist_s,
            "checkpoint_s": it.checkpoint_s,
        }
        for it in its
    ]
    label = (
        f"{cfg.budget.n_initial} initial + {cfg.budget.iterations} x "
        f"{cfg.budget.evals_per_iteration}, settings {settings}"
    )
    return {"local_run_wall_s": wall, "local_iterations": rows, "local_budget": label}


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    n = 8 if args.quick else 24
    figures: dict[str, object] = {"controls": n, "batch_size": 2}
    figures.update(throughput(n, batch_size=2))
    print(f"octopus fast, {n} controls, batches of 2:")
    print(f"  in-process, 1 thread (reference) {figures['inprocess_evals_per_s']:.2f} evals/s")
    print(
        f"  Ray, 1 worker                    {figures['ray1_evals_per_s']:.2f} evals/s "
        f"({figures['ray1_vs_inprocess']:.2f}x in-process)"
    )
    print(
        f"  Ray, 2 workers                   {figures['ray2_evals_per_s']:.2f} evals/s "
        f"(scaling efficiency {100 * figures['scaling_efficiency_2_workers']:.0f} %)"
    )
    figures.update(breakdown(args.quick))
    print(f"local preset, {figures['local_budget']}, wall {figures['local_run_wall_s']:.1f} s:")
    print("  it    n   train_s  propose_s  simulate_s  persist_s  checkpoint_s")
    for r in figures["local_iterations"]:
        print(
            f"  {r['iteration']:2d} {r['n']:4d} {r['train_s']:9.2f} {r['propose_s']:10.2f} "
            f"{r['simulate_s']:11.2f} {r['persist_s']:10.3f} {r['checkpoint_s']:13.3f}"
        )
    emit(figures, args.json)


if __name__ == "__main__":
    main()
