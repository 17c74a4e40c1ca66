"""Which methods are simulator-bound? Each method's fit + propose time per
iteration at d = 216, beside the simulation time of the same batch.

    python -m benchmarks.methods [--quick] [--json PATH] [--rows 1000] [--batch 100]
                                 [--methods duo,cma,...] [--duo-widths 256,512]
                                 [--duo-steps 400/200] [--dibo-presets paper]

Every method is told the same ``--rows`` evaluations (uniform controls
scored by shifted-rotated Ackley-216: the time of a fit does not depend on
what the values mean) and then asked for one batch of ``--batch``; the
wall time of that ask (DUO and Diff-BBO: fit both/one ensemble(s) at the
``local`` preset, then propose) is reported with torch on 1 thread. The
reference, measured in the same run: one evaluation of f on the
CyberOctopus at ``medium`` (two simulations) on one core, times the batch,
divided by 2 workers (the 2-core machine's dispatch).

``--duo-widths`` adds DUO at the ``local`` preset with both networks widened
(``duo@256`` ...): how much of an iteration a larger network would cost,
which sized the ``workstation`` run preset. ``--duo-steps`` adds DUO with
fewer (or more) Adam steps per fit (``duo@400/200``): what sized the
Ackley-200 runs of the DiBO protocol. ``--dibo-presets paper`` adds DiBO at
the authors' sizes (``dibo@paper``: prior 512 x 3, posterior batch 256,
10,000 candidates per batch of 100): what a faithful-size DiBO costs on a CPU.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks._common import emit, parser


def _ask_time(opt, u, y, batch: int) -> float:
    opt.tell(u, y)
    t0 = time.perf_counter()
    opt.ask(batch)
    return time.perf_counter() - t0


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--methods", default="duo,diffbbo,dibo,cma,multi_cma,random",
                    help="comma-separated subset of the methods to time")
    ap.add_argument("--duo-widths", default="",
                    help="comma-separated extra DUO network widths to time (e.g. 256,512)")
    ap.add_argument("--duo-steps", default="",
                    help="extra DUO denoiser/surrogate Adam steps per fit to time, as "
                         "D/S pairs separated by commas (e.g. 400/200: duo@400/200)")
    ap.add_argument("--dibo-presets", default="",
                    help="extra DiBO presets to time, comma-separated (e.g. paper: dibo@paper)")
    a = ap.parse_args()
    rows, batch = (300, 50) if a.quick else (a.rows, a.batch)
    import torch

    from duo import DUO, DUOConfig, make_benchmark
    from duo.cma_es import CMAES, MultiCMAES
    from duo.dibo import DiBO, DiBOConfig
    from duo.diffbbo import DiffBBO
    from duo.random_search import RandomSearch
    from sim.control import DIM
    from sim.objective import CrawlObjective

    torch.set_num_threads(1)
    f = make_benchmark("ackley_sr", DIM, seed=0)
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (rows, DIM))
    y = f.evaluate(u).values
    cfg = DUOConfig.preset("local", dim=DIM, seed=0, threads=1)
    methods = {
        "duo": lambda: DUO(cfg),
        "diffbbo": lambda: DiffBBO(cfg),
        "dibo": lambda: DiBO(DiBOConfig.preset("local", dim=DIM, seed=0, threads=1)),
        "cma": lambda: CMAES(DIM, seed=0, popsize=batch),
        "multi_cma": lambda: MultiCMAES(DIM, seed=0, popsize=max(4, batch // 4), n_instances=4),
        "random": lambda: RandomSearch(DIM, seed=0),
    }
    chosen = [m.strip() for m in a.methods.split(",") if m.strip()]
    unknown = sorted(set(chosen) - set(methods))
    if unknown:
        ap.error(f"unknown methods {unknown}; choose from {sorted(methods)}")
    methods = {m: methods[m] for m in chosen}
    for w in (int(x) for x in a.duo_widths.split(",") if x.strip()):
        wide = cfg.replace(denoiser_width=w, surrogate_width=w)
        methods[f"duo@{w}"] = lambda wide=wide: DUO(wide)
    for pair in (x.strip() for x in a.duo_steps.split(",") if x.strip()):
        try:
            ds, ss = (int(v) for v in pair.split("/"))
        except ValueError:
            ap.error(f"--duo-steps wants D/S pairs such as 400/200, got {pair!r}")
        fewer = cfg.replace(denoiser_steps=ds, surrogate_steps=ss)
        methods[f"duo@{ds}/{ss}"] = lambda fewer=fewer: DUO(fewer)
    for preset in (x.strip() for x in a.dibo_presets.split(",") if x.strip()):
        try:
            dcfg = DiBOConfig.preset(preset, dim=DIM, seed=0, threads=1)
        except ValueError as e:
            ap.error(str(e))
        methods[f"dibo@{preset}"] = lambda dcfg=dcfg: DiBO(dcfg)
    figures: dict = {"rows": rows, "batch": batch, "dim": DIM, "ask_s": {}}
    for name, make in methods.items():
        opt = make()
        if name in ("cma", "multi_cma"):
            # CMA-ES learns only from its own generations: tell it its own asks
            t0 = time.perf_counter()
            for _ in range(max(1, rows // batch)):
                q = opt.ask(batch)
                opt.tell(q, f.evaluate(q).values)
            s = (time.perf_counter() - t0) / max(1, rows // batch)
        else:
            s = _ask_time(opt, u, y, batch)
        figures["ask_s"][name] = s
        print(f"  {name:>10}: fit + propose {s:7.2f} s per iteration of {batch}", flush=True)
    obj = CrawlObjective("medium", threads=1)
    obj.evaluate(rng.uniform(-1, 1, (1, DIM)))  # compile / warm
    t0 = time.perf_counter()
    n = 4 if a.quick else 8
    obj.evaluate(rng.uniform(-1, 1, (n, DIM)))
    per_f = (time.perf_counter() - t0) / n
    sim_s = per_f * batch / 2
    figures.update(f_s_one_core=per_f, simulate_batch_s_two_workers=sim_s)
    print(f"  reference: simulating the batch of {batch} at medium on 2 workers: {sim_s:.1f} s "
          f"({per_f:.3f} s per f on one core)")
    for name, s in figures["ask_s"].items():
        print(f"  {name:>10}: {100 * s / (s + sim_s):5.1f} % of an iteration is the method")
    emit(figures, a.json)


if __name__ == "__main__":
    main()
