"""Energies and power of one rod (PyElastica ``CosseratRodEnergy`` formulas), for checks and plots.

:func:`rod_energies` takes the state of one rod (x (3, n+1) [m], v (3, n+1)
[m/s], Q (3, 3, n), w (3, n) [rad/s]) and its
:class:`sim.rod.construction.RodParams`; results in [J]. It reads the strains
from the engine's geometry kernel.

The rest of the module is written from the discrete Cosserat rod of Gazzola
et al. 2018 (R. Soc. open sci. 5:171628, §3) in numpy, without calling the
engine's kernels, so that a check built on it (tests/sim/
test_octopus_energy_balance.py) does not compute a quantity with the code it
checks. Every function takes arrays with any leading axes (e.g. one per arm):
x, v (..., 3, n+1), Q (..., 3, 3, n) with ``Q[..., i, :, k]`` the director
d_i of element k in lab coordinates, w (..., 3, n) in the material frame.

* Geometry (:func:`cosserat_geometry`): element vector Δx_k, length l,
  tangent t, dilatation e = l / l̂, the volume-conserving radius
  r = sqrt(V / (π l)), shear/stretch strain σ = Q Δx / l̂ − d3 (material
  frame), curvature κ_j = log(Q_j Q_{j+1}ᵀ)ᵛ / D̂_j at the Voronoi points
  (the rotation vector θ_j = κ_j D̂_j of the relative rotation), Voronoi
  dilatation ε_j = (l_j + l_{j+1}) / (2 D̂_j).
* Energies (:func:`elastic_energies`, :func:`kinetic_energies`): shear
  ½ Σ (σ−σ0)·S(σ−σ0) l̂, bending ½ Σ (κ−κ0)·B(κ−κ0) D̂, translational
  ½ Σ m v², rotational ½ Σ ω·(J/e) ω (the angular momentum of an element
  is (J/e) ω: its cross-section shrinks as it stretches).
* Strain rates (:func:`strain_rates`) for given velocities: σ̇ = Q Δv / l̂ −
  ω × (σ + d3) (exact), θ̇_j = J_r(θ_j)⁻¹ (ω_{j+1} − B_jᵀ ω_j) with
  B_j = exp([θ_j]×) = Q_j Q_{j+1}ᵀ and J_r the right Jacobian of SO(3)
  (exact: the rate of the curvature the energy uses), and the rate the
  scheme's couple stencil works against, κ̇ᵈ = Δω / D̂ + κ × ω̄ (its
  first-order expansion).
* Stress power (:func:`stress_power`): the discrete loads of internal
  stresses n (elements) and τ (Voronoi points), F = Δ(Qᵀ n) on the nodes
  and Δτ + A((κ × τ) D̂) + ((σ + d3) × n) l̂ on the elements (the scheme's
  stencil), deliver the power Σ F·v + Σ T·ω = −Σ l̂ n·σ̇ − Σ D̂ τ·κ̇ᵈ:
  the work of the stress on the strain rates. The engine's elastic loads
  are this stencil with the stresses n/e and τ/ε³ (its passive stiffness
  follows the current cross-section); a muscle hands it e n and ε³ τ, so
  that its own n and τ act (sim/octopus/muscles.py).

Because of those factors 1/e, 1/ε³ and of κ̇ᵈ ≠ θ̇/D̂ at finite θ, the
scheme's elastic loads are not exactly the negative gradient of its elastic
energy: :func:`elastic_nonconservative_power` is the difference, the power
by which the loads' work exceeds minus the energy's rate (zero for small
strains; tests/sim/test_rod_physics.py measures its effect on a free rod).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim._libm import arccos
from sim.rod import kernels as RK
from sim.rod.construction import RodParams, new_workspace, pack_params
from sim.rod.layout import W_DIL, W_KAPPA, W_SIGMA

#: below this relative rotation angle [rad] the series of the SO(3)
#: Jacobian's coefficient is used (1/12 + φ²/720; the closed form loses
#: digits to cancellation there)
_SMALL_ANGLE = 1.0e-3


def _strains(rod: RodParams, x: np.ndarray, Q: np.ndarray) -> np.ndarray:
    ws = new_workspace(rod.n)
    q = np.ascontiguousarray(Q).reshape(9, rod.n)
    RK.update_geometry(np.ascontiguousarray(x), q, pack_params(rod), ws, np.uint64(1),
                       np.uint64(rod.n))
    return ws


def rod_energies(rod: RodParams, x, v, Q, w) -> dict[str, float]:
    """translational ½ Σ m v², rotational ½ Σ ω·Jω/e, bending ½ Σ Δκ·BΔκ D̂,
    shear ½ Σ Δσ·SΔσ l̂, and their sum ``total`` [J]."""
    n = rod.n
    ws = _strains(rod, x, Q)
    e = ws[W_DIL, :n]
    dk = ws[W_KAPPA : W_KAPPA + 3, : n - 1] - rod.rest_kappa
    ds = ws[W_SIGMA : W_SIGMA + 3, :n] - rod.rest_sigma
    out = {
        "translational": 0.5 * float(np.sum(rod.mass * np.sum(v * v, axis=0))),
        "rotational": 0.5 * float(np.sum(w * (rod.inertia * w) / e)),
        "bending": 0.5 * float(np.sum(np.sum(dk * rod.bend_matrix * dk, axis=0)
                                      * rod.rest_voronoi_lengths)),
        "shear": 0.5 * float(np.sum(np.sum(ds * rod.shear_matrix * ds, axis=0) * rod.rest_lengths)),
    }
    out["total"] = sum(out.values())
    return out


# ---- written from the discrete Cosserat rod (no engine kernels below) ---------------


@dataclass(frozen=True)
class CosseratGeometry:
    """The discrete rod's geometry and strains of one pose (leading axes kept).

    l, e, r (..., n); t, sigma (..., 3, n); theta, kappa (..., 3, n-1); eps
    (..., n-1); rel (..., 3, 3, n-1) = Q_j Q_{j+1}ᵀ; angle (..., n-1) = |θ|."""

    l: np.ndarray
    t: np.ndarray
    e: np.ndarray
    r: np.ndarray
    sigma: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    eps: np.ndarray
    rel: np.ndarray
    angle: np.ndarray


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b along axis -2 (vectors as (..., 3, k))."""
    return np.stack([a[..., 1, :] * b[..., 2, :] - a[..., 2, :] * b[..., 1, :],
                     a[..., 2, :] * b[..., 0, :] - a[..., 0, :] * b[..., 2, :],
                     a[..., 0, :] * b[..., 1, :] - a[..., 1, :] * b[..., 0, :]], axis=-2)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-2)


