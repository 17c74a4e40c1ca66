"""The project's DUO options that move its proposals toward the incumbent, all
off by default: surrogate-gradient refinement (``refine_steps`` > 0,
``duo.refine``), the elite frame (``elite_frame``) and the uniform share
(``uniform_share``).

Every test here was seen to fail once on a deliberately broken variant,
named in its docstring (the variant was applied by hand and reverted).
"""

import hashlib
import math

import numpy as np
import pytest
import torch

from duo import DUO, DUOConfig, make_benchmark
from duo.diffbbo import DiffBBO
from duo.refine import refine
from duo.served import TrainedModel

DIM = 6
TINY = dict(denoiser_width=16, surrogate_width=16, denoiser_steps=30, surrogate_steps=20,
            batch_size=32, threads=1)


def _asks(opt, asks=3, n=16, d0=40):
    f = make_benchmark("ackley_sr", opt.dim, seed=0)
    out = []
    for i in range(asks):
        u = opt.ask(d0 if i == 0 else n)
        out.append(u)
        opt.tell(u, f.evaluate(u).values)
    return out


def _digest(opt) -> str:
    h = hashlib.sha256()
    for u in _asks(opt):
        h.update(np.ascontiguousarray(u, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def _fitted(**kw) -> DUO:
    opt = DUO(DUOConfig.preset("test", dim=DIM, seed=4, **{**TINY, **kw}))
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (120, DIM))
    opt.tell(u, make_benchmark("ackley_sr", DIM, seed=0).evaluate(u).values)
    opt.fit()
    return opt


#: sha256[:16] of three asks (D_0 of 40, then 16, 16) on ackley_sr-6, computed on
#: the commit before the options existed (23c2917) with torch 2.13.0+cpu
PINNED = {
    "duo_test": "f45088716181c48f",
    "duo_adopted": "3611daf91c915f5c",
    "duo_paper": "bba3d10ec7ff05fe",
}
PINNED_TORCH = "2.13.0+cpu"


@pytest.mark.skipif(torch.__version__ != PINNED_TORCH,
                    reason=f"digests pinned with torch {PINNED_TORCH}")
def test_with_the_options_off_duo_and_duo_paper_propose_what_they_did_before():
    """Bit for bit: the default ``duo`` (test preset), the adopted ``duo``
    (rank ȳ, w = 4, a top window) and ``duo_paper`` give the proposals the
    code gave before refinement and the elite frame existed.

    Broken variant, seen to fail: refinement taking one Adam step when
    ``refine_steps`` is 0 (an off-by-one; ``duo_adopted``'s digest changed).
    A variant that only rounds the selection through float32 does not fail,
    rightly: the samples are float32 already."""
    cfgs = {
        "duo_test": DUOConfig.preset("test", dim=DIM, seed=1, **TINY),
        "duo_adopted": DUOConfig.preset("local", dim=DIM, seed=2, guidance_scale=4.0,
                                        fit_window=50, fit_window_rule="top", **TINY),
        "duo_paper": DUOConfig.paper_duo("test", dim=DIM, seed=3, **TINY),
    }
    got = {k: _digest(DUO(c)) for k, c in cfgs.items()}
    assert got == PINNED
    assert cfgs["duo_paper"].is_paper_algorithm
    assert (cfgs["duo_test"].refine_steps, cfgs["duo_test"].elite_frame) == (0, False)


def test_refinement_climbs_the_surrogates_inside_the_trust_region_and_the_box():
    """Every interior candidate's μ + κσ (objective units, through ``predict``)
    goes up, none goes down (a corner whose uphill points out of the box stays),
    and no candidate leaves the L2 ball of radius ρ around its start or the box.

    Broken variants, each seen to fail: descent instead of ascent (the
    sign of the step flipped: no candidate improves, so the best iterate is the
    start), and the projection onto the ball left out (candidates travel
    0.5 √d at ρ = 0.05 √d)."""
    opt = _fitted()
    rng = np.random.default_rng(1)
    start = rng.uniform(-1, 1, (24, DIM))
    start[:8] = np.sign(start[:8])  # corners of the box
    rho = 0.05 * math.sqrt(DIM)
    out, before, after = refine(opt._surrogate, start, steps=25, radius=rho, lr=0.05,
                                kappa=1.0)
    assert np.all(after >= before) and np.all(after[8:] > before[8:])
    mu0, sd0 = opt.predict(start)
    mu1, sd1 = opt.predict(out)
    assert np.all((mu1 + sd1)[8:] > (mu0 + sd0)[8:])
    assert np.all(mu1 + sd1 >= mu0 + sd0 - 1e-9)
    assert np.all(np.linalg.norm(out - start, axis=1) <= rho * (1 + 1e-5))
    assert np.all(np.abs(out) <= 1.0)
    assert np.linalg.norm(out - start, axis=1).max() > 0.5 * rho  # it does move


def test_duo_refines_its_top_n_and_reports_it():
    """Through ``propose``: the returned controls are the refined ones (within
    ρ of the pre-refinement selection, in the box), the reported μ, σ are theirs
    and the score rose for every one; κ = 0 ("mean") climbs μ.

    Broken variant, seen to fail: ``propose`` returning the unrefined
    selection while reporting the refinement."""
    for score in ("ucb", "mean"):
        opt = _fitted(refine_steps=8, refine_radius=0.1, refine_score=score)
        u = opt.propose(10)
        r, p = opt.last_proposal["refined"], opt.last_proposal
        assert u.shape == (10, DIM) and np.all(np.abs(u) <= 1.0)
        assert np.all(r["moved"] <= 0.1 * (1 + 1e-5)) and r["moved"].max() > 0.05
        assert np.all(r["score_after"] > r["score_before"])
        mu, sigma = opt.predict(u)
        np.testing.assert_allclose(p["mu"], mu)
        np.testing.assert_allclose(p["sigma"], sigma)


def _frame_fitted(seed=5, **kw) -> DUO:
    """A frame DUO after a D_0 of 40 and one batch, refitted: its frame is the
    best 20 % of 56 rows, so most rows lie outside the frame's box."""
    opt = DUO(DUOConfig.preset("test", dim=DIM, seed=seed, elite_frame=True,
                               elite_fraction=0.2, **{**TINY, **kw}))
    _asks(opt, asks=2)
    opt.fit()
    return opt


def _frame_box(opt):
    m = np.asarray(opt._stats["frame_mean"])
    scale = np.asarray(opt._stats["frame_scale"])
    return m, scale


def test_the_elite_frame_round_trips_through_bundles_and_checkpoints():
    """With ``elite_frame``: the frame is floored and shrinks, the proposals and
    served samples lie in the box, and the frame survives a bundle (save/load:
    the same seeded samples and edits) and a checkpoint (resume: the same next
    proposals).

    Broken variant, seen to fail: the bundle written without the frame's
    statistics (the loaded model samples elsewhere)."""
    import tempfile
    from pathlib import Path

    opt = _frame_fitted()
    m, scale = _frame_box(opt)
    assert np.all(scale >= 2.0 * 0.05) and np.all(scale < 2.0)  # floored, and it shrank
    u = opt.propose(16)
    assert np.all(np.abs(u) <= 1.0)
    served = opt.served(best=8)
    s = served.sample(32, seed=7)
    assert np.all(np.abs(s) <= 1.0)
    mask = np.zeros(DIM, bool)
    mask[:2] = True
    start = opt.best()[0][None].repeat(4, 0)
    e = served.edit(start, mask, values=np.full(DIM, 0.3), seed=9)
    assert np.all(e[:, :2] == 0.3)
    with tempfile.TemporaryDirectory() as tmp:
        loaded = TrainedModel.load(served.save(Path(tmp) / "frame.pt"))
    assert loaded.stats["frame_mean"] == opt._stats["frame_mean"]
    np.testing.assert_array_equal(loaded.sample(32, seed=7), s)
    np.testing.assert_array_equal(loaded.edit(start, mask, values=np.full(DIM, 0.3), seed=9), e)
    state = opt.state_dict()
    resumed = DUO.from_state_dict(state)
    np.testing.assert_array_equal(resumed.propose(16), opt.propose(16))


def test_the_elite_frame_samples_near_the_elite_but_not_only_inside_its_box():
    """The served samples centre on the elite (more of their coordinates lie in
    the frame's box than of the fit set's rows, and their median distance to
    the frame's centre m is under 3/4 of the rows'), but the chain is clipped to
    the box [-1, 1] in frame coordinates, not to the frame's own box
    |z| <= 1: some sample coordinates lie outside [m - scale, m + scale], and
    no coordinate sits on the frame's faces (|z| = 1) unless it sits on the
    box's.

    Broken variants, each seen to fail: the chain clipped at |z| <= 1 (the
    unbounded schedule used in frame coordinates: no coordinate outside the
    frame's box); the training rows clipped to |z| <= 1; the served samples
    not mapped back from z (0.64 of their coordinates in the frame's box, as
    many as of the fit set's rows, and a median distance of 1.16 to m)."""
    from duo.served import to_frame

    opt = _frame_fitted(denoiser_steps=300)
    m, scale = _frame_box(opt)
    served = opt.served(best=8)
    s = served.sample(256, seed=3)
    z = to_frame(s, opt._stats)
    on_box = np.abs(np.abs(s) - 1.0) < 1e-9
    assert (np.abs(z) > 1.0 + 1e-6).mean() > 0.02
    assert not np.any((np.abs(np.abs(z) - 1.0) < 1e-6) & ~on_box)
    u_fit, _ = opt._training_set()
    inside_fit = (np.abs(to_frame(u_fit, opt._stats)) <= 1.0).mean()
    assert (np.abs(z) <= 1.0).mean() > inside_fit + 0.1  # 0.88 against 0.64
    d_s = np.median(np.linalg.norm(s - m, axis=1))
    assert d_s < 0.75 * np.median(np.linalg.norm(u_fit - m, axis=1))  # 0.74 against 1.40


def test_the_elite_frame_trains_the_denoisers_on_the_rows_unclipped(monkeypatch):
    """What the denoisers are fitted on, mapped back from frame coordinates, is
    the fit set itself, also the rows outside the frame's box (most of them
    here), and the chain they are trained with is clipped to the box [-1, 1]
    in frame coordinates.

    Broken variant, seen to fail: the training rows clipped to the frame's
    box |z| <= 1 (every row outside it moved onto the frame's faces)."""
    from duo import optimizer as duo_optimizer
    from duo.served import from_frame, to_frame

    seen = {}
    real = duo_optimizer.train_denoisers

    def spy(net, sched, u, y, **kw):
        seen["z"], seen["sched"] = u.detach().numpy().astype(np.float64), sched
        return real(net, sched, u, y, **kw)

    monkeypatch.setattr(duo_optimizer, "train_denoisers", spy)
    opt = _frame_fitted()
    u_fit, _ = opt._training_set()
    outside = (np.abs(to_frame(u_fit, opt._stats)) > 1.0).any(axis=1)
    assert outside.mean() > 0.5
    np.testing.assert_allclose(from_frame(seen["z"], opt._stats), u_fit, atol=1e-5)
    lo, hi = seen["sched"].lower.numpy(), seen["sched"].upper.numpy()
    np.testing.assert_allclose(from_frame(lo, opt._stats), -1.0, atol=1e-5)
    np.testing.assert_allclose(from_frame(hi, opt._stats), 1.0, atol=1e-5)


def test_editing_in_the_elite_frame_can_leave_the_frames_box():
    """Edits at noise level 1 (SDEdit from a barely noised start) of the fit
    set's worst rows, which lie outside the frame's box, stay near their
    starts (median move < 0.05 √d) and keep most of the free coordinates that
    were outside the frame's box outside it; the masked channel is exact.

    Broken variant, seen to fail: editing with the chain clipped at |z| <= 1
    (free channels confined to the frame: every edited coordinate inside its
    box, and the edits moved about 0.24 √d on Ackley-20)."""
    from duo.served import to_frame

    opt = _frame_fitted()
    u_fit, y_fit = opt._training_set()
    worst = u_fit[np.argsort(y_fit, kind="stable")[:16]]
    out0 = np.abs(to_frame(worst, opt._stats)[:, 1:]) > 1.0
    assert out0.mean() > 0.1
    mask = np.zeros(DIM, bool)
    mask[0] = True
    e = opt.served(best=8).edit(worst, mask, values=worst, noise_level=1, seed=2)
    assert np.all(e[:, 0] == worst[:, 0])
    moved = np.linalg.norm(e - worst, axis=1) / math.sqrt(DIM)
    assert np.median(moved) < 0.05
    out1 = np.abs(to_frame(e, opt._stats)[:, 1:]) > 1.0
    assert out1[out0].mean() > 0.5


def test_a_bounded_schedule_clips_per_coordinate_and_leaves_the_original():
    """``DDPMScheduler.bounded`` clips the forward process, the reverse step and
    the jump to its per-coordinate box, and the schedule it came from still
    clips to [-1, 1].

    Broken variant, seen to fail: ``bounded`` setting the bounds on the
    schedule itself (the unbounded original then clips per coordinate)."""
    from duo.schedule import DDPMScheduler

    base = DDPMScheduler(64)
    lo, hi = torch.tensor([-3.0, 0.5]), torch.tensor([2.0, 4.0])
    b = base.bounded(lo, hi)
    x = torch.tensor([[-10.0, 0.0], [10.0, 10.0], [1.5, 1.5]])
    zero = torch.zeros_like(x)
    np.testing.assert_array_equal(b.add_noise(x, zero, 0).numpy(),
                                  [[-3.0, 0.5], [2.0, 4.0], [1.5, 1.5]])
    np.testing.assert_array_equal(base.add_noise(x, zero, 0).numpy(),
                                  [[-1.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    assert torch.all((b.step(zero, 1, x, None) >= lo) & (b.step(zero, 1, x, None) <= hi))
    assert torch.all((b.jump(x, 0, 3, zero) >= lo) & (b.jump(x, 0, 3, zero) <= hi))
    with pytest.raises(ValueError, match="lower <= upper"):
        base.bounded(hi, lo)


def test_the_uniform_share_replaces_the_lowest_scored_of_the_batch():
    """With ``uniform_share`` = 0.2 a batch of 10 is the batch of the same DUO
    without the share in its 8 best-scored rows, and 2 uniform draws in its
    last 2 (flagged in ``last_proposal["uniform"]``, their μ and σ their own).

    Broken variant, seen to fail: the share replacing the best-scored rows
    (chosen[:k]) instead of the lowest-scored."""
    plain, shared = _fitted(elite_frame=True), _fitted(elite_frame=True, uniform_share=0.2)
    a, b = plain.propose(10), shared.propose(10)
    np.testing.assert_array_equal(a[:8], b[:8])
    assert not np.any(np.all(a[8:, None] == b[None, 8:], axis=-1))
    assert list(shared.last_proposal["uniform"]) == [False] * 8 + [True] * 2
    assert "uniform" not in plain.last_proposal
    mu, sigma = shared.predict(b)
    np.testing.assert_allclose(shared.last_proposal["mu"], mu, rtol=1e-5)
    np.testing.assert_allclose(shared.last_proposal["sigma"], sigma, rtol=1e-5)
    assert np.all(np.abs(b) <= 1.0)


def test_the_options_are_validated_and_off_in_the_papers_duo():
    """Broken variants, each seen to fail: ``PAPER_ALGORITHM`` without the
    refinement and frame options (``paper_duo`` then accepts
    ``refine_steps = 5``), and without ``uniform_share`` (it accepts 0.1)."""
    for bad in (dict(refine_steps=-1), dict(refine_steps=True), dict(refine_radius=0.0),
                dict(refine_lr=-1.0), dict(refine_score="lcb"), dict(elite_frame=1),
                dict(elite_fraction=0.0), dict(elite_fraction=1.5), dict(elite_width=0.0),
                dict(elite_floor=float("inf")), dict(uniform_share=0.6),
                dict(uniform_share=-0.1), dict(uniform_share=True)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DUOConfig.preset("test", dim=DIM, **bad)
    for on in (dict(refine_steps=5), dict(elite_frame=True), dict(uniform_share=0.1)):
        with pytest.raises(ValueError, match=next(iter(on))):
            DUOConfig.paper_duo("test", dim=DIM, **on)
        assert not DUOConfig.preset("test", dim=DIM, **on).is_paper_algorithm
    with pytest.raises(ValueError, match="no surrogate"):
        DiffBBO(DUOConfig.preset("test", dim=DIM, refine_steps=3))
