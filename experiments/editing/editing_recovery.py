"""Does DUO's edit recover what a new actuator limit costs? The paper's Fig. 5, with controls.

    python -m experiments.editing.editing_recovery --run-dir runs/reference [--run RUN]
        [--model BUNDLE] [--top 64] [--seed 0] [--json PATH] [--png PATH]

The model's ``--top`` best evaluated controls (their stored values are the
"initial" ones: the simulator is deterministic), or with ``--start
generated`` as many fresh samples of the model at y_max (the paper's
"generated controls", simulated first), are put under each of the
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
``--select S`` adds DUO's own remedy (ours): per control, the surrogate
ensemble's mean picks among the constrained control itself and S edits per
noise level, before anything is simulated, so an edit is used only where the
model believes it helps.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from experiments._common import add_model_args, emit, parser, served_model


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
    add_model_args(ap)
    ap.add_argument("--top", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--noise-levels", default=None,
                    help="comma-separated k0 of the edit, in 1..K (default K/2)")
    ap.add_argument("--start", choices=("best", "generated"), default="best",
                    help="edit the model's best evaluated controls, or TOP fresh samples of "
                         "it at y_max (the paper's 'generated controls'; evaluated first)")
    ap.add_argument("--select", type=int, default=0,
                    help="also: per control, the surrogate's pick among the constrained "
                         "control and SELECT edits per noise level (0 = off)")
    ap.add_argument("--jump", default="4",
                    help="RePaint jump length j, or 'auto' = max(1, min(4, k0 // 2)) "
                         "(with j > k0 resampling never happens)")
    ap.add_argument("--constraints", default=None,
                    help="comma-separated presets (default: all three)")
    ap.add_argument("--replot", action="store_true",
                    help="run nothing: draw --png from the figures in --json")
    args = ap.parse_args()
    if args.replot:
        import json

        _plot(json.loads(args.json.read_text()), args.png)
        print(f"figure written to {args.png}")
        return
    if args.quick:
        args.top = min(args.top, 8)
    if args.top < 2:
        raise SystemExit("--top must be >= 2")
    from coordinator.versions import current_versions
    from duo.adaptation import recovery
    from sim.control import CONSTRAINT_PRESETS, constraint_preset

    run, served, obj = served_model(args)
    model = served.model
    y_max = float(model.y_range[1])
    rng = np.random.default_rng(args.seed)
    if args.start == "best":
        u0, y0 = model.best_u[: args.top], np.asarray(model.best_y[: args.top], dtype=np.float64)

    def f(u):
        return np.asarray(obj.evaluate(u).values, dtype=np.float64)

    if args.start == "generated":
        u0 = model.sample(args.top, y_max, seed=args.seed + 1)
        y0 = f(u0)
    print(f"model {served.name}: {len(u0)} {args.start} controls, mean f {np.nanmean(y0):+.4f} "
          f"(y_max {y_max:+.4f}); objective {obj}", flush=True)

    fresh = model.sample(len(u0), y_max, seed=args.seed)
    k = int(model.config.diffusion_steps)
    levels = [int(v) for v in args.noise_levels.split(",")] if args.noise_levels else [k // 2]
    if args.jump != "auto" and not (args.jump.isdigit() and int(args.jump) >= 1):
        raise SystemExit(f"--jump must be an integer >= 1 or 'auto', got {args.jump!r}")
    jump = None if args.jump == "auto" else int(args.jump)
    if any(not 1 <= v <= k for v in levels):
        raise SystemExit(f"--noise-levels must lie in 1..K = {k}, got {levels}")
    names = args.constraints.split(",") if args.constraints else list(CONSTRAINT_PRESETS)
    figures: dict = {"versions": current_versions(), "model": served.name, "top": len(u0),
                     "start": args.start,
                     "seed": args.seed, "K": k, "jump": args.jump,
                     "noise_levels": levels, "initial": y0.tolist(), "constraints": {}}
    for name in names:
        t0 = time.perf_counter()
        mask, uc = constraint_preset(name, u0)
        fmask, fvalues = constraint_preset(name, fresh)
        us = np.where(fmask, fvalues, fresh)
        yc, ys = np.split(f(np.concatenate([uc, us])), 2)
        cell = {"constrained": yc.tolist(), "resampled": ys.tolist(), "levels": {}}
        print(f"{name:>14}: initial {np.nanmean(y0):+.4f}  constrained {np.nanmean(yc):+.4f}  "
              f"resampled {np.nanmean(ys):+.4f}", flush=True)
        for k0 in levels:
            ue = model.edit(u0, mask, values=uc, noise_level=k0, seed=args.seed, jump=jump)
            ur = _random_move(uc, ue, mask, rng)
            ye, yr = np.split(f(np.concatenate([ue, ur])), 2)
            per_e, of_means_e = recovery(y0, yc, ye)
            per_r, of_means_r = recovery(y0, yc, yr)
            moved = float(np.linalg.norm(ue - uc, axis=1).mean() / np.sqrt(u0.shape[1]))
            lv = {
                "edited": ye.tolist(), "random_move": yr.tolist(),
                "mean": {"edited": float(np.nanmean(ye)), "random_move": float(np.nanmean(yr))},
                "recovery_edited": {"mean": float(np.nanmean(per_e)),
                                    "median": float(np.nanmedian(per_e)),
                                    "of_means": of_means_e},
                "recovery_random_move": {"of_means": of_means_r},
                "edit_rms_change": moved,
                "tests": _tests(y0, yc, ye, yr, ys),
            }
            cell["levels"][str(k0)] = lv
            rec = lv["recovery_edited"]
            print(f"{'':>14}  k0 {k0:>3}/{k}: edited {lv['mean']['edited']:+.4f} (moved at random "
                  f"{lv['mean']['random_move']:+.4f}); recovery mean {100 * rec['mean']:.0f} % / "
                  f"median {100 * rec['median']:.0f} % / of means {100 * rec['of_means']:.0f} % "
                  f"(at random {100 * of_means_r:.0f} %); rms change {moved:.3f}; p " + ", ".join(
                      f"{t} {v:.2g}" for t, v in lv["tests"].items()), flush=True)
            emit(figures | {"constraints": {**figures["constraints"], name: cell}}, args.json)
        if args.select:
            # the surrogate picks, per control, among the constrained control
            # itself and ``--select`` edits at each noise level (no simulation)
            cands = [uc] + [model.edit(u0, mask, values=uc, noise_level=k0,
                                       seed=args.seed + 100 * i + k0, jump=jump)
                            for k0 in levels for i in range(args.select)]
            stack = np.stack(cands)  # (C, B, d)
            mu, _ = model.predict(stack.reshape(-1, stack.shape[-1]))
            pick = np.argmax(mu.reshape(len(cands), -1), axis=0)
            upick = stack[pick, np.arange(len(u0))]
            yp = f(upick)
            per_p, of_means_p = recovery(y0, yc, yp)
            cell["selected"] = {
                "values": yp.tolist(), "mean": float(np.nanmean(yp)),
                "kept_constrained": float(np.mean(pick == 0)),
                "recovery": {"mean": float(np.nanmean(per_p)),
                             "median": float(np.nanmedian(per_p)), "of_means": of_means_p},
                "tests": _tests(y0, yc, yp, yc, ys),
            }
            sel = cell["selected"]
            print(f"{'':>14}  surrogate-selected of {len(cands)} per control: {sel['mean']:+.4f} "
                  f"(kept the constrained one for {100 * sel['kept_constrained']:.0f} %); "
                  f"recovery of means {100 * of_means_p:.0f} %, median "
                  f"{100 * sel['recovery']['median']:.0f} %; p selected>constrained "
                  f"{sel['tests']['edited>constrained']:.2g}", flush=True)
        cell["wall_s"] = time.perf_counter() - t0
        figures["constraints"][name] = cell
        emit(figures, args.json)
    if args.png is not None:
        _plot(figures, args.png)
        print(f"figure written to {args.png}")


def _plot(figures: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(figures["constraints"])
    levels = [str(v) for v in figures["noise_levels"]]
    fig, axes = plt.subplots(len(names), 1, figsize=(1.1 * (3 + 2 * len(levels)) + 1.5,
                                                     3.0 * len(names)),
                             sharey=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=True):
        cell = figures["constraints"][name]
        series = [("initial", figures["initial"], "C0"), ("constrained", cell["constrained"], "C7"),
                  ("resampled", cell["resampled"], "C1")]
        for k0 in levels:
            lv = cell["levels"][k0]
            series += [(f"edited\nk0={k0}", lv["edited"], "C3"),
                       (f"at random\nk0={k0}", lv["random_move"], "C2")]
        data = [np.asarray(v, dtype=float) for _, v, _ in series]
        data = [d[np.isfinite(d)] for d in data]
        parts = ax.violinplot(data, showmedians=True)
        for body, (_, _, colour) in zip(parts["bodies"], series, strict=True):
            body.set_facecolor(colour)
        ax.set_xticks(range(1, len(series) + 1), [s for s, _, _ in series], fontsize=7)
        recs = ", ".join(f"{100 * cell['levels'][k0]['recovery_edited']['of_means']:.0f} %"
                         for k0 in levels)
        ax.set_title(f"{name}: recovery {recs}", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("f [arm lengths]")
    fig.suptitle(f"editing under new actuator limits: {figures['model']}, "
                 f"{figures['top']} {figures.get('start', 'best')} controls, K = {figures['K']}",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
