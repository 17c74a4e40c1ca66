"""The specs of what the workers evaluate and how: objectives (with their
plant modifiers) and dispatch settings, typed and validated (pydantic).

They live below the coordinator so that the workers, which build
objectives from them, do not import the coordinator; ``coordinator.config``
re-exports them inside the run configuration. Unknown keys are errors.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator


class Spec(BaseModel):
    # Unknown keys are errors: a typo such as ``iteratons`` must not be ignored.
    model_config = ConfigDict(extra="forbid", frozen=True)


class PlantModifiersSpec(Spec):
    """Changes to the simulated octopus (``sim.octopus.PlantModifiers``)."""

    muscle_scale: float = Field(
        1.0, ge=0.0, le=10.0, description="factor on every muscle's maximum stress"
    )
    suction_scale: float = Field(
        1.0, ge=0.0, le=10.0, description="factor on sucker adhesion and damping"
    )
    disabled_arms: tuple[int, ...] = Field(
        (), description="arms (1..8) whose nine elements produce nothing"
    )
    friction: tuple[float, float, float] | None = Field(
        None,
        description="kinetic floor coefficients (forward, backward, sideways); None = preset's",
    )

    @field_validator("friction")
    @classmethod
    def _friction_range(
        cls, value: tuple[float, float, float] | None
    ) -> tuple[float, float, float] | None:
        if value is not None and any(not 0.0 <= c <= 5.0 for c in value):
            raise ValueError(f"friction coefficients must lie in [0, 5], got {value}")
        return value

    @field_validator("disabled_arms")
    @classmethod
    def _arms_in_range(cls, arms: tuple[int, ...]) -> tuple[int, ...]:
        bad = [a for a in arms if not 1 <= a <= 8]
        if bad:
            raise ValueError(f"arms are numbered 1..8, got {bad}")
        return tuple(sorted(set(arms)))

    def to_plant(self):
        """The :class:`sim.octopus.PlantModifiers` these settings describe (the
        one conversion from the spec to the simulator's type)."""
        from sim.octopus import PlantModifiers

        return PlantModifiers(
            muscle_scale=self.muscle_scale,
            suction_scale=self.suction_scale,
            disabled_arms=tuple(self.disabled_arms),
            friction=self.friction,
        )


class OctopusObjective(Spec):
    """The CyberOctopus crawling objective ``sim.objective.CrawlObjective`` (d = 216)."""

    kind: Literal["octopus"] = "octopus"
    preset: str = Field(
        "medium40",
        description="simulator fidelity preset (sim.octopus presets); medium40 is the cheapest "
        "that scores and ranks near-optimal controls like paper (docs/simulator.md)",
    )
    lam: float = Field(
        0.5, ge=0.0, description="penalty weight λ on angular deviation and rotation"
    )
    units: Literal["arm_length", "m"] = Field(
        "arm_length", description="displacement unit of J_rad: arm lengths L0 or metres"
    )
    modifiers: PlantModifiersSpec = Field(default_factory=PlantModifiersSpec)
    embedding: int = Field(
        0, ge=0, le=1024,
        description="D > 0 also returns each evaluation's behaviour embedding (D random "
        "Fourier features of its trajectory, sim.octopus.behaviour) as info emb_00..; AutoQD "
        "needs it (0 = none; an autoqd run sets 64 when left at 0)",
    )


class BenchmarkObjective(Spec):
    """A negated test function on [-1, 1]^d from ``duo.bbo_functions.make_benchmark``."""

    kind: Literal["benchmark"] = "benchmark"
    name: Literal[
        "ackley", "rastrigin", "rosenbrock", "levy", "ackley_sr", "rastrigin_sr", "ackley_dibo",
        "rastrigin_dibo",
    ] = Field(
        "ackley",
        description="test function; ackley_sr / rastrigin_sr are shifted and rotated (optimum "
        "off-centre, seeded by instance), ackley_dibo / rastrigin_dibo are Ackley / Rastrigin on "
        "DiBO's domains [-5, 10]^d / [-5, 5]^d",
    )
    dim: int = Field(8, ge=1, le=10_000, description="dimension d")
    instance: int = Field(
        0, ge=0, description="seed of the shift and rotation of the _sr functions (the same "
        "objective for every optimizer seed)",
    )
    delay_s: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description="artificial latency per control [s], to emulate an expensive simulator "
        "in dispatch benchmarks and crash tests; 0 in real use",
    )


