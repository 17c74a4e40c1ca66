"""Where the CyberOctopus step's time goes: each component of one step, timed alone.

    python -m benchmarks.octopus_profile [--quick] [--json PATH] [--preset P]
        [--control reference|shipped] [--only NAME ...]
    python -m benchmarks.octopus_profile --bits-save PATH | --bits-check PATH

The robot of the ``medium`` preset (8 arms of 24 elements on the mantle; any
preset with ``--preset``, e.g. ``medium40``) runs the reference gait (or,
``--control shipped``, the shipped model's best control of the near-optimal
validation set, which turns on every fibre of nearly every arm) from the
settled rest pose to 0.3 of its cycle (muscles and suckers active, the arms
on the floor), on one thread. Its state
is then laid out as in :func:`sim.octopus._loop.run_batch` (the 8 arms as the
8 lanes of one chunk) and each component of the step is called repeatedly on
it, as the loop calls it (:func:`components`). Figures are ns per
element-step (one element of one arm for one step, 8 × n per step). A
component repeated alone keeps its
data hot in cache, so the sum is a lower bound of the full step; the full
step is timed last on the same state (``run_batch``, one candidate, one
thread), once mid-cycle and once in the rest phase (activations zero). The
divergence check runs every ``CHECK_EVERY`` steps and is shown per step.
Every figure is CPU time of this (one-threaded) process, best of N
(``time.process_time``): on a shared machine wall time counts the other
processes' turns too. ``--only`` times just the components whose names
contain one of its words (no full step, f or engine).

Then one f at the preset (two simulations of cycle + rest from the settled
pose with the same control, :class:`sim.objective.CrawlObjective`, one
thread, best of N) beside the bare rod engine measured in the same run
(``RodSystem``, the 50-element case of ``benchmarks.rod_engine``, one
candidate, one thread): its element-steps/s and the time one f would take at
that rate.

``--bits-save`` / ``--bits-check``: the exactness check of a speed change
instead of the profile. It evaluates a fixed set of controls at ``medium``
and again at ``medium40`` (``BITS_PRESETS``: the reference gait in 4
directions and at half amplitude, 4 uniform random controls, 3 box corners;
a recorded run of 3 of them with the final state; 5 controls under 10× and
6× muscles / 10× suction, which diverge; a NaN state) and saves every output
array (displacements, status, reasons, steps, residual speeds, frames, final
state; 32 per preset, the second preset's prefixed ``medium40__``) to an
.npz, or compares them with ``np.array_equal`` to one saved from another
tree (the unmodified one).
"""

from __future__ import annotations

import time
from pathlib import Path

import numba
import numpy as np
from numba import njit

from benchmarks._common import emit, parser
from sim.octopus import _loop as LP
from sim.octopus.body import arm_body_joint_lane, body_floor_contact
from sim.octopus.medium import arm_drag_lanes, body_drag
from sim.octopus.muscles import ML_ROWS, lanes_geometry, muscle_loads_lanes
from sim.octopus.suckers import SL_ROWS, sucker_grip_lanes, sucker_loads_lanes
from sim.rod import kernels as RK
from sim.rod.joints import sphere_gravity, sphere_half_drift, sphere_kick
from sim.rod.layout import DAMP_UNIFORM, N_WS, zeros_aligned, zeros_aligned2
from sim.rod.rod_contact import rod_rod_contact_lanes

PRESET = "medium"


@njit(cache=True)
def _t_activations(reps, amp, width, peak, t, cycle, t_end, act):
    for _ in range(reps):
        LP._activations(amp, width, peak, t, cycle, t_end, act)


@njit(cache=True)
def _t_drift(reps, x, v, q, w, ws, L, ne, recompute):
    for _ in range(reps):
        RK.half_drift(x, v, q, w, 0.0, ws, L, ne, recompute)


@njit(cache=True)
def _t_geometry(reps, x, q, prml, ws, L, ne):
    for _ in range(reps):
        RK.update_geometry(x, q, prml, ws, L, ne)


@njit(cache=True)
def _t_muscles(reps, wsl, prml, geoml, fibre_element, tm_fmaxl, act, mlanes, muscle_n,
               muscle_tau, L, ne):
    for _ in range(reps):
        muscle_loads_lanes(wsl, prml, geoml, fibre_element, tm_fmaxl, act, mlanes, muscle_n,
                           muscle_tau, L, ne)


