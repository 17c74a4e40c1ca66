"""The pre-registered analysis of the confirmation runs (PROTOCOL.md), exactly.

    python -m experiments.confirmation.queue analyse

Reads ``results/*.json`` (written by the queue as each run ends), writes
``README.md`` (the table per seed and method, the Holm-adjusted one-sided
exact Mann–Whitney p-values, the best controls' f at ``paper``), the figures
``best_vs_evals.png`` and ``best_vs_wall.png``, and ``analysis.json``.
A comparison whose seeds are not all in is shown as incomplete, without a
test (the protocol allows no interim test). The DiBO-protocol part
(``results/dibo_protocol/*.json``) gets its own table and tests, per function,
in ``analysis_dibo.json`` and between README's ``dibo`` markers; the frame
part (``results/confirm-duo_frame-*.json`` against the main part's ``cma``
and ``duo``) in ``analysis_frame.json`` and between the ``frame`` markers;
the extra 8,000-evaluation runs (reported, not tested) beside the hand-made
gait in ``analysis_extra.json`` and between the ``extra`` markers.
"""

from __future__ import annotations

import json
from itertools import combinations
from math import comb

import numpy as np

from experiments.confirmation.queue import (
    BASELINES,
    DIBO_FUNCTIONS,
    DIBO_LABELS,
    FRAME_LABEL,
    HERE,
    RESULTS,
    SEEDS_MAIN,
    SEEDS_OTHER,
    chosen_cma,
    confirm_entries,
    dibo_entries,
    frame_entries,
)

ALPHA = 0.05
OURS = "duo"
#: the protocol's commit: every run must execute exactly this code
PROTOCOL_COMMIT = "06a0a28"
LABELS = (OURS, *BASELINES)
#: the commit that pinned the DiBO-protocol part (its runs execute exactly this code)
DIBO_COMMIT: str | None = "9e8769b"
DIBO_BASELINES = tuple(k for k in DIBO_LABELS if k != OURS)
#: the commit that pinned the frame part (its runs execute exactly this code;
#: recorded in the commit after it, as DIBO_COMMIT was)
FRAME_COMMIT: str | None = "95c7bf0"
#: what the frame part's duo_frame is compared with (the main part's runs), Holm over both
FRAME_BASELINES = ("cma", "duo")
#: DiBO's published best at 10,000 evaluations (umkiyoung/DiBO, baselines/plot.ipynb,
#: mean over seeds 0-3; experiments/dibo_protocol/README.md)
DIBO_PUBLISHED = {"ackley": -0.64, "rastrigin": -586.0}


def planned_seeds(label: str) -> tuple[int, ...]:
    return SEEDS_MAIN if label in ("duo", "cma") else SEEDS_OTHER


def u_statistic(a, b) -> float:
    """Mann–Whitney U of ``a`` over ``b``: pairs with a > b, ties count 1/2."""
    a, b = np.asarray(a, float)[:, None], np.asarray(b, float)[None, :]
    return float(np.sum(a > b) + 0.5 * np.sum(a == b))


def exact_mw_greater(a, b) -> float:
    """One-sided exact p of H1 "a stochastically larger than b": the share of
    all C(n_a + n_b, n_a) splits of the pooled values whose U is at least the
    observed one (the permutation distribution; with ties it is the exact
    conditional test, without ties it equals scipy's ``method="exact"``)."""
    a, b = list(map(float, a)), list(map(float, b))
    pooled = np.array(a + b)
    if np.isnan(pooled).any():  # NaN compares false both ways: it would add 0 to U
        raise ValueError("a value is NaN: FAILED values must be -inf before the test")
    na = len(a)
    if na == 0 or not b:
        raise ValueError("both groups need at least one value")
    observed = u_statistic(a, b)
    idx = np.arange(len(pooled))
    hits = 0
    for chosen in combinations(idx, na):
        mask = np.zeros(len(pooled), bool)
        mask[list(chosen)] = True
        if u_statistic(pooled[mask], pooled[~mask]) >= observed - 1e-12:
            hits += 1
    return hits / comb(len(pooled), na)


