"""The service layer: what the routers call, with no HTTP in it.

Three narrow seams connect the service to the rest of the project:

* a *model*: any object with DUO's serving methods (``sample``, ``predict``,
  ``edit``, ``y_range``; docs/architecture.md), wrapped with its
  run's metadata in :class:`ServedModel`;
* a :class:`RunCatalog`: the coordinator's read API over runs, their
  per-iteration statistics and their checkpoints;
* an *evaluate function* ``(controls (B, 216), sim_preset, Modifiers) ->
  EvaluationBatch`` run by :class:`JobManager` in background threads.

:mod:`api.backends` builds the real ones; unit tests of the routers may pass
in-process fakes of these three and nothing else.
"""

from __future__ import annotations

import abc
import math
import queue
import secrets
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from api import schemas
from api.controls import build_constraint, channel_list, structured
from api.errors import (
    ClientGone,
    Conflict,
    InvalidRequest,
    KeyOverLimit,
    ModelBusy,
    NotFound,
    NotReady,
    TooManyJobs,
)
from api.limits import FairLock, key_id, retry_after_s
from api.settings import ApiSettings
from contract.objective import EvalStatus, EvaluationBatch
from sim.symmetry import direction_control, split_direction


@dataclass
class ServedModel:
    """A loaded model and its run's metadata.

    Calls into the model are serialised by a lock, taken in arrival order
    with a bounded wait (:meth:`locked`): the torch modules and the sampler's
    RNG are not meant to be shared between threads, and on a CPU the batched
    sampling already uses every core.
    """

    run: str
    iteration: int
    objective: str
    preset: str
    observations: int
    diffusion_steps: int
    guidance_scale: float
    model: Any
    #: the run's objective spec (``coordinator.config.ObjectiveSpec``): an
    #: evaluation for this model is this objective (its lambda, units) with
    #: the requested preset and modifiers; None = the octopus defaults
    spec: Any = None
    lock: FairLock = field(default_factory=FairLock, repr=False)

    @contextmanager
    def locked(self, deadline: float | None = None,
               gone: Callable[[], bool] | None = None) -> Iterator[None]:
        """Hold the model's lock; :class:`ModelBusy` (503) if it is not free by
        ``deadline`` (``time.monotonic()``; None = wait as long as it takes),
        :class:`ClientGone` as soon as ``gone()`` is true while waiting (the
        client closed its connection: the request leaves the line and the
        model does nothing for it)."""
        t0 = time.monotonic()
        timeout = None if deadline is None else max(0.0, deadline - t0)
        if not self.lock.acquire(timeout=timeout, cancelled=gone):
            waited = time.monotonic() - t0
            if gone is not None and gone():
                raise ClientGone(
                    f"the client closed the connection after {waited:.1f} s waiting for "
                    f"the model {self.run!r}; the model did nothing for it"
                )
            raise ModelBusy(
                f"the model {self.run!r} was busy with other requests for {waited:.1f} s "
                "(DUO_API_MODEL_LOCK_WAIT_S); retry later",
                retry_after=retry_after_s(waited),
            )
        try:
            yield
        finally:
            self.lock.release()

    def info(self) -> schemas.ModelInfo:
        y_min, y_max = self.y_range()
        return schemas.ModelInfo(
            run=self.run,
            iteration=self.iteration,
            objective=self.objective,
            preset=self.preset,
            dim=int(self.model.dim),
            observations=self.observations,
            y_min=y_min,
            y_max=y_max,
            diffusion_steps=self.diffusion_steps,
        )

    def y_range(self) -> tuple[float, float]:
        y_min, y_max = self.model.y_range
        return float(y_min), float(y_max)

    def sim_preset(self) -> str | None:
        """The simulator preset of an ``octopus-<preset>`` objective, else None."""
        return (
            self.objective.removeprefix("octopus-")
            if self.objective.startswith("octopus-")
            else None
        )


