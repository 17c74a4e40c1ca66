"""Exploratory screen: do surrogate-gradient refinement and the elite frame move DUO's
batches onto its incumbent, and does that help? (development seeds only).

    python -m experiments.duo_refine.screen --objective ackley20 --seeds 0,1,2 \
        [--methods duo,refine,frame,both,frame_uniform,frame_fold,cma] \
        [--json experiments/duo_refine/ackley20.json]
    python -m experiments.duo_refine.screen --objective ackley200 --seeds 0,1,2 ...
    python -m experiments.duo_refine.screen --objective rastrigin200 --seeds 0,1 \
        --methods duo,frame,cma,cma20 --json experiments/duo_refine/rastrigin200.json

Protocols:

* ``ackley20``: shifted-rotated Ackley-20, instance 0 for every seed (as
  ``configs/compare_ackley20.toml``): a uniform D_0 of 100, then 9 batches of
  100 (1,000 evaluations); DUO at the ``test`` network preset.
* ``ackley200``: Ackley-200 on DiBO's domain [-5, 10]^d (``ackley_dibo``,
  ``experiments/dibo_protocol``): D_0 of 200, batches of 100 to 2,000
  evaluations; DUO at ``local`` with 400/200 Adam steps per fit.
* ``rastrigin200``: the same on Rastrigin-200 on DiBO's domain [-5, 5]^d
  (``rastrigin_dibo``; its optimum, 0, is the box centre where CMA-ES starts).

DUO is the adopted one (w = 4, a top-500 fit window; rank ȳ at ``local``)
with ``refine`` (refine_steps 10, radius 0.1 √d, lr 0.02, UCB), ``frame``
(elite_frame: best 10 % of the fit set, ±2 std, floor 0.05), ``both``,
``frame_uniform`` (the frame with ``uniform_share = 0.05``: 5 of every 100
uniform in the box), ``frame_fold`` (the frame with ``frame_warm_fold``: the
warm start carried into each refit's frame), ``pool`` (a candidate pool of
Î = 10 I instead of 3 I, the same acquisition), or neither (``duo``); ``cma``
is ``duo.cma_es.CMAES`` (x0 = 0, σ0 = 0.3, population = batch; its first
generation is its D_0), ``cma20`` the same with population 20 and σ0 = 0.1
(the strongest of ``cma_probe`` on Ackley-200). Per run: best f after every batch, and the batches'
geometry (``experiments.reference_runs.run_geometry``:
the batch's smallest and median distance to the incumbent / √d and its
mean |u|). A rerun with the same ``--json`` skips the runs already there.
Seeds >= 100 are refused: they belong to the pre-registered confirmation.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from experiments._common import emit, parser

PROTOCOLS = {
    "ackley20": {"name": "ackley_sr", "dim": 20, "n_init": 100, "batch": 100, "budget": 1000,
                 "preset": "test", "duo": {}},
    "ackley200": {"name": "ackley_dibo", "dim": 200, "n_init": 200, "batch": 100,
                  "budget": 2000, "preset": "local",
                  "duo": {"denoiser_steps": 400, "surrogate_steps": 200}},
    "rastrigin200": {"name": "rastrigin_dibo", "dim": 200, "n_init": 200, "batch": 100,
                     "budget": 2000, "preset": "local",
                     "duo": {"denoiser_steps": 400, "surrogate_steps": 200}},
}
#: the strongest centre-started CMA-ES of ``cma_probe`` on Ackley-200 at 2,000
#: evaluations (population 20, σ0 0.1; cma_probe.json)
CMA20 = {"popsize": 20, "sigma0": 0.1}
ADOPTED = {"guidance_scale": 4.0, "fit_window": 500, "fit_window_rule": "top"}
REFINE = {"refine_steps": 10, "refine_radius": 0.1, "refine_lr": 0.02, "refine_score": "ucb"}
FRAME = {"elite_frame": True, "elite_fraction": 0.1, "elite_width": 2.0, "elite_floor": 0.05}
UNIFORM = {"uniform_share": 0.05}
FOLD = {"frame_warm_fold": True}
#: a larger candidate pool: Î/I = 10 instead of the paper's 3 (sampling is cheap beside a fit)
POOL = {"proposal_ratio": 10.0}
VARIANTS = {"duo": {}, "refine": REFINE, "frame": FRAME, "both": {**REFINE, **FRAME},
            "frame_uniform": {**FRAME, **UNIFORM}, "frame_fold": {**FRAME, **FOLD},
            "pool": POOL}


def _run(method: str, proto: dict, seed: int) -> dict:
    from duo import DUO, DUOConfig, make_benchmark
    from duo.cma_es import CMAES
    from experiments.reference_runs.run_geometry import geometry

    obj = make_benchmark(proto["name"], proto["dim"], seed=0)
    if method in ("cma", "cma20"):
        kw = CMA20 if method == "cma20" else {"popsize": proto["batch"]}
        opt = CMAES(proto["dim"], seed=seed, **kw)
        sizes = [kw["popsize"]] * (proto["budget"] // kw["popsize"])
    else:
        cfg = DUOConfig.preset(proto["preset"], dim=proto["dim"], seed=seed, threads=1,
                               **{**proto["duo"], **ADOPTED, **VARIANTS[method]})
        opt = DUO(cfg)
        sizes = [proto["n_init"]] + [proto["batch"]] * (
            (proto["budget"] - proto["n_init"]) // proto["batch"])
    curve, its, moved, t0 = [], [], [], time.perf_counter()
    for i, size in enumerate(sizes):
        u = np.asarray(opt.ask(size), dtype=np.float64)
        opt.tell(u, np.asarray(obj.evaluate(u).values, dtype=np.float64))
        curve.append(float(opt.best()[1]))
        its.append(np.full(size, i))
        if getattr(opt, "last_refine", None) and i > 0:
            moved.append(float(np.mean(opt.last_refine["moved"])))
        print(f"  {method} seed {seed}: {sum(sizes[:i + 1])} evals, best {curve[-1]:+.3f}",
              flush=True)
    u_all, y_all = opt.data
    rows = geometry(u_all, y_all, np.concatenate(its), every=1)
    return {"final": curve[-1], "curve": curve, "wall_s": time.perf_counter() - t0,
            "geometry": rows, "refine_moved": moved}


def _last(run: dict, key: str, k: int = 3) -> float:
    """Mean of a geometry figure over the run's last k batches."""
    return float(np.mean([r[key] for r in run["geometry"][-k:]]))


