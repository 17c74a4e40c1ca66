"""``POST /v1/trajectories`` cannot starve the server: over real HTTP (the app
under uvicorn, ``api.server.serve_in_thread``) with the in-process fakes and a
stand-in for the simulation that blocks until the test lets it go, so what is
in progress is known exactly. Each test notes the broken variant it was run
against and failed on.
"""

from __future__ import annotations

import json
import socket
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import ClassVar

import httpx
import numpy as np
import pytest
from api_fakes import KEY, fake_services
from pydantic import model_serializer
from support.polling import wait_for

from api import schemas
from api import trajectories as traj_module
from api.app import create_app
from api.server import serve_in_thread
from api.settings import ApiSettings

pytestmark = pytest.mark.timeout(150)

OTHER = "another-trajectory-key-9876"
PROBLEM = "application/problem+json"
#: threads of Starlette's shared request pool (anyio's default thread limiter)
SHARED_POOL = 40
#: key A's concurrent requests: more than the shared pool has threads (before
#: this pool of their own, 45 requests of one key held ``/v1/models`` for 17.5 s)
N_REQUESTS = SHARED_POOL + 5
PER_KEY = 2
BODY = {"controls": [[0.0] * 216], "sim_preset": "fast", "max_frames": 2}


def _answer(**changes) -> schemas.TrajectoryResponse:
    fields = dict(
        run=None, sim_preset="fast", direction_deg=0.0, modifiers=schemas.Modifiers(),
        lam=0.5, units="body", cost=0.67, frames=2, t_s=[0.0, 1.0], cycle_time_s=1.0,
        n_nodes=2, channels=["c"] * 9, sucker_nodes=[[0, 1], [1, 2]], body_radius_m=0.1,
        contacts_note="", wall_s=0.0, trajectories=[],
    )
    fields.update(changes)
    return schemas.TrajectoryResponse(**fields)


class Gate:
    """Stands in for :func:`api.trajectories.trajectories`: key A's calls block
    until ``release`` (counted in ``started``), other keys' answer at once."""

    def __init__(self) -> None:
        self.released = threading.Event()
        self.started = 0
        self._lock = threading.Lock()

    def __call__(self, settings, model, req, key, gone=None):
        if key == KEY:
            with self._lock:
                self.started += 1
            assert self.released.wait(90)
        return _answer()


def _raw(url: str, method: str, path: str, key: str | None = None,
         body: dict | None = None) -> tuple[int | str, float]:
    """(status or "timeout", seconds) of one request on a new connection, on a
    raw socket: httpx's keep-alive connections add a 40 ms delayed-ACK stall to
    every loopback request here, and a new ``httpx`` client costs 25 ms."""
    host, _, port = url.removeprefix("http://").partition(":")
    data = json.dumps(body).encode() if body is not None else b""
    head = f"{method} {path} HTTP/1.1\r\nHost: t\r\nConnection: close\r\n"
    if key is not None:
        head += f"X-API-Key: {key}\r\n"
    if body is not None:
        head += f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n"
    t0 = time.monotonic()
    try:
        with socket.create_connection((host, int(port)), timeout=2.0) as sock:
            sock.sendall(head.encode() + b"\r\n" + data)
            answer = b""
            while chunk := sock.recv(65536):
                answer += chunk
    except TimeoutError:
        return "timeout", time.monotonic() - t0
    return int(answer.split(b" ", 2)[1]), time.monotonic() - t0


@pytest.fixture
def server(monkeypatch):
    """(base URL, gate, key queues) of the app with two keys and at most
    ``PER_KEY`` trajectories per key: its trajectory pool has 2 x 2 threads."""
    gate = Gate()
    monkeypatch.setattr(traj_module, "trajectories", gate)
    settings = ApiSettings(api_keys=(KEY, OTHER), max_pending_trajectories_per_key=PER_KEY)
    services = fake_services(settings)
    app = create_app(settings, services)
    try:
        with serve_in_thread(app) as url:
            yield url, gate, app.state.key_queues
    finally:
        gate.released.set()
        services.jobs.shutdown()