def holm(pvalues: dict[str, float]) -> dict[str, float]:
    """Holm's step-down adjusted p-values (family-wise error at any level)."""
    order = sorted(pvalues, key=pvalues.get)
    m, running, out = len(order), 0.0, {}
    for i, key in enumerate(order):
        running = max(running, min(1.0, (m - i) * pvalues[key]))
        out[key] = running
    return out


def verdicts(ours: list[float], others: dict[str, list[float]]) -> dict[str, dict]:
    """Win / tie / loss per baseline by the protocol (Holm over the family)."""
    greater = holm({k: exact_mw_greater(ours, v) for k, v in others.items()})
    less = holm({k: exact_mw_greater(v, ours) for k, v in others.items()})
    out = {}
    for k in others:
        verdict = "win" if greater[k] < ALPHA else "loss" if less[k] < ALPHA else "tie"
        out[k] = {"p_holm": greater[k], "p_holm_reverse": less[k], "verdict": verdict}
    return out


def check_planned(runs: list[dict], entries) -> None:
    """Refuse (ValueError) a result that is not the run its entry plans: another
    seed, label or name, or another number of evaluations. Such a file is a
    mix-up, not a run of the protocol; a person decides what it is."""
    planned = {e.name: e for e in entries}
    for r in runs:
        e = planned.get(r["name"])
        if e is None or (r["label"], r["seed"], r["evals"]) != (e.label, e.seed, e.evals):
            raise ValueError(f"result {r['name']!r} (label {r['label']!r}, seed {r['seed']}, "
                             f"{r['evals']} evaluations) is not a planned run")


def mark_void(runs: list[dict], commit: str | None = PROTOCOL_COMMIT,
              compare_digests: bool = True) -> None:
    """Set ``void`` (with ``void_reason``) on runs that did not execute the
    protocol's code: iterations disagreeing on the simulator digest, a
    ``git describe`` other than exactly the protocol's commit, or (the main
    part's rule, ``compare_digests``) a simulator digest different from the
    other runs'. The other runs' digest is the one most of the runs with the
    right commit and one digest share; a tie between digests is refused
    (ValueError), not decided by set order. Void runs are shown, never tested."""
    def own_ok(r: dict) -> bool:
        return len(r.get("sim_digests", [])) == 1 and r.get("git_describe") == [commit]

    common = None
    if compare_digests:
        digests = sorted(r["sim_digests"][0] for r in runs if own_ok(r))
        counts = {d: digests.count(d) for d in digests}
        if counts:
            top = max(counts.values())
            leaders = [d for d, c in counts.items() if c == top]
            if len(leaders) > 1:
                raise ValueError(f"no majority simulator digest among the runs: {counts}")
            common = leaders[0]
    for r in runs:
        why = []
        if len(r.get("sim_digests", [])) != 1:
            why.append("its iterations disagree on the simulator digest")
        elif common is not None and r["sim_digests"][0] != common:
            why.append("its simulator digest differs from the other runs'")
        if r.get("git_describe") != [commit]:
            why.append(f"git describe {r.get('git_describe')} is not [{commit!r}]")
        r["void"] = bool(why)
        r["void_reason"] = "; ".join(why)


def load() -> dict[str, list[dict]]:
    """Valid (non-void) runs by label; void runs are under the key ``"void"``."""
    entries = [e for e in confirm_entries() if e.evals == 2000]
    everything = [json.loads(e.result.read_text()) for e in entries if e.result.is_file()]
    check_planned(everything, entries)
    mark_void(everything)
    by_label: dict[str, list[dict]] = {k: [] for k in (*LABELS, "void")}
    for r in everything:
        by_label["void" if r["void"] else r["label"]].append(r)
    return by_label


def _paper(value) -> float:
    """A FAILED re-simulation at paper counts as the worst value (-inf)."""
    return -np.inf if value is None or not np.isfinite(value) else float(value)


