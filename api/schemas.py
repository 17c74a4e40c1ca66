"""Request and response models of the v1 API (pydantic v2).

Families, per resource: ``*Request`` (what a client sends, validated
strictly: extra fields are refused, control vectors have exactly 216 finite
entries in [-1, 1], counts and steps are bounded) and ``*Response`` / plain
records (what the service returns). The hard bounds here are the schema's;
the deployment may lower them further in :class:`api.settings.ApiSettings`.
"""

from __future__ import annotations

from datetime import datetime
from itertools import islice
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from sim.control import CONSTRAINT_PRESETS, DIM, N_ARMS

#: hard schema bounds (settings may only lower them)
MAX_N = 1024
MAX_BATCH = 1024
MAX_RESAMPLE = 100
MAX_JUMP = 1024
#: seeds stay exact as JSON numbers (IEEE doubles hold integers up to 2**53)
MAX_SEED = 2**53
#: longest channel name or pattern (the names have at most 14 characters)
MAX_CHANNEL_TEXT = 64
#: most glob patterns among one constraint's channels (names and indices cost
#: a look-up each; a pattern one vectorised glob step per character)
MAX_PATTERNS = 16
#: most constraints of one edit: at most 64 x 16 patterns of 64 characters
MAX_CONSTRAINTS = 64
#: longest run name or id a request may give (as the /v1/runs/{run} path)
MAX_RUN_TEXT = 200
#: a channel selector with one of these is a pattern (api.controls.GLOB_CHARS)
GLOB_CHARS = "*?["

Unit = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
#: objective values are metres-scale; far larger targets overflow the model's float32
Target = Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
Control = Annotated[
    list[Unit],
    Field(
        min_length=DIM,
        max_length=DIM,
        fail_fast=True,
        description=f"flat control, {DIM} values in [-1, 1], arm-major",
    ),
]
RunRef = Annotated[
    str,
    Field(min_length=1, max_length=MAX_RUN_TEXT,
          description="model to use, by run id or name; default: the first served run"),
]
ChannelText = Annotated[str, Field(min_length=1, max_length=MAX_CHANNEL_TEXT)]


def _few_patterns(selectors: list[int | str]) -> list[int | str]:
    patterns = sum(1 for s in selectors if isinstance(s, str) and any(c in s for c in GLOB_CHARS))
    if patterns > MAX_PATTERNS:
        raise ValueError(f"at most {MAX_PATTERNS} glob patterns per constraint, got {patterns}")
    return selectors


ConstraintPreset = Literal[CONSTRAINT_PRESETS]  # type: ignore[valid-type]
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]


def _given(*names: str) -> dict:
    """JSON Schema: every one of ``names`` is present and not null."""
    return {"required": list(names), "properties": {n: {"not": {"type": "null"}} for n in names}}


#: the cross-field rules of the request models, in their OpenAPI schema (a
#: client generated from the schema could once send requests the validators
#: below refuse). What JSON Schema cannot say, that ``lower`` <= ``upper``, is
#: in the field's description.
NOT_BOTH_TARGETS = {"not": _given("target", "target_fraction")}


class Strict(BaseModel):
    # strict: no coercion (false is not a seed, "3" is not a count)
    model_config = ConfigDict(extra="forbid", strict=True)

    @model_validator(mode="before")
    @classmethod
    def _not_too_many_fields(cls, data: Any) -> Any:
        # one error, not one per unknown field: a body of 200,000 unknown keys
        # cost pydantic 2 s to list them all (on the event loop); the lists
        # stop at their first bad item (``fail_fast``) for the same reason
        if isinstance(data, dict) and len(data) > len(cls.model_fields):
            first = islice(data, len(cls.model_fields) + 3)
            unknown = [repr(str(k)[:32]) for k in first if k not in cls.model_fields][:3]
            raise ValueError(f"{len(data)} fields, at most {len(cls.model_fields)} are "
                             f"known; unknown ones include {', '.join(unknown)}")
        return data


# --- health and models -------------------------------------------------------


class Health(Strict):
    status: Literal["ok"] = "ok"
    version: str


class Check(Strict):
    name: str
    ok: bool
    detail: str


