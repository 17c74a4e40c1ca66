"""Running the CyberOctopus: batched state, one locomotion cycle, ``evaluate_batch``.

One evaluation (SIM_SPEC §5): start from the settled rest pose, apply the
control for one windowed cycle T, let the robot rest at zero activation for
``rest_time_s``, then measure the body's planar displacement and yaw change
(so a held posture never counts as locomotion). The settle (zero activation
for ``settle_time_s``, the arms and the mantle come to rest on the floor
under gravity) does not depend on the control, so it runs once per plant and
process and every candidate starts from a copy of its final state; the same numbers as settling each
candidate, for a fraction of the work.

Yaw is read from the mantle's d1 director projected on the floor,
``Phi = atan2(d1_y, d1_x)``; a cycle's ``dphi`` is wrapped into (-pi, pi].
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from sim._libm import arctan2
from sim.control import DIM, N_ARMS, N_ELEMENTS, pulse_parameters
from sim.octopus import _loop as L
from sim.octopus.model import OctopusModel, model_for
from sim.octopus.modifiers import PlantModifiers
from sim.octopus.presets import OctopusPreset, get_preset
from sim.rod.layout import (
    DIV_CURVATURE,
    DIV_NONFINITE,
    DIV_OK,
    DIV_OUT_OF_BOUNDS,
    DIV_SPEED,
    DIV_STRAIN,
)

STATUS_OK = "ok"
STATUS_DIVERGED = "diverged"
#: candidates per kernel call (bounds the scratch memory of huge batches)
CHUNK = 64


@dataclass
class State:
    """Mechanical state of B robots (arrays C-contiguous float64).

    x, v: (B, 8, 3, n+1) [m], [m/s]; Q: (B, 8, 3, 3, n); w: (B, 8, 3, n)
    [rad/s]; body sx, sv, sw: (B, 3); sQ: (B, 3, 3); t_s: (B,) time since the
    first cycle started [s] (activation phase of the next step).
    """

    x: np.ndarray
    v: np.ndarray
    Q: np.ndarray
    w: np.ndarray
    sx: np.ndarray
    sv: np.ndarray
    sQ: np.ndarray
    sw: np.ndarray
    t_s: np.ndarray

    def __len__(self) -> int:
        return self.x.shape[0]

    def take(self, idx) -> State:
        return State(*(np.ascontiguousarray(a[idx]) for a in self.astuple()))

    def astuple(self):
        return (self.x, self.v, self.Q, self.w, self.sx, self.sv, self.sQ, self.sw, self.t_s)

    def repeat(self, b: int) -> State:
        """B copies of a one-robot state."""
        return State(*(np.ascontiguousarray(np.repeat(a[:1], b, axis=0)) for a in self.astuple()))

    def yaw_rad(self) -> np.ndarray:
        """(B,) mantle yaw [rad]."""
        return arctan2(self.sQ[:, 0, 1], self.sQ[:, 0, 0])


@dataclass
class CycleResult:
    """Outcome of simulating B controls (one or more cycles).

    dx_m, dy_m, dphi_rad: (B,) body displacement and yaw change (NaN where
    diverged); status: B strings ``"ok"`` / ``"diverged"``; reasons: B strings
    (empty when ok); steps: (B,) time steps integrated; wall_s: wall time of
    the whole batch [s]; rest_speed_m_s: (B,) mantle speed at the end [m/s];
    frames: optional dict of trajectories with
    ``t_s`` (F,), ``body`` (B, F, 12) = position (3) + director rows (9),
    ``arms`` (B, F, 8, 3, n+1) [m], ``activation`` (B, F, 8, 9).
    """

    dx_m: np.ndarray
    dy_m: np.ndarray
    dphi_rad: np.ndarray
    status: tuple[str, ...]
    reasons: tuple[str, ...]
    steps: np.ndarray
    wall_s: float
    frames: dict | None = None
    #: (B,) mantle speed at the end [m/s] (after the rest phase, if any)
    rest_speed_m_s: np.ndarray | None = None
    #: fold diagnostics, maxima over the run's divergence checks, per name of
    #: :data:`DIAG_NAMES`, each (B,) (NaN where diverged by the physics)
    diagnostics: dict | None = None

    @property
    def ok(self) -> np.ndarray:
        return np.array([s == STATUS_OK for s in self.status], dtype=bool)

    @property
    def cost(self) -> dict:
        return {"steps": int(self.steps.sum()), "wall_s": self.wall_s}


def _rest_state(model: OctopusModel) -> State:
    n = model.n
    x = np.stack([r.position for r in model.rods])[None].copy()
    Q = np.stack([r.directors for r in model.rods])[None].copy()
    return State(
        x=np.ascontiguousarray(x),
        v=np.zeros_like(x),
        Q=np.ascontiguousarray(Q),
        w=np.zeros((1, N_ARMS, 3, n)),
        sx=model.body_rest[None].copy(),
        sv=np.zeros((1, 3)),
        sQ=np.eye(3)[None].copy(),
        sw=np.zeros((1, 3)),
        t_s=np.zeros(1),
    )


#: settled rest poses per plant, the most recent SETTLED_KEEP kept (unbounded,
#: every distinct friction of API requests would add one for good)
SETTLED_KEEP = 16
_SETTLED: OrderedDict = OrderedDict()
#: numba's default "workqueue" threading layer must not be entered by two
#: Python threads at once (an API server evaluates from a thread pool), so
#: kernel launches within one process are serialised
_KERNEL_LOCK = threading.Lock()


def settled_state(model: OctopusModel) -> State:
    """The rest pose after the zero-control settle (computed once per plant)."""
    key = id(model)
    if key in _SETTLED:
        _SETTLED.move_to_end(key)
    else:
        state = _rest_state(model)
        zeros = np.zeros((1, N_ARMS, N_ELEMENTS))
        status = _advance(
            model, state, zeros, zeros + 1.0, zeros, model.preset.settle_steps, t0=0.0
        )
        if status[0] != DIV_OK:
            raise RuntimeError(
                f"the rest pose of preset {model.preset.name!r} diverged while settling"
            )
        state.t_s[:] = 0.0
        _SETTLED[key] = (model, state)  # the model is kept too, so its id stays its own
        while len(_SETTLED) > SETTLED_KEEP:
            _SETTLED.popitem(last=False)
    return _SETTLED[key][1].repeat(1)


def _advance(model, state, amp, width, peak, n_steps, t0, frames=None, rec_every=1,
             t_end=np.inf, diag=None):
    """Run the kernel on ``state`` in place; returns (status, fail_step, fail_arm).

    ``diag`` (B, N_DIAG), if given, has its running maxima of the fold
    diagnostics raised (``sim.octopus._loop._diagnose``).
    The one call of the compiled loop (its arguments packed by job): every caller
    (the evaluation, the settle, the tests) goes through here. Activations are
    zero from ``t_end`` on [s] (the rest phase). The number of arms is the
    state's (``model.attach`` and ``model.rest_rot`` need as many rows)."""
    b = len(state)
    n = model.n
    na = state.x.shape[1]
    status = np.zeros(b, dtype=np.int64)
    fail_step = np.full(b, -1, dtype=np.int64)
    fail_arm = np.zeros(b, dtype=np.int64)
    cst = model.cst.copy()
    cst[L.K_T0] = t0
    cst[L.K_ACT_END] = t_end
    if frames is None:
        tr_x = np.zeros((b, 0, na, 3, n + 1))
        tr_act = np.zeros((b, 0, na, N_ELEMENTS))
        tr_body = np.zeros((b, 0, 12))
    else:
        tr_x, tr_act, tr_body = frames
    if diag is None:
        diag = np.zeros((b, L.N_DIAG))
    with _KERNEL_LOCK:
        L.run_batch(
            state.astuple()[:8],
            (np.zeros((b, 3)), np.zeros((b, 3)), np.zeros((b, na, N_ELEMENTS)),
             np.zeros((b, na, 6))),
            (amp, width, peak),
            model.packed(),
            cst,
            int(n_steps),
            int(max(rec_every, 1)),
            (tr_x, tr_act, tr_body),
            status,
            fail_step,
            fail_arm,
            diag,
        )
    return status, fail_step, fail_arm


