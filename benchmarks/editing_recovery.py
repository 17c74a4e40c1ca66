"""Does DUO's edit recover what a new actuator limit costs? The paper's Fig. 5, with controls.

    python -m benchmarks.editing_recovery --run-dir runs/reference [--run RUN]
        [--model BUNDLE] [--top 64] [--seed 0] [--json PATH] [--png PATH]

The model's ``--top`` best evaluated controls (their stored values are the
"initial" ones: the simulator is deterministic) are put under each of the
paper's three constraints (``sim.control.constraint_preset``: muscle
amplitudes × 0.75, sucker amplitudes × 0.25, arms 1, 3, 5, 7 off). Each
constrained control is then

* **edited** by the frozen model (``TrainedModel.edit``: RePaint-style
  inpainting of the free channels at the model's y_max; the paper's
  adaptation), and, as controls that must do worse if the edit is informed,
* **moved at random**: the free channels moved by a random direction of the
  same length as the edit moved them (per control), clipped to the box —
  as much change, no model;
* **resampled**: ``--top`` fresh samples of the model at y_max with the
  constraint imposed on them — the model's knowledge without editing.

All are simulated on the model's own objective. Reported per constraint:
mean values, the paper's recovery (per control, (y_edit − y_c)/(y_0 − y_c),
mean and median; and of the means), and one-sided tests: Wilcoxon
signed-rank edited > constrained and edited > moved at random (paired), and
Mann-Whitney edited > resampled. Violins of the values go to ``--png``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from benchmarks._common import emit, parser


def _random_move(constrained: np.ndarray, edited: np.ndarray, mask: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """Constrained controls moved on the free channels by a random direction of the
    edit's own length per control (clipped to [-1, 1]); masked channels untouched."""
    free = ~np.broadcast_to(mask, constrained.shape)
    step = np.where(free, edited - constrained, 0.0)
    length = np.linalg.norm(step, axis=1, keepdims=True)
    direction = np.where(free, rng.normal(size=constrained.shape), 0.0)
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    return np.clip(constrained + length * direction, -1.0, 1.0)


