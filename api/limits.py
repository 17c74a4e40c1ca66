"""Per-key queue limits, the bounded wait for a model's lock, and the pools.

Samples and edits run one at a time per model (:class:`FairLock`); evaluation
jobs queue in :class:`api.service.JobManager`; trajectories take one of the
``eval_workers`` simulator slots (:class:`KeyRoundRobin`: waiters served one
key at a time in rotation, :mod:`api.trajectories`). Without a bound per key, one client's requests
filled the shared queue and every other key waited behind them (or got 429).
Here:

* :class:`KeyQueues` counts the samples, edits, trajectories and best-controls
  reads each key has in progress (waiting or running); a key at its limit
  (``max_pending_samples_per_key``, ``max_pending_edits_per_key``,
  ``max_pending_trajectories_per_key``,
  ``max_pending_best_controls_per_key``) gets 429 with ``Retry-After``, and the
  other keys are unaffected. Evaluation jobs are counted the same way by the
  job manager (``max_pending_jobs_per_key``);
* a request waits at most ``model_lock_wait_s`` for the model
  (:meth:`api.service.ServedModel.locked`), then gets 503 with
  ``Retry-After``: the queue in front of it was at least that long. One
  whose client closes its connection while it waits for the model or a
  simulator slot (:func:`client_gone`) leaves the line within
  :data:`CANCEL_POLL_S`, and nothing is run for it;
* :func:`run_model_work` and :func:`run_pooled` run the work in a thread of a
  pool of its own (one for the model's work, one for trajectories, one for
  best controls), with a
  thread for every request that can be admitted, so neither the event loop
  (health, readiness) nor the request thread pool that the other routes
  share waits for the model or the simulator. The response is serialised in
  that thread too: FastAPI validates an ``async`` route's returned model and
  encodes it on the event loop, which for 256 samples is tens of
  milliseconds and for a 2 MB trajectory answer about 80.

Keys are counted by a digest, never kept as they are.
"""

from __future__ import annotations

import asyncio
import hashlib
import math
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import Literal

import anyio.to_thread
from anyio import CapacityLimiter
from fastapi import Request
from fastapi.responses import Response
from pydantic import BaseModel

from api.errors import KeyOverLimit
from api.settings import ApiSettings

Kind = Literal["samples", "edits", "evaluations", "trajectories", "best_controls"]
#: most threads of one pool (keys x per-key limit beyond this wait for a thread)
MAX_POOL_THREADS = 256


def key_id(key: str | None) -> str:
    """The bucket of a key: a short digest (a key is never stored as it is)."""
    return hashlib.sha256((key or "").encode()).hexdigest()[:16]


class _HandOver(ABC):
    """Permits handed to waiters one at a time, with a timeout and a way out.

    The waiting and leaving that :class:`FairSemaphore` and
    :class:`KeyRoundRobin` share; a subclass keeps the waiters' lines
    (``_join``, ``_remove``) and picks who is next (``_next``), under
    ``_mutex``. A release hands the permit to the next waiter and wakes only
    that one: with a condition variable and ``notify_all``, every release
    woke all 60 waiting threads of a deep queue, which then fought the event
    loop for the GIL."""

    def __init__(self, permits: int) -> None:
        if permits < 1:
            raise ValueError(f"permits must be >= 1, got {permits}")
        self.permits = permits
        self._mutex = threading.Lock()
        self._free = permits

    @abstractmethod
    def _anyone_waiting(self) -> bool:
        """Whether any waiter is in any line."""

    @abstractmethod
    def _join(self, line: str | None, handed: threading.Event) -> None:
        """Put ``handed`` at the end of ``line``."""

    @abstractmethod
    def _remove(self, line: str | None, handed: threading.Event) -> None:
        """Take ``handed`` out of ``line`` (it gave up)."""

    @abstractmethod
    def _next(self) -> threading.Event | None:
        """The waiter to hand a released permit to (out of its line), or None."""

    def _take(self, line: str | None, blocking: bool, timeout: float | None,
              cancelled: Callable[[], bool] | None) -> bool:
        """Take a permit, waiting in ``line``; False if none came within
        ``timeout`` (None or < 0: no bound) or once ``cancelled()`` is true
        (checked every :data:`CANCEL_POLL_S` while waiting), the waiter then
        leaving its line and passing on a permit handed to it meanwhile. A
        waiter already cancelled gets none, even when one is free."""
        if cancelled is not None and cancelled():
            return False
        with self._mutex:
            if self._free and not self._anyone_waiting():
                self._free -= 1
                return True
            if not blocking:
                return False
            handed = threading.Event()
            self._join(line, handed)
        try:
            _wait(handed, None if timeout is None or timeout < 0 else timeout, cancelled)
            gave_up = cancelled is not None and cancelled()
        except BaseException:
            # interrupted (``cancelled()`` raised, KeyboardInterrupt, ...): leave
            # the line, or pass on a permit handed over meanwhile, so none is lost
            if self._leave(line, handed):
                self.release()
            raise
        got = self._leave(line, handed)
        if got and gave_up:  # handed over just as the waiter gave up: pass it on
            self.release()
            return False
        return got

    def _leave(self, line: str | None, handed: threading.Event) -> bool:
        """Whether the permit was handed to ``handed``; if not, it leaves its line."""
        with self._mutex:
            if handed.is_set():  # handed over (perhaps just as the wait timed out)
                return True
            self._remove(line, handed)
            return False

    def release(self) -> None:
        with self._mutex:
            if self._free >= self.permits:
                raise RuntimeError(f"release of an unheld {type(self).__name__}")
            handed = self._next()
            if handed is None:
                self._free += 1
            else:
                handed.set()  # the permit passes on, still taken

    def locked(self) -> bool:
        """Whether no permit is free."""
        return self._free == 0