@njit(cache=True)
def _t_internal(reps, x, v, q, w, prml, ws, intf, intt, L, ne, mn, mt):
    for _ in range(reps):
        RK.internal_loads(x, v, q, w, prml, ws, intf, intt, L, ne, mn, mt)


@njit(cache=True)
def _t_gravity(reps, prml, gravity, sprm, body_gravity, sf, extf, L, ne):
    for _ in range(reps):
        sphere_gravity(sprm, body_gravity, sf)
        RK.add_gravity(prml, gravity, extf, L, ne)


@njit(cache=True)
def _t_suckers(reps, xl, ql, wsl, sucker_lenl, act, cst, extf, extt, grip, slanes, L, ne):
    for _ in range(reps):
        sucker_loads_lanes(xl, ql, wsl, sucker_lenl, act, cst[LP.K_CAPTURE], cst[LP.K_ADHESION],
                           cst[LP.K_SUCKER_DAMP], extf, extt, grip, slanes, L, ne)


@njit(cache=True)
def _t_drag(reps, vl, wsl, cst, extf, fe, L, ne):
    for _ in range(reps):
        arm_drag_lanes(vl, wsl, cst[LP.K_DRAG_N], cst[LP.K_DRAG_T], extf, fe, L, ne)


@njit(cache=True)
def _t_joints(reps, sx, sv, sQ, sw, sf, st, attach, xl, vl, ql, wl, extf, extt, joint,
              zero_joint, rest_rot):
    na = attach.shape[0]
    for _ in range(reps):
        for m in range(na):
            arm_body_joint_lane(sx, sv, sQ, sw, sf, st, attach, xl, vl, ql, wl, extf, extt, joint,
                                zero_joint, rest_rot, m)


@njit(cache=True)
def _t_arm_contact(reps, xl, vl, wsl, intf, extf, boxes, contact_k0, cst):
    """Returns the number of arm pairs that reached the contact kernel per step."""
    na = boxes.shape[0]
    pairs = 0
    for _ in range(reps):
        for m in range(na):
            LP._aabb_lane(xl, wsl, m, na, contact_k0, boxes)
        for m1 in range(na - 1):
            for m2 in range(m1 + 1, na):
                if not LP._boxes_overlap_lane(boxes, m1, m2):
                    continue
                i0, i1 = LP._elements_in_box_lane(xl, wsl, m1, na, contact_k0, boxes, m2)
                if i0 < 0:
                    continue
                j0, j1 = LP._elements_in_box_lane(xl, wsl, m2, na, contact_k0, boxes, m1)
                if j0 < 0:
                    continue
                pairs += 1
                rod_rod_contact_lanes(xl, vl, intf, extf, wsl, m1 + i0 * na, i1 - i0 + 1,
                                      m2 + j0 * na, j1 - j0 + 1, na, cst[LP.K_ARM_K],
                                      cst[LP.K_ARM_NU])
    return pairs / max(reps, 1)


@njit(cache=True)
def _t_floor(reps, x, v, q, w, prml, ws, intf, intt, extf, extt, plane, contact, L, ne):
    for _ in range(reps):
        RK.plane_contact(x, v, q, w, prml, ws, intf, intt, extf, extt, plane, contact, True, L,
                         ne)


@njit(cache=True)
def _t_body(reps, sx, sv, sQ, sw, sf, st, cst):
    for _ in range(reps):
        body_floor_contact(sx, sv, sQ, sw, sf, st, cst[LP.K_BODY_R], cst[LP.K_BODY_K],
                           cst[LP.K_BODY_NU], cst[LP.K_BODY_MU])
        body_drag(sv, cst[LP.K_DRAG_BODY], sf)


@njit(cache=True)
def _t_kick(reps, vl, wl, intf, extf, intt, extt, prml, ws, L, ne, clamp):
    for _ in range(reps):
        RK.kick_and_damp(vl, wl, intf, extf, intt, extt, prml, ws, 0.0, L, ne, clamp,
                         DAMP_UNIFORM)


@njit(cache=True)
def _t_grip(reps, vl, wl, ql, prml, wsl, grip, dt, slanes, L, ne):
    for _ in range(reps):
        sucker_grip_lanes(vl, wl, ql, prml, wsl, grip, dt, slanes, L, ne)


