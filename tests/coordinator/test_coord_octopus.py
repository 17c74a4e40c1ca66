"""The coordinator on the real CyberOctopus (``fast`` preset) at a tiny budget.

Muscles at twice their strength make some random controls blow up the
explicit time step: those become FAILED evaluations with the simulator's
reason while the run carries on.
"""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.config import load_config
from coordinator.loop import start_run
from coordinator.progress import RunProgress
from coordinator.read_api import evaluations, load_optimizer


@pytest.mark.timeout(300)
def test_octopus_run_end_to_end_with_diverging_controls(tmp_path):
    cfg = load_config(
        overrides=[
            f"run_dir={str(tmp_path)!r}",
            "seed=0",
            "torch_threads=1",
            "objective.kind=octopus",
            "objective.preset=fast",
            "objective.modifiers.muscle_scale=2.0",
            "optimizer.preset=test",
            "optimizer.options={denoiser_steps = 100, surrogate_steps = 50}",
            "dispatch.backend=inprocess",
            "dispatch.batch_size=3",
            "budget.iterations=1",
            "budget.evals_per_iteration=2",
            "budget.initial_evals=4",
        ]
    )
    result = start_run(cfg, progress=RunProgress(cfg.budget.total_evals, quiet=True))
    rows = evaluations(tmp_path, result.run_id)
    assert len(rows) == 6 and result.evaluations == 6
    failed = [r for r in rows if r.status == "FAILED"]
    ok = [r for r in rows if r.status == "COMPLETE"]
    assert failed and ok, [r.status for r in rows]
    assert all("diverged" in r.reason and r.y is None for r in failed)
    for r in ok:
        assert np.isfinite([r.y, r.dx_m, r.dy_m, r.dphi_rad]).all()
        assert {"dx_b_m", "dy_b_m", "dphi_b_rad", "sim_s"} <= set(r.info)
        assert r.control.shape == (216,)
    _, y = load_optimizer(tmp_path, result.run_id).optimizer.data
    assert np.isnan(y).sum() == len(failed)
    assert result.best_y == max(r.y for r in ok)
