"""Ensembles of residual MLPs stored as ONE batched model.

Every weight has a leading member axis E: a layer is one ``torch.baddbmm``
over (E, B, in) @ (E, in, out) for all members, instead of a Python loop over
E modules. Member e's slice is exactly the e-th separate model (same maths,
same gradients — see tests/duo/test_networks.py), because nothing mixes
members: losses are summed over members and Adam is elementwise.

Architecture (ours; the paper defers "remaining hyperparameter details" to its
code, which is not public):
  * denoiser ε_θ(u, y, k): input layer d -> W, plus a conditioning vector
    c = emb_k + emb_y added to the hidden state and to the inner activation
    of every residual block; blocks h <- h + L2(silu(L1(silu(h)) + c));
    output silu(h) -> d, plus a linear skip u -> d where W < d (ours: without
    it the last layer maps W to d, so for W < d the predicted noise lies in
    a W-dimensional subspace and cannot match Gaussian noise in d; with it
    ε̂ has full rank d at every width). emb_k: sinusoidal features of k -> MLP(W, W);
    emb_y: MLP(1 -> W -> W) of the normalised y, replaced per sample by a
    learned null token when the condition is dropped (classifier-free
    guidance, Ho & Salimans 2021).
  * surrogate f̂_ψ(u): the same residual trunk without conditioning, -> 1.
The step embedding is evaluated once per step value (a (E, K+1, W) table)
and gathered, so its two W x W matmuls cost nothing per sample.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn
from torch.nn import functional as F


class BatchedLinear(nn.Module):
    """E independent affine maps: (E, B, n_in) -> (E, B, n_out).

    Parameters: ``weight`` (E, n_in, n_out), ``bias`` (E, 1, n_out),
    initialised like ``torch.nn.Linear`` (uniform ±1/√n_in) per member.
    """

    def __init__(
        self, n_members: int, n_in: int, n_out: int, generator: torch.Generator | None = None
    ) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        w = torch.empty(n_members, n_in, n_out).uniform_(-bound, bound, generator=generator)
        b = torch.empty(n_members, 1, n_out).uniform_(-bound, bound, generator=generator)
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(b)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)

    def matmul_flops(self, batch: int) -> int:
        """Forward multiply-add FLOPs for ``batch`` rows per member, all members."""
        e, n_in, n_out = self.weight.shape
        return 2 * e * batch * n_in * n_out


def sinusoidal_features(k: torch.Tensor, dim: int) -> torch.Tensor:
    """Transformer-style features of the step index (Vaswani et al. 2017, sec. 3.5).

    k: (...,) step values; returns (..., dim) float32 [sin(k ω_i), cos(k ω_i)],
    ω_i = 10000^(-i/(dim/2)).
    """
    half = dim // 2
    freqs = torch.exp(
        -math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=k.device) / half
    )
    ang = k.to(torch.float32).unsqueeze(-1) * freqs
    return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)


class _Trunk(nn.Module):
    """Residual blocks h <- h + L2(silu(L1(silu(h)) + c)), c optional (E, B, W)."""

    def __init__(
        self, n_members: int, width: int, n_blocks: int, generator: torch.Generator | None
    ) -> None:
        super().__init__()
        self.inner = nn.ModuleList(
            BatchedLinear(n_members, width, width, generator) for _ in range(n_blocks)
        )
        self.outer = nn.ModuleList(
            BatchedLinear(n_members, width, width, generator) for _ in range(n_blocks)
        )

    def forward(self, h: torch.Tensor, c: torch.Tensor | None) -> torch.Tensor:
        for l1, l2 in zip(self.inner, self.outer, strict=True):
            z = l1(F.silu(h))
            if c is not None:
                z = z + c
            h = h + l2(F.silu(z))
        return h


class EnsembleDenoiser(nn.Module):
    """E conditional noise predictors ε_θe(u, y, k) evaluated in one pass.

    Args:
        n_members: E.
        dim: d, control dimension.
        width: W, hidden width.
        n_blocks: residual blocks.
        num_steps: K (size of the step-embedding table).
        emb_dim: sinusoidal feature count for k.
        generator: torch generator for the initialisation (seeded runs).
        skip: add the linear path u -> ε (full rank at any width; see the
            module docstring). None (default): only where ``width < dim``,
            so a net wide enough to be full rank is unchanged. ``False`` with
            ``width < dim`` is refused.
    """

    def __init__(
        self,
        n_members: int,
        dim: int,
        width: int,
        n_blocks: int,
        num_steps: int,
        emb_dim: int = 64,
        generator: torch.Generator | None = None,
        skip: bool | None = None,
    ) -> None:
        super().__init__()
        if skip is None:
            skip = width < dim
        if not skip and width < dim:
            raise ValueError(
                f"denoiser width {width} < dim {dim} without the skip path: the predicted "
                "noise would be confined to a width-dimensional subspace (rank-deficient)"
            )
        self.n_members, self.dim, self.width, self.num_steps = n_members, dim, width, num_steps
        g = generator
        self.inp = BatchedLinear(n_members, dim, width, g)
        self.k_in = BatchedLinear(n_members, emb_dim, width, g)
        self.k_out = BatchedLinear(n_members, width, width, g)
        self.y_in = BatchedLinear(n_members, 1, width, g)
        self.y_out = BatchedLinear(n_members, width, width, g)
        self.null = nn.Parameter(torch.empty(n_members, 1, width).normal_(0.0, 1.0, generator=g))
        self.trunk = _Trunk(n_members, width, n_blocks, g)
        self.out = BatchedLinear(n_members, width, dim, g)
        self.skip = BatchedLinear(n_members, dim, dim, g) if skip else None
        self.register_buffer(
            "k_features",
            sinusoidal_features(torch.arange(num_steps + 1), emb_dim),
            persistent=False,
        )

    def forward(
        self, u: torch.Tensor, y: torch.Tensor, k: torch.Tensor, drop: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Predicted noise.

        Args:
            u: (E, B, d) noisy controls.
            y: (E, B) normalised targets (dataset min -> 0, max -> 1).
            k: (E, B) int64 steps in 1..K.
            drop: (E, B) bool, True where the condition is replaced by the null
                token; None = keep all.
        Returns:
            (E, B, d) ε prediction.
        """
        e = self.n_members
        feats = self.k_features.unsqueeze(0).expand(e, -1, -1)
        table = self.k_out(F.silu(self.k_in(feats)))  # (E, K+1, W)
        emb_k = torch.gather(table, 1, k.unsqueeze(-1).expand(-1, -1, self.width))
        emb_y = self.y_out(F.silu(self.y_in(y.unsqueeze(-1))))
        if drop is not None:
            emb_y = torch.where(drop.unsqueeze(-1), self.null.to(emb_y.dtype), emb_y)
        c = emb_k + emb_y
        h = self.trunk(self.inp(u) + c, c)
        out = self.out(F.silu(h))
        if self.skip is not None:
            out = out + self.skip(u)
        return out

    @torch.no_grad()
    def fold_input(self, gain: torch.Tensor, shift: torch.Tensor) -> None:
        """Re-express the layers that read the noisy state for a change of its
        coordinates x = gain·x' + shift (elementwise, (d,) each): the input
        layer x W + b becomes x' (diag(gain) W) + (b + shift W), and so does
        the linear skip where there is one, so every member maps x' as it
        mapped x. In place; the rest of the network is untouched."""
        gain = gain.to(self.inp.weight.device, self.inp.weight.dtype)
        shift = shift.to(self.inp.weight.device, self.inp.weight.dtype)
        for layer in (self.inp, self.skip):
            if layer is None:
                continue
            # bias first: it needs the weight before the gain
            layer.bias.add_(torch.einsum("i,eio->eo", shift, layer.weight).unsqueeze(1))
            layer.weight.mul_(gain.view(1, -1, 1))

    def guided(
        self, u: torch.Tensor, y: torch.Tensor, k: torch.Tensor, scale: float
    ) -> torch.Tensor:
        """Classifier-free guided noise ε̃ = (1+w) ε(u,y,k) - w ε(u,∅,k).

        One forward pass over the concatenated conditional and null batch
        (Ho & Salimans 2021, eq. (6)); shapes as in :meth:`forward`.
        """
        if scale == 0.0:
            return self(u, y, k)
        b = u.shape[1]
        drop = torch.zeros(u.shape[0], 2 * b, dtype=torch.bool, device=u.device)
        drop[:, b:] = True
        eps = self(torch.cat([u, u], 1), torch.cat([y, y], 1), torch.cat([k, k], 1), drop)
        return (1.0 + scale) * eps[:, :b] - scale * eps[:, b:]

    def matmul_flops(self, batch: int) -> int:
        """Forward matmul FLOPs of one call with ``batch`` rows per member."""
        per_row = [self.inp, self.y_in, self.y_out, self.out, *self.trunk.inner, *self.trunk.outer]
        if self.skip is not None:
            per_row.append(self.skip)
        table = [self.k_in, self.k_out]
        return sum(m.matmul_flops(batch) for m in per_row) + sum(
            m.matmul_flops(self.num_steps + 1) for m in table
        )