class RunCatalog(abc.ABC):
    """Read access to the coordinator's runs (the store and the checkpoints)."""

    @abc.abstractmethod
    def ping(self) -> str:
        """Check the store answers; return a short description, raise if not."""

    @abc.abstractmethod
    def list_runs(self) -> list[schemas.RunSummary]:
        """Every run, newest first."""

    @abc.abstractmethod
    def run(self, name: str) -> schemas.RunDetail:
        """One run with its per-iteration statistics; :class:`NotFound` if absent."""

    @abc.abstractmethod
    def load_model(self, name: str, device: str = "cpu") -> ServedModel:
        """The run's latest optimizer checkpoint as a servable model."""

    def best_controls(self, name: str, k: int) -> schemas.ControlList:
        """The ``k`` best stored evaluations of run ``name``, best first;
        :class:`NotFound` for a catalog without stored evaluations (the default)."""
        raise NotFound(f"run {name!r} is not served and this server has no run store")

    def close(self) -> None:  # noqa: B027 - optional hook, most catalogs hold nothing
        """Release connections (nothing by default)."""


class ModelRegistry:
    """The models this process serves, by run name; the first one is the default."""

    def __init__(self, models: list[ServedModel] | None = None) -> None:
        self._models: dict[str, ServedModel] = {m.run: m for m in models or ()}
        self._aliases: dict[str, str] = {}
        self.errors: dict[str, str] = {}

    def add(self, model: ServedModel, alias: str | None = None) -> None:
        """Serve ``model`` under its run id (and ``alias``, e.g. the run's name)."""
        self._models[model.run] = model
        if alias is not None and alias != model.run:
            self._aliases[alias] = model.run

    def get(self, run: str | None) -> ServedModel:
        if not self._models:
            raise NotReady("no model is loaded: start the server with --run RUN")
        if run is None:
            return next(iter(self._models.values()))
        try:
            return self._models[self._aliases.get(run, run)]
        except KeyError:
            shown = repr(run[:64]) + ("..." if len(run) > 64 else "")
            raise NotFound(f"run {shown} is not served; served: {sorted(self._models)}") from None

    def all(self) -> list[ServedModel]:
        return list(self._models.values())


def check_limit(what: str, value: int, limit: int) -> None:
    """Refuse a request above one of this server's limits (lower than the schema's)."""
    if value > limit:
        raise InvalidRequest(f"{what} = {value} is above this server's limit of {limit}")


def eval_cost(n_controls: int, sim_preset: str) -> float:
    """Cost of evaluating ``n_controls`` at ``sim_preset``, in ``medium``-control
    equivalents: the rod work per control scales with elements x time steps."""
    from sim.octopus.presets import MEDIUM, get_preset

    def work(p) -> int:
        return p.n_elements * (p.settle_steps + p.cycle_steps + p.rest_steps)

    return n_controls * work(get_preset(sim_preset)) / work(MEDIUM)


def _seed(seed: int | None) -> int:
    return secrets.randbits(62) if seed is None else seed


def _target(model: ServedModel, target: float | None, fraction: float | None) -> float:
    y_min, y_max = model.y_range()
    if target is not None:
        return float(target)
    if fraction is not None:
        return y_min + fraction * (y_max - y_min)
    return y_max


def _check_finite(u: np.ndarray, target: float) -> None:
    # Far outside the data the conditioning can overflow; say so instead of
    # answering NaN controls.
    if not np.all(np.isfinite(u)):
        raise InvalidRequest(
            f"the model produced non-finite controls at target {target:g}; "
            "ask for a target nearer the run's observed range (GET /v1/models)"
        )


def _predictions(mu: np.ndarray, sigma: np.ndarray) -> list[schemas.Prediction]:
    return [schemas.Prediction(mean=float(m), std=float(s)) for m, s in zip(mu, sigma, strict=True)]