def _reference_gait() -> dict:
    """The hand-made gait's f at medium40 and paper (cached beside the results)."""
    path = RESULTS / "reference_gait.json"
    if path.is_file():
        return json.loads(path.read_text())
    from sim.objective import CrawlObjective
    from sim.octopus.gaits import reference_gait

    u = np.asarray(reference_gait(1.0), float)[None]
    out = {p: float(CrawlObjective(p, threads=1).evaluate(u).values[0])
           for p in ("medium40", "paper")}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    return out


def _figures(by_label: dict[str, list[dict]], ref: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = dict(zip(LABELS, ("C3", "C1", "C0", "C2", "C4", "C7"), strict=True))
    for kind in ("evals", "wall"):
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        for label, runs in by_label.items():
            for i, r in enumerate(runs):
                best = np.array([np.nan if v is None else v for v in r["best_so_far"]])
                if kind == "evals":
                    x, y = np.arange(1, len(best) + 1), best
                else:
                    ends = np.cumsum([it["n"] for it in r["iterations"]])
                    x = np.array([it["finished_wall_s"] or np.nan for it in r["iterations"]]) / 60
                    y = best[np.minimum(ends, len(best)) - 1]
                ax.plot(x, y, color=colours[label], lw=1.0, alpha=0.8,
                        label=f"{label} ({len(runs)})" if i == 0 else None)
        ax.axhline(ref["medium40"], color="k", ls="--", lw=1,
                   label=f"hand-made gait {ref['medium40']:.3f} (medium40)")
        ax.axhline(ref["paper"], color="k", ls=":", lw=1,
                   label=f"hand-made gait {ref['paper']:.3f} (paper)")
        ax.set_xlabel("evaluations" if kind == "evals" else "wall time [min] (shared machine)")
        ax.set_ylabel("best f so far (medium40)")
        ax.set_ylim(bottom=-0.3)  # the first batches' lows (down to -1.6) are cut off
        ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(HERE / f"best_vs_{kind}.png", dpi=110)
        plt.close(fig)


def _both_metrics(ours: list[dict], others: dict[str, list[dict]]) -> dict:
    """:func:`verdicts` on the primary metric (best f) and on the secondary
    (that control's f at paper, a FAILED re-simulation the worst value)."""
    return {
        "best_f": verdicts([r["best_f"] for r in ours],
                           {k: [r["best_f"] for r in v] for k, v in others.items()}),
        "best_f_paper": verdicts([_paper(r["best_f_paper"]) for r in ours],
                                 {k: [_paper(r["best_f_paper"]) for r in v]
                                  for k, v in others.items()}),
    }


def _method_row(label: str, runs: list[dict], planned: int) -> str:
    """One method's table row: its seeds' best f, the median, the same at paper."""
    f = [r["best_f"] for r in runs]
    fp = [_paper(r["best_f_paper"]) for r in runs]
    return (f"| `{label}` | {len(runs)} of {planned} | "
            + ", ".join(f"{r['seed']}: {v:.4f}" for r, v in zip(runs, f, strict=True))
            + f" | {np.median(f):.4f} | " + ", ".join(f"{v:.4f}" for v in fp)
            + f" | {np.median(fp):.4f} |")


def _tests_block(out: dict, ours: str, baselines) -> list[str]:
    """The verdict table's lines, or the line saying which methods are not in."""
    if not out["tests"]:
        missing = [k for k, done in out["complete"].items() if not done]
        return ["**Incomplete** (no test before every seed is in, as pre-registered): "
                + ", ".join(f"`{k}`" for k in missing) + " still running or queued."]
    lines = [f"| {ours} against | p (Holm), medium40 | verdict | p (Holm), paper | verdict |",
             "|---|---|---|---|---|"]
    for k in baselines:
        a, b = out["tests"]["best_f"][k], out["tests"]["best_f_paper"][k]
        lines.append(f"| `{k}` | {a['p_holm']:.4g} | {a['verdict']} | "
                     f"{b['p_holm']:.4g} | {b['verdict']} |")
    return lines


def analyse() -> dict:
    by_label = load()
    void = by_label.pop("void")
    ref = _reference_gait()
    complete = {k: len(v) == len(planned_seeds(k)) for k, v in by_label.items()}
    out: dict = {"reference_gait": ref, "cma_config": chosen_cma(), "complete": complete,
                 "runs": {k: [{"seed": r["seed"], "best_f": r["best_f"],
                               "best_f_paper": r["best_f_paper"]}
                              for r in v] for k, v in by_label.items()},
                 "void": [{"name": r["name"], "reason": r["void_reason"]} for r in void]}
    tests: dict = {}
    if all(complete.values()):
        tests = _both_metrics(by_label[OURS], {k: by_label[k] for k in BASELINES})
    out["tests"] = tests
    # the question's answer: a win at medium40 against every one of the five
    out["ours_beats_every_baseline"] = (
        all(t["verdict"] == "win" for t in tests["best_f"].values()) if tests else None)
    (HERE / "analysis.json").write_text(json.dumps(out, indent=1) + "\n")
    if any(by_label.values()):
        _figures(by_label, ref)
    return out


def table(out: dict) -> str:
    """The pre-registered table (markdown) of :func:`analyse`'s output."""
    lines = ["| method | seeds in | best f (medium40) per seed | median | best f at paper per seed "
             "| median at paper |", "|---|---|---|---|---|---|"]
    for label in LABELS:
        runs = sorted(out["runs"][label], key=lambda r: r["seed"])
        if not runs:
            lines.append(f"| `{label}` | 0 of {len(planned_seeds(label))} | | | | |")
            continue
        lines.append(_method_row(label, runs, len(planned_seeds(label))))
    for v in out.get("void", []):
        lines.append(f"| void: `{v['name']}` | | {v['reason']} | | | |")
    ref = out["reference_gait"]
    lines.append(f"| hand-made gait | | {ref['medium40']:.4f} | | {ref['paper']:.4f} | |")
    lines.append("")
    lines += _tests_block(out, "ours", BASELINES)
    if out.get("ours_beats_every_baseline") is not None:
        yes = "yes" if out["ours_beats_every_baseline"] else "no"
        lines += ["", f"**Our DUO wins against every baseline at medium40 (after Holm): {yes}.**"]
    return "\n".join(lines) + "\n"


def analyse_dibo() -> dict:
    """The DiBO-protocol part: per function, our DUO against each of
    ``DIBO_BASELINES`` (Holm over those three), best f at 10,000 evaluations."""
    entries = list(dibo_entries())
    everything = [json.loads(e.result.read_text()) for e in entries if e.result.is_file()]
    check_planned(everything, entries)
    # the part's void rules: its commit, one digest per run (no digest vote)
    mark_void(everything, DIBO_COMMIT, compare_digests=False)
    out: dict = {"commit": DIBO_COMMIT, "published_dibo": DIBO_PUBLISHED, "functions": {},
                 "void": [{"name": r["name"], "reason": r["void_reason"]}
                          for r in everything if r["void"]]}
    for fn in DIBO_FUNCTIONS:
        runs = {k: sorted(({"seed": r["seed"], "best_f": r["best_f"]} for r in everything
                           if not r["void"] and r["label"] == k
                           and r["name"].startswith(f"dibo-{k}-{fn}-")),
                          key=lambda r: r["seed"])
                for k in DIBO_LABELS}
        complete = {k: len(v) == len(SEEDS_OTHER) for k, v in runs.items()}
        tests = {}
        if all(complete.values()):
            tests = verdicts([r["best_f"] for r in runs[OURS]],
                             {k: [r["best_f"] for r in runs[k]] for k in DIBO_BASELINES})
        dibo = [r["best_f"] for r in runs["dibo_faithful"]]
        part = {"runs": runs, "complete": complete, "tests": tests}
        if fn == "ackley":  # the goal is defined on Ackley-200 only: a median >= -1.28
            part["dibo_within_2x_of_published"] = (
                None if not complete["dibo_faithful"]
                else bool(np.median(dibo) >= 2.0 * DIBO_PUBLISHED[fn]))
        out["functions"][fn] = part
    (HERE / "analysis_dibo.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


def table_dibo(out: dict) -> str:
    """The DiBO-protocol part's pre-registered table (markdown)."""
    lines = ["| function | method | seeds in | best f at 10,000 per seed | median | mean |",
             "|---|---|---|---|---|---|"]
    for fn, part in out["functions"].items():
        for label in DIBO_LABELS:
            runs = part["runs"][label]
            vals = ", ".join(f"{r['seed']}: {r['best_f']:.4g}" for r in runs)
            f = [r["best_f"] for r in runs]
            med, mean = (f"{np.median(f):.4g}", f"{np.mean(f):.4g}") if runs else ("", "")
            lines.append(f"| {fn}-200 | `{label}` | {len(runs)} of {len(SEEDS_OTHER)} | {vals} "
                         f"| {med} | {mean} |")
        lines.append(f"| {fn}-200 | DiBO, published (mean of its seeds 0-3) | | | | "
                     f"{out['published_dibo'][fn]:g} |")
    for v in out.get("void", []):
        lines.append(f"| void: `{v['name']}` | | | {v['reason']} | | |")
    lines.append("")
    for fn, part in out["functions"].items():
        if part.get("dibo_within_2x_of_published") is not None:
            yes = "yes" if part["dibo_within_2x_of_published"] else "no"
            lines += [f"**{fn}-200: `dibo_faithful`'s median within 2× of the published "
                      f"{out['published_dibo'][fn]:g} (≥ {2 * out['published_dibo'][fn]:g}): "
                      f"{yes}.**", ""]
        if part["tests"]:
            lines += [f"| {fn}-200: ours against | p (Holm) | verdict |", "|---|---|---|"]
            lines += [f"| `{k}` | {t['p_holm']:.4g} | {t['verdict']} |"
                      for k, t in part["tests"].items()]
            lines.append("")
        else:
            missing = [k for k, done in part["complete"].items() if not done]
            lines.append(f"**{fn}-200 incomplete** (no test before every seed is in): "
                         + ", ".join(f"`{k}`" for k in missing) + " still running or queued.")
            lines.append("")
    return "\n".join(lines)


def analyse_extra() -> dict:
    """The extra 8,000-evaluation runs (the protocol's "Extra runs": reported,
    not tested): each one's best f, that control's f at ``paper``, and whether
    it is above the hand-made gait's f at ``paper`` (the issue's goal for our
    DUO; a FAILED re-simulation is not above). A run off the protocol's code
    is void, as in the main part (its simulator digest is compared with the
    main part's runs as well, so that one extra run alone is checked too)."""
    entries = [e for e in confirm_entries() if e.evals != 2000]
    extra = {e.name: json.loads(e.result.read_text()) for e in entries if e.result.is_file()}
    check_planned(list(extra.values()), entries)
    main = [json.loads(e.result.read_text()) for e in confirm_entries()
            if e.evals == 2000 and e.result.is_file()]
    mark_void(main + list(extra.values()))
    ref = _reference_gait()
    rows = []
    for e in entries:
        r = extra.get(e.name)
        row: dict = {"name": e.name, "label": e.label, "seed": e.seed, "evals": e.evals,
                     "in": r is not None}
        if r is not None:
            paper = _paper(r["best_f_paper"])
            row.update(best_f=r["best_f"],
                       best_f_paper=None if not np.isfinite(paper) else paper,
                       void=r["void"], void_reason=r["void_reason"],
                       above_hand_made_at_paper=bool(not r["void"] and paper > ref["paper"]))
        rows.append(row)
    out = {"reference_gait": ref, "runs": rows}
    (HERE / "analysis_extra.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


def table_extra(out: dict) -> str:
    """The extra runs' table (markdown): reported, not tested."""
    ref = out["reference_gait"]
    lines = ["| run | evaluations | best f (medium40) | its f at paper | above the hand-made "
             f"gait at paper ({ref['paper']:.4f}) |", "|---|---|---|---|---|"]
    for r in out["runs"]:
        if not r["in"]:
            lines.append(f"| `{r['name']}` | {r['evals']:,} | not in yet | | |")
            continue
        paper = "FAILED" if r["best_f_paper"] is None else f"{r['best_f_paper']:.4f}"
        verdict = (f"void: {r['void_reason']}" if r["void"]
                   else "yes" if r["above_hand_made_at_paper"] else "no")
        lines.append(f"| `{r['name']}` | {r['evals']:,} | {r['best_f']:.4f} | {paper} "
                     f"| {verdict} |")
    return "\n".join(lines) + "\n"


def analyse_frame() -> dict:
    """The frame part: ``duo_frame`` (its own commit, ``FRAME_COMMIT``)
    against the main part's valid ``cma`` and ``duo`` runs, best f and its f
    at ``paper``, Holm over the two; no test before all 24 runs are in."""
    entries = list(frame_entries())
    frame = [json.loads(e.result.read_text()) for e in entries if e.result.is_file()]
    check_planned(frame, entries)
    # the part's void rules: its commit, one digest per run (no digest vote)
    mark_void(frame, FRAME_COMMIT, compare_digests=False)
    main = load()
    runs = {FRAME_LABEL: [r for r in frame if not r["void"]],
            **{k: main[k] for k in FRAME_BASELINES}}
    complete = {k: len(v) == len(SEEDS_MAIN) for k, v in runs.items()}
    out: dict = {"commit": FRAME_COMMIT, "cma_config": chosen_cma(), "complete": complete,
                 "runs": {k: sorted(({"seed": r["seed"], "best_f": r["best_f"],
                                      "best_f_paper": r["best_f_paper"]} for r in v),
                                    key=lambda r: r["seed"]) for k, v in runs.items()},
                 "void": [{"name": r["name"], "reason": r["void_reason"]}
                          for r in frame if r["void"]]}
    tests: dict = {}
    if all(complete.values()):
        tests = _both_metrics(runs[FRAME_LABEL], {k: runs[k] for k in FRAME_BASELINES})
    out["tests"] = tests
    # the amendment's item 5: a win against both at medium40 makes the frame the default
    out["frame_becomes_default"] = (
        all(tests["best_f"][k]["verdict"] == "win" for k in FRAME_BASELINES) if tests else None)
    (HERE / "analysis_frame.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


def table_frame(out: dict) -> str:
    """The frame part's pre-registered table (markdown)."""
    lines = ["| method | seeds in | best f (medium40) per seed | median | best f at paper per "
             "seed | median at paper |", "|---|---|---|---|---|---|"]
    for label, runs in out["runs"].items():
        if not runs:
            lines.append(f"| `{label}` | 0 of {len(SEEDS_MAIN)} | | | | |")
            continue
        lines.append(_method_row(label, runs, len(SEEDS_MAIN)))
    for v in out.get("void", []):
        lines.append(f"| void: `{v['name']}` | | {v['reason']} | | | |")
    lines.append("")
    lines += _tests_block(out, f"`{FRAME_LABEL}`", FRAME_BASELINES)
    if out.get("frame_becomes_default") is not None:
        yes = "yes" if out["frame_becomes_default"] else "no"
        lines += ["", "**A win against both at medium40, so the frame becomes the default: "
                  f"{yes}.**"]
    return "\n".join(lines) + "\n"


def write_readme_table(out: dict, marker: str = "table", render=table) -> None:
    path = HERE / "README.md"
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    text = path.read_text()
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{render(out)}{end}{tail}")


def main() -> None:
    out = analyse()
    write_readme_table(out)
    write_readme_table(analyse_dibo(), "dibo", table_dibo)
    write_readme_table(analyse_frame(), "frame", table_frame)
    write_readme_table(analyse_extra(), "extra", table_extra)
    print(json.dumps({k: v for k, v in out.items() if k != "runs"}, indent=1))
