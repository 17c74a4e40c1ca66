"""DUO's fit per iteration at d = 216: its time and its held-out loss, per setting.

    python -m benchmarks.duo_fit [--quick] [--json PATH] [--rows 2000,8000]
                                 [--windows top500,all] [--variants base,bf16,half,bf16_half]

One iteration's fit, as a run does it: a DUO at the ``local`` preset
(d = 216, torch on 1 thread) is told all but the last 100 of its training
rows and fitted (not timed; this is the warm start the preset uses), then
told the last 100 and fitted again: that second fit is timed (wall and the
process's CPU time, which other load on the machine does not inflate as
much) and judged on 10 % of the rows held out before any fit:

* ``denoiser_loss``: the DDPM loss E||ε - ε_θ(u_k, ȳ, k)||² on the held-out
  rows (conditional, in fp32, averaged over the E members and 8 fixed
  draws of (k, ε) per row, the same draws for every setting);
* ``surrogate_loss``: the MSE of the ensemble mean μ on the held-out rows,
  in the surrogates' standardised units (y - y_mean)/y_std of the fit set,
  and ``surrogate_spearman`` the rank correlation of μ with y.

For the top-500 window the held-out rows judged are those with y at or above
the window's smallest y (the rows of the distribution that model is fitted
to); with all rows (the paper's DUO), all of them.

Windows: ``top500`` is the adopted project DUO (w = 4, ``fit_window = 500``,
``fit_window_rule = "top"``, rank ȳ), ``all`` is the paper's DUO
(``DUOConfig.paper_duo("local", ...)``, every row). Settings, each from the
same warm-up state: ``base`` (the code's default: 1,000 denoiser and 500
surrogate Adam steps, fp32), ``bf16`` (``bf16 = True``: bf16 autocast of
the network passes), ``half`` (500 / 250 steps), ``bf16_half`` (both). The
ratio is base's time over the setting's, measured in the same run.

Rows: a synthetic run history scored by shifted-rotated Ackley-216: 200
uniform controls, then controls from N(c_i, σ_i² I) clipped to the box,
with the centre c_i moving linearly from 0 to a fixed point of the box
(uniform in [-0.5, 0.5]^d) and σ_i shrinking from 0.5 to 0.15 over the
rows, so the data are concentrated as an optimizer's are, not uniform.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks._common import emit, parser

DIM = 216
LAST = 100
HOLDOUT = 0.1
DRAWS = 8
VARIANTS = {
    "base": {},
    "bf16": {"bf16": True},
    "half": {"denoiser_steps": 500, "surrogate_steps": 250},
    "bf16_half": {"bf16": True, "denoiser_steps": 500, "surrogate_steps": 250},
}


def history(rows: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic run history of the module docstring: (u (rows, d), y (rows,))."""
    from duo import make_benchmark

    rng = np.random.default_rng(seed)
    n0 = min(200, rows)
    target = rng.uniform(-0.5, 0.5, DIM)
    frac = np.linspace(0.0, 1.0, rows - n0)[:, None]
    centre = frac * target
    sigma = 0.5 - 0.35 * frac
    u = np.concatenate([rng.uniform(-1, 1, (n0, DIM)),
                        np.clip(centre + sigma * rng.standard_normal((rows - n0, DIM)), -1, 1)])
    y = make_benchmark("ackley_sr", DIM, seed=0).evaluate(u).values
    return u, np.asarray(y, dtype=np.float64)


def config(window: str, **overrides):
    from duo import DUOConfig

    if window == "top500":
        return DUOConfig.preset("local", dim=DIM, seed=0, threads=1, guidance_scale=4.0,
                                fit_window=500, fit_window_rule="top", **overrides)
    if window == "all":
        return DUOConfig.paper_duo("local", dim=DIM, seed=0, threads=1, **overrides)
    raise ValueError(f"unknown window {window!r}: top500 or all")


def held_out(opt, u_h: np.ndarray, y_h: np.ndarray) -> dict:
    """The held-out losses of the module docstring, for a fitted ``opt``."""
    import torch
    from scipy.stats import spearmanr

    from duo.served import to_frame

    fit_u, fit_y = opt._training_set()
    keep = y_h >= fit_y.min() if opt.config.fit_window is not None else np.ones(len(y_h), bool)
    u_h, y_h = u_h[keep], y_h[keep]
    s = opt._stats
    e = opt.config.n_denoisers
    gen = torch.Generator().manual_seed(1234)
    z = torch.as_tensor(to_frame(u_h, s), dtype=torch.float32)
    yn = torch.as_tensor(opt._normalise(y_h), dtype=torch.float32)
    losses = []
    with torch.no_grad():
        for _ in range(DRAWS):
            k = torch.randint(1, opt.scheduler.num_steps + 1, (e, len(y_h)), generator=gen)
            eps = torch.randn((e, len(y_h), DIM), generator=gen)
            u0 = z.unsqueeze(0).expand(e, -1, -1)
            u_k = opt.scheduler.add_noise(u0, eps, k)
            pred = opt._denoiser(u_k, yn.unsqueeze(0).expand(e, -1), k)
            losses.append(float((pred.float() - eps).pow(2).mean()))
    mu, _ = opt.predict(u_h)
    std = (y_h - s["y_mean"]) / s["y_std"]
    mu_s = (mu - s["y_mean"]) / s["y_std"]
    return {"held_out_rows": int(len(y_h)), "denoiser_loss": float(np.mean(losses)),
            "surrogate_loss": float(np.mean((mu_s - std) ** 2)),
            "surrogate_spearman": float(spearmanr(mu, y_h).statistic)}


