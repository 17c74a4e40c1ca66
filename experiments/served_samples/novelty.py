"""How novel are the served samples? Distance to the nearest of the model's best controls.

    python -m experiments.served_samples.novelty
        [--samples experiments/served_samples/served_samples.json]
        [--model models/octopus-medium.pt]

Reads the held-out samples' ``scores.nearest`` (minus the Euclidean distance
to the nearest of the bundle's 64 best controls, written by
``served_samples``) and the bundle's ``best_u``; prints the median distance
for the best controls to each other, the samples, their served quarter (top
by the served ``rank_score``) and uniform random controls. No simulation.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=Path,
                    default=Path("experiments/served_samples/served_samples.json"))
    ap.add_argument("--model", type=Path, default=Path("models/octopus-medium.pt"))
    args = ap.parse_args()
    from coordinator.bundles import resolve
    from duo.served import nearest_distance

    best = np.asarray(resolve(args.model, None, None).model.best_u, dtype=np.float64)
    within = [nearest_distance(best[i : i + 1], np.delete(best, i, 0))[0]
              for i in range(len(best))]
    print(f"the {len(best)} best, to the nearest other: median {np.median(within):.2f}, "
          f"smallest {np.min(within):.2f}")
    for key, rows in json.loads(args.samples.read_text())["samples"].items():
        if "nearest" not in rows.get("scores", {}):
            continue
        near = -np.asarray(rows["scores"]["nearest"], dtype=np.float64)
        served = np.asarray(rows["scores"]["served"], dtype=np.float64)
        top = np.argsort(-served)[: len(near) // 4]
        print(f"{key} ({len(near)}): median {np.median(near):.2f}, smallest {near.min():.2f}; "
              f"served quarter median {np.median(near[top]):.2f}")
    rand = np.random.default_rng(0).uniform(-1, 1, (256, best.shape[1]))
    print(f"uniform random (256): median {np.median(nearest_distance(rand, best)):.2f}")


if __name__ == "__main__":
    main()
