"""CyberOctopus objective speed (f evaluations/s) and fast-vs-paper fidelity.

    python -m benchmarks.octopus [--quick] [--json PATH]

* evaluations of f (two simulations each) per second at the ``fast`` and
  ``paper`` presets on 1 and 2 threads (numba ``set_num_threads``), the CPU
  seconds per f, and the time of one f on one core against the issue's goal
  (<= 0.5 s at ``fast``; on a shared machine the 1-thread CPU time is used);
* reference measured in the same run: PyElastica 1.0.0 advancing the eight
  bare arms of one robot (same tapered rods, gravity, frictional floor,
  damping; no muscles, suckers, body or arm contact) for the same simulated
  cycle on one core, and the ratio to our full-model simulation;
* Pearson and Spearman correlation of f between ``fast`` and ``paper`` over
  random controls and reference-gait variants.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from benchmarks._common import emit, parser
from sim.control import DIM
from sim.objective import CrawlObjective
from sim.octopus import get_preset
from sim.octopus.gaits import reference_gait
from sim.octopus.model import build_model


def _f_rate(preset: str, controls: np.ndarray, threads: int) -> tuple[float, float]:
    """(f evaluations per second of wall time, CPU seconds per f of this process)."""
    numba.set_num_threads(threads)
    obj = CrawlObjective(preset)
    obj.evaluate(controls[:1])  # compile + settle outside the timing
    c0 = time.process_time()
    t0 = time.perf_counter()
    obj.evaluate(controls)
    wall = time.perf_counter() - t0
    return len(controls) / wall, (time.process_time() - c0) / len(controls)


def _pyelastica_cycle_s(preset: str, steps: int) -> float:
    """CPU seconds of PyElastica (one thread) for one cycle of the 8 bare arms of ``preset``."""
    import elastica as ea

    p = get_preset(preset)
    model = build_model(p)

    class Sim(ea.BaseSystemCollection, ea.Forcing, ea.Damping, ea.Contact):
        pass

    sim = Sim()
    rods = []
    for r in model.rods:
        d = r.directors[2, :, 0]
        rod = ea.CosseratRod.straight_rod(
            p.n_elements,
            r.position[:, 0].copy(),
            d.copy(),
            r.directors[0, :, 0].copy(),
            p.arm_length_m,
            r.radius.copy(),
            p.arm_density_kg_m3,
            youngs_modulus=p.arm_youngs_pa,
            shear_modulus=p.arm_shear_pa,
        )
        sim.append(rod)
        rods.append(rod)
    plane = ea.Plane(plane_origin=np.zeros(3), plane_normal=np.array([0.0, 0.0, 1.0]))
    sim.append(plane)
    for rod in rods:
        sim.add_forcing_to(rod).using(
            ea.GravityForces, acc_gravity=np.array([0.0, 0.0, -p.gravity_m_s2])
        )
        sim.detect_contact_between(rod, plane).using(
            ea.RodPlaneContactWithAnisotropicFriction,
            k=p.floor_k_n_m,
            nu=p.floor_nu_ns_m,
            slip_velocity_tol=p.floor_slip_tol_m_s,
            static_mu_array=np.array(p.floor_static),
            kinetic_mu_array=np.array(p.floor_kinetic),
        )
        sim.dampen(rod).using(
            ea.AnalyticalLinearDamper,
            uniform_damping_constant=p.damping_translational_1_s,
            time_step=p.dt_s,
        )
    sim.finalize()
    stepper = ea.PositionVerlet()
    t = np.float64(0.0)
    t = stepper.step(sim, t, p.dt_s)  # compile PyElastica's kernels
    c0 = time.process_time()
    for _ in range(steps):
        t = stepper.step(sim, t, p.dt_s)
    return (time.process_time() - c0) / steps * p.cycle_steps


def _controls(n_random: int, n_ref: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ref = [reference_gait(a) for a in np.linspace(1.0, 0.4, n_ref)]
    return np.concatenate([np.array(ref).reshape(-1, DIM), rng.uniform(-1, 1, (n_random, DIM))])


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x)] = np.arange(len(x))
    return r


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    quick = args.quick
    figures: dict = {"quick": quick}
    speed_u = _controls(6 if quick else 14, 2)
    for preset, threads_list, n in (
        ("fast", (1, 2), len(speed_u)),
        ("paper", (2,) if quick else (1, 2), 1 if quick else 2),
    ):
        for threads in threads_list:
            rate, cpu = _f_rate(preset, speed_u[: max(n, threads)], threads)
            figures[f"f_per_s_{preset}_{threads}t"] = rate
            figures[f"cpu_s_per_f_{preset}_{threads}t"] = cpu
            print(
                f"{preset:>5} preset, {threads} thread(s): {rate:8.3f} f/s "
                f"({1.0 / rate:.3f} s wall, {cpu:.3f} s CPU per f)"
            )
    # on a loaded machine the CPU time of the 1-thread run is the honest per-core figure
    one_core_fast = min(1.0 / figures["f_per_s_fast_1t"], figures["cpu_s_per_f_fast_1t"])
    figures["f_seconds_fast_1core"] = one_core_fast
    verdict = "met" if one_core_fast <= 0.5 else "NOT met"
    print(f"goal: one f at fast <= 0.5 s on one core -> {one_core_fast:.3f} s ({verdict})")

    numba.set_num_threads(1)
    ref_steps = 300 if quick else 1500
    pe = _pyelastica_cycle_s("fast", ref_steps)  # CPU time, like ours above
    ours_sim = one_core_fast / 2.0
    figures["pyelastica_bare_arms_cycle_s_fast"] = pe
    figures["ours_full_model_cycle_s_fast"] = ours_sim
    figures["speedup_vs_pyelastica_bare_arms"] = pe / ours_sim
    print(
        f"reference: PyElastica 1.0.0, 8 bare arms, one fast cycle on 1 core: {pe:.2f} s CPU; "
        f"ours (full robot): {ours_sim:.3f} s -> {pe / ours_sim:.1f}x"
    )

    numba.set_num_threads(2)
    corr_u = _controls(2 if quick else 12, 1 if quick else 4, seed=1)
    t0 = time.perf_counter()
    f_fast = CrawlObjective("fast").evaluate(corr_u).values
    f_paper = CrawlObjective("paper").evaluate(corr_u).values
    ok = np.isfinite(f_fast) & np.isfinite(f_paper)
    pear = float(np.corrcoef(f_fast[ok], f_paper[ok])[0, 1]) if ok.sum() > 2 else float("nan")
    spear = (
        float(np.corrcoef(_ranks(f_fast[ok]), _ranks(f_paper[ok]))[0, 1])
        if ok.sum() > 2
        else float("nan")
    )
    figures.update(
        correlation_controls=int(len(corr_u)),
        correlation_ok=int(ok.sum()),
        pearson_fast_paper=pear,
        spearman_fast_paper=spear,
        f_fast=f_fast.tolist(),
        f_paper=f_paper.tolist(),
    )
    print(
        f"fast vs paper over {ok.sum()}/{len(corr_u)} controls: Pearson {pear:.3f}, "
        f"Spearman {spear:.3f} ({time.perf_counter() - t0:.0f} s)"
    )
    for a, b in zip(f_fast, f_paper, strict=True):
        print(f"   f fast {a:+.4f}   f paper {b:+.4f}")
    emit(figures, args.json)


if __name__ == "__main__":
    main()
