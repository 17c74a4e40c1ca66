"""Reverse diffusion for the ensemble: guided sampling and RePaint-style editing.

All functions take per-member batches (E, B, ...) and run every member in
the same batched pass; callers route samples to members.
"""

from __future__ import annotations

import torch

from duo.networks import EnsembleDenoiser
from duo.schedule import DDPMScheduler
from duo.training import autocast


def _eps(
    net: EnsembleDenoiser, u: torch.Tensor, y: torch.Tensor, k: int, scale: float, bf16: bool
) -> torch.Tensor:
    kk = torch.full(y.shape, k, dtype=torch.long, device=u.device)
    with autocast(u.device, bf16):
        return net.guided(u, y, kk, scale).float()


@torch.no_grad()
def sample(
    net: EnsembleDenoiser,
    sched: DDPMScheduler,
    y: torch.Tensor,
    *,
    guidance_scale: float,
    generator: torch.Generator,
    bf16: bool = False,
) -> torch.Tensor:
    """Draw u ~ p_θe(· | y) for every (member e, row b).

    Starts from u_K = clip(z), z ~ N(0, I) (ours: the clip makes the first
    network input follow the training law of u_K, which is clipped too; the
    clip is the schedule's, ``DDPMScheduler.clamp``), then
    K guided reverse steps (Ho et al. 2020, Algorithm 2).

    Args:
        y: (E, B) normalised targets.
    Returns:
        (E, B, d) float32 states of the chain: controls in [-1, 1], or with an
        elite frame its coordinates z (mapped back to u by the caller).
    """
    e, b = y.shape
    shape = (e, b, net.dim)
    u = sched.clamp(torch.randn(shape, generator=generator, device=y.device))
    for k in range(sched.num_steps, 0, -1):
        eps = _eps(net, u, y, k, guidance_scale, bf16)
        noise = torch.randn(shape, generator=generator, device=y.device) if k > 1 else None
        u = sched.step(eps, k, u, noise)
    return u


def repaint_schedule(noise_level: int, resample: int, jump: int) -> list[tuple[int, int]]:
    """Transitions (k_from, k_to) of RePaint's resampling schedule.

    Denoise from ``noise_level`` to 0; every time the chain reaches a multiple
    of ``jump`` (that is at least ``jump`` below ``noise_level``) it is sent
    back up ``jump`` levels, ``resample - 1`` times, so each segment is
    traversed ``resample`` times (Lugmayr et al. 2022, sec. 4.2 and their
    ``jump_length``/``jump_n_sample`` schedule). ``resample = 1`` is plain
    inpainting. A pair with k_to = k_from - 1 is a reverse step, k_to > k_from
    a jump.
    """
    if noise_level < 1 or resample < 1 or jump < 1:
        raise ValueError(
            f"need noise_level, resample, jump >= 1, got {noise_level}, {resample}, {jump}"
        )
    left = {k: resample - 1 for k in range(0, noise_level - jump + 1, jump)}
    out: list[tuple[int, int]] = []
    k = noise_level
    while k > 0:
        out.append((k, k - 1))
        k -= 1
        if left.get(k, 0) > 0:
            left[k] -= 1
            out.append((k, k + jump))
            k += jump
    return out


@torch.no_grad()
def inpaint(
    net: EnsembleDenoiser,
    sched: DDPMScheduler,
    start: torch.Tensor,
    mask: torch.Tensor,
    lower: torch.Tensor,
    upper: torch.Tensor,
    y: torch.Tensor,
    *,
    noise_level: int,
    resample: int,
    jump: int,
    guidance_scale: float,
    generator: torch.Generator,
    bf16: bool = False,
) -> torch.Tensor:
    """Edit controls so the masked channels meet their constraint (RePaint-style).

    The constraint is the box [lower, upper] per channel (equality: lower =
    upper = value; free channels: [-1, 1]); ``project`` = clamp onto it.
    Start from project(start) noised to ``noise_level`` (SDEdit, Meng et al.
    2022), then follow :func:`repaint_schedule`. After each reverse step the
    masked channels are replaced by project(û_0) noised to the new level,
    where û_0 = (u_k - √(1-ᾱ_k) ε̃)/√ᾱ_k is the current clean estimate — for
    equality constraints that is exactly RePaint's "known pixels" (Lugmayr et
    al. 2022, eq. (8)), for bounds it keeps the model's value when it is
    feasible. The caller applies the exact final projection.

    Args:
        start: (E, B, d) controls to edit.
        mask: (E, B, d) bool, constrained channels.
        lower, upper: (E, B, d) bounds, lower <= upper.
        y: (E, B) normalised targets.
    Returns:
        (E, B, d) float32 edited controls (masked channels within float32 of
        the constraint, before the caller's float64 projection).
    """

    def project(x: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(x, upper), lower)

    shape = start.shape
    dev = start.device
    x0 = project(start)
    u = sched.add_noise(x0, torch.randn(shape, generator=generator, device=dev), noise_level)
    for k_from, k_to in repaint_schedule(noise_level, resample, jump):
        if k_to > k_from:
            u = sched.jump(u, k_from, k_to, torch.randn(shape, generator=generator, device=dev))
            continue
        eps = _eps(net, u, y, k_from, guidance_scale, bf16)
        noise = torch.randn(shape, generator=generator, device=dev) if k_from > 1 else None
        ab = float(sched.alpha_bar[k_from])
        u0_hat = sched.clamp((u - (1.0 - ab) ** 0.5 * eps) / ab**0.5)
        u = sched.step(eps, k_from, u, noise)
        known = project(u0_hat)
        if k_to > 0:
            known = sched.add_noise(
                known, torch.randn(shape, generator=generator, device=dev), k_to
            )
        u = torch.where(mask, known, u)
    return project(u)
