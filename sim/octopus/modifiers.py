"""Plant modifiers for adaptation studies (paper, "Adaptation evaluation")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.control import N_ARMS


@dataclass(frozen=True)
class PlantModifiers:
    """Changes to the nominal robot, applied inside the simulation.

    Attributes:
        muscle_scale: factor on every muscle's maximum stress (LM, TM, OM) [-].
        suction_scale: factor on sucker adhesion and damping [-].
        disabled_arms: 1-based arms whose nine elements produce nothing.
        friction: optional (kinetic forward, backward, sideways) floor
            coefficients replacing the preset's; static ones scale with them.
    """

    muscle_scale: float = 1.0
    suction_scale: float = 1.0
    disabled_arms: tuple[int, ...] = ()
    friction: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("muscle_scale", "suction_scale"):
            val = getattr(self, name)
            if not (np.isfinite(val) and 0.0 <= val <= 10.0):
                raise ValueError(f"{name} must be in [0, 10], got {val}")
        arms = tuple(int(a) for a in self.disabled_arms)
        if any(not 1 <= a <= N_ARMS for a in arms) or len(set(arms)) != len(arms):
            raise ValueError(
                f"disabled_arms must be distinct arms in 1..{N_ARMS}, got {self.disabled_arms}"
            )
        object.__setattr__(self, "disabled_arms", tuple(sorted(arms)))
        if self.friction is not None:
            fr = tuple(float(c) for c in self.friction)
            if len(fr) != 3 or any(not (np.isfinite(c) and 0.0 <= c <= 5.0) for c in fr):
                raise ValueError(
                    f"friction must be three coefficients in [0, 5], got {self.friction}"
                )
            object.__setattr__(self, "friction", fr)

    def arm_gain(self) -> np.ndarray:
        """(8,) 0/1 factor per arm."""
        g = np.ones(N_ARMS)
        for a in self.disabled_arms:
            g[a - 1] = 0.0
        return g