class EnsembleSurrogate(nn.Module):
    """E regression MLPs f̂_ψj(u) -> scalar, evaluated in one pass.

    forward: u (E, B, d) -> (E, B) predictions (in the units they were
    trained on; the optimizer standardises y).
    """

    def __init__(
        self,
        n_members: int,
        dim: int,
        width: int,
        n_blocks: int,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.n_members, self.dim, self.width = n_members, dim, width
        self.inp = BatchedLinear(n_members, dim, width, generator)
        self.trunk = _Trunk(n_members, width, n_blocks, generator)
        self.out = BatchedLinear(n_members, width, 1, generator)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        h = self.trunk(self.inp(u), None)
        return self.out(F.silu(h)).squeeze(-1)

    def matmul_flops(self, batch: int) -> int:
        mods = [self.inp, self.out, *self.trunk.inner, *self.trunk.outer]
        return sum(m.matmul_flops(batch) for m in mods)


def member_slice(net: nn.Module, index: int) -> nn.Module:
    """A one-member copy of ``net`` holding member ``index``'s weights.

    The copy is a separate model (its own parameters), used to check the
    batched ensemble against E separate models and to benchmark the loop.
    """
    single = copy.deepcopy(net)
    with torch.no_grad():
        for p in single.parameters(recurse=True):
            p.data = p.data[index : index + 1].clone()
    single.n_members = 1
    return single
