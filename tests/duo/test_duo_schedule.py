"""DDPM schedule: ᾱ_K ≈ 0, forward and reverse formulas against closed forms."""

import numpy as np
import pytest
import torch

from duo.sampling import repaint_schedule
from duo.schedule import DDPMScheduler

#: float64 arithmetic on both sides; only summation order differs
CLOSED_FORM_TOL = 1e-12


def test_alpha_bar_K_is_close_to_zero_and_monotone():
    s = DDPMScheduler(64)
    ab = s.alpha_bar.numpy()
    assert ab[0] == 1.0
    assert np.all(np.diff(ab) < 0)
    # at √ᾱ_K < 0.01 the signal left in u_K is below 1 % of the control
    assert ab[-1] < 1e-4
    assert np.sqrt(ab[-1]) < 0.01


def test_schedule_is_linear_with_documented_range():
    s = DDPMScheduler(64)
    b = s.betas.numpy()[1:]
    assert b[0] == pytest.approx(1e-4 * 1000 / 64)
    assert b[-1] == pytest.approx(0.02 * 1000 / 64)
    assert np.allclose(np.diff(b), np.diff(b)[0], rtol=1e-10)
    assert np.allclose(s.alpha_bar.numpy(), np.cumprod(np.r_[1.0, 1.0 - b]), rtol=CLOSED_FORM_TOL)


def test_ho_raw_range_at_64_steps_would_not_reach_noise():
    # the reason for the rescaled range: Ho's T=1000 betas at K=64 keep ᾱ_K far from 0
    s = DDPMScheduler(64, beta_start=1e-4, beta_end=0.02)
    assert s.alpha_bar[-1] > 0.4


def test_add_noise_matches_closed_form_and_clips():
    s = DDPMScheduler(64)
    g = torch.Generator().manual_seed(0)
    u0 = torch.rand(500, 3, generator=g, dtype=torch.float64) * 2 - 1
    eps = torch.randn(500, 3, generator=g, dtype=torch.float64)
    k = torch.randint(1, 65, (500,), generator=g)
    out = s.add_noise(u0, eps, k).numpy()
    ab = s.alpha_bar.numpy()[k.numpy()][:, None]
    ref = np.clip(np.sqrt(ab) * u0.numpy() + np.sqrt(1 - ab) * eps.numpy(), -1, 1)
    assert np.allclose(out, ref, atol=CLOSED_FORM_TOL)
    assert out.min() >= -1 and out.max() <= 1
    assert np.any(np.abs(out) == 1.0)  # clipping is active at high noise


def test_reverse_step_with_true_noise_is_the_posterior_mean():
    """With ε_θ = the true ε, Algorithm 2's mean equals q(u_{k-1}|u_k,u_0)'s mean (Ho eq. 7)."""
    s = DDPMScheduler(64)
    rng = np.random.default_rng(1)
    for k in (2, 10, 40):
        ab, ab_prev, beta = (float(s.alpha_bar[k]), float(s.alpha_bar[k - 1]), float(s.betas[k]))
        u0 = rng.uniform(-0.3, 0.3, 50)
        eps = rng.normal(0, 0.2, 50)
        uk = np.sqrt(ab) * u0 + np.sqrt(1 - ab) * eps
        assert np.abs(uk).max() < 1  # no clipping, so the closed form applies
        zero = torch.zeros(50, dtype=torch.float64)
        mean = s.step(torch.as_tensor(eps), k, torch.as_tensor(uk), zero).numpy()
        post = (np.sqrt(ab_prev) * beta / (1 - ab)) * u0 + (
            np.sqrt(1 - beta) * (1 - ab_prev) / (1 - ab)
        ) * uk
        inside = np.abs(post) < 1
        assert np.allclose(mean[inside], post[inside], atol=1e-12)


def test_reverse_step_noise_scale_and_last_step():
    s = DDPMScheduler(64)
    u = torch.zeros(4, dtype=torch.float64)
    z = torch.full((4,), 0.1, dtype=torch.float64)
    eps = torch.zeros(4, dtype=torch.float64)
    assert np.allclose(s.step(eps, 5, u, z).numpy(), np.sqrt(float(s.betas[5])) * 0.1, atol=1e-15)
    # k = 1: no noise, returns the denoised mean; noise may be omitted
    assert np.allclose(s.step(eps, 1, u, None).numpy(), 0.0)
    with pytest.raises(ValueError):
        s.step(eps, 3, u, None)
    with pytest.raises(ValueError):
        s.step(eps, 65, u, z)


def test_jump_composes_forward_steps():
    s = DDPMScheduler(64)
    u = torch.full((3,), 0.5, dtype=torch.float64)
    z = torch.zeros(3, dtype=torch.float64)
    out = s.jump(u, 10, 14, z)
    ratio = float(np.prod(1 - s.betas.numpy()[11:15]))
    assert np.allclose(out.numpy(), np.sqrt(ratio) * 0.5, atol=CLOSED_FORM_TOL)


@pytest.mark.parametrize(
    "kw", [{"num_steps": 0}, {"beta_start": 0.5, "beta_end": 0.1}, {"clip": 0}]
)
def test_bad_schedule_raises(kw):
    with pytest.raises(ValueError):
        DDPMScheduler(**{"num_steps": 64, **kw})


def test_repaint_schedule_structure():
    plain = repaint_schedule(8, 1, 2)
    assert plain == [(k, k - 1) for k in range(8, 0, -1)]
    sched = repaint_schedule(8, 3, 2)
    k = 8
    for a, b in sched:  # a connected walk ending at 0
        assert a == k
        k = b
    assert k == 0
    jumps = [(a, b) for a, b in sched if b > a]
    # every multiple of the jump length up to 8-2 is revisited resample-1 = 2 times
    assert sorted(a for a, _ in jumps) == [0, 0, 2, 2, 4, 4, 6, 6]
    assert all(b - a == 2 for a, b in jumps)
    with pytest.raises(ValueError):
        repaint_schedule(0, 1, 1)


def test_effective_noise_is_the_drawn_noise_unless_clipped_and_makes_x0_exact():
    """Where the forward process did not clip, ε_eff is the drawn ε; where it did,
    ε_eff (not ε) is the noise for which x̂_0 = (u_k - √(1-ᾱ) ε)/√ᾱ returns u_0."""
    s = DDPMScheduler(64)
    g = torch.Generator().manual_seed(3)
    u0 = (torch.rand(500, 6, generator=g, dtype=torch.float64) * 2 - 1) * 0.95
    eps = torch.randn(500, 6, generator=g, dtype=torch.float64)
    k = torch.randint(1, 65, (500,), generator=g)
    u_k = s.add_noise(u0, eps, k)
    eff = s.effective_noise(u0, u_k, k)
    ab = s.alpha_bar[k].unsqueeze(-1)
    clipped = u_k.abs() >= 1.0
    assert clipped.any() and (~clipped).any()
    assert torch.allclose(eff[~clipped], eps[~clipped], rtol=0, atol=1e-9)
    assert not torch.allclose(eff[clipped], eps[clipped])
    # a clipped state holds less noise than was drawn, never more
    assert torch.all(eff[clipped].abs() <= eps[clipped].abs() + 1e-12)
    x0 = (u_k - (1 - ab).sqrt() * eff) / ab.sqrt()
    assert torch.allclose(x0, u0, rtol=0, atol=1e-9)
    x0_drawn = (u_k - (1 - ab).sqrt() * eps) / ab.sqrt()
    assert not torch.allclose(x0_drawn, u0, rtol=0, atol=1e-3)