@njit(cache=True)
def _t_zero_sphere(reps, extf, extt, sx, sv, sQ, sw, sf, st, sprm, cst):
    """Zeroing the external loads and the mantle's kick and drifts."""
    for _ in range(reps):
        RK.zero(extf)
        RK.zero(extt)
        sphere_half_drift(sx, sv, sQ, sw, 0.0)
        sphere_kick(sv, sw, sf, st, sprm, 0.0)
        for i in range(3):
            sv[i] *= cst[LP.K_BODY_DAMP_V]
            sw[i] *= cst[LP.K_BODY_DAMP_W]
        sphere_half_drift(sx, sv, sQ, sw, 0.0)
        for i in range(3):
            sf[i] = 0.0
            st[i] = 0.0


@njit(cache=True)
def _t_check(reps, xl, vl, wl, wsl, L, ne, codes, sx, sv, cst):
    c = 0
    for _ in range(reps):
        code, arm = LP._check(xl, vl, wl, wsl, L, ne, codes, sx, sv, cst)
        c += code
    return c


def _control(name: str) -> np.ndarray:
    """The profiled control (216,): the reference gait, or (``shipped``) the first of
    the shipped model's best controls of the near-optimal validation set, as
    ``benchmarks.octopus_fidelity.speed`` times."""
    if name == "reference":
        from sim.octopus.gaits import reference_gait

        return reference_gait()
    from benchmarks.octopus_fidelity import load_set

    return np.array([it["u"] for it in load_set() if it["kind"] == "shipped_best"][0])


def _state_mid_gait(model, preset, fraction: float, control: str = "reference"):
    """The settled robot driven by the control for ``fraction`` of a cycle."""
    from sim.octopus.modifiers import PlantModifiers
    from sim.octopus.simulate import _advance, initial_state, pulses

    state = initial_state(1, preset)
    amp, width, peak = pulses(_control(control)[None], preset, PlantModifiers())
    steps = int(round(fraction * preset.cycle_steps))
    status, _, _ = _advance(model, state, amp, width, peak, steps, 0.0,
                            t_end=preset.cycle_time_s)
    if status[0] != 0:
        raise RuntimeError(f"the {control} control diverged")
    return state, (amp, width, peak), steps * preset.dt_s


def _full_step_ns(model, state, pls, t0, steps, t_end, repeat):
    """Best-of-``repeat`` ns per element-step of ``run_batch`` (1 candidate, 1 thread)."""
    from sim.octopus.simulate import _advance

    ne = model.n * state.x.shape[1]
    best = np.inf
    for _ in range(repeat):
        s = state.take(slice(0, 1))
        tic = time.process_time()
        _advance(model, s, *pls, steps, t0, t_end=t_end)
        best = min(best, time.process_time() - tic)
    return best / (steps * ne) * 1e9


def _engine_rate(steps: int, repeat: int) -> float:
    """Element-steps/s of the bare rod engine (benchmarks.rod_engine's case, 8 rods, 1 thread)."""
    from benchmarks.rod_engine import N, _ours

    _ours(8, 1, 2, 1, repeat=1)
    _, cpu, _ = _ours(8, 1, steps, 1, repeat=repeat)
    return 8 * N * steps / cpu


def _f_seconds(repeat: int, preset: str = PRESET, control: str = "reference"
               ) -> tuple[float, int]:
    """Best-of-``repeat`` CPU seconds of one f at ``preset`` (the control, 1 thread),
    and the element-steps it integrates."""
    from sim.objective import CrawlObjective
    from sim.octopus.presets import get_preset

    obj = CrawlObjective(preset, threads=1)
    u = _control(control)[None]
    obj.evaluate(u)  # compile + settle outside the timing
    best = np.inf
    for _ in range(repeat):
        tic = time.process_time()
        obj.evaluate(u)
        best = min(best, time.process_time() - tic)
    p = get_preset(preset)
    elem_steps = 2 * (p.cycle_steps + p.rest_steps) * 8 * p.n_elements
    return best, elem_steps


def _bits_controls() -> np.ndarray:
    from sim.octopus.gaits import reference_gait
    from sim.symmetry import direction_control

    g = reference_gait()
    cs = [direction_control(g, phi) for phi in (0.0, 0.9, 2.3, -1.7)]
    cs.append(reference_gait(0.5))
    rng = np.random.default_rng(7)
    cs += list(rng.uniform(-1, 1, (4, 216)))
    cs += list(np.where(rng.uniform(size=(3, 216)) < 0.5, -1.0, 1.0))  # box corners
    return np.array(cs)


#: the presets the exactness check covers; the first one's arrays keep their bare names,
#: the others' are prefixed ``<preset>__``
BITS_PRESETS = ("medium", "medium40")


