"""The kernels of the Cosserat-rod engine (PyElastica 1.0.0's scheme), for L rods
at once ("lanes"); with L = 1 the layout is PyElastica's own.

This module is the kernels' one name space (``from sim.rod import kernels as
RK``); they live by what they compute in :mod:`sim.rod.arithmetic` (LLVM's
vectoriser budget, correctly rounded division), :mod:`sim.rod.integrator`
(drift, kick and damping, clamped bases), :mod:`sim.rod.internal_loads`
(geometry, strains, elastic forces and couples), :mod:`sim.rod.external_loads`
(gravity, user loads), :mod:`sim.rod.floor_contact` (the floor and its
friction), :mod:`sim.rod.divergence` (the divergence check) and
:mod:`sim.rod.layout` (row indices and the chunk converters).

Every function is ``@njit(cache=True, error_model="numpy")`` (no division-by-
zero checks; the bits are unchanged), writes into preallocated outputs and
never allocates, so that a compiled loop can call it inside ``prange``. The
rod engine of :mod:`sim.rod.system` and the CyberOctopus loop compose them.

Layout. A *chunk* holds L rods (lanes) of the same n. Every per-node,
per-element or per-Voronoi quantity of a chunk is one row of ``nn * L``
float64 (nn = n + 1), column ``j = k * L + l`` for node/element k of lane l:

* the same operation on the L lanes of one element is L consecutive values,
  and a kernel's loop runs over ``j`` (elements × lanes) as one flat loop;
* a neighbour (k + 1) of column j is column ``j + L``.

State rows: x (3, nn L) [m], v (3, nn L) [m/s], Q (9, nn L) with director
component (i, j) at row 3 i + j (director d_i in lab coordinates), ω (3, nn L)
[rad/s, material frame]; parameters ``prm`` (N_PRM, nn L) and workspace
``ws`` (N_WS, nn L) use the row numbers of :mod:`sim.rod.layout`; element
rows may be ne L long. With L = 1 this is one rod in PyElastica's layout:
x (3, n+1), Q (3, 3, n) viewed as (9, n), prm and ws (N, n+1).

One Position-Verlet step (PyElastica ``PositionVerlet``), in this order::

    half_drift(x, v, Q, w, dt/2, ws, L, ne, recompute)   # x += dt/2 v; Q <- R Q
    (fix_base_values)
    update_geometry(...)                  # l, t, r, e, ε, σ, κ
    internal_loads(..., extra_n, extra_tau)
    external loads in the model's fixed order, each adding into ext_f / ext_t:
        add_loads, add_gravity, (joints, rod–rod contact), plane_contact
    kick_and_damp(...)                    # kick, clamped rates, damping
    half_drift(..., recompute=True); (fix_base_values); zero(ext_f); zero(ext_t)

Contact kernels read the forces already present, so the order of external
loads is part of the model. The second half drift of a step and the first of
the next share ω, so the first drift of every step but the very first passes
``recompute=False`` and reuses the cached rotation (same bits, one sin/cos
fewer per element-step).

Vectorisation: the flat loops over consecutive lanes are what LLVM
vectorises (one AVX instruction does the same operation for 4 lanes: the 8
arms of a candidate, or the R rods of a RodSystem candidate), while
PyElastica's rod-major order keeps a rod's neighbour differences scalar. Two
things make it happen, each measured (docs/engine.md): unsigned loop indices
(numba's negative-index handling of signed ones blocks the vectoriser), and
a larger budget for LLVM's run-time no-alias checks
(``-runtime-memory-check-threshold``, set through llvmlite's public
``set_option``, in :mod:`sim.rod.arithmetic`): numba cannot tell LLVM that
its array arguments do not overlap, so LLVM versions each loop on a run-time
overlap test, and a kernel reading ~30 rows needs more tests than LLVM's
default budget of 8 allows.

Exactness: every lane performs PyElastica's floating-point operations in
PyElastica's order (no fastmath, no FMA contraction); vector +, -, ×, ÷ and √
are IEEE-exact per lane, and the libm calls (sin, cos, arccos, pow) stay
scalar in loops of their own. Products with the zero off-diagonals of the
diagonal S, B, J, J⁻¹ are skipped (adding an exact zero keeps the sum). So
trajectories agree with PyElastica bit for bit (tests/sim/test_rod_pyelastica.py).
(There is no "fast" mode of series for the libm calls and products with
reciprocals: 1.3x faster and within ~1e-11, it could not keep PyElastica's
bits, and the robot does not need it.)

Division. The divider is what bounds these kernels (about 50 divisions per
element-step; a 4-wide vector division occupies it for 8 cycles). Where
PyElastica divides by a constant (rest lengths, masses, π, 3, the slip
tolerance) or divides several numerators by one value, :func:`_div` computes
the quotient from the divisor's correctly rounded reciprocal and two
Markstein corrections with fused multiply-adds: q = x r; q += (x - q y) r,
twice. By Markstein's theorem (Muller et al., *Handbook of Floating-Point
Arithmetic*, 2018, §4.7) the result is the correctly rounded x / y, i.e. the
same bits as the division, for finite operands away from under- and overflow
(tests/sim/test_rod_arithmetic.py checks 6·10⁶ random pairs). Differences:
the sign of a zero quotient (x = -0) and non-finite inputs give NaN where the
division gives ±inf, which only a diverged rod reaches.
"""

from __future__ import annotations

from sim.rod.arithmetic import MEMORY_CHECK_THRESHOLD, _div, _sign, fma  # noqa: F401
from sim.rod.divergence import divergence_codes  # noqa: F401
from sim.rod.external_loads import add_gravity, add_loads, zero  # noqa: F401
from sim.rod.floor_contact import (  # noqa: F401
    _add_arm_torques,
    _arm_torque,
    _element_totals,
    _elements_to_nodes,
    _elements_to_nodes2,
    _kinetic_friction,
    _slip_function,
    _static_friction,
    plane_contact,
)
from sim.rod.integrator import fix_base_values, half_drift, kick_and_damp  # noqa: F401
from sim.rod.internal_loads import internal_loads, update_geometry  # noqa: F401
from sim.rod.layout import from_chunk, to_chunk  # noqa: F401
