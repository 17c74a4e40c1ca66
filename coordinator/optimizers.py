"""The optimisation methods a run can name, and building one fresh or from a checkpoint.

:data:`METHODS` is the one list of methods: ``optimizer.method`` of a run
configuration is validated against it (:mod:`coordinator.config`), the CLI's
help and ``duo run --baseline`` read it, and the coordinator builds every
optimizer through it (:func:`build_optimizer`). A new method is one
:class:`MethodSpec` here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from coordinator.errors import ConfigError
from duo.base import Optimizer

if TYPE_CHECKING:
    from coordinator.config import ObjectiveSpec, RunConfig

__all__ = ["METHODS", "MethodSpec", "build_optimizer", "objective_dim", "restore_optimizer"]


@dataclass(frozen=True)
class MethodSpec:
    """One method: its ``name`` (the ``optimizer.method`` value), a ``summary``
    for the configuration's and the CLI's help, and ``build(config, dim)``,
    which returns a fresh optimizer (bad options raise :class:`ConfigError`).

    ``preset_options``: the method's options are fields of a preset-based
    config (``optimizer.preset`` applies), so a comparison merges the base
    run's options into its own. ``baseline``: ``duo run --baseline NAME`` may
    run it beside a run (a method without networks to train)."""

    name: str
    summary: str
    build: Callable[[RunConfig, int], Optimizer]
    preset_options: bool = False
    baseline: bool = False


def _build_random(config: RunConfig, dim: int) -> Optimizer:
    from duo.random_search import RandomSearch

    opt = config.optimizer
    unknown = set(opt.options) - {"sigma"}
    if unknown:
        raise ConfigError(
            f"optimizer.options: random search takes only sigma, got {sorted(unknown)}"
        )
    try:
        return RandomSearch(dim, seed=config.seed, **opt.options)
    except ValueError as err:
        raise ConfigError(f"optimizer.options: {err}") from err


def _build_cma(config: RunConfig, dim: int) -> Optimizer:
    from duo.cma_es import CMAES, MultiCMAES

    opt = config.optimizer
    allowed = {"popsize", "sigma0"} | ({"n_instances"} if opt.method == "multi_cma" else set())
    unknown = set(opt.options) - allowed
    if unknown:
        raise ConfigError(
            f"optimizer.options: {opt.method} takes {sorted(allowed)}, got {sorted(unknown)}"
        )
    try:
        if opt.method == "cma":
            return CMAES(dim, seed=config.seed, **opt.options)
        return MultiCMAES(dim, seed=config.seed, **opt.options)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"optimizer: {err}") from err


def _build_autoqd(config: RunConfig, dim: int) -> Optimizer:
    from duo.autoqd import AutoQD, AutoQDConfig

    opt = config.optimizer
    if opt.ablation is not None or opt.device != "cpu":
        raise ConfigError("optimizer: autoqd takes no ablation and runs on cpu")
    reserved = {"dim", "seed"} & set(opt.options)
    if reserved:
        raise ConfigError(f"optimizer.options: autoqd sets {sorted(reserved)} itself")
    try:
        return AutoQD(AutoQDConfig(dim=dim, seed=config.seed, **opt.options))
    except (ValueError, TypeError) as err:
        raise ConfigError(f"optimizer: {err}") from err


def _build_dibo(config: RunConfig, dim: int) -> Optimizer:
    from duo.dibo import DiBO, DiBOConfig

    opt = config.optimizer
    options = dict(opt.options)
    if config.torch_threads is not None:
        options.setdefault("threads", config.torch_threads)
    if opt.ablation is not None or opt.device != "cpu":
        raise ConfigError("optimizer: dibo takes no ablation and runs on cpu")
    try:
        if opt.method == "dibo_faithful":  # the authors' round at the size of optimizer.preset
            return DiBO(DiBOConfig.faithful(opt.preset, dim=dim, seed=config.seed, **options))
        return DiBO(DiBOConfig.preset(opt.preset, dim=dim, seed=config.seed, **options))
    except (ValueError, TypeError) as err:
        raise ConfigError(f"optimizer: {err}") from err


def _build_duo(config: RunConfig, dim: int) -> Optimizer:
    """DUO, or Diff-BBO (same networks and preset) for ``method = "diffbbo"``."""
    from duo import DUO, DUOConfig
    from duo.diffbbo import DiffBBO

    opt = config.optimizer
    reserved = {"dim", "seed", "ablation", "device"} & set(opt.options)
    if reserved:
        raise ConfigError(
            f"optimizer.options: set {sorted(reserved)} with their own fields "
            "(seed, optimizer.ablation, optimizer.device), not in options"
        )
    options = dict(opt.options)
    if config.torch_threads is not None:
        # DUO re-applies its thread count around every fit/propose: a numba
        # parallel kernel run in the same process (in-process evaluation, the
        # API) resets torch's count through the shared OpenMP runtime.
        options.setdefault("threads", config.torch_threads)
    try:
        make = DUOConfig.paper_duo if opt.method == "duo_paper" else DUOConfig.preset
        duo_config = make(
            opt.preset,
            dim=dim,
            seed=config.seed,
            ablation=opt.ablation,
            device=opt.device,
            **options,
        )
        return DiffBBO(duo_config) if opt.method == "diffbbo" else DUO(duo_config)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"optimizer: {err}") from err


#: every method, by ``optimizer.method`` name (this order is the order the
#: configuration's error messages list them in)
METHODS: dict[str, MethodSpec] = {
    spec.name: spec
    for spec in (
        MethodSpec("duo", "the project's DUO (duo.optimizer: the paper's with the deviations of "
                   "docs/optimizer.md; preset and options are DUOConfig's)", _build_duo,
                   preset_options=True),
        MethodSpec("duo_paper", "the paper's DUO as written (DUOConfig.paper_duo at the network "
                   "size of optimizer.preset; options may not change the paper's algorithm "
                   "fields)", _build_duo, preset_options=True),
        MethodSpec("diffbbo", "Diff-BBO (duo.diffbbo: DUO's networks and preset, one "
                   "UaE-chosen target per batch, no surrogate)", _build_duo, preset_options=True),
        MethodSpec("dibo", "DiBO (duo.dibo: diffusion prior x proxy posterior, UCB filtering "
                   "and local search; preset and options are DiBOConfig's)", _build_dibo,
                   preset_options=True),
        MethodSpec("dibo_faithful", "DiBO as its authors run it (duo.dibo, DiBOConfig.faithful: "
                   "a 10,000-candidate pool, local search on every one, the top 1 % kept, "
                   "log r + alpha log p_prior; network size from optimizer.preset)",
                   _build_dibo, preset_options=True),
        MethodSpec("random", "random search (duo.random_search: uniform; option sigma: "
                   "N(0, sigma^2) clipped to the box)",
                   _build_random, baseline=True),
        MethodSpec("cma", "CMA-ES (duo.cma_es; options: popsize, sigma0)", _build_cma,
                   baseline=True),
        MethodSpec("multi_cma", "Multi-CMA-ES (duo.cma_es; options: popsize, sigma0, n_instances)",
                   _build_cma, baseline=True),
        MethodSpec("autoqd", "AutoQD (duo.autoqd: CMA-MAE over learned behaviour descriptors; "
                   "options are AutoQDConfig's; on the octopus it needs objective.embedding, "
                   "set to 64 if 0)", _build_autoqd),
    )
}


def baseline_methods() -> tuple[str, ...]:
    """The methods ``duo run --baseline`` accepts."""
    return tuple(name for name, spec in METHODS.items() if spec.baseline)


def objective_dim(spec: ObjectiveSpec) -> int:
    """d of the objective, without building a simulator when the spec says it."""
    if spec.kind == "benchmark":
        return spec.dim
    if spec.kind == "octopus":
        from sim.control import DIM

        return DIM
    from workers.objectives import build_objective

    return build_objective(spec).dim


def build_optimizer(config: RunConfig, dim: int) -> Optimizer:
    """A fresh optimizer of the method ``config`` names; bad options raise
    :class:`ConfigError` naming the field."""
    method = config.optimizer.method
    if method not in METHODS:  # validated configs cannot get here
        raise ConfigError(f"optimizer.method: unknown method {method!r}; known: {list(METHODS)}")
    return METHODS[method].build(config, dim)


def restore_optimizer(config: RunConfig, dim: int, state: dict[str, Any]) -> Optimizer:
    """The optimizer of ``config`` with ``state`` loaded (exact continuation)."""
    optimizer = build_optimizer(config, dim)
    try:
        optimizer.load_state_dict(state)
    except (ValueError, KeyError) as err:
        raise ConfigError(f"checkpoint state does not fit the run's optimizer: {err}") from err
    return optimizer