def bits_outputs(presets=BITS_PRESETS) -> dict:
    """Every output array of the exactness check's evaluations (see the module doc),
    at each preset of ``presets``."""
    out = {}
    for i, p in enumerate(presets):
        prefix = "" if i == 0 else p + "__"
        out.update({prefix + k: v for k, v in _bits_outputs_at(p).items()})
    return out


def _bits_outputs_at(preset) -> dict:
    from sim.octopus import PlantModifiers, evaluate_batch, initial_state, run_cycles

    u = _bits_controls()
    out = {}
    r = evaluate_batch(u, preset)
    for k in ("dx_m", "dy_m", "dphi_rad", "steps", "rest_speed_m_s"):
        out["eval_" + k] = getattr(r, k)
    out["eval_status"] = np.array(r.status)
    out["eval_reasons"] = np.array(r.reasons)
    st = initial_state(3, preset)
    r2 = run_cycles(st, u[[0, 5, 9]], preset, record=True, rest=True)
    for k, v in r2.frames.items():
        out["rec_" + k] = v
    for k, v in zip(("x", "v", "Q", "w", "sx", "sv", "sQ", "sw", "t_s"), st.astuple(),
                    strict=True):
        out["state_" + k] = v
    out["rec_reasons"] = np.array(r2.reasons)
    out["rec_dx"] = r2.dx_m
    rng = np.random.default_rng(11)
    ud = np.concatenate([np.ones((1, 216)), rng.uniform(-1, 1, (3, 216)), u[:1]])
    for name, mods in (("m10", PlantModifiers(muscle_scale=10.0)),
                       ("m6s10", PlantModifiers(muscle_scale=6.0, suction_scale=10.0))):
        r3 = evaluate_batch(ud, preset, mods)
        out[name + "_reasons"] = np.array(r3.reasons)
        out[name + "_steps"] = r3.steps
        out[name + "_dx"] = r3.dx_m
        out[name + "_speed"] = r3.rest_speed_m_s
    st = initial_state(2, preset)
    st.v[1, 3, 0, 5] = np.nan
    r4 = run_cycles(st, u[:2], preset)
    out["nan_reasons"] = np.array(r4.reasons)
    out["nan_steps"] = r4.steps
    return out


def bits(save, check) -> int:
    out = bits_outputs()
    print("reasons of the diverging runs:", list(out["m10_reasons"]) + list(out["m6s10_reasons"])
          + list(out["nan_reasons"]))
    if save is not None:
        np.savez(save, **out)
        print(f"{len(out)} arrays saved to {save}")
        return 0
    ref = np.load(check)
    differ = [k for k in ref.files
              if k not in out or not np.array_equal(ref[k], out[k],
                                                    equal_nan=ref[k].dtype.kind == "f")]
    print(f"arrays compared: {len(ref.files)}, differing: {differ}")
    print("BITWISE IDENTICAL" if not differ else "MISMATCH")
    return 1 if differ else 0