class FairSemaphore(_HandOver):
    """A semaphore of ``permits`` whose waiters get a permit in arrival order,
    with a timeout and a way out (``cancelled``).

    ``threading.Semaphore`` lets a newly arriving thread take a permit that a
    release meant for a waiter, so with a bounded wait an early request could
    time out while later ones went first. A release hands the permit to the
    first waiter and wakes only that one (:class:`_HandOver`)."""

    def __init__(self, permits: int = 1) -> None:
        super().__init__(permits)
        self._waiting: deque[threading.Event] = deque()

    def acquire(self, blocking: bool = True, timeout: float | None = -1,
                cancelled: Callable[[], bool] | None = None) -> bool:
        """Take a permit; False if none came within ``timeout`` or once
        ``cancelled()`` is true (checked every :data:`CANCEL_POLL_S` while
        waiting), the waiter then leaving the line (a permit handed to it
        just then passes on to the next)."""
        return self._take(None, blocking, timeout, cancelled)

    def _anyone_waiting(self) -> bool:
        return bool(self._waiting)

    def _join(self, line: str | None, handed: threading.Event) -> None:
        self._waiting.append(handed)

    def _remove(self, line: str | None, handed: threading.Event) -> None:
        self._waiting.remove(handed)

    def _next(self) -> threading.Event | None:
        return self._waiting.popleft() if self._waiting else None

    def __enter__(self) -> FairSemaphore:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class KeyRoundRobin(_HandOver):
    """``permits`` slots shared by all keys, whose waiters are served one key at
    a time in rotation (each key's own waiters in arrival order), with a
    timeout and a way out (``cancelled``).

    With one queue in arrival order (:class:`FairSemaphore`), a key keeping
    its limit of requests in flight (re-sending each as it was answered) had
    all of them in front of every other key's request: at 4 per key and
    7 s per request another key waited over 20 s and got 429 every time.
    Here a release hands the slot to the first waiter of the next key in
    turn, and a key that still has waiters goes to the back of the turn, so
    a request waits for at most one request of each other key that is
    waiting (plus those already running), whatever their per-key limits."""

    def __init__(self, permits: int = 1) -> None:
        super().__init__(permits)
        self._waiting: dict[str, deque[threading.Event]] = {}
        self._turn: deque[str] = deque()  # the keys with waiters, next first

    def acquire(self, key: str | None, blocking: bool = True,
                timeout: float | None = -1,
                cancelled: Callable[[], bool] | None = None) -> bool:
        """Take a slot; False if none came within ``timeout`` or once
        ``cancelled()`` is true (checked every :data:`CANCEL_POLL_S` while
        waiting), the waiter then leaving its line (a slot handed to it just
        then passes on to the next)."""
        return self._take(key_id(key), blocking, timeout, cancelled)

    def _anyone_waiting(self) -> bool:
        return bool(self._turn)

    def _join(self, line: str | None, handed: threading.Event) -> None:
        if line not in self._waiting:
            self._waiting[line] = deque()
            self._turn.append(line)
        self._waiting[line].append(handed)

    def _remove(self, line: str | None, handed: threading.Event) -> None:
        waiters = self._waiting[line]
        waiters.remove(handed)
        if not waiters:
            del self._waiting[line]
            self._turn.remove(line)

    def _next(self) -> threading.Event | None:
        if not self._turn:
            return None
        bucket = self._turn.popleft()
        waiters = self._waiting[bucket]
        handed = waiters.popleft()
        if waiters:
            self._turn.append(bucket)
        else:
            del self._waiting[bucket]
        return handed

    def waiting(self) -> int:
        """Requests waiting for a slot, all keys together."""
        with self._mutex:
            return sum(len(line) for line in self._waiting.values())


#: how often a waiter for the model or a simulator slot checks whether its
#: client has gone [s]
CANCEL_POLL_S = 0.05


def _wait(event: threading.Event, timeout: float | None,
          cancelled: Callable[[], bool] | None) -> None:
    """Wait for ``event`` at most ``timeout`` [s] (None: no bound), and no longer
    once ``cancelled()`` is true."""
    if cancelled is None:
        event.wait(timeout)
        return
    deadline = None if timeout is None else time.monotonic() + timeout
    while not cancelled():
        left = CANCEL_POLL_S if deadline is None else min(CANCEL_POLL_S,
                                                          deadline - time.monotonic())
        if left <= 0 or event.wait(left):
            return


