"""Ray simulation workers: a pool of warm actors behind the :class:`Evaluator` contract.

Each :class:`SimWorker` actor builds its objective from the spec once, warms
it (numba compiles on the first call) and then evaluates batch after batch.
:class:`RayEvaluator` keeps at most ``max_in_flight`` tasks queued per actor
(backpressure: the coordinator's memory and Ray's object store stay bounded
however large the iteration) and hands results back in completion order via
``ray.wait``.

Fault tolerance is layered and explicit:
  1. Ray restarts a dead actor up to ``max_restarts`` times and retries the
     task that was running on it up to ``max_task_retries`` times (both set
     on the actor class here, never left to Ray's defaults);
  2. if Ray gives up, the evaluator replaces the actor with a fresh one and
     resubmits the batch, up to ``resubmits`` times;
  3. after that the batch comes back FAILED with the reason, so the run goes on.
"""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from collections.abc import Hashable, Iterable, Iterator
from typing import Any

import numpy as np
import ray
from pydantic import TypeAdapter
from ray.exceptions import GetTimeoutError, RayActorError, RayError, RayTaskError

from contract.threads import set_numba_threads
from workers.evaluator import BatchResult, Evaluator, worker_label
from workers.objectives import build_objective, evaluate_safely, failed_batch
from workers.specs import ObjectiveSpec

log = logging.getLogger(__name__)

_SPEC = TypeAdapter(ObjectiveSpec)


class SimWorker:
    """The body of one Ray actor: a built, warmed objective.

    Args:
        spec_json: the objective spec as JSON (validated again here).
        name: the worker's name in results, e.g. ``"w0"``.
        threads: numba threads this actor may use (its CPU reservation).
    """

    def __init__(self, spec_json: str, name: str, threads: int = 1) -> None:
        set_numba_threads(threads)
        t0 = time.perf_counter()
        self.objective = build_objective(_SPEC.validate_json(spec_json))
        evaluate_safely(self.objective, np.zeros((1, self.objective.dim)))
        self.warm_s = time.perf_counter() - t0
        self.label = worker_label(name)

    def info(self) -> dict[str, Any]:
        """Who and where this actor is; also a readiness probe."""
        return {
            "label": self.label,
            "pid": os.getpid(),
            "node": ray.get_runtime_context().get_node_id(),
            "warm_s": self.warm_s,
            "dim": self.objective.dim,
        }

    def evaluate(self, controls: np.ndarray) -> tuple[Any, str, float]:
        """(EvaluationBatch, worker label, wall time [s]) for (B, d) controls."""
        t0 = time.perf_counter()
        result = evaluate_safely(self.objective, controls)
        return result, self.label, time.perf_counter() - t0


def ensure_ray(address: str | None = None, local_num_cpus: int | None = None) -> bool:
    """Connect to Ray; return True when this call started it (and so must stop it).

    ``address=None`` starts a private in-process Ray with ``local_num_cpus``
    CPUs (default: all). It passes ``address="local"`` explicitly: a bare
    ``ray.init()`` would silently join whatever cluster ``ray start`` last
    created on this machine.
    """
    if ray.is_initialized():
        return False
    common = {"include_dashboard": False, "log_to_driver": False}
    if address is None:
        ray.init(address="local", num_cpus=local_num_cpus or os.cpu_count(), **common)
    else:
        ray.init(address=address, **common)
    return True