def cosserat_geometry(rod: RodParams, x: np.ndarray, Q: np.ndarray) -> CosseratGeometry:
    """Lengths, tangents, dilatations, radii, σ, κ and ε of the pose (x, Q)."""
    dx = x[..., 1:] - x[..., :-1]
    length = np.sqrt(_dot(dx, dx))
    t = dx / length[..., None, :]
    sigma = np.einsum("...ijk,...jk->...ik", Q, dx) / rod.rest_lengths
    sigma[..., 2, :] -= 1.0
    rel = np.einsum("...ack,...bck->...abk", Q[..., :-1], Q[..., 1:])
    cos_a = np.clip(0.5 * (rel[..., 0, 0, :] + rel[..., 1, 1, :] + rel[..., 2, 2, :]) - 0.5,
                    -1.0, 1.0)
    angle = arccos(cos_a)
    vee = np.stack([rel[..., 2, 1, :] - rel[..., 1, 2, :], rel[..., 0, 2, :] - rel[..., 2, 0, :],
                    rel[..., 1, 0, :] - rel[..., 0, 1, :]], axis=-2)
    # (B - Bᵀ)/2 = (sin φ / φ) [θ]×, np.sinc(φ/π) = sin φ / φ (1 at φ = 0)
    theta = vee * (0.5 / np.sinc(angle / np.pi))[..., None, :]
    dvor = rod.rest_voronoi_lengths
    return CosseratGeometry(
        l=length, t=t, e=length / rod.rest_lengths,
        r=np.sqrt(rod.volume / (np.pi * length)), sigma=sigma, theta=theta,
        kappa=theta / dvor, eps=0.5 * (length[..., 1:] + length[..., :-1]) / dvor,
        rel=rel, angle=angle)


