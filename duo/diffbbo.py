"""Diff-BBO (Wu et al. 2024, "Diffusion-BBO: Diffusion-Based Inverse Modeling
for Online Black-Box Optimization", arXiv:2407.00610) as an ask/tell optimizer.

The paper's mechanism, as the DUO paper restates it (its "Uncertainty-aware
batch acquisition", citing Diff-BBO): an ensemble of E independently
initialised classifier-free-guided conditional diffusion models is trained on
D_ℓ; each candidate target y gets the uncertainty-aware exploration score
(UaE, logarithmic form) ``log(ȳ / Δ_epi(y))`` with ȳ = (y - y_min)/(y_max -
y_min) and Δ_epi(y) the variance over members of each member's mean sample
norm ||u||/√d; the target with the best score is chosen and the whole batch
is sampled there, each control from a uniformly drawn member. There is no
surrogate: nothing ranks individual controls.

What Diff-BBO leaves open, chosen here (ours) to match DUO's so that the
comparison isolates DUO's additions (surrogate ranking, a pool of Î = 3I
candidates over a range of targets):

* the candidate targets are DUO's target grid (``n_targets`` points of the
  band ``duo.acquisition.target_range``) and Δ_epi is estimated with
  ``epi_samples`` samples per member per target, as DUO does;
* networks, schedule, guidance, training steps and the failed-evaluation
  rule are the same :class:`duo.DUOConfig` fields; the surrogate ensemble
  is not trained (``surrogate_steps`` forced to 0, and it is never queried).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from duo.config import DUOConfig
from duo.optimizer import DUO, _computes


class DiffBBO(DUO):
    """Diff-BBO over ``[-1, 1]^d``: one UaE-chosen target per batch, no surrogate.

    Args:
        config: a :class:`DUOConfig` (its surrogate fields are ignored).
    """

    def __init__(self, config: DUOConfig) -> None:
        if config.refine_steps > 0:
            raise ValueError(
                "DiffBBO has no surrogate to refine with: refine_steps must be 0, "
                f"got {config.refine_steps}"
            )
        super().__init__(config.replace(surrogate_steps=0, n_surrogates=2, surrogate_width=8,
                                        surrogate_blocks=1))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("method", "diffbbo") != "diffbbo":
            raise ValueError(f"not a DiffBBO state (method {state.get('method')!r})")
        super().load_state_dict(state)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "method": "diffbbo"}

    @_computes
    def propose(self, n: int) -> np.ndarray:
        """Score every grid target by UaE, sample all n controls at the best one."""
        if n < 1:
            raise ValueError(f"propose: n must be >= 1, got {n}")
        c = self.config
        self._require_fitted_stats()  # refuses an unfitted model
        e = c.n_denoisers
        g = max(1, c.n_targets)
        m = c.epi_samples
        grid, grid_bar = self._target_grid(g)
        g = len(grid)
        _, delta = self._probe(grid, m)
        uae = self._target_score(grid, grid_bar, delta)
        best = int(np.argmax(uae))
        u = self.served().sample(n, float(grid[best]))
        self.last_proposal = {
            "grid": grid,
            "delta_epi": delta,
            "uae": uae,
            "target": np.full(n, grid[best]),
            "samples": int(g * e * m + n),
        }
        return u
