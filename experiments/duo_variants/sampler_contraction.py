"""Does DUO's sampler reproduce the law of its data, or contract it toward the centre?

    python -m experiments.duo_variants.sampler_contraction [--quick] [--json PATH]
        [--rows 1000] [--dim 216] [--steps 1000,500]
        [--variants local,local-noclip,local-effective,local-probit,local-probit1,long]
        [--laws uniform,offcentre,faces]

A generative optimiser can only move where its samples go. If the trained
DDPM draws controls with a smaller amplitude than the data it was fitted on,
every iteration's data are narrower than the last and the search cannot
reach large activations (on the CyberOctopus the rank reference run's
batches sat at mean |u| 0.30 from iteration 5 to 78, while CMA-ES's best
controls went to 0.51).

The test: fit DUO (``local`` preset; ``--steps`` denoiser, surrogate Adam
steps, ``long`` = 10,000 / 5,000; ``local-noclip``: ``local`` with neither the
forward nor the reverse chain clipped to the box, which the paper's equations
do; ``local-effective``: the denoiser taught the noise the clipped state
carries, ``noise_target = "effective"``; ``local-probit``: the denoisers fitted
and sampled, unclipped, in probit coordinates x = Φ⁻¹((u + 1)/2) / Φ⁻¹(1 - δ),
δ = 10⁻³, and mapped back by u = 2Φ(x Φ⁻¹(1 - δ)) - 1, so that no state is
ever clipped, uniform controls become Gaussian and the faces ±1 sit at
x = ±1, analogous to the logit map RealNVP applies to bounded pixels, Dinh et
al. 2017, sec. 4.1; ``local-probit1``: the same without the division, so
that uniform data have unit variance like the chain's starting noise; its
rows lie outside the box, so they are handed to the model directly, past
``tell``'s box check) on ``--rows`` controls of known law and
draw as many samples at the data's own conditions ȳ with guidance w = 0 (the
model's estimate of the data law itself). Two laws:

* ``uniform``: u ~ U[-1, 1]^d (RMS 0.577, mean |u| 0.5), y a random linear
  function of u (the condition carries little of the law);
* ``offcentre``: u = clip(c + 0.25 z), c a fixed random point with |c_i| ≤ 0.6
  (a narrow cloud away from the origin);
* ``faces``: u = clip(c + 0.1 z), c_i = ±0.85 at random: a cloud near the
  box's faces, where bang-bang controls live (the hand-made reference gait
  has mean |u| 0.67 and 56 % of its channels beyond ±0.9).

It prints, per law and variant: RMS and mean |u| of data and samples, the
ratio of the samples' per-coordinate standard deviation to the data's,
the distance of the samples' mean from the data's mean / sqrt(d), and the
location ratio (the samples' mean projected on the data's: below 1 when the
samples are pulled toward the origin; meaningful for ``offcentre``). A
sampler that reproduces the law gives ratios near 1; a ratio well below 1
is contraction. A deliberately contracting sampler (the samples shrunk by
0.6 toward the data mean) is measured beside them so the figure can tell.
"""

from __future__ import annotations

import time

import numpy as np

from experiments._common import emit, parser


