"""Row layout of the packed per-rod parameter and workspace arrays.

Every rod of a batch carries two packed float64 arrays, both with ``n + 1``
columns (n = elements), C-contiguous:

* ``prm`` (N_PRM, n+1): constant parameters (set up once by
  :func:`sim.rod.construction.pack_params`).
* ``ws`` (N_WS, n+1): workspace written by the kernels during a step
  (geometry, strains, stresses, the cached rotation matrices, contact
  scratch). It is preallocated once; kernels never allocate.

Quantities on nodes use columns ``0..n``, on elements ``0..n-1``, on Voronoi
points ``0..n-2``; unused trailing columns are never read. A row index
constant ``P_X`` / ``W_X`` names the first row of a quantity; a vector
quantity occupies three consecutive rows (component i at ``P_X + i``).

Packing many fields into two arrays keeps kernel argument lists short, which
is what lets LLVM prove non-aliasing and vectorise (SIM_SPEC §8).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# ---- prm rows ---------------------------------------------------------------
P_MASS = 0  # (n+1) node mass [kg]
P_REST_LEN = 1  # (n) rest element length l̂ [m]
P_REST_VOR = 2  # (n-1) rest Voronoi length D̂ [m]
P_VOLUME = 3  # (n) element volume π r² l̂ [m³]
P_SHEAR = 4  # 3 rows (n): diagonal of S = (α_c G A, α_c G A, E A) [N]
P_BEND = 7  # 3 rows (n-1): diagonal of B on Voronoi points (E I1, E I2, G I3) [N m²]
P_J = 10  # 3 rows (n): diagonal of J = ρ l̂ (I1, I2, I3) [kg m²]
P_JINV = 13  # 3 rows (n): diagonal of J⁻¹ [1/(kg m²)]
P_REST_SIGMA = 16  # 3 rows (n): rest shear/stretch strain σ0 [-]
P_REST_KAPPA = 19  # 3 rows (n-1): rest curvature κ0 [1/m]
P_DAMP_V = 22  # (n+1) translational damping factor per step exp(-γ dt) [-]
P_DAMP_W = 23  # 3 rows (n): rotational damping factor per step [-]
P_INV_REST_LEN = 26  # (n) 1 / l̂ [1/m] (divisor reciprocal of _div)
P_INV_REST_VOR = 27  # (n-1) 1 / D̂ [1/m] (divisor reciprocal of _div)
P_INV_MASS = 28  # (n+1) 1 / node mass [1/kg] (lanes: divisor reciprocal)
P_INV_MSUM = 29  # (n) 1 / (m_k + m_{k+1}) [1/kg] (lanes: divisor reciprocal)
N_PRM = 30

# ---- ws rows ----------------------------------------------------------------
W_LEN = 0  # (n) current element length l (+1e-14 as PyElastica) [m]
W_TAN = 1  # 3 rows (n): unit tangent t (lab frame)
W_RAD = 4  # (n) current radius (volume conserving) [m]
W_DIL = 5  # (n) dilatation e = l / l̂ [-]
W_VDIL = 6  # (n-1) Voronoi dilatation ε [-]
W_DILRATE = 7  # (n) dilatation rate ė [1/s]
W_SIGMA = 8  # 3 rows (n): shear/stretch strain σ (material frame)
W_KAPPA = 11  # 3 rows (n-1): curvature/twist κ (material frame) [1/m]
W_STRESS = 14  # 3 rows (n): internal stress n (material frame, incl. extra_n) [N]
W_COUPLE = 17  # 3 rows (n-1): internal couple τ (material frame, incl. extra_tau) [N m]
W_ROT = 20  # 9 rows (n): cached half-step rotation matrix R[i, j] at W_ROT + 3 i + j
W_CSTRESS = 29  # 3 rows (n): Qᵀ n / e (lab frame) [N]
W_TWIST2D = 32  # 3 rows (n-1): τ / ε³ [N m]
W_TWIST3D = 35  # 3 rows (n-1): (κ × τ) D̂ / ε³ [N m]
# plane-contact scratch
W_C_NMAG = 38  # (n) |normal response force| used by friction [N]
W_C_OFF = 39  # (n) 1.0 where the element is out of contact, else 0.0
W_C_AXIAL = 40  # 3 rows (n): in-plane axial direction
W_C_ROLL = 43  # 3 rows (n): rolling direction
W_C_SLIPAX = 46  # (n) axial slip function [-]
W_C_SLIPROLL = 47  # (n) rolling slip function [-]
W_C_FA = 48  # 3 rows (n): element force A [N]
W_C_FB = 51  # 3 rows (n): element force B [N]
W_TMP = 54  # (n) per-element scratch of a single kernel
W_INV_DIL = 55  # (n) unused since the fast mode was removed (kept: row numbers stay)
W_C_FD = 56  # 3 rows (n): element force D (kinetic rolling friction) [N]
W_RCP_LEN = 59  # (n) 1 / l, correctly rounded (lanes: divisor reciprocal) [1/m]
W_RCP_DIL = 60  # (n) 1 / e, correctly rounded (lanes: divisor reciprocal) [-]
N_WS = 61

# ---- packed small vectors ---------------------------------------------------
# plane: (6,) = origin (3) [m], unit normal (3)
PL_ORIGIN = 0
PL_NORMAL = 3
N_PLANE = 6
# plane contact: (10,)
C_K = 0  # normal stiffness [N/m]
C_NU = 1  # normal damping [N s/m]
C_SLIP_TOL = 2  # slip velocity tolerance [m/s]
C_KIN_F = 3  # kinetic μ forward
C_KIN_B = 4  # kinetic μ backward
C_KIN_S = 5  # kinetic μ sideways
C_ST_F = 6  # static μ forward
C_ST_B = 7  # static μ backward
C_ST_S = 8  # static μ sideways
C_SURF_TOL = 9  # contact surface tolerance [m] (PyElastica: 1e-4)
N_CONTACT = 10
# rigid sphere parameters: (7,) = mass [kg], J diag (3) [kg m²], J⁻¹ diag (3)
S_MASS = 0
S_J = 1
S_JINV = 4
N_SPHERE = 7
# fixed joint: (4,) = k [N/m], nu [N s/m], kt [N m/rad], nut [N m s/rad]
J_K = 0
J_NU = 1
J_KT = 2
J_NUT = 3
N_JOINT = 4

# ---- damping modes ----------------------------------------------------------
DAMP_NONE = 0
DAMP_UNIFORM = 1  # ω *= c   (uniform_damping_constant)
DAMP_PHYSICAL = 2  # ω *= c ** e   (translational/rotational constants)

# ---- divergence codes -------------------------------------------------------
DIV_OK = 0
DIV_NONFINITE = 1
DIV_OUT_OF_BOUNDS = 2
#: the octopus's physical bounds (sim.octopus._loop): a blow-up that is still finite
DIV_SPEED = 3  # a node or the mantle faster than the speed bound
DIV_STRAIN = 4  # an element stretched or compressed beyond the strain bound
DIV_CURVATURE = 5  # a bend tighter than the cross-section (|kappa| r beyond the bound)


# ---- per-rod arrays <-> the rows of a chunk ------------------------------------
# A chunk holds L rods (lanes) with column k L + l for column k of rod l (the
# layout of :mod:`sim.rod.kernels`); RodSystem and the robot's loop convert
# their per-rod state with these at the start and end of a run.


@njit(cache=True, error_model="numpy")
def to_chunk(a, out, L):
    """Per-rod arrays a (L, rows, cols) -> chunk rows out (rows, ≥ cols L), column
    k L + l for column k of rod l (the layout of :mod:`sim.rod.kernels`)."""
    for m in range(a.shape[0]):
        for i in range(a.shape[1]):
            for k in range(a.shape[2]):
                out[i, k * L + m] = a[m, i, k]


@njit(cache=True, error_model="numpy")
def from_chunk(chunk, a, L):
    """Inverse of :func:`to_chunk`: chunk rows -> a (L, rows, cols)."""
    for m in range(a.shape[0]):
        for i in range(a.shape[1]):
            for k in range(a.shape[2]):
                a[m, i, k] = chunk[i, k * L + m]


@njit(cache=True, error_model="numpy", inline="always")
def fill_lanes(a, row, act, el, L, n):
    """a[row, j] = act[j mod L, el] for j < n: a per-rod value (column el of act
    (L, ·)) on every column of its lane. The first L columns, then copies of
    what is filled, doubling, in loops that vectorise (a column-by-column fill
    does not). ``act`` must have exactly L rows (one per lane): with fewer, the
    lanes past them would keep stale values (checked: a ValueError)."""
    if act.shape[0] != L:
        raise ValueError("fill_lanes: act must have one row per lane (L rows)")
    for m in range(L):
        a[row, m] = act[m, el]
    w = L
    while w < n:
        c = min(w, n - w)
        for t in range(c):
            a[row, w + t] = a[row, t]
        w += c


# ---- cache-line aligned buffers ----------------------------------------------
#: bytes of a cache line (x86-64): a 512-bit vector load of 8 float64
CACHE_LINE = 64


@njit(cache=True, error_model="numpy")
def zeros_aligned(n):
    """np.zeros(n) whose first element starts a cache line (a C-contiguous view of
    a slightly larger buffer). numba aligns its arrays to 32 bytes only, so a
    row of a chunk (8 lanes: nn L float64, a multiple of 64 bytes) started in the
    middle of a line half the time, and then every 512-bit load and store of
    the lanes kernels spanned two lines (measured: the muscles 16 % slower).
    Layout only: the values and the arithmetic are the same. Rows of
    :func:`zeros_aligned2`/``3`` start a line only when a row is a whole
    number of lines (8 lanes of float64: yes; a one-lane chunk: not always),
    which costs speed, never correctness. numba's cache does not recompile
    callers in other files when these helpers change: after editing them,
    run ``python -m sim.warm`` on a cold cache."""
    pad = CACHE_LINE // 8
    buf = np.zeros(n + pad)
    off = ((CACHE_LINE - buf.ctypes.data % CACHE_LINE) % CACHE_LINE) // 8
    return buf[off:off + n]


@njit(cache=True, error_model="numpy")
def zeros_aligned2(rows, cols):
    """np.zeros((rows, cols)) starting a cache line (:func:`zeros_aligned`)."""
    return zeros_aligned(rows * cols).reshape((rows, cols))


@njit(cache=True, error_model="numpy")
def zeros_aligned3(a, b, c):
    """np.zeros((a, b, c)) starting a cache line (:func:`zeros_aligned`)."""
    return zeros_aligned(a * b * c).reshape((a, b, c))
