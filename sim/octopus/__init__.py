"""The CyberOctopus: eight muscular arms on a rigid mantle, suckers, floor, simulated.

Public interface:

* :class:`PlantModifiers` — muscle/suction scales, disabled arms, friction.
* :data:`PRESETS`, :func:`get_preset`, :class:`OctopusPreset` — ``paper`` and ``fast``.
* :func:`evaluate_batch` — one cycle of each of B controls (B, 216).
* :func:`initial_state`, :func:`run_cycles`, :class:`State`, :class:`CycleResult`
  — multi-cycle simulation with the state carried over (waypoints, rendering).
"""

from sim.octopus.modifiers import PlantModifiers
from sim.octopus.presets import PRESETS, OctopusPreset, get_preset
from sim.octopus.simulate import CycleResult, State, evaluate_batch, initial_state, run_cycles

__all__ = [
    "PlantModifiers",
    "PRESETS",
    "OctopusPreset",
    "get_preset",
    "evaluate_batch",
    "initial_state",
    "run_cycles",
    "State",
    "CycleResult",
]
