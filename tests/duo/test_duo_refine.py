"""The project's DUO options that move its proposals toward the incumbent, both
off by default: surrogate-gradient refinement (``refine_steps`` > 0,
``duo.refine``) and the elite frame (``elite_frame``).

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


def test_the_elite_frame_samples_around_the_elite_and_round_trips():
    """With ``elite_frame``: the proposals and the served samples lie in the
    frame's box [m - scale, m + scale] (the denoisers sample in z), and the
    frame survives a bundle (save/load: the same seeded samples and edits) and a
    checkpoint (resume: the same next proposals).

    Broken variants, each seen to fail: the sampler's output not mapped
    back from z (samples outside the frame), and the bundle written without
    the frame's statistics (the loaded model samples elsewhere)."""
    import tempfile
    from pathlib import Path

    opt = DUO(DUOConfig.preset("test", dim=DIM, seed=5, elite_frame=True, elite_fraction=0.2,
                               **TINY))
    _asks(opt, asks=2)
    opt.fit()
    m = np.asarray(opt._stats["frame_mean"])
    scale = np.asarray(opt._stats["frame_scale"])
    lo, hi = np.maximum(m - scale, -1.0) - 1e-6, np.minimum(m + scale, 1.0) + 1e-6
    assert np.all(scale >= 2.0 * 0.05) and np.all(scale < 2.0)  # floored, and it shrank
    u = opt.propose(16)
    assert np.all((u >= lo) & (u <= hi))
    served = opt.served(best=8)
    s = served.sample(32, seed=7)
    assert np.all((s >= lo) & (s <= hi))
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


def test_the_options_are_validated_and_off_in_the_papers_duo():
    """Broken variant, seen to fail: ``PAPER_ALGORITHM`` without the two
    options (``paper_duo`` then accepts ``refine_steps = 5``)."""
    for bad in (dict(refine_steps=-1), dict(refine_steps=True), dict(refine_radius=0.0),
                dict(refine_lr=-1.0), dict(refine_score="lcb"), dict(elite_frame=1),
                dict(elite_fraction=0.0), dict(elite_fraction=1.5), dict(elite_width=0.0),
                dict(elite_floor=float("inf"))):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DUOConfig.preset("test", dim=DIM, **bad)
    for on in (dict(refine_steps=5), dict(elite_frame=True)):
        with pytest.raises(ValueError, match=next(iter(on))):
            DUOConfig.paper_duo("test", dim=DIM, **on)
        assert not DUOConfig.preset("test", dim=DIM, **on).is_paper_algorithm
    with pytest.raises(ValueError, match="no surrogate"):
        DiffBBO(DUOConfig.preset("test", dim=DIM, refine_steps=3))
