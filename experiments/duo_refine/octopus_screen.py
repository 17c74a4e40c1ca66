"""The octopus screen's figures: best f against evaluations and the batches' geometry, per run.

    python -m experiments.duo_refine.octopus_screen LABEL=RUN_DIR [LABEL=RUN_DIR ...]
        [--json experiments/duo_refine/octopus_screen.json]

Each RUN_DIR holds one run's store (``duo run --run-dir``; read-only here).
Per run: the best f after 200, 500, 1,000, 1,500 and 2,000 evaluations (in
proposal order, failed evaluations never best), the final best, and the
geometry of the last 3 batches (``experiments.reference_runs.run_geometry``:
the batch's smallest and median distance to the incumbent / √d, its mean |u|
and per-coordinate standard deviation, and how far its centroid moved over
the last 5 iterations / √d).
"""

from __future__ import annotations

import numpy as np

from experiments._common import emit, parser

CHECKPOINTS = (200, 500, 1000, 1500, 2000)
GEOMETRY = ("to_best_min", "to_best_median", "mean_abs_u", "coord_sd", "centroid_moved_5")


def figures(run_dir: str) -> dict:
    """One run's best-so-far checkpoints and last-3-batch geometry."""
    from coordinator.read_api import evaluation_arrays, list_runs
    from coordinator.store import COMPLETE
    from experiments.reference_runs.run_geometry import geometry

    (run,) = list_runs(run_dir)
    a = evaluation_arrays(run_dir, run.id)
    y = np.where(a.status == COMPLETE, a.y, np.nan)
    order = np.lexsort((a.candidate, a.iteration))
    best = np.fmax.accumulate(np.where(np.isfinite(y[order]), y[order], -np.inf))
    rows = geometry(a.controls, y, a.iteration, every=1)
    last = rows[-3:]
    return {
        "run": run.id, "status": run.status, "evaluations": int(len(y)),
        "failed": int(np.sum(~np.isfinite(y))),
        "best": float(best[-1]),
        "best_at": {str(n): float(best[n - 1]) for n in CHECKPOINTS if n <= len(best)},
        "last3": {k: (None if any(r[k] is None for r in last)
                      else float(np.mean([r[k] for r in last]))) for k in GEOMETRY},
        "rows": rows,
    }


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    args = ap.parse_args()
    out = {}
    for spec in args.runs:
        label, sep, run_dir = spec.partition("=")
        if not sep or not label or not run_dir:
            raise SystemExit(f"expected LABEL=RUN_DIR, got {spec!r}")
        out[label] = figures(run_dir)
    print("| run | " + " | ".join(f"{n:,}" for n in CHECKPOINTS)
          + " | to incumbent min / median (/ √d) | mean \\|u\\| | sd | centroid moved (5 it) |")
    print("|---|" + "---|" * (len(CHECKPOINTS) + 4))
    for label, f in out.items():
        at = " | ".join(f"{f['best_at'][str(n)]:.3f}" if str(n) in f["best_at"] else "—"
                        for n in CHECKPOINTS)
        g = f["last3"]
        moved = "—" if g["centroid_moved_5"] is None else f"{g['centroid_moved_5']:.3f}"
        print(f"| {label} | {at} | {g['to_best_min']:.2f} / {g['to_best_median']:.2f} | "
              f"{g['mean_abs_u']:.3f} | {g['coord_sd']:.3f} | {moved} |")
    emit(out, args.json)


if __name__ == "__main__":
    main()
