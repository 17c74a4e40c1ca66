"""The CyberOctopus control vector: layout, names, pulse maps, editing presets.

A control is ``u in [-1, 1]^216`` = 8 arms x 9 actuation elements x 3 pulse
parameters, arm-major and element-major within an arm (docs/architecture.md):

    index = arm * 27 + element * 3 + param        (all 0-based)

Elements, in order: LM1, LM2, LM3, LM4, TM, OM+, OM-, Sp, Sm (paper,
"Distributed actuation"). Parameters, in order: amp, width, phase.

Each element's activation is a Gaussian pulse over the locomotion cycle
``T`` (paper), windowed to the cycle so that it is exactly zero at both ends
(the form of the lab's own crawler, ours to adopt; SIM_SPEC §3). With the
cycle phase ``phi = t / T`` in [0, 1]:

    nu(phi) = a exp(-(phi - c)² / (2 s²)) (1 - (2 phi - 1)^8)

The affine maps from control units (ours):

* amplitude ``a = (c + 1) / 2`` in [0, 1];
* width (the pulse's standard deviation, a fraction of T)
  ``s = w_min + (c + 1)/2 (w_max - w_min)``, [0.05, 0.30];
* peak phase ``c = (c + 1) / 2`` in [0, 1] (no wrap: a peak at either end is
  cut by the window).

Every activation is zero at t = 0 and t = T, so a cycle starts and ends with
the muscles and suckers off; consecutive cycles of a continued crawl chain
one windowed cycle after another (phase ``(t mod T) / T``).
"""

from __future__ import annotations

import numpy as np

from sim._libm import exp, power

N_ARMS = 8
N_ELEMENTS = 9
N_PARAMS = 3
ARM_DIM = N_ELEMENTS * N_PARAMS
DIM = N_ARMS * ARM_DIM

ELEMENTS: tuple[str, ...] = ("LM1", "LM2", "LM3", "LM4", "TM", "OM+", "OM-", "Sp", "Sm")
PARAMS: tuple[str, ...] = ("amp", "width", "phase")
MUSCLES: tuple[str, ...] = ELEMENTS[:7]
SUCKERS: tuple[str, ...] = ELEMENTS[7:]

#: pulse width range as a fraction of the cycle T (ours): narrow twitches up to
#: a pulse that covers most of the cycle.
WIDTH_MIN_FRACTION = 0.05
WIDTH_MAX_FRACTION = 0.30


def channel_index(arm: int, element: str, param: str) -> int:
    """0-based index of one channel; ``arm`` is 1-based (1..8) as in the paper."""
    if not isinstance(arm, (int, np.integer)) or not 1 <= arm <= N_ARMS:
        raise ValueError(f"arm must be an integer in 1..{N_ARMS}, got {arm!r}")
    if element not in ELEMENTS:
        raise ValueError(f"unknown element {element!r}; expected one of {ELEMENTS}")
    if param not in PARAMS:
        raise ValueError(f"unknown parameter {param!r}; expected one of {PARAMS}")
    return (int(arm) - 1) * ARM_DIM + ELEMENTS.index(element) * N_PARAMS + PARAMS.index(param)


def channel_names() -> list[str]:
    """The 216 channel names in vector order, e.g. ``"arm1.LM1.amp"``."""
    return [f"arm{m + 1}.{e}.{p}" for m in range(N_ARMS) for e in ELEMENTS for p in PARAMS]


def parse_channel(name: str) -> int:
    """Index of a channel given by its name (inverse of :func:`channel_names`)."""
    parts = name.split(".")
    if len(parts) != 3 or not parts[0].startswith("arm") or not parts[0][3:].isdigit():
        raise ValueError(f"channel name must look like 'arm3.OM+.phase', got {name!r}")
    return channel_index(int(parts[0][3:]), parts[1], parts[2])


def _as_controls(u: np.ndarray) -> tuple[np.ndarray, bool]:
    arr = np.asarray(u, dtype=np.float64)
    single = arr.ndim == 1
    arr2 = arr[None, :] if single else arr
    if arr2.ndim != 2 or arr2.shape[1] != DIM:
        raise ValueError(f"controls must have shape ({DIM},) or (B, {DIM}), got {arr.shape}")
    return arr2, single


def to_structured(u: np.ndarray) -> np.ndarray:
    """View a control (216,) as (8, 9, 3) [arm, element, param], or (B, 216) as (B, 8, 9, 3)."""
    arr, single = _as_controls(u)
    out = arr.reshape(arr.shape[0], N_ARMS, N_ELEMENTS, N_PARAMS)
    return out[0] if single else out