def one(rows: int, window: str, variants: list[str], quick: bool) -> dict:
    """Time and judge the timed fit of every setting at ``rows`` rows, one window."""
    import copy

    from duo import DUO

    u, y = history(rows)
    rng = np.random.default_rng(1)
    test = np.zeros(rows, bool)
    test[rng.choice(rows, int(round(HOLDOUT * rows)), replace=False)] = True
    u_tr, y_tr, u_h, y_h = u[~test], y[~test], u[test], y[test]
    shrink = {"denoiser_steps": 100, "surrogate_steps": 50} if quick else {}
    warm = DUO(config(window, **shrink))
    warm.tell(u_tr[:-LAST], y_tr[:-LAST])
    warm.fit()
    state = warm.state_dict()
    out = {}
    for name in variants:
        over = dict(VARIANTS[name])
        if quick:  # a tenth of every step count
            over["denoiser_steps"] = over.get("denoiser_steps", 1000) // 10
            over["surrogate_steps"] = over.get("surrogate_steps", 500) // 10
        cfg = config(window, **over)
        st = copy.deepcopy(state)
        st["config"] = cfg.to_dict()
        opt = DUO.from_state_dict(st)
        opt.tell(u_tr[-LAST:], y_tr[-LAST:])
        t0, c0 = time.perf_counter(), time.process_time()
        opt.fit()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[name] = {"wall_s": wall, "cpu_s": cpu, "fit_rows": opt.last_fit["rows"],
                     "steps": [cfg.denoiser_steps, cfg.surrogate_steps], "bf16": cfg.bf16,
                     **held_out(opt, u_h, y_h)}
        r = out[name]
        print(f"  {rows} rows, {window}, {name}: fit {r['wall_s']:.1f} s wall, "
              f"{r['cpu_s']:.1f} s CPU on {r['fit_rows']} rows; held-out denoiser "
              f"{r['denoiser_loss']:.4f}, surrogate {r['surrogate_loss']:.4f} "
              f"(Spearman {r['surrogate_spearman']:.3f}, {r['held_out_rows']} rows)",
              flush=True)
    base = out.get("base")
    if base:
        for r in out.values():
            r["speedup_cpu"] = base["cpu_s"] / r["cpu_s"]
            r["speedup_wall"] = base["wall_s"] / r["wall_s"]
    return out


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--rows", default="2000,8000")
    ap.add_argument("--windows", default="top500,all")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    a = ap.parse_args()
    import os

    import torch

    torch.set_num_threads(1)
    rows = [600] if a.quick else [int(r) for r in a.rows.split(",")]
    variants = [v for v in a.variants.split(",") if v]
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        ap.error(f"unknown variants {unknown}: choose from {sorted(VARIANTS)}")
    load0 = os.getloadavg()
    figures: dict = {"dim": DIM, "threads": 1, "torch": torch.__version__, "runs": {}}
    for r in rows:
        for w in a.windows.split(","):
            figures["runs"][f"{r}/{w}"] = one(r, w, variants, a.quick)
    figures["loadavg_start"], figures["loadavg_end"] = load0, os.getloadavg()
    print("| rows | fit set | setting | fit wall s | fit CPU s | CPU speed-up | held-out "
          "denoiser loss | held-out surrogate MSE | surrogate Spearman |")
    print("|---|---|---|---|---|---|---|---|---|")
    for key, runs in figures["runs"].items():
        r_, w = key.split("/")
        for name, r in runs.items():
            print(f"| {r_} | {w} ({r['fit_rows']} rows) | {name} | {r['wall_s']:.1f} | "
                  f"{r['cpu_s']:.1f} | {r.get('speedup_cpu', float('nan')):.2f}× | "
                  f"{r['denoiser_loss']:.4f} | {r['surrogate_loss']:.4f} | "
                  f"{r['surrogate_spearman']:.3f} |")
    print(f"load average {load0[0]:.1f} at the start, {figures['loadavg_end'][0]:.1f} at the end; "
          "torch on 1 thread")
    emit(figures, a.json)


if __name__ == "__main__":
    main()