class Readiness(Strict):
    ready: bool
    checks: list[Check]


class ModelInfo(Strict):
    """One model that can serve: the latest DUO checkpoint of a run."""

    run: str
    iteration: int = Field(description="optimizer iteration of the checkpoint")
    objective: str = Field(description="name of the run's objective, e.g. octopus-fast")
    preset: str = Field(description="DUO configuration preset of the run")
    dim: int
    observations: int = Field(description="evaluated controls the model was trained on")
    y_min: float = Field(description="lowest objective value observed by the run")
    y_max: float = Field(description="highest objective value observed by the run")
    diffusion_steps: int = Field(description="K, reverse steps of one sample")


class ModelList(Strict):
    models: list[ModelInfo]


# --- controls as returned ------------------------------------------------------


class Prediction(Strict):
    """The surrogate ensemble's opinion of f(u): mean and spread (std) over members."""

    mean: float
    std: float


Structured = dict[str, dict[str, dict[str, float]]]
"""``{"arm1": {"LM1": {"amp": .., "width": .., "phase": ..}, ...}, ...}``"""


# --- sample -------------------------------------------------------------------


class SampleRequest(Strict):
    """N controls for a commanded direction at a target objective value.

    Give exactly one of ``target`` (absolute objective value) and
    ``target_fraction`` (``y_min + fraction (y_max - y_min)`` of the run's
    observed range). Without either, the target is the observed ``y_max``.
    """

    n: int = Field(8, ge=1, le=MAX_N, description="number of controls")
    direction_deg: Finite = Field(
        0.0, ge=-360.0, le=360.0, description="commanded crawling direction [deg], 0 = canonical"
    )
    target: Target | None = Field(None, description="absolute target objective value y")
    target_fraction: Annotated[float, Field(ge=0.0, le=1.0)] | None = Field(
        None, description="target as a fraction of the run's observed range"
    )
    guidance_scale: Annotated[float, Field(ge=0.0, le=20.0)] | None = Field(
        None, description="classifier-free guidance w; default: the model's"
    )
    seed: Seed | None = Field(None, description="seed of the sampler; same seed, same controls")
    run: RunRef | None = None

    model_config = ConfigDict(json_schema_extra=NOT_BOTH_TARGETS)

    @model_validator(mode="after")
    def _one_target(self) -> SampleRequest:
        if self.target is not None and self.target_fraction is not None:
            raise ValueError("give either target or target_fraction, not both")
        return self


class SampledControl(Strict):
    control: list[float] = Field(description="canonical control u (direction 0), flat")
    control_phi: list[float] = Field(
        description="direction-rotated control u_phi = A_delta P^gamma u, flat"
    )
    structured: Structured = Field(description="u_phi per arm / element / parameter")
    prediction: Prediction = Field(
        description="surrogates' f(u) (direction-independent by symmetry)"
    )
    rank_score: float | None = Field(
        None,
        description="the served ranking's score (higher first; samples are returned best "
        "first): minus the mean distance of u to the 8 nearest of the model's best "
        "evaluated controls (docs/api.md)",
    )


class SampleResponse(Strict):
    run: str
    iteration: int
    direction_deg: float
    gamma: int = Field(description="whole arm steps of the direction")
    delta_deg: float = Field(description="blend offset of the direction [deg]")
    target: float
    guidance_scale: float
    seed: int = Field(description="the seed used (drawn at random when the request gave none)")
    samples: list[SampledControl]


# --- edit ---------------------------------------------------------------------


