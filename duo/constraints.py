"""Edit constraints as a per-channel box [lo, hi] (equality: lo = hi).

One representation for equality values and bounds lets editing project with a
single clamp, exactly, in float64.
"""

from __future__ import annotations

import numpy as np


def box_constraint(
    controls: np.ndarray,
    mask: np.ndarray,
    values: np.ndarray | None,
    lower: np.ndarray | None,
    upper: np.ndarray | None,
    dim: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate an edit request and express it as a per-channel box.

    Args:
        controls: (B, d) controls in [-1, 1].
        mask: (d,) or (B, d) bool, the constrained channels.
        values: (B, d) or (d,) equality values on masked channels, or None.
        lower, upper: (B, d) or (d,) bounds on masked channels (either or both),
            used when ``values`` is None; clipped to [-1, 1].
        dim: d.
    Returns:
        (lo, hi, mask, u), all (B, d): lo = hi = value on equality channels,
        the bounds on bounded ones, [-1, 1] elsewhere; mask and u broadcast and
        validated. Raises ValueError naming the problem.
    """
    u = np.asarray(controls, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != dim:
        raise ValueError(f"edit: controls must have shape (B, {dim}), got {u.shape}")
    if not np.all(np.isfinite(u)) or u.min() < -1.0 - 1e-9 or u.max() > 1.0 + 1e-9:
        raise ValueError("edit: controls must be finite and lie in [-1, 1]")
    u = np.clip(u, -1.0, 1.0)
    m = np.asarray(mask)
    if m.dtype != bool:
        raise ValueError(f"edit: mask must be boolean, got dtype {m.dtype}")
    try:
        m = np.broadcast_to(m, u.shape)
    except ValueError:
        raise ValueError(
            f"edit: mask must have shape ({dim},) or {u.shape}, got {m.shape}"
        ) from None

    def full(x: np.ndarray, name: str) -> np.ndarray:
        a = np.asarray(x, dtype=np.float64)
        try:
            a = np.broadcast_to(a, u.shape)
        except ValueError:
            raise ValueError(
                f"edit: {name} must have shape ({dim},) or {u.shape}, got {a.shape}"
            ) from None
        if np.any(np.isnan(a[m])):
            raise ValueError(f"edit: {name} is NaN on a masked channel")
        return a

    lo, hi = np.full(u.shape, -1.0), np.full(u.shape, 1.0)
    if values is not None:
        if lower is not None or upper is not None:
            raise ValueError("edit: give values OR lower/upper bounds, not both")
        v = full(values, "values")
        if np.any(np.abs(v[m]) > 1.0 + 1e-12):
            raise ValueError("edit: values on masked channels must lie in [-1, 1]")
        lo[m] = hi[m] = np.clip(v[m], -1.0, 1.0)
    elif lower is not None or upper is not None:
        if lower is not None:
            lo[m] = np.maximum(full(lower, "lower")[m], -1.0)
        if upper is not None:
            hi[m] = np.minimum(full(upper, "upper")[m], 1.0)
        if np.any(lo > hi):
            raise ValueError("edit: lower bound above upper bound (within [-1, 1]) on some channel")
    else:
        raise ValueError("edit: give values or lower/upper bounds for the masked channels")
    return lo, hi, np.ascontiguousarray(m), u