def _tests(y0, yc, ye, yr, ys) -> dict:
    from scipy.stats import mannwhitneyu, wilcoxon

    def paired(a, b):
        ok = np.isfinite(a) & np.isfinite(b)
        d = a[ok] - b[ok]
        return float(wilcoxon(d, alternative="greater").pvalue) if np.any(d != 0) else 1.0

    ok_e, ok_s = np.isfinite(ye), np.isfinite(ys)
    return {
        "edited>constrained": paired(ye, yc),
        "edited>random_move": paired(ye, yr),
        "edited>resampled": float(mannwhitneyu(ye[ok_e], ys[ok_s], alternative="greater").pvalue),
    }


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--run-dir", type=Path, default=None)
    ap.add_argument("--run", default=None, help="run id (default: the directory's only run)")
    ap.add_argument("--model", type=Path, default=None, help="a model bundle instead of a run")
    ap.add_argument("--top", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", type=Path, default=None)
    args = ap.parse_args()
    if args.quick:
        args.top = min(args.top, 8)
    if args.top < 2:
        raise SystemExit("--top must be >= 2")
    from coordinator.models import resolve
    from coordinator.read_api import list_runs
    from duo.adaptation import recovery
    from sim.control import CONSTRAINT_PRESETS, constraint_preset
    from workers.objectives import build_objective

    run = args.run
    if args.model is None and run is None:
        if args.run_dir is None:
            raise SystemExit("give --run-dir (with --run if it holds several) or --model")
        run = list_runs(args.run_dir)[0].id
    served = resolve(args.model, run, args.run_dir)
    model, obj = served.model, build_objective(served.objective)
    u0, y0 = model.best_u[: args.top], np.asarray(model.best_y[: args.top], dtype=np.float64)
    y_max = float(model.y_range[1])
    rng = np.random.default_rng(args.seed)
    print(f"model {served.name}: {len(u0)} best controls, mean f {y0.mean():+.4f} "
          f"(y_max {y_max:+.4f}); objective {obj}", flush=True)

    def f(u):
        return np.asarray(obj.evaluate(u).values, dtype=np.float64)

    fresh = model.sample(len(u0), y_max, seed=args.seed)
    figures: dict = {"model": served.name, "top": len(u0), "seed": args.seed,
                     "initial": y0.tolist(), "constraints": {}}
    for name in CONSTRAINT_PRESETS:
        t0 = time.perf_counter()
        mask, values = constraint_preset(name, u0)
        uc = values
        ue = model.edit(u0, mask, values=values, seed=args.seed)
        ur = _random_move(uc, ue, mask, rng)
        fmask, fvalues = constraint_preset(name, fresh)
        us = np.where(fmask, fvalues, fresh)
        yc, ye, yr, ys = np.split(f(np.concatenate([uc, ue, ur, us])), 4)
        per_e, of_means_e = recovery(y0, yc, ye)
        per_r, of_means_r = recovery(y0, yc, yr)
        moved = float(np.linalg.norm(ue - uc, axis=1).mean() / np.sqrt(u0.shape[1]))
        cell = {
            "constrained": yc.tolist(), "edited": ye.tolist(), "random_move": yr.tolist(),
            "resampled": ys.tolist(),
            "mean": {k: float(np.nanmean(v)) for k, v in
                     (("initial", y0), ("constrained", yc), ("edited", ye),
                      ("random_move", yr), ("resampled", ys))},
            "recovery_edited": {"mean": float(np.nanmean(per_e)),
                                "median": float(np.nanmedian(per_e)),
                                "of_means": of_means_e},
            "recovery_random_move": {"mean": float(np.nanmean(per_r)),
                                     "median": float(np.nanmedian(per_r)),
                                     "of_means": of_means_r},
            "edit_rms_change": moved,
            "tests": _tests(y0, yc, ye, yr, ys),
            "wall_s": time.perf_counter() - t0,
        }
        figures["constraints"][name] = cell
        m, rec = cell["mean"], cell["recovery_edited"]
        print(f"{name:>14}: initial {m['initial']:+.4f}  constrained {m['constrained']:+.4f}  "
              f"edited {m['edited']:+.4f}  moved at random {m['random_move']:+.4f}  "
              f"resampled {m['resampled']:+.4f}", flush=True)
        print(f"{'':>14}  recovery: edited mean {100 * rec['mean']:.1f} % / median "
              f"{100 * rec['median']:.1f} % / of means {100 * rec['of_means']:.1f} %; "
              f"moved at random of means {100 * cell['recovery_random_move']['of_means']:.1f} %; "
              f"rms change {moved:.3f}", flush=True)
        print(f"{'':>14}  one-sided p: " + ", ".join(
            f"{k} {v:.2g}" for k, v in cell["tests"].items()) + f" ({cell['wall_s']:.0f} s)",
            flush=True)
        emit(figures, args.json)
    if args.png is not None:
        _plot(figures, args.png)
        print(f"figure written to {args.png}")


def _plot(figures: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(figures["constraints"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4), sharey=True)
    kinds = ("initial", "constrained", "edited", "random_move", "resampled")
    labels = ("initial", "constrained", "edited", "moved\nat random", "resampled")
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        cell = figures["constraints"][name]
        data = [np.asarray(figures["initial"] if k == "initial" else cell[k], dtype=float)
                for k in kinds]
        data = [d[np.isfinite(d)] for d in data]
        parts = ax.violinplot(data, showmedians=True)
        for body, colour in zip(parts["bodies"], ("C0", "C7", "C3", "C2", "C1"), strict=True):
            body.set_facecolor(colour)
        ax.set_xticks(range(1, len(kinds) + 1), labels, fontsize=8)
        rec = cell["recovery_edited"]["of_means"]
        ax.set_title(f"{name}: recovery {100 * rec:.0f} %", fontsize=10)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("f (J_rad − λ·J_ang) [arm lengths]")
    fig.suptitle(f"editing under new actuator limits: {figures['model']}, "
                 f"top {figures['top']} controls", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
