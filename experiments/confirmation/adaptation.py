"""The adaptation part's pre-registered analysis (PROTOCOL.md, "The adaptation part").

    python -m experiments.confirmation.adaptation

reads the two tools' figure files, written by the protocol's commands with
``--json``:

* ``results/adaptation/edit_recovery.json``: ``experiments.editing.editing_recovery``
  (the paper's edit, zero extra evaluations; 64 generated controls);
* ``results/adaptation/budget.json``: ``experiments.editing.adaptation_budget``
  (edit search against warm-started CMA-ES, 8 starts, 256 simulations);

and writes ``analysis_adaptation.json`` and README's table between the
``adaptation`` markers. A missing file leaves its half of the table empty.

The tests are Wilcoxon's signed-rank test, exact: ties get average ranks and
the null distribution is that of all 2^n sign flips of those ranks, counted
by a recursion over the doubled ranks (integers), so it is exact with ties
too. A zero difference is dropped (Wilcoxon's rule). A FAILED simulation
(non-finite f) is the worst value: against a finite one its difference is
larger in magnitude than every finite difference, and two FAILED make a zero.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments.confirmation.analyse import holm
from sim.control import CONSTRAINT_PRESETS

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "adaptation"
EDIT_FILE = RESULTS / "edit_recovery.json"
BUDGET_FILE = RESULTS / "budget.json"
SIGMA_CHOICE = HERE.parent / "editing" / "cma_sigma_screen" / "choice.json"
ALPHA = 0.05
#: the edit's noise level k0 and the tested budget (PROTOCOL.md)
NOISE_LEVEL = "2"
BUDGET = "256"
REPORTED_BUDGETS = ("16", "64", "256")
#: the three constraints: a file without all three is incomplete
CONSTRAINTS = tuple(CONSTRAINT_PRESETS)
#: the run the model is bundled from (its id starts so)
MODEL_PREFIX = "confirm-duo-8000-s200-"
#: the settings each file must carry (PROTOCOL.md, "The adaptation part", items 2 and 3)
EDIT_SETTINGS = {"top": 64, "start": "generated", "seed": 0, "jump": "4", "noise_levels": [2]}
BUDGET_SETTINGS = {"starts": 8, "budget": 256, "round": 16, "noise_level": 2, "seed": 0}


def chosen_sigma0() -> float | None:
    """The σ0 screen's choice (experiments/editing/cma_sigma_choice.py), None before it."""
    if not SIGMA_CHOICE.is_file():
        return None
    return float(json.loads(SIGMA_CHOICE.read_text())["chosen"])


def problems(fig: dict, settings: dict, sigma0: float | None = None) -> list[str]:
    """Why a figure file is not the protocol's (empty: it is)."""
    out = []
    for key, want in settings.items():
        if fig.get(key) != want:
            out.append(f"{key} is {fig.get(key)!r}, the protocol says {want!r}")
    if "sigma0" in fig or sigma0 is not None:
        if sigma0 is None:
            out.append("the σ0 screen has not chosen yet")
        elif fig.get("sigma0") != sigma0:
            out.append(f"sigma0 is {fig.get('sigma0')!r}, the screen chose {sigma0!r}")
    if not str(fig.get("model", "")).startswith(MODEL_PREFIX):
        out.append(f"model {fig.get('model')!r} is not bundled from {MODEL_PREFIX}*")
    missing = [c for c in CONSTRAINTS if c not in fig.get("constraints", {})]
    if missing:
        out.append(f"constraints missing: {', '.join(missing)}")
    describe = (fig.get("versions") or {}).get("git_describe")
    if not describe or describe.endswith("-dirty"):
        out.append(f"not made by a clean checkout (git describe {describe!r})")
    return out


