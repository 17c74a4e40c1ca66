"""Recorded crawls for the studio: ``POST /v1/trajectories`` and the controls to watch.

A trajectory request is synchronous (answered when simulated) and bounded
before anything runs, with the same rules as an evaluation job: at most
``max_eval_controls`` controls (and the schema's
:data:`~api.schemas.MAX_TRAJECTORY_CONTROLS`), a cost in ``medium``-control
equivalents (:func:`api.service.eval_cost`, 2 simulations per control at
direction 0, 3 otherwise) at most ``max_eval_cost``, the ``paper`` preset only
for the keys that may run it, and at most ``eval_workers`` requests
simulating at once (others wait up to :data:`BUSY_WAIT_S`, then 429; waiting
requests are served one key at a time in rotation, so one key's requests in
flight never stand in front of another key's more than one at a time; a
request whose client closes the connection while it waits leaves the line,
and is never simulated). The
route (:mod:`api.routers.studio`) runs :func:`trajectories` in a thread pool
of its own with at most ``max_pending_trajectories_per_key`` requests per key
(429 beyond), and serialises the answer (up to about 4 MB) there, off the
event loop.

Sucker contacts are not state the simulator records (its capture weight
needs the element directors, which are not kept per frame): a group counts
as gripping in a frame when its activation is above :data:`GRIP_ACTIVATION`
and one of its elements' ventral surface (the centreline height minus the
local radius) is within the capture distance of the floor.
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np

from api import schemas
from api.errors import ClientGone, Forbidden, InvalidRequest, NotFound, TooManyJobs
from api.limits import KeyRoundRobin
from api.service import ModelRegistry, RunCatalog, ServedModel, check_limit, eval_cost
from api.settings import ApiSettings

#: best controls answered (a bundle keeps 64)
BEST_K = 64
#: a sucker group with less activation than this does not grip
GRIP_ACTIVATION = 0.05
#: longest a request waits for a free simulation slot before 429 [s]
BUSY_WAIT_S = 20.0
#: coordinates are answered to 10 µm, activations to 1e-4
POS_DECIMALS = 5
ACT_DECIMALS = 4
CONTACTS_NOTE = (
    "derived: a sucker group grips where its activation exceeds "
    f"{GRIP_ACTIVATION} and the ventral surface of one of its elements (centreline height "
    "minus radius) is within the capture distance of the floor; the simulator's own capture "
    "weight also needs the element directors, which are not recorded"
)

_slots_lock = threading.Lock()
_slots: dict[int, KeyRoundRobin] = {}


def _slot(workers: int) -> KeyRoundRobin:
    """The process's ``workers`` simulator slots, handed out one key at a time in
    rotation (each key's requests in arrival order)."""
    with _slots_lock:
        return _slots.setdefault(workers, KeyRoundRobin(workers))


def resolve_model(models: ModelRegistry, run: str | None) -> ServedModel | None:
    """The model named ``run`` (404 if not served), else the default one, else None."""
    if run is not None:
        return models.get(run)
    return models.get(None) if models.all() else None


def plant(sim_preset: str, modifiers: schemas.Modifiers):
    """The :class:`sim.octopus.PlantModifiers` of the API's modifiers (friction
    is a scale of the preset's nominal coefficients, as for evaluations)."""
    from sim.octopus import PlantModifiers, get_preset

    friction = None
    if modifiers.friction is not None:
        nominal = get_preset(sim_preset).floor_kinetic
        friction = tuple(float(modifiers.friction) * c for c in nominal)
    try:
        return PlantModifiers(
            muscle_scale=modifiers.muscle_scale,
            suction_scale=modifiers.suction_scale,
            disabled_arms=tuple(modifiers.disabled_arms),
            friction=friction,
        )
    except ValueError as err:  # e.g. an arm listed twice
        raise InvalidRequest(f"modifiers: {err}") from None


def trajectory_cost(n_controls: int, sim_preset: str, direction_deg: float) -> float:
    """Cost in medium-control equivalents (an evaluation's control is 2 simulations)."""
    sims = 2 if _canonical(direction_deg) else 3
    return eval_cost(n_controls, sim_preset) * sims / 2


def _canonical(direction_deg: float) -> bool:
    return math.remainder(direction_deg, 360.0) == 0.0


def _frame_index(n_native: int, max_frames: int) -> np.ndarray:
    if n_native <= max_frames:
        return np.arange(n_native)
    return np.unique(np.linspace(0, n_native - 1, max_frames).round().astype(int))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _contacts(arms: np.ndarray, act: np.ndarray, p) -> tuple[np.ndarray, list[list[int]]]:
    """(F, 8, 2) grip flags of the Sp / Sm groups and their [first, last] nodes."""
    from sim.octopus.suckers import sucker_lengths

    n = p.n_elements
    lengths = sucker_lengths(p)  # (2, n) overlap of each element with each group
    radius = np.linspace(p.arm_base_radius_m, p.arm_tip_radius_m, n)
    z_mid = 0.5 * (arms[:, :, 2, :-1] + arms[:, :, 2, 1:])  # (F, 8, n)
    near = (z_mid - radius) <= p.sucker_capture_m
    out = np.zeros(arms.shape[:2] + (2,), dtype=np.int64)
    nodes = []
    for g in range(2):
        elems = lengths[g] > 0
        out[:, :, g] = (near[:, :, elems].any(axis=-1) & (act[:, :, 7 + g] > GRIP_ACTIVATION))
        idx = np.flatnonzero(elems)
        nodes.append([int(idx[0]), int(idx[-1]) + 1] if len(idx) else [0, 0])
    return out, nodes


def _simulate(u: np.ndarray, u_rec: np.ndarray | None, preset: str, mods):
    """(recorded result, canonical result, boundary result) of the batch."""
    from sim.objective import boundary_control
    from sim.octopus import evaluate_batch

    if u_rec is None:  # direction 0: the recorded run is the objective's canonical run
        rec = evaluate_batch(u, preset, mods, record=True)
        canon = rec
    else:
        rec = evaluate_batch(u_rec, preset, mods, record=True)
        canon = evaluate_batch(u, preset, mods)
    bound = evaluate_batch(boundary_control(u), preset, mods)
    return rec, canon, bound


def _guarded_simulate(*args):
    if "torch" not in sys.modules:
        return _simulate(*args)
    import torch

    from contract.threads import set_torch_threads

    threads = torch.get_num_threads()
    try:
        return _simulate(*args)
    finally:
        # numba's OpenMP layer resets torch's thread count (as for evaluations)
        set_torch_threads(threads)


def trajectories(
    settings: ApiSettings,
    model: ServedModel | None,
    req: schemas.TrajectoryRequest,
    key: str,
    gone: threading.Event | None = None,
) -> schemas.TrajectoryResponse:
    """The recorded crawls of ``req.controls`` (see :class:`schemas.TrajectoryRequest`).

    ``gone`` is set once the client has closed its connection: a request still
    waiting for a simulator slot then leaves the line and nothing is
    simulated (:class:`ClientGone`); a simulation that has started runs to
    its end (compiled code cannot be interrupted)."""
    from sim.control import ELEMENTS
    from sim.objective import DEFAULT_UNITS, LAMBDA, f_value, j_ang, unit_length_m
    from sim.octopus import get_preset
    from sim.symmetry import direction_control

    preset = req.sim_preset or (model.sim_preset() if model else None) or "fast"
    try:  # a served model's own preset may be any the simulator knows (medium32, ...)
        get_preset(preset)
    except ValueError as err:
        raise InvalidRequest(f"sim_preset: {err}") from None
    if preset == "paper" and not settings.may_run_paper(key):
        raise Forbidden(
            "paper-preset trajectories are only for the keys in DUO_API_PAPER_KEYS; "
            "ask for sim_preset fast, medium or medium40"
        )
    n = len(req.controls)
    check_limit("controls", n, settings.max_eval_controls)
    cost = trajectory_cost(n, preset, req.direction_deg)
    if cost > settings.max_eval_cost:
        raise InvalidRequest(
            f"these trajectories cost {cost:.1f} medium-control equivalents ({n} controls at "
            f"{preset}, direction {req.direction_deg:g}), above this server's limit of "
            f"{settings.max_eval_cost:g} (DUO_API_MAX_EVAL_COST); send fewer controls or a "
            "cheaper sim_preset"
        )
    modifiers = req.modifiers or schemas.Modifiers()
    mods = plant(preset, modifiers)
    spec = getattr(model, "spec", None)
    octopus = getattr(spec, "kind", None) == "octopus"
    lam = float(spec.lam) if octopus else LAMBDA
    units = str(spec.units) if octopus else DEFAULT_UNITS
    k = 1.0 / unit_length_m(units)

    u = np.asarray(req.controls, dtype=np.float64)
    phi = math.radians(req.direction_deg)
    u_rec = None if _canonical(req.direction_deg) else np.clip(direction_control(u, phi), -1, 1)
    slot = _slot(settings.eval_workers)
    left = "the client closed the connection while the request waited for the simulator"
    if not slot.acquire(key, timeout=BUSY_WAIT_S, cancelled=gone.is_set if gone else None):
        if gone is not None and gone.is_set():
            raise ClientGone(f"{left}; nothing was simulated")
        raise TooManyJobs("the simulator is busy with other trajectories; retry later")
    try:
        if gone is not None and gone.is_set():  # just as the slot came
            raise ClientGone(f"{left}; nothing was simulated")
        tic = time.perf_counter()
        rec, canon, bound = _guarded_simulate(u, u_rec, preset, mods)
        wall = time.perf_counter() - tic
    finally:
        slot.release()

    p = get_preset(preset)
    fr = rec.frames
    sel = _frame_index(len(fr["t_s"]), req.max_frames)
    arms = np.nan_to_num(fr["arms"][:, sel], nan=0.0, posinf=0.0, neginf=0.0)
    body = np.nan_to_num(fr["body"][:, sel], nan=0.0, posinf=0.0, neginf=0.0)
    act = np.clip(np.nan_to_num(fr["activation"][:, sel]), 0.0, 1.0)
    ok_f = canon.ok & bound.ok
    values = f_value(
        canon.dx_m * k, canon.dy_m * k, canon.dphi_rad,
        bound.dx_m * k, bound.dy_m * k, bound.dphi_rad, lam,
    )
    out = []
    for i in range(n):
        contacts, sucker_nodes = _contacts(arms[i], act[i], p)
        ok = bool(rec.ok[i] and ok_f[i])
        reason = ""
        if not rec.ok[i]:
            reason = f"recorded run {rec.reasons[i]}"
        elif not canon.ok[i]:
            reason = f"canonical run {canon.reasons[i]}"
        elif not bound.ok[i]:
            reason = f"boundary run {bound.reasons[i]}"
        dx, dy = float(rec.dx_m[i]), float(rec.dy_m[i])
        out.append(
            schemas.Trajectory(
                index=i,
                status="ok" if ok else "failed",
                reason=reason,
                f=_finite(values[i]) if ok_f[i] else None,
                dx_m=_finite(dx),
                dy_m=_finite(dy),
                bearing_error_rad=_finite(float(j_ang(dx, dy, phi))),
                rotation_rad=_finite(float(rec.dphi_rad[i])),
                mantle=body[i, :, :3].round(POS_DECIMALS).tolist(),
                mantle_yaw_rad=np.arctan2(body[i, :, 4], body[i, :, 3]).round(5).tolist(),
                arms=arms[i].round(POS_DECIMALS).tolist(),
                activation=act[i].round(ACT_DECIMALS).tolist(),
                contacts=contacts.tolist(),
            )
        )
    return schemas.TrajectoryResponse(
        run=model.run if model is not None else None,
        sim_preset=preset,
        direction_deg=req.direction_deg,
        modifiers=modifiers,
        lam=lam,
        units=units,
        cost=cost,
        frames=len(sel),
        t_s=np.asarray(fr["t_s"])[sel].round(6).tolist(),
        cycle_time_s=p.cycle_time_s,
        n_nodes=p.n_elements + 1,
        channels=list(ELEMENTS),
        sucker_nodes=sucker_nodes,
        body_radius_m=p.body_radius_m,
        contacts_note=CONTACTS_NOTE,
        wall_s=wall,
        trajectories=out,
    )


def best_controls(
    models: ModelRegistry, catalog: RunCatalog | None, run: str | None, k: int
) -> schemas.ControlList:
    """The ``k`` best controls of a served model (its bundle's best), else of a
    run in the store (its evaluations, best first)."""
    served = None
    if models.all():
        try:
            served = models.get(run)
        except NotFound:
            served = None
    if served is not None:
        best_u = np.asarray(getattr(served.model, "best_u", np.zeros((0, 216))))
        best_y = np.asarray(getattr(served.model, "best_y", np.zeros(0)))
        return schemas.ControlList(
            run=served.run,
            source="model",
            controls=[
                schemas.ControlRecord(
                    control=best_u[i].tolist(),
                    value=_finite(float(best_y[i])) if i < len(best_y) else None,
                    label=f"{served.run} best #{i + 1}",
                )
                for i in range(min(k, len(best_u)))
            ],
        )
    if run is None:
        raise NotFound("no model is served; name a run of the store")
    return _store_best(catalog, run, k)


def _store_best(catalog: RunCatalog | None, run: str, k: int) -> schemas.ControlList:
    if catalog is None:
        raise NotFound(f"run {run!r} is not served and this server has no run store")
    return catalog.best_controls(run, k)  # NotFound / NotReady as the runs endpoints


def store_control_list(run_id: str, arrays, k: int) -> schemas.ControlList:
    """The ``k`` best successful evaluations of ``arrays``
    (:class:`coordinator.store.EvaluationArrays`), best first."""
    from coordinator.store import COMPLETE

    ok = np.flatnonzero((arrays.status == COMPLETE) & np.isfinite(arrays.y))
    order = ok[np.argsort(-arrays.y[ok], kind="stable")][:k]
    return schemas.ControlList(
        run=run_id,
        source="store",
        controls=[
            schemas.ControlRecord(
                control=np.asarray(arrays.controls[i], dtype=float).tolist(),
                value=_finite(float(arrays.y[i])),
                label=f"{run_id} it {int(arrays.iteration[i])} #{int(arrays.candidate[i])}",
            )
            for i in order
            if np.asarray(arrays.controls[i]).shape == (216,)
        ],
    )


def reference_gait(amplitude: float) -> schemas.ControlList:
    from sim.octopus.gaits import reference_gait as gait

    return schemas.ControlList(
        run=None,
        source="reference",
        controls=[schemas.ControlRecord(
            control=gait(amplitude).tolist(), value=None,
            label=f"reference gait (amplitude {amplitude:g})",
        )],
    )