def pulses(controls: np.ndarray, preset: OctopusPreset, modifiers: PlantModifiers):
    """Pulse parameters (B, 8, 9) with the plant modifiers folded into the amplitudes."""
    amp, width, peak = pulse_parameters(controls, preset.cycle_time_s)
    amp = amp.copy()
    amp[:, :, :7] *= modifiers.muscle_scale
    amp[:, :, 7:] *= modifiers.suction_scale
    amp *= modifiers.arm_gain()[None, :, None]
    return np.ascontiguousarray(amp), width, peak


#: what each divergence code means, for the reason string
DIVERGENCE_WHAT = {
    DIV_NONFINITE: "NaN or inf",
    DIV_OUT_OF_BOUNDS: "a node beyond the arena bound",
    DIV_SPEED: "speed beyond the bound (energy blow-up)",
    DIV_STRAIN: "stretch beyond the strain bound",
    DIV_CURVATURE: "a bend tighter than the cross-section",
}
#: the fold diagnostics a :class:`CycleResult` reports (columns of the loop's ``diag``)
DIAG_NAMES = ("centre_curvature", "shear_deg", "node_speed_m_s", "stretch", "squeeze",
              "director_curvature", "centre_curvature_prox", "shear_prox_deg",
              "node_speed_prox_m_s", "centre_curvature_at", "shear_at")