def test_one_keys_trajectories_leave_health_and_other_keys_fast(server):
    """Key A sends 45 trajectory requests at once, more than the 40 threads of
    Starlette's shared pool: 2 (its limit) are admitted and held in the
    simulation, the other 43 get 429 with ``Retry-After: 2`` at once. While
    A's two are held, ``/v1/health``, ``/v1/models`` (no key), key B's
    ``/v1/best-controls`` and B's own trajectory each answer 200, every probe
    under 250 ms and their median under 100 ms (alone: 2-5 ms); then A's two
    answer 200.

    The trajectory pool has keys x per-key limit = 4 threads, so A's 2 never
    wait for a thread and B's request finds one free.

    Failed on two broken variants: (a) the code before this change (a
    synchronous route in Starlette's shared pool, no per-key limit): no 429,
    40 of A's requests held the shared pool's 40 threads (5 more waited for
    one), and ``/v1/models``, B's best controls and B's trajectory got no
    answer within their 2 s socket timeout (health, on the event loop, stayed
    fast); (b) the per-key check switched off (``KeyQueues.slot`` admitting
    every request): no 429, A's requests took all 4 threads of the trajectory
    pool and B's trajectory got no answer within 2 s."""
    url, gate, queues = server
    codes: list[httpx.Response] = []
    lock = threading.Lock()
    limits = httpx.Limits(max_connections=N_REQUESTS + 10, max_keepalive_connections=N_REQUESTS)
    with httpx.Client(base_url=url, headers={"X-API-Key": KEY}, timeout=90.0,
                      limits=limits) as a, ThreadPoolExecutor(N_REQUESTS) as pool:
        idle = [_raw(url, "GET", "/v1/health")[1] for _ in range(3)]

        def send() -> None:
            r = a.post("/v1/trajectories", json=BODY)
            with lock:
                codes.append(r)

        futures = [pool.submit(send) for _ in range(N_REQUESTS)]
        # the fix answers the 43 at once; a broken server is given 10 s, then probed
        wait_for(lambda: gate.started >= PER_KEY and len(codes) >= N_REQUESTS - PER_KEY, 10)
        started, in_progress = gate.started, queues.in_progress("trajectories", KEY)
        probes = {"health": [], "models": [], "best-controls": [], "trajectory": []}
        for _ in range(5):
            probes["health"].append(_raw(url, "GET", "/v1/health"))
            probes["models"].append(_raw(url, "GET", "/v1/models"))
            probes["best-controls"].append(_raw(url, "GET", "/v1/best-controls", OTHER))
            probes["trajectory"].append(_raw(url, "POST", "/v1/trajectories", OTHER, BODY))
        held = len(codes)
        gate.released.set()
        for f in futures:
            f.result(60)
    statuses = sorted(r.status_code for r in codes)
    over = [r for r in codes if r.status_code == 429]
    times = [t for p in probes.values() for _, t in p]
    print(f"A: {started} in the simulation, {in_progress} in progress, {held} answered while "
          f"held, answers {statuses.count(200)} x 200 + {len(over)} x 429; idle health "
          f"{min(idle) * 1000:.1f} ms; while held, median (slowest) per probe: "
          + ", ".join(f"{k} {statistics.median(t for _, t in v) * 1000:.1f} "
                      f"({max(t for _, t in v) * 1000:.1f}) ms" for k, v in probes.items()))
    assert {k: [c for c, _ in v] for k, v in probes.items()} == {k: [200] * 5 for k in probes}
    assert max(times) < 0.250 and statistics.median(times) < 0.100
    assert started == PER_KEY and in_progress == PER_KEY
    assert statuses == [200] * PER_KEY + [429] * (N_REQUESTS - PER_KEY)
    assert all(r.headers["retry-after"] == "2" and r.headers["content-type"] == PROBLEM
               for r in over)
    assert "trajectories requests in progress" in over[0].json()["detail"]
    assert queues.in_progress("trajectories", KEY) == 0


class RecordingAnswer(schemas.TrajectoryResponse):
    """A trajectory answer that notes the thread it is serialised in."""

    threads: ClassVar[list[str]] = []

    @model_serializer(mode="wrap")
    def _record(self, handler):
        RecordingAnswer.threads.append(threading.current_thread().name)
        return handler(self)


