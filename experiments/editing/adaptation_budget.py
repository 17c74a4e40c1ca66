"""What a user does next when a zero-shot edit is not enough: adapt with a small simulation budget.

    python -m experiments.editing.adaptation_budget --model models/octopus-medium.pt
        [--starts 4] [--budget 256] [--round 16] [--noise-level 2] [--sigma0 0.1]
        [--constraints NAME,...] [--methods edit,cma] [--seed 0] [--json PATH] [--png PATH]
        [--quick]

For each of the paper's three constraints (``sim.control.constraint_preset``)
and each of the model's ``--starts`` best stored controls, the constrained
control (the constraint imposed on the start, simulated) is improved with
``--budget`` simulations under the constraint, in rounds of ``--round``:

* **edit search** (ours): each round draws ``--round`` edits of the best
  control so far (``TrainedModel.edit`` at noise level ``--noise-level``, a
  fresh seed per round: RePaint-style inpainting of the free channels at the
  model's y_max with the constrained channels held), simulates them and
  keeps the best; the first round edits the constrained control. The model is
  frozen: nothing is trained.
* **CMA-ES warm-started** (the control): pycma on the free channels only,
  from the constrained control's free channels, σ0 = ``--sigma0`` on
  [-1, 1], population ``--round`` (one generation per round), the box as
  bounds; the constrained channels are held at their values.

Both see the same budget and the same objective (the model's own). Reported
per constraint: the constrained control's f, each method's best after 0,
``--round``, 64 and ``--budget`` simulations (mean over starts), the recovery
(best − f_constrained)/(f_start − f_constrained) of the means, and the
one-sided Wilcoxon signed-rank p of edit search > CMA-ES and of CMA-ES > edit
search over the starts at each budget (paired by start). ``--methods cma``
runs CMA-ES alone (a screen of its σ0). Exploratory: the starts are the model's best,
not fresh seeds, and the settings were not screened (the confirmation's
adaptation part runs it under a protocol: experiments/confirmation/PROTOCOL.md).
The figures record the code that made them (``versions``: git describe, the
simulator digest).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from experiments._common import add_model_args, emit, parser

CHECKPOINTS = (16, 64, 256)


def _wilcoxon_greater(a, b) -> float:
    from scipy.stats import wilcoxon

    d = np.asarray(a, float) - np.asarray(b, float)
    if np.allclose(d, 0):
        return 1.0
    return float(wilcoxon(d, alternative="greater").pvalue)


def edit_search(model, f, uc, mask, budget, rnd, noise_level, seed):
    """Best-so-far (budget,) of rounds of ``rnd`` edits of the incumbent."""
    best_u, best_y, curve = uc.copy(), -np.inf, []
    for r in range(budget // rnd):
        start = np.repeat(best_u[None], rnd, axis=0)
        values = np.repeat(uc[None], rnd, axis=0)
        ue = model.edit(start, mask, values=values, noise_level=noise_level,
                        seed=seed * 10_000 + r)
        ue = np.where(mask, values, ue)  # the constraint, exactly
        y = f(ue)
        for i in range(rnd):
            if np.isfinite(y[i]) and y[i] > best_y:
                best_y, best_u = float(y[i]), ue[i].copy()
            curve.append(best_y)
    return np.array(curve), best_u


def cma_search(f, uc, mask, budget, rnd, sigma0, seed):
    """Best-so-far (budget,) of CMA-ES on the free channels from ``uc``."""
    import cma

    free = ~mask
    es = cma.CMAEvolutionStrategy(uc[free], sigma0, {
        "popsize": rnd, "bounds": [-1.0, 1.0], "seed": seed + 1, "verbose": -9})
    best_y, curve = -np.inf, []
    for _ in range(budget // rnd):
        xs = es.ask()
        u = np.repeat(uc[None], rnd, axis=0)
        u[:, free] = np.clip(np.array(xs), -1, 1)
        y = f(u)
        worst = np.nanmin(y) if np.isfinite(y).any() else 0.0
        es.tell(xs, list(-np.where(np.isfinite(y), y, worst)))
        for v in y:
            if np.isfinite(v) and v > best_y:
                best_y = float(v)
            curve.append(best_y)
    return np.array(curve)


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    add_model_args(ap)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--budget", type=int, default=256)
    ap.add_argument("--round", type=int, default=16)
    ap.add_argument("--noise-level", type=int, default=2)
    ap.add_argument("--sigma0", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--constraints", default=None)
    ap.add_argument("--methods", default="edit,cma", help="comma-separated: edit, cma")
    ap.add_argument("--png", type=Path, default=None)
    args = ap.parse_args()
    if args.quick:
        args.starts, args.budget, args.round = min(args.starts, 2), min(args.budget, 8), 4
    if args.budget % args.round or args.round < 2 or args.starts < 1:
        raise SystemExit("--budget must be a multiple of --round >= 2, --starts >= 1")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods or set(methods) - {"edit", "cma"} or len(set(methods)) != len(methods):
        raise SystemExit(f"--methods must list edit and/or cma once each, got {args.methods!r}")
    if not args.sigma0 > 0:
        raise SystemExit(f"--sigma0 must be > 0, got {args.sigma0}")
    from coordinator.bundles import resolve
    from coordinator.versions import current_versions
    from duo.adaptation import recovery
    from sim.control import CONSTRAINT_PRESETS, constraint_preset
    from workers.objectives import build_objective

    if args.model is None:
        raise SystemExit("give --model BUNDLE")
    served = resolve(args.model, None, None)
    obj = build_objective(served.objective)
    model = served.model
    k = int(model.config.diffusion_steps)
    if not 1 <= args.noise_level <= k:
        raise SystemExit(f"--noise-level must lie in 1..K = {k}")

    def f(u):
        return np.asarray(obj.evaluate(np.asarray(u)).values, dtype=np.float64)

    u0 = model.best_u[: args.starts]
    y0 = np.asarray(model.best_y[: args.starts], dtype=np.float64)
    names = args.constraints.split(",") if args.constraints else list(CONSTRAINT_PRESETS)
    at = [c for c in CHECKPOINTS if c <= args.budget] or [args.budget]
    out: dict = {"versions": current_versions(), "model": served.name, "objective": str(obj),
                 "starts": len(u0),
                 "budget": args.budget, "round": args.round, "noise_level": args.noise_level,
                 "sigma0": args.sigma0, "seed": args.seed, "initial": y0.tolist(),
                 "constraints": {}}
    for name in names:
        t0 = time.perf_counter()
        mask, ucs = constraint_preset(name, u0)
        yc = f(ucs)
        curves: dict[str, list] = {m: [] for m in methods}
        for i in range(len(u0)):
            if "edit" in curves:
                ce, _ = edit_search(model, f, ucs[i], mask, args.budget, args.round,
                                    args.noise_level, args.seed + i)
                curves["edit"].append(ce)
            if "cma" in curves:
                curves["cma"].append(cma_search(f, ucs[i], mask, args.budget, args.round,
                                                args.sigma0, args.seed + i))
        cell: dict = {"constrained": yc.tolist(), "curves": {m: [c.tolist() for c in v]
                                                             for m, v in curves.items()},
                      "at": {}}
        for n in at:
            best = {m: np.array([max(c[n - 1], yc[i]) for i, c in enumerate(v)])
                    for m, v in curves.items()}
            cell["at"][str(n)] = {
                "mean": {m: float(np.nanmean(b)) for m, b in best.items()},
                "recovery_of_means": {m: recovery(y0, yc, b)[1] for m, b in best.items()},
                "best": {m: b.tolist() for m, b in best.items()},
            }
            if len(best) == 2:
                cell["at"][str(n)]["p_edit>cma"] = _wilcoxon_greater(best["edit"], best["cma"])
                cell["at"][str(n)]["p_cma>edit"] = _wilcoxon_greater(best["cma"], best["edit"])
        cell["wall_s"] = time.perf_counter() - t0
        out["constraints"][name] = cell
        print(f"{name:>14}: start {np.nanmean(y0):+.4f} constrained {np.nanmean(yc):+.4f}; "
              + "; ".join(f"{n}: " + " ".join(f"{m} {v:+.4f}" for m, v in c["mean"].items())
                          + (f" (p edit>cma {c['p_edit>cma']:.2g})" if "p_edit>cma" in c else "")
                          for n, c in cell["at"].items()),
              flush=True)
        emit(out, args.json)
    if args.png is not None:
        _plot(out, args.png)


def _plot(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(out["constraints"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        cell = out["constraints"][name]
        for m, colour in (("edit", "C3"), ("cma", "C0")):
            if m not in cell["curves"]:
                continue
            c = np.array(cell["curves"][m], float)
            c = np.where(np.isfinite(c), c, np.nan)
            ax.plot(np.arange(1, c.shape[1] + 1), np.nanmean(c, axis=0), color=colour,
                    label="edit search" if m == "edit" else "CMA-ES warm start")
        ax.axhline(np.nanmean(cell["constrained"]), color="k", ls=":", label="constrained")
        ax.axhline(np.nanmean(out["initial"]), color="k", ls="--", label="before the limit")
        ax.set_title(name)
        ax.set_xlabel("simulations under the limit")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("best f (mean over starts)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