def components(preset: str = PRESET, control: str = "reference"):
    """(cases, context): the step's components as (name, timing function, its
    arguments) on the state of ``control`` at 0.3 of its cycle at ``preset``, laid
    out as the loop lays it out; context: model, state, pulses, t_mid, preset."""
    from sim.octopus.model import model_for
    from sim.octopus.modifiers import PlantModifiers
    from sim.octopus.presets import get_preset

    p = get_preset(preset)
    model = model_for(p, PlantModifiers())
    state, pls, t_mid = _state_mid_gait(model, p, 0.3, control)
    (prm, geom, fibre_element, tm_fmax, sucker_len, attach, rest_rot, joint, zero_joint,
     sprm, plane, contact, gravity, body_gravity, contact_k0) = model.packed()
    cst = model.cst.copy()
    na = state.x.shape[1]
    ne = model.n
    nn = ne + 1
    nnl = nn * na
    L = np.uint64(na)
    une = np.uint64(ne)

    def chunk(a, rows):
        out = zeros_aligned2(rows, nnl)
        RK.to_chunk(np.ascontiguousarray(a.reshape(na, rows, -1)), out, na)
        return out

    xl = chunk(state.x[0], 3)
    vl = chunk(state.v[0], 3)
    ql = chunk(state.Q[0], 9)
    wl = chunk(state.w[0], 3)
    prml = zeros_aligned2(prm.shape[0], nnl)
    for r in range(prm.shape[0]):
        prml[r] = np.repeat(prm[r], na)
    sx, sv, sQ, sw = (a[0].copy() for a in state.astuple()[4:8])
    sf = np.zeros(3)
    st = np.zeros(3)
    wsl = zeros_aligned2(N_WS, nnl)
    intf, intt, extf, extt, mn, mt = (zeros_aligned2(3, nnl) for _ in range(6))
    mlanes = zeros_aligned2(ML_ROWS, nnl)
    fe = zeros_aligned2(3, nnl)
    geoml, tm_fmaxl = lanes_geometry(geom, tm_fmax, na)
    act = np.zeros((na, 9))
    grip = zeros_aligned(nnl)
    slanes = zeros_aligned2(SL_ROWS, nnl)
    sucker_lenl = zeros_aligned2(2, nnl)
    for r in range(2):
        sucker_lenl[r] = np.repeat(np.append(sucker_len[r], 0.0), na)
    boxes = np.zeros((na, 6))
    codes = np.zeros(na, np.int8)
    clamp = np.zeros(na, np.bool_)
    amp, width, peak = (a[0] for a in pls)
    LP._activations(amp, width, peak, t_mid, p.cycle_time_s, p.cycle_time_s, act)
    RK.half_drift(xl, vl, ql, wl, 0.0, wsl, L, une, True)
    RK.update_geometry(xl, ql, prml, wsl, L, une)
    _t_muscles(1, wsl, prml, geoml, fibre_element, tm_fmaxl, act, mlanes, mn, mt, L, une)
    RK.internal_loads(xl, vl, ql, wl, prml, wsl, intf, intt, L, une, mn, mt)
    _t_suckers(1, xl, ql, wsl, sucker_lenl, act, cst, extf, extt, grip, slanes, L, une)
    act_rest = np.zeros_like(act)

    cases = [
        ("activations (Gaussian pulses)", _t_activations,
         (amp, width, peak, t_mid, p.cycle_time_s, p.cycle_time_s, act)),
        ("half drift, rotation recomputed", _t_drift, (xl, vl, ql, wl, wsl, L, une, True)),
        ("half drift, rotation cached", _t_drift, (xl, vl, ql, wl, wsl, L, une, False)),
        ("geometry (lengths, strains, curvature)", _t_geometry, (xl, ql, prml, wsl, L, une)),
        ("muscles (mid-cycle)", _t_muscles,
         (wsl, prml, geoml, fibre_element, tm_fmaxl, act, mlanes, mn, mt, L, une)),
        ("muscles (rest: activations 0)", _t_muscles,
         (wsl, prml, geoml, fibre_element, tm_fmaxl, act_rest, mlanes, mn, mt, L, une)),
        ("internal loads", _t_internal, (xl, vl, ql, wl, prml, wsl, intf, intt, L, une, mn, mt)),
        ("gravity (arms, mantle)", _t_gravity,
         (prml, gravity, sprm, body_gravity, sf, extf, L, une)),
        ("suckers: adhesion (mid-cycle)", _t_suckers,
         (xl, ql, wsl, sucker_lenl, act, cst, extf, extt, grip, slanes, L, une)),
        ("drag (arms)", _t_drag, (vl, wsl, cst, extf, fe, L, une)),
        ("arm-body joints", _t_joints,
         (sx, sv, sQ, sw, sf, st, attach, xl, vl, ql, wl, extf, extt, joint, zero_joint,
          rest_rot)),
        ("arm-arm contact", _t_arm_contact, (xl, vl, wsl, intf, extf, boxes, contact_k0, cst)),
        ("floor contact + friction (arms)", _t_floor,
         (xl, vl, ql, wl, prml, wsl, intf, intt, extf, extt, plane, contact, L, une)),
        ("mantle: floor contact, drag", _t_body, (sx, sv, sQ, sw, sf, st, cst)),
        ("kick and damping", _t_kick, (vl, wl, intf, extf, intt, extt, prml, wsl, L, une, clamp)),
        ("suckers: implicit grip (mid-cycle)", _t_grip,
         (vl, wl, ql, prml, wsl, grip, p.dt_s, slanes, L, une)),
        ("zero loads, mantle kick/drifts", _t_zero_sphere,
         (extf, extt, sx, sv, sQ, sw, sf, st, sprm, cst)),
        ("divergence check (per check)", _t_check,
         (xl, vl, wl, wsl, L, une, codes, sx, sv, cst)),
    ]
    return cases, {"model": model, "state": state, "pulses": pls, "t_mid": t_mid, "p": p,
                   "na": na, "ne": ne}


