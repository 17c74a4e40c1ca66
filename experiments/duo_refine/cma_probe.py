"""Exploratory: how strong can CMA-ES be on Ackley-200 at the screen's budget?

    python -m experiments.duo_refine.cma_probe --json experiments/duo_refine/cma_probe.json

Our CMA-ES (``duo.cma_es.CMAES``, started at the box's centre) on the
screen's objective (``ackley_dibo``, d = 200, 2,000 evaluations, development
seeds 0-2) for populations 100 / 20 / 19 (pycma's default at d = 200) and
σ0 0.3 / 0.15 / 0.1 on [-1, 1]: the best f per seed, so that a variant's
"ahead of CMA-ES" names the CMA-ES it is ahead of.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from duo import make_benchmark
from duo.cma_es import CMAES

SETTINGS = ((100, 0.3), (100, 0.15), (100, 0.1), (20, 0.3), (20, 0.15), (20, 0.1), (19, 0.3))


def best_f(objective, dim: int, seed: int, popsize: int, sigma0: float, budget: int) -> float:
    opt = CMAES(dim, seed=seed, popsize=popsize, sigma0=sigma0)
    n = 0
    while n < budget:
        u = np.asarray(opt.ask(popsize))
        opt.tell(u, np.asarray(objective.evaluate(u).values))
        n += popsize
    return float(opt.best()[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objective", default="ackley_dibo")
    ap.add_argument("--dim", type=int, default=200)
    ap.add_argument("--budget", type=int, default=2000)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    obj = make_benchmark(a.objective, a.dim, seed=0)
    seeds = [int(s) for s in a.seeds.split(",")]
    out = {"objective": a.objective, "dim": a.dim, "budget": a.budget, "seeds": seeds,
           "runs": {}}
    for pop, s0 in SETTINGS:
        finals = [best_f(obj, a.dim, s, pop, s0, a.budget) for s in seeds]
        out["runs"][f"pop{pop}_sigma{s0}"] = finals
        print(f"population {pop:3d}, sigma0 {s0:4.2f}: "
              + ", ".join(f"{v:.3f}" for v in finals) + f"  mean {np.mean(finals):.3f}",
              flush=True)
    if a.json is not None:
        a.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
