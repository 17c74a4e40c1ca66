"""Abuse over real HTTP: ``duo serve`` in a subprocess (uvicorn with the
settings' connection limits and timeouts) against slow, keyless and oversized
clients on raw sockets, an in-process check of the cost of a huge channel
pattern, health while the largest bodies are parsed, and health and readiness with
70 samples and edits queued (per-key limits over HTTP). Each test notes the
broken variant it was run against and failed on.
"""

from __future__ import annotations

import gc
import json
import os
import resource
import selectors
import socket
import subprocess
import threading
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from api_fakes import KEY
from test_cli_serve import _duo, _free_port, _wait_ready

pytestmark = pytest.mark.timeout(300)

#: short timeouts, so that the timeout tests take seconds
HEADER_TIMEOUT_S = 1.0
RECEIVE_TIMEOUT_S = 0.5
BODY_DEADLINE_S = 2.0
SLOWLORIS = b"POST /v1/samples HTTP/1.1\r\nHost: t\r\nContent-Length: 1000000\r\n\r\n"
PROBE_TIMEOUT_MS = 1000.0
"""Kubernetes' default probe timeout (``timeoutSeconds: 1``, the Probe API's
default and its minimum): a health answer slower than this is a failed probe."""


@pytest.fixture(scope="module")
def served(real_run):
    """(base URL, port) of ``duo serve`` on the small real run, in a subprocess."""
    root, _ = real_run
    port = _free_port()
    env = {
        **os.environ,
        "DUO_API_API_KEYS": KEY,
        "DUO_API_TORCH_THREADS": "1",
        "DUO_API_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S),
        "DUO_API_BODY_RECEIVE_TIMEOUT_S": str(RECEIVE_TIMEOUT_S),
        "DUO_API_BODY_DEADLINE_S": str(BODY_DEADLINE_S),
    }
    proc = subprocess.Popen(
        _duo("serve", "--run", "api-e2e", "--runs-dir", str(root), "--port", str(port),
             "--log-level", "warning"),
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        yield _wait_ready(proc, port), port
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _answer(sock: socket.socket, timeout_s: float) -> tuple[bytes, bool]:
    """(what the server sent within ``timeout_s``, whether it then closed)."""
    sock.settimeout(timeout_s)
    data, deadline = b"", time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            return data, False
        except ConnectionResetError:
            return data, True
        if not chunk:
            return data, True
        data += chunk
    return data, False


def test_a_slowloris_without_a_key_gets_401_at_once_and_is_closed(served):
    """No key, ``Content-Length: 1000000`` and no body: 401 within 0.5 s (measured
    about 2 ms), then the server closes the connection.

    Failed on the old guard (drain before the 401, deadline checked only between
    ``receive()`` calls): nothing received in 0.5 s."""
    _, port = served
    with socket.create_connection(("127.0.0.1", port)) as sock:
        t0 = time.monotonic()
        sock.sendall(SLOWLORIS)
        data, closed = _answer(sock, 0.5)
        took = time.monotonic() - t0
    print(f"slowloris without a key: {data[:24]!r} after {took * 1000:.1f} ms, closed={closed}")
    assert data.startswith(b"HTTP/1.1 401 "), data
    assert b"connection: close" in data.lower() and closed
    assert took < 0.5


def _connections_allowed() -> int:
    """Raise this process's open-files soft limit to the hard one; how many
    client connections the test may hold (2000, or fewer under a low limit)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or soft < hard:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
        soft = hard
    return max(100, min(2000, soft - 200))


def _timed_get(url: str) -> tuple[int, float]:
    """(status, seconds) of a GET on a new connection (:func:`_raw_get`: a raw
    socket, not a new ``httpx`` client, whose construction alone cost the
    loaded test process 50-90 ms)."""
    return _raw_get(url)


def test_many_keyless_slowloris_connections_leave_the_server_serving(served):
    """2000 such connections (twice uvicorn's ``limit_concurrency`` of 1000;
    fewer if the open-files limit is lower), held open by the client: every one
    gets its 401 and is closed by the server (in batches of 100), and meanwhile
    ``/v1/health`` and ``/v1/ready`` answer in under 100 ms and a keyed sample
    succeeds. Measured (load average 10 on the 2 cores): 2000 answered and
    closed in 1.9 s; health median 1.3 ms (slowest 5.8), ready 1.1 (60.6).

    Failed on the old guard (with the new uvicorn settings): the server kept
    every connection waiting for its body: the first 100 got no answer in 5 s."""
    url, port = served
    n = _connections_allowed()
    socks, data, closed, probes = [], {}, 0, []
    t0 = time.monotonic()
    try:
        with selectors.DefaultSelector() as sel:  # epoll: file numbers past 1024
            # in batches of 100, each answered before the next: a burst faster
            # than the server accepts would pass limit_concurrency for a moment
            # and be answered 503, by design
            for start in range(0, n, 100):
                for _ in range(min(100, n - start)):
                    sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
                    sock.sendall(SLOWLORIS)
                    socks.append(sock)
                    data[sock] = b""
                    sel.register(sock, selectors.EVENT_READ)
                deadline = time.monotonic() + 5.0
                while closed < len(socks) and time.monotonic() < deadline:
                    for key, _ in sel.select(0.2):
                        try:
                            chunk = key.fileobj.recv(4096)
                        except ConnectionResetError:
                            chunk = b""
                        data[key.fileobj] += chunk
                        if not chunk:
                            closed += 1
                            sel.unregister(key.fileobj)
                assert closed == len(socks), f"{len(socks) - closed} connections not answered"
                if start % 500 == 0:
                    probes.append((_timed_get(f"{url}/v1/health"), _timed_get(f"{url}/v1/ready")))
        opened_s = time.monotonic() - t0
        # every client socket is still open on this side
        probes += [(_timed_get(f"{url}/v1/health"), _timed_get(f"{url}/v1/ready"))
                   for _ in range(5)]
        sample = httpx.post(f"{url}/v1/samples", json={"n": 1, "seed": 0},
                            headers={"X-API-Key": KEY}, timeout=60)
        answered = sum(d.startswith(b"HTTP/1.1 401 ") for d in data.values())
    finally:
        for sock in socks:
            sock.close()
    health = sorted(p[0][1] * 1000 for p in probes)
    ready = sorted(p[1][1] * 1000 for p in probes)
    health_ms, ready_ms = health[len(health) // 2], ready[len(ready) // 2]
    print(f"{n} keyless slowloris connections opened and answered in {opened_s:.2f} s; "
          f"{answered} answered 401, {closed} closed by the server; slowest of "
          f"{len(probes)} probes, median (slowest): health {health_ms:.1f} ({health[-1]:.1f}) ms, "
          f"ready {ready_ms:.1f} ({ready[-1]:.1f}) ms")
    assert all(p[0][0] == 200 and p[1][0] == 200 for p in probes), probes
    # the median: on a shared 2-core machine running two test workers, a probe
    # may wait for a CPU (144 ms once), which is not the server being blocked
    assert health_ms < 100 and ready_ms < 100
    assert health[-1] < 500 and ready[-1] < 500
    assert sample.status_code == 200, sample.text
    assert answered == n and closed == n


def test_a_keyed_body_that_trickles_is_cut_off(served):
    """With a key: a body that stops gets 408 after the per-chunk timeout
    (0.5 s here), and one that trickles a byte every 0.3 s gets 408 at the
    whole-body deadline (2 s here), the connection closed.

    Failed on the old guard (no per-receive timeout; the deadline only between
    chunks and only for the drain): no answer to either within 5 s."""
    _, port = served
    head = (f"POST /v1/samples HTTP/1.1\r\nHost: t\r\nX-API-Key: {KEY}\r\n"
            "Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{").encode()
    with socket.create_connection(("127.0.0.1", port)) as sock:
        t0 = time.monotonic()
        sock.sendall(head)
        data, closed = _answer(sock, 5.0)
        stalled_s = time.monotonic() - t0
    assert data.startswith(b"HTTP/1.1 408 ") and closed, data
    assert RECEIVE_TIMEOUT_S <= stalled_s < RECEIVE_TIMEOUT_S + 1.0
    with socket.create_connection(("127.0.0.1", port)) as sock:
        t0 = time.monotonic()
        sock.sendall(head)
        sock.setblocking(False)
        data = b""
        while time.monotonic() - t0 < 5.0 and not data:
            time.sleep(0.3)
            try:
                sock.send(b" ")
            except OSError:
                pass
            try:
                data = sock.recv(4096)
            except BlockingIOError:
                pass
        trickled_s = time.monotonic() - t0
    print(f"keyed body: stalled -> 408 after {stalled_s:.2f} s, "
          f"trickled -> {data[:12]!r} after {trickled_s:.2f} s")
    assert data.startswith(b"HTTP/1.1 408 "), data
    assert BODY_DEADLINE_S <= trickled_s < BODY_DEADLINE_S + 1.0


def test_a_connection_that_never_completes_its_headers_is_closed(served):
    """Nothing sent, or a request line and half the headers: the server closes
    the connection after the header timeout (1 s here).

    Failed on plain uvicorn's h11 protocol (no header timeout in 0.58): the idle
    connection still open after 3 s."""
    _, port = served
    for sent in (b"", b"GET /v1/health HTTP/1.1\r\nHost: t\r\n"):
        with socket.create_connection(("127.0.0.1", port)) as sock:
            t0 = time.monotonic()
            sock.sendall(sent)
            data, closed = _answer(sock, 3.0)
            took = time.monotonic() - t0
        print(f"incomplete headers {sent[:8]!r}: closed={closed} after {took:.2f} s")
        assert closed and data == b"" and took < HEADER_TIMEOUT_S + 1.0


#: a glob of 7 characters, no ``[``: a body of more ``,``, ``[`` and ``{`` than
#: the largest valid request is refused 413 before it is parsed (``test_bodies``)
GLOB_UNIT = "*?a?z*?"


def _huge_pattern_body(size: int) -> bytes:
    pattern = "arm*" + GLOB_UNIT * (size // 7)
    return json.dumps({"controls": [[0.0] * 216],
                       "constraints": [{"channels": [pattern], "value": 0.0}]}).encode()


def test_a_one_megabyte_channel_pattern_is_refused_fast_and_small(fake_client):
    """A 1 MB channel pattern: 422 within Kubernetes' default probe timeout
    (``PROBE_TIMEOUT_MS``; the body is validated on the event loop, so a
    refusal slower than that fails the liveness probes sent meanwhile), under
    5 MB of memory allocated at the peak and none kept (tracemalloc, the whole
    in-process request), and the error does not echo it. Measured here: 29 ms
    at load 5 (the time is printed, not bounded tighter: a figure of this
    machine is not a requirement; its speed is tracked by
    ``python -m benchmarks.api --refusals``, against ``json.loads`` of the body).

    Failed on the old schema and fnmatch: 422 after 26.4 s (on the loaded 2-core
    machine), peak +172 MB, +13 MB kept, a 1,048,742-byte answer echoing it all
    (measured with the unit ``*?[a-z]``, whose 150,000 ``[`` the guard's item
    bound now refuses 413 before parsing)."""
    body = _huge_pattern_body(2**20)
    assert len(body) > 2**20
    headers = {"content-type": "application/json"}
    fake_client.post("/v1/edits", content=_huge_pattern_body(1000), headers=headers)  # warm
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        t0 = time.perf_counter()
        r = fake_client.post("/v1/edits", content=body, headers=headers)
        took = time.perf_counter() - t0
        gc.collect()
        now, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    kept_mb, peak_mb = (now - before) / 2**20, (peak - before) / 2**20
    print(f"1 MB pattern: {r.status_code} in {took * 1000:.1f} ms, peak +{peak_mb:.2f} MB, "
          f"kept {kept_mb:+.2f} MB, answer {len(r.content)} bytes")
    assert r.status_code == 422, r.text
    assert "at most 64 characters" in r.text
    assert len(r.content) < 2000 and GLOB_UNIT * 2 not in r.text
    assert took * 1000 < PROBE_TIMEOUT_MS
    assert peak_mb < 5 and kept_mb < 1


def test_a_one_megabyte_channel_pattern_over_http(served):
    """The same over real HTTP to ``duo serve``: 422 within the probe timeout,
    the best of 3 (measured: 6 ms alone, 72 ms with two test workers on the 2
    shared cores; the old code took seconds).

    Failed on the old schema and fnmatch: seconds, and the whole pattern echoed."""
    url, _ = served
    body = _huge_pattern_body(2**20)
    with httpx.Client(base_url=url, headers={"X-API-Key": KEY}, timeout=30) as client:
        client.get("/v1/health")  # the connection is open before the clock starts
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            r = client.post("/v1/edits", content=body,
                            headers={"content-type": "application/json"})
            times.append(time.perf_counter() - t0)
            assert r.status_code == 422 and len(r.content) < 2000, r.text[:300]
    print(f"1 MB pattern over HTTP: 422 in {min(times) * 1000:.1f} ms (best of 3), "
          f"{max(times) * 1000:.1f} ms (worst)")
    assert min(times) * 1000 < PROBE_TIMEOUT_MS

# --- a deep queue: ``duo serve`` of the shipped model (free loopback port,
# temporary runs folder and working directory), 70 samples and edits from four
# keys queued at once, and meanwhile health and readiness probes, timed ---

KEYS = tuple(f"queue-test-key-{i}-0123456789" for i in range(4))
#: per-key limit of samples and of edits on the test server
PER_KEY = 10


@pytest.fixture(scope="module")
def served_shipped(tmp_path_factory):
    """Base URL of ``duo serve`` (the shipped model) with four keys and a
    per-key limit of 10 samples and 10 edits."""
    runs = tmp_path_factory.mktemp("queue-runs")
    cwd = tmp_path_factory.mktemp("queue-cwd")
    port = _free_port()
    env = {
        **os.environ,
        "PYTHONPATH": os.getcwd(),
        "DUO_API_API_KEYS": ",".join(KEYS),
        "DUO_API_TORCH_THREADS": "1",
        "DUO_API_MAX_PENDING_SAMPLES_PER_KEY": str(PER_KEY),
        "DUO_API_MAX_PENDING_EDITS_PER_KEY": str(PER_KEY),
        # long enough that nothing admitted times out on a loaded machine: a
        # 503 here would be a failure (no 5xx is allowed)
        "DUO_API_MODEL_LOCK_WAIT_S": "500",
    }
    proc = subprocess.Popen(
        _duo("serve", "--runs-dir", str(runs), "--port", str(port), "--log-level", "warning"),
        env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        yield _wait_ready(proc, port)
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _post_status(url: str, path: str, body: dict, key: str) -> int:
    with httpx.Client(timeout=550.0) as client:
        return client.post(f"{url}{path}", json=body, headers={"X-API-Key": key}).status_code


def _raw_get(url: str) -> tuple[int, float]:
    """(status, seconds) of a GET on a new connection, on a raw socket: an
    ``httpx.get`` builds a client (and its TLS context) each time, which on
    the loaded machine cost the test's own process 50-90 ms per probe."""
    host, port, path = _split_url(url)
    t0 = time.monotonic()
    with socket.create_connection((host, port), timeout=10.0) as sock:
        sock.sendall(f"GET {path} HTTP/1.1\r\nHost: t\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    return int(data.split(b" ", 2)[1]), time.monotonic() - t0


def _split_url(url: str) -> tuple[str, int, str]:
    rest = url.removeprefix("http://")
    hostport, _, path = rest.partition("/")
    host, _, port = hostport.partition(":")
    return host, int(port), "/" + path


SAMPLE = {"n": 16, "seed": 1}
EDIT = {"controls": [[0.1] * 216, [-0.2] * 216], "preset": "arms_1357_off", "seed": 1}


@pytest.mark.timeout(600)
def test_health_and_ready_answer_fast_with_70_requests_queued(served_shipped):
    """Three keys queue 10 samples and 10 edits each (60, each key at its
    limits), then a fourth key sends 14 samples at once: its 11th to 14th get
    429 (nothing of its ten can have finished: they wait behind the 60 for the
    model, which serves in arrival order), nobody else gets a 429, and no
    request gets a 5xx. While 40 or more requests are still in progress,
    ``/v1/health`` and ``/v1/ready`` (each on a new connection) answer in
    under 100 ms, the median of 7 probes each.

    The margin: alone on the loaded 2-core VM they answer in 2-5 ms; 100 ms is
    what a probe may take before an orchestrator counts it slow, and the
    median allows a probe or two that waited for a CPU held by the test's own
    70 client threads or by other processes (up to 150 ms seen before, in
    the slowloris test above). A server that computed samples on its event loop
    would hold every probe for a whole sample or edit (0.2-1 s each here).

    Measured (load average 17 on the 2 cores, 2026-12-19): idle health 9 ms;
    with 66-68 in progress health 7.3 ms (slowest 27), ready 10.9 ms (34).

    Failed on two broken variants: (a) the samples and edits computed on the
    event loop (``run_model_work`` calling the work without the thread pool):
    the first health probe got no answer within its 10 s socket timeout; (b)
    the code before this change (sync routes in the shared thread pool, no
    per-key limits): health and ready were fast (6.7 and 19.8 ms, so the
    routes were already off the loop) but the fourth key got no 429, all 14
    of its samples were queued and answered 200."""
    url = served_shipped
    codes: dict[str, list[int]] = {k: [] for k in KEYS}
    lock = threading.Lock()
    done = [0]

    def send(path: str, body: dict, key: str) -> None:
        code = _post_status(url, path, body, key)
        with lock:
            codes[key].append(code)
            done[0] += 1

    idle = sorted(_raw_get(f"{url}/v1/health")[1] * 1000 for _ in range(7))
    pool = ThreadPoolExecutor(80)
    try:
        futures = []
        for i in range(PER_KEY):
            for key in KEYS[:3]:
                futures.append(pool.submit(send, "/v1/samples", {**SAMPLE, "seed": i}, key))
                futures.append(pool.submit(send, "/v1/edits", {**EDIT, "seed": i}, key))
        time.sleep(2.0)  # the 60 sent and waiting for the model before the fourth key's
        futures += [pool.submit(send, "/v1/samples", SAMPLE, KEYS[3]) for _ in range(14)]
        # the 429s are answered at once (measured: within 0.5 s); the probes
        # start after at most 10 s either way, while the queue is deep
        deadline = time.monotonic() + 10
        while codes[KEYS[3]].count(429) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        probes, in_progress = [], []
        for _ in range(7):
            probes.append((_raw_get(f"{url}/v1/health"), _raw_get(f"{url}/v1/ready")))
            with lock:
                in_progress.append(74 - done[0])
            time.sleep(0.2)
        for f in futures:
            f.result(timeout=550)
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
    health = sorted(p[0][1] * 1000 for p in probes)
    ready = sorted(p[1][1] * 1000 for p in probes)
    health_ms, ready_ms = health[len(health) // 2], ready[len(ready) // 2]
    print(f"idle health median {idle[3]:.1f} ms; in progress during the probes: "
          f"{in_progress}; median (slowest) of {len(probes)}: "
          f"health {health_ms:.1f} ({health[-1]:.1f}) ms, ready {ready_ms:.1f} "
          f"({ready[-1]:.1f}) ms; answers per key: "
          f"{ {k[-14:]: sorted(set(v)) for k, v in codes.items()} }")
    assert all(p[0][0] == 200 and p[1][0] == 200 for p in probes), probes
    assert min(in_progress) >= 40, in_progress
    assert health_ms < 100 and ready_ms < 100
    for key in KEYS[:3]:
        assert codes[key] == [200] * 2 * PER_KEY, codes[key]
    assert sorted(codes[KEYS[3]]) == [200] * PER_KEY + [429] * 4, codes[KEYS[3]]


# --- big bodies: parsed by json.loads on the event loop, bounded in size ---

def _largest_edits() -> tuple[bytes, bytes]:
    """(the largest valid edit, indented and padded with spaces to the body
    limit; an object of short keys up to the item limit), both for a run that
    is not served: the first is parsed and validated in full (404), the
    second refused by the field count once parsed (422)."""
    from test_bodies import _largest_edit

    from api.settings import ApiSettings

    settings = ApiSettings()  # the served defaults: the derived limits
    limit, items = settings.body_limit(), settings.item_limit()
    body = _largest_edit(settings.max_edit_controls)
    body["run"] = "not-served"
    edit = json.dumps(body, indent=2).encode()
    edit += b" " * (limit - len(edit))
    # "k000000000000000000":0, is 24 bytes
    n = min(items - 1, limit // 24 - 1)
    keys = json.dumps({f"k{i:018d}": 0 for i in range(n)}, separators=(",", ":"))
    assert len(edit) == limit and len(keys) <= limit
    return edit, keys.encode()



def _parse_ms(body: bytes, repeats: int = 3) -> float:
    """Median wall time [ms] of ``json.loads(body)`` in this process."""
    took = []
    for _ in range(repeats):
        start = time.perf_counter()
        json.loads(body)
        took.append((time.perf_counter() - start) * 1000)
    return sorted(took)[repeats // 2]


def test_health_answers_fast_while_the_largest_bodies_are_parsed(served):
    """Three clients send the largest valid edit (padded to the body limit,
    3.6 MB by default; 404 once parsed and validated) three times each, and a
    fourth an object of as many short keys as the item limit allows (3.4 MB;
    422 once parsed) twice. Meanwhile ``/v1/health`` on new connections
    answers every time, and within Kubernetes' default probe timeout
    (``timeoutSeconds`` 1 s: a slower answer is a failed probe), and every
    body is read and answered (no 408).

    Measured (2 shared cores, load average 7, 2026-12-24): json.loads of the
    edit alone 57 ms, of the keys 135 ms (the most costly body within both
    bounds); health idle 1-4 ms, while the bodies were parsed median 49, 60
    and 61 ms (slowest 326, 206 and 120 ms) in three runs alone; 171 ms (slowest 540) in
    one beside other test runs, so the bound is near on a busier machine.

    Failed with the previous default limit (16 MB, ``BODY_MARGIN = 6.7``)
    and no item bound (the keys object then fills the 16 MB: 700,000 keys):
    the slowest probe took 1,266 ms and 3 of the 9 edits got 408 (their
    bodies not read within the 2 s deadline while the loop was held); the
    median, 58 ms, still passed. Again on 2026-12-25 (load 5): 2 of 9 edits got
    408 and the slowest probe took 2,317 ms (json.loads of the 16 MB keys:
    2.0 s), against 736 ms slowest with the defaults in the same conditions.
    The median is printed, not bounded: it never told the two apart, and an
    earlier 100 ms bound (a measured figure, not a requirement) failed a
    clean-clone CI run at 120 ms (slowest 239 ms) on a slower machine."""
    url, _ = served
    edit, keys = _largest_edits()
    headers = {"X-API-Key": KEY, "content-type": "application/json"}
    answers: list[int] = []
    sending = threading.Event()

    def send(body: bytes, times: int) -> None:
        with httpx.Client(base_url=url, headers=headers, timeout=120) as client:
            for _ in range(times):
                sending.set()
                answers.append(client.post("/v1/edits", content=body).status_code)

    idle = sorted(_raw_get(f"{url}/v1/health")[1] * 1000 for _ in range(5))
    parse_ms = _parse_ms(keys)  # for the printed figures: this machine's speed
    with ThreadPoolExecutor(4) as pool:
        senders = [pool.submit(send, edit, 3) for _ in range(3)] + [pool.submit(send, keys, 2)]
        sending.wait(10)
        probes = []
        while not all(s.done() for s in senders):
            probes.append(_raw_get(f"{url}/v1/health"))
            time.sleep(0.05)
        for s in senders:
            s.result()
    took = sorted(p[1] * 1000 for p in probes)
    median = took[len(took) // 2]
    print(f"health idle median {idle[2]:.1f} ms; while {len(edit) / 1e6:.2f} MB edits and "
          f"{len(keys) / 1e6:.2f} MB keys were parsed: {len(probes)} probes, median "
          f"{median:.1f} ms, slowest {took[-1]:.1f} ms (json.loads of the keys here: "
          f"{parse_ms:.1f} ms); answers {sorted(answers)}")
    assert all(p[0] == 200 for p in probes) and len(probes) >= 5, probes
    assert sorted(answers) == [404] * 9 + [422] * 2
    assert took[-1] < PROBE_TIMEOUT_MS, took
