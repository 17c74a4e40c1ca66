"""The paper's adaptation evaluation: constrain controls, edit them, measure recovery.

Paper, sec. "Adaptation evaluation" and Fig. 5: start from generated
controls, impose an actuation constraint (the "constrained" control), edit
with the frozen denoiser, and report

    recovery = (y_adapted - y_constrained) / (y_initial - y_constrained) x 100 %.

The objective is a plain callable, so this runs on any objective (the
CyberOctopus through an evaluator, or a test function).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from duo.optimizer import DUO

#: controls whose constraint costs less than this are left out of the mean
#: per-control recovery (the ratio is 0/0 there)
MIN_LOSS = 1e-9


@dataclass(frozen=True)
class AdaptationResult:
    """Objective values of B controls before, under and after editing.

    Attributes:
        initial, constrained, edited: (B,) float64 objective values (NaN = failed).
        controls_edited: (B, d) the edited controls.
        recovery_per_control: (B,) per-control recovery [fraction], NaN where
            the constraint cost less than MIN_LOSS or an evaluation failed.
        recovery_of_means: (mean edited - mean constrained)/(mean initial -
            mean constrained) over controls evaluated successfully [fraction].
    """

    initial: np.ndarray
    constrained: np.ndarray
    edited: np.ndarray
    controls_edited: np.ndarray
    recovery_per_control: np.ndarray
    recovery_of_means: float

    @property
    def mean_recovery(self) -> float:
        """Mean of the per-control recoveries (the paper's red percentages), fraction."""
        r = self.recovery_per_control[np.isfinite(self.recovery_per_control)]
        return float(r.mean()) if len(r) else float("nan")


def recovery(
    initial: np.ndarray, constrained: np.ndarray, edited: np.ndarray
) -> tuple[np.ndarray, float]:
    """(per-control recovery (B,), recovery of the means); fractions, NaN where undefined."""
    y0, yc, ye = (np.asarray(a, dtype=np.float64) for a in (initial, constrained, edited))
    loss = y0 - yc
    ok = np.isfinite(y0) & np.isfinite(yc) & np.isfinite(ye)
    per = np.full(len(y0), np.nan)
    valid = ok & (loss > MIN_LOSS)
    per[valid] = (ye[valid] - yc[valid]) / loss[valid]
    if ok.any() and y0[ok].mean() - yc[ok].mean() > MIN_LOSS:
        of_means = float((ye[ok].mean() - yc[ok].mean()) / (y0[ok].mean() - yc[ok].mean()))
    else:
        of_means = float("nan")
    return per, of_means


def adapt(
    optimizer: DUO,
    controls: np.ndarray,
    mask: np.ndarray,
    values: np.ndarray,
    evaluate: Callable[[np.ndarray], np.ndarray],
    initial_values: np.ndarray | None = None,
    **edit_kwargs: Any,
) -> AdaptationResult:
    """Constrain, edit and evaluate B controls.

    Args:
        optimizer: a fitted DUO (frozen: nothing is trained).
        controls: (B, d) original controls.
        mask: (d,) or (B, d) bool constrained channels; values: (B, d) their values.
        evaluate: (B, d) controls -> (B,) objective values (NaN = failed).
        initial_values: (B,) known values of ``controls`` (skips re-evaluating them).
        edit_kwargs: passed to :meth:`DUO.edit` (target_y, noise_level,
            resample_steps, jump, seed, guidance_scale).
    """
    u = np.asarray(controls, dtype=np.float64)
    m = np.broadcast_to(np.asarray(mask, dtype=bool), u.shape)
    constrained = np.where(m, np.asarray(values, dtype=np.float64), u)
    edited = optimizer.edit(u, mask, values=values, **edit_kwargs)
    y0 = evaluate(u) if initial_values is None else np.asarray(initial_values, dtype=np.float64)
    both = np.asarray(evaluate(np.concatenate([constrained, edited])), dtype=np.float64)
    yc, ye = both[: len(u)], both[len(u) :]
    per, of_means = recovery(y0, yc, ye)
    return AdaptationResult(np.asarray(y0, dtype=np.float64), yc, ye, edited, per, of_means)