def elastic_energies(rod: RodParams, g: CosseratGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(shear/stretch ½ Σ Δσ·SΔσ l̂, bend/twist ½ Σ Δκ·BΔκ D̂) [J], summed over the rod."""
    ds = g.sigma - rod.rest_sigma
    dk = g.kappa - rod.rest_kappa
    shear = 0.5 * np.sum(_dot(ds, rod.shear_matrix * ds) * rod.rest_lengths, axis=-1)
    bend = 0.5 * np.sum(_dot(dk, rod.bend_matrix * dk) * rod.rest_voronoi_lengths, axis=-1)
    return shear, bend


def kinetic_energies(rod: RodParams, v: np.ndarray, w: np.ndarray,
                     e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translational ½ Σ m v², rotational ½ Σ ω·(J/e) ω) [J]; e the dilatation
    of the pose the angular momentum is taken at."""
    trans = 0.5 * np.sum(rod.mass * _dot(v, v), axis=-1)
    rot = 0.5 * np.sum(_dot(w, rod.inertia * w) / e, axis=-1)
    return trans, rot


@dataclass(frozen=True)
class StrainRates:
    """sigma_dot (..., 3, n) [1/s]; kappa_dot (exact rate of κ) and
    kappa_dot_stencil (Δω / D̂ + κ × ω̄), both (..., 3, n-1) [1/(m s)];
    e_dot (..., n) [1/s]."""

    sigma_dot: np.ndarray
    kappa_dot: np.ndarray
    kappa_dot_stencil: np.ndarray
    e_dot: np.ndarray


def strain_rates(rod: RodParams, g: CosseratGeometry, Q: np.ndarray, v: np.ndarray,
                 w: np.ndarray) -> StrainRates:
    """The strain rates of the pose ``g`` (directors Q) moving with node
    velocities v and element angular velocities w (material frame)."""
    dv = v[..., 1:] - v[..., :-1]
    sig_dot = (np.einsum("...ijk,...jk->...ik", Q, dv) / rod.rest_lengths
               - _cross(w, g.sigma + np.array([0.0, 0.0, 1.0])[:, None]))
    e_dot = _dot(g.t, dv) / rod.rest_lengths
    w0 = w[..., :-1]
    w1 = w[..., 1:]
    dvor = rod.rest_voronoi_lengths
    stencil = (w1 - w0) / dvor + _cross(g.kappa, 0.5 * (w0 + w1))
    # θ̇ = J_r(θ)⁻¹ u, u = ω_{j+1} − Bᵀ ω_j; J_r⁻¹ = I + ½[θ]× + c [θ]×², with
    # c = 1/φ² − (1 + cos φ)/(2 φ sin φ)
    u = w1 - np.einsum("...abk,...ak->...bk", g.rel, w0)
    phi = g.angle
    big = phi > _SMALL_ANGLE
    ps = np.where(big, phi, 1.0)
    c = np.where(big, 1.0 / ps**2 - (1.0 + np.cos(ps)) / (2.0 * ps * np.sin(ps)),
                 1.0 / 12.0 + phi**2 / 720.0)
    tu = _cross(g.theta, u)
    theta_dot = u + 0.5 * tu + c[..., None, :] * _cross(g.theta, tu)
    return StrainRates(sigma_dot=sig_dot, kappa_dot=theta_dot / dvor,
                       kappa_dot_stencil=stencil, e_dot=e_dot)


def stress_power(rod: RodParams, rates: StrainRates, n: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Power [W] the discrete loads of internal stresses n (..., 3, n) [N] and
    τ (..., 3, n-1) [N m] (material frame) deliver to the rod:
    −Σ l̂ n·σ̇ − Σ D̂ τ·κ̇ᵈ (summed over the rod)."""
    return (-np.sum(rod.rest_lengths * _dot(n, rates.sigma_dot), axis=-1)
            - np.sum(rod.rest_voronoi_lengths * _dot(tau, rates.kappa_dot_stencil), axis=-1))


def elastic_stresses(rod: RodParams, g: CosseratGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The passive stresses n = S(σ − σ0) [N] and τ = B(κ − κ0) [N m]."""
    return (rod.shear_matrix * (g.sigma - rod.rest_sigma),
            rod.bend_matrix * (g.kappa - rod.rest_kappa))


def elastic_energy_rate(rod: RodParams, g: CosseratGeometry, rates: StrainRates) -> np.ndarray:
    """d/dt of (shear + bending) energy [W]: Σ l̂ n·σ̇ + Σ D̂ τ·κ̇ (exact κ̇)."""
    n, tau = elastic_stresses(rod, g)
    return (np.sum(rod.rest_lengths * _dot(n, rates.sigma_dot), axis=-1)
            + np.sum(rod.rest_voronoi_lengths * _dot(tau, rates.kappa_dot), axis=-1))


def elastic_nonconservative_power(rod: RodParams, g: CosseratGeometry,
                                  rates: StrainRates) -> np.ndarray:
    """Power of the scheme's elastic loads (stresses n/e and τ/ε³ on the
    stencil) plus the rate of the elastic energy [W]: what the loads deliver
    beyond the energy they release, Σ l̂ (1 − 1/e) n·σ̇ + Σ D̂ τ·(κ̇ − κ̇ᵈ/ε³)."""
    n, tau = elastic_stresses(rod, g)
    loads = stress_power(rod, rates, n / g.e[..., None, :], tau / (g.eps**3)[..., None, :])
    return loads + elastic_energy_rate(rod, g, rates)
