"""A hand-made reference gait (ours), for tests, the CLI and the benchmarks.

Four front arms (1, 8, 2, 7: the ones around the crawl direction 0) pull and
four rear arms (3, 6, 4, 5) push, in anti-phase over the cycle:

* front arms: mid-arm suckers S_m grip around t = T/4 while all four LMs
  shorten the arm (pulling the body toward the grip); around 3T/4 the grip
  is released and TM lengthens the arm, which slides forward;
* rear arms: LMs shorten the free arm around T/4 (the tip slides in), S_m
  grips around 3T/4 while TM lengthens the arm (pushing the body forward).

Timings (pulse widths 0.3 / 0.5 of the width range, suckers peaking at
0.25 T and 0.75 T) were picked by hand from a small grid of 48 variants on
the ``fast`` preset (the best of them); the gait is mirror-symmetric about
the x axis, so it crawls straight along +x with no net yaw.
"""

from __future__ import annotations

import numpy as np

from sim.control import DIM, channel_index

FRONT_ARMS = (1, 8, 2, 7)
REAR_ARMS = (3, 6, 4, 5)
_LMS = ("LM1", "LM2", "LM3", "LM4")


def _set(u: np.ndarray, arm: int, element: str, amp: float, width: float, phase: float) -> None:
    """Write one pulse given in unit terms (activation, width fraction of the range, phase / T)."""
    u[channel_index(arm, element, "amp")] = 2.0 * amp - 1.0
    u[channel_index(arm, element, "width")] = 2.0 * width - 1.0
    u[channel_index(arm, element, "phase")] = 2.0 * (phase % 1.0) - 1.0


def reference_gait(amplitude: float = 1.0) -> np.ndarray:
    """The reference crawl toward +x, (216,) control; ``amplitude`` in [0, 1] scales every pulse."""
    if not 0.0 <= amplitude <= 1.0:
        raise ValueError(f"amplitude must be in [0, 1], got {amplitude}")
    u = -np.ones(DIM)
    grip_w, muscle_w, t_grip = 0.3, 0.5, 0.25
    for arm in FRONT_ARMS:
        _set(u, arm, "Sm", amplitude, grip_w, t_grip)
        for lm in _LMS:
            _set(u, arm, lm, amplitude, muscle_w, t_grip + 0.05)
        _set(u, arm, "TM", amplitude, muscle_w, t_grip + 0.5)
    for arm in REAR_ARMS:
        _set(u, arm, "Sm", amplitude, grip_w, t_grip + 0.5)
        for lm in _LMS:
            _set(u, arm, lm, amplitude, muscle_w, t_grip + 0.05)
        _set(u, arm, "TM", amplitude, muscle_w, t_grip + 0.55)
    return u
