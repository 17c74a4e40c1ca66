"""Elementary functions with the same bits on every x86-64 CPU (and in numba).

Why: numpy picks its ufunc loops at run time by the CPU's features. On a
CPU with AVX-512, ``np.exp``, ``np.log``, ``np.arccos``, ``np.arctan2`` and
``np.power`` run numpy's own vector implementations, which differ from the C
library's in the last bit for about 5 % of arguments (measured 2026-12-18 on
an Intel Xeon with AVX-512, numpy 2.4.6: 200,000 uniform arguments each;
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

from numba import vectorize


@vectorize(["float64(float64)"], cache=True)
def exp(x):
    """e**x [same units as numpy's], the C library's result."""
    return math.exp(x)


@vectorize(["float64(float64)"], cache=True)
def log(x):
    """Natural logarithm, the C library's result."""
    return math.log(x)


@vectorize(["float64(float64)"], cache=True)
def arccos(x):
    """Inverse cosine [rad] in [0, pi], the C library's result (NaN outside [-1, 1])."""
    return math.acos(x) if -1.0 <= x <= 1.0 else math.nan


@vectorize(["float64(float64, float64)"], cache=True)
def arctan2(y, x):
    """Angle of the point (x, y) [rad] in [-pi, pi], the C library's result."""
    return math.atan2(y, x)


@vectorize(["float64(float64, float64)"], cache=True)
def power(x, p):
    """x**p, the C library's ``pow``."""
    return math.pow(x, p)