def paired_differences(a, b) -> np.ndarray:
    """a − b per pair (n,), a FAILED (non-finite) value being the worst.

    A pair with one FAILED side gets ∓(1 + 2 max |finite difference|), which
    ranks above every finite difference; a pair with both FAILED gets 0.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be two vectors of one length: {a.shape}, {b.shape}")
    fa, fb = np.isfinite(a), np.isfinite(b)
    d = np.zeros(len(a))
    both = fa & fb
    d[both] = a[both] - b[both]
    big = 1.0 + 2.0 * (float(np.max(np.abs(d[both]))) if both.any() else 0.0)
    d[fa & ~fb] = big
    d[~fa & fb] = -big
    return d


def signed_rank_exact(d) -> tuple[float, float]:
    """(P(W+ ≥ w), P(W+ ≤ w)) of Wilcoxon's W+ under the sign-flip null.

    ``d``: paired differences (n,); zeros are dropped. Returns (1, 1) when
    nothing is left.
    """
    d = np.asarray(d, dtype=np.float64)
    d = d[d != 0]
    if len(d) == 0:
        return 1.0, 1.0
    from scipy.stats import rankdata

    # average ranks of |d| (ties share their mean), doubled: integers
    r2 = np.rint(2.0 * rankdata(np.abs(d), method="average")).astype(np.int64)
    w = int(r2[d > 0].sum())
    counts = np.zeros(int(r2.sum()) + 1, dtype=object)  # exact integer counts
    counts[0] = 1
    for r in r2:
        shifted = np.zeros_like(counts)
        shifted[r:] = counts[: len(counts) - r]
        counts = counts + shifted
    total = sum(counts)
    greater = sum(counts[w:]) / total
    less = sum(counts[: w + 1]) / total
    return float(greater), float(less)


def _n_failed(values) -> int:
    return int(np.sum(~np.isfinite(np.asarray(values, dtype=np.float64))))


def _mean(values) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def analyse_edit(fig: dict, check: bool = True) -> dict:
    """The zero-evaluation part: per constraint, the two one-sided tests; Holm over all.

    With ``check``, a file that is not the protocol's (:func:`problems`) gives
    ``{"incomplete": [...]}`` and no test.
    """
    if check and (why := problems(fig, EDIT_SETTINGS)):
        return {"incomplete": why}
    rows, raw = {}, {}
    for name in CONSTRAINTS if check else fig["constraints"]:
        cell = fig["constraints"][name]
        level = cell["levels"][NOISE_LEVEL]
        edited, constrained, moved = level["edited"], cell["constrained"], level["random_move"]
        for other, values in (("constrained", constrained), ("random_move", moved)):
            raw[f"{name}: edited>{other}"] = signed_rank_exact(
                paired_differences(edited, values))[0]
        rows[name] = {
            "initial": _mean(fig["initial"]), "constrained": _mean(constrained),
            "edited": _mean(edited), "random_move": _mean(moved),
            "resampled": _mean(cell.get("resampled", [])),
            "recovery_of_means": level["recovery_edited"]["of_means"],
            "recovery_median": level["recovery_edited"]["median"],
            "n": len(edited),
            "n_failed": {k: _n_failed(v) for k, v in (
                ("initial", fig["initial"]), ("constrained", constrained), ("edited", edited),
                ("random_move", moved), ("resampled", cell.get("resampled", [])))},
        }
    adjusted = holm(raw)
    for key, p in raw.items():
        name, test = key.split(": ")
        rows[name][f"p {test}"] = p
        rows[name][f"p_holm {test}"] = adjusted[key]
        rows[name][f"rejected {test}"] = adjusted[key] < ALPHA
    return {"model": fig.get("model"), "versions": fig.get("versions"),
            "noise_level": int(NOISE_LEVEL), "rows": rows, "family": len(raw)}


def analyse_budget(fig: dict, check: bool = True, sigma0: float | None = None) -> dict:
    """The budget part: per constraint, a two-sided test at 256; Holm over the constraints.

    With ``check``, a file that is not the protocol's (:func:`problems`, σ0
    against the screen's choice) gives ``{"incomplete": [...]}`` and no test.
    """
    if check and (why := problems(fig, BUDGET_SETTINGS,
                                  sigma0 if sigma0 is not None else chosen_sigma0())):
        return {"incomplete": why}
    rows, raw = {}, {}
    for name in CONSTRAINTS if check else fig["constraints"]:
        cell = fig["constraints"][name]
        at = cell["at"]
        row = {"constrained": _mean(cell["constrained"]), "initial": _mean(fig["initial"]),
               "means": {n: at[n]["mean"] for n in REPORTED_BUDGETS if n in at},
               "recovery_of_means": {n: at[n]["recovery_of_means"]
                                     for n in REPORTED_BUDGETS if n in at}}
        d = paired_differences(at[BUDGET]["best"]["edit"], at[BUDGET]["best"]["cma"])
        greater, less = signed_rank_exact(d)
        raw[name] = min(1.0, 2.0 * min(greater, less))
        nz = d[d != 0]
        row["median_difference"] = float(np.median(d)) if len(d) else 0.0
        row["w_plus_larger"] = bool(greater < less)
        row["n_starts"] = len(d)
        row["n_nonzero"] = len(nz)
        row["n_failed"] = {m: _n_failed(at[BUDGET]["best"][m]) for m in ("edit", "cma")}
        rows[name] = row
    adjusted = holm(raw)
    for name, row in rows.items():
        row["p_two_sided"], row["p_holm"] = raw[name], adjusted[name]
        if adjusted[name] >= ALPHA:
            row["verdict"] = "tie"
        else:
            edit_ahead = (row["median_difference"] > 0 if row["median_difference"] != 0
                          else row["w_plus_larger"])
            row["verdict"] = "win (edit search)" if edit_ahead else "loss (CMA-ES ahead)"
    return {"model": fig.get("model"), "versions": fig.get("versions"),
            "starts": fig.get("starts"), "budget": fig.get("budget"),
            "sigma0": fig.get("sigma0"), "rows": rows, "family": len(raw)}


def analyse_adaptation(edit: dict | None, budget: dict | None) -> dict:
    return {"edit": analyse_edit(edit) if edit else None,
            "budget": analyse_budget(budget) if budget else None}


def _f(x: float) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:+.3f}"


def _pct(x: float) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{100 * x:.0f} %"


def table_adaptation(out: dict) -> str:
    lines = []
    e = out.get("edit")
    if e is None:
        lines.append("Zero extra evaluations: not run yet.")
    elif "incomplete" in e:
        lines.append("Zero extra evaluations: no test, the file is not the protocol's: "
                     + "; ".join(e["incomplete"]) + ".")
    else:
        lines += [
            f"Zero extra evaluations (the paper's edit at k0 = {e['noise_level']}; "
            f"{next(iter(e['rows'].values()))['n']} generated controls; one-sided exact "
            f"Wilcoxon, Holm over {e['family']}):", "",
            "| constraint | before | constrained | edited | recovery of means (median) "
            "| moved at random | resampled | p edited > constrained (Holm) "
            "| p edited > moved (Holm) | FAILED: constrained / edited / moved |",
            "|---|---|---|---|---|---|---|---|---|---|"]
        for name, r in e["rows"].items():
            lines.append(
                f"| {name} | {_f(r['initial'])} | {_f(r['constrained'])} | {_f(r['edited'])} | "
                f"{_pct(r['recovery_of_means'])} ({_pct(r['recovery_median'])}) | "
                f"{_f(r['random_move'])} | {_f(r['resampled'])} | "
                f"{r['p edited>constrained']:.2g} ({r['p_holm edited>constrained']:.2g}) | "
                f"{r['p edited>random_move']:.2g} ({r['p_holm edited>random_move']:.2g}) | "
                f"{r['n_failed']['constrained']} / {r['n_failed']['edited']} / "
                f"{r['n_failed']['random_move']} |")
    lines.append("")
    b = out.get("budget")
    if b is None:
        lines.append("A simulation budget under the limit: not run yet.")
    elif "incomplete" in b:
        lines.append("A simulation budget under the limit: no test, the file is not the "
                     "protocol's: " + "; ".join(b["incomplete"]) + ".")
    else:
        lines += [
            f"A simulation budget under the limit ({b['starts']} starts, edit search against "
            f"CMA-ES warm-started with σ0 {b['sigma0']}; best f, mean over starts; "
            f"two-sided exact Wilcoxon at {BUDGET}, Holm over {b['family']}):", "",
            "| constraint | constrained | after 16: edit / CMA-ES | after 64 | after 256 "
            "| recovery at 256: edit / CMA-ES | starts ≠ (of 8) | p (Holm) | verdict |",
            "|---|---|---|---|---|---|---|---|---|"]
        for name, r in b["rows"].items():
            m, rec = r["means"], r["recovery_of_means"]
            cells = [f"{_f(m[n]['edit'])} / {_f(m[n]['cma'])}" if n in m else "—"
                     for n in REPORTED_BUDGETS]
            rc = rec.get(BUDGET, {})
            lines.append(
                f"| {name} | {_f(r['constrained'])} | {' | '.join(cells)} | "
                f"{_pct(rc.get('edit'))} / {_pct(rc.get('cma'))} | {r['n_nonzero']} | "
                f"{r['p_two_sided']:.2g} ({r['p_holm']:.2g}) | {r['verdict']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    from experiments.confirmation.analyse import write_readme_table

    def read(path: Path):
        return json.loads(path.read_text()) if path.is_file() else None

    out = analyse_adaptation(read(EDIT_FILE), read(BUDGET_FILE))
    (HERE / "analysis_adaptation.json").write_text(json.dumps(out, indent=1) + "\n")
    write_readme_table(out, "adaptation", table_adaptation)
    print(table_adaptation(out))


if __name__ == "__main__":
    main()
