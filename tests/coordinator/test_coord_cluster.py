"""A two-node Ray cluster on this machine runs a small run through ``duo run --address``.

Both nodes are separate ``ray start --block`` processes on free loopback ports
with a private ``--temp-dir``; they are stopped by signalling exactly those
processes (never ``ray stop``, which would stop other people's Ray too), and
any process left under the private temp dir is killed by PID.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from support.coord_support import subprocess_env

from coordinator.read_api import evaluations, list_runs

RAY = str(Path(sys.executable).with_name("ray"))

CONFIG = """
name = "cluster"
torch_threads = 1
[objective]
kind = "benchmark"
name = "levy"
dim = 3
[optimizer]
method = "random"
[budget]
iterations = 2
evals_per_iteration = 8
[dispatch]
backend = "ray"
num_workers = 2
cpus_per_worker = 1
batch_size = 2
"""


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _processes_under(temp_dir: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if temp_dir in (entry / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(entry.name))
            except OSError:
                continue
    return pids


@pytest.fixture
def two_node_cluster(free_port_cluster):
    """The address of the two-node cluster of :func:`free_port_cluster`."""
    return free_port_cluster[0]


# slow: about 60 s on the loaded 2-core VM (two ray start and Ray's teardown).
# It used fixed ports 6390-6397, and on fresh clones its head node failed to
# start in the full suite; it now takes free ports (whether the fixed ports
# were the cause is not established)
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_duo_run_on_a_two_node_cluster(tmp_path, two_node_cluster):
    cfg = tmp_path / "cluster.toml"
    cfg.write_text(CONFIG)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "coordinator.cli",
            "run",
            "--config",
            str(cfg),
            "--address",
            two_node_cluster,
            "--run-dir",
            str(tmp_path / "runs"),
        ],
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=240,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    nodes = set(re.findall(r"worker w\d@\S+ on node (\w+)", out))
    assert len(nodes) == 2, out  # one actor per 1-CPU node: both nodes did work
    (run,) = list_runs(tmp_path / "runs")
    rows = evaluations(tmp_path / "runs", run.id)
    assert len(rows) == 24 and all(r.status == "COMPLETE" for r in rows)
    assert len({r.worker for r in rows}) == 2


# --- a worker node killed mid-run: free ports, a temp dir per cluster ---

KILL_CONFIG = """
name = "cluster-kill"
torch_threads = 1
[objective]
kind = "benchmark"
name = "levy"
dim = 3
delay_s = {delay_s}
[optimizer]
method = "random"
[budget]
iterations = 2
evals_per_iteration = 8
[dispatch]
backend = "ray"
num_workers = 2
cpus_per_worker = 1
batch_size = 2
"""


def _free_ports(n: int) -> list[int]:
    """``n`` distinct free loopback ports (all held open while they are chosen)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _raylet_pids(node_manager_port: int) -> list[int]:
    """The raylet of the node with this node-manager port (its cmdline names it)."""
    flag = f"--node_manager_port={node_manager_port}"
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
            except OSError:
                continue
            if cmd and cmd[0].endswith("raylet") and flag in cmd:
                pids.append(int(entry.name))
    return pids


def _node_args(gcs: int, ports: list[int]) -> list[str]:
    nm, om, agent, metrics, runtime = ports
    return ["--address", f"127.0.0.1:{gcs}", "--node-manager-port", str(nm),
            "--object-manager-port", str(om), "--dashboard-agent-listen-port", str(agent),
            "--metrics-export-port", str(metrics), "--runtime-env-agent-port", str(runtime),
            "--num-cpus", "1"]


def _descendants(roots: list[int]) -> list[int]:
    """Every process below ``roots`` (by the parent ids in /proc/PID/stat)."""
    parent = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parent[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], set(roots)
    while frontier:
        children = {pid for pid, pp in parent.items() if pp in frontier}
        found += sorted(children)
        frontier = children
    return found