def summary(figures: dict) -> str:
    """The markdown table of the runs in ``figures``."""
    runs = figures["runs"]
    methods = [m for m in [*VARIANTS, "cma", "cma20"] if any(k.startswith(m + "/") for k in runs)]
    seeds = sorted({int(k.split("/")[1]) for k in runs})
    lines = ["| method | best f, seeds " + ", ".join(map(str, seeds)) + " | mean | "
             "to incumbent min / median (last 3 batches, / √d) | mean \\|u\\| (last 3) | "
             "batch std per coordinate (last 3) |",
             "|---|---|---|---|---|---|"]
    for m in methods:
        got = [runs.get(f"{m}/{s}") for s in seeds]
        have = [r for r in got if r]
        finals = ", ".join("—" if r is None else f"{r['final']:.2f}" for r in got)
        lines.append(
            f"| {m} | {finals} | {np.mean([r['final'] for r in have]):.2f} | "
            f"{np.mean([_last(r, 'to_best_min') for r in have]):.2f} / "
            f"{np.mean([_last(r, 'to_best_median') for r in have]):.2f} | "
            f"{np.mean([_last(r, 'mean_abs_u') for r in have]):.3f} | "
            f"{np.mean([_last(r, 'coord_sd') for r in have]):.3f} |")
    return "\n".join(lines)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--objective", choices=sorted(PROTOCOLS), default="ackley20")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--methods", default="duo,refine,frame,both,cma")
    ap.add_argument("--summary-only", action="store_true")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    if any(s >= 100 for s in seeds):
        raise SystemExit("seeds >= 100 are reserved for the pre-registered confirmation")
    methods = args.methods.split(",")
    unknown = set(methods) - {*VARIANTS, "cma", "cma20"}
    if unknown:
        raise SystemExit(f"unknown methods {sorted(unknown)}: use {[*VARIANTS, 'cma', 'cma20']}")
    proto = PROTOCOLS[args.objective]
    figures = {"objective": args.objective, "protocol": proto, "adopted": ADOPTED,
               "variants": VARIANTS, "runs": {}}
    if args.json is not None and Path(args.json).exists():
        figures["runs"] = json.loads(Path(args.json).read_text()).get("runs", {})
    if not args.summary_only:
        import torch

        torch.set_num_threads(1)
        for seed in seeds:
            for m in methods:
                key = f"{m}/{seed}"
                if key in figures["runs"]:
                    continue
                figures["runs"][key] = _run(m, proto, seed)
                emit(figures, args.json)
    print(summary(figures))
    emit(figures, args.json)


if __name__ == "__main__":
    main()
