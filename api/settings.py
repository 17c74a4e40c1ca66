"""Configuration of the API service (pydantic-settings).

Values come, highest priority first, from: keyword arguments (tests, the CLI),
environment variables ``DUO_API_*``, a TOML settings file named by
``DUO_API_SETTINGS_FILE``, then the defaults below. Unsafe set-ups are refused
when the settings are built, so a misconfigured server never starts:

* ``mode = "production"`` requires at least one API key, refuses the
  development key :data:`DEV_API_KEY` and any key shorter than
  :data:`MIN_PRODUCTION_KEY_LEN` characters;
* ``mode = "development"`` with no key configured accepts only the
  development key (printed in the docs), so an unconfigured server is still
  never open.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import (
    BaseSettings,
    NoDecode,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from api.keys import key_matches
from api.schemas import (
    MAX_CHANNEL_TEXT,
    MAX_CONSTRAINTS,
    MAX_PATTERNS,
    MAX_RUN_TEXT,
    MAX_TRAJECTORY_CONTROLS,
)
from sim.control import DIM

#: the request header that carries the key
API_KEY_HEADER = "X-API-Key"
#: key accepted in development mode when none is configured; refused in production
DEV_API_KEY = "duo-dev-key"
MIN_PRODUCTION_KEY_LEN = 16
SETTINGS_FILE_ENV = "DUO_API_SETTINGS_FILE"

# --- the largest valid request body, for the default of ``max_body_bytes`` ---
#: longest JSON text of one number of a control, with its separator: the
#: shortest round-trip text of a double in [-1, 1] has at most 17 significant
#: digits, e.g. ``-2.2250738585072014e-308`` (24 characters), then ``", "``
NUMBER_TEXT = 26
#: one channel selector of a constraint: a quoted pattern of at most
#: ``MAX_CHANNEL_TEXT`` characters, then ``", "``
SELECTOR_TEXT = MAX_CHANNEL_TEXT + 4
#: a constraint's keys and its value or bounds, besides its channels
CONSTRAINT_TEXT = 128
#: a request's fields besides its controls and constraints (run name, preset,
#: target, seed, modifiers, ...)
FIELDS_TEXT = 2048
#: the default limit is this many times the largest valid request: room for
#: indentation, line breaks and numbers written with more digits than needed
BODY_MARGIN = 1.5


def largest_valid_body(edit_controls: int, eval_controls: int) -> int:
    """Bytes of the largest request body any route accepts (before the margin):
    an edit of ``edit_controls`` controls with ``MAX_CONSTRAINTS`` constraints
    of ``DIM`` selectors each, or an evaluation (or trajectory) of the most
    controls it accepts, written compactly with the longest numbers."""
    control = DIM * NUMBER_TEXT + 4
    constraints = MAX_CONSTRAINTS * (DIM * SELECTOR_TEXT + CONSTRAINT_TEXT)
    edit = edit_controls * control + constraints
    evaluation = max(eval_controls, MAX_TRAJECTORY_CONTROLS) * control
    return max(edit, evaluation) + FIELDS_TEXT


def largest_valid_items(edit_controls: int, eval_controls: int) -> int:
    """Most ``,``, ``[`` and ``{`` bytes of a valid request body: a body of N
    JSON values has at least N - 1 of them, so this also bounds its values.
    The largest edit's control values and their arrays, its constraints'
    selectors, and every character of its patterns (``"arm[1,3].*"`` is one)
    and run names counted as one too."""
    control = DIM + 1
    constraint = DIM + 4 + MAX_PATTERNS * MAX_CHANNEL_TEXT
    edit = edit_controls * control + MAX_CONSTRAINTS * constraint
    evaluation = max(eval_controls, MAX_TRAJECTORY_CONTROLS) * control
    return max(edit, evaluation) + 2 * MAX_RUN_TEXT + 256


class ApiSettings(BaseSettings):
    """Everything the service needs to know; one instance per app."""

    model_config = SettingsConfigDict(env_prefix="DUO_API_", extra="forbid", frozen=True)

    mode: Literal["development", "production"] = "development"
    """``production`` refuses the development key and short keys."""

    api_keys: Annotated[tuple[SecretStr, ...], NoDecode] = ()
    """Accepted keys; in the environment a comma-separated list."""

    runs_dir: Path = Field(default_factory=lambda: Path(os.environ.get("DUO_RUN_DIR", "runs")))
    """Directory holding the coordinator's runs (store + checkpoints); default
    ``$DUO_RUN_DIR`` (the coordinator's) or ``./runs``."""

    serve_runs: Annotated[tuple[str, ...], NoDecode] = ()
    """Runs whose latest DUO checkpoint is loaded at start-up; empty: none."""

    serve_models: Annotated[tuple[Path, ...], NoDecode] = ()
    """Model bundles (``duo bundle``) loaded at start-up, after the runs."""

    device: str = "cpu"
    """torch device the served models run on (``cpu``, ``cuda``, ``cuda:1``)."""

    torch_threads: int | None = Field(None, ge=1, le=256)
    """torch intra-op threads of the server; None = torch's default. On a
    shared or busy CPU, 1 avoids the spin-wait slowdown of oversubscription."""

    max_body_bytes: int | None = Field(None, ge=1_000, le=1_000_000_000)
    """Largest request body accepted (declared Content-Length, or counted as it
    arrives); above: 413. None (the default): :data:`BODY_MARGIN` times
    :func:`largest_valid_body` of ``max_edit_controls`` and
    ``max_eval_controls`` (3.6 MB for the defaults), see :meth:`body_limit`.
    A body is parsed by :func:`json.loads` on the event loop, so this bound is
    also what bounds the time one body holds the loop."""

    body_receive_timeout_s: float = Field(5.0, gt=0.0, le=300.0)
    """Longest wait for the next chunk of a (keyed) request body [s]; past it:
    408 and the connection is closed."""

    body_deadline_s: float = Field(30.0, gt=0.0, le=3600.0)
    """Longest a (keyed) request body may take to arrive in all [s]; past it:
    408 and the connection is closed. The default admits the largest body
    (``max_body_bytes``, 3.6 MB) at about 0.12 MB/s."""

    limit_concurrency: int = Field(1000, ge=1, le=100_000)
    """uvicorn: open connections (or requests in progress) beyond which new
    requests are answered 503 at once. Keep it below the process's open-files
    limit (``ulimit -n``)."""

    timeout_keep_alive_s: int = Field(5, ge=1, le=600)
    """uvicorn: an idle keep-alive connection is closed after this long [s]."""

    header_timeout_s: float = Field(10.0, gt=0.0, le=600.0)
    """A connection whose request line and headers are not complete this long
    after it opened (or after its previous response) is closed [s]. uvicorn
    has no such timeout; :mod:`api.server` adds it to uvicorn's h11 protocol."""

    ready_cache_s: float = Field(1.0, ge=0.0, le=60.0)
    """``/v1/ready`` reuses its last verdict for this long [s] (0: check every
    time); the store check runs in a thread of its own, off the request pool."""

    max_samples: int = Field(256, ge=1, le=1024)
    """Largest N of one sample request (the schema allows at most 1024)."""

    max_edit_controls: int = Field(256, ge=1, le=1024)
    """Largest number of controls in one edit request."""

    max_resample_steps: int = Field(20, ge=1, le=100)
    """Largest RePaint resampling count r of one edit request."""

    max_eval_controls: int = Field(64, ge=1, le=1024)
    """Largest number of controls in one evaluation job."""

    max_pending_jobs: int = Field(16, ge=1, le=1000)
    """Queued or running evaluation jobs beyond which new ones get 429."""

    max_pending_jobs_per_key: int = Field(4, ge=1, le=1000)
    """Queued or running evaluation jobs of one key beyond which its new ones
    get 429 (``Retry-After``); other keys' jobs are unaffected. The default is a
    quarter of ``max_pending_jobs``, so one key cannot fill the queue."""

    max_pending_samples_per_key: int = Field(4, ge=1, le=1000)
    """Sample requests of one key in progress (waiting for the model or
    running) beyond which its new ones get 429 (``Retry-After``)."""

    max_pending_edits_per_key: int = Field(4, ge=1, le=1000)
    """Edit requests of one key in progress beyond which its new ones get 429."""

    max_pending_trajectories_per_key: int = Field(2, ge=1, le=1000)
    """Trajectory requests of one key in progress (waiting for a simulator slot
    or simulating) beyond which its new ones get 429 (``Retry-After``). They run
    in a pool of their own of keys x this many threads (at most 256), never in
    the thread pool the other routes share. The studio sends two at once.
    Waiting requests get the simulator one key at a time in rotation."""

    max_pending_best_controls_per_key: int = Field(2, ge=1, le=1000)
    """``GET /v1/best-controls/{run}`` requests of one key in progress beyond
    which its new ones get 429 (``Retry-After``). A run of the store not yet
    cached costs a load of all its evaluations (8,000 are 14 MB); they run in
    a pool of their own of keys x this many threads, never in the thread pool
    the other routes share, and concurrent misses of one run share one load."""

    model_lock_wait_s: float = Field(30.0, ge=0.0, le=3600.0)
    """Longest a sample or edit waits for the model (samples and edits of a
    model run one at a time, in arrival order) [s]; past it: 503 with
    ``Retry-After``. A maximal edit (256 controls, r = 20) holds the model for
    about 7.6 s on a 2-core VM, so the default lets about four such wait."""

    keep_finished_jobs: int = Field(256, ge=1, le=100_000)
    """Finished jobs kept for polling; the oldest are forgotten first."""

    paper_keys: Annotated[tuple[SecretStr, ...], NoDecode] = ()
    """Keys that may run ``paper``-preset evaluations (about 13 s of CPU per
    control, 20x ``medium``); in production mode no other key may, in
    development mode (loopback only) every accepted key may."""

    admin_keys: Annotated[tuple[SecretStr, ...], NoDecode] = ()
    """Keys that see a run's build details in ``GET /v1/runs/{run}`` (each
    iteration's ``git describe`` and dependency digest, which tell an attacker
    which commit and which dependency versions to look up); in production mode
    every other key gets null for them, in development mode (loopback only)
    every accepted key sees them."""

    max_eval_cost: float = Field(400.0, gt=0.0, le=1e6)
    """Largest cost of one evaluation job, in ``medium``-control equivalents:
    controls x (elements x time steps of the preset) / (those of ``medium``).
    A ``paper`` control costs 20.8, a ``fast`` one 0.67; the default admits
    64 ``medium`` controls (the count limit binds first) and 19 ``paper``
    ones, about 4 minutes of CPU."""

    eval_workers: int = Field(1, ge=1, le=64)
    """Evaluation jobs run at the same time (one thread each, and with process
    isolation one child process each)."""

    eval_isolation: Literal["process", "thread"] = "process"
    """Where evaluation jobs run: ``process`` (a long-lived child process per
    worker, so a running job can be cancelled and timed out; the child is
    killed and replaced) or ``thread`` (in this process; a running job cannot
    be interrupted)."""

    job_timeout_s: float = Field(900.0, gt=0.0, le=86_400.0)
    """Longest an evaluation job may run before it is ended ``failed`` [s]
    (process isolation only; counted from the job's start, not the child's)."""

    max_wait_s: float = Field(30.0, ge=0.0, le=600.0)
    """Longest a client may ask an evaluation request to wait inline [s]."""

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        path = os.environ.get(SETTINGS_FILE_ENV)
        if path:
            if not Path(path).is_file():
                raise ValueError(f"{SETTINGS_FILE_ENV}={path!r}: no such settings file")
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=Path(path)))
        return tuple(sources)

    @field_validator("api_keys", "paper_keys", "admin_keys", "serve_runs", "serve_models",
                     mode="before")
    @classmethod
    def _split_commas(cls, value: object) -> object:
        if isinstance(value, str):
            return tuple(part.strip() for part in value.split(",") if part.strip())
        return value

    @model_validator(mode="after")
    def _refuse_unsafe_keys(self) -> ApiSettings:
        keys = [k.get_secret_value() for k in self.api_keys]
        if any(not k for k in keys):
            raise ValueError("api_keys: empty key")
        if self.mode == "production":
            if not keys:
                raise ValueError("production mode needs at least one API key (DUO_API_API_KEYS)")
            if DEV_API_KEY in keys:
                raise ValueError("production mode refuses the development API key")
            short = [k for k in keys if len(k) < MIN_PRODUCTION_KEY_LEN]
            if short:
                raise ValueError(
                    f"production mode needs keys of at least {MIN_PRODUCTION_KEY_LEN} characters"
                )
        return self

    def may_run_paper(self, key: str) -> bool:
        """Whether ``key`` may ask for ``paper``-preset evaluations."""
        if self.mode == "development":
            return True
        return key_matches(key, tuple(k.get_secret_value() for k in self.paper_keys))

    def may_see_build(self, key: str) -> bool:
        """Whether ``key`` may see the build details of a run (``admin_keys``)."""
        if self.mode == "development":
            return True
        return key_matches(key, tuple(k.get_secret_value() for k in self.admin_keys))

    def body_limit(self) -> int:
        """``max_body_bytes``, or the limit derived from the control limits."""
        if self.max_body_bytes is not None:
            return self.max_body_bytes
        return int(BODY_MARGIN * largest_valid_body(self.max_edit_controls,
                                                    self.max_eval_controls))

    def item_limit(self) -> int:
        """Most ``,``, ``[`` and ``{`` bytes of a body (:func:`largest_valid_items`
        of the control limits); above: 413 before the body is parsed."""
        return largest_valid_items(self.max_edit_controls, self.max_eval_controls)

    def accepted_keys(self) -> tuple[str, ...]:
        """The keys a request may present: the configured ones, else the dev key."""
        if self.api_keys:
            return tuple(k.get_secret_value() for k in self.api_keys)
        return (DEV_API_KEY,)
