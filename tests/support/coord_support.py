"""Shared helpers of the coordinator and worker tests: a private Ray, subprocess environment."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: tests/ (so that ``support`` imports) and the repository root
TESTS = Path(__file__).resolve().parents[1]
REPO = TESTS.parent


def subprocess_env() -> dict[str, str]:
    """Environment for subprocesses and Ray workers: ``support`` importable."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep
    )
    env.pop("RAY_ADDRESS", None)
    return env


@pytest.fixture(scope="module")
def ray_local():
    """A private Ray with 2 CPUs for this module (workers import support.coord_objectives)."""
    import ray

    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = subprocess_env()["PYTHONPATH"]
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


def assert_same_data(root_a, run_a, root_b, run_b) -> None:
    """Two stored runs hold the same evaluations, bit for bit (controls, y, status)."""
    import numpy as np

    from coordinator.read_api import evaluation_arrays

    a, b = evaluation_arrays(root_a, run_a), evaluation_arrays(root_b, run_b)
    for x, y in zip((a.iteration, a.candidate, a.controls, a.y, a.status),
                    (b.iteration, b.candidate, b.controls, b.y, b.status), strict=True):
        np.testing.assert_array_equal(x, y)


#: an evaluation's result fields beyond y and status, for comparing whole rows
RESULT_FIELDS = ("y", "status", "reason", "dx_m", "dy_m", "dphi_rad", "info", "attempts")


def result_rows(root, run_id, fields=RESULT_FIELDS) -> list[tuple]:
    """The run's evaluations as tuples of ``fields``, in iteration and candidate order."""
    from coordinator.store import Store

    with Store(root, readonly=True) as store:
        return [tuple(getattr(r, f) for f in fields) for r in store.evaluations(run_id)]
