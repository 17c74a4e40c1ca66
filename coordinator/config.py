"""The run configuration: one typed, validated object per run.

A run is fully described by a :class:`RunConfig` (CleanRL's habit): what to
optimise (:class:`OctopusObjective`, :class:`BenchmarkObjective` or a
:class:`PythonObjective` factory), with which method (:class:`OptimizerSpec`),
for how long (:class:`BudgetSpec`), where the simulations run
(:class:`DispatchSpec`) and where results go (``run_dir``). It is built from
a named preset, a TOML or YAML file and ``key=value`` overrides, in that order
of precedence (later wins), validated once, printed at the start of the run and
stored with it (``runs.config_json`` and ``<run>/config.json``).
"""

from __future__ import annotations

import copy
import json
import os
import tomllib
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from coordinator.errors import ConfigError
from coordinator.optimizers import METHODS
from workers.specs import (  # the specs below the coordinator, re-exported
    BenchmarkObjective,
    DispatchSpec,
    ObjectiveSpec,
    OctopusObjective,
    PlantModifiersSpec,
    PythonObjective,
)
from workers.specs import Spec as _Spec

__all__ = [
    "BenchmarkObjective",
    "ConfigError",
    "DispatchSpec",
    "ObjectiveSpec",
    "OctopusObjective",
    "PlantModifiersSpec",
    "PythonObjective",
    "RunConfig",
]


class OptimizerSpec(_Spec):
    """The method and its options."""

    method: Literal[tuple(METHODS)] = Field(  # type: ignore[valid-type] - the registry's names
        "duo",
        description="the method, one of coordinator.optimizers.METHODS: "
        + "; ".join(f"{name}: {spec.summary}" for name, spec in METHODS.items()),
    )
    preset: Literal["test", "local", "paper"] = Field(
        "local", description="DUOConfig preset (network size, ensemble sizes, training steps)"
    )
    ablation: Literal["target_ymax", "no_control_score", "no_target_score"] | None = Field(
        None, description="DUO ablation of the paper's Table 'DUO ablation'; None = full DUO"
    )
    device: str = Field(
        "cpu", description='torch device for training and sampling: "cpu", "cuda", "auto"'
    )
    options: dict[str, Any] = Field(
        default_factory=dict,
        description="DUOConfig fields overriding the preset (e.g. train_steps)",
    )

    @field_validator("device")
    @classmethod
    def _known_device(cls, value: str) -> str:
        if value not in ("cpu", "auto") and not value.startswith("cuda"):
            raise ValueError(f'device must be "cpu", "auto" or "cuda[:N]", got {value!r}')
        return value


class BudgetSpec(_Spec):
    """How many simulator evaluations, in which rhythm."""

    iterations: int = Field(
        3, ge=1, description="L: optimisation iterations after the initial dataset"
    )
    evals_per_iteration: int = Field(16, ge=1, description="I: candidates evaluated per iteration")
    initial_evals: int | None = Field(
        None, ge=1, description="size of the initial dataset D_0 (uniform random; DUO's "
        "initial_sigma option centres it); None = I"
    )

    @property
    def n_initial(self) -> int:
        return self.initial_evals if self.initial_evals is not None else self.evals_per_iteration

    @property
    def total_evals(self) -> int:
        return self.n_initial + self.iterations * self.evals_per_iteration


class CheckpointSpec(_Spec):
    """Which checkpoint files stay on disk."""

    keep_last: int = Field(
        4, ge=0, description="checkpoint files kept per run (older ones are deleted); 0 = keep all"
    )


def default_run_dir() -> Path:
    """The root folder when none is given: ``$DUO_RUN_DIR`` or ``./runs``."""
    return Path(os.environ.get("DUO_RUN_DIR", "runs"))


class RunConfig(_Spec):
    """Everything that defines a run; stored with it."""

    name: str | None = Field(None, description="human label; the run id is generated")
    run_dir: Path = Field(
        default_factory=lambda: default_run_dir(),
        description="root folder: the SQLite store duo.sqlite and one folder per run "
        "(default $DUO_RUN_DIR or ./runs)",
    )
    seed: int = Field(
        0, ge=0, description="seed of the optimizer (its RNG streams and network inits)"
    )
    torch_threads: int | None = Field(
        None, ge=1, description="torch intra-op threads of the coordinator; None = torch's default"
    )
    objective: ObjectiveSpec = Field(default_factory=BenchmarkObjective)
    optimizer: OptimizerSpec = Field(default_factory=OptimizerSpec)
    budget: BudgetSpec = Field(default_factory=BudgetSpec)
    dispatch: DispatchSpec = Field(default_factory=DispatchSpec)
    checkpoint: CheckpointSpec = Field(default_factory=CheckpointSpec)

    @model_validator(mode="before")
    @classmethod
    def _objective_kind_default(cls, data: Any) -> Any:
        # The default objective is a benchmark; a table without ``kind`` refines it.
        if (
            isinstance(data, dict)
            and isinstance(data.get("objective"), dict)
            and "kind" not in data["objective"]
        ):
            data = {**data, "objective": {"kind": "benchmark", **data["objective"]}}
        return data

    @model_validator(mode="before")
    @classmethod
    def _autoqd_embeds(cls, data: Any) -> Any:
        # AutoQD describes each evaluation by its trajectory's embedding: an
        # octopus objective of an autoqd run returns one (64 features) unless set.
        if not isinstance(data, dict):
            return data
        opt, obj = data.get("optimizer"), data.get("objective")
        method = opt.get("method") if isinstance(opt, dict) else getattr(opt, "method", None)
        if method == "autoqd" and isinstance(obj, dict) and obj.get("kind") == "octopus" \
                and not obj.get("embedding"):
            data = {**data, "objective": {**obj, "embedding": 64}}
        return data

    @model_validator(mode="after")
    def _address_needs_ray(self) -> RunConfig:
        if self.dispatch.address is not None and self.dispatch.backend != "ray":
            raise ValueError("dispatch.address is set but dispatch.backend is not 'ray'")
        return self

    def to_json(self) -> str:
        return self.model_dump_json(indent=2)

    @classmethod
    def from_json(cls, text: str) -> RunConfig:
        return validate(json.loads(text))


