"""DUOConfig: every setting of one DUO run, validated, with presets.

Two algorithms (docs/optimizer.md, "Two algorithms"):
  * the project's DUO (``DUOConfig.preset(name, dim=...)``, method ``duo``):
    the paper's acquisition with the deviations docs/optimizer.md lists
    (the guarded target band, and at ``local`` the rank ȳ);
  * the paper's DUO (``DUOConfig.paper_duo(name, dim=...)``, method
    ``duo_paper``): the network size and training budget of preset ``name``
    and every algorithm field of :data:`PAPER_ALGORITHM`, which overrides
    cannot change.

Presets (``DUOConfig.preset(name, dim=...)``):
  * ``paper``: the paper's settings where it states them (K = 64, E = J = 8,
    10,000 steps per model per iteration, dropout 0.15, w = 2, κ = 1,
    η = 0.25, Î/I = 3, targets from 0.6 y_max); width 512 and 2
    residual blocks are ours (the paper defers them to its code). The band
    is the project's guarded one (``target_band = "guarded"``: on the
    octopus, whose y_min is far below 0, it is [y_min + 0.6 (y_max - y_min),
    y_max], not the paper's); ``paper_duo("paper", ...)`` has the paper's.
    Needs a GPU at d = 216 (about 45 min per iteration on 2 CPU cores).
  * ``local``: the same algorithm sized for 2 CPU cores: width 128, 1,000
    denoiser and 500 surrogate steps per fit with warm start, and the
    ``rank`` y-transform (targets = the data's top tenth; chosen by
    measurement on the octopus, docs/optimizer.md); one fit + one
    proposal of 200 from 640 candidates at d = 216 took 15 s on the shared
    2-core machine (``python -m benchmarks.duo_training`` prints the figure).
  * ``test``: tiny (width 32, a few hundred steps), seconds.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any

from duo.base import check_centre_sigma

ABLATIONS = (None, "target_ymax", "no_control_score", "no_target_score")
FAILED_RULES = ("impute_min", "drop")
Y_TRANSFORMS = ("minmax", "rank")
TARGET_BANDS = ("guarded", "paper")
WEIGHTINGS = ("uniform", "rank")
NOISE_TARGETS = ("drawn", "effective")
FIT_WINDOWS = ("recent", "top")
REFINE_SCORES = ("ucb", "mean")
DEVICES = ("cpu", "cuda", "cuda:N", "auto")
#: the fields that take one of a fixed set of values, checked in __post_init__
_CHOICES = {
    "ablation": ABLATIONS,
    "y_transform": Y_TRANSFORMS,
    "target_band": TARGET_BANDS,
    "weighting": WEIGHTINGS,
    "noise_target": NOISE_TARGETS,
    "fit_window_rule": FIT_WINDOWS,
    "failed_rule": FAILED_RULES,
    "refine_score": REFINE_SCORES,
}
_DEVICE = re.compile(r"cpu|auto|cuda(:\d+)?")


@dataclass(frozen=True)
class DUOConfig:
    """One DUO run's configuration (defaults = the ``paper`` preset)."""

    #: control dimension d (the box is [-1, 1]^d)
    dim: int
    #: seed of all random streams (numpy and torch)
    seed: int = 0
    #: K, diffusion steps (paper: 64)
    diffusion_steps: int = 64
    #: β_1; None = 1e-4·1000/K (see duo.schedule)
    beta_start: float | None = None
    #: β_K; None = 0.02·1000/K
    beta_end: float | None = None
    #: E, denoisers in the ensemble (paper: 8)
    n_denoisers: int = 8
    #: hidden width of the denoiser (ours)
    denoiser_width: int = 512
    #: residual blocks of the denoiser (ours)
    denoiser_blocks: int = 2
    #: linear skip u -> ε in the denoiser (ours): full-rank ε̂ at any width.
    #: None = only where denoiser_width < dim; False is refused there
    denoiser_skip: bool | None = None
    #: sinusoidal features of the step index (ours)
    step_embedding_dim: int = 64
    #: Adam steps per denoiser per fit (paper: 10,000)
    denoiser_steps: int = 10_000
    #: per-sample probability of replacing y by the null token (paper: 0.15)
    cond_dropout: float = 0.15
    #: classifier-free guidance scale w (paper: 2)
    guidance_scale: float = 2.0
    #: J, surrogates in the ensemble (paper: 8)
    n_surrogates: int = 8
    #: hidden width of the surrogates (ours: same as the denoiser)
    surrogate_width: int = 512
    #: residual blocks of the surrogates (ours)
    surrogate_blocks: int = 2
    #: Adam steps per surrogate per fit (paper silent; ours)
    surrogate_steps: int = 10_000
    #: minibatch rows per member per step (ours)
    batch_size: int = 256
    #: Adam learning rate (ours)
    lr: float = 1e-3
    #: start each fit from the previous fit's weights (ours); False re-initialises
    warm_start: bool = False
    #: bf16 autocast for the network passes (training and sampling)
    bf16: bool = False
    #: "cpu", "cuda", "cuda:N" or "auto" (cuda when available)
    device: str = "cpu"
    #: torch CPU threads while DUO computes (fit, propose, sample, edit,
    #: predict); None leaves torch's setting. Use 1 when other processes share
    #: the cores: OpenMP workers spin, and a contended 2-thread step was 10x
    #: slower than a 1-thread one on the shared 2-core machine
    threads: int | None = None
    #: κ of α_control = μ + κσ (paper: 1)
    kappa: float = 1.0
    #: η of α = α_control + η α_target (paper: 0.25)
    eta: float = 0.25
    #: Î/I, candidates generated per evaluation kept (paper: 3)
    proposal_ratio: float = 3.0
    #: lower end of the target range as a fraction of y_max (paper: 0.6)
    target_low: float = 0.6
    #: the minmax target band: "guarded" (ours, the project's DUO: the paper's
    #: [target_low·y_max, y_max] only while y_max > 0.25 (y_max - y_min), else
    #: ȳ ∈ [target_low, 1]; duo.acquisition.target_range) or "paper" (the
    #: paper's band whenever y_max > 0, ȳ ∈ [target_low, 1] only for y_max <= 0)
    target_band: str = "guarded"
    #: size G of the finite target grid (ours)
    n_targets: int = 16
    #: samples per member per grid target that estimate Δ_epi (ours, >= 16:
    #: with one sample per member Δ_epi is sampling noise, docs/optimizer.md)
    epi_samples: int = 16
    #: how a value y becomes the denoiser's condition ȳ ∈ [0, 1]: "minmax"
    #: (paper: (y - y_min)/(y_max - y_min)) or "rank" (ours: the
    #: empirical quantile of y in the data, piecewise linear between 129
    #: quantile knots, linear in y beyond the data). With a heavy lower tail
    #: (the octopus: falls near -1.5 L0, crawls near 0) minmax squeezes 90 %
    #: of the data into ȳ > 0.8 and the band [0.6, 1] holds almost all of it
    y_transform: str = "minmax"
    #: with y_transform "rank": the targets are the quantiles [target_quantile, 1]
    #: of the data (ours: 0.9, the top tenth)
    target_quantile: float = 0.9
    #: which rows a training minibatch draws: "uniform" (paper) or "rank" (ours,
    #: after the weighted retraining of Tripp, Daxberger & Hernández-Lobato,
    #: NeurIPS 2020, eq. 5: P(row i) ∝ 1/(k N + rank_i), rank 0 = best), so the
    #: networks spend their capacity where the targets are; both ensembles
    weighting: str = "uniform"
    #: k of the rank weighting (Tripp et al. use 1e-3 to 1e-1; ours 1e-2: at
    #: N = 1,000 the best 100 rows draw about half of every minibatch)
    weight_k: float = 1e-2
    #: what the denoiser regresses on: "drawn" (paper: the ε drawn for the
    #: forward process) or "effective" (ours: the noise the clipped noisy
    #: control carries, (u_k - √ᾱ_k u_0)/√(1-ᾱ_k); with "drawn" the clip makes
    #: the sampler contract, experiments.duo_variants.sampler_contraction)
    noise_target: str = "drawn"
    #: fit both ensembles on at most this many rows (ours); None (paper) fits
    #: on every row so far. A fit on all the data moves less with every
    #: batch (at 6,000 rows a batch of 100 is 1/60 of it): DUO's batches stop
    #: travelling after about 3,000 evaluations on the octopus, while CMA-ES,
    #: which keeps one population, goes on (experiments/reference_runs)
    fit_window: int | None = None
    #: which rows the window keeps: "recent" (the last fit_window told, like
    #: an evolution strategy's population) or "top" (the best fit_window, an
    #: elite set as in the cross-entropy method); failed rows count as told
    fit_window_rule: str = "recent"
    #: None (full DUO) or one of the paper's ablations
    ablation: str | None = None
    #: what failed (NaN) evaluations become for training: "impute_min" (the
    #: smallest successful value in the data) or "drop"
    failed_rule: str = "impute_min"
    #: surrogate-gradient refinement of the proposals (ours, off by default):
    #: after ``propose`` selects its top n, K Adam steps of gradient ascent on
    #: the surrogates' score w.r.t. u, each candidate kept in the L2 ball of
    #: radius refine_radius·√d around where it started and in the box, and the
    #: best-scoring iterate kept (``duo.refine``). 0 = off (the default)
    refine_steps: int = 0
    #: ρ/√d, the trust region's radius in units of √d (uniform controls lie
    #: 0.816 √d apart)
    refine_radius: float = 0.1
    #: Adam's learning rate of the refinement (box units per coordinate)
    refine_lr: float = 0.02
    #: what the refinement climbs: "ucb" (μ + κσ, κ = ``kappa``) or "mean" (μ)
    refine_score: str = "ucb"
    #: the elite frame (ours, off by default): the denoisers are fitted and
    #: sample in z = (u - m)/(elite_width·s), m and s the mean and the
    #: per-coordinate std (floored at elite_floor) of the fit set's best
    #: elite_fraction rows; the training rows are not clipped in z (rows
    #: outside the frame's box |z| <= 1 stay where they are), the chain is
    #: clipped to the box [-1, 1]^d expressed in z, and samples map back to
    #: u = m + elite_width·s·z, clipped to [-1, 1]. The frame moves and
    #: shrinks with the elite, like CMA-ES's mean and step size. The
    #: surrogates stay in u
    elite_frame: bool = False
    #: fraction of the fit set's rows (best first, at least 2) that define the frame
    elite_fraction: float = 0.1
    #: the frame's half-width in elite standard deviations
    elite_width: float = 2.0
    #: floor of the elite's per-coordinate std s (box units)
    elite_floor: float = 0.05
    #: carry a warm start into the new frame (ours, off by default; acts only
    #: with elite_frame and warm_start both on): before a refit whose frame
    #: differs from the previous fit's, the frame change is folded into the
    #: denoisers' layers that read the noisy state (the input layer, and the
    #: linear skip where there is one), so that the warm network's function
    #: of u is what it was. Approximate: the noise process is defined in z,
    #: so the distribution of the noisy states still changes with the frame
    frame_warm_fold: bool = False
    #: the uniform share (ours, off by default): ⌊uniform_share·n⌋ of every
    #: proposed batch of n, the lowest-scored of the selected, are replaced by
    #: controls drawn uniformly in the box (the numpy stream), so that a
    #: contracting sampler (the elite frame) keeps sampling the whole box.
    #: 0 = off; at most 0.5
    uniform_share: float = 0.0
    #: D_0's law (ours, off by default; the paper does not say how D_0 is
    #: drawn): None = uniform on the box [-1, 1]^d, like every method's D_0;
    #: a float σ in (0, 1] = N(0, σ² I) clipped to the box, the law of the
    #: first generation of a CMA-ES started at the box's centre with step
    #: σ0 = σ (its bound handling aside), so that DUO starts from the same
    #: prior about where controls are good as that baseline (numpy stream)
    initial_sigma: float | None = None

    def __post_init__(self) -> None:
        positive_ints = (
            "dim",
            "diffusion_steps",
            "n_denoisers",
            "denoiser_width",
            "denoiser_blocks",
            "step_embedding_dim",
            "n_surrogates",
            "surrogate_width",
            "surrogate_blocks",
            "batch_size",
            "n_targets",
            "epi_samples",
        )
        for name in positive_ints:
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"DUOConfig.{name} must be an integer >= 1, got {v!r}")
        if not isinstance(self.refine_steps, int) or isinstance(self.refine_steps, bool):
            raise ValueError(
                f"DUOConfig.refine_steps must be an integer >= 0, got {self.refine_steps!r}"
            )
        for name in ("denoiser_steps", "surrogate_steps", "refine_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ValueError(f"DUOConfig.{name} must be an integer >= 0, got {v!r}")
        if self.step_embedding_dim % 2:
            raise ValueError(
                f"DUOConfig.step_embedding_dim must be even, got {self.step_embedding_dim}"
            )
        if self.n_denoisers < 2:
            raise ValueError(
                "DUOConfig.n_denoisers must be >= 2 (Δ_epi is a variance over members)"
            )
        if self.n_surrogates < 2:
            raise ValueError("DUOConfig.n_surrogates must be >= 2 (σ is a spread over members)")
        if not 0.0 <= self.cond_dropout < 1.0:
            raise ValueError(f"DUOConfig.cond_dropout must be in [0, 1), got {self.cond_dropout}")
        for name in ("guidance_scale", "kappa", "eta"):
            if getattr(self, name) < 0:
                raise ValueError(f"DUOConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ValueError(f"DUOConfig.lr must be > 0, got {self.lr}")
        if self.proposal_ratio < 1.0:
            raise ValueError(f"DUOConfig.proposal_ratio must be >= 1, got {self.proposal_ratio}")
        if not 0.0 <= self.target_low <= 1.0:
            raise ValueError(f"DUOConfig.target_low must be in [0, 1], got {self.target_low}")
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"DUOConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}"
                )
        if self.denoiser_skip is not None and not isinstance(self.denoiser_skip, bool):
            raise ValueError(
                f"DUOConfig.denoiser_skip must be None or a bool, got {self.denoiser_skip!r}"
            )
        if self.denoiser_skip is False and self.denoiser_width < self.dim:
            raise ValueError(
                f"DUOConfig: denoiser_width {self.denoiser_width} < dim {self.dim} needs "
                "denoiser_skip = True (otherwise ε̂ is rank-deficient: docs/optimizer.md)"
            )
        if not 0.0 <= self.target_quantile <= 1.0:
            raise ValueError(
                f"DUOConfig.target_quantile must be in [0, 1], got {self.target_quantile}"
            )
        if not self.weight_k > 0:
            raise ValueError(f"DUOConfig.weight_k must be > 0, got {self.weight_k}")
        if self.fit_window is not None and (
            not isinstance(self.fit_window, int)
            or isinstance(self.fit_window, bool)
            or self.fit_window < 2
        ):
            raise ValueError(
                f"DUOConfig.fit_window must be None or an integer >= 2, got {self.fit_window!r}"
            )
        if self.threads is not None and (not isinstance(self.threads, int) or self.threads < 1):
            raise ValueError(
                f"DUOConfig.threads must be None or an integer >= 1, got {self.threads!r}"
            )
        for name in ("refine_radius", "refine_lr", "elite_width", "elite_floor"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                    and v < float("inf")):
                raise ValueError(f"DUOConfig.{name} must be a finite number > 0, got {v!r}")
        for name in ("elite_frame", "frame_warm_fold"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(
                    f"DUOConfig.{name} must be a bool, got {getattr(self, name)!r}"
                )
        if not (isinstance(self.elite_fraction, (int, float))
                and not isinstance(self.elite_fraction, bool)
                and 0.0 < self.elite_fraction <= 1.0):
            raise ValueError(
                f"DUOConfig.elite_fraction must be in (0, 1], got {self.elite_fraction!r}"
            )
        if not (isinstance(self.uniform_share, (int, float))
                and not isinstance(self.uniform_share, bool)
                and 0.0 <= self.uniform_share <= 0.5):
            raise ValueError(
                f"DUOConfig.uniform_share must be in [0, 0.5], got {self.uniform_share!r}"
            )
        check_centre_sigma("DUOConfig.initial_sigma", self.initial_sigma)
        if not isinstance(self.device, str) or not _DEVICE.fullmatch(self.device):
            raise ValueError(f"DUOConfig.device must be one of {DEVICES}, got {self.device!r}")

    PRESETS = ("test", "local", "paper")

    @classmethod
    def preset(cls, name: str, dim: int, **overrides: Any) -> DUOConfig:
        """The named preset at dimension ``dim``, with field overrides."""
        sized: dict[str, dict[str, Any]] = {
            "paper": {},
            "local": {
                "denoiser_width": 128,
                "surrogate_width": 128,
                "denoiser_blocks": 2,
                "surrogate_blocks": 2,
                "denoiser_steps": 1000,
                "surrogate_steps": 500,
                "batch_size": 128,
                "warm_start": True,
                "y_transform": "rank",
            },
            "test": {
                "denoiser_width": 32,
                "surrogate_width": 32,
                "denoiser_blocks": 1,
                "surrogate_blocks": 1,
                "denoiser_steps": 300,
                "surrogate_steps": 200,
                "batch_size": 64,
                "step_embedding_dim": 16,
                "n_targets": 4,
                "warm_start": True,
            },
        }
        if name not in sized:
            raise ValueError(f"unknown DUO preset {name!r}; choose one of {cls.PRESETS}")
        unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown DUOConfig fields: {sorted(unknown)}")
        return cls(dim=dim, **{**sized[name], **overrides})

    @classmethod
    def paper_duo(cls, name: str, dim: int, **overrides: Any) -> DUOConfig:
        """The paper's DUO at the network size and training budget of preset
        ``name``: every field of :data:`PAPER_ALGORITHM` as the paper states
        it (min-max ȳ, targets uniform in [0.6 y_max, y_max] whenever
        y_max > 0, fitted on all rows, w = 2, κ = 1, η = 0.25, Î/I = 3, ...).
        Overrides may set the other fields (seed, device, threads, sizes,
        steps, an ablation) but not those: a ValueError names them."""
        fixed = sorted(set(overrides) & set(PAPER_ALGORITHM))
        if fixed:
            raise ValueError(
                f"the paper's DUO fixes {fixed}; use the project's DUO (method 'duo') "
                "to change them"
            )
        return cls.preset(name, dim, **{**overrides, **PAPER_ALGORITHM})

    @property
    def is_paper_algorithm(self) -> bool:
        """True when every field of :data:`PAPER_ALGORITHM` has the paper's value."""
        return all(getattr(self, k) == v for k, v in PAPER_ALGORITHM.items())

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of all fields (goes into state_dict and run records)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DUOConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown DUOConfig fields: {sorted(unknown)}")
        return cls(**data)

    def replace(self, **changes: Any) -> DUOConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


#: the fields the paper's DUO fixes, and their values (paper, sec. "DUO" and
#: "Hyperparameters"; diffusion_steps, the β schedule and the ensembles'
#: sizes are the paper's too). Network widths, blocks, training steps, warm
#: start, batch, lr, the target grid's size and Δ_epi's samples per member
#: are not fixed: the paper defers them to its code. The project's options
#: that change the algorithm (refinement, the elite frame and its warm fold,
#: the uniform share, the centred D_0) are off in it.
PAPER_ALGORITHM: dict[str, Any] = {
    "diffusion_steps": 64,
    "beta_start": None,
    "beta_end": None,
    "n_denoisers": 8,
    "n_surrogates": 8,
    "cond_dropout": 0.15,
    "guidance_scale": 2.0,
    "kappa": 1.0,
    "eta": 0.25,
    "proposal_ratio": 3.0,
    "target_low": 0.6,
    "y_transform": "minmax",
    "target_band": "paper",
    "weighting": "uniform",
    "noise_target": "drawn",
    "fit_window": None,
    "refine_steps": 0,
    "elite_frame": False,
    "frame_warm_fold": False,
    "uniform_share": 0.0,
    "initial_sigma": None,
}