def test_the_trajectory_answer_is_serialised_off_the_event_loop(monkeypatch):
    """The answer is serialised (once) in a thread of the trajectory pool, not
    in the server's event-loop thread (``serve_in_thread`` runs uvicorn's loop
    in the thread named ``uvicorn``), and arrives whole. A 2 MB answer costs
    FastAPI about 80 ms of encoding on the event loop (measured, see
    docs/api.md), during which nothing else is answered.

    Failed on two broken variants: (a) the route returning the model for
    FastAPI to serialise (``return trajectories.trajectories(...)`` from an
    ``async`` route): FastAPI encodes it with its own serializer on the loop,
    so this answer's serializer never ran; (b) the answer serialised in the
    ``async`` route itself (``Response(answer.model_dump_json())`` after the
    pool's work): it ran in the ``uvicorn`` thread."""
    RecordingAnswer.threads = []

    def work(settings, model, req, key, gone=None):
        fields = _answer().model_dump()
        fields["modifiers"] = schemas.Modifiers()
        return RecordingAnswer(**fields)

    monkeypatch.setattr(traj_module, "trajectories", work)
    settings = ApiSettings(api_keys=(KEY,))
    services = fake_services(settings)
    try:
        with serve_in_thread(create_app(settings, services)) as url:
            r = httpx.post(f"{url}/v1/trajectories", json=BODY, headers={"X-API-Key": KEY},
                           timeout=30)
    finally:
        services.jobs.shutdown()
    assert r.status_code == 200, r.text
    assert r.json() == _answer().model_dump(mode="json")
    assert len(RecordingAnswer.threads) == 1, RecordingAnswer.threads
    assert RecordingAnswer.threads[0] != "uvicorn", RecordingAnswer.threads


def test_the_simulator_slots_are_handed_out_in_arrival_order():
    """Two permits, both taken, four waiters: each release hands a permit to
    the longest waiter (a newcomer cannot take it: ``acquire(blocking=False)``
    fails while anyone waits); a waiter whose timeout passes leaves the line;
    releasing a free permit is an error.

    Failed with the release handing the permit to the newest waiter
    (``self._waiting.pop()``): the waiters came out as [3, 2, 1, 0]."""
    from api.limits import FairSemaphore

    slots, order = FairSemaphore(2), []
    assert slots.acquire() and slots.acquire() and slots.locked()
    waiters = []
    for i in range(4):
        def take(i=i):
            assert slots.acquire(timeout=30)
            order.append(i)
        t = threading.Thread(target=take)
        t.start()
        waiters.append(t)
        assert wait_for(lambda n=i + 1: len(slots._waiting) == n, 10)
    for i in range(4):
        assert not slots.acquire(blocking=False)
        slots.release()
        assert wait_for(lambda n=i + 1: len(order) == n, 10)
    for t in waiters:
        t.join(10)
    assert order == [0, 1, 2, 3]
    t0 = time.monotonic()
    assert not slots.acquire(timeout=0.05) and time.monotonic() - t0 >= 0.05
    assert not slots._waiting
    for _ in range(2):
        slots.release()
    assert not slots.locked()
    with pytest.raises(RuntimeError, match="unheld"):
        slots.release()


#: the stand-in simulation's time per request [s] (M1 test)
SIM_S = 0.5
#: key A's requests in flight in that test (its per-key limit there)
A_IN_FLIGHT = 6


def _fake_results(u, u_rec, preset, mods):
    """Sleep :data:`SIM_S`, then answer (recorded, canonical, boundary) results
    of the shapes the simulator gives (all zeros, every run ok)."""
    from types import SimpleNamespace

    from sim.octopus import get_preset

    time.sleep(SIM_S)
    n, nodes, frames = len(u), get_preset(preset).n_elements + 1, 3
    res = SimpleNamespace(
        ok=np.ones(n, bool), reasons=("",) * n, dx_m=np.zeros(n), dy_m=np.zeros(n),
        dphi_rad=np.zeros(n),
        frames={"t_s": np.arange(frames) / 30.0, "arms": np.zeros((n, frames, 8, 3, nodes)),
                "body": np.zeros((n, frames, 6)), "activation": np.zeros((n, frames, 8, 9))},
    )
    return res, res, res


