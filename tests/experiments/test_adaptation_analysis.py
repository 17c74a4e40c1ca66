"""The adaptation part's pre-registered analysis (experiments/confirmation/adaptation.py)."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest
from scipy.stats import wilcoxon

from experiments.confirmation.adaptation import (
    analyse_budget,
    analyse_edit,
    paired_differences,
    signed_rank_exact,
    table_adaptation,
)


def _brute_force(d):
    """P(W+ >= w), P(W+ <= w) over all 2^n sign flips, ranks averaged over ties
    (written apart from the module: sorted-position averaging, explicit flips)."""
    d = [x for x in d if x != 0]
    a = sorted(abs(x) for x in d)
    rank = {}
    for v in set(a):
        pos = [i + 1 for i, x in enumerate(a) if x == v]
        rank[v] = sum(pos) / len(pos)
    r = [rank[abs(x)] for x in d]
    w = sum(ri for ri, x in zip(r, d) if x > 0)
    stats = [sum(ri for ri, s in zip(r, signs) if s) for signs in product((0, 1), repeat=len(r))]
    return (sum(s >= w - 1e-9 for s in stats) / len(stats),
            sum(s <= w + 1e-9 for s in stats) / len(stats))


def test_without_ties_it_is_scipys_exact_test():
    rng = np.random.default_rng(3)
    for n in (5, 8, 12):
        d = rng.normal(0.3, 1.0, n)
        g, less = signed_rank_exact(d)
        assert g == pytest.approx(wilcoxon(d, alternative="greater", method="exact").pvalue,
                                  rel=1e-12)
        assert less == pytest.approx(wilcoxon(d, alternative="less", method="exact").pvalue,
                                     rel=1e-12)


def test_with_ties_it_is_the_exact_sign_flip_distribution():
    """Failed with ties ranked by position instead of averaged (the doubled
    ranks then count other sums)."""
    d = [0.2, -0.2, 0.2, 0.5, -0.1, 0.5, 0.5, 0.3, 0.0, -0.3, 0.7]
    assert signed_rank_exact(d) == pytest.approx(_brute_force(d), abs=1e-12)


def test_the_floor_of_eight_pairs():
    """All 8 differences positive: one-sided 1/256, as the protocol's power statement says."""
    g, less = signed_rank_exact(np.arange(1, 9) * 0.01)
    assert g == pytest.approx(1 / 256) and less == 1.0


def test_a_failed_simulation_is_the_worst_value():
    a = [0.3, 0.4, np.nan, 0.2, -np.inf]
    b = [0.1, 0.1, 0.2, np.nan, -np.inf]
    d = paired_differences(a, b)
    big = 1.0 + 2.0 * 0.3
    assert d.tolist() == pytest.approx([0.2, 0.3, -big, big, 0.0])
    # the FAILED edit outranks every finite difference: with seven small gains
    # and one FAILED edit the test is far from its 1/256 floor
    g, _ = signed_rank_exact(paired_differences([0.2] * 7 + [np.nan], [0.1] * 8))
    assert g == pytest.approx(_brute_force([0.1] * 7 + [-1.2])[0])
    assert g > 0.1


def _budget_fig(edit, cma, name="muscles_x0.75"):
    n = len(edit)
    at = {k: {"mean": {"edit": float(np.mean(edit)), "cma": float(np.mean(cma))},
              "recovery_of_means": {"edit": 0.5, "cma": 0.4},
              "best": {"edit": list(edit), "cma": list(cma)}} for k in ("16", "64", "256")}
    return {"model": "m", "starts": n, "budget": 256, "sigma0": 0.1, "initial": [0.4] * n,
            "constraints": {name: {"constrained": [0.2] * n, "at": at}}}


def test_budget_verdicts_follow_holm_and_the_sign():
    ahead = analyse_budget(_budget_fig(np.linspace(0.30, 0.37, 8), [0.25] * 8))
    (row,) = ahead["rows"].values()
    assert row["p_two_sided"] == pytest.approx(2 / 256) and row["verdict"] == "win (edit search)"
    behind = analyse_budget(_budget_fig([0.25] * 8, np.linspace(0.30, 0.37, 8)))
    assert next(iter(behind["rows"].values()))["verdict"] == "loss (CMA-ES ahead)"
    mixed = analyse_budget(_budget_fig([0.3, 0.2, 0.3, 0.2, 0.3, 0.2, 0.3, 0.2], [0.25] * 8))
    assert next(iter(mixed["rows"].values()))["verdict"] == "tie"
    assert "win (edit search)" in table_adaptation({"edit": None, "budget": ahead})


def test_edit_tests_are_holm_adjusted_over_the_family():
    n = 10
    rng = np.random.default_rng(0)
    fig = {"model": "m", "initial": [0.4] * n, "constraints": {}}
    for name, gain in (("a", 0.05), ("b", 0.0)):
        yc = rng.uniform(0.1, 0.2, n)
        fig["constraints"][name] = {
            "constrained": yc.tolist(), "resampled": [0.2] * n,
            "levels": {"2": {"edited": (yc + gain + rng.normal(0, 0.01, n)).tolist(),
                             "random_move": (yc - 0.05).tolist(),
                             "recovery_edited": {"of_means": 0.3, "median": 0.2}}}}
    out = analyse_edit(fig)
    assert out["family"] == 4
    ra, rb = out["rows"]["a"], out["rows"]["b"]
    assert ra["rejected edited>constrained"] and not rb["rejected edited>constrained"]
    # Holm's smallest adjusted p is the family size times the smallest raw p
    smallest = min(r[f"p edited>{t}"] for r in (ra, rb) for t in ("constrained", "random_move"))
    adjusted = min(r[f"p_holm edited>{t}"] for r in (ra, rb)
                   for t in ("constrained", "random_move"))
    assert adjusted == pytest.approx(min(1.0, 4 * smallest))