def from_structured(s: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_structured`: (8, 9, 3) -> (216,), (B, 8, 9, 3) -> (B, 216)."""
    arr = np.asarray(s, dtype=np.float64)
    if arr.shape[-3:] != (N_ARMS, N_ELEMENTS, N_PARAMS):
        raise ValueError(f"structured control must end in (8, 9, 3), got {arr.shape}")
    return arr.reshape(*arr.shape[:-3], DIM)


def to_control(activation: np.ndarray) -> np.ndarray:
    """Inverse amplitude map: activation a in [0, 1] -> control c = 2a - 1."""
    return 2.0 * np.asarray(activation, dtype=np.float64) - 1.0


def pulse_parameters(
    u: np.ndarray, cycle_time_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map controls to pulse parameters.

    Args:
        u: (B, 216) controls in [-1, 1].
        cycle_time_s: locomotion cycle T [s].

    Returns:
        amplitude (B, 8, 9) in [0, 1], width_s (B, 8, 9) [s] (Gaussian standard
        deviation), peak_s (B, 8, 9) in [0, T] [s].
    """
    if not cycle_time_s > 0:
        raise ValueError(f"cycle_time_s must be positive, got {cycle_time_s}")
    s = to_structured(np.atleast_2d(u))
    unit = 0.5 * (np.clip(s, -1.0, 1.0) + 1.0)
    amp = unit[..., 0]
    width = (
        WIDTH_MIN_FRACTION + unit[..., 1] * (WIDTH_MAX_FRACTION - WIDTH_MIN_FRACTION)
    ) * cycle_time_s
    peak = unit[..., 2] * cycle_time_s
    return np.ascontiguousarray(amp), np.ascontiguousarray(width), np.ascontiguousarray(peak)


def window(phase) -> np.ndarray:
    """Cycle window ``1 - (2 phi - 1)^8`` for the phase phi in [0, 1] (0 at both ends)."""
    x = 2.0 * np.asarray(phase, dtype=np.float64) - 1.0
    return 1.0 - power(x, 8.0)


def activation(
    t_s: float | np.ndarray, amplitude, width_s, peak_s, cycle_time_s: float
) -> np.ndarray:
    """Windowed Gaussian activation nu(t), the reference form of the kernel's.

    ``nu = a exp(-((t' - peak) / w)² / 2) (1 - (2 t'/T - 1)^8)`` with
    ``t' = t mod T``; broadcasts over its arguments; ``t_s`` [s] is time since
    the start of the first cycle, ``width_s`` and ``peak_s`` [s]. Returns
    values in [0, 1]. (The kernel also cuts the Gaussian to 0 beyond 4.29
    widths, where it is below 1e-4 of its amplitude.)
    """
    t = np.mod(np.asarray(t_s, dtype=np.float64), cycle_time_s)
    d = t - np.asarray(peak_s)
    g = exp(-0.5 * (d / np.asarray(width_s)) ** 2)
    return np.asarray(amplitude) * g * window(t / cycle_time_s)


# --- editing constraints (docs/architecture.md) -------------------

CONSTRAINT_PRESETS: tuple[str, ...] = ("muscles_x0.75", "suction_x0.25", "arms_1357_off")


def _amp_mask(arms: tuple[int, ...], elements: tuple[str, ...]) -> np.ndarray:
    mask = np.zeros(DIM, dtype=bool)
    for m in arms:
        for e in elements:
            mask[channel_index(m, e, "amp")] = True
    return mask


def constraint_preset(name: str, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The constrained channels and their values for one of the paper's three scenarios.

    Args:
        name: one of :data:`CONSTRAINT_PRESETS`.
        u: (B, 216) original controls (or (216,)).

    Returns:
        ``(mask (216,) bool, values (B, 216))``: ``values`` equals ``u`` except
        on the masked amplitude channels, where the activation is scaled:
        ``a' = s a``, i.e. ``c' = s (c + 1) - 1`` (s = 0.75 for muscles, 0.25
        for suckers, 0 for arms 1, 3, 5, 7).
    """
    arr, _ = _as_controls(u)
    all_arms = tuple(range(1, N_ARMS + 1))
    if name == "muscles_x0.75":
        mask, scale = _amp_mask(all_arms, MUSCLES), 0.75
    elif name == "suction_x0.25":
        mask, scale = _amp_mask(all_arms, SUCKERS), 0.25
    elif name == "arms_1357_off":
        mask, scale = _amp_mask((1, 3, 5, 7), ELEMENTS), 0.0
    else:
        raise ValueError(
            f"unknown constraint preset {name!r}; expected one of {CONSTRAINT_PRESETS}"
        )
    values = arr.copy()
    values[:, mask] = scale * (arr[:, mask] + 1.0) - 1.0
    return mask, values
