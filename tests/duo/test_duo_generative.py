"""The trained denoiser reproduces known distributions and follows its condition."""

import numpy as np
import pytest
import torch

from duo import DUO, DUOConfig
from duo.networks import EnsembleDenoiser
from duo.sampling import sample
from duo.schedule import DDPMScheduler
from duo.training import train_denoisers

MODE_A, MODE_B, WEIGHT_A, MODE_STD = np.array([-0.5, -0.5]), np.array([0.5, 0.5]), 0.7, 0.1
#: 1000 samples: binomial sd of the weight is 0.015; 0.06 leaves room for model error
WEIGHT_TOL = 0.06
#: mode centres recovered within this distance (10 stds of the mode's sample mean)
CENTRE_TOL = 0.1
#: |f(u) - y| averaged over samples; f's spread under the data law is 0.23 (mean abs dev)
COND_TOL = 0.08


@pytest.mark.timeout(120)
def test_denoiser_reproduces_a_two_mode_distribution():
    rng = np.random.default_rng(0)
    n = 4000
    in_a = rng.random(n) < WEIGHT_A
    x = np.where(in_a[:, None], MODE_A, MODE_B) + MODE_STD * rng.standard_normal((n, 2))
    sched = DDPMScheduler(64)
    g = torch.Generator().manual_seed(0)
    net = EnsembleDenoiser(2, 2, 64, 2, 64, emb_dim=16, generator=g)
    train_denoisers(
        net,
        sched,
        torch.tensor(x, dtype=torch.float32),
        torch.ones(n),
        steps=1500,
        batch_size=256,
        lr=2e-3,
        cond_dropout=0.15,
        generator=g,
    )
    out = sample(net, sched, torch.ones(2, 1000), guidance_scale=0.0, generator=g).numpy()
    for member in out:
        da = np.linalg.norm(member - MODE_A, axis=1)
        db = np.linalg.norm(member - MODE_B, axis=1)
        a = da < db
        assert abs(a.mean() - WEIGHT_A) < WEIGHT_TOL
        assert (np.minimum(da, db) < 3.5 * MODE_STD).mean() > 0.9  # mass sits on the modes
        assert np.linalg.norm(member[a].mean(0) - MODE_A) < CENTRE_TOL
        assert np.linalg.norm(member[~a].mean(0) - MODE_B) < CENTRE_TOL


@pytest.mark.timeout(120)
def test_conditioned_samples_hit_the_requested_value():
    rng = np.random.default_rng(1)
    d = 4
    u = rng.uniform(-1, 1, (2000, d))
    y = u.mean(axis=1)  # toy objective f(u) = mean(u)
    cfg = DUOConfig.preset(
        "test",
        dim=d,
        denoiser_width=64,
        denoiser_steps=1500,
        n_denoisers=2,
        n_surrogates=2,
        surrogate_steps=10,
        batch_size=256,
    )
    opt = DUO(cfg)
    opt.tell(u, y)
    opt.fit()
    spread = np.abs(y - y.mean()).mean()
    assert spread > 2.5 * COND_TOL  # the tolerance is a real constraint
    for target in (-0.4, 0.0, 0.3):
        s = opt.sample(400, target, seed=2)
        assert s.shape == (400, d) and np.abs(s).max() <= 1
        assert np.abs(s.mean(axis=1) - target).mean() < COND_TOL
