"""DUO as an ask/tell optimizer (paper, Algorithm 1).

One iteration ℓ: ``ask(I)`` trains both ensembles on D_ℓ if it changed
(``fit``), then ``propose(I)`` samples Î = 3I candidates on the target grid
from every denoiser, scores them by α = α_control + η α_target and returns
the top I; ``tell`` appends the evaluated pairs, giving D_{ℓ+1}.

Rules that are ours (see docs/optimizer.md):
  * D_0: the first ``ask`` with no successful data returns uniform controls
    (or, with ``initial_sigma`` = σ, N(0, σ² I) clipped to the box: the
    first generation of a centre-started CMA-ES).
  * Failed evaluations (NaN, or ±inf) are stored as NaN. For training, the
    "impute_min" rule gives them the smallest successful value in the data
    (the region is taught as bad without widening y's range); "drop"
    leaves them out. y_min, y_max and ``best`` use successful rows only.
  * Two random streams: a numpy Generator (initial design, tie-breaking) and
    torch Generators (initialisation on CPU, training and sampling on the
    device); all are in ``state_dict`` so a resumed run proposes exactly what
    the uninterrupted one would.
  * Three options, off by default (docs/optimizer.md): ``refine_steps`` > 0
    climbs the surrogates' score from each selected candidate inside a
    trust region (``duo.refine``), ``elite_frame`` fits and samples the
    denoisers in coordinates standardised by the fit set's elite, and
    ``uniform_share`` > 0 replaces that share of every batch by uniform
    controls; ``frame_warm_fold`` carries warm-started denoisers into each
    refit's new frame. With all off the proposals are bit for bit those of the code
    before them.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import torch

from contract.threads import torch_threads
from duo import acquisition as acq
from duo import sampling
from duo.base import Optimizer, draw_in_box
from duo.config import DUOConfig
from duo.networks import EnsembleDenoiser, EnsembleSurrogate
from duo.refine import refine
from duo.schedule import DDPMScheduler
from duo.served import (
    TrainedModel,
    chain_scheduler,
    elite_frame,
    from_frame,
    has_frame,
    normalise,
    quantile_value,
    rank_knots,
    to_frame,
    top_controls,
)
from duo.training import rank_weights, train_denoisers, train_surrogates

STATE_VERSION = 1
_F = TypeVar("_F", bound=Callable[..., Any])


def _computes(method: _F) -> _F:
    """Run a DUO method under the config's torch thread count."""

    @functools.wraps(method)
    def wrapper(self: DUO, *args: Any, **kwargs: Any) -> Any:
        with torch_threads(self.config.threads):
            return method(self, *args, **kwargs)

    return wrapper  # type: ignore[return-value]


