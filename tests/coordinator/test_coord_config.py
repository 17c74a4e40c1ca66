"""Run configuration: presets, files, overrides, validation messages."""

from __future__ import annotations

from pathlib import Path

import pytest

from coordinator.config import PRESETS, ConfigError, RunConfig, load_config, parse_override
from coordinator.optimizers import build_optimizer

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_paper_preset_has_the_papers_scale():
    cfg = load_config(preset_name="paper")
    assert cfg.objective.kind == "octopus" and cfg.objective.preset == "paper"
    assert (cfg.budget.iterations, cfg.budget.evals_per_iteration) == (100, 1800)
    assert cfg.budget.total_evals == 1800 + 100 * 1800
    from duo import DUOConfig

    duo = build_optimizer(cfg, 216).config
    assert (duo.n_denoisers, duo.n_surrogates, duo.denoiser_steps, duo.surrogate_steps) == (
        8,
        8,
        10_000,
        10_000,
    )
    assert duo == DUOConfig.preset("paper", dim=216, device="auto")


def test_local_preset_is_the_two_core_octopus_demo():
    cfg = load_config(preset_name="local")
    assert cfg.objective.kind == "octopus" and cfg.objective.preset == "medium40"
    assert cfg.dispatch.backend == "ray" and cfg.dispatch.num_workers == 2
    assert cfg.optimizer.preset == "local"


def test_workstation_preset_is_the_reference_run_sized_to_an_hour():
    cfg = load_config(preset_name="workstation")
    assert cfg.objective.kind == "octopus" and cfg.objective.preset == "medium40"
    assert cfg.optimizer.method == "duo" and cfg.optimizer.preset == "local"
    assert cfg.budget.total_evals == 5_800
    assert cfg.dispatch.num_workers == 2 and cfg.torch_threads == 1
    # the committed reference run is this preset carried on to 8,000
    # evaluations, at the fidelity preset of its time (medium)
    ref = load_config(CONFIGS / "reference.toml")
    longer = load_config(None, "workstation", ["budget.iterations=78", "name=reference",
                                               "objective.preset=medium"])
    assert ref.model_dump(exclude={"run_dir"}) == longer.model_dump(exclude={"run_dir"})


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("reference_w4", {"guidance_scale": 4.0}),
        ("reference_w4_eff", {"guidance_scale": 4.0, "noise_target": "effective"}),
        ("reference_w4_top500",
         {"guidance_scale": 4.0, "fit_window": 500, "fit_window_rule": "top"}),
        ("reference_w4_top500_eff",
         {"guidance_scale": 4.0, "fit_window": 500, "fit_window_rule": "top",
          "noise_target": "effective"}),
    ],
)
def test_reference_variants_are_the_reference_run_with_their_one_change(name, options):
    # the committed comparisons pair these runs with reference.toml's seed and D_0:
    # they must differ from it only in their name and the optimiser options they name
    ref = load_config(CONFIGS / "reference.toml").model_dump(exclude={"run_dir", "name"})
    cfg = load_config(CONFIGS / f"{name}.toml")
    assert cfg.name == name.replace("_", "-")
    dumped = cfg.model_dump(exclude={"run_dir", "name"})
    assert dumped["optimizer"]["options"] == options
    dumped["optimizer"]["options"] = ref["optimizer"]["options"]
    assert dumped == ref
    duo = build_optimizer(cfg, 216).config
    for key, value in options.items():
        assert getattr(duo, key) == value


def test_example_files_validate_and_match_presets():
    assert load_config(CONFIGS / "local.toml") == load_config(preset_name="local")
    paper = load_config(CONFIGS / "paper_cluster.yaml", preset_name="paper")
    assert paper.dispatch.address == "auto" and paper.budget.evals_per_iteration == 1800
    bench = load_config(CONFIGS / "benchmark_ackley.toml")
    assert bench.objective.kind == "benchmark" and bench.objective.dim == 16


