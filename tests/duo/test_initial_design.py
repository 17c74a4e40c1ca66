"""DUO's initial design D_0: uniform on the box by default, or, with the
project's ``initial_sigma`` = σ (off by default), N(0, σ² I) clipped to the
box, the first generation of a centre-started CMA-ES; and random search
with the same law (``sigma``), its control. Through the coordinator: the
options reach the methods that take them and are refused by the others.

Every test here was seen to fail once on a deliberately broken variant,
named in its docstring (the variant was applied by hand and reverted).
"""

import math

import numpy as np
import pytest

from coordinator.config import ConfigError, validate
from coordinator.optimizers import build_optimizer
from duo import DUO, DUOConfig, make_benchmark
from duo.diffbbo import DiffBBO
from duo.random_search import RandomSearch

DIM = 20
TINY = dict(denoiser_width=16, surrogate_width=16, denoiser_steps=20, surrogate_steps=10,
            batch_size=32, threads=1)


def _d0(n=2000, **kw) -> np.ndarray:
    return DUO(DUOConfig.preset("test", dim=DIM, seed=3, **{**TINY, **kw})).ask(n)


def test_the_default_d0_is_uniform_on_the_box():
    """40,000 values: the mean, the variance 1/3 of U(-1, 1) and a flat
    histogram (10 bins, each 10 % ± 0.6 %, about 4 standard errors). Broken
    variant, seen to fail: the default routed to the Gaussian branch with
    σ = 0.577 (same variance; the histogram's outer bins fail)."""
    u = _d0()
    assert u.shape == (2000, DIM) and np.all(np.abs(u) <= 1.0)
    assert abs(u.mean()) < 0.01
    assert abs(u.var() - 1 / 3) < 0.01
    share, _ = np.histogram(u, bins=10, range=(-1, 1))
    np.testing.assert_allclose(share / u.size, 0.1, atol=0.006)


@pytest.mark.parametrize("sigma", [0.3, 1.0])
def _check_clipped_gaussian(u: np.ndarray, sigma: float) -> None:
    assert np.all(np.abs(u) <= 1.0)
    on_face = float(np.mean(np.abs(u) == 1.0))
    expected = math.erfc(1 / sigma / math.sqrt(2))  # 2 Φ(-1/σ)
    assert abs(on_face - expected) < 4 * math.sqrt(expected * (1 - expected) / u.size) + 1e-4
    inside = u[np.abs(u) < 1.0]
    a = 1 / sigma  # the truncated normal N(0, σ²) on (-1, 1): var = σ² (1 - 2a φ(a) / (2Φ(a) - 1))
    phi = math.exp(-a * a / 2) / math.sqrt(2 * math.pi)
    var = sigma**2 * (1 - 2 * a * phi / math.erf(a / math.sqrt(2)))
    assert abs(inside.var() - var) < 0.03 * var
    assert abs(u.mean()) < 4 * sigma / math.sqrt(u.size)
    # coordinate by coordinate: each column's variance, and no correlation
    # between columns (the standard error of a correlation is 1/√n = 0.022)
    col_var = (u**2).mean(axis=0)  # E u² about the known mean 0
    p_out = math.erfc(a / math.sqrt(2))  # the share clipped onto a face
    full = var * (1 - p_out) + p_out
    np.testing.assert_allclose(col_var, full, rtol=0.15)
    r = np.corrcoef(u.T)[~np.eye(u.shape[1], dtype=bool)]
    assert np.max(np.abs(r)) < 0.1


@pytest.mark.parametrize("sigma", [0.3, 1.0])
def test_a_centred_d0_is_a_clipped_gaussian(sigma):
    """N(0, σ²) clipped to [-1, 1]: the share of values on a face is
    2 Φ(-1/σ) (0.09 % at σ = 0.3, 31.7 % at σ = 1), the values inside the
    box follow the truncated normal's variance, the mean is 0, every column
    has the clipped law's second moment and the columns are uncorrelated.
    Broken variants, seen to fail: resampling out-of-box values instead of
    clipping (no value on a face at σ = 1), σ² used as the standard
    deviation (at σ = 0.3 the variance is 0.008 instead of 0.09), and one
    draw repeated across the columns (``normal(size=(n, 1))`` broadcast)."""
    u = _d0(initial_sigma=sigma)
    assert u.shape == (2000, DIM)
    _check_clipped_gaussian(u, sigma)


