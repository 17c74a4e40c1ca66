"""Waypoint tracking with the full-direction control (paper, Fig. 4c-d).

One canonical control ``u`` is steered cycle by cycle: before each cycle the
direction to the current waypoint is measured from the body's position and
expressed in the body frame (``phi = atan2(w - p) - yaw``), and the cycle
runs ``u_phi`` (:func:`sim.symmetry.direction_control`). The mechanical
state carries over from cycle to cycle. A waypoint counts as reached when
the body's centre comes within ``reach_m`` of it; then the next one is
targeted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim._libm import arctan2
from sim.octopus import PlantModifiers, initial_state, run_cycles
from sim.symmetry import direction_control


@dataclass
class WaypointResult:
    """Outcome of a tracking run.

    path_m: (C+1, 2) body positions at the start of each cycle and the end [m];
    yaw_rad: (C+1,) body yaw; commanded_rad: (C,) body-frame direction of each
    cycle; targets: (C,) waypoint index targeted in each cycle; reached: (K,)
    bool; status: "ok" or the divergence reason; frames: concatenated
    trajectories when recorded (see :class:`sim.octopus.CycleResult`).
    """

    path_m: np.ndarray
    yaw_rad: np.ndarray
    commanded_rad: np.ndarray
    targets: np.ndarray
    reached: np.ndarray
    status: str
    frames: dict | None = None

    @property
    def cycles(self) -> int:
        return len(self.commanded_rad)


def _concat(chunks: list[dict]) -> dict:
    # consecutive cycles share their boundary frame: keep it once
    out = {"t_s": np.concatenate([chunks[0]["t_s"]] + [c["t_s"][1:] for c in chunks[1:]])}
    for key in ("arms", "activation", "body"):
        out[key] = np.concatenate([chunks[0][key]] + [c[key][1:] for c in chunks[1:]], axis=0)
    return out


def track_waypoints(
    u: np.ndarray,
    waypoints_m: np.ndarray,
    preset: str = "fast",
    modifiers: PlantModifiers | None = None,
    max_cycles: int = 20,
    reach_m: float = 0.03,
    record: bool = False,
) -> WaypointResult:
    """Crawl through ``waypoints_m`` (K, 2) [m] steering one control ``u`` (216,)."""
    wp = np.asarray(waypoints_m, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) == 0 or not np.all(np.isfinite(wp)):
        raise ValueError(f"waypoints_m must be a finite (K, 2) array, got shape {wp.shape}")
    if max_cycles < 1 or not reach_m > 0:
        raise ValueError("max_cycles must be >= 1 and reach_m > 0")
    u = np.asarray(u, dtype=np.float64)
    state = initial_state(1, preset, modifiers)
    path = [state.sx[0, :2].copy()]
    yaw = [float(state.yaw_rad()[0])]
    commanded, targets, chunks = [], [], []
    reached = np.zeros(len(wp), dtype=bool)
    target, status = 0, "ok"
    for _ in range(max_cycles):
        while target < len(wp) and np.linalg.norm(wp[target] - path[-1]) < reach_m:
            reached[target] = True
            target += 1
        if target == len(wp):
            break
        d = wp[target] - path[-1]
        phi_body = float(arctan2(d[1], d[0]) - yaw[-1])
        commanded.append(arctan2(np.sin(phi_body), np.cos(phi_body)))
        targets.append(target)
        res = run_cycles(state, direction_control(u, phi_body)[None], preset, modifiers, 1, record)
        if res.status[0] != "ok":
            status = res.reasons[0]
            break
        if record:
            chunks.append({k: v[0] if k != "t_s" else v for k, v in res.frames.items()})
        path.append(state.sx[0, :2].copy())
        yaw.append(float(state.yaw_rad()[0]))
    while status == "ok" and target < len(wp) and np.linalg.norm(wp[target] - path[-1]) < reach_m:
        reached[target] = True
        target += 1
    frames = None
    if chunks:
        cat = _concat(chunks)
        frames = {k: (v[None] if k != "t_s" else v) for k, v in cat.items()}
    return WaypointResult(
        path_m=np.array(path),
        yaw_rad=np.array(yaw),
        commanded_rad=np.array(commanded),
        targets=np.array(targets, dtype=np.int64),
        reached=reached,
        status=status,
        frames=frames,
    )
