"""Control vectors as the API shows them, and edit constraints as arrays.

The layout and the paper's presets are :mod:`sim.control`'s; this module only
turns request models into arrays (selecting channels by index, name or
pattern) and arrays into the per-arm view of the responses.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

import numpy as np

from api.errors import InvalidRequest
from sim.control import (
    DIM,
    ELEMENTS,
    N_ARMS,
    PARAMS,
    channel_names,
    constraint_preset,
    parse_channel,
    to_structured,
)

_NAMES = channel_names()
_AMP = np.array([name.endswith(".amp") for name in _NAMES])


def structured(u: np.ndarray) -> dict[str, dict[str, dict[str, float]]]:
    """One control (216,) as ``{"arm1": {"LM1": {"amp": c, ...}, ...}, ...}``."""
    s = to_structured(np.asarray(u, dtype=np.float64))
    return {
        f"arm{m + 1}": {
            e: {p: float(s[m, i, j]) for j, p in enumerate(PARAMS)} for i, e in enumerate(ELEMENTS)
        }
        for m in range(N_ARMS)
    }


def select_channels(selectors: list[int | str]) -> np.ndarray:
    """(216,) bool mask of the channels named by indices, names or patterns."""
    mask = np.zeros(DIM, dtype=bool)
    for sel in selectors:
        if isinstance(sel, int):
            if not 0 <= sel < DIM:
                raise InvalidRequest(f"channel index {sel} is outside 0..{DIM - 1}")
            mask[sel] = True
        elif any(c in sel for c in "*?["):
            hits = [i for i, name in enumerate(_NAMES) if fnmatch.fnmatchcase(name, sel)]
            if not hits:
                raise InvalidRequest(
                    f"channel pattern {sel!r} matches no channel (names look like 'arm3.LM1.amp')"
                )
            mask[hits] = True
        else:
            try:
                mask[parse_channel(sel)] = True
            except ValueError as err:
                raise InvalidRequest(f"channel {sel!r}: {err}") from err
    return mask


@dataclass(frozen=True)
class Constraint:
    """Equality and bound constraints on B controls.

    Attributes:
        mask: (216,) bool, channels held at ``values``.
        values: (B, 216) float64, the held values (only masked entries matter).
        lower, upper: (B, 216) float64 bounds; -1 and 1 where unconstrained.
    """

    mask: np.ndarray
    values: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def bounded(self) -> np.ndarray:
        """(216,) bool, channels with a bound tighter than [-1, 1]."""
        return np.any(self.lower > -1.0, axis=0) | np.any(self.upper < 1.0, axis=0)

    @property
    def channels(self) -> np.ndarray:
        """(216,) bool, every channel under some constraint."""
        return self.mask | self.bounded

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper), each (B, 216): a held channel is the box [value, value]."""
        return (
            np.where(self.mask, self.values, self.lower),
            np.where(self.mask, self.values, self.upper),
        )

    def impose(self, u: np.ndarray) -> np.ndarray:
        """(B, 216): ``u`` with held channels replaced and the rest clipped to the bounds."""
        out = np.clip(u, self.lower, self.upper)
        out[:, self.mask] = self.values[:, self.mask]
        return out

    def violation(self, u: np.ndarray) -> np.ndarray:
        """(B,) largest violation per control (0.0 when satisfied exactly)."""
        eq = np.abs(u - self.values)[:, self.mask]
        below = np.maximum(self.lower - u, 0.0)
        above = np.maximum(u - self.upper, 0.0)
        parts = [below.max(axis=1), above.max(axis=1)]
        if eq.size:
            parts.append(eq.max(axis=1))
        return np.max(np.stack(parts), axis=0)


def build_constraint(u: np.ndarray, preset: str | None, constraints: list) -> Constraint:
    """Resolve a preset and/or channel constraints for the (B, 216) controls ``u``.

    Later constraints override earlier ones on the same channel; a channel
    that gets a value loses its bounds and vice versa.
    """
    b = u.shape[0]
    mask = np.zeros(DIM, dtype=bool)
    values = u.copy()
    lower = np.full((b, DIM), -1.0)
    upper = np.full((b, DIM), 1.0)
    if preset is not None:
        pmask, pvalues = constraint_preset(preset, u)
        mask |= pmask
        values[:, pmask] = pvalues[:, pmask]
    for c in constraints or ():
        sel = select_channels(c.channels)
        if c.value is not None or c.scale is not None:
            if c.scale is not None:
                if not np.all(_AMP[sel]):
                    bad = [_NAMES[i] for i in np.flatnonzero(sel & ~_AMP)[:3]]
                    raise InvalidRequest(f"scale applies to amplitude channels only, not {bad}")
                values[:, sel] = c.scale * (u[:, sel] + 1.0) - 1.0
            else:
                values[:, sel] = c.value
            mask |= sel
            lower[:, sel], upper[:, sel] = -1.0, 1.0
        else:
            mask &= ~sel
            values[:, sel] = u[:, sel]
            lower[:, sel] = -1.0 if c.lower is None else c.lower
            upper[:, sel] = 1.0 if c.upper is None else c.upper
    return Constraint(mask=mask, values=values, lower=lower, upper=upper)


def channel_list(mask: np.ndarray) -> list[str]:
    """Names of the channels in a (216,) mask."""
    return [_NAMES[i] for i in np.flatnonzero(mask)]
