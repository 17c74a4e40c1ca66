"""How fast DUO's ensembles train and sample, against this machine's matmul limit.

    python -m benchmarks.duo_training [--quick] [--json PATH] [--threads N]

Prints, in one run:
  * the reference: dense batched-matmul throughput (GFLOP/s) at the layer
    sizes of the networks, (E, B, W) @ (E, W, W) — the physical limit of a
    step whose time is spent in those matmuls;
  * ensemble training throughput (GFLOP/s, counting 3 x the forward matmul
    FLOPs per step: forward, input gradient, weight gradient) and its fraction
    of the limit, at the default size (paper: E = 8, width 512, batch 256,
    d = 216) — goal >= 60 %;
  * batched ensemble vs E separate models (a Python loop of one-member
    models, each with its own Adam) at the default, the ``local`` (width
    128) and a small size (width 32, batch 64) — goal: never slower, >= 3x
    at the small size;
  * bf16 autocast vs fp32 training step;
  * sampling throughput: controls/s at K = 64 with classifier-free guidance;
  * one ``local``-preset iteration at d = 216 (fit + propose 200 of 600).
"""

from __future__ import annotations

import time

import torch

from benchmarks._common import emit, parser
from duo import DUO, DUOConfig, make_benchmark
from duo.networks import EnsembleDenoiser, member_slice
from duo.sampling import sample
from duo.schedule import DDPMScheduler
from duo.training import autocast, denoiser_loss, make_adam

DIM = 216


def _best_times(fns: list, repeats: int, warmup: int = 2) -> list[float]:
    """Best wall time [s] of each fn over ``repeats`` interleaved rounds.

    The minimum, not the median: on a shared machine other processes only
    ever add time, so the best run is the closest to what the code costs.
    Interleaving (f1, f2, f1, f2, ...) exposes the functions that are
    compared with each other to the same load, so their ratios are fair.
    """
    for _ in range(warmup):
        for fn in fns:
            fn()
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def _matmul_reference(e: int, b: int, w: int):
    """(callable, FLOPs): ten dense (E, B, W) @ (E, W, W) products into a preallocated output."""
    x = torch.randn(e, b, w)
    m = torch.randn(e, w, w)
    out = torch.empty(e, b, w)
    inner = 10

    def run() -> None:
        for _ in range(inner):
            torch.bmm(x, m, out=out)

    return run, 2 * e * b * w * w * inner


class _Trainer:
    """One Adam training step of an ensemble (or of a list of one-member models)."""

    def __init__(self, nets: list[EnsembleDenoiser], batch: int, bf16: bool = False) -> None:
        self.nets, self.batch, self.bf16 = nets, batch, bf16
        self.sched = DDPMScheduler(64)
        self.gen = torch.Generator().manual_seed(0)
        self.u = torch.rand(2048, DIM, generator=self.gen) * 2 - 1
        self.y = torch.rand(2048, generator=self.gen)
        self.opts = [make_adam(n.parameters(), 1e-3) for n in nets]

    def step(self) -> None:
        for net, opt in zip(self.nets, self.opts, strict=True):
            with autocast(torch.device("cpu"), self.bf16):
                loss = denoiser_loss(
                    net, self.sched, self.u, self.y, self.batch, 0.15, self.gen
                ).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()


def _denoiser(e: int, width: int, blocks: int) -> EnsembleDenoiser:
    return EnsembleDenoiser(
        e, DIM, width, blocks, 64, 64, generator=torch.Generator().manual_seed(1)
    )


def training_figures(e: int, width: int, blocks: int, batch: int, repeats: int) -> dict[str, float]:
    """Reference matmul rate, batched step and E separate steps, measured interleaved."""
    net = _denoiser(e, width, blocks)
    flops = 3 * net.matmul_flops(batch)
    ref, ref_flops = _matmul_reference(e, batch, width)
    batched = _Trainer([net], batch)
    separate = _Trainer([member_slice(net, i) for i in range(e)], batch)
    t_ref, t_batched, t_sep = _best_times([ref, batched.step, separate.step], repeats)
    limit = ref_flops / t_ref / 1e9
    return {
        "matmul_limit_gflops": limit,
        "step_ms": 1e3 * t_batched,
        "train_gflops": flops / t_batched / 1e9,
        "fraction_of_limit": flops / t_batched / 1e9 / limit,
        "separate_step_ms": 1e3 * t_sep,
        "batched_speedup": t_sep / t_batched,
        "params_per_member": sum(p.numel() for p in net.parameters()) // e,
    }