class PythonObjective(Spec):
    """Any ``BatchObjective`` built by ``factory(**kwargs)``, given as ``"module:callable"``.

    The module must be importable wherever the objective is built (the
    coordinator and every Ray worker).
    """

    kind: Literal["python"] = "python"
    factory: str = Field(..., description='import path "package.module:callable"')
    kwargs: dict[str, Any] = Field(
        default_factory=dict, description="keyword arguments of the factory"
    )

    @field_validator("factory")
    @classmethod
    def _has_colon(cls, value: str) -> str:
        module, sep, attr = value.partition(":")
        if not sep or not module or not attr:
            raise ValueError(f'factory must look like "package.module:callable", got {value!r}')
        return value


ObjectiveSpec = Annotated[
    OctopusObjective | BenchmarkObjective | PythonObjective, Field(discriminator="kind")
]


class DispatchSpec(Spec):
    """Where and how candidate batches are evaluated."""

    backend: Literal["ray", "inprocess"] = Field(
        "ray", description="Ray actors, or the coordinator's own process (debugging)"
    )
    address: str | None = Field(
        None, description='Ray cluster: None = start Ray in-process, "auto" or "HOST:PORT" = join'
    )
    num_workers: int | None = Field(
        None, ge=1, description="simulation actors; None = one per CPU the cluster offers"
    )
    cpus_per_worker: float = Field(1.0, gt=0.0, description="CPUs Ray reserves per actor")
    local_num_cpus: int | None = Field(
        None, ge=1, description="CPUs of an in-process Ray; None = all of this machine"
    )
    batch_size: int = Field(4, ge=1, description="controls per Ray task")
    max_in_flight: int = Field(2, ge=1, description="tasks queued per actor at once (backpressure)")
    max_restarts: int = Field(3, ge=-1, description="Ray restarts of a dead actor (-1 = unlimited)")
    max_task_retries: int = Field(
        3, ge=-1, description="Ray retries of a task whose actor died (-1 = unlimited)"
    )
    resubmits: int = Field(
        2, ge=0, description="coordinator-level resubmissions of a batch after Ray gave up on it"
    )
    infra_rounds: int = Field(
        2,
        ge=0,
        description="dispatch rounds, after the first, for candidates lost to infrastructure "
        "failures (worker/node lost, out of memory, timeout: they stay PENDING, never FAILED); "
        "then the run stops, resumable",
    )
    infra_budget_s: float | None = Field(
        3600.0,
        gt=0.0,
        description="the most wall time [s] one iteration may spend re-dispatching candidates "
        "lost to infrastructure failures, counted from its first loss; past it the run stops "
        "(InfrastructureError, candidates PENDING, resumable) even with rounds left; "
        "None = only infra_rounds bounds it",
    )
    task_timeout_s: float | None = Field(
        1800.0,
        gt=0.0,
        description="a worker busy with one task for longer is taken as hung: killed, replaced "
        "and its batches resubmitted (None = no limit); a `paper`-preset task of 4 controls "
        "takes about a minute on one core",
    )

    @field_validator("address")
    @classmethod
    def _address_form(cls, value: str | None) -> str | None:
        if value is None or value == "auto":
            return value
        if value.startswith("ray://"):
            return value
        host, sep, port = value.rpartition(":")
        if not sep or not host or not port.isdigit():
            raise ValueError(
                f'address must be "auto", "HOST:PORT" or "ray://HOST:PORT", got {value!r}'
            )
        return value