def _law(name: str, n: int, d: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    if name == "uniform":
        u = rng.uniform(-1.0, 1.0, (n, d))
    elif name == "offcentre":
        c = rng.uniform(-0.6, 0.6, d)
        u = np.clip(c + 0.25 * rng.standard_normal((n, d)), -1.0, 1.0)
    elif name == "faces":
        c = np.where(rng.random(d) < 0.5, -0.85, 0.85)
        u = np.clip(c + 0.1 * rng.standard_normal((n, d)), -1.0, 1.0)
    else:
        raise ValueError(name)
    w = rng.standard_normal(d) / np.sqrt(d)
    return u, u @ w


def _stats(u: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    return {
        "rms": float(np.sqrt((u**2).mean())),
        "mean_abs": float(np.abs(u).mean()),
        "std_ratio": float(np.median(u.std(0) / ref.std(0))),
        "mean_shift": float(np.linalg.norm(u.mean(0) - ref.mean(0)) / np.sqrt(u.shape[1])),
        # the samples' mean projected on the data's: 1 = in place, < 1 = pulled
        # toward the origin (meaningful where the data's mean is off the origin)
        "location_ratio": float(u.mean(0) @ ref.mean(0) / (ref.mean(0) @ ref.mean(0))),
        # the share of coordinates on the other side of 0 than the data's mean
        # (meaningful where the data's mean is far off the origin: the faces law)
        "wrong_side": float(np.mean(np.sign(u) != np.sign(ref.mean(0)))),
    }


def _print(name: str, s: dict[str, float], extra: str = "") -> None:
    print(f"  {name:16s} RMS {s['rms']:.3f} mean |u| {s['mean_abs']:.3f} "
          f"std ratio {s['std_ratio']:.2f} mean shift {s['mean_shift']:.3f} "
          f"location ratio {s['location_ratio']:.2f} wrong side {s['wrong_side']:.2f}{extra}",
          flush=True)


PROBIT_DELTA = 1e-3
"""How far inside the box the faces are put before the probit map (u = ±1
would map to ±∞)."""


def _probit_scale() -> float:
    from scipy.stats import norm

    return float(norm.ppf(1.0 - PROBIT_DELTA))


def to_probit(u: np.ndarray, scaled: bool = True) -> np.ndarray:
    """u in [-1, 1] -> x = Φ⁻¹((u + 1)/2) / Φ⁻¹(1 - δ), in [-1, 1] (±1 at the
    faces); without the division (``scaled=False``) in ±Φ⁻¹(1 - δ)."""
    from scipy.stats import norm

    p = np.clip((u + 1.0) / 2.0, PROBIT_DELTA, 1.0 - PROBIT_DELTA)
    return norm.ppf(p) / (_probit_scale() if scaled else 1.0)


def from_probit(x: np.ndarray, scaled: bool = True) -> np.ndarray:
    """The inverse map, x (any real) -> u = 2Φ(x Φ⁻¹(1 - δ)) - 1 (or 2Φ(x) - 1
    unscaled), in (-1, 1)."""
    from scipy.stats import norm

    return 2.0 * norm.cdf(x * (_probit_scale() if scaled else 1.0)) - 1.0


def _draw(opt, y: np.ndarray, clip: bool = True) -> np.ndarray:
    """One sample per data row at that row's ȳ, guidance 0, through the
    optimizer's own scheduler (so a variant's clipping applies); rows are
    dealt to the E members in turn. (n, d), clipped to the box at the end
    (unless ``clip`` is False: the probit variant's states are unbounded)."""
    import torch

    from duo import sampling

    e = opt.config.n_denoisers
    n = len(y) - len(y) % e
    y_bar = torch.as_tensor(opt._normalise(y[:n]), dtype=torch.float32).reshape(-1, e).T
    gen = torch.Generator().manual_seed(1)
    out = sampling.sample(opt._denoiser, opt.scheduler, y_bar.contiguous(),
                          guidance_scale=0.0, generator=gen)
    out = out.numpy().reshape(n, -1).astype(np.float64)
    return np.clip(out, -1.0, 1.0) if clip else out


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1000)
    ap.add_argument("--dim", type=int, default=216)
    ap.add_argument("--steps", default="1000,500", help="denoiser,surrogate Adam steps (local)")
    ap.add_argument("--variants", default="local,local-noclip,local-effective,long")
    ap.add_argument("--laws", default="uniform,offcentre,faces")
    args = ap.parse_args()
    from duo import DUO, DUOConfig

    rows, dim = (200, 32) if args.quick else (args.rows, args.dim)
    d_steps, s_steps = (int(v) for v in args.steps.split(","))
    steps = {"local": (d_steps, s_steps), "long": (10_000, 5_000)}
    if args.quick:
        steps = {"local": (300, 100), "long": (1500, 100)}
    for name in ("local-noclip", "local-effective", "local-probit", "local-probit1"):
        steps[name] = steps["local"]
    from duo.served import code_version

    figures: dict = {"rows": rows, "dim": dim, "code": code_version(), "cells": []}
    for law in args.laws.split(","):
        u, y = _law(law, rows, dim, np.random.default_rng(0))
        data = _stats(u, u)
        print(f"{law}: data RMS {data['rms']:.3f}, mean |u| {data['mean_abs']:.3f}", flush=True)
        shrunk = u.mean(0) + 0.6 * (u - u.mean(0))
        s = _stats(shrunk, u)
        figures["cells"].append({"law": law, "variant": "contracting-0.6", "data": data, **s})
        _print("contracting-0.6", s)
        for name in args.variants.split(","):
            ds, ss = steps[name]
            t0 = time.perf_counter()
            extra = {"noise_target": "effective"} if name.endswith("effective") else {}
            cfg = DUOConfig.preset("local", dim=dim, seed=0, threads=2,
                                   denoiser_steps=ds, surrogate_steps=ss, **extra)
            opt = DUO(cfg)
            probit, scaled = "probit" in name, not name.endswith("probit1")
            if name.endswith("noclip") or probit:
                opt.scheduler.clip = 1e6  # neither the forward nor the reverse chain clips
            if probit and not scaled:  # rows outside the box: past tell's box check
                opt._u, opt._y = to_probit(u, scaled=False), y.astype(np.float64)
            else:
                opt.tell(to_probit(u) if probit else u, y)
            opt.fit()
            draw = (from_probit(_draw(opt, y, clip=False), scaled=scaled) if probit
                    else _draw(opt, y))
            s = _stats(draw, u)
            s["fit_sample_s"] = time.perf_counter() - t0
            figures["cells"].append({"law": law, "variant": name, "steps": [ds, ss],
                                     "data": data, **s})
            _print(name, s, f" ({ds}/{ss} steps, {s['fit_sample_s']:.0f} s)")
    emit(figures, args.json)


if __name__ == "__main__":
    main()