def bf16_figures(e: int, width: int, blocks: int, batch: int, repeats: int) -> dict[str, float]:
    net = _denoiser(e, width, blocks)
    t32, t16 = _best_times(
        [_Trainer([net], batch).step, _Trainer([net], batch, bf16=True).step], repeats
    )
    return {"fp32_step_ms": 1e3 * t32, "bf16_step_ms": 1e3 * t16, "bf16_speedup": t32 / t16}


def sampling_figures(
    e: int, width: int, blocks: int, per_member: int, repeats: int
) -> dict[str, float]:
    net = _denoiser(e, width, blocks).eval()
    sched = DDPMScheduler(64)
    gen = torch.Generator().manual_seed(2)
    y = torch.ones(e, per_member)
    (t,) = _best_times(
        [lambda: sample(net, sched, y, guidance_scale=2.0, generator=gen)], repeats, warmup=1
    )
    return {"controls": e * per_member, "sample_s": t, "controls_per_s": e * per_member / t}


def local_iteration(batch: int, quick: bool) -> dict[str, float]:
    f = make_benchmark("rastrigin", DIM)
    overrides = {"denoiser_steps": 200, "surrogate_steps": 100} if quick else {}
    opt = DUO(DUOConfig.preset("local", dim=DIM, **overrides))
    u = opt.ask(batch)
    opt.tell(u, f.evaluate(u).values)
    t0 = time.perf_counter()
    opt.fit()
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    opt.propose(batch)
    t_prop = time.perf_counter() - t0
    return {
        "denoiser_steps": opt.config.denoiser_steps,
        "surrogate_steps": opt.config.surrogate_steps,
        "fit_s": t_fit,
        "propose_s": t_prop,
        "pool": opt.last_proposal["pool_size"],
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rep = 3 if args.quick else 10
    e = 8
    default = {"width": 512, "blocks": 2, "batch": 256}  # the paper preset
    sizes = {
        "default": default,
        "local": {"width": 128, "blocks": 2, "batch": 128},  # the local preset
        "small": {"width": 32, "blocks": 2, "batch": 64},  # near the test preset
    }
    print(f"DUO ensemble training, E = {e}, d = {DIM}, torch threads = {torch.get_num_threads()}")
    figs: dict[str, object] = {"threads": torch.get_num_threads(), "E": e, "d": DIM}
    for label, s in sizes.items():
        # small steps are cheap, and more repeats make the best-of robust to the noise
        r = rep if label == "default" else 5 * rep
        tr = training_figures(e, s["width"], s["blocks"], s["batch"], r)
        limit = tr["matmul_limit_gflops"]
        figs[label] = {**s, **tr}
        print(
            f"[{label}] width {s['width']}, {s['blocks']} blocks, batch {s['batch']}/member, "
            f"{tr['params_per_member']:,} params/member"
        )
        print(
            f"  reference: dense bmm ({e},{s['batch']},{s['width']})"
            f"@({e},{s['width']},{s['width']}) = {limit:.1f} GFLOP/s"
        )
        print(
            f"  batched train step {tr['step_ms']:.2f} ms = {tr['train_gflops']:.1f} GFLOP/s "
            f"= {100 * tr['fraction_of_limit']:.0f} % of the limit"
        )
        print(
            f"  {e} separate models {tr['separate_step_ms']:.2f} ms -> batched is "
            f"{tr['batched_speedup']:.2f}x faster"
        )
    bf = bf16_figures(e, default["width"], default["blocks"], default["batch"], rep)
    figs["bf16"] = bf
    print(
        f"[bf16] default size: fp32 {bf['fp32_step_ms']:.1f} ms, "
        f"bf16 autocast {bf['bf16_step_ms']:.1f} ms -> {bf['bf16_speedup']:.2f}x "
        f"(CPU capability {torch.backends.cpu.get_cpu_capability()})"
    )
    for label, s in (("default", default), ("local", {"width": 128, "blocks": 2})):
        sm = sampling_figures(
            e, s["width"], s["blocks"], 32 if args.quick else 64, 1 if args.quick else 3
        )
        figs[f"sampling_{label}"] = {**s, **sm}
        print(
            f"[sampling] width {s['width']}: {sm['controls']} controls, K = 64, guidance w = 2: "
            f"{sm['sample_s']:.2f} s = {sm['controls_per_s']:.0f} controls/s"
        )
    it = local_iteration(200, args.quick)
    figs["local_iteration"] = it
    print(
        f"[local preset] d = {DIM}, I = 200: fit "
        f"({it['denoiser_steps']} + {it['surrogate_steps']} steps) {it['fit_s']:.1f} s, "
        f"propose (pool {it['pool']}) {it['propose_s']:.2f} s"
    )
    emit(figs, args.json)


if __name__ == "__main__":
    main()
