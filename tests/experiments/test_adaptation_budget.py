"""The budgeted adaptation's two searches (experiments/editing/adaptation_budget)."""

from __future__ import annotations

import numpy as np

from experiments.editing.adaptation_budget import cma_search, edit_search


class _Editor:
    """A stand-in for TrainedModel.edit: moves the free channels toward 0.5
    with noise (a model that knows where the optimum is)."""

    def __init__(self):
        self.calls = []

    def edit(self, start, mask, values, noise_level, seed):
        rng = np.random.default_rng(seed)
        self.calls.append(seed)
        out = start + 0.5 * (0.5 - start) + rng.normal(0, 0.05, start.shape)
        return np.clip(np.where(mask, 9.0, out), -1, 1)  # a careless editor on the mask


def _f(u):
    return -np.sum((np.asarray(u) - 0.5) ** 2, axis=-1)


def test_both_searches_hold_the_constraint_and_never_lose_their_best():
    """Fails if the edit search let the editor's masked values through (the
    stand-in writes 9 there), if CMA-ES moved the held channels, or if a
    best-so-far curve ever fell."""
    d = 12
    mask = np.zeros(d, bool)
    mask[:4] = True
    uc = np.zeros(d)
    uc[:4] = -1.0
    seen = []

    def f(u):
        seen.append(np.asarray(u).copy())
        return _f(u)

    editor = _Editor()
    curve, best = edit_search(editor, f, uc, mask, budget=24, rnd=6, noise_level=2, seed=3)
    assert curve.shape == (24,) and np.all(np.diff(curve) >= 0)
    assert np.all(best[:4] == -1.0) and len(set(editor.calls)) == 4  # a fresh seed per round
    assert all(np.all(u[:, :4] == -1.0) for u in seen)
    seen.clear()
    c2 = cma_search(f, uc, mask, budget=24, rnd=6, sigma0=0.1, seed=0)
    assert c2.shape == (24,) and np.all(np.diff(c2) >= 0)
    assert all(np.all(u[:, :4] == -1.0) for u in seen)
    # both improve on the constrained start
    assert curve[-1] > _f(uc) and c2[-1] > _f(uc)
