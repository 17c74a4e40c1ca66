"""The confirmation's statistics and queue (experiments/confirmation)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from experiments.confirmation import analyse as an
from experiments.confirmation import queue as q


def test_the_exact_test_is_scipys_without_ties_and_conditional_with_them():
    """Without ties the enumeration equals scipy's exact one-sided p; with
    ties it stays a valid p (all values equal gives 1). Fails on a test that
    counts only U strictly above the observed one (p too small), or on a
    two-sided p."""
    rng = np.random.default_rng(0)
    for na, nb in ((8, 8), (8, 4), (3, 3)):
        for shift in (0.0, 0.7, 2.0):
            a, b = rng.normal(shift, 1, na), rng.normal(0, 1, nb)
            want = mannwhitneyu(a, b, alternative="greater", method="exact").pvalue
            assert an.exact_mw_greater(a, b) == pytest.approx(want, abs=1e-12)
    assert an.exact_mw_greater([1.0] * 4, [1.0] * 4) == 1.0
    # the floor for 8 against 4 is 1/495, for 3 against 3 it is 1/20
    assert an.exact_mw_greater(range(10, 18), range(4)) == pytest.approx(1 / 495)
    assert an.exact_mw_greater([4, 5, 6], [1, 2, 3]) == pytest.approx(1 / 20)


def test_holm_steps_down_and_stays_monotone():
    """Holm on (0.01, 0.04, 0.03, 0.2, 0.001) over m = 5: 0.005, 0.04, 0.09,
    0.09 (monotone: 2 × 0.04 = 0.08 < 0.09), 0.2. Fails on Bonferroni (every
    p × 5) or without the running maximum."""
    got = an.holm({"a": 0.01, "b": 0.04, "c": 0.03, "d": 0.2, "e": 0.001})
    assert got == pytest.approx({"e": 0.005, "a": 0.04, "c": 0.09, "b": 0.09, "d": 0.2})


def test_verdicts_name_a_win_a_loss_and_a_tie():
    ours = [10, 11, 12, 13, 14, 15, 16, 17]
    others = {"worse": [0, 1, 2, 3], "better": [30, 31, 32, 33], "same": [11.5, 13.5, 15.5, 9]}
    v = an.verdicts(ours, others)
    assert {k: x["verdict"] for k, x in v.items()} == {"worse": "win", "better": "loss",
                                                       "same": "tie"}


def test_the_queue_runs_the_protocols_seeds_in_its_order():
    entries = q.confirm_entries()
    names = [e.name for e in entries]
    assert len(names) == len(set(names))
    seeds = lambda label, n=2000: sorted(e.seed for e in entries  # noqa: E731
                                         if e.label == label and e.evals == n)
    assert seeds("duo") == seeds("cma") == list(range(100, 108))
    for label in ("duo_paper", "diffbbo", "random", "dibo_faithful"):
        assert seeds(label) == list(range(100, 104))
    assert seeds("duo", 8000) == seeds("cma", 8000) == [200]
    assert names[:4] == ["confirm-duo-s100", "confirm-duo-s101", "confirm-cma-s100",
                         "confirm-duo-s102"]
    # no seed of the confirmation was used for development
    assert not {e.seed for e in entries} & set(q.DEV_SEEDS)


def test_screen_runs_are_medium_and_in_process_and_confirmation_runs_are_not():
    screen = q.command(q.screen_entries()[0])
    assert "objective.preset=medium" in screen and "dispatch.backend=inprocess" in screen
    duo = q.command(q.confirm_entries()[0])
    assert "seed=100" in duo and not any("objective.preset" in s for s in duo)
    from coordinator.config import load_config

    cfg = load_config(q.HERE / "configs" / "duo.toml")
    assert cfg.objective.preset == "medium40" and cfg.budget.total_evals == 2000


def test_the_screen_rule_picks_the_best_mean_and_breaks_ties_to_the_larger_population(
        tmp_path, monkeypatch):
    monkeypatch.setattr(q, "SCREEN", tmp_path)
    monkeypatch.setattr(q, "CHOICE", tmp_path / "choice.json")
    values = {"cma_p100_s03": (0.20, 0.10), "cma_p20_s03": (0.16, 0.14),
              "cma_p20_s05": (0.12, 0.10)}
    for e in q.screen_entries():
        e.result.write_text(json.dumps({"best_f": values[e.config][e.seed]}))
    assert q.choose() == "cma_p100_s03"  # 0.15 against 0.15: the larger population
    (tmp_path / "choice.json").unlink()
    values["cma_p20_s03"] = (0.17, 0.14)
    for e in q.screen_entries():
        e.result.write_text(json.dumps({"best_f": values[e.config][e.seed]}))
    assert q.choose() == "cma_p20_s03"
    assert json.loads((tmp_path / "choice.json").read_text())["chosen"] == "cma_p20_s03"


def test_partial_ties_match_the_permutation_test():
    """With some values tied, the enumeration is the exact conditional test
    (scipy's permutation_test on scipy's U gives the same p, 0.786 here).
    Failed with ties counted 0 in U (0.857; checked once)."""
    from scipy.stats import permutation_test

    a, b = [0.0, 1.0, 3.0, 1.0], [1.0, 3.0, 1.0, 1.0]

    def u(x, y):  # scipy's U (ties count 1/2), independent of the code under test
        return mannwhitneyu(x, y, alternative="greater").statistic

    want = permutation_test((a, b), u, permutation_type="independent",
                            alternative="greater", n_resamples=np.inf).pvalue
    assert an.exact_mw_greater(a, b) == pytest.approx(want, abs=1e-12)


def test_runs_off_the_protocols_code_are_void_and_never_tested():
    """A run whose iterations disagree on the simulator digest, whose digest
    differs from the others', or whose git describe is not the protocol's
    commit is void. Fails if any of the three is let through."""
    ok = {"sim_digests": ["a"], "git_describe": [an.PROTOCOL_COMMIT]}
    runs = [dict(ok), dict(ok), {"sim_digests": ["a", "b"], "git_describe": ok["git_describe"]},
            {"sim_digests": ["c"], "git_describe": ok["git_describe"]},
            {"sim_digests": ["a"], "git_describe": [an.PROTOCOL_COMMIT + "-dirty"]}]
    an.mark_void(runs)
    assert [r["void"] for r in runs] == [False, False, True, True, True]
    assert "disagree" in runs[2]["void_reason"] and "differs" in runs[3]["void_reason"]
    assert "git describe" in runs[4]["void_reason"]


def test_the_digest_vote_counts_only_runs_of_the_right_commit_and_refuses_a_tie():
    """The other runs' digest is the majority among runs with the protocol's
    commit and one digest; runs off the commit do not vote, and a tie is
    refused rather than settled by set order. Failed on the earlier vote
    (every run voted, ``max(set(...))``): the two off-commit "b" runs
    outvoted the right ones and voided the good "a" runs for their digest."""
    good = {"sim_digests": ["a"], "git_describe": [an.PROTOCOL_COMMIT]}
    stale = {"sim_digests": ["b"], "git_describe": ["fff0000"]}
    runs = [dict(good), dict(good), dict(stale), dict(stale), dict(stale)]
    an.mark_void(runs)
    assert [r["void"] for r in runs] == [False, False, True, True, True]
    assert "differs" not in runs[0]["void_reason"]
    tie = [dict(good), {"sim_digests": ["b"], "git_describe": [an.PROTOCOL_COMMIT]}]
    with pytest.raises(ValueError, match="no majority"):
        an.mark_void(tie)
    an.mark_void(tie, compare_digests=False)  # the DiBO and frame parts: no vote
    assert [r["void"] for r in tie] == [False, False]


def test_a_result_that_is_not_its_planned_run_is_refused(tmp_path, monkeypatch):
    """A result file whose label, seed or number of evaluations is not its
    entry's is a mix-up: the analysis stops with its name instead of testing
    it. Fails if a 1,000-evaluation run (or another seed's file) counts."""
    monkeypatch.setattr(q, "RESULTS", tmp_path)
    monkeypatch.setattr(an, "HERE", tmp_path)
    e = next(e for e in q.confirm_entries() if e.evals == 2000)
    row = {"name": e.name, "label": e.label, "seed": e.seed, "evals": 1000, "best_f": 0.1,
           "best_f_paper": 0.1, "sim_digests": ["d"], "git_describe": [an.PROTOCOL_COMMIT]}
    e.result.parent.mkdir(parents=True, exist_ok=True)
    e.result.write_text(json.dumps(row))
    with pytest.raises(ValueError, match="not a planned run"):
        an.load()
    e.result.write_text(json.dumps({**row, "evals": 2000, "seed": e.seed + 1}))
    with pytest.raises(ValueError, match="not a planned run"):
        an.load()
    e.result.write_text(json.dumps({**row, "evals": 2000}))
    assert [r["name"] for r in an.load()[e.label]] == [e.name]


def test_a_nan_value_is_refused_by_the_test():
    """NaN compares false both ways, so it would add nothing to U and pass
    silently; FAILED values enter the test as -inf instead."""
    with pytest.raises(ValueError, match="NaN"):
        an.exact_mw_greater([0.1, float("nan")], [0.0, 0.2])
    with pytest.raises(ValueError, match="NaN"):
        an.exact_mw_greater([0.1, 0.3], [0.0, float("nan")])
    assert an.exact_mw_greater([0.1, 0.3], [-np.inf, 0.2]) == pytest.approx(2 / 6)  # U = 3 of 4


def test_the_main_answer_needs_a_win_against_every_baseline(tmp_path, monkeypatch):
    """"Our DUO wins against every baseline" is computed once every seed is
    in: all five verdicts at medium40 must be wins. Fails with ``any`` for
    ``all``, with the paper metric deciding, or with a tie counted as a win."""
    monkeypatch.setattr(q, "RESULTS", tmp_path)
    monkeypatch.setattr(q, "CHOICE", tmp_path / "choice.json")
    monkeypatch.setattr(an, "RESULTS", tmp_path)
    monkeypatch.setattr(an, "HERE", tmp_path)
    (tmp_path / "choice.json").write_text(json.dumps({"chosen": "cma_p20_s03"}))
    (tmp_path / "reference_gait.json").write_text(json.dumps({"medium40": 0.41, "paper": 0.4}))

    def write_all(cma_best):
        for e in [e for e in q.confirm_entries() if e.evals == 2000]:
            best = 1.0 + 0.01 * e.seed if e.label == "duo" else (
                cma_best(e.seed) if e.label == "cma" else 0.01 * e.seed)
            e.result.parent.mkdir(parents=True, exist_ok=True)
            e.result.write_text(json.dumps({
                "name": e.name, "label": e.label, "seed": e.seed, "evals": e.evals,
                "best_f": best, "best_f_paper": 0.5, "sim_digests": ["d"],
                "git_describe": [an.PROTOCOL_COMMIT], "best_so_far": [best],
                "iterations": [{"n": 1, "finished_wall_s": 1.0}]}))

    write_all(lambda seed: 0.0)  # every baseline below every duo seed
    out = an.analyse()
    assert {t["verdict"] for t in out["tests"]["best_f"].values()} == {"win"}
    assert out["tests"]["best_f_paper"]["cma"]["verdict"] == "tie"  # all 0.5 at paper
    assert out["ours_beats_every_baseline"] is True
    assert "every baseline at medium40 (after Holm): yes" in an.table(out)
    write_all(lambda seed: 1.0 + 0.01 * seed + (0.005 if seed % 2 else -0.005))  # interleaved
    out = an.analyse()
    assert out["tests"]["best_f"]["cma"]["verdict"] == "tie"
    assert out["tests"]["best_f"]["random"]["verdict"] == "win"
    assert out["ours_beats_every_baseline"] is False
    assert "every baseline at medium40 (after Holm): no" in an.table(out)


def test_the_dibo_part_runs_four_fresh_seeds_of_four_methods_on_both_functions():
    """The pinned DiBO-protocol part: seeds 100-103, both functions, the four
    methods, 10,000 evaluations of the configured 200-d function in-process,
    with no ``--set`` besides seed and name (the configs are the protocol), and
    every setting the amendment states. Failed with CMA-ES's population set to
    20 in one config (checked once)."""
    from coordinator.config import load_config

    entries = q.dibo_entries()
    assert len(entries) == 4 * 2 * 4 and len({e.name for e in entries}) == len(entries)
    assert {e.seed for e in entries} == set(q.SEEDS_OTHER)
    assert not {e.seed for e in entries} & set(q.DEV_SEEDS)
    functions = {"ackley": "ackley_dibo", "rastrigin": "rastrigin_dibo"}
    for e in entries:
        cfg = load_config(q._config_file(e))
        assert (cfg.objective.kind, cfg.objective.name, cfg.objective.dim) == (
            "benchmark", functions[e.function], 200)
        assert cfg.optimizer.method == e.label and cfg.budget.total_evals == 10_000
        assert cfg.dispatch.backend == "inprocess"
        sets = [s for s in q.command(e) if "=" in s and not s.startswith("/")]
        assert sorted(sets) == sorted([f"seed={e.seed}", f"name={e.name}"])
        assert e.result.parent.name == "dibo_protocol"
    # every setting the amendment states, method by method
    stated = {
        "cma": ({"popsize": 100, "sigma0": 0.3}, 100, 99),
        "duo": ({"guidance_scale": 4.0, "fit_window": 500, "fit_window_rule": "top",
                 "denoiser_steps": 400, "surrogate_steps": 200}, 200, 98),
        "duo_paper": ({"denoiser_steps": 400, "surrogate_steps": 200}, 200, 98),
        "dibo_faithful": ({}, 200, 98),
    }
    for e in entries:
        cfg = load_config(q._config_file(e))
        options, d0, iterations = stated[e.label]
        extra = {"buffer_size": {"ackley": 500, "rastrigin": 1000}[e.function]} \
            if e.label == "dibo_faithful" else {}
        assert dict(cfg.optimizer.options) == {**options, **extra}, e.name
        assert (cfg.budget.initial_evals, cfg.budget.iterations,
                cfg.budget.evals_per_iteration) == (d0, iterations, 100), e.name
        if e.label != "cma":
            assert cfg.optimizer.preset == "local", e.name
        assert cfg.torch_threads == 1


def test_the_dibo_analysis_tests_only_complete_families_and_voids_other_code(
        tmp_path, monkeypatch):
    """Per function, Holm over the three baselines once every seed is in;
    a run from another commit is void. Fails if a partial family is tested or
    a run off the pinned commit is counted."""
    monkeypatch.setattr(q, "RESULTS", tmp_path)
    monkeypatch.setattr(an, "HERE", tmp_path)
    monkeypatch.setattr(an, "DIBO_COMMIT", "abc1234")
    for e in q.dibo_entries():
        if e.function == "rastrigin" and e.label == "cma" and e.seed == 103:
            continue  # rastrigin's family stays incomplete
        best = {"duo": 1.0, "cma": 0.0, "duo_paper": 0.5, "dibo_faithful": -2.0}[e.label]
        off = e.function == "rastrigin" and e.seed == 100 and e.label == "duo_paper"
        e.result.parent.mkdir(parents=True, exist_ok=True)
        e.result.write_text(json.dumps({
            "name": e.name, "label": e.label, "seed": e.seed, "evals": e.evals,
            "best_f": best + {100: 0.0, 101: 0.01, 102: 0.02, 103: 0.1}[e.seed],
            "sim_digests": ["e" if e.label == "cma" and e.seed == 101 else "d"],
            "git_describe": ["fff0000" if off else "abc1234"]}))
    out = an.analyse_dibo()
    ack, ras = out["functions"]["ackley"], out["functions"]["rastrigin"]
    assert [v["name"] for v in out["void"]] == ["dibo-duo_paper-rastrigin-s100"]
    assert all(ack["complete"].values()) and not ras["tests"]
    assert not ras["complete"]["cma"] and not ras["complete"]["duo_paper"]
    # 4 against 4, fully separated: p = 1/70 each, Holm 3/70 for all three
    assert {k: t["verdict"] for k, t in ack["tests"].items()} == {
        "cma": "win", "duo_paper": "win", "dibo_faithful": "win"}
    assert max(t["p_holm"] for t in ack["tests"].values()) == pytest.approx(3 / 70)
    assert ack["dibo_within_2x_of_published"] is False  # -1.985 against -0.64
    assert "dibo_within_2x_of_published" not in ras  # the goal is Ackley's only
    text = an.table_dibo(out)
    assert "rastrigin-200 incomplete" in text and "ackley-200: ours against" in text
    assert "| median | mean |" in text and "| -1.985 | -1.968 |" in text
    assert "ackley-200: `dibo_faithful`'s median within 2× of the published -0.64" in text
    # a file whose seed is not its entry's stops the analysis
    e = next(e for e in q.dibo_entries() if e.label == "duo" and e.function == "ackley")
    row = json.loads(e.result.read_text())
    e.result.write_text(json.dumps({**row, "seed": row["seed"] + 1}))
    with pytest.raises(ValueError, match="not a planned run"):
        an.analyse_dibo()


def test_the_frame_part_is_the_adopted_duo_plus_exactly_the_screened_frame():
    """``duo_frame`` is ``duo`` with the four frame options of the screens and
    nothing else, run on seeds 100-107 with no ``--set`` besides seed and
    name. Failed with ``elite_floor = 0.1`` in duo_frame.toml (checked once)."""
    from coordinator.config import load_config

    entries = q.frame_entries()
    assert [e.seed for e in entries] == list(q.SEEDS_MAIN)
    assert {e.label for e in entries} == {q.FRAME_LABEL}
    assert not {e.name for e in entries} & {e.name for e in q.confirm_entries()}
    duo = load_config(q.HERE / "configs" / "duo.toml").model_dump()
    for e in entries:
        frame = load_config(q._config_file(e)).model_dump()
        options = frame["optimizer"].pop("options")
        assert options == {**duo["optimizer"]["options"], "elite_frame": True,
                           "elite_fraction": 0.1, "elite_width": 2.0, "elite_floor": 0.05}
        assert {k: v for k, v in frame.items() if k != "optimizer"} == {
            k: v for k, v in duo.items() if k != "optimizer"}
        assert frame["optimizer"] == {k: v for k, v in duo["optimizer"].items()
                                      if k != "options"}
        sets = [s for s in q.command(e) if "=" in s and not s.startswith("/")]
        assert sorted(sets) == sorted([f"seed={e.seed}", f"name={e.name}"])


def test_the_frame_analysis_waits_for_all_three_and_voids_other_code(tmp_path, monkeypatch):
    """``duo_frame`` against the main part's ``cma`` and ``duo``, Holm over the
    two, only once all 24 runs are in; a ``duo_frame`` run off FRAME_COMMIT is
    void. Fails if a partial family is tested or an off-commit run counted."""
    monkeypatch.setattr(q, "RESULTS", tmp_path)
    monkeypatch.setattr(q, "CHOICE", tmp_path / "choice.json")
    monkeypatch.setattr(an, "HERE", tmp_path)
    monkeypatch.setattr(an, "FRAME_COMMIT", "abc1234")
    (tmp_path / "choice.json").write_text(json.dumps({"chosen": "cma_p20_s05"}))

    def write(e, best, commit):
        e.result.parent.mkdir(parents=True, exist_ok=True)
        e.result.write_text(json.dumps({
            "name": e.name, "label": e.label, "seed": e.seed, "evals": e.evals, "best_f": best,
            "best_f_paper": best, "sim_digests": ["d"], "git_describe": [commit]}))

    main = [e for e in q.confirm_entries() if e.evals == 2000 and e.label in ("cma", "duo")]
    for e in main:
        write(e, {"cma": 0.2, "duo": 0.1}[e.label] + 0.001 * e.seed, an.PROTOCOL_COMMIT)
    frames = q.frame_entries()
    for e in frames:
        write(e, 0.3 + 0.001 * e.seed, "fff0000" if e.seed == 100 else "abc1234")
    write(frames[1], 0.3 + 0.001 * frames[1].seed, "abc1234")  # (digest below)
    row = json.loads(frames[1].result.read_text())
    frames[1].result.write_text(json.dumps({**row, "sim_digests": ["e"]}))  # no vote here
    out = an.analyse_frame()
    assert [v["name"] for v in out["void"]] == ["confirm-duo_frame-s100"]
    assert not out["tests"] and not out["complete"][q.FRAME_LABEL]
    write(frames[0], 0.4, "abc1234")
    out = an.analyse_frame()
    assert all(out["complete"].values())
    # 8 against 8, fully separated: p = 1/12870 each, Holm 2/12870 for the first
    assert {k: t["verdict"] for k, t in out["tests"]["best_f"].items()} == {
        "cma": "win", "duo": "win"}
    assert max(t["p_holm"] for t in out["tests"]["best_f"].values()) == pytest.approx(2 / 12870)
    assert out["frame_becomes_default"] is True
    assert "`duo_frame` against" in an.table_frame(out)
    assert "so the frame becomes the default: yes" in an.table_frame(out)
    for e in main:  # cma now interleaved with duo_frame: a win against duo alone
        if e.label == "cma":
            write(e, 0.3 + 0.001 * e.seed + (0.0005 if e.seed % 2 else -0.0005),
                  an.PROTOCOL_COMMIT)
    write(frames[0], 0.3 + 0.001 * 100, "abc1234")
    out = an.analyse_frame()
    assert out["tests"]["best_f"]["duo"]["verdict"] == "win"
    assert out["tests"]["best_f"]["cma"]["verdict"] == "tie"
    assert out["frame_becomes_default"] is False
    assert "so the frame becomes the default: no" in an.table_frame(out)
    row = json.loads(frames[2].result.read_text())
    frames[2].result.write_text(json.dumps({**row, "evals": 1000}))
    with pytest.raises(ValueError, match="not a planned run"):
        an.analyse_frame()


def test_the_extra_runs_are_read_against_the_hand_made_gait_at_paper(tmp_path, monkeypatch):
    """The 8,000-evaluation runs are reported, not tested: a run is above the
    hand-made gait only by its best control's f at ``paper`` (not at
    medium40), a FAILED (or NaN) re-simulation is not above, and a run off
    the protocol's code or with another simulator digest than the main
    part's is void. Fails if medium40's value or reference decides, if a 2,000
    run is listed, or if a void run counts."""
    monkeypatch.setattr(q, "RESULTS", tmp_path)
    monkeypatch.setattr(an, "RESULTS", tmp_path)
    monkeypatch.setattr(an, "HERE", tmp_path)
    (tmp_path / "reference_gait.json").write_text(json.dumps({"medium40": 0.41, "paper": 0.40}))
    extra = [e for e in q.confirm_entries() if e.evals != 2000]
    assert sorted(e.label for e in extra) == ["cma", "duo"] and {e.evals for e in extra} == {8000}

    def write(e, best, paper, commit=an.PROTOCOL_COMMIT, digest="d"):
        e.result.parent.mkdir(parents=True, exist_ok=True)
        e.result.write_text(json.dumps({
            "name": e.name, "label": e.label, "seed": e.seed, "evals": e.evals, "best_f": best,
            "best_f_paper": paper, "sim_digests": [digest], "git_describe": [commit]}))

    for e in [e for e in q.confirm_entries() if e.evals == 2000][:3]:
        write(e, 0.1, 0.1)           # main-part runs: the common digest is theirs
    duo, cma = sorted(extra, key=lambda e: e.label != "duo")
    write(duo, 0.45, 0.39)           # above at medium40, below at paper
    out = an.analyse_extra()
    assert [r["name"] for r in out["runs"]] == [e.name for e in extra]
    rows = {r["label"]: r for r in out["runs"]}
    assert rows["duo"]["above_hand_made_at_paper"] is False and not rows["cma"]["in"]
    write(duo, 0.43, 0.405)          # above the paper reference, below medium40's
    write(cma, 0.50, None)           # FAILED at paper
    out = an.analyse_extra()
    rows = {r["label"]: r for r in out["runs"]}
    assert rows["duo"]["above_hand_made_at_paper"] is True
    assert rows["cma"]["above_hand_made_at_paper"] is False
    text = an.table_extra(out)
    assert f"| `{duo.name}` | 8,000 | 0.4300 | 0.4050 | yes |" in text
    assert f"| `{cma.name}` | 8,000 | 0.5000 | FAILED | no |" in text
    write(cma, 0.50, float("nan"))
    assert {r["label"]: r for r in an.analyse_extra()["runs"]}["cma"]["best_f_paper"] is None
    cma.result.unlink()
    write(duo, 0.43, 0.42, digest="other")   # the one extra run, off the main part's digest
    rows = {r["label"]: r for r in an.analyse_extra()["runs"]}
    assert rows["duo"]["void"] and rows["duo"]["above_hand_made_at_paper"] is False
    write(duo, 0.43, 0.42, commit="fff0000")
    out = an.analyse_extra()
    assert {r["label"]: r for r in out["runs"]}["duo"]["void"]
    row = json.loads(duo.result.read_text())
    duo.result.write_text(json.dumps({**row, "label": "cma"}))
    with pytest.raises(ValueError, match="not a planned run"):
        an.analyse_extra()
    duo.result.write_text(json.dumps(row))
    out = an.analyse_extra()
    rows = {r["label"]: r for r in out["runs"]}
    assert rows["duo"]["void"] and rows["duo"]["above_hand_made_at_paper"] is False
    assert "| void: " in an.table_extra(out)
