"""Would DUO's last proposals crawl better pushed back out from the centre? (exploratory)

    python -m experiments.duo_variants.expanded_batches --stores DIR
        [--runs confirm-duo-s100,...] [--factors 1.1111,1.25] [--json PATH]

Reads the last batch (100 controls and their stored f at ``medium40``) of
each named confirmation run from its store, ``DIR/<run>/duo.sqlite`` (the
frozen checkout's ``runs/confirmation``; the stores are not committed),
scales every control as clip(u / ρ) for each ρ in ``1 / --factors``
(ρ = 0.9 and 0.8: undoing a pull toward the centre of that size,
``sampler_contraction``), re-simulates them at ``medium40`` (λ 0.5, arm
lengths) and prints, per run and factor, the batch's median, the mean of its
10 best and its best, beside the stored batch's and the run's incumbent
before the batch. A descriptive screen on stored batches, not an optimiser.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments._common import emit, parser


def _last_batch(run_dir: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """The last iteration's controls and f (failed as -inf), and the best f before it."""
    from coordinator.read_api import evaluation_arrays, list_runs
    from coordinator.store import COMPLETE

    (run,) = list_runs(run_dir)
    a = evaluation_arrays(run_dir, run.id)
    y = np.where((a.status == COMPLETE) & np.isfinite(a.y), a.y, -np.inf)
    last = a.iteration == a.iteration.max()
    return a.controls[last], y[last], float(y[~last].max())


def _summary(f: np.ndarray) -> dict[str, float]:
    top = np.sort(f)[::-1]
    return {"median": float(np.median(f)), "top10": float(top[:10].mean()), "best": float(top[0])}


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--runs", default="confirm-duo-s100,confirm-duo-s102,confirm-duo-s104")
    ap.add_argument("--factors", default="1.1111,1.25")
    ap.add_argument("--stores", type=Path, required=True)
    args = ap.parse_args()
    from sim.objective import CrawlObjective

    obj = CrawlObjective("medium40", lam=0.5, units="arm_length", threads=2)
    factors = [float(v) for v in args.factors.split(",")]
    out = []
    for name in args.runs.split(","):
        u, y, incumbent = _last_batch(args.stores / name)
        row = {"run": name, "incumbent": incumbent, "stored": _summary(y),
               "mean_abs_u": float(np.abs(u).mean())}
        print(f"{name}: incumbent {incumbent:+.3f}; last batch mean |u| "
              f"{row['mean_abs_u']:.3f}, stored median {row['stored']['median']:+.3f} "
              f"top-10 {row['stored']['top10']:+.3f} best {row['stored']['best']:+.3f}",
              flush=True)
        for k in factors:
            v = np.clip(u * k, -1.0, 1.0)
            f = obj.evaluate(v).values
            s = _summary(np.where(np.isfinite(f), f, -np.inf))
            s["mean_abs_u"] = float(np.abs(v).mean())
            s["n_failed"] = int(np.sum(~np.isfinite(f)))
            row[f"x{k:g}"] = s
            print(f"  x{k:g} (mean |u| {s['mean_abs_u']:.3f}): median {s['median']:+.3f} "
                  f"top-10 {s['top10']:+.3f} best {s['best']:+.3f} failed {s['n_failed']}",
                  flush=True)
        out.append(row)
    emit({"preset": "medium40", "factors": factors, "runs": out}, args.json)


if __name__ == "__main__":
    main()