def fold_violation(diag: dict, preset: OctopusPreset) -> list[str]:
    """Per run, what its fold diagnostics exceed of ``preset``'s fold bounds
    ("" = nothing); applied whether or not ``preset.fold_check`` is on."""
    checks = (
        ("centre_curvature", preset.fold_centre_curvature, "a centre-line fold"),
        ("shear_deg", preset.fold_shear_deg, "a shear angle"),
        ("node_speed_m_s", preset.fold_node_speed_m_s, "a node speed"),
        ("stretch", preset.fold_stretch, "a stretch"),
        ("squeeze", preset.fold_stretch, "a compression"),
    )
    out = []
    for i in range(len(diag["stretch"])):
        bad = [f"{what} beyond the fold bound ({diag[k][i]:.3g} > {bound:.3g})"
               for k, bound, what in checks if diag[k][i] > bound]
        out.append("; ".join(bad))
    return out


def _reason(code: int, step: int, arm: int, dt: float, t0: float) -> str:
    where = "the body" if arm < 0 else f"arm {arm + 1}"
    what = DIVERGENCE_WHAT.get(code, f"code {code}")
    return f"diverged: {what} in {where} at t={t0 + (step + 1) * dt:.3f} s"


def check_controls(controls) -> np.ndarray:
    u = np.ascontiguousarray(controls, dtype=np.float64)
    if u.ndim == 1:
        u = u[None]
    if u.ndim != 2 or u.shape[1] != DIM:
        raise ValueError(f"controls must have shape (B, {DIM}), got {np.shape(controls)}")
    if not np.all(np.isfinite(u)):
        raise ValueError("controls contain NaN or inf")
    if u.size and (u.min() < -1.0 - 1e-12 or u.max() > 1.0 + 1e-12):
        raise ValueError("controls must lie in [-1, 1]")
    return u