def test_a_key_keeping_its_limit_in_flight_does_not_starve_another(monkeypatch):
    """Key A keeps 6 trajectory requests in flight (its per-key limit here;
    each re-sent as soon as it is answered), every simulation takes 0.5 s (a
    sleep standing in for it, behind the real route, pool, per-key limit and
    simulator slot; no request waits long enough to time out). Key B's three
    requests, one after another, each answer 200 within 3 x 0.5 s + 0.75 s of
    slack: the bound is the running request, one of A's, then B's own,
    whatever A's limit; A's are all answered 200 too.

    Failed with the slot back to one queue in arrival order
    (``FairSemaphore``, ``slot.acquire(timeout=...)``): each of B's requests
    waited behind A's 5 waiting ones and took about 3 s (6 x 0.5 s)."""
    monkeypatch.setattr(traj_module, "_guarded_simulate", _fake_results)
    monkeypatch.setattr(traj_module, "BUSY_WAIT_S", 60.0)
    monkeypatch.setattr(traj_module, "_slots", {})
    settings = ApiSettings(api_keys=(KEY, OTHER), max_pending_trajectories_per_key=A_IN_FLIGHT)
    services = fake_services(settings)
    stop, a_codes, b = threading.Event(), [], []
    try:
        with serve_in_thread(create_app(settings, services)) as url:
            # warm-up (imports of the simulator's modules), not measured
            assert httpx.post(f"{url}/v1/trajectories", json=BODY, timeout=60,
                              headers={"X-API-Key": OTHER}).status_code == 200

            def keep_sending() -> None:
                with httpx.Client(base_url=url, headers={"X-API-Key": KEY},
                                  timeout=60) as c:
                    while not stop.is_set():
                        a_codes.append(c.post("/v1/trajectories", json=BODY).status_code)

            with ThreadPoolExecutor(A_IN_FLIGHT) as pool:
                futures = [pool.submit(keep_sending) for _ in range(A_IN_FLIGHT)]
                time.sleep(2 * SIM_S)  # A's six are in flight, five waiting
                with httpx.Client(base_url=url, headers={"X-API-Key": OTHER},
                                  timeout=60) as c:
                    for _ in range(3):
                        t0 = time.monotonic()
                        r = c.post("/v1/trajectories", json=BODY)
                        b.append((r.status_code, time.monotonic() - t0))
                stop.set()
                for f in futures:
                    f.result(60)
    finally:
        stop.set()
        services.jobs.shutdown()
    print(f"B: {[(c, round(t, 2)) for c, t in b]}; A: {a_codes.count(200)} x 200, "
          f"others {sorted(set(a_codes) - {200})}")
    assert [c for c, _ in b] == [200] * 3
    assert max(t for _, t in b) < 3 * SIM_S + 0.75
    assert a_codes and set(a_codes) == {200}


def test_a_served_models_own_preset_is_simulated_not_fast(monkeypatch):
    """A served model of an ``octopus-medium32`` objective (a preset the
    simulator knows, outside the request schema's four): its trajectories
    are simulated at medium32 and cost as medium32 (``eval_cost``); a preset
    the simulator does not know is 422; the 403 for ``paper`` names the
    presets a key without a paper key may ask for, medium40 included.

    Failed with the old fallback (a preset outside fast / medium / medium40 /
    paper replaced by ``fast``): the control was simulated at fast."""
    from types import SimpleNamespace

    from api.errors import Forbidden, InvalidRequest
    from api.service import eval_cost

    seen = []

    def fake(u, u_rec, preset, mods):
        seen.append(preset)
        return _fake_results(u, u_rec, preset, mods)

    monkeypatch.setattr(traj_module, "_guarded_simulate", fake)
    monkeypatch.setattr(time, "sleep", lambda s: None)

    def model(objective: str):
        return SimpleNamespace(run="m", spec=None,
                               sim_preset=lambda: objective.removeprefix("octopus-"))

    settings = ApiSettings(api_keys=(KEY,))
    req = schemas.TrajectoryRequest(controls=[[0.0] * 216], max_frames=2)
    answer = traj_module.trajectories(settings, model("octopus-medium32"), req, KEY)
    assert seen == ["medium32"] and answer.sim_preset == "medium32"
    assert answer.cost == pytest.approx(eval_cost(1, "medium32"))
    with pytest.raises(InvalidRequest, match="unknown simulator preset 'bogus'"):
        traj_module.trajectories(settings, model("octopus-bogus"), req, KEY)
    prod = ApiSettings(mode="production", api_keys=("k" * 16,))
    paper = schemas.TrajectoryRequest(controls=[[0.0] * 216], sim_preset="paper")
    with pytest.raises(Forbidden, match="fast, medium or medium40"):
        traj_module.trajectories(prod, None, paper, "k" * 16)


