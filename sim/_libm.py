"""Elementary functions with the same bits on every x86-64 CPU (and in numba).

Why: numpy picks its ufunc loops at run time by the CPU's features. On a
CPU with AVX-512, ``np.exp``, ``np.log``, ``np.arccos``, ``np.arctan2`` and
``np.power`` run numpy's own vector implementations, which differ from the C
library's in the last bit for 3–9 % of arguments (log: 0.07 %; measured
2026-12-18 on an Intel Xeon with AVX-512, numpy 2.4.6: 200,000 arguments each;
``sin``, ``cos`` and ``sqrt`` agreed everywhere). On a CPU without AVX-512
(e.g. AMD Zen 3) numpy calls the C library. The robot's contact dynamics
amplify a last-bit difference in a damping constant or a cut-off to about
1e-3 in f after a simulation, so the same control and code gave different
values on the two machines (the shipped model's best control: +0.36262 on
Zen 3, +0.36219 on the Xeon).

The numba kernels were never affected: without Intel's SVML (not a
dependency; ``numba -s`` shows it off) numba lowers ``math``/``np``
elementary functions in jitted code to scalar calls of the C library, as
PyElastica's kernels do. So this module gives the Python-level simulator
code the same: numba ufuncs whose loops call the C library per element
(glibc picks one implementation per CPU class, its FMA one on every x86-64
CPU with FMA and AVX2). They broadcast and accept scalars like numpy's.
Simulator code outside jitted functions must use these instead of numpy's
(tests/sim/test_libm.py checks the sources and the results).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

# The kernels' scalar bodies; numba turns each into a ufunc on first use
# (importing this module does not import numba: the light modules that
# import sim.control, e.g. api.schemas, stay light).


def _exp(x):
    return math.exp(x)


def _log(x):
    return math.log(x)


def _arccos(x):
    return math.acos(x) if -1.0 <= x <= 1.0 else math.nan


def _arctan2(y, x):
    return math.atan2(y, x)


def _power(x, p):
    return math.pow(x, p)


@cache
def _ufuncs() -> dict:
    """The five numba ufuncs, compiled (or loaded from numba's cache) once per process."""
    from numba import vectorize

    one, two = ["float64(float64)"], ["float64(float64, float64)"]
    return {
        "exp": vectorize(one, cache=True)(_exp),
        "log": vectorize(one, cache=True)(_log),
        "arccos": vectorize(one, cache=True)(_arccos),
        "arctan2": vectorize(two, cache=True)(_arctan2),
        "power": vectorize(two, cache=True)(_power),
    }


def exp(x) -> np.ndarray:
    """e**x elementwise, the C library's result."""
    return _ufuncs()["exp"](x)


def log(x) -> np.ndarray:
    """Natural logarithm elementwise, the C library's result."""
    return _ufuncs()["log"](x)


def arccos(x) -> np.ndarray:
    """Inverse cosine [rad] in [0, pi] elementwise, the C library's result (NaN outside [-1, 1])."""
    return _ufuncs()["arccos"](x)


def arctan2(y, x) -> np.ndarray:
    """Angle of the point (x, y) [rad] in [-pi, pi] elementwise, the C library's result."""
    return _ufuncs()["arctan2"](y, x)


def power(x, p) -> np.ndarray:
    """x**p elementwise, the C library's ``pow``."""
    return _ufuncs()["power"](x, p)
