"""The DDPM noise schedule: forward noising, the reverse step, RePaint jumps.

The scheduler owns the schedule (as diffusers' schedulers do); networks are
plain modules and the optimizer combines the two. Steps are numbered
k = 1..K as in the paper; index 0 of every table is the clean level
(ᾱ_0 = 1), so ``alpha_bar[k]`` reads like the equations.

Schedule (ours, paper says only "K = 64, linear variance schedule"): β_k
linear from ``1e-4·1000/K`` to ``0.02·1000/K``, i.e. Ho et al.'s (2020)
linear schedule for T = 1000 rescaled to K steps (the rescaling of Nichol &
Dhariwal 2021, "Improved DDPM", sec. 3.2). Ho's raw range at K = 64 would
leave ᾱ_K ≈ 0.5, so sampling would start from the wrong law; the rescaled
range gives ᾱ_64 ≈ 1.2e-5 (√ᾱ_64 ≈ 3.5e-3).
"""

from __future__ import annotations

import copy

import torch


class DDPMScheduler:
    """Linear-β DDPM schedule with clipping to ``[-clip, clip]``.

    Args:
        num_steps: K, number of diffusion steps (paper: 64).
        beta_start, beta_end: β_1 and β_K; None picks the rescaled Ho et al.
            range above.
        clip: bound of the control box; noisy controls are clipped to it
            (paper, forward process and reverse step). :meth:`bounded` gives
            a copy clipped to per-coordinate bounds instead (the elite frame,
            where the box [-1, 1]^d is a per-coordinate interval of z).
    """

    def __init__(
        self,
        num_steps: int = 64,
        beta_start: float | None = None,
        beta_end: float | None = None,
        clip: float = 1.0,
    ) -> None:
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")
        scale = 1000.0 / num_steps
        beta_start = 1e-4 * scale if beta_start is None else float(beta_start)
        beta_end = 0.02 * scale if beta_end is None else float(beta_end)
        if not 0.0 < beta_start <= beta_end < 1.0:
            raise ValueError(f"need 0 < beta_start <= beta_end < 1, got {beta_start}, {beta_end}")
        if clip <= 0:
            raise ValueError(f"clip must be > 0, got {clip}")
        self.num_steps = int(num_steps)
        self.beta_start = beta_start
        self.beta_end = beta_end
        self.clip = float(clip)
        betas = torch.linspace(beta_start, beta_end, num_steps, dtype=torch.float64)
        #: (K+1,) float64, β_k with β_0 = 0
        self.betas = torch.cat([torch.zeros(1, dtype=torch.float64), betas])
        #: (K+1,) float64, ᾱ_k = Π_{s<=k} (1 - β_s), ᾱ_0 = 1
        self.alpha_bar = torch.cumprod(1.0 - self.betas, dim=0)
        #: per-coordinate bounds (d,) that replace [-clip, clip], or None
        self.lower: torch.Tensor | None = None
        self.upper: torch.Tensor | None = None

    def bounded(self, lower: torch.Tensor, upper: torch.Tensor) -> DDPMScheduler:
        """A copy of this schedule whose clip is the per-coordinate box
        [lower, upper] (tensors (d,), broadcast over the last axis) instead of
        [-clip, clip]."""
        if lower.shape != upper.shape or lower.ndim != 1 or bool((lower > upper).any()):
            raise ValueError("bounded: need lower <= upper, both of shape (d,)")
        out = copy.copy(self)
        out.lower, out.upper = lower, upper
        return out

    def clamp(self, x: torch.Tensor) -> torch.Tensor:
        """x clipped to the schedule's box: [-clip, clip], or [lower, upper]."""
        if self.lower is None:
            return x.clamp(-self.clip, self.clip)
        lo, hi = self.lower.to(device=x.device, dtype=x.dtype), self.upper.to(
            device=x.device, dtype=x.dtype)
        return torch.maximum(torch.minimum(x, hi), lo)

    def _table(
        self, values: torch.Tensor, k: torch.Tensor | int, like: torch.Tensor
    ) -> torch.Tensor:
        """values[k] cast to ``like``'s dtype/device, broadcastable against it."""
        v = values.to(device=like.device)[torch.as_tensor(k, device=like.device)]
        v = v.to(like.dtype)
        while v.ndim < like.ndim:
            v = v.unsqueeze(-1)
        return v

    def add_noise(
        self, u0: torch.Tensor, noise: torch.Tensor, k: torch.Tensor | int
    ) -> torch.Tensor:
        """Forward process u_k = clip(√ᾱ_k u_0 + √(1-ᾱ_k) ε) (paper, sec. DUO).

        Args:
            u0: (..., d) clean controls in [-1, 1].
            noise: (..., d) standard normal ε.
            k: step per sample, int or integer tensor of shape ``u0.shape[:-1]``.
        """
        ab = self._table(self.alpha_bar, k, u0)
        return self.clamp(ab.sqrt() * u0 + (1.0 - ab).sqrt() * noise)

    def effective_noise(
        self, u0: torch.Tensor, u_k: torch.Tensor, k: torch.Tensor | int
    ) -> torch.Tensor:
        """The noise a (clipped) noisy control carries: (u_k - √ᾱ_k u_0)/√(1-ᾱ_k).

        Equal to the drawn ε where :meth:`add_noise` did not clip; where it
        did, the value for which x̂_0 = (u_k - √(1-ᾱ_k) ε)/√ᾱ_k is u_0 exactly.
        Shapes as in :meth:`add_noise`.
        """
        ab = self._table(self.alpha_bar, k, u0)
        return (u_k - ab.sqrt() * u0) / (1.0 - ab).sqrt()

    def step(
        self, eps: torch.Tensor, k: int, u_k: torch.Tensor, noise: torch.Tensor | None
    ) -> torch.Tensor:
        """One reverse step k -> k-1 (Ho et al. 2020, Algorithm 2; paper, sec. DUO).

        ū = √(ᾱ_{k-1}/ᾱ_k) [u_k - β_k/√(1-ᾱ_k) ε_θ],
        u_{k-1} = clip(ū + √β_k z), with z = 0 at k = 1 (the denoised mean).

        Args:
            eps: (..., d) predicted noise at step k.
            k: the current step, 1..K (one value for the whole batch).
            u_k: (..., d) current noisy controls.
            noise: (..., d) standard normal z; ignored (may be None) at k = 1.
        """
        if not 1 <= k <= self.num_steps:
            raise ValueError(f"step: k must be in 1..{self.num_steps}, got {k}")
        ab_k = float(self.alpha_bar[k])
        ab_prev = float(self.alpha_bar[k - 1])
        beta = float(self.betas[k])
        mean = (ab_prev / ab_k) ** 0.5 * (u_k - beta / (1.0 - ab_k) ** 0.5 * eps)
        if k > 1:
            if noise is None:
                raise ValueError("step: noise is required for k > 1")
            mean = mean + beta**0.5 * noise
        return self.clamp(mean)

    def jump(self, u: torch.Tensor, k_from: int, k_to: int, noise: torch.Tensor) -> torch.Tensor:
        """Re-noise from level k_from to a noisier k_to (RePaint's resampling jump).

        q(u_{k_to} | u_{k_from}) = N(√(ᾱ_{k_to}/ᾱ_{k_from}) u, (1 - ᾱ_{k_to}/ᾱ_{k_from}) I),
        clipped like the forward process (Lugmayr et al. 2022, eq. (8) composed
        over k_to - k_from steps).
        """
        if not 0 <= k_from < k_to <= self.num_steps:
            raise ValueError(
                f"jump: need 0 <= k_from < k_to <= {self.num_steps}, got {k_from}, {k_to}"
            )
        ratio = float(self.alpha_bar[k_to] / self.alpha_bar[k_from])
        return self.clamp(ratio**0.5 * u + (1.0 - ratio) ** 0.5 * noise)