def test_centred_random_search_draws_the_same_law_every_batch():
    """Random search with ``sigma``: every batch from the clipped Gaussian,
    seeded; the default stays uniform. Broken variant, seen to fail: only
    the first batch centred (a ``_asked`` flag)."""
    rs = RandomSearch(DIM, seed=5, sigma=0.3)
    rs.ask(10)
    _check_clipped_gaussian(rs.ask(2000), 0.3)
    np.testing.assert_array_equal(RandomSearch(DIM, seed=5, sigma=0.3).ask(7),
                                  RandomSearch(DIM, seed=5, sigma=0.3).ask(7))
    assert abs(RandomSearch(DIM, seed=5).ask(2000).var() - 1 / 3) < 0.01
    for bad in (0.0, 2.0, True, float("nan"), "0.3"):
        with pytest.raises(ValueError, match="sigma"):
            RandomSearch(DIM, sigma=bad)


def test_the_centred_d0_is_on_the_seeded_stream_and_resumes():
    """Same seed, same D_0; another seed, another; a restored optimizer draws
    what the uninterrupted one draws next. Broken variant, seen to fail: the
    Gaussian drawn from a fresh ``np.random.default_rng()`` instead of the
    optimizer's stream."""
    a, b = _d0(50, initial_sigma=0.3), _d0(50, initial_sigma=0.3)
    np.testing.assert_array_equal(a, b)
    other = DUO(DUOConfig.preset("test", dim=DIM, seed=4, **TINY, initial_sigma=0.3)).ask(50)
    assert not np.array_equal(a, other)
    cfg = DUOConfig.preset("test", dim=DIM, seed=3, **TINY, initial_sigma=0.3)
    first = DUO(cfg)
    first.ask(10)
    restored = DUO(cfg)
    restored.load_state_dict(first.state_dict())
    np.testing.assert_array_equal(first.ask(10), restored.ask(10))


def test_only_the_first_ask_uses_it():
    """After a successful tell DUO fits and proposes; the option changes D_0
    only (the same data told to two optimizers that never drew a D_0, so
    their streams are in the same state: the same proposals with and
    without it). Broken variant, seen to fail: the initial design returned
    whenever fewer than 100 rows are told."""
    f = make_benchmark("ackley_sr", DIM, seed=0)
    u0 = np.random.default_rng(0).uniform(-1, 1, (60, DIM))
    out = []
    for kw in ({}, dict(initial_sigma=0.3)):
        opt = DUO(DUOConfig.preset("test", dim=DIM, seed=3, **TINY, **kw))
        opt.tell(u0, f.evaluate(u0).values)
        out.append(opt.ask(8))
    np.testing.assert_array_equal(out[0], out[1])


def test_it_is_validated_off_in_the_papers_duo_and_shared_by_diffbbo():
    """Broken variants, seen to fail: ``initial_sigma`` left out of
    ``PAPER_ALGORITHM`` (``paper_duo`` then accepts 0.3), and the check
    without its bool test (it accepts True)."""
    for bad in (0.0, -0.3, 1.5, True, float("nan"), "0.3"):
        with pytest.raises(ValueError, match="initial_sigma"):
            DUOConfig.preset("test", dim=DIM, initial_sigma=bad)
    with pytest.raises(ValueError, match="initial_sigma"):
        DUOConfig.paper_duo("test", dim=DIM, initial_sigma=0.3)
    assert DUOConfig.paper_duo("test", dim=DIM).initial_sigma is None
    assert not DUOConfig.preset("test", dim=DIM, initial_sigma=0.3).is_paper_algorithm
    u = DiffBBO(DUOConfig.preset("test", dim=DIM, seed=3, **TINY, initial_sigma=0.3)).ask(2000)
    assert float(np.std(u)) < 0.35


def _run_config(method: str, options: dict):
    return validate({
        "seed": 3, "torch_threads": 1,
        "objective": {"kind": "benchmark", "name": "ackley", "dim": 4},
        "optimizer": {"method": method, "preset": "test", "options": options},
    })


def test_the_coordinator_passes_the_options_and_refuses_them_elsewhere():
    """``optimizer.options`` reach DUO, Diff-BBO and random search; DiBO
    (its own D_0) and CMA-ES refuse ``initial_sigma``; a bad value is a
    ConfigError, not a run that starts. Broken variant, seen to fail:
    ``_build_random`` dropping its options (the run's D_0 then uniform)."""
    for method in ("duo", "diffbbo"):
        u = build_optimizer(_run_config(method, {"initial_sigma": 0.3}), 4).ask(2000)
        _check_clipped_gaussian(u, 0.3)
    rs = build_optimizer(_run_config("random", {"sigma": 0.3}), 4)
    _check_clipped_gaussian(rs.ask(2000), 0.3)
    for method, options in (("dibo", {"initial_sigma": 0.3}), ("cma", {"initial_sigma": 0.3}),
                            ("random", {"initial_sigma": 0.3}), ("random", {"sigma": 1.5}),
                            ("duo", {"initial_sigma": 0.0})):
        with pytest.raises((ConfigError, ValueError)):
            build_optimizer(_run_config(method, options), 4)
