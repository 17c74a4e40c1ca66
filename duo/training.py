"""Training loops for the batched ensembles (one optimizer step = all members).

Each member draws its own minibatch indices, steps, noise and dropout mask,
so members differ by data order as well as by initialisation. Member losses
are summed (not averaged) so that member e's gradient is exactly the
gradient of its own loss, as for E separately trained models; Adam is
elementwise, so one Adam over the stacked weights equals E Adams.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from duo.networks import EnsembleDenoiser, EnsembleSurrogate
from duo.schedule import DDPMScheduler


def make_adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel: one pass over each stacked weight instead of
    ~10 elementwise passes (5x faster on the 2-core CPU at width 512, where
    the foreach Adam took as long as the matmuls)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def autocast(device: torch.device, enabled: bool) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` when enabled, else a no-op context."""
    if not enabled:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def denoiser_loss(
    net: EnsembleDenoiser,
    sched: DDPMScheduler,
    u: torch.Tensor,
    y: torch.Tensor,
    batch_size: int,
    cond_dropout: float,
    generator: torch.Generator,
) -> torch.Tensor:
    """(E,) per-member DDPM loss E||ε - ε_θ(u_k, y, k)||² on fresh minibatches.

    u: (N, d) clean controls, y: (N,) normalised values (paper eq. (ddom_loss),
    data drawn uniformly, k uniform in 1..K, condition dropped per sample with
    probability ``cond_dropout``).
    """
    e, dev = net.n_members, u.device
    idx = torch.randint(0, u.shape[0], (e, batch_size), generator=generator, device=dev)
    k = torch.randint(1, sched.num_steps + 1, (e, batch_size), generator=generator, device=dev)
    eps = torch.randn((e, batch_size, u.shape[1]), generator=generator, device=dev)
    drop = torch.rand((e, batch_size), generator=generator, device=dev) < cond_dropout
    u_k = sched.add_noise(u[idx], eps, k)
    pred = net(u_k, y[idx], k, drop)
    return (pred.float() - eps).pow(2).mean(dim=(1, 2))


def train_denoisers(
    net: EnsembleDenoiser,
    sched: DDPMScheduler,
    u: torch.Tensor,
    y: torch.Tensor,
    *,
    steps: int,
    batch_size: int,
    lr: float,
    cond_dropout: float,
    generator: torch.Generator,
    bf16: bool = False,
) -> np.ndarray:
    """Train all E denoisers for ``steps`` Adam steps; returns (E,) final losses.

    The returned loss is the mean over the last min(50, steps) steps, per member.
    """
    opt = make_adam(net.parameters(), lr)
    tail = []
    net.train()
    for s in range(steps):
        with autocast(u.device, bf16):
            losses = denoiser_loss(net, sched, u, y, batch_size, cond_dropout, generator)
        opt.zero_grad(set_to_none=True)
        losses.sum().backward()
        opt.step()
        if s >= steps - 50:
            tail.append(losses.detach())
    net.eval()
    return torch.stack(tail).mean(0).cpu().numpy() if tail else np.zeros(net.n_members)


def train_surrogates(
    net: EnsembleSurrogate,
    u: torch.Tensor,
    y: torch.Tensor,
    *,
    steps: int,
    batch_size: int,
    lr: float,
    generator: torch.Generator,
    bf16: bool = False,
) -> np.ndarray:
    """MSE-train all J surrogates on (u (N, d), y (N,)); returns (J,) final losses."""
    opt = make_adam(net.parameters(), lr)
    j, dev = net.n_members, u.device
    tail = []
    net.train()
    for s in range(steps):
        idx = torch.randint(0, u.shape[0], (j, batch_size), generator=generator, device=dev)
        with autocast(dev, bf16):
            pred = net(u[idx])
        losses = (pred.float() - y[idx]).pow(2).mean(dim=1)
        opt.zero_grad(set_to_none=True)
        losses.sum().backward()
        opt.step()
        if s >= steps - 50:
            tail.append(losses.detach())
    net.eval()
    return torch.stack(tail).mean(0).cpu().numpy() if tail else np.zeros(j)
