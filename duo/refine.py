"""Surrogate-gradient refinement of proposed controls (an option of the project's DUO).

After ``DUO.propose`` has selected its top n candidates, :func:`refine` takes
K Adam steps of gradient *ascent* on the surrogate ensemble's score w.r.t.
the controls, as DiBO's local search climbs its posterior
(``duo.dibo``): the score is the UCB μ + κσ over the J members (κ = 0: the
mean μ), in the standardised units the surrogates were trained on (a
positive affine map of objective units, so the same climb). After every step
each candidate is projected onto its trust region: the L2 ball of radius ρ
around where it started, then the box [-1, 1]^d (the box clip only moves a
coordinate toward its start, so the result stays in the ball). The
best-scoring iterate of each candidate is kept, so no candidate's score
goes down. Deterministic: no random stream is drawn.
"""

from __future__ import annotations

import numpy as np
import torch

from duo.networks import EnsembleSurrogate
from duo.training import autocast


def surrogate_score(net: EnsembleSurrogate, u: torch.Tensor, kappa: float,
                    bf16: bool = False) -> torch.Tensor:
    """(B,) μ + κσ of the J members at u (B, d), in the surrogates' units
    (σ: population standard deviation over members, as ``predict``'s)."""
    j = net.n_members
    with autocast(u.device, bf16):
        pred = net(u.unsqueeze(0).expand(j, -1, -1)).float()
    mu = pred.mean(0)
    if kappa == 0.0:
        return mu
    return mu + kappa * pred.std(0, unbiased=False)


def project(u: torch.Tensor, start: torch.Tensor, radius: float) -> torch.Tensor:
    """Onto the L2 ball of ``radius`` around ``start`` (rowwise), then the box."""
    step = u - start
    norm = step.norm(dim=-1, keepdim=True)
    shrink = torch.clamp(radius / norm.clamp_min(1e-30), max=1.0)
    return (start + step * shrink).clamp(-1.0, 1.0)


def refine(
    net: EnsembleSurrogate,
    controls: np.ndarray,
    *,
    steps: int,
    radius: float,
    lr: float,
    kappa: float,
    device: torch.device | str = "cpu",
    bf16: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Climb the surrogates' score from ``controls`` (B, d) in [-1, 1].

    Args:
        steps: K Adam steps (0 returns the controls unchanged).
        radius: ρ, the trust region's L2 radius in box units.
        lr: Adam's learning rate.
        kappa: κ of μ + κσ (0: μ).
    Returns:
        (refined (B, d) float64, score before (B,), score after (B,)), the
        scores in the surrogates' standardised units; after >= before.
    """
    u0 = np.asarray(controls, dtype=np.float64)
    if steps == 0 or len(u0) == 0:
        return u0.copy(), np.zeros(len(u0)), np.zeros(len(u0))
    dev = torch.device(device)
    start = torch.as_tensor(u0, dtype=torch.float32, device=dev)
    x = start.clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=lr)
    with torch.no_grad():
        best_score = surrogate_score(net, start, kappa, bf16)
    first = best_score.clone()
    best_u = start.clone()
    for _ in range(steps):
        score = surrogate_score(net, x, kappa, bf16)
        (grad,) = torch.autograd.grad(-score.sum(), x)  # ascent; no weight gets a .grad
        x.grad = grad
        opt.step()
        with torch.no_grad():
            x.copy_(project(x, start, radius))
            now = surrogate_score(net, x, kappa, bf16)
            better = now > best_score
            best_score = torch.where(better, now, best_score)
            best_u = torch.where(better.unsqueeze(-1), x, best_u)
    out = best_u.detach().cpu().numpy().astype(np.float64)
    # float32 -> float64 of a point inside the region; unmoved rows are their start exactly
    moved = (best_score > first).cpu().numpy()
    out = np.where(moved[:, None], np.clip(out, -1.0, 1.0), u0)
    return out, first.cpu().numpy().astype(np.float64), best_score.cpu().numpy().astype(np.float64)