class FairLock(FairSemaphore):
    """A lock whose waiters get it in arrival order, with a timeout (a
    :class:`FairSemaphore` of one permit)."""

    def __init__(self) -> None:
        super().__init__(1)


class KeyQueues:
    """Samples, edits and trajectories in progress per key, bounded per key, and
    the thread pools they run in (see the module)."""

    def __init__(self, settings: ApiSettings) -> None:
        self.limits: dict[str, int] = {
            "samples": settings.max_pending_samples_per_key,
            "edits": settings.max_pending_edits_per_key,
            "trajectories": settings.max_pending_trajectories_per_key,
            "best_controls": settings.max_pending_best_controls_per_key,
        }
        self.lock_wait_s = settings.model_lock_wait_s
        self._counts: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()
        # as many threads as requests can be admitted (keys x per-key limits),
        # so that an admitted request never waits for a thread; its wait for
        # the model (or a simulator slot) is the bounded one
        keys = len(settings.accepted_keys())
        admitted = keys * (self.limits["samples"] + self.limits["edits"])
        self.limiter = CapacityLimiter(max(1, min(admitted, MAX_POOL_THREADS)))
        self.trajectory_limiter = CapacityLimiter(
            max(1, min(keys * self.limits["trajectories"], MAX_POOL_THREADS))
        )
        self.best_controls_limiter = CapacityLimiter(
            max(1, min(keys * self.limits["best_controls"], MAX_POOL_THREADS))
        )

    def pool(self, kind: str) -> CapacityLimiter:
        """The thread pool ``kind``'s work runs in."""
        if kind == "trajectories":
            return self.trajectory_limiter
        if kind == "best_controls":
            return self.best_controls_limiter
        return self.limiter

    def in_progress(self, kind: str, key: str | None) -> int:
        with self._lock:
            return self._counts.get((kind, key_id(key)), 0)

    @contextmanager
    def slot(self, kind: str, key: str | None) -> Iterator[None]:
        """Hold one of ``key``'s ``kind`` slots; :class:`KeyOverLimit` (429) if none is free."""
        bucket = (kind, key_id(key))
        limit = self.limits[kind]
        with self._lock:
            n = self._counts.get(bucket, 0)
            if n >= limit:
                raise KeyOverLimit(
                    f"this key has {n} {kind} requests in progress, its limit "
                    f"(DUO_API_MAX_PENDING_{kind.upper()}_PER_KEY); retry when one has answered",
                    retry_after=2,
                )
            self._counts[bucket] = n + 1
        try:
            yield
        finally:
            with self._lock:
                left = self._counts[bucket] - 1
                if left:
                    self._counts[bucket] = left
                else:
                    del self._counts[bucket]


@asynccontextmanager
async def client_gone(request: Request) -> AsyncIterator[threading.Event]:
    """An event set once the client of ``request`` has closed its connection
    (uvicorn's ``http.disconnect``), for work waiting in a thread to give up;
    the body must have been read already (the route's model has been)."""
    gone = threading.Event()

    async def watch() -> None:
        while (await request.receive())["type"] != "http.disconnect":
            pass
        gone.set()

    task = asyncio.get_running_loop().create_task(watch())
    try:
        yield gone
    finally:
        task.cancel()


def retry_after_s(wait_s: float) -> int:
    """``Retry-After`` for a request that waited ``wait_s`` for the model in vain:
    the queue in front of it was at least that long (1..60 s)."""
    return max(1, min(60, math.ceil(wait_s)))


async def run_pooled(
    queues: KeyQueues, kind: Kind, key: str | None, work: Callable[[], BaseModel]
) -> Response:
    """Run ``work()`` in ``kind``'s pool while ``key`` holds a ``kind`` slot
    (:class:`KeyOverLimit`, 429, if it has none free); answer its result as
    JSON, serialised in that thread."""
    with queues.slot(kind, key):

        def call() -> bytes:
            return work().model_dump_json().encode()

        body = await anyio.to_thread.run_sync(call, limiter=queues.pool(kind))
    return Response(body, media_type="application/json")


async def run_model_work(
    queues: KeyQueues,
    kind: Kind,
    key: str | None,
    request: Request,
    work: Callable[[float, Callable[[], bool]], BaseModel],
) -> Response:
    """:func:`run_pooled` of ``work(deadline, gone)``, ``deadline`` being the
    ``time.monotonic()`` by which it must hold the model's lock
    (``model_lock_wait_s`` after the request was admitted) and ``gone()``
    true once the client of ``request`` has closed its connection
    (:func:`client_gone`): a request still waiting for the lock then leaves
    the line and the model does nothing for it."""
    deadline = time.monotonic() + queues.lock_wait_s
    async with client_gone(request) as gone:
        return await run_pooled(queues, kind, key, lambda: work(deadline, gone.is_set))
