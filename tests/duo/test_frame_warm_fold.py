"""``frame_warm_fold`` (ours, off by default): with the elite frame and a warm
start, each refit folds the change of frame into the denoisers' layers that
read the noisy state, so the warm network's function of u is what it was.

Every test here was seen to fail once on a deliberately broken variant,
named in its docstring (the variant was applied by hand and reverted).
"""

import copy

import numpy as np
import pytest
import torch

from duo import DUO, DUOConfig, make_benchmark
from duo.served import to_frame

DIM = 6
TINY = dict(denoiser_width=16, surrogate_width=16, denoiser_steps=30, surrogate_steps=20,
            batch_size=32, threads=1)


def _tell(opt, n, seed):
    u = np.random.default_rng(seed).uniform(-1, 1, (n, DIM))
    opt.tell(u, make_benchmark("ackley_sr", DIM, seed=0).evaluate(u).values)
    return u


def _states(opt, u):
    """u (B, d) in the optimizer's current frame, as the (E, B, d) float32 input."""
    z = to_frame(u, opt._stats)
    e = opt.config.n_denoisers
    return torch.as_tensor(z, dtype=torch.float32).expand(e, -1, -1).contiguous()


def test_a_refit_folds_the_new_frame_into_the_input_layer_and_the_skip():
    """With ``denoiser_steps = 0`` a refit changes nothing but the frame (and
    the fold): on the same controls u, the input layer's pre-activation of u
    in the new frame after the refit equals that of u in the old frame before
    it (float32 tolerance), and so does the whole network's output (the skip
    path folded too). The frame did move (the unfolded network differs), and
    without the option the refit leaves the weights as they were.

    Broken variant, seen to fail: the shift's sign flipped, (m - m')/S in
    ``DUO._fold_frame`` (pre-activations off by about 1)."""
    kw = dict(TINY, elite_frame=True, frame_warm_fold=True, denoiser_steps=0,
              denoiser_skip=True, seed=3)
    opt = DUO(DUOConfig.preset("test", dim=DIM, **kw))
    assert opt.config.warm_start
    _tell(opt, 60, 0)
    opt.fit()
    probe = np.random.default_rng(9).uniform(-1, 1, (50, DIM))
    x_old, old_stats = _states(opt, probe), dict(opt._stats)
    before = copy.deepcopy(opt._denoiser)
    _tell(opt, 60, 1)
    opt.fit()
    x_new = _states(opt, probe)
    moved = np.abs(np.subtract(opt._stats["frame_mean"], old_stats["frame_mean"]))
    assert moved.max() > 0.05 and opt._stats["frame_scale"] != old_stats["frame_scale"]
    y = torch.full(x_new.shape[:2], 0.7)
    k = torch.full(x_new.shape[:2], 5, dtype=torch.int64)
    with torch.no_grad():
        pre_old, pre_new = before.inp(x_old), opt._denoiser.inp(x_new)
        assert (pre_old - before.inp(x_new)).abs().max() > 0.1  # the frame change matters
        torch.testing.assert_close(pre_new, pre_old, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(opt._denoiser(x_new, y, k), before(x_old, y, k),
                                   rtol=1e-5, atol=1e-5)
    off = DUO(DUOConfig.preset("test", dim=DIM, **{**kw, "frame_warm_fold": False}))
    _tell(off, 60, 0)
    off.fit()
    kept = copy.deepcopy(off._denoiser.state_dict())
    _tell(off, 60, 1)
    off.fit()
    for name, w in off._denoiser.state_dict().items():
        assert torch.equal(w, kept[name]), name


def test_the_fold_is_inert_without_a_warm_start_or_a_frame():
    """``frame_warm_fold`` with ``warm_start = False``, or without the frame,
    proposes bit for bit what the same DUO without it proposes.

    Broken variant, seen to fail: the fold applied after every refit's
    network choice (``if`` for ``elif`` in ``DUO.fit``), so a cold start folds
    its fresh network too (57 of 144 coordinates differ)."""
    for extra in (dict(elite_frame=True, warm_start=False), dict(elite_frame=False)):
        got = []
        for fold in (False, True):
            opt = DUO(DUOConfig.preset("test", dim=DIM, seed=5, frame_warm_fold=fold,
                                       **TINY, **extra))
            _tell(opt, 40, 0)
            first = opt.ask(12)
            opt.tell(first, make_benchmark("ackley_sr", DIM, seed=0).evaluate(first).values)
            got.append(np.concatenate([first, opt.ask(12)]))
        np.testing.assert_array_equal(got[0], got[1])


def test_the_fold_is_a_bool_and_off_in_the_papers_duo():
    """Broken variant, seen to fail: ``frame_warm_fold`` left out of
    ``PAPER_ALGORITHM`` (``paper_duo`` then accepts it)."""
    with pytest.raises(ValueError, match="frame_warm_fold"):
        DUOConfig.preset("test", dim=DIM, frame_warm_fold=1)
    with pytest.raises(ValueError, match="frame_warm_fold"):
        DUOConfig.paper_duo("test", dim=DIM, frame_warm_fold=True)
    assert not DUOConfig.preset("test", dim=DIM, frame_warm_fold=True).is_paper_algorithm
    assert DUOConfig.paper_duo("test", dim=DIM).frame_warm_fold is False