def time_case(fn, fargs, reps: int, repeat: int) -> float:
    """Best-of-``repeat`` CPU seconds of ``fn(reps, *fargs)`` (compiled first)."""
    fn(1, *fargs)
    best = np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        fn(reps, *fargs)
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--bits-save", type=Path, default=None,
                    help="save the exactness check's outputs to this .npz (no profile)")
    ap.add_argument("--bits-check", type=Path, default=None,
                    help="compare the exactness check's outputs with this .npz (no profile)")
    ap.add_argument("--preset", default=PRESET,
                    help=f"the preset profiled (default {PRESET}; e.g. medium40)")
    ap.add_argument("--control", choices=("reference", "shipped"), default="reference",
                    help="the control driving the profiled state and the f timing: the "
                    "reference gait or the shipped model's best control")
    ap.add_argument("--only", nargs="*", default=None,
                    help="time only the components whose names contain one of these "
                    "strings (and skip the full step, f and engine figures)")
    args = ap.parse_args()
    if args.bits_save is not None or args.bits_check is not None:
        raise SystemExit(bits(args.bits_save, args.bits_check))
    numba.set_num_threads(1)
    preset = args.preset
    cases, ctx = components(preset, args.control)
    model, state, pls, t_mid, p = (ctx[k] for k in ("model", "state", "pulses", "t_mid", "p"))
    na, ne = ctx["na"], ctx["ne"]
    if args.only:
        cases = [c for c in cases if any(o in c[0] for o in args.only)]
    reps = 300 if args.quick else 3000
    repeat = 3 if args.quick else 5
    per = reps * ne * na
    figures: dict = {"preset": preset, "control": args.control, "arms": na, "elements": ne,
                     "ns_per_element_step": {}}
    print(f"octopus step profile: {preset}, {args.control} control, {na} arms x {ne} elements "
          f"as the lanes of one chunk, 1 thread, best of {repeat} x {reps} calls")
    total = 0.0
    for name, fn, fargs in cases:
        ns = time_case(fn, fargs, reps, repeat) / per * 1e9
        out = fn(reps, *fargs) if name.startswith("arm-arm") else None
        if name.startswith("divergence"):
            ns /= LP.CHECK_EVERY
            name = f"divergence check (every {LP.CHECK_EVERY} steps)"
        if name.startswith("arm-arm"):
            figures["arm_pairs_in_contact_kernel"] = float(out)
        figures["ns_per_element_step"][name] = ns
        if "rest:" not in name and "rotation cached" not in name:
            total += ns
        print(f"  {name:42s} {ns:7.2f} ns")
    print(f"  {'sum (mid-cycle, drift once each way)':42s} {total:7.2f} ns")
    if args.only:
        emit(figures, args.json)
        return
    steps = 200 if args.quick else 1000
    full_mid = _full_step_ns(model, state, pls, t_mid, steps, p.cycle_time_s, repeat)
    full_rest = _full_step_ns(model, state, pls, t_mid, steps, 0.0, repeat)
    figures["sum_of_components"] = total
    figures["full_step_mid_cycle"] = full_mid
    figures["full_step_rest"] = full_rest
    print(f"  {'full step, mid-cycle (run_batch)':42s} {full_mid:7.2f} ns = "
          f"{1e9 / full_mid:.3e} element-steps/s")
    print(f"  {'full step, rest phase (run_batch)':42s} {full_rest:7.2f} ns = "
          f"{1e9 / full_rest:.3e} element-steps/s")
    f_s, f_elem = _f_seconds(2 if args.quick else 5, preset, args.control)
    eng = _engine_rate(500 if args.quick else 2000, repeat)
    figures["f_seconds"] = f_s
    figures["f_element_steps"] = f_elem
    figures["f_element_steps_per_s"] = f_elem / f_s
    figures["engine_element_steps_per_s"] = eng
    figures["f_seconds_at_engine_rate"] = f_elem / eng
    figures["goal_f_le_0_5_s"] = bool(f_s <= 0.5)
    print(f"one f at {preset} ({args.control} control, 2 simulations, 1 thread, best of "
          f"{2 if args.quick else 5}): {f_s:.3f} s = {f_elem / f_s:.3e} element-steps/s "
          f"(goal <= 0.5 s: {'met' if f_s <= 0.5 else 'not met'})")
    print(f"bare rod engine, same run (RodSystem, 8 x 50-element rods, 1 thread): "
          f"{eng:.3e} element-steps/s, i.e. {f_elem / eng:.3f} s for one f's element-steps")
    emit(figures, args.json)


if __name__ == "__main__":
    main()