# --------------------------------------------------------------------------- presets

PRESETS: dict[str, dict[str, Any]] = {
    # The two-core demo: the CyberOctopus at the optimisation fidelity preset
    # (medium40), DUO's small "local" networks, sized to finish in under 10
    # minutes here.
    "local": {
        "name": "local-demo",
        "objective": {"kind": "octopus", "preset": "medium40"},
        "optimizer": {"method": "duo", "preset": "local"},
        "budget": {"iterations": 6, "evals_per_iteration": 32, "initial_evals": 64},
        "dispatch": {"backend": "ray", "num_workers": 2, "batch_size": 4},
        # One torch thread: training alternates with simulation, and on a busy
        # 2-core machine two OpenMP threads spin against each other (measured
        # 6x slower than one thread under load).
        "torch_threads": 1,
    },
    # The largest DUO run that fits about an hour on 2 cores: the
    # CyberOctopus at medium40, DUO's "local" networks (fit + propose ~15 s of
    # an iteration's ~60 s; wider nets cost iterations, experiments/workstation_preset),
    # a D_0 of 200, then 56 iterations of 100 (5,800 evaluations). Measured
    # on the project's 2-core VM: about 1 min per iteration. configs/reference.toml
    # is the same run carried on to 78 iterations (8,000 evaluations).
    "workstation": {
        "name": "workstation",
        "objective": {"kind": "octopus", "preset": "medium40", "lam": 0.5,
                      "units": "arm_length"},
        "optimizer": {"method": "duo", "preset": "local"},
        "budget": {"iterations": 56, "evals_per_iteration": 100, "initial_evals": 200},
        "dispatch": {"backend": "ray", "num_workers": 2, "batch_size": 5},
        "torch_threads": 1,
    },
    # The paper's scale: L = 100 iterations of I = 1,800 evaluations, DUO's
    # paper preset (E = J = 8 models, 10,000 training steps per iteration).
    "paper": {
        "name": "paper",
        "objective": {"kind": "octopus", "preset": "paper"},
        "optimizer": {"method": "duo", "preset": "paper", "device": "auto"},
        "budget": {"iterations": 100, "evals_per_iteration": 1800, "initial_evals": 1800},
        "dispatch": {"backend": "ray", "batch_size": 8, "max_in_flight": 2},
        "checkpoint": {"keep_last": 3},
    },
}


def preset(name: str) -> dict[str, Any]:
    """The raw settings of a named preset (a fresh copy)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known presets: {', '.join(sorted(PRESETS))}")
    return copy.deepcopy(PRESETS[name])


# --------------------------------------------------------------------------- loading


def read_file(path: Path) -> dict[str, Any]:
    """Parse a TOML (.toml) or YAML (.yaml/.yml) config file into a dict."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    suffix = path.suffix.lower()
    try:
        if suffix == ".toml":
            data = tomllib.loads(path.read_text())
        elif suffix in (".yaml", ".yml"):
            data = yaml.safe_load(path.read_text()) or {}
        else:
            raise ConfigError(f"config file {path}: use .toml, .yaml or .yml, not {suffix!r}")
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"config file {path} is not valid {suffix[1:].upper()}: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: the top level must be a table/mapping")
    return data


def parse_override(item: str) -> tuple[list[str], Any]:
    """``"budget.iterations=3"`` -> (["budget", "iterations"], 3); values are TOML literals.

    A value that is not a TOML literal is taken as a string, so
    ``objective.preset=fast`` works without quotes.
    """
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override {item!r} must look like section.key=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    if raw.lower() in ("none", "null"):
        value = None
    return key.split("."), value


def apply_override(data: dict[str, Any], item: str) -> dict[str, Any]:
    """``data`` with one ``section.key=value`` override merged in (see :func:`parse_override`)."""
    keys, value = parse_override(item)
    update: dict[str, Any] = {keys[-1]: value}
    for k in reversed(keys[:-1]):
        update = {k: update}
    return merge(data, update)


def merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge; tables merge, everything else is replaced."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "kwargs":
            # An objective of another kind replaces the whole table: the
            # fields of one kind are meaningless for another.
            if key == "objective" and value.get("kind", out[key].get("kind")) != out[key].get(
                "kind"
            ):
                out[key] = copy.deepcopy(value)
            else:
                out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def validate(data: dict[str, Any]) -> RunConfig:
    """Validate raw settings; errors name each offending field."""
    try:
        return RunConfig.model_validate(data)
    except ValidationError as err:
        lines = []
        for e in err.errors():
            where = ".".join(str(p) for p in e["loc"]) or "(top level)"
            got = (
                f" (got {e['input']!r})"
                if "input" in e and not isinstance(e["input"], dict)
                else ""
            )
            lines.append(f"  {where}: {e['msg']}{got}")
        raise ConfigError("invalid run configuration:\n" + "\n".join(lines)) from None


def load_config(
    path: Path | None = None,
    preset_name: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
) -> RunConfig:
    """Build a run configuration: preset, then file, then ``key=value`` overrides."""
    data: dict[str, Any] = preset(preset_name) if preset_name else {}
    if path is not None:
        data = merge(data, read_file(path))
    for item in overrides:
        data = apply_override(data, item)
    return validate(data)