class RayEvaluator(Evaluator):
    """A pool of :class:`SimWorker` actors.

    Args:
        objective: what to evaluate (each actor builds it).
        num_workers: actors; None = as many as the cluster's CPUs allow.
        address: None (start Ray in-process), ``"auto"`` or ``"HOST:PORT"``;
            ignored when Ray is already initialised in this process.
        local_num_cpus: CPUs of an in-process Ray (None = all).
        cpus_per_worker: CPUs reserved per actor (also its numba threads).
        max_in_flight: tasks queued per actor at once.
        max_restarts, max_task_retries: Ray's actor fault tolerance.
        resubmits: our resubmissions of a batch after Ray gave up.
        start_timeout_s: how long to wait for all actors to be built and warm,
            and for a replacement actor to answer its first call [s].
        task_timeout_s: an actor busy with one task for longer than this [s]
            is taken as hung: it is killed and replaced, and its tasks are
            resubmitted like those of a lost worker (None = wait for ever).
            A replacement's clock starts when it has started (answered
            ``info``), so its start-up, bounded by ``start_timeout_s``, is
            not counted against a task.
    """

    def __init__(
        self,
        objective: ObjectiveSpec,
        num_workers: int | None = None,
        address: str | None = None,
        local_num_cpus: int | None = None,
        cpus_per_worker: float = 1.0,
        max_in_flight: int = 2,
        max_restarts: int = 3,
        max_task_retries: int = 3,
        resubmits: int = 2,
        start_timeout_s: float = 600.0,
        task_timeout_s: float | None = None,
    ) -> None:
        if task_timeout_s is not None and not task_timeout_s > 0:
            raise ValueError(f"task_timeout_s must be > 0 or None, got {task_timeout_s}")
        self.task_timeout_s = task_timeout_s
        self.start_timeout_s = start_timeout_s
        if max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
        self._owns_ray = ensure_ray(address, local_num_cpus)
        try:
            cluster_cpus = float(ray.cluster_resources().get("CPU", 1.0))
            self.num_workers = num_workers or max(1, int(cluster_cpus // cpus_per_worker))
            self._spec_json = _SPEC.dump_json(objective).decode()
            self._actor_cls = ray.remote(SimWorker).options(
                num_cpus=cpus_per_worker,
                max_restarts=max_restarts,
                max_task_retries=max_task_retries,
            )
            self._threads = max(1, int(cpus_per_worker))
            self.max_in_flight = max_in_flight
            self.resubmits = resubmits
            self._spawned = 0
            # replacements not yet started: slot -> (their info() ref, when
            # sent); the hang clock of such a slot starts when the ref completes
            self._starting: dict[int, tuple[Any, float]] = {}
            self._actors = [self._spawn() for _ in range(self.num_workers)]
            try:
                infos = ray.get([a.info.remote() for a in self._actors], timeout=start_timeout_s)
            except GetTimeoutError:
                raise RuntimeError(
                    f"{self.num_workers} simulation workers with {cpus_per_worker} CPU each did "
                    f"not start within {start_timeout_s:.0f} s; the cluster offers "
                    f"{cluster_cpus:g} CPUs"
                ) from None
            except RayActorError as err:
                raise RuntimeError(f"a simulation worker failed to start: {err}") from err
            self.dim = int(infos[0]["dim"])
            self.worker_info = infos
        except BaseException:
            self.close()
            raise

    def _spawn(self) -> Any:
        name = f"w{self._spawned}"
        self._spawned += 1
        return self._actor_cls.remote(self._spec_json, name, self._threads)

    def worker_pids(self) -> list[int]:
        """PIDs of the current actors (for monitoring and fault-injection tests)."""
        return [info["pid"] for info in ray.get([a.info.remote() for a in self._actors])]

    def map_batches(self, batches: Iterable[tuple[Hashable, np.ndarray]]) -> Iterator[BatchResult]:
        source = iter(batches)
        retry: deque[tuple[Hashable, np.ndarray, int]] = deque()
        # ref -> (key, controls, attempts, slot, the actor handle it was sent to)
        inflight: dict[Any, tuple[Hashable, np.ndarray, int, int, Any]] = {}
        load = [0] * len(self._actors)
        # when each actor's current task started (its previous one finished or
        # the task was sent to an idle actor): the hang clock
        busy_since = [0.0] * len(self._actors)
        # how often the hang bounds are checked: a quarter of the task bound, at
        # most 1 s; with no task bound only while a replacement is starting
        check_s = 1.0 if self.task_timeout_s is None else min(1.0, self.task_timeout_s / 4)
        last_check = time.monotonic()
        exhausted = False

        def next_item() -> tuple[Hashable, np.ndarray, int] | None:
            nonlocal exhausted
            if retry:
                return retry.popleft()
            if exhausted:
                return None
            try:
                key, controls = next(source)
            except StopIteration:
                exhausted = True
                return None
            return key, np.ascontiguousarray(controls, dtype=np.float64), 1

        while True:
            while min(load) < self.max_in_flight:
                item = next_item()
                if item is None:
                    break
                # the least loaded actor; of equals, one that has started
                slot = min(range(len(load)), key=lambda k: (load[k], k in self._starting))
                actor = self._actors[slot]
                ref = actor.evaluate.remote(item[1])
                inflight[ref] = (*item, slot, actor)
                if load[slot] == 0:
                    busy_since[slot] = time.monotonic()
                load[slot] += 1
            if not inflight:
                return
            started = {ref: slot for slot, (ref, _) in self._starting.items()}
            bounded = self.task_timeout_s is not None or started
            ready, _ = ray.wait([*inflight, *started], num_returns=1,
                                timeout=check_s if bounded else None)
            now = time.monotonic()
            answered = bool(ready) and ready[0] in started
            if answered:
                # a replacement answered: its tasks' clock starts now (if it
                # died instead, its tasks fail below like any lost worker's)
                slot = started[ready[0]]
                del self._starting[slot]
                busy_since[slot] = now
            if bounded and (not ready or now - last_check >= check_s):
                # checked on a clock, not only when a poll finds nothing ready:
                # a steady stream of results must not hide a hung actor
                last_check = now
                for hung in self._past_bounds(load, busy_since, now):
                    # its tasks now fail with RayActorError and are resubmitted below
                    self._replace(hung)
                    busy_since[hung] = now
            if not ready or answered:
                continue
            (ref,) = ready
            key, controls, attempts, slot, actor = inflight.pop(ref)
            load[slot] -= 1
            busy_since[slot] = time.monotonic()
            try:
                result, label, wall_s = ray.get(ref)
            except RayError as err:
                # Infrastructure, never the objective (evaluate_safely turns an
                # objective's exception into FAILED rows inside the worker):
                # a dead or killed actor (RayActorError), a lost object, a dead
                # node, an out-of-memory kill, a crashed task (RayTaskError).
                if isinstance(err, RayActorError) and self._actors[slot] is actor:
                    # Ray has used up its restarts/retries for this actor: replace
                    # it, once - the other tasks it held fail too and must not
                    # replace the replacement.
                    log.warning("worker %d lost (%s); replacing it", slot, type(err).__name__)
                    self._replace(slot)
                if attempts <= self.resubmits:
                    retry.append((key, controls, attempts + 1))
                    continue
                what = err.cause if isinstance(err, RayTaskError) else err
                yield BatchResult(
                    key,
                    failed_batch(len(controls), f"infrastructure: {type(what).__name__}: {what}"),
                    "lost",
                    0.0,
                    attempts,
                    infrastructure=True,
                )
                continue
            yield BatchResult(key, result, label, wall_s, attempts)

    def _past_bounds(self, load: list[int], busy_since: list[float], now: float) -> list[int]:
        """Slots holding tasks past their bound: ``start_timeout_s`` from a
        replacement's creation until it answers, then ``task_timeout_s``."""
        out = []
        for slot in range(len(self._actors)):
            if not load[slot]:
                continue
            if slot in self._starting:
                since, limit = self._starting[slot][1], self.start_timeout_s
                what = "start_timeout_s"
            elif self.task_timeout_s is not None:
                since, limit, what = busy_since[slot], self.task_timeout_s, "task_timeout_s"
            else:
                continue
            if now - since > limit:
                log.warning("worker %d busy for %.0f s (> %s %.0f): replacing it",
                            slot, now - since, what, limit)
                out.append(slot)
        return out

    def _replace(self, slot: int) -> None:
        try:
            ray.kill(self._actors[slot], no_restart=True)
        except Exception:  # noqa: BLE001 - the actor may already be gone
            pass
        self._actors[slot] = self._spawn()
        # an actor runs its calls in the order sent: this one answers before any task
        self._starting[slot] = (self._actors[slot].info.remote(), time.monotonic())

    def close(self) -> None:
        for actor in getattr(self, "_actors", []):
            try:
                ray.kill(actor, no_restart=True)
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        self._actors = []
        getattr(self, "_starting", {}).clear()
        if getattr(self, "_owns_ray", False) and ray.is_initialized():
            ray.shutdown()
            self._owns_ray = False