class ChannelConstraint(Strict):
    """A constraint on some channels.

    ``channels`` selects them by index (0..215), by name (``"arm3.LM1.amp"``)
    or by a shell-style pattern over the names (``"arm3.*.amp"``,
    ``"arm*.S?.amp"``). Then exactly one of: ``value`` (hold every selected
    channel at this control value), ``scale`` (amplitude channels only: scale
    the activation, ``a' = s a``, as the presets do), or bounds
    ``lower``/``upper`` (keep the channel inside; either may be omitted).
    """

    channels: Annotated[
        list[int | ChannelText],
        Field(
            min_length=1,
            max_length=DIM,
            fail_fast=True,
            description=f"channel indices, names or patterns; at most {MAX_PATTERNS} patterns "
            f"(strings with one of {GLOB_CHARS}), each at most {MAX_CHANNEL_TEXT} characters",
            # the pattern count in JSON Schema (2020-12): strings with a glob character
            json_schema_extra={
                "contains": {"type": "string", "pattern": "[*?\\[]"},
                "minContains": 0,
                "maxContains": MAX_PATTERNS,
            },
        ),
        AfterValidator(_few_patterns),
    ]
    value: Unit | None = None
    scale: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    lower: Unit | None = Field(None, description="lower bound; not above upper")
    upper: Unit | None = Field(None, description="upper bound; not below lower")

    model_config = ConfigDict(
        json_schema_extra={
            "oneOf": [_given("value"), _given("scale"),
                      {"anyOf": [_given("lower"), _given("upper")]}]
        }
    )

    @model_validator(mode="after")
    def _one_kind(self) -> ChannelConstraint:
        kinds = [
            self.value is not None,
            self.scale is not None,
            self.lower is not None or self.upper is not None,
        ]
        if sum(kinds) != 1:
            raise ValueError("give exactly one of value, scale, or lower/upper bounds")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise ValueError(f"lower ({self.lower}) is above upper ({self.upper})")
        return self


class EditRequest(Strict):
    """Edit controls so that they satisfy constraints, keeping them good.

    Give ``preset`` (one of the paper's three scenarios), ``constraints``, or
    both (then the constraints are applied after the preset, later ones
    overriding earlier ones on the same channel).
    """

    controls: Annotated[list[Control], Field(min_length=1, max_length=MAX_BATCH, fail_fast=True)]
    preset: ConstraintPreset | None = None
    constraints: Annotated[
        list[ChannelConstraint], Field(max_length=MAX_CONSTRAINTS, fail_fast=True)
    ] | None = None
    target: Target | None = Field(
        None, description="target objective of the edit; default the run's y_max"
    )
    target_fraction: Annotated[float, Field(ge=0.0, le=1.0)] | None = None
    noise_level: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        0.5,
        description="fraction of the K diffusion steps to noise to: k0 = round(fraction K)",
    )
    resample_steps: Annotated[int, Field(ge=1, le=MAX_RESAMPLE)] = Field(
        4, description="RePaint r: traversals of each segment (1 = no resampling)"
    )
    jump: Annotated[int, Field(ge=1, le=MAX_JUMP)] = Field(
        4, description="RePaint jump length j [steps]"
    )
    guidance_scale: Annotated[float, Field(ge=0.0, le=20.0)] | None = None
    seed: Seed | None = None
    run: RunRef | None = None

    model_config = ConfigDict(
        json_schema_extra={
            "allOf": [
                NOT_BOTH_TARGETS,
                {"anyOf": [_given("preset"),
                           {"required": ["constraints"],
                            "properties": {"constraints": {"type": "array", "minItems": 1}}}]},
            ]
        }
    )

    @model_validator(mode="after")
    def _something_to_do(self) -> EditRequest:
        if self.preset is None and not self.constraints:
            raise ValueError("give a preset or at least one constraint")
        if self.target is not None and self.target_fraction is not None:
            raise ValueError("give either target or target_fraction, not both")
        return self


class EditedControl(Strict):
    original: list[float]
    constrained: list[float] = Field(
        description="original with the constraint imposed naively (channels replaced / clipped)"
    )
    edited: list[float] = Field(description="DUO's edit; satisfies the constraint exactly")
    structured: Structured = Field(description="the edited control per arm / element / parameter")
    prediction_original: Prediction
    prediction_constrained: Prediction
    prediction_edited: Prediction
    max_violation: float = Field(description="largest constraint violation of the edited control")


class EditResponse(Strict):
    run: str
    iteration: int
    constrained_channels: list[str] = Field(description="names of the channels under a constraint")
    target: float
    seed: int
    controls: list[EditedControl]


# --- evaluate -----------------------------------------------------------------