def test_a_trajectory_whose_client_left_while_queued_is_never_simulated(monkeypatch):
    """Over real HTTP with the real simulator (``fast``, one control, one
    simulator slot): request A is simulating (held at its start by the test),
    request B waits for the slot and its client closes the connection. B
    leaves the line within 0.5 s (measured 0.05-0.1 s) and is never
    simulated: once A is let go and answered, request C is simulated next,
    and the simulator saw A and C only.

    Failed on the code before this change (no watch for the client's
    disconnect): B stayed in the line until A ended, and was then simulated
    for nobody (A, B, C)."""
    real = traj_module._simulate
    seen: list[float] = []
    go = threading.Event()

    def spy(u, *args):
        seen.append(float(u[0, 0]))
        if len(seen) == 1:
            assert go.wait(60)
        return real(u, *args)

    monkeypatch.setattr(traj_module, "_simulate", spy)
    settings = ApiSettings(api_keys=(KEY, OTHER), eval_workers=1)
    slot = traj_module._slot(settings.eval_workers)
    services = fake_services(settings)

    def body(value: float) -> dict:
        return {**BODY, "controls": [[value] * 216]}

    try:
        with serve_in_thread(create_app(settings, services)) as url, \
                ThreadPoolExecutor(1) as pool:
            a = pool.submit(httpx.post, f"{url}/v1/trajectories", json=body(0.1),
                            headers={"X-API-Key": KEY}, timeout=120)
            assert wait_for(lambda: seen == [0.1], 30), seen
            host, _, port = url.removeprefix("http://").partition(":")
            data = json.dumps(body(0.2)).encode()
            with socket.create_connection((host, int(port))) as sock:
                sock.sendall(f"POST /v1/trajectories HTTP/1.1\r\nHost: t\r\nX-API-Key: "
                             f"{OTHER}\r\nContent-Type: application/json\r\nContent-Length: "
                             f"{len(data)}\r\n\r\n".encode() + data)
                assert wait_for(lambda: slot.waiting() == 1, 10)
            t0 = time.monotonic()
            left = wait_for(lambda: slot.waiting() == 0, 0.5)
            left_s = time.monotonic() - t0
            go.set()
            assert a.result(120).status_code == 200
            c = httpx.post(f"{url}/v1/trajectories", json=body(0.3),
                           headers={"X-API-Key": OTHER}, timeout=120)
    finally:
        go.set()
        services.jobs.shutdown()
    print(f"B left the line {left_s * 1000:.0f} ms after its client closed; simulated: {seen}")
    assert left, "B still waiting 0.5 s after its client closed"
    assert c.status_code == 200, c.text
    assert seen == [0.1, 0.3]
    assert slot.waiting() == 0 and not slot.locked()


class _Interrupted(BaseException):
    """What a KeyboardInterrupt or a cancelled thread raises: not an Exception."""


def test_an_interrupted_waiter_leaves_its_line_and_loses_no_slot(monkeypatch):
    """A waiter for a simulator slot interrupted while it waits (the wait
    raises a BaseException) leaves its line: the next release frees the slot.
    One interrupted just after the slot was handed to it passes the slot on:
    it is free again at once.

    Failed with the wait not guarded (the exception passing straight out of
    ``acquire``): the interrupted waiter stayed in line (``waiting() == 1``),
    where the next release would have handed it the slot, lost."""
    from api import limits

    slots = limits.KeyRoundRobin(1)
    assert slots.acquire("a")

    def interrupted(event, timeout, cancelled):
        raise _Interrupted

    monkeypatch.setattr(limits, "_wait", interrupted)
    with pytest.raises(_Interrupted):
        slots.acquire("b", timeout=5, cancelled=lambda: False)
    assert slots.waiting() == 0
    slots.release()
    assert slots.acquire("c", blocking=False)  # the slot is free: nobody in line took it

    def handed_then_interrupted(event, timeout, cancelled):
        threading.Thread(target=slots.release).start()
        assert event.wait(5)
        raise _Interrupted

    monkeypatch.setattr(limits, "_wait", handed_then_interrupted)
    with pytest.raises(_Interrupted):
        slots.acquire("b", timeout=5, cancelled=lambda: False)
    assert slots.waiting() == 0 and not slots.locked()
    assert slots.acquire("c", blocking=False)