def sample(
    settings: ApiSettings,
    model: ServedModel,
    req: schemas.SampleRequest,
    deadline: float | None = None,
    gone: Callable[[], bool] | None = None,
) -> schemas.SampleResponse:
    """N controls at a target and direction (see :class:`schemas.SampleRequest`);
    :class:`ModelBusy` if the model is not free by ``deadline``,
    :class:`ClientGone` (nothing sampled) once ``gone()`` is true while it waits."""
    check_limit("n", req.n, settings.max_samples)
    target = _target(model, req.target, req.target_fraction)
    seed = _seed(req.seed)
    phi = math.radians(req.direction_deg)
    gamma, delta = split_direction(phi)
    from duo.served import serve_samples

    with model.locked(deadline, gone):
        # the best n of a larger pool by the served ranking, best first
        out = serve_samples(model.model, req.n, target, req.guidance_scale, seed)
        u = np.asarray(out["u"])
        _check_finite(u, target)
        mu, sigma, score = out["mu"], out["sigma"], out["score"]
    u_phi = direction_control(u, phi)
    w = model.guidance_scale if req.guidance_scale is None else req.guidance_scale
    return schemas.SampleResponse(
        run=model.run,
        iteration=model.iteration,
        direction_deg=req.direction_deg,
        gamma=gamma,
        delta_deg=math.degrees(delta),
        target=target,
        guidance_scale=w,
        seed=seed,
        samples=[
            schemas.SampledControl(
                control=u[i].tolist(),
                control_phi=u_phi[i].tolist(),
                structured=structured(u_phi[i]),
                prediction=p,
                rank_score=float(score[i]),
            )
            for i, p in enumerate(_predictions(mu, sigma))
        ],
    )


def edit(
    settings: ApiSettings,
    model: ServedModel,
    req: schemas.EditRequest,
    deadline: float | None = None,
    gone: Callable[[], bool] | None = None,
) -> schemas.EditResponse:
    """Edited controls that satisfy the request's constraints exactly;
    :class:`ModelBusy` if the model is not free by ``deadline``,
    :class:`ClientGone` (nothing edited) once ``gone()`` is true while it waits."""
    check_limit("controls", len(req.controls), settings.max_edit_controls)
    check_limit("resample_steps", req.resample_steps, settings.max_resample_steps)
    u = np.asarray(req.controls, dtype=np.float64)
    con = build_constraint(u, req.preset, req.constraints or [])
    target = _target(model, req.target, req.target_fraction)
    seed = _seed(req.seed)
    b = len(u)
    constrained = con.impose(u)
    lower, upper = con.box()
    k0 = max(1, round(req.noise_level * model.diffusion_steps))
    with model.locked(deadline, gone):
        edited = np.asarray(
            model.model.edit(
                u,
                con.channels,
                lower=lower,
                upper=upper,
                target_y=target,
                noise_level=k0,
                resample_steps=req.resample_steps,
                jump=req.jump,
                seed=seed,
                guidance_scale=req.guidance_scale,
            )
        )
        _check_finite(edited, target)
        mu, sigma = model.model.predict(np.concatenate([u, constrained, edited]))
    preds = _predictions(mu, sigma)
    violation = con.violation(edited)
    return schemas.EditResponse(
        run=model.run,
        iteration=model.iteration,
        constrained_channels=channel_list(con.channels),
        target=target,
        seed=seed,
        controls=[
            schemas.EditedControl(
                original=u[i].tolist(),
                constrained=constrained[i].tolist(),
                edited=edited[i].tolist(),
                structured=structured(edited[i]),
                prediction_original=preds[i],
                prediction_constrained=preds[b + i],
                prediction_edited=preds[2 * b + i],
                max_violation=float(violation[i]),
            )
            for i in range(b)
        ],
    )


#: ``(controls, sim_preset, modifiers[, base spec]) -> EvaluationBatch``; the
#: base spec (the served model's objective) is passed only when there is one
EvaluateFn = Callable[..., EvaluationBatch]