class Modifiers(Strict):
    """Changes to the simulated plant (the robot and its floor)."""

    muscle_scale: Annotated[float, Field(ge=0.0, le=2.0)] = 1.0
    suction_scale: Annotated[float, Field(ge=0.0, le=2.0)] = 1.0
    disabled_arms: Annotated[
        list[Annotated[int, Field(ge=1, le=N_ARMS)]], Field(max_length=N_ARMS, fail_fast=True)
    ] = []
    friction: Annotated[float, Field(gt=0.0, le=10.0)] | None = Field(
        None, description="scale of the floor's friction coefficients; default nominal"
    )


class EvaluateRequest(Strict):
    controls: Annotated[list[Control], Field(min_length=1, max_length=MAX_BATCH, fail_fast=True)]
    modifiers: Modifiers | None = None
    sim_preset: Literal["fast", "medium", "medium40", "paper"] | None = Field(
        None, description="simulator fidelity; default: the served run's, else fast"
    )
    run: Annotated[str, Field(min_length=1, max_length=MAX_RUN_TEXT)] | None = Field(
        None, description="run whose simulator preset is the default"
    )
    wait_s: Annotated[float, Field(ge=0.0, le=600.0)] = Field(
        0.0, description="wait up to this long for the result before answering 202"
    )


class EvaluationResult(Strict):
    index: int
    status: Literal["ok", "failed"]
    value: float | None = Field(description="f(u); null when the simulation failed")
    reason: str
    info: dict[str, float | None]


class Job(Strict):
    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled"]
    created_at: float = Field(description="UNIX time [s]")
    started_at: float | None
    finished_at: float | None
    n_controls: int
    sim_preset: str
    modifiers: Modifiers
    error: str | None = None
    results: list[EvaluationResult] | None = None


# --- runs ---------------------------------------------------------------------


class RunSummary(Strict):
    """A run as the coordinator's store records it."""

    run: str = Field(description="run id")
    name: str | None
    status: str = Field(
        description="RUNNING, COMPLETE or FAILED; STALE: RUNNING but its coordinator's "
        "heartbeat stopped (it died; resume takes it over)"
    )
    objective: str
    method: str
    dim: int
    iterations_done: int = Field(
        description="optimisation iterations completed (the initial design is iteration 0)"
    )
    iterations_planned: int
    current_iteration: int | None = Field(
        description="the latest iteration (0: the initial design)"
    )
    current_phase: str | None = Field(description="its phase: TRAINING, DISPATCHING or COMPLETE")
    evaluations_done: int = Field(description="evaluations finished (complete or failed)")
    evaluations_planned: int
    failed: int
    pending: int
    best: float | None = Field(description="best objective value so far")
    created_at: datetime
    updated_at: datetime
    error: str | None


class RunList(Strict):
    runs: list[RunSummary]


class IterationVersions(Strict):
    """The code an iteration was made with (``coordinator.versions``)."""

    package_version: str | None = Field(description="the duo-cyberoctopus package version")
    sim_digest: str | None = Field(description="SHA-256 of the simulator's sources (sim/)")
    git_describe: str | None = Field(
        description="`git describe --dirty` of the checkout; null unless the key is one of "
        "the server's admin keys (DUO_API_ADMIN_KEYS)")
    deps_digest: str | None = Field(
        description="digest of the installed dependencies' versions; null unless the key "
        "is one of the server's admin keys")


class IterationStats(Strict):
    """One iteration: timings [s] and statistics of the successful evaluations' y."""

    iteration: int
    phase: str
    n_candidates: int
    n_ok: int | None
    n_failed: int | None
    y_min: float | None
    y_max: float | None
    y_mean: float | None
    best_so_far: float | None
    train_s: float | None
    propose_s: float | None
    simulate_s: float | None
    persist_s: float | None
    checkpoint_s: float | None
    started_at: datetime
    finished_at: datetime | None
    versions: IterationVersions | None = Field(
        None, description="the code versions it was made with; null for iterations stored "
        "before the store recorded them"
    )


class RunDetail(Strict):
    summary: RunSummary
    iterations: list[IterationStats]