class DUO(Optimizer):
    """Diffusion-based uncertainty-aware optimizer over ``[-1, 1]^d``.

    Args:
        config: a :class:`DUOConfig` (``DUOConfig.preset("local", dim=216)``).
    """

    def __init__(self, config: DUOConfig) -> None:
        if not isinstance(config, DUOConfig):
            raise ValueError(f"DUO needs a DUOConfig, got {type(config).__name__}")
        self.config = config
        self.dim = config.dim
        if config.device == "auto":
            self.device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        else:
            if config.device.startswith("cuda") and not torch.cuda.is_available():
                raise ValueError(
                    f"DUOConfig.device is {config.device!r} but no CUDA device is available"
                )
            self.device = torch.device(config.device)
        self.scheduler = DDPMScheduler(config.diffusion_steps, config.beta_start, config.beta_end)
        self._rng = np.random.default_rng(config.seed)
        self._init_gen = torch.Generator().manual_seed(config.seed)
        self._gen = torch.Generator(device=self.device).manual_seed(config.seed + 1)
        self._u = np.zeros((0, self.dim))
        self._y = np.zeros(0)
        self._denoiser: EnsembleDenoiser | None = None
        self._surrogate: EnsembleSurrogate | None = None
        self._stats: dict[str, float] | None = None
        self._fitted_rows = -1
        #: diagnostics of the last fit: losses (E,), (J,), wall time [s]
        self.last_fit: dict[str, Any] = {}
        #: diagnostics of the last propose (per returned candidate and per target)
        self.last_proposal: dict[str, Any] = {}
        #: diagnostics of the last refinement (``refine_steps`` > 0)
        self.last_refine: dict[str, Any] = {}

    # ------------------------------------------------------------------ data
    @property
    def data(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of all told (u (N, d), y (N,)); failed rows have y = NaN."""
        return self._u.copy(), self._y.copy()

    @property
    def y_range(self) -> tuple[float, float]:
        """(y_min, y_max) over successful evaluations."""
        ok = np.isfinite(self._y)
        if not ok.any():
            raise ValueError("y_range: no successful evaluation yet")
        return float(self._y[ok].min()), float(self._y[ok].max())

    def best(self) -> tuple[np.ndarray, float]:
        """(control (d,), value) of the best successful evaluation."""
        ok = np.isfinite(self._y)
        if not ok.any():
            raise ValueError("best: no successful evaluation yet")
        i = int(np.argmax(np.where(ok, self._y, -np.inf)))
        return self._u[i].copy(), float(self._y[i])

    @property
    def has_model(self) -> bool:
        """True once the ensembles were trained (on some data: see ``is_fitted``)."""
        return self._denoiser is not None and self._stats is not None

    @property
    def is_fitted(self) -> bool:
        """True when the ensembles were trained on exactly the current data."""
        return self._fitted_rows == len(self._y)

    def tell(self, controls: np.ndarray, values: np.ndarray) -> None:
        """Append evaluated pairs; non-finite values are stored as NaN (failed)."""
        u, y = self.check_box_told(controls, values, self.dim)
        self._u = np.concatenate([self._u, u])
        self._y = np.concatenate([self._y, y])

    # ---------------------------------------------------------------- models
    def _training_set(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, y) the ensembles are fitted on: the window of the data, failed rows
        imputed with the smallest successful value in all the data, or dropped."""
        ok = np.isfinite(self._y)
        if not ok.any():
            raise ValueError("fit: no successful evaluation to train on")
        y = np.where(ok, self._y, self._y[ok].min())
        rows = np.arange(len(y))
        c = self.config
        if c.fit_window is not None and len(y) > c.fit_window:
            if c.fit_window_rule == "recent":
                rows = rows[-c.fit_window :]
            else:  # "top": the best rows, ties broken by the earlier row (stable)
                rows = np.sort(np.argsort(-y, kind="stable")[: c.fit_window])
        if c.failed_rule == "drop":
            rows = rows[ok[rows]]
            if rows.size == 0:
                raise ValueError("fit: no successful evaluation in the fit window")
        return self._u[rows], y[rows]

    def _new_models(self) -> None:
        c = self.config
        self._denoiser = EnsembleDenoiser(
            c.n_denoisers,
            c.dim,
            c.denoiser_width,
            c.denoiser_blocks,
            c.diffusion_steps,
            c.step_embedding_dim,
            generator=self._init_gen,
            skip=c.denoiser_skip,
        ).to(self.device)
        self._surrogate = EnsembleSurrogate(
            c.n_surrogates, c.dim, c.surrogate_width, c.surrogate_blocks, generator=self._init_gen
        ).to(self.device)

    def _normalise(self, y: np.ndarray) -> np.ndarray:
        """y -> (y - y_min)/(y_max - y_min) with the fitted range (1 at y_max)."""
        return normalise(y, self._require_fitted_stats())

    def _require_fitted_stats(self) -> dict[str, float]:
        if not self.has_model:
            raise ValueError("DUO has no trained models yet: tell data and call fit() (or ask)")
        return self._stats

    @_computes
    def fit(self) -> dict[str, Any]:
        """Train the E denoisers and J surrogates on the current data (Alg. 1, lines 2-3).

        Warm-starts from the previous weights when ``config.warm_start``.
        Returns (and keeps in ``last_fit``) per-member final losses and the
        wall time [s].
        """
        c = self.config
        previous = self._stats
        u_np, y_np = self._training_set()
        # the range of the rows fitted on (all successful values unless a
        # fit_window leaves some out: the model knows only its window)
        y_min, y_max = float(y_np.min()), float(y_np.max())
        mean, std = float(y_np.mean()), float(y_np.std())
        self._stats = {
            "y_min": y_min,
            "y_max": y_max,
            "y_mean": mean,
            "y_std": std if std > 0 else 1.0,
        }
        if c.y_transform == "rank":
            self._stats["y_knots"] = rank_knots(y_np)
        if c.elite_frame:
            self._stats.update(
                elite_frame(u_np, y_np, c.elite_fraction, c.elite_width, c.elite_floor)
            )
        weights = (
            torch.as_tensor(
                rank_weights(y_np, c.weight_k), dtype=torch.float32, device=self.device
            )
            if c.weighting == "rank"
            else None
        )
        if self._denoiser is None or not c.warm_start:
            self._new_models()
        elif c.elite_frame and c.frame_warm_fold and previous is not None:
            self._fold_frame(previous, self._stats)
        t0 = time.perf_counter()
        u_t = torch.as_tensor(u_np, dtype=torch.float32, device=self.device)
        # the denoisers' rows: u, or with an elite frame z = (u - m)/scale,
        # unclipped (rows outside the frame's box stay where they are)
        z_t = (
            torch.as_tensor(to_frame(u_np, self._stats), dtype=torch.float32,
                            device=self.device)
            if c.elite_frame
            else u_t
        )
        yn = torch.as_tensor(self._normalise(y_np), dtype=torch.float32, device=self.device)
        ys = torch.as_tensor(
            (y_np - mean) / self._stats["y_std"], dtype=torch.float32, device=self.device
        )
        d_loss = train_denoisers(
            self._denoiser,
            chain_scheduler(self.scheduler, self._stats, self.device),
            z_t,
            yn,
            steps=c.denoiser_steps,
            batch_size=c.batch_size,
            lr=c.lr,
            cond_dropout=c.cond_dropout,
            generator=self._gen,
            bf16=c.bf16,
            weights=weights,
            noise_target=c.noise_target,
        )
        s_loss = train_surrogates(
            self._surrogate,
            u_t,
            ys,
            steps=c.surrogate_steps,
            batch_size=c.batch_size,
            lr=c.lr,
            generator=self._gen,
            bf16=c.bf16,
            weights=weights,
        )
        self._fitted_rows = len(self._y)
        self.last_fit = {
            "denoiser_loss": d_loss,
            "surrogate_loss": s_loss,
            "rows": len(y_np),
            "wall_s": time.perf_counter() - t0,
        }
        return self.last_fit

    def _fold_frame(self, old: dict[str, Any], new: dict[str, Any]) -> None:
        """Carry the warm denoisers from the frame of ``old`` into that of ``new``
        (``frame_warm_fold``). With z = (u - m)/S and z' = (u - m')/S' (S the
        frame's scale, elite_width·s), z = (S'/S) z' + (m' - m)/S, which
        :meth:`EnsembleDenoiser.fold_input` folds into the layers that read
        the state. Approximate: it keeps the network's function of the
        state's u consistent, not the chain (the noise is added in z, so the
        noisy states' distribution in u changes with the frame)."""
        if not (has_frame(old) and has_frame(new)):
            return
        m, s = np.asarray(old["frame_mean"]), np.asarray(old["frame_scale"])
        m2, s2 = np.asarray(new["frame_mean"]), np.asarray(new["frame_scale"])
        self._denoiser.fold_input(torch.as_tensor(s2 / s), torch.as_tensor((m2 - m) / s))

    def served(self, best: int = 0, provenance: dict[str, Any] | None = None) -> TrainedModel:
        """The fitted model as a :class:`duo.served.TrainedModel` view (networks
        shared, not copied; sampling without a seed advances this optimizer's
        stream), with the ``best`` best evaluated controls; save it with
        ``.save(path)`` to ship a model without the training set."""
        s = self._require_fitted_stats()
        bu, by = top_controls(self._u, self._y, best)
        return TrainedModel(
            self.config, self._denoiser, self._surrogate, s, bu, by,
            generator=self._gen, provenance=provenance, device=self.device,
        )

    @_computes
    def predict(self, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surrogate moments μ(u), σ(u) over the J members, in objective units
        (see :meth:`duo.served.TrainedModel.predict`)."""
        return self.served().predict(controls)

    # ------------------------------------------------------------- proposing
    def ask(self, n: int) -> np.ndarray:
        """n candidates (n, d): the initial design while no successful data
        (:meth:`initial_design`), else fit (if the data changed) and :meth:`propose`."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"ask: n must be an integer >= 1, got {n!r}")
        if not np.isfinite(self._y).any():
            return self.initial_design(int(n))
        if not self.is_fitted:
            self.fit()
        return self.propose(int(n))

    def initial_design(self, n: int) -> np.ndarray:
        """D_0's controls (n, d), from the numpy stream: uniform on [-1, 1]^d, or
        with ``initial_sigma`` = σ, N(0, σ² I) clipped to the box."""
        return draw_in_box(self._rng, n, self.dim, self.config.initial_sigma)

    @_computes
    def propose(self, n: int) -> np.ndarray:
        """Sample on the target grid, score, and return the top n of a pool of Î = ⌈ratio·n⌉.

        Every member samples m = max(⌈Î/(G·E)⌉, epi_samples) controls at each
        of the G grid targets (G = min(n_targets, Î // E), at least 1). All
        G·E·m samples estimate Δ_epi per target (Alg. 1, lines 4-7; with
        m >= 16 its sampling noise stays below the members' disagreement);
        the candidate pool is Î of them, drawn uniformly without replacement,
        so the selection pressure is the paper's Î/I. No training.
        """
        if n < 1:
            raise ValueError(f"propose: n must be >= 1, got {n}")
        c = self.config
        self._require_fitted_stats()  # refuses an unfitted model
        e = c.n_denoisers
        pool = math.ceil(c.proposal_ratio * n)
        ymax_only = c.ablation == "target_ymax"
        g = 1 if ymax_only else min(c.n_targets, max(1, pool // e))
        m = max(math.ceil(pool / (g * e)), c.epi_samples)
        grid, grid_bar = self._target_grid(g, ymax_only)
        if len(grid) != g:  # the band collapsed to one target (y_max == y_low)
            g = len(grid)
            m = max(math.ceil(pool / (g * e)), c.epi_samples)
        u, delta = self._probe(grid, m)
        a_target_grid = self._target_score(grid, grid_bar, delta)
        cand = u.reshape(-1, self.dim)
        target_idx = np.repeat(np.arange(g), e * m)
        member = np.tile(np.repeat(np.arange(e), m), g)
        if len(cand) > pool:
            keep = np.sort(self._rng.choice(len(cand), size=pool, replace=False))
            cand, target_idx, member = cand[keep], target_idx[keep], member[keep]
        mu, sigma = self.predict(cand)
        a_control = acq.control_score(mu, sigma, c.kappa)
        a_target = a_target_grid[target_idx]
        score = acq.combined_score(a_control, a_target, c.eta, c.ablation)
        top = acq.top_indices(score, n, self._rng)
        chosen = cand[top]
        if c.refine_steps > 0:
            chosen, mu_top, sigma_top = self._refine(chosen)
        else:
            mu_top, sigma_top = mu[top], sigma[top]
        n_uniform = int(math.floor(c.uniform_share * n + 1e-9))  # 0.29 * 100 is 28.999...97
        if n_uniform > 0:  # the lowest-scored of the top n (top is best first)
            chosen = chosen.copy()
            chosen[n - n_uniform:] = self._rng.uniform(-1.0, 1.0, (n_uniform, self.dim))
            mu_u, sigma_u = self.predict(chosen[n - n_uniform:])
            mu_top, sigma_top = mu_top.copy(), sigma_top.copy()
            mu_top[n - n_uniform:], sigma_top[n - n_uniform:] = mu_u, sigma_u
        self.last_proposal = {
            "pool_size": len(cand),
            "samples": int(g * e * m),
            "grid": grid,
            "delta_epi": delta,
            "alpha_target_grid": a_target_grid,
            "target": grid[target_idx[top]],
            "member": member[top],
            "alpha": score[top],
            "alpha_control": a_control[top],
            "alpha_target": a_target[top],
            "mu": mu_top,
            "sigma": sigma_top,
            **({"refined": self.last_refine} if c.refine_steps > 0 else {}),
            **({"uniform": np.arange(n) >= n - n_uniform} if n_uniform > 0 else {}),
        }
        return np.clip(chosen, -1.0, 1.0)

    def _refine(self, chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The selected candidates after :func:`duo.refine.refine` (config's K, ρ =
        refine_radius·√d, lr, κ), with μ, σ at the refined controls; keeps the
        figures in ``last_refine`` (distance moved / √d, score before and after
        in the surrogates' standardised units)."""
        c = self.config
        start = np.clip(chosen, -1.0, 1.0)
        kappa = c.kappa if c.refine_score == "ucb" else 0.0
        out, before, after = refine(
            self._surrogate, start, steps=c.refine_steps,
            radius=c.refine_radius * math.sqrt(self.dim), lr=c.refine_lr, kappa=kappa,
            device=self.device, bf16=c.bf16,
        )
        mu, sigma = self.predict(out)
        self.last_refine = {
            "moved": np.linalg.norm(out - start, axis=1) / math.sqrt(self.dim),
            "score_before": before,
            "score_after": after,
        }
        return out, mu, sigma

    def _target_grid(self, g: int, ymax_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The G targets in objective units and as ȳ: the band of
        :func:`duo.acquisition.target_grid` (minmax), or the quantiles
        [target_quantile, 1] of the data, evenly spaced (rank)."""
        c, s = self.config, self._require_fitted_stats()
        if c.y_transform == "rank" and not ymax_only:
            levels = np.linspace(c.target_quantile, 1.0, g) if g > 1 else np.ones(1)
            grid = quantile_value(levels, s)
        else:
            grid = acq.target_grid(
                s["y_min"], s["y_max"], g, c.target_low, ymax_only, c.target_band
            )
        return grid, self._normalise(grid)

    def _target_score(
        self, grid: np.ndarray, grid_bar: np.ndarray, delta: np.ndarray
    ) -> np.ndarray:
        """α_target of the G targets: on ȳ directly (rank), or from y (minmax,
        the paper's formula, bit for bit as before)."""
        if self.config.y_transform == "rank":
            return acq.target_score_normalised(grid_bar, delta)
        s = self._require_fitted_stats()
        return acq.target_score(grid, s["y_min"], s["y_max"], delta)

    def target_band(self) -> tuple[float, float]:
        """(low, high) of the targets the next proposal uses, in objective units."""
        grid, _ = self._target_grid(2)
        return float(grid[0]), float(grid[-1])

    def _probe(self, grid: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        """m samples of every member at every grid target (one batched reverse
        chain, the optimizer's stream): (G, E, m, d) controls and Δ_epi (G,)."""
        e, g = self.config.n_denoisers, len(grid)
        y_rows = np.repeat(self._normalise(grid), m)  # (G*m,) target of each row
        y_t = (
            torch.as_tensor(y_rows, dtype=torch.float32, device=self.device)
            .expand(e, -1)
            .contiguous()
        )
        u = sampling.sample(
            self._denoiser,
            chain_scheduler(self.scheduler, self._stats, self.device),
            y_t,
            guidance_scale=self.config.guidance_scale,
            generator=self._gen,
            bf16=self.config.bf16,
        )
        u = u.cpu().numpy().astype(np.float64).reshape(e, g, m, self.dim).transpose(1, 0, 2, 3)
        if self.config.elite_frame:  # the samples are in the frame: back to u, in the box
            u = np.clip(from_frame(u, self._stats), -1.0, 1.0)
        norms = np.linalg.norm(u, axis=-1) / math.sqrt(self.dim)  # (G, E, m)
        return u, acq.epistemic_uncertainty(norms)

    @_computes
    def sample(
        self,
        n: int,
        y_target: float | np.ndarray | None = None,
        guidance_scale: float | None = None,
        seed: int | None = None,
    ) -> np.ndarray:
        """n controls u ~ p_θe(·|y), e uniform per sample (Alg. 1, last line).

        y_target: scalar or (n,) in objective units (None = y_max). seed: None
        uses (and advances) the optimizer's stream; an int gives a private,
        reproducible stream. Returns (n, d) float64 in [-1, 1]. No training.
        """
        return self.served().sample(n, y_target, guidance_scale, seed)

    @_computes
    def edit(
        self,
        controls: np.ndarray,
        mask: np.ndarray,
        values: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        **kwargs: Any,
    ) -> np.ndarray:
        """Edit controls to satisfy a channel constraint, without retraining
        (:meth:`duo.served.TrainedModel.edit`: values or lower/upper bounds,
        then target_y, noise_level, resample_steps, jump, seed, guidance_scale)."""
        return self.served().edit(controls, mask, values, lower, upper, **kwargs)

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """Everything to continue exactly: config, data, weights, all RNG streams."""

        def weights(net):
            return (
                None
                if net is None
                else {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
            )

        return {
            "version": STATE_VERSION,
            "kind": "duo",
            "config": self.config.to_dict(),
            "u": self._u.copy(),
            "y": self._y.copy(),
            "np_rng": self._rng.bit_generator.state,
            "init_gen": self._init_gen.get_state(),
            "gen": self._gen.get_state(),
            "denoiser": weights(self._denoiser),
            "surrogate": weights(self._surrogate),
            "stats": None if self._stats is None else dict(self._stats),
            "fitted_rows": self._fitted_rows,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` snapshot (same config required)."""
        if state.get("kind") != "duo" or state.get("version") != STATE_VERSION:
            raise ValueError(f"not a DUO state of version {STATE_VERSION}")
        if DUOConfig.from_dict(state["config"]) != self.config:
            raise ValueError("load_state_dict: the state was made with a different DUOConfig")
        self._u, self._y = self.restored_data(state, self.dim)
        self._rng.bit_generator.state = state["np_rng"]
        self._init_gen.set_state(state["init_gen"])
        self._gen.set_state(state["gen"])
        if state["denoiser"] is not None:
            saved_init = self._init_gen.get_state()
            self._new_models()  # shapes only; the init stream is restored below
            self._init_gen.set_state(saved_init)
            self._denoiser.load_state_dict(state["denoiser"])
            self._surrogate.load_state_dict(state["surrogate"])
        else:
            self._denoiser = self._surrogate = None
        self._stats = None if state["stats"] is None else dict(state["stats"])
        self._fitted_rows = int(state["fitted_rows"])

    @classmethod
    def from_state_dict(cls, state: dict[str, Any], device: str | None = None) -> DUO:
        """A DUO restored from ``state`` (the config travels inside it).

        ``device`` overrides the stored device (e.g. load a GPU run on CPU);
        exact continuation is only promised on the device that saved it.
        """
        cfg = DUOConfig.from_dict(state["config"])
        moved = device is not None and device != cfg.device
        if moved:
            cfg = cfg.replace(device=device)
        opt = cls(cfg)
        # a generator state only fits a generator of the same device type, so a
        # moved optimizer keeps its fresh device stream (seeded from the config)
        fresh = opt._gen.get_state()
        moved_state = {**state, "config": cfg.to_dict(), "gen": fresh} if moved else state
        opt.load_state_dict(moved_state)
        return opt