@dataclass
class _JobState:
    job: schemas.Job
    #: the submitting key's bucket (:func:`api.limits.key_id`)
    owner: str = ""
    done: threading.Event = field(default_factory=threading.Event)
    cancel: threading.Event = field(default_factory=threading.Event)


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _results(batch: EvaluationBatch) -> list[schemas.EvaluationResult]:
    return [
        schemas.EvaluationResult(
            index=i,
            status="ok" if batch.status[i] == EvalStatus.OK else "failed",
            value=_finite_or_none(batch.values[i]),
            reason=batch.reasons[i],
            info={k: _finite_or_none(v[i]) for k, v in batch.info.items()},
        )
        for i in range(len(batch))
    ]


class _Cancelled(Exception):
    pass


class _Expected(Exception):
    pass


class JobManager:
    """Evaluation jobs run by a small thread pool, kept in memory for polling.

    A job that raises ends ``failed`` with the error text; per-control
    failures are ``ok`` jobs with ``failed`` results (the objective's
    contract: one bad control never raises).

    With ``process_factory`` (a picklable zero-argument callable returning an
    :data:`EvaluateFn`) and ``settings.eval_isolation == "process"``, each pool
    thread runs its jobs in its own child process (:mod:`api.isolation`): a
    running job can then be cancelled and ends ``failed`` after
    ``settings.job_timeout_s``, its process killed and replaced. Otherwise
    ``evaluate`` runs in the pool's threads and a running job cannot be
    interrupted.
    """

    def __init__(
        self,
        evaluate: EvaluateFn,
        settings: ApiSettings,
        process_factory: Callable[[], EvaluateFn] | None = None,
    ) -> None:
        self._evaluate = evaluate
        self._settings = settings
        self._pool = ThreadPoolExecutor(
            max_workers=settings.eval_workers, thread_name_prefix="duo-eval"
        )
        self._jobs: OrderedDict[str, _JobState] = OrderedDict()
        self._lock = threading.Lock()
        self._slots: queue.Queue | None = None
        if process_factory is not None and settings.eval_isolation == "process":
            from api.isolation import EvalProcess

            self._slots = queue.Queue()
            for _ in range(settings.eval_workers):
                self._slots.put(EvalProcess(process_factory))

    @property
    def isolated(self) -> bool:
        """Whether jobs run in child processes (and can be timed out and cancelled)."""
        return self._slots is not None

    def submit(
        self,
        controls: np.ndarray,
        sim_preset: str,
        modifiers: schemas.Modifiers,
        base: Any = None,
        key: str | None = None,
    ) -> schemas.Job:
        """Queue a job; ``base`` is the served model's objective spec (None = defaults).
        ``key`` (the client's) may have at most ``max_pending_jobs_per_key``
        pending jobs (:class:`KeyOverLimit`, 429), all keys together at most
        ``max_pending_jobs`` (:class:`TooManyJobs`, 429)."""
        check_limit("controls", len(controls), self._settings.max_eval_controls)
        cost = eval_cost(len(controls), sim_preset)
        if cost > self._settings.max_eval_cost:
            raise InvalidRequest(
                f"this job costs {cost:.1f} medium-control equivalents ({len(controls)} "
                f"controls at {sim_preset}: {cost / len(controls):.2f} each), above this "
                f"server's limit of {self._settings.max_eval_cost:g} (DUO_API_MAX_EVAL_COST); "
                "send fewer controls or a cheaper sim_preset"
            )
        owner = key_id(key)
        with self._lock:
            pending = [s for s in self._jobs.values() if not s.done.is_set()]
            mine = sum(1 for s in pending if s.owner == owner)
            if mine >= self._settings.max_pending_jobs_per_key:
                raise KeyOverLimit(
                    f"this key has {mine} evaluation jobs pending, its limit "
                    "(DUO_API_MAX_PENDING_JOBS_PER_KEY); retry when one has finished",
                    retry_after=5,
                )
            if len(pending) >= self._settings.max_pending_jobs:
                raise TooManyJobs(f"{len(pending)} evaluation jobs are pending; retry later")
            job = schemas.Job(
                id=uuid.uuid4().hex,
                status="queued",
                created_at=time.time(),
                started_at=None,
                finished_at=None,
                n_controls=len(controls),
                sim_preset=sim_preset,
                modifiers=modifiers,
            )
            state = _JobState(job, owner)
            self._jobs[job.id] = state
            self._forget_old()
        self._pool.submit(self._run, state, np.array(controls, dtype=np.float64), base)
        return job.model_copy()

    def _forget_old(self) -> None:
        finished = [k for k, s in self._jobs.items() if s.done.is_set()]
        for k in finished[: max(0, len(finished) - self._settings.keep_finished_jobs)]:
            del self._jobs[k]

    def cancel(self, job_id: str) -> schemas.Job:
        """Cancel a queued job, or a running one when jobs run in child processes
        (its process is killed; the answer waits up to 5 s for that). Without
        isolation a running job cannot be interrupted (the simulator runs in
        compiled code) and raises :class:`Conflict`. A finished one is returned
        as it is."""
        with self._lock:
            state = self._jobs.get(job_id)
            if state is None:
                raise NotFound(f"no evaluation job {job_id!r}")
            job = state.job
            if job.status == "running" and not self.isolated:
                raise Conflict(
                    f"job {job_id} is running and cannot be interrupted (this server runs "
                    "jobs in threads: DUO_API_EVAL_ISOLATION=thread); it ends on its own"
                )
            if job.status == "queued":
                job.status, job.finished_at = "cancelled", time.time()
                state.done.set()
            running = job.status == "running"
            if running:
                state.cancel.set()
        if running:
            state.done.wait(5.0)
        with self._lock:
            return job.model_copy(deep=True)

    def _run(self, state: _JobState, controls: np.ndarray, base: Any = None) -> None:
        job = state.job
        with self._lock:
            if job.status == "cancelled":
                return
            job.status, job.started_at = "running", time.time()
        args = (controls, job.sim_preset, job.modifiers) + (() if base is None else (base,))
        try:
            batch = self._evaluate(*args) if self._slots is None else self._isolated(state, args)
            results, status, error = _results(batch), "done", None
        except _Cancelled as err:
            results, status, error = None, "cancelled", str(err)
        except _Expected as err:  # timed out, or the evaluation's own error, already worded
            results, status, error = None, "failed", str(err)
        except Exception as err:  # a job's failure is its result, never the server's
            results, status, error = None, "failed", f"{type(err).__name__}: {err}"
        with self._lock:
            job.results, job.status, job.error, job.finished_at = (
                results,
                status,
                error,
                time.time(),
            )
        state.done.set()

    def _isolated(self, state: _JobState, args: tuple) -> EvaluationBatch:
        from api.isolation import JobCancelled, JobError, JobTimeout

        slot = self._slots.get()
        try:
            return slot.call(args, self._settings.job_timeout_s, state.cancel)
        except JobCancelled as err:
            raise _Cancelled(str(err)) from err
        except (JobTimeout, JobError) as err:
            raise _Expected(str(err)) from err
        finally:
            self._slots.put(slot)

    def get(self, job_id: str, wait_s: float = 0.0) -> schemas.Job:
        with self._lock:
            state = self._jobs.get(job_id)
        if state is None:
            raise NotFound(
                f"no evaluation job {job_id!r} (finished jobs are kept for a while only)"
            )
        if wait_s > 0:
            state.done.wait(wait_s)
        with self._lock:
            return state.job.model_copy(deep=True)

    def shutdown(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        if self._slots is not None:
            for state in list(self._jobs.values()):
                state.cancel.set()
            while not self._slots.empty():
                self._slots.get_nowait().kill()
        close = getattr(self._evaluate, "close", None)
        if close is not None:
            close()