class Problem(BaseModel):
    """RFC 9457 problem details, the body of every error."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    instance: str
    errors: list[dict[str, Any]] | None = None


# --- studio: trajectories and controls to watch ---------------------------------

#: hard schema bounds of one trajectory request (the cost is bounded as well,
#: by the server's max_eval_cost, as for an evaluation job)
MAX_TRAJECTORY_CONTROLS = 8
MAX_FRAMES = 240


class TrajectoryRequest(Strict):
    """Simulate controls with trajectory recording and answer their frames.

    Each control is the canonical u (direction 0). The recorded crawl is the
    one of ``u_phi = A_delta P^gamma u`` toward ``direction_deg`` (u itself at
    0); ``f`` is the objective of u (its canonical and boundary simulations,
    as ``/v1/evaluations`` computes it). Cost: 2 simulations per control at
    direction 0, 3 otherwise, in ``medium``-control equivalents against the
    server's ``max_eval_cost``.
    """

    controls: Annotated[list[Control], Field(min_length=1, max_length=MAX_TRAJECTORY_CONTROLS,
                                             fail_fast=True)]
    direction_deg: Finite = Field(
        0.0, ge=-360.0, le=360.0, description="commanded crawling direction [deg]"
    )
    sim_preset: Literal["fast", "medium", "medium40", "paper"] | None = Field(
        None, description="simulator fidelity; default: the served run's, else fast"
    )
    modifiers: Modifiers | None = None
    max_frames: Annotated[int, Field(ge=2, le=MAX_FRAMES)] = Field(
        60, description="at most this many frames, evenly spaced, first and last kept"
    )
    run: Annotated[str, Field(min_length=1, max_length=200)] | None = Field(
        None, description="run whose objective (lambda, units, preset) applies; default the first"
    )


class Trajectory(Strict):
    """One control's recorded crawl (frames in the response's ``t_s``)."""

    index: int
    status: Literal["ok", "failed"]
    reason: str = Field(description="why it failed; empty when ok")
    f: float | None = Field(description="f(u), the objective of the canonical control")
    dx_m: float | None = Field(description="mantle displacement of the recorded run along x [m]")
    dy_m: float | None = Field(description="... along y [m]")
    bearing_error_rad: float | None = Field(
        description="|wrap(atan2(dy, dx) - direction)| of the recorded run [rad]"
    )
    rotation_rad: float | None = Field(description="net mantle yaw of the recorded run [rad]")
    mantle: list[list[float]] = Field(description="(F, 3) mantle centre per frame [m]")
    mantle_yaw_rad: list[float] = Field(description="(F,) mantle yaw per frame [rad]")
    arms: list[list[list[list[float]]]] = Field(
        description="(F, 8, 3, n+1) arm centreline nodes per frame: [frame][arm][x|y|z][node] [m]"
    )
    activation: list[list[list[float]]] = Field(
        description="(F, 8, 9) activation of the nine channels of each arm as applied "
        "(plant modifiers included), in [0, 1]"
    )
    contacts: list[list[list[int]]] = Field(
        description="(F, 8, 2) 1 where the Sp / Sm sucker group grips: derived, see contacts_note"
    )


class TrajectoryResponse(Strict):
    run: str | None = Field(description="the run whose objective was used; null: the defaults")
    sim_preset: str
    direction_deg: float
    modifiers: Modifiers
    lam: float
    units: str
    cost: float = Field(description="the request's cost in medium-control equivalents")
    frames: int = Field(description="F, frames per trajectory")
    t_s: list[float] = Field(description="(F,) time of each frame since the cycle began [s]")
    cycle_time_s: float = Field(description="the cycle T; after it the rest phase (no activation)")
    n_nodes: int = Field(description="n+1, nodes per arm")
    channels: list[str] = Field(description="the nine channels of an arm, in activation order")
    sucker_nodes: list[list[int]] = Field(
        description="[first, last] node of the Sp and Sm sucker groups"
    )
    body_radius_m: float
    contacts_note: str
    wall_s: float = Field(description="wall time of the simulations [s]")
    trajectories: list[Trajectory]


class ControlRecord(Strict):
    control: list[float] = Field(description="canonical control u, flat")
    value: float | None = Field(description="its evaluated f, when known")
    label: str


class ControlList(Strict):
    run: str | None
    source: str = Field(
        description="model: the served model's best controls; store: the run's evaluations; "
        "reference: the hand-made gait"
    )
    controls: list[ControlRecord]