def test_an_interrupted_wait_for_the_model_leaves_its_line(monkeypatch):
    """The same for :class:`api.limits.FairSemaphore` (the wait for the model):
    a waiter interrupted while it waits leaves the line, and one interrupted
    just after the permit was handed to it passes the permit on.

    Failed with the wait not guarded: the interrupted waiter stayed in line
    and took the next released permit with it (``acquire(blocking=False)``
    then failed for good)."""
    import types

    from api import limits

    lock = limits.FairSemaphore(1)
    assert lock.acquire()
    hand_over = {"on": False}

    class Interrupting(threading.Event):
        def wait(self, timeout=None):
            if hand_over["on"]:
                threading.Thread(target=lock.release).start()
                assert super().wait(5)
            raise _Interrupted

    monkeypatch.setattr(limits, "threading", types.SimpleNamespace(
        Event=Interrupting, Lock=threading.Lock))
    with pytest.raises(_Interrupted):
        lock.acquire(timeout=5)
    lock.release()
    assert lock.acquire(blocking=False)  # nobody in line took the permit
    hand_over["on"] = True
    with pytest.raises(_Interrupted):
        lock.acquire(timeout=5)
    assert not lock.locked() and lock.acquire(blocking=False)


def test_a_wait_for_the_model_whose_client_left_leaves_the_line():
    """:class:`api.limits.FairSemaphore` with ``cancelled`` (the wait for the
    model, whose client may leave): with the permit held, waiter B (whose
    client leaves) and then C queue; once B's ``cancelled()`` is true B's
    acquire answers False within 0.5 s and B is out of the line, and the
    next release hands the permit to C. A waiter handed the permit at the
    very moment it is cancelled (its ``cancelled()`` releases the permit,
    which goes to it, first in line, then answers True) answers False and
    passes the permit on to the next waiter.

    Failed with the permit handed at that moment kept (``_take`` returning
    the hand-over as it is): the cancelled waiter answered True (``'w':
    (True, 0.05)``), holding the permit for a client that had gone, while D
    still waited."""
    from api.limits import FairSemaphore

    lock = FairSemaphore(1)
    assert lock.acquire()
    b_gone, results = threading.Event(), {}

    def wait(name, **kwargs):
        t0 = time.monotonic()
        results[name] = (lock.acquire(timeout=30, **kwargs), time.monotonic() - t0)

    b = threading.Thread(target=wait, args=("b",), kwargs={"cancelled": b_gone.is_set})
    c = threading.Thread(target=wait, args=("c",))
    b.start()
    assert wait_for(lambda: len(lock._waiting) == 1, 10)
    c.start()
    assert wait_for(lambda: len(lock._waiting) == 2, 10)
    gone_at = time.monotonic()
    b_gone.set()
    b.join(10)
    left_s = time.monotonic() - gone_at
    assert results["b"][0] is False and left_s < 0.5, (results, left_s)
    assert len(lock._waiting) == 1 and "c" not in results
    lock.release()
    c.join(10)
    assert results["c"][0] is True and lock.locked() and not lock._waiting

    # handed the permit just as it is cancelled: it passes on to D
    trigger, handed = threading.Event(), []

    def handed_then_cancelled() -> bool:
        if not trigger.is_set():
            return False
        if not handed:
            handed.append(True)
            lock.release()  # C's permit, handed to W, first in line
        return True

    w = threading.Thread(target=wait, args=("w",), kwargs={"cancelled": handed_then_cancelled})
    d = threading.Thread(target=wait, args=("d",))
    w.start()
    assert wait_for(lambda: len(lock._waiting) == 1, 10)
    d.start()
    assert wait_for(lambda: len(lock._waiting) == 2, 10)
    trigger.set()
    w.join(10)
    d.join(10)
    assert results["w"][0] is False, results
    assert results["d"][0] is True and results["d"][1] < 5, results
    assert lock.locked() and not lock._waiting
    lock.release()
    assert not lock.locked() and lock.acquire(blocking=False)


def test_a_waiter_already_cancelled_takes_no_free_permit():
    """A request whose client left before it reached the lock (it waited for a
    pool thread, or closed at once while the model was idle) takes no permit,
    free or not, for either lock. Failed without the check before the free
    path (both acquires answered True and held a permit for nobody)."""
    from api.limits import FairSemaphore, KeyRoundRobin

    for lock, args in ((FairSemaphore(1), ()), (KeyRoundRobin(1), ("key",))):
        assert lock.acquire(*args, timeout=1, cancelled=lambda: True) is False
        assert not lock.locked()
        assert lock.acquire(*args, timeout=1) is True
        lock.release()