@pytest.fixture
def free_port_cluster():
    """A two-node cluster on free loopback ports with a private temp dir, 1 CPU
    per node (so one actor per node): yields ``(address, worker node's
    node-manager port, its ray start process, start_node)``, ``start_node()``
    adding a replacement 1-CPU node. Every process is stopped by PID."""
    ports = _free_ports(20)
    gcs, client, agent, head_nm, head_om, head_ms, head_rt = ports[:7]
    node, spare = ports[7:12], ports[12:17]
    temp_dir = tempfile.mkdtemp(prefix="coordrk", dir="/tmp")
    env = subprocess_env()
    head = ["--head", "--port", str(gcs), "--ray-client-server-port", str(client),
            "--dashboard-agent-listen-port", str(agent), "--node-manager-port", str(head_nm),
            "--object-manager-port", str(head_om), "--metrics-export-port", str(head_ms),
            "--runtime-env-agent-port", str(head_rt),
            "--include-dashboard=false", "--disable-usage-stats", "--num-cpus", "1"]
    procs = []

    def start(args: list[str]) -> subprocess.Popen:
        procs.append(subprocess.Popen([RAY, "start", *args, "--temp-dir", temp_dir, "--block"],
                                      env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        return procs[-1]

    try:
        start(head)
        deadline = time.monotonic() + 120
        while not _port_open(gcs):
            if time.monotonic() > deadline or procs[0].poll() is not None:
                pytest.fail("the head node did not start")
            time.sleep(0.3)
        worker = start(_node_args(gcs, node))
        yield f"127.0.0.1:{gcs}", node[0], worker, lambda: start(_node_args(gcs, spare))
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        time.sleep(1.0)
        for pid in _processes_under(temp_dir):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(temp_dir, ignore_errors=True)


# In the default suite: 61-63 s on the loaded 2-core VM (three ray start, an
# actor restarted); once 146 s (a 35 s teardown of Ray). The plain two-node
# run above stays slow: this test runs the same cluster and more.
@pytest.mark.timeout(500)
def test_a_worker_node_killed_mid_run_loses_nothing(tmp_path, free_port_cluster):
    """``duo run --address`` on the two-node cluster (one actor per node);
    once the store has its first finished evaluation, the worker node's raylet
    is killed (SIGKILL, as a crashed machine), its ``ray start`` stopped, and a
    replacement node joins. The run finishes, with every one of its 24
    candidates evaluated exactly once and COMPLETE: the lost actor is
    restarted on the new node and its batches resubmitted.

    Measured: 24 rows, all COMPLETE, from workers w0, w1 (killed) and w2 (its
    replacement). Run against a broken variant, killing only the raylet and
    not the node's worker processes: the killed node's actor went on, no actor
    was replaced, and the assertion on the workers failed (2, not 3)."""
    address, node_nm, node_proc, start_node = free_port_cluster
    cfg = tmp_path / "cluster.toml"
    cfg.write_text(KILL_CONFIG.format(delay_s=0.5))
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "coordinator.cli", "run", "--config", str(cfg),
         "--address", address, "--run-dir", str(runs)],
        env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    killed = []
    try:
        deadline = time.monotonic() + 240
        while not killed:
            assert proc.poll() is None, f"the run ended before the kill:\n{proc.stdout.read()}"
            assert time.monotonic() < deadline, "no evaluation finished in 240 s"
            try:
                done = [r for run in list_runs(runs) for r in evaluations(runs, run.id)
                        if r.status == "COMPLETE"]
            except Exception:  # noqa: BLE001 - the store is not created yet
                done = []
            if done:
                raylets = _raylet_pids(node_nm)
                assert raylets, "no raylet of the worker node found"
                # the node's processes: its raylet and everything under it (the
                # actor's worker process among them), all at once
                for pid in [*_descendants(raylets), *raylets]:
                    try:
                        os.kill(pid, signal.SIGKILL)
                        killed.append(pid)
                    except ProcessLookupError:
                        pass
            time.sleep(0.2)
        node_proc.send_signal(signal.SIGTERM)
        start_node()
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    nodes = set(re.findall(r"worker w\d@\S+ on node (\w+)", out))
    (run,) = list_runs(runs)
    rows = evaluations(runs, run.id)
    workers = sorted({r.worker for r in rows})
    print(f"killed {killed}; nodes {nodes}; {len(rows)} rows, workers {workers}")
    assert len(nodes) == 2, out  # one actor per node before the kill
    assert len(rows) == 24, out
    assert all(r.status == "COMPLETE" for r in rows), out
    assert len({(r.iteration, r.candidate) for r in rows}) == 24
    # the killed node's actor did work, and a restarted one took over
    assert len(workers) >= 3, (workers, out)
