"""The real pieces behind the service: the coordinator's store and checkpoints,
DUO models restored from them, and the coordinator's evaluator.

Everything here is read-only towards the store (``Store(readonly=True)``):
only the coordinator writes runs.
"""

from __future__ import annotations

import logging
import re
import sys
import threading
from collections import OrderedDict
from collections.abc import Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from api import schemas
from api.deps import Services
from api.errors import InvalidRequest, NotFound, NotReady
from api.service import JobManager, ModelRegistry, RunCatalog, ServedModel
from api.settings import ApiSettings
from contract.objective import EvaluationBatch
from contract.threads import set_torch_threads

log = logging.getLogger(__name__)

#: runs whose best stored controls a catalog keeps (:meth:`StoreCatalog.best_controls`)
BEST_CACHE_RUNS = 16


def _opt(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def _utc(t: datetime | None) -> datetime | None:
    """The store keeps naive UTC times (SQLite has no zones); answer with the zone."""
    return None if t is None or t.tzinfo is not None else t.replace(tzinfo=UTC)


class StoreCatalog(RunCatalog):
    """Runs under ``runs_dir`` through the coordinator's read API
    (:mod:`coordinator.read_api`: read-only, safe while a run is writing).

    A run is named by its id or by its label (the newest run with that
    ``name``). A missing store is "not ready", so a server started before the
    first run exists becomes ready once the coordinator has created it.
    """

    def __init__(self, runs_dir: Path, best_cache_runs: int = BEST_CACHE_RUNS) -> None:
        self.runs_dir = Path(runs_dir)
        # run id -> (evaluations version, k, answer), least recently used first
        self._best: OrderedDict[str, tuple[tuple, int, schemas.ControlList]] = OrderedDict()
        self._best_lock = threading.Lock()
        # (run id, evaluations version, k) -> the answer of the load under way
        self._loading: dict[tuple, Future] = {}
        self.best_cache_runs = best_cache_runs

    @contextmanager
    def _errors(self) -> Iterator[None]:
        from coordinator.store import NotFoundError, StorageError

        try:
            yield
        except NotFoundError as err:
            log.info("not found: %s", err)
            raise NotFound(self._no_paths(str(err))) from err
        except StorageError as err:
            log.warning("store not ready: %s", err)
            raise NotReady(self._no_paths(str(err))) from err

    def _no_paths(self, message: str, any_path: bool = False) -> str:
        """``message`` with the store's filesystem paths replaced (they are logged,
        never answered); with ``any_path`` every other absolute path too."""
        roots = {str(self.runs_dir), str(self.runs_dir.resolve())}
        for root in sorted(roots, key=len, reverse=True):
            message = re.sub(re.escape(root) + r"\S*", "the run store", message)
        if any_path:
            message = re.sub(r"(?<![\w.~-])(?:~|[A-Za-z]:)?[/\\][^\s'\",:;)]+", "a path", message)
        return message

    def ping(self) -> str:
        from coordinator import read_api

        with self._errors():
            return f"{self.runs_dir}: {len(read_api.list_runs(self.runs_dir))} runs"

    def _run_id(self, name: str) -> str:
        from coordinator import read_api

        with self._errors():
            runs = read_api.list_runs(self.runs_dir)
        if any(r.id == name for r in runs):
            return name
        named = [r for r in runs if r.name == name]
        if not named:
            log.info("no run with id or name %r in %s", name, self.runs_dir)
            raise NotFound(f"no run with id or name {name!r} in the run store")
        return named[-1].id

    def _summary(self, run_id: str) -> schemas.RunSummary:
        from coordinator import read_api
        from coordinator.loop import liveness

        with self._errors():
            p = read_api.run_progress(self.runs_dir, run_id)
        run = p.run
        return schemas.RunSummary(
            run=run.id,
            name=run.name,
            status=liveness(run),
            objective=run.objective,
            method=run.method,
            dim=run.dim,
            # the read API counts the initial design (iteration 0) among the done ones
            iterations_done=max(0, p.iterations_done - 1),
            iterations_planned=p.iterations_planned,
            current_iteration=p.current_iteration,
            current_phase=p.current_phase,
            evaluations_done=p.evals_done,
            evaluations_planned=p.evals_planned,
            failed=p.evals_failed,
            pending=p.evals_pending,
            best=_opt(p.best_y),
            created_at=_utc(run.created_at),
            updated_at=_utc(run.updated_at),
            # a run's error names the files it failed on: never answered
            error=None if run.error is None else self._no_paths(run.error, any_path=True),
        )

    def list_runs(self) -> list[schemas.RunSummary]:
        from coordinator import read_api

        with self._errors():
            runs = read_api.list_runs(self.runs_dir)
        return [self._summary(r.id) for r in reversed(runs)]

    def run(self, name: str) -> schemas.RunDetail:
        from coordinator import read_api

        run_id = self._run_id(name)
        with self._errors():
            records = read_api.iteration_stats(self.runs_dir, run_id)
        iterations = [
            schemas.IterationStats(
                iteration=i.index,
                phase=i.phase,
                n_candidates=i.n_candidates,
                n_ok=i.n_ok,
                n_failed=i.n_failed,
                y_min=_opt(i.y_min),
                y_max=_opt(i.y_max),
                y_mean=_opt(i.y_mean),
                best_so_far=_opt(i.best_so_far),
                train_s=i.train_s,
                propose_s=i.propose_s,
                simulate_s=i.simulate_s,
                persist_s=i.persist_s,
                checkpoint_s=i.checkpoint_s,
                started_at=_utc(i.started_at),
                finished_at=_utc(i.finished_at),
                versions=(
                    schemas.IterationVersions(**i.versions)
                    if any(v is not None for v in i.versions.values())
                    else None
                ),
            )
            for i in records
        ]
        return schemas.RunDetail(summary=self._summary(run_id), iterations=iterations)

    def best_controls(self, name: str, k: int) -> schemas.ControlList:
        """The ``k`` best stored evaluations of run ``name``, best first.

        Loading a run's evaluations decodes every control (8,000 evaluations
        are 14 MB); the answer is kept per run, for at most
        ``best_cache_runs`` runs (least recently used dropped first), and
        reused while the run's evaluations version
        (:func:`coordinator.read_api.evaluations_version`: rows, largest id,
        finished rows) is the same. Concurrent misses of one run and version
        wait for one shared load (with none, 20 concurrent requests for an
        uncached run made 5 loads). A name resolves to its newest run on
        every request, so a new run of that name is never answered from the
        old one's entry."""
        from api.trajectories import store_control_list
        from coordinator import read_api

        run_id = self._run_id(name)
        with self._errors():
            version = read_api.evaluations_version(self.runs_dir, run_id)
        flight_key = (run_id, version, k)
        with self._best_lock:
            hit = self._best.get(run_id)
            if hit is not None and hit[:2] == (version, k):
                self._best.move_to_end(run_id)
                return hit[2]
            flight = self._loading.get(flight_key)
            leader = flight is None
            if leader:
                flight = self._loading[flight_key] = Future()
        if not leader:  # a load of this run and version is under way: share it
            return flight.result()
        try:
            # read after the version: rows added meanwhile only cost one more load
            with self._errors():
                arrays = read_api.evaluation_arrays(self.runs_dir, run_id)
            answer = store_control_list(run_id, arrays, k)
        except BaseException as err:
            with self._best_lock:
                del self._loading[flight_key]
            flight.set_exception(err)
            raise
        with self._best_lock:  # cached and no longer loading at once
            del self._loading[flight_key]
            self._best[run_id] = (version, k, answer)
            self._best.move_to_end(run_id)
            while len(self._best) > self.best_cache_runs:
                self._best.popitem(last=False)
        flight.set_result(answer)
        return answer

    def load_model(self, name: str, device: str = "cpu") -> ServedModel:
        from coordinator.bundles import from_run

        run_id = self._run_id(name)
        with self._errors():
            try:
                servable = from_run(self.runs_dir, run_id, device=device)
            except ValueError as err:
                if "only DUO runs" in str(err):
                    raise InvalidRequest(str(err)) from None
                # a checkpoint of the initial design, before any training
                raise NotReady(str(err)) from None
        return served_model(servable)


def served_model(servable) -> ServedModel:
    """The API's view of a :class:`coordinator.bundles.ServableModel`."""
    m = servable.model
    return ServedModel(
        run=servable.name,
        iteration=servable.iteration,
        objective=servable.label,
        preset=servable.optimizer_preset or "",
        observations=servable.observations,
        diffusion_steps=m.config.diffusion_steps,
        guidance_scale=m.config.guidance_scale,
        model=m,
        spec=servable.objective,
    )


class CoordinatorEvaluation:
    """``(controls, sim_preset, Modifiers) -> EvaluationBatch`` through the coordinator's
    in-process evaluator of the octopus objective, one evaluator per distinct plant
    (kept, so the simulator is built and warmed once per plant)."""

    def __init__(self, keep: int = 8) -> None:
        self._evaluators: OrderedDict[str, object] = OrderedDict()
        self._keep = keep
        self._lock = threading.Lock()

    def _evaluator(self, sim_preset: str, modifiers: schemas.Modifiers, base=None):
        from coordinator.config import OctopusObjective, PlantModifiersSpec
        from workers import make_evaluator

        fields = modifiers.model_dump()
        scale = fields.pop("friction")
        if scale is not None:
            # the API's friction is a scale of the floor's nominal kinetic
            # coefficients; the plant wants the three coefficients (passing
            # the scale through made every such job fail)
            from sim.octopus import get_preset

            nominal = get_preset(sim_preset).floor_kinetic
            fields["friction"] = tuple(float(scale) * c for c in nominal)
        # the served model's own objective (its lambda and units), with the
        # requested preset and modifiers (it was once rebuilt with defaults)
        own = (
            {"lam": base.lam, "units": base.units}
            if getattr(base, "kind", None) == "octopus"
            else {}
        )
        spec = OctopusObjective(
            preset=sim_preset, modifiers=PlantModifiersSpec(**fields), **own
        )
        key = spec.model_dump_json()
        with self._lock:
            if key in self._evaluators:
                self._evaluators.move_to_end(key)
                return self._evaluators[key]
        evaluator = make_evaluator(spec)
        with self._lock:
            self._evaluators[key] = evaluator
            while len(self._evaluators) > self._keep:
                self._evaluators.popitem(last=False)[1].close()
        return evaluator

    def __call__(
        self, controls: np.ndarray, sim_preset: str, modifiers: schemas.Modifiers, base=None
    ) -> EvaluationBatch:
        if "torch" not in sys.modules:  # an isolated evaluation process: no torch to guard
            return self._evaluator(sim_preset, modifiers, base).evaluate(controls)
        import torch

        threads = torch.get_num_threads()
        try:
            return self._evaluator(sim_preset, modifiers, base).evaluate(controls)
        finally:
            # numba's OpenMP threading layer shares libgomp with torch and resets
            # its thread count when a parallel kernel starts; on a busy CPU the
            # extra torch threads made sampling 10-40x slower (measured).
            set_torch_threads(threads)

    def close(self) -> None:
        with self._lock:
            for ev in self._evaluators.values():
                ev.close()
            self._evaluators.clear()


def build_services(settings: ApiSettings) -> Services:
    """Open the store, load the served runs' models, start the job pool."""
    set_torch_threads(settings.torch_threads)
    catalog = StoreCatalog(settings.runs_dir)
    registry = ModelRegistry()
    for name in settings.serve_runs:
        try:
            registry.add(catalog.load_model(name, device=settings.device), alias=name)
        except Exception as err:  # readiness reports it; the rest of the service still runs
            log.error("cannot serve run %s: %s", name, err)
            registry.errors[name] = f"{type(err).__name__}: {err}"
    for path in settings.serve_models:
        from coordinator.bundles import from_bundle

        try:
            registry.add(served_model(from_bundle(path, device=settings.device)),
                         alias=Path(path).stem)
        except Exception as err:  # readiness reports it, as for a run
            log.error("cannot serve model %s: %s", path, err)
            registry.errors[str(path)] = f"{type(err).__name__}: {err}"
    return Services(
        models=registry, catalog=catalog, jobs=JobManager(
            CoordinatorEvaluation(), settings, process_factory=CoordinatorEvaluation
        )
    )
