"""docs/cluster.md's one-machine rehearsal runs exactly as written.

The fenced blocks tagged ``cluster-test`` (```` ```bash cluster-test ````)
are concatenated and run by bash with ``set -euo pipefail`` from the
repository root: a Ray head and a second Ray node as separate processes
(``ray start --head`` + ``ray start --address``), a tiny ``duo run
--address`` through them, ``duo runs`` and ``duo runs show``, then the same
run as a Ray job (``ray job submit``, as KubeRay's RayJob submits it) through
deploy/resume_or_start.py with ``--address auto``. The results are then
checked in the runs' SQLite store.

Only the processes this test started are stopped: every one of them carries
a unique environment variable (inherited by everything Ray spawns), and the
test ends exactly the processes that carry it, by PID. It never runs
``ray stop``, which would stop other Ray clusters on the machine too.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest
from deploy_helpers import REPO

from coordinator.read_api import evaluations, list_runs, run_progress

DOC = REPO / "docs" / "cluster.md"
TAG = "cluster-test"
#: the ports this area's tests may bind (0 = the OS picks a free one)
PORTS = range(6400, 6410)


def rehearsal_blocks(text: str) -> list[str]:
    """The bodies of the fenced blocks whose info string is ``bash cluster-test``."""
    blocks, body, inside = [], [], False
    for line in text.splitlines():
        fence = re.match(r"^\s*```(.*)$", line)
        if fence and not inside:
            inside, tagged, body = True, fence.group(1).split() == ["bash", TAG], []
        elif fence and inside:
            inside = False
            if tagged:
                blocks.append("\n".join(body))
        elif inside:
            body.append(line)
    if inside:
        raise ValueError(f"{DOC.name}: unclosed code fence")
    return blocks


def _marked_pids(marker: str) -> list[int]:
    """Live (not zombie) processes whose environment holds ``marker`` (``NAME=value``)."""
    wanted = marker.encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes()
            state = (entry / "stat").read_text().rpartition(")")[2].split()[0]
        except (OSError, IndexError):
            continue  # gone meanwhile, or not ours to read
        if state != "Z" and wanted in environ.split(b"\0"):
            found.append(int(entry.name))
    return found


def _signal_all(pids: list[int], signum: int) -> None:
    for pid in pids:
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass


def _end_marked(marker: str, grace_s: float = 3.0, kill_s: float = 15.0) -> list[int]:
    """SIGTERM every process carrying ``marker``, then SIGKILL what is left.

    SIGKILL is repeated until none is left (or ``kill_s`` passes): a dying
    raylet may still have spawned a worker between two scans. Returns the
    PIDs that remain (normally none).
    """
    _signal_all(_marked_pids(marker), signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and _marked_pids(marker):
        time.sleep(0.3)
    deadline = time.monotonic() + kill_s
    while (left := _marked_pids(marker)) and time.monotonic() < deadline:
        _signal_all(left, signal.SIGKILL)
        time.sleep(0.3)
    return left


def test_doc_has_a_rehearsal_that_stays_in_its_lane():
    blocks = rehearsal_blocks(DOC.read_text())
    assert len(blocks) >= 2
    script = "\n".join(blocks)
    for needed in ("ray start --head", "ray start --address", "duo run --address",
                   "duo runs --run-dir", "duo runs show", "ray job submit"):
        assert needed in script, needed
    assert not re.search(r"\bray\s+stop\b", script), "the tested commands must not run `ray stop`"
    ports = [int(p) for p in re.findall(r"--[\w-]*port=(\d+)", script)]
    assert ports and all(p == 0 or p in PORTS for p in ports), ports
    assert re.search(r"ray start --head[^\n]*(\\\n[^\n]*)*--temp-dir=", script)


def test_tested_blocks_parser_reads_only_tagged_blocks():
    text = (
        "```bash\nno\n```\n```bash cluster-test\nyes 1\n```\n"
        "```\nno\n```\n```bash cluster-test\nyes 2\n```\n"
    )
    assert rehearsal_blocks(text) == ["yes 1", "yes 2"]
    with pytest.raises(ValueError, match="unclosed"):
        rehearsal_blocks("```bash cluster-test\nls\n")


def _active_nodes(env: dict[str, str], wait_s: float = 30.0) -> int:
    """Nodes of the rehearsal cluster per `ray status` (its autoscaler view lags a few s)."""
    deadline = time.monotonic() + wait_s
    while True:
        status = subprocess.run(["ray", "status", "--address=127.0.0.1:6400"], env=env,
                                capture_output=True, text=True, timeout=60).stdout
        active = status.partition("Active:")[2].partition("Pending:")[0]
        count = len(re.findall(r"\bnode_[0-9a-f]+", active))
        if count >= 2 or time.monotonic() > deadline:
            return count
        time.sleep(1.0)


@pytest.mark.timeout(300)
def test_rehearsal_runs_as_written():
    script = "set -euo pipefail\n" + "\n".join(rehearsal_blocks(DOC.read_text())) + "\n"
    # A short base folder: Ray's Unix socket paths under it (the dashboard's
    # .../session_<date>_<pid>/sockets/dash_TaskEventsHead) must stay < 108 bytes.
    base = Path(tempfile.mkdtemp(prefix="d", dir="/tmp"))
    marker = f"DUO_DEPLOY_TEST_MARK={uuid.uuid4().hex}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update({
        marker.split("=")[0]: marker.split("=")[1],
        "TMPDIR": str(base),  # `mktemp -d` in the doc lands here
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}",
        "RAY_USAGE_STATS_ENABLED": "0",  # no network here
        # the doc's block keeps a token already exported; so this test knows it
        "RAY_AUTH_TOKEN": uuid.uuid4().hex + uuid.uuid4().hex,
    })
    try:
        # From the repository root, as the doc says (the job's entrypoint is
        # the wrapper in the checkout); everything is written under ``base``.
        done = subprocess.run(["bash", "-c", script], env=env, cwd=REPO, capture_output=True,
                              text=True, timeout=240)
        output = done.stdout + done.stderr
        tails = f"stdout:\n{done.stdout[-3000:]}\nstderr:\n{done.stderr[-5000:]}"
        assert done.returncode == 0, tails
        assert _active_nodes({**env, "RAY_AUTH_MODE": "token"}) == 2
        # token authentication is on: a client with another token is refused
        stranger = {**env, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": "0" * 64}
        refused = subprocess.run(["ray", "status", "--address=127.0.0.1:6400"], env=stranger,
                                 capture_output=True, text=True, timeout=60)
        assert refused.returncode != 0 and "uthenticat" in refused.stdout + refused.stderr
        assert "evaluations 24/24 (0 failed, 0 pending)" in output  # duo runs show
        (runs,) = base.glob("tmp.*/runs")
        first, second = list_runs(runs)
        # 1: `duo run --address HOST:PORT` from the shell; 2: a Ray job whose
        # entrypoint (the wrapper) ran `duo run --address auto` on the head.
        assert first.config.dispatch.address == "127.0.0.1:6400"
        assert second.config.dispatch.address == "auto"
        assert "no unfinished run with this configuration" in output
        assert re.search(r"Job '\S+' succeeded", output)
        for run in (first, second):
            progress = run_progress(runs, run.id)
            assert progress.run.status == "COMPLETE" and progress.evals_done == 24
            # Two actors (one per node: each node offers one CPU) did the work.
            workers = {e.worker for e in evaluations(runs, run.id)}
            assert len(workers) == 2, workers
    finally:
        leftover = _end_marked(marker)
        shutil.rmtree(base, ignore_errors=True)
    assert not leftover, f"processes of the rehearsal still alive: {leftover}"