def test_precedence_preset_then_file_then_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("seed = 5\n[budget]\niterations = 9\n")
    cfg = load_config(f, "local", ["budget.iterations=2", "objective.preset=paper", "name=none"])
    assert cfg.seed == 5 and cfg.budget.iterations == 2
    assert cfg.budget.evals_per_iteration == PRESETS["local"]["budget"]["evals_per_iteration"]
    assert cfg.objective.preset == "paper" and cfg.name is None
    # switching the objective kind replaces the whole table
    bench = load_config(None, "local", ["objective.kind=benchmark"])
    assert bench.objective.kind == "benchmark" and bench.objective.dim == 8


def test_yaml_and_toml_agree(tmp_path):
    (tmp_path / "a.toml").write_text('[objective]\nkind = "benchmark"\nname = "levy"\ndim = 3\n')
    (tmp_path / "a.yaml").write_text("objective:\n  kind: benchmark\n  name: levy\n  dim: 3\n")
    assert load_config(tmp_path / "a.toml") == load_config(tmp_path / "a.yaml")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["budget.iteratons=3"], r"budget\.iteratons: Extra inputs are not permitted"),
        (
            ["budget.iterations=0"],
            r"budget\.iterations: Input should be greater than or equal to 1",
        ),
        (
            ["optimizer.preset=huge"],
            r"optimizer\.preset: Input should be 'test', 'local' or 'paper'",
        ),
        (
            ["objective.kind=robot"],
            r"objective: Input tag 'robot' found using 'kind' does not match",
        ),
        (["dispatch.address=nowhere"], r'address must be "auto", "HOST:PORT"'),
        (["optimizer.device=tpu"], r'device must be "cpu", "auto" or "cuda'),
        (["dispatch.backend=inprocess", "dispatch.address=auto"], r"dispatch\.address is set but"),
        (
            ["objective.kind=octopus", "objective.modifiers.disabled_arms=[0, 9]"],
            r"arms are numbered 1\.\.8",
        ),
    ],
)
def test_bad_settings_name_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=overrides)


def test_bad_files_are_clear(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    (tmp_path / "c.json").write_text("{}")
    with pytest.raises(ConfigError, match="use .toml, .yaml or .yml"):
        load_config(tmp_path / "c.json")
    (tmp_path / "bad.toml").write_text("[budget\niterations = ")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(tmp_path / "bad.toml")
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("novalue")
    with pytest.raises(ConfigError, match="unknown preset 'big'"):
        load_config(preset_name="big")


def test_bad_duo_options_fail_before_anything_is_built():
    cfg = load_config(overrides=["optimizer.options={denoiser_steps = -1}"])
    with pytest.raises(ConfigError, match="denoiser_steps must be an integer >= 0"):
        build_optimizer(cfg, 4)
    with pytest.raises(ConfigError, match="unknown DUOConfig fields"):
        build_optimizer(load_config(overrides=["optimizer.options={widht = 3}"]), 4)
    with pytest.raises(ConfigError, match="with their own fields"):
        build_optimizer(load_config(overrides=["optimizer.options={seed = 3}"]), 4)


def test_json_round_trip_is_exact():
    cfg = load_config(preset_name="paper", overrides=["objective.modifiers.disabled_arms=[3, 1]"])
    again = RunConfig.from_json(cfg.to_json())
    assert again == cfg and again.objective.modifiers.disabled_arms == (1, 3)


def test_autoqd_gets_an_embedding_on_the_octopus_only():
    cfg = load_config(overrides=["objective.kind=octopus", "optimizer.method=autoqd"])
    assert cfg.objective.embedding == 64
    kept = load_config(overrides=["objective.kind=octopus", "objective.embedding=16",
                                  "optimizer.method=autoqd"])
    assert kept.objective.embedding == 16
    assert load_config(overrides=["objective.kind=octopus"]).objective.embedding == 0
    bench = load_config(overrides=["optimizer.method=autoqd"])
    assert type(build_optimizer(bench, 8)).__name__ == "AutoQD"
    with pytest.raises(ConfigError, match="learning_rate"):
        build_optimizer(load_config(overrides=["optimizer.method=autoqd",
                                               "optimizer.options={learning_rate = 5}"]), 8)