def run_cycles(
    state: State,
    controls: np.ndarray,
    preset: str | OctopusPreset = "fast",
    modifiers: PlantModifiers | None = None,
    n_cycles: int = 1,
    record: bool = False,
    rest: bool = False,
) -> CycleResult:
    """Advance ``state`` (in place) by ``n_cycles`` cycles of ``controls`` (B, 216).

    Consecutive cycles chain windowed pulses (every activation is 0 at each
    cycle boundary). With ``rest`` the cycles are followed by the preset's
    ``rest_time_s`` at zero activation, so that the displacement is read with
    the muscles off and the robot come to rest (a held posture is not
    locomotion). The state's activation clock ``t_s`` advances by the cycles
    only (it stands still during a rest, so the next cycle starts at phase 0).

    Candidates already diverged are left alone. Returns the displacement
    over these cycles (and the rest), and the mantle's residual speed.
    """
    p = get_preset(preset)
    mods = modifiers if modifiers is not None else PlantModifiers()
    model = model_for(p, mods)
    u = check_controls(controls)
    b = u.shape[0]
    if len(state) != b:
        raise ValueError(f"state holds {len(state)} robots but {b} controls were given")
    if n_cycles < 1:
        raise ValueError(f"n_cycles must be >= 1, got {n_cycles}")
    amp, width, peak = pulses(u, p, mods)
    steps = p.cycle_steps * n_cycles + (p.rest_steps if rest else 0)
    rec_every = max(1, int(round(1.0 / (p.frame_rate_hz * p.dt_s))))
    x0, y0, yaw0 = state.sx[:, 0].copy(), state.sx[:, 1].copy(), state.yaw_rad()
    t0 = float(state.t_s[0]) if b else 0.0
    if np.any(state.t_s != t0):
        raise ValueError("all robots of a state must be at the same time")
    n_frames = steps // rec_every + 1 if record else 0
    frames = None
    if record:
        frames = (
            np.zeros((b, n_frames, N_ARMS, 3, p.n_elements + 1)),
            np.zeros((b, n_frames, N_ARMS, N_ELEMENTS)),
            np.zeros((b, n_frames, 12)),
        )
    status = np.zeros(b, dtype=np.int64)
    fail_step = np.full(b, -1, dtype=np.int64)
    fail_arm = np.zeros(b, dtype=np.int64)
    diag = np.zeros((b, L.N_DIAG))
    tic = time.perf_counter()
    for lo in range(0, b, CHUNK):
        sl = slice(lo, min(lo + CHUNK, b))
        sub = state.take(sl)
        fr = None if frames is None else tuple(np.ascontiguousarray(f[sl]) for f in frames)
        dg = np.zeros((sl.stop - sl.start, L.N_DIAG))
        s, fs, fa = _advance(model, sub, amp[sl], width[sl], peak[sl], steps, t0, fr, rec_every,
                             t0 + n_cycles * p.cycle_time_s, dg)
        diag[sl] = dg
        for dst, src in zip(state.astuple(), sub.astuple(), strict=True):
            dst[sl] = src
        if frames is not None:
            for dst, src in zip(frames, fr, strict=True):
                dst[sl] = src
        status[sl], fail_step[sl], fail_arm[sl] = s, fs, fa
    wall = time.perf_counter() - tic
    state.t_s += p.cycle_steps * n_cycles * p.dt_s
    ok = status == DIV_OK
    diag[:, L.D_SHEAR] = np.degrees(diag[:, L.D_SHEAR])
    diag[:, L.D_SHEAR_PROX] = np.degrees(diag[:, L.D_SHEAR_PROX])
    diag[~ok] = np.nan
    diagnostics = {k: diag[:, i].copy() for i, k in enumerate(DIAG_NAMES)}
    folds = fold_violation(diagnostics, p) if p.fold_check else [""] * b
    physics_ok = ok
    ok = ok & np.array([not f for f in folds], dtype=bool)
    dyaw = state.yaw_rad() - yaw0
    dphi = arctan2(np.sin(dyaw), np.cos(dyaw))
    nan = np.full(b, np.nan)
    reasons = tuple(
        "" if ok[i]
        else (f"diverged: {folds[i]}" if physics_ok[i]
              else _reason(int(status[i]), int(fail_step[i]), int(fail_arm[i]), p.dt_s, t0))
        for i in range(b)
    )
    out = CycleResult(
        dx_m=np.where(ok, state.sx[:, 0] - x0, nan),
        dy_m=np.where(ok, state.sx[:, 1] - y0, nan),
        dphi_rad=np.where(ok, dphi, nan),
        status=tuple(STATUS_OK if o else STATUS_DIVERGED for o in ok),
        reasons=reasons,
        steps=np.where(physics_ok, steps, fail_step + 1).astype(np.int64),
        wall_s=wall,
        rest_speed_m_s=np.where(ok, np.linalg.norm(state.sv, axis=1), nan),
        diagnostics=diagnostics,
    )
    if record:
        # the final pose as the last frame (the kernel records at the start of steps)
        tr_x, tr_act, tr_body = frames
        tr_x[:, -1] = state.x
        tr_body[:, -1, :3] = state.sx
        tr_body[:, -1, 3:] = state.sQ.reshape(b, 9)
        tr_act[:, -1] = tr_act[:, -2] if n_frames > 1 else 0.0
        t = t0 + np.arange(n_frames) * rec_every * p.dt_s
        t[-1] = t0 + steps * p.dt_s
        out.frames = {"t_s": t, "arms": tr_x, "activation": tr_act, "body": tr_body}
    return out


def initial_state(
    batch: int, preset: str | OctopusPreset = "fast", modifiers: PlantModifiers | None = None
) -> State:
    """``batch`` robots in the settled rest pose, ready for their first cycle."""
    if batch < 0:
        raise ValueError(f"batch must be >= 0, got {batch}")
    mods = modifiers if modifiers is not None else PlantModifiers()
    settled = settled_state(model_for(get_preset(preset), mods))
    return settled.repeat(batch) if batch else settled.take(slice(0, 0))


def evaluate_batch(
    controls: np.ndarray,
    preset: str | OctopusPreset = "fast",
    modifiers: PlantModifiers | None = None,
    record: bool = False,
) -> CycleResult:
    """Simulate one cycle of each control (B, 216) from the settled rest pose,
    then the rest phase (zero activation, ``rest_time_s``), and measure.

    Returns a :class:`CycleResult`: dx, dy [m], dphi [rad], status and reason
    per control, cost (steps, wall time), and trajectories when ``record``.
    Malformed input raises ``ValueError``; a diverging control only marks
    its own entry.
    """
    u = check_controls(controls)
    state = initial_state(u.shape[0], preset, modifiers)
    if u.shape[0] == 0:
        e = np.zeros(0)
        return CycleResult(e, e, e, (), (), np.zeros(0, dtype=np.int64), 0.0, None, e)
    return run_cycles(state, u, preset, modifiers, 1, record, rest=True)
