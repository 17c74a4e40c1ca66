"""The adaptation part's pre-registered analysis (experiments/confirmation/adaptation.py)."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest
from scipy.stats import wilcoxon

from experiments.confirmation.adaptation import (
    CONSTRAINTS,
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
    w = sum(ri for ri, x in zip(r, d, strict=True) if x > 0)
    flips = product((0, 1), repeat=len(r))
    stats = [sum(ri for ri, s in zip(r, signs, strict=True) if s) for signs in flips]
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


VERSIONS = {"git_describe": "abc1234", "sim_digest": "d"}


def _budget_fig(edit, cma, names=CONSTRAINTS, sigma0=0.1):
    n = len(edit)
    at = {k: {"mean": {"edit": float(np.mean(edit)), "cma": float(np.mean(cma))},
              "recovery_of_means": {"edit": 0.5, "cma": 0.4},
              "best": {"edit": list(edit), "cma": list(cma)}} for k in ("16", "64", "256")}
    return {"versions": VERSIONS, "model": "confirm-duo-8000-s200-x", "starts": n,
            "budget": 256, "round": 16, "noise_level": 2, "seed": 0, "sigma0": sigma0,
            "initial": [0.4] * n,
            "constraints": {name: {"constrained": [0.2] * n, "at": at} for name in names}}


def _verdict(out):
    return next(iter(out["rows"].values()))["verdict"]


def test_budget_verdicts_follow_holm_and_the_sign():
    ahead = analyse_budget(_budget_fig(np.linspace(0.30, 0.37, 8), [0.25] * 8), sigma0=0.1)
    row = ahead["rows"]["muscles_x0.75"]
    assert ahead["family"] == 3
    assert row["p_two_sided"] == pytest.approx(2 / 256) and row["verdict"] == "win (edit search)"
    assert row["p_holm"] == pytest.approx(3 * 2 / 256)
    behind = analyse_budget(_budget_fig([0.25] * 8, np.linspace(0.30, 0.37, 8)), sigma0=0.1)
    assert _verdict(behind) == "loss (CMA-ES ahead)"
    mixed = analyse_budget(_budget_fig([0.3, 0.2, 0.3, 0.2, 0.3, 0.2, 0.3, 0.2], [0.25] * 8),
                           sigma0=0.1)
    assert _verdict(mixed) == "tie"
    assert "win (edit search)" in table_adaptation({"edit": None, "budget": ahead})


def test_a_failed_cma_start_counts_for_the_edit_and_a_zero_median_goes_by_w():
    """Part B's FAILED rule and the verdict's tiebreak. Four starts tie (both at
    the constrained f), three small edit gains and one FAILED CMA-ES start:
    4 non-zero pairs, all for the edit, two-sided p = 2/16. Failed with a
    FAILED pair taken as a zero (3 non-zero pairs, p = 2/8)."""
    edit = [0.25, 0.25, 0.25, 0.25, 0.30, 0.31, 0.32, 0.33]
    cma = [0.25, 0.25, 0.25, 0.25, 0.29, 0.30, 0.31, -np.inf]
    row = analyse_budget(_budget_fig(edit, cma), sigma0=0.1)["rows"]["muscles_x0.75"]
    assert row["n_failed"] == {"edit": 0, "cma": 1}
    assert row["n_nonzero"] == 4 and row["p_two_sided"] == pytest.approx(2 / 16)
    # five ties and three edit gains: the median difference is 0, W+ is larger
    zero = analyse_budget(_budget_fig([0.25] * 5 + [0.3] * 3, [0.25] * 8), sigma0=0.1)
    r = zero["rows"]["muscles_x0.75"]
    assert r["median_difference"] == 0.0 and r["w_plus_larger"] and r["verdict"] == "tie"


@pytest.mark.parametrize("change, why", [
    ({"names": CONSTRAINTS[:1]}, "constraints missing"),
    ({"sigma0": 0.2}, "sigma0 is 0.2"),
])
def test_a_file_that_is_not_the_protocols_gets_no_test(change, why):
    """A partial file (a crashed run writes after each constraint) or another
    σ0: no verdict. Failed without the check: the one-constraint file gave a
    win at Holm-adjusted p 0.0078."""
    out = analyse_budget(_budget_fig(np.linspace(0.30, 0.37, 8), [0.25] * 8, **change),
                         sigma0=0.1)
    assert "rows" not in out and any(why in p for p in out["incomplete"])
    assert "no test" in table_adaptation({"edit": None, "budget": out})


def test_a_dirty_or_unrecorded_checkout_gets_no_test():
    fig = _budget_fig(np.linspace(0.30, 0.37, 8), [0.25] * 8)
    fig["versions"] = {"git_describe": "abc1234-dirty"}
    assert "incomplete" in analyse_budget(fig, sigma0=0.1)
    del fig["versions"]
    assert "incomplete" in analyse_budget(fig, sigma0=0.1)


def _edit_fig(gains, n=10, seed=0):
    rng = np.random.default_rng(seed)
    fig = {"versions": VERSIONS, "model": "confirm-duo-8000-s200-x", "top": 64,
           "start": "generated", "seed": 0, "jump": "4", "noise_levels": [2],
           "initial": [0.4] * n, "constraints": {}}
    for name, gain in zip(CONSTRAINTS, gains, strict=True):
        yc = rng.uniform(0.1, 0.2, n)
        fig["constraints"][name] = {
            "constrained": yc.tolist(), "resampled": [0.2] * n,
            "levels": {"2": {"edited": (yc + gain + rng.normal(0, 0.01, n)).tolist(),
                             "random_move": (yc - 0.05).tolist(),
                             "recovery_edited": {"of_means": 0.3, "median": 0.2}}}}
    return fig


def test_edit_tests_are_holm_adjusted_over_the_family():
    out = analyse_edit(_edit_fig((0.05, 0.0, -0.05)))
    assert out["family"] == 6
    rows = out["rows"]
    assert rows["muscles_x0.75"]["rejected edited>constrained"]
    assert not rows["suction_x0.25"]["rejected edited>constrained"]
    assert not rows["arms_1357_off"]["rejected edited>constrained"]
    tests = ("constrained", "random_move")
    smallest = min(r[f"p edited>{t}"] for r in rows.values() for t in tests)
    adjusted = min(r[f"p_holm edited>{t}"] for r in rows.values() for t in tests)
    assert adjusted == pytest.approx(min(1.0, 6 * smallest))
    fig = _edit_fig((0.05, 0.0, -0.05))
    fig["noise_levels"] = [2, 4]
    assert "incomplete" in analyse_edit(fig)


def test_the_sigma0_rule(tmp_path):
    """Highest mean over the constraints at 64; a tie to 4 decimals goes to
    the earlier of 0.1, 0.05, 0.2, 0.4; different constrained values refuse."""
    import json

    from experiments.editing.cma_sigma_choice import GRID, choose

    def write(scores, constrained=0.2):
        for s in GRID:
            cons = {c: {"constrained": [constrained if s == 0.4 else 0.2] * 4,
                        "at": {"64": {"mean": {"cma": scores[s]}}}} for c in CONSTRAINTS}
            (tmp_path / f"sigma_{s}.json").write_text(json.dumps(
                {"sigma0": s, "budget": 64, "starts": 4, "constraints": cons}))

    write({0.1: 0.30, 0.05: 0.31, 0.2: 0.29, 0.4: 0.2})
    assert choose(tmp_path)["chosen"] == 0.05
    write({0.1: 0.30001, 0.05: 0.30004, 0.2: 0.30, 0.4: 0.2})
    assert choose(tmp_path)["chosen"] == 0.1
    write({0.1: 0.30, 0.05: 0.31, 0.2: 0.29, 0.4: 0.2}, constrained=0.21)
    with pytest.raises(SystemExit, match="constrained values"):
        choose(tmp_path)
    # a file written after its first constraint only (the tool writes as it goes)
    write({0.1: 0.30, 0.05: 0.31, 0.2: 0.29, 0.4: 0.2})
    partial = json.loads((tmp_path / "sigma_0.2.json").read_text())
    del partial["constraints"]["arms_1357_off"]
    (tmp_path / "sigma_0.2.json").write_text(json.dumps(partial))
    with pytest.raises(SystemExit, match="not complete"):
        choose(tmp_path)


def test_the_constraint_names_are_the_simulators():
    """The analysis and the σ0 rule take the simulator's three presets."""
    from experiments.editing.cma_sigma_choice import CONSTRAINTS as SCREENED

    assert CONSTRAINTS == SCREENED == ("muscles_x0.75", "suction_x0.25", "arms_1357_off")
