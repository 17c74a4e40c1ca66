"""Fidelity presets of the CyberOctopus simulator and the model's constants.

Every number of the model lives in one frozen :class:`OctopusPreset`; the two
named presets differ only in resolution (elements per arm, time step, frame
rate of the optional trajectory). Values marked (ours) are our choices where
the paper and the lab's public models are silent (SIM_SPEC §2–§6); the
others cite their source.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np


@dataclass(frozen=True)
class OctopusPreset:
    """All constants of one simulator configuration (SI units)."""

    name: str
    #: elements per arm
    n_elements: int
    #: time step [s]
    dt_s: float
    # --- arm (COOMM: Chang et al.; SIM_SPEC §2) ---
    arm_length_m: float = 0.2
    arm_base_radius_m: float = 0.012
    arm_tip_radius_m: float = 0.0012
    arm_density_kg_m3: float = 1050.0
    arm_youngs_pa: float = 1.0e4
    #: G = E / 3 (COOMM, Poisson ratio 0.5)
    arm_shear_pa: float = 1.0e4 / 3.0
    # --- body (ours): a rigid sphere, the mantle ---
    body_radius_m: float = 0.025
    body_density_kg_m3: float = 1050.0
    #: Coulomb coefficient of the mantle on the floor (ours: smooth skin, low)
    body_friction: float = 0.10
    # --- arm-body FixedJoint (ours): stiff enough that the base follows the body ---
    joint_k_n_m: float = 1.0e3
    joint_nu_ns_m: float = 1.0
    joint_kt_nm_rad: float = 2.0e-2
    joint_nut_nms_rad: float = 1.0e-4
    # --- muscles (COOMM octopus arm: ratios of the 12 mm base radius, max stresses) ---
    lm_offset_ratio: float = 0.0075 / 0.012
    om_offset_ratio: float = 0.01125 / 0.012
    om_turns: float = 6.0
    lm_area_ratio: float = (0.003 / 0.012) ** 2
    om_area_ratio: float = (0.00075 / 0.012) ** 2
    tm_area_ratio: float = (0.0045 / 0.012) ** 2 - (0.002 / 0.012) ** 2
    #: muscle strength is full up to this fraction of the arm and falls linearly
    #: to zero at the tip (ours): muscle curvature scales as 1/r, so on a 12:1
    #: taper a fully muscled tip curls tighter than 16 elements can represent
    #: and the explicit step blows up; the thin tip is left passive instead
    muscle_full_extent: float = 0.6
    lm_max_stress_pa: float = 1.0e4
    #: COOMM uses 15 kPa; ours is calibrated so that the transverse push beats
    #: the longitudinal pull in stroke and in isometric force, as in real
    #: octopus crawling, which is elongation-driven (Levy, Flash & Hochner,
    #: Curr Biol 2015). Measured at ``fast`` with all arms tonic: 4 LMs
    #: shorten 16.4 %, TM lengthens 13.0 % at 15 kPa, 17.2 % at 20 kPa,
    #: 21.3 % at 25 kPa; isometric 1.13 N (4 LMs) vs 1.28 N (TM at 25 kPa)
    tm_max_stress_pa: float = 2.5e4
    om_max_stress_pa: float = 1.0e5
    # --- suckers (ours; no public model exists) ---
    #: arc-length ranges of the proximal and mid-arm groups, fractions of L0
    sp_range: tuple[float, float] = (0.10, 0.40)
    sm_range: tuple[float, float] = (0.40, 0.70)
    #: ventral surface within this distance of the floor is captured [m]
    sucker_capture_m: float = 3.0e-3
    #: adhesion at full activation, per unit arm length [N/m]
    sucker_adhesion_n_m: float = 10.0
    #: tangential damping at full activation, per unit arm length [N s/m²]
    #: (integrated implicitly, so any value is stable; chosen by measurement,
    #: docs/simulator.md "Suckers": at 1e3 a tonic lean still ratchets the
    #: mantle 4.1 mm, at 1.5e3 3.9 mm (< 0.02 L0); from 2e3 on, at ``fast``,
    #: the implicit grip and PyElastica's explicit stick-slip friction
    #: together make the crawl sensitive to round-off: the reference gait
    #: turned by 45° crawls 13 % differently, against 0.5 % at 1.5e3)
    sucker_damping_ns_m2: float = 1.5e3
    #: (what it means physically: under the strongest push of one arm, TM
    #: isometric 1.28 N, over the 6 cm mid-arm group at full activation the
    #: grip slips at F / (b l) = 14 mm/s, a third of the reference crawl's
    #: speed; a real sucker holds statically, with up to ~100 kPa of suction,
    #: Kier & Smith, Integr Comp Biol 2002; docs/simulator.md "Suckers")
    #: the grip damps the velocity of the ventral surface point it acts at
    #: (centre-line velocity + omega x r d1, suckers.sucker_grip_ventral)
    #: instead of the nodes' centre-line velocity (a variant, measured in
    #: docs/simulator.md "Suckers"; off by default in this round)
    sucker_grip_ventral: bool = False
    # --- floor (ours, PyElastica RodPlaneContactWithAnisotropicFriction form) ---
    # Low skin friction (wet skin slides; the suckers are what grips), so
    # that anchoring by suction, not the skin, decides where the body goes.
    floor_k_n_m: float = 5.0e2
    floor_nu_ns_m: float = 0.2
    floor_slip_tol_m_s: float = 1.0e-4
    #: kinetic Coulomb coefficients: forward, backward, sideways (along the arm)
    floor_kinetic: tuple[float, float, float] = (0.10, 0.10, 0.15)
    #: static coefficients (PyElastica applies them below the slip tolerance)
    floor_static: tuple[float, float, float] = (0.15, 0.15, 0.20)
    body_floor_k_n_m: float = 2.0e3
    body_floor_nu_ns_m: float = 2.0
    # --- arm-to-arm contact (PyElastica RodRodContact form, ours) ---
    arm_contact_k_n_m: float = 5.0e2
    arm_contact_nu_ns_m: float = 0.1
    #: proximal fraction of each arm left out of arm-arm contact: the bases
    #: always touch at the body (the web between arms), so contact there is
    #: not a collision
    arm_contact_skip: float = 0.2
    # --- medium (sea water) ---
    #: density of the surrounding water [kg/m³] (sea water at 20 °C, 35 g/kg)
    water_density_kg_m3: float = 1025.0
    #: normal (cross-flow) drag coefficient of an arm element, on its diameter
    #: (circular cylinder, Re 1e2–1e4, about 1.1: White, *Fluid Mechanics*)
    drag_normal: float = 1.1
    #: tangential (skin) drag coefficient, on the same diameter: Yekutieli et
    #: al. 2005 (J Neurophysiol 94:1443) measured the octopus arm's
    #: perpendicular coefficient about 50 times its tangential one
    drag_tangential: float = 1.1 / 50.0
    #: area the tangential coefficient acts on: False (default) the diameter
    #: area 2 r l, as the normal term; True the wetted area pi 2 r l, as
    #: COOMM's ``DragForce`` (docs/simulator.md "Medium": measured, not the
    #: default in this round)
    drag_tangential_wetted: bool = False
    #: drag coefficient of the mantle, on its frontal area π R² (a sphere at
    #: Re 1e3–1e5)
    drag_body: float = 0.47
    #: fraction of the displaced water's weight carried as buoyancy, in [0, 1]
    #: (ours: 0 by default, see docs/simulator.md "Medium": the paper's plane is
    #: frictional, and with full buoyancy the floor's friction vanishes)
    buoyancy: float = 0.0
    # --- damping (PyElastica AnalyticalLinearDamper, uniform form: v, w *= exp(-g dt)) ---
    #: decay rate of node and body velocities [1/s] (ours: a light viscous medium)
    damping_translational_1_s: float = 1.0
    #: decay rate of element angular velocities [1/s] (ours: calms the fast
    #: shear-rotation modes of the thin tip; J is tiny, so slow bending is unaffected)
    damping_rotational_1_s: float = 50.0
    # --- gait timing (ours) ---
    cycle_time_s: float = 1.0
    #: zero-control settle before the cycle starts (arms and body come to rest)
    settle_time_s: float = 0.3
    #: zero-activation rest after the cycle before the displacement is read:
    #: every activation is back at 0 and the arms and body come to rest (the
    #: measured residual mantle speed is reported; docs/simulator.md)
    rest_time_s: float = 0.5
    gravity_m_s2: float = 9.80665
    #: a node farther than this from the origin counts as divergence [m]
    divergence_bound_m: float = 5.0
    #: divergence: any node or the mantle faster than this [m/s] (the kinetic
    #: energy of a blow-up; healthy crawls stay below 0.5 m/s)
    divergence_speed_m_s: float = 5.0
    #: divergence: an element's dilatation e outside [1/x, x] [-]
    divergence_stretch: float = 3.0
    #: divergence: |kappa| r beyond this at a Voronoi point [-] (a bend so
    #: tight that the cross-section folds through itself: |kappa| r >= 1)
    divergence_curvature: float = 1.0
    #: trajectory frames per second when trajectories are requested
    frame_rate_hz: float = 30.0
    # --- fold bounds (a post-hoc validity check: the loop records the running
    # maxima of the fold diagnostics at every divergence check, and with
    # ``fold_check`` a run beyond any bound is reported diverged; the dynamics
    # are the same either way). Off by default in this round; each value is
    # 1.25 x the largest of the 35 healthy near-optimal crawls at ``paper``,
    # rounded up (docs/simulator.md "Fold diagnostics and bounds") ---
    fold_check: bool = False
    #: centre-line curvature x radius from node positions (turning angle
    #: between consecutive segments / Voronoi length x mean radius) [-]
    fold_centre_curvature: float = 1.8
    #: angle between the director d3 and the centre-line tangent [deg]
    fold_shear_deg: float = 42.0
    #: node speed of any arm [m/s]
    fold_node_speed_m_s: float = 3.7
    #: dilatation e in [1/x, x] [-]
    fold_stretch: float = 1.9

    def __post_init__(self) -> None:
        if self.n_elements < 4:
            raise ValueError(f"n_elements must be at least 4, got {self.n_elements}")
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, float) and not np.isfinite(val):
                raise ValueError(f"{f.name} must be finite, got {val}")
        if not 0 < self.dt_s <= 1e-3:
            raise ValueError(f"dt_s must be in (0, 1e-3] s, got {self.dt_s}")
        if self.cycle_time_s <= 0 or self.settle_time_s < 0 or self.rest_time_s < 0:
            raise ValueError(
                "cycle_time_s must be positive, settle_time_s and rest_time_s non-negative"
            )
        if not 0.0 <= self.buoyancy <= 1.0:
            raise ValueError(f"buoyancy must be in [0, 1], got {self.buoyancy}")
        for name in ("water_density_kg_m3", "drag_normal", "drag_tangential", "drag_body"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")

    @property
    def cycle_steps(self) -> int:
        """Time steps of one locomotion cycle."""
        return int(round(self.cycle_time_s / self.dt_s))

    @property
    def rest_steps(self) -> int:
        """Time steps of the rest phase after the cycle."""
        return int(round(self.rest_time_s / self.dt_s))

    @property
    def settle_steps(self) -> int:
        """Time steps of the settle phase."""
        return int(round(self.settle_time_s / self.dt_s))

    def with_(self, **changes) -> OctopusPreset:
        """A copy with some constants changed (validated)."""
        return replace(self, **changes)


#: the lab's resolution class (SIM_SPEC §6: 50–100 elements per arm)
PAPER = OctopusPreset(name="paper", n_elements=50, dt_s=2.0e-5)
#: for tests and quick looks: cheapest, but it does not rank optimised controls
#: like ``paper`` (Spearman 0.889 on the validation set, docs/simulator.md)
FAST = OctopusPreset(name="fast", n_elements=16, dt_s=2.0e-4)
#: the default until the near-optimal validation: ranks the mixed validation
#: set like ``paper`` (Spearman 0.959) but over-rates near-optimal controls
#: (median 10 %, 17 % on the shipped model's best) and its pick among them
#: loses 4 % at ``paper`` (docs/simulator.md "Fidelity on near-optimal
#: controls"). The shipped model and the runs before the confirmation are
#: measured with it; 0.42 s CPU per f
MEDIUM = OctopusPreset(name="medium", n_elements=24, dt_s=2.0e-4)
#: the default for optimisation: the cheapest preset measured that meets the
#: near-optimal goals against ``paper`` (median error 1.7 % against the goal
#: of 5 %, no selection regret against 3 %, Spearman 0.995 against 0.8;
#: ``medium32`` and ``medium36`` fail controls ``paper`` scores);
#: 0.56-0.64 s CPU per f (docs/simulator.md "Fidelity on near-optimal controls")
MEDIUM40 = OctopusPreset(name="medium40", n_elements=40, dt_s=2.0e-4)

PRESETS: dict[str, OctopusPreset] = {
    "paper": PAPER, "medium40": MEDIUM40, "medium": MEDIUM, "fast": FAST,
}
#: candidate optimisation presets measured against ``paper`` on the
#: near-optimal validation set (benchmarks/octopus.py, docs/simulator.md
#: "Measured speed and fidelity"); resolved by name by :func:`get_preset`,
#: not among :data:`PRESETS` (run configurations do not offer them)
CANDIDATE_PRESETS: dict[str, OctopusPreset] = {
    p.name: p
    for p in (
        OctopusPreset(name="medium32", n_elements=32, dt_s=2.0e-4),
        OctopusPreset(name="medium36", n_elements=36, dt_s=2.0e-4),
    )
}
#: the preset optimisation runs use unless told otherwise
DEFAULT_OPTIMISATION_PRESET = "medium40"


def get_preset(preset: str | OctopusPreset) -> OctopusPreset:
    """Look up a preset by name (or pass one through)."""
    if isinstance(preset, OctopusPreset):
        return preset
    if preset in CANDIDATE_PRESETS:
        return CANDIDATE_PRESETS[preset]
    if preset not in PRESETS:
        raise ValueError(f"unknown simulator preset {preset!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[preset]
