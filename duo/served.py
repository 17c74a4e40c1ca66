"""The served model: what sampling, editing and scoring need, apart from the optimizer.

:class:`TrainedModel` holds the denoiser ensemble, the surrogate ensemble,
the noise schedule, the y normaliser (the fitted statistics) and the run's
best controls; not the training set, the optimizer's random streams or its
acquisition state. :class:`duo.DUO` serves through a view of itself (no
copy), and a model saved as a *bundle* (:meth:`TrainedModel.save`) loads on
its own (:meth:`TrainedModel.load`): a few MB at the ``local`` preset, where
the optimizer's checkpoint carries every evaluated control.

A bundle is one ``torch.save`` file of tensors and plain values only (loaded
with ``weights_only=True``: no pickled code runs on load) holding:

* ``format`` (:data:`BUNDLE_FORMAT`), ``config`` (the :class:`DUOConfig`
  fields), ``stats`` (y_min, y_max, y_mean, y_std of the training data; the
  rank transform's ``y_knots``; with ``DUOConfig.elite_frame`` the frame's
  ``frame_mean`` and ``frame_scale``, in which the denoisers sample),
  ``denoiser`` and ``surrogate`` weights, ``best_u`` (k, d) / ``best_y`` (k,);
* ``provenance``: metadata of the caller (run id, iteration, observations,
  the objective's spec and label, and the versions of what it was trained
  against, e.g. the simulator's ``physics_version``, which
  :mod:`coordinator.bundles` adds: ``duo`` knows nothing of the simulator)
  and ``code_version``.

:meth:`TrainedModel.load` refuses a bundle of another format, one whose
networks do not fit this code's layout (strict weight load), and whatever
the caller's ``check(provenance)`` refuses (a model trained against another
simulator physics describes another robot), with a message that says what
to do; a mismatched code version is only reported in ``provenance``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from duo import sampling
from duo.config import DUOConfig
from duo.constraints import box_constraint
from duo.networks import EnsembleDenoiser, EnsembleSurrogate
from duo.schedule import DDPMScheduler
from duo.training import autocast

BUNDLE_FORMAT = 1
_PREDICT_CHUNK = 4096
#: |normalised target| above which a request is refused (float32 headroom)
MAX_NORMALISED_TARGET = 1e6


#: k of the served ranking: the mean distance to the k nearest best controls
SERVED_NEIGHBOURS = 8
#: the served samples are the best 1/SERVED_POOL_RATIO of a pool this many
#: times larger, by the served ranking (serve_samples)
SERVED_POOL_RATIO = 4

#: quantile knots kept by the ``rank`` y-transform (DUOConfig.y_transform)
RANK_KNOTS = 129


def rank_knots(y: np.ndarray) -> list[float]:
    """The RANK_KNOTS evenly spaced quantiles of the values y (N,), for stats["y_knots"]."""
    return [float(v) for v in np.quantile(np.asarray(y, dtype=np.float64),
                                          np.linspace(0.0, 1.0, RANK_KNOTS))]


def _knot_table(stats: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Distinct knot values (increasing) and their quantile levels; tied knots
    (e.g. failed rows imputed at y_min) share the mean of their levels."""
    knots = np.asarray(stats["y_knots"], dtype=np.float64)
    levels = np.linspace(0.0, 1.0, len(knots))
    vals, inv = np.unique(knots, return_inverse=True)
    return vals, np.bincount(inv, weights=levels) / np.bincount(inv)


def normalise(y: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    """y -> ȳ, the denoiser's condition (1 at y_max).

    Without ``stats["y_knots"]`` (the paper's minmax transform):
    ȳ = (y - y_min)/(y_max - y_min). With knots (the ``rank`` transform):
    the empirical quantile of y, piecewise linear between the knots, and
    beyond the data continued linearly at the minmax slope, so that targets
    above y_max still map above 1 and the map stays monotone.
    """
    y = np.asarray(y, dtype=np.float64)
    span = stats["y_max"] - stats["y_min"]
    span = span if span > 0 else 1.0
    lin = 1.0 + (y - stats["y_max"]) / span
    if "y_knots" not in stats:
        return lin
    vals, levels = _knot_table(stats)
    if len(vals) < 2:
        return lin
    out = np.interp(y, vals, levels)
    out = np.where(y > vals[-1], levels[-1] + (y - vals[-1]) / span, out)
    return np.where(y < vals[0], levels[0] + (y - vals[0]) / span, out)


def quantile_value(level: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    """Inverse of the rank transform inside the data: quantile levels (G,) ->
    values y (G,) in objective units (needs ``stats["y_knots"]``)."""
    vals, levels = _knot_table(stats)
    if len(vals) < 2:
        return np.full(np.shape(level), vals[0])
    return np.interp(np.asarray(level, dtype=np.float64), levels, vals)


def elite_frame(u: np.ndarray, y: np.ndarray, fraction: float, width: float,
                floor: float) -> dict[str, list[float]]:
    """The elite frame of a fit set (DUOConfig.elite_frame): ``frame_mean`` m, the
    mean of the best ⌈fraction·N⌉ rows (at least 2; ties by the earlier row),
    and ``frame_scale`` width·max(s, floor), s their per-coordinate population
    std; for ``stats``. u: (N, d), y: (N,) finite."""
    u = np.asarray(u, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    k = min(len(y), max(2, int(np.ceil(fraction * len(y)))))
    elite = u[np.argsort(-y, kind="stable")[:k]]
    scale = width * np.maximum(elite.std(axis=0), floor)
    return {"frame_mean": [float(v) for v in elite.mean(axis=0)],
            "frame_scale": [float(v) for v in scale]}


def chain_scheduler(sched: DDPMScheduler, stats: dict[str, Any],
                    device: torch.device | str = "cpu") -> DDPMScheduler:
    """The schedule the denoisers' chain runs with: ``sched`` itself (clipped to
    the box [-1, 1]), or with an elite frame in ``stats`` a copy clipped to
    the same box in frame coordinates, z in [(-1 - m)/scale, (1 - m)/scale]
    per coordinate. Clipping at |z| <= 1 instead would confine every noisy
    state, sample and edit to the frame's own box, and teach the denoisers
    the frame's faces."""
    if not has_frame(stats):
        return sched
    lo, hi = (torch.as_tensor(to_frame(np.full(len(stats["frame_mean"]), v), stats),
                              dtype=torch.float32, device=device) for v in (-1.0, 1.0))
    return sched.bounded(lo, hi)


def has_frame(stats: dict[str, Any]) -> bool:
    """True when the fitted statistics carry an elite frame."""
    return "frame_mean" in stats


def to_frame(u: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    """u -> z = (u - m)/scale (unclipped); the identity without a frame."""
    u = np.asarray(u, dtype=np.float64)
    if not has_frame(stats):
        return u
    return (u - np.asarray(stats["frame_mean"])) / np.asarray(stats["frame_scale"])


def from_frame(z: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    """z -> u = m + scale·z; the identity without a frame (the caller clips)."""
    z = np.asarray(z, dtype=np.float64)
    if not has_frame(stats):
        return z
    return np.asarray(stats["frame_mean"]) + np.asarray(stats["frame_scale"]) * z


class BundleError(ValueError):
    """A model bundle that cannot be used here (format, versions, layout)."""


def code_version() -> str:
    """The package version, with the git commit when the source is a checkout."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("duo-cyberoctopus")
    except PackageNotFoundError:
        v = "unknown"
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5,
        )
        if head.returncode == 0 and head.stdout.strip():
            v = f"{v}+g{head.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return v


class TrainedModel:
    """Denoisers, surrogates, schedule and normaliser of one fitted DUO.

    Args:
        config: the :class:`DUOConfig` the networks were built with.
        denoiser, surrogate: the trained ensembles (on ``device``).
        stats: ``y_min, y_max, y_mean, y_std`` of the training data.
        best_u, best_y: (k, d) and (k,) the best evaluated controls, best first
            (what editing starts from); may be empty.
        generator: torch stream used when a call gives no seed.
        provenance: metadata (run, versions, objective spec).
    """

    def __init__(
        self,
        config: DUOConfig,
        denoiser: EnsembleDenoiser,
        surrogate: EnsembleSurrogate,
        stats: dict[str, float],
        best_u: np.ndarray | None = None,
        best_y: np.ndarray | None = None,
        generator: torch.Generator | None = None,
        provenance: dict[str, Any] | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        self.config = config
        self.dim = config.dim
        self.device = torch.device(device)
        self.scheduler = DDPMScheduler(config.diffusion_steps, config.beta_start, config.beta_end)
        self.denoiser = denoiser
        self.surrogate = surrogate
        self.stats = dict(stats)
        self.best_u = np.zeros((0, self.dim)) if best_u is None else np.asarray(best_u, float)
        self.best_y = np.zeros(0) if best_y is None else np.asarray(best_y, float)
        self.generator = (
            generator
            if generator is not None
            else torch.Generator(device=self.device).manual_seed(config.seed + 1)
        )
        self.provenance = dict(provenance or {})

    # ------------------------------------------------------------ normaliser
    @property
    def y_range(self) -> tuple[float, float]:
        """(y_min, y_max) of the data the model was trained on."""
        return float(self.stats["y_min"]), float(self.stats["y_max"])

    def normalise(self, y: np.ndarray) -> np.ndarray:
        """y -> (y - y_min)/(y_max - y_min) with the fitted range (1 at y_max)."""
        return normalise(y, self.stats)

    def targets(self, y_target: float | np.ndarray | None, n: int) -> np.ndarray:
        """(n,) normalised targets (None = y_max); refuses non-finite or huge ones."""
        y = (
            np.full(n, self.stats["y_max"])
            if y_target is None
            else np.broadcast_to(np.asarray(y_target, dtype=np.float64), (n,))
        )
        if not np.all(np.isfinite(y)):
            raise ValueError("target y must be finite")
        yn = self.normalise(y)
        # the networks run in float32: a target whose normalised value does not
        # fit there would come back as NaN controls instead of an error
        if np.any(np.abs(yn) > MAX_NORMALISED_TARGET):
            raise ValueError(
                f"target y normalises to {float(np.max(np.abs(yn))):.3g} times the data's range; "
                f"at most {MAX_NORMALISED_TARGET:g} is accepted"
            )
        return yn

    # ------------------------------------------------------------- scoring
    @torch.no_grad()
    def predict(self, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surrogate moments μ(u), σ(u) over the J members, in objective units.

        controls: (B, d). Returns (mu (B,), sigma (B,)) float64 (σ: population
        standard deviation over members, paper's Var_j).
        """
        u = np.asarray(controls, dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != self.dim:
            raise ValueError(f"predict: controls must have shape (B, {self.dim}), got {u.shape}")
        j = self.config.n_surrogates
        outs = []
        for lo in range(0, len(u), _PREDICT_CHUNK):
            chunk = torch.as_tensor(
                u[lo : lo + _PREDICT_CHUNK], dtype=torch.float32, device=self.device
            )
            with autocast(self.device, self.config.bf16):
                pred = self.surrogate(chunk.unsqueeze(0).expand(j, -1, -1))
            outs.append(pred.float().cpu().numpy().astype(np.float64))
        pred = np.concatenate(outs, axis=1) if outs else np.zeros((j, 0))
        pred = pred * self.stats["y_std"] + self.stats["y_mean"]
        return pred.mean(axis=0), pred.std(axis=0)

    # ------------------------------------------------------------ sampling
    def _generator(self, seed: int | None) -> torch.Generator:
        if seed is None:
            return self.generator
        return torch.Generator(device=self.device).manual_seed(int(seed))

    def _route(self, n: int, gen: torch.Generator) -> tuple[np.ndarray, np.ndarray, int]:
        """Draw a member per sample uniformly; returns (member (n,), slot (n,), rows per member)."""
        member = (
            torch.randint(0, self.config.n_denoisers, (n,), generator=gen, device=self.device)
            .cpu()
            .numpy()
        )
        slot = np.zeros(n, dtype=np.int64)
        counts = np.zeros(self.config.n_denoisers, dtype=np.int64)
        for i, mem in enumerate(member):
            slot[i] = counts[mem]
            counts[mem] += 1
        return member, slot, max(int(counts.max()), 1)

    def sample(
        self,
        n: int,
        y_target: float | np.ndarray | None = None,
        guidance_scale: float | None = None,
        seed: int | None = None,
    ) -> np.ndarray:
        """n controls u ~ p_θe(·|y), e uniform per sample (Alg. 1, last line).

        y_target: scalar or (n,) in objective units (None = y_max). seed: None
        uses (and advances) the model's stream; an int gives a private,
        reproducible stream. Returns (n, d) float64 in [-1, 1].
        """
        if n < 1:
            raise ValueError(f"sample: n must be >= 1, got {n}")
        w = self.config.guidance_scale if guidance_scale is None else float(guidance_scale)
        if w < 0:
            raise ValueError(f"guidance_scale must be >= 0, got {w}")
        yn = self.targets(y_target, n)
        gen = self._generator(seed)
        member, slot, rows = self._route(n, gen)
        y_pad = torch.ones(self.config.n_denoisers, rows, dtype=torch.float32)
        y_pad[member, slot] = torch.as_tensor(yn, dtype=torch.float32)
        out = sampling.sample(
            self.denoiser,
            chain_scheduler(self.scheduler, self.stats, self.device),
            y_pad.to(self.device),
            guidance_scale=w,
            generator=gen,
            bf16=self.config.bf16,
        )
        z = out.cpu().numpy()[member, slot].astype(np.float64)
        return np.clip(from_frame(z, self.stats), -1.0, 1.0)

    def edit(
        self,
        controls: np.ndarray,
        mask: np.ndarray,
        values: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        target_y: float | np.ndarray | None = None,
        noise_level: int | None = None,
        resample_steps: int = 4,
        jump: int | None = 4,
        seed: int | None = None,
        guidance_scale: float | None = None,
    ) -> np.ndarray:
        """Edit controls to satisfy a channel constraint, without retraining.

        Args:
            controls: (B, d) controls in [-1, 1] to start from.
            mask: (d,) or (B, d) bool, the constrained channels.
            values: (B, d) (or (d,)) equality values on masked channels, in [-1, 1].
            lower, upper: (B, d) (or (d,)) bounds on masked channels (either or
                both; give bounds OR values).
            target_y: y to condition on, objective units (None = y_max).
            noise_level: k0 in 1..K the control is noised to (None = K/2).
            resample_steps: r, traversals of each segment (1 = no resampling).
            jump: j, jump length of the resampling; None = ``max(1, min(4,
                k0 // 2))``, so that resampling happens at small k0 too (with
                j > k0 no segment is ever revisited: r has no effect).
            seed: private stream (None = the model's stream).
            guidance_scale: None = the config's w.
        Returns:
            (B, d) float64 edited controls; masked channels equal ``values``
            exactly (or lie within the bounds), all channels in [-1, 1].
        """
        lo, hi, mask_b, u0 = box_constraint(controls, mask, values, lower, upper, self.dim)
        b = len(u0)
        k0 = self.config.diffusion_steps // 2 if noise_level is None else int(noise_level)
        if not 1 <= k0 <= self.config.diffusion_steps:
            raise ValueError(
                f"edit: noise_level must be in 1..{self.config.diffusion_steps}, got {k0}"
            )
        if jump is None:
            jump = max(1, min(4, k0 // 2))
        w = self.config.guidance_scale if guidance_scale is None else float(guidance_scale)
        yn = self.targets(target_y, b)
        gen = self._generator(seed)
        member, slot, rows = self._route(b, gen)
        e = self.config.n_denoisers

        def pad(x: np.ndarray, fill: float | bool) -> torch.Tensor:
            out = np.full((e, rows, *x.shape[1:]), fill, dtype=x.dtype)
            out[member, slot] = x
            return torch.as_tensor(out, device=self.device)

        f32 = np.float32
        # with an elite frame the chain runs in z, clipped to the box in frame
        # coordinates; the constraint's box maps with it (free channels: the
        # whole box), and the final projection below is in u, exact
        u0_z, lo_z, hi_z = (to_frame(a, self.stats) for a in (u0, lo, hi))
        out = sampling.inpaint(
            self.denoiser,
            chain_scheduler(self.scheduler, self.stats, self.device),
            pad(u0_z.astype(f32), 0.0),
            pad(mask_b, False),
            pad(lo_z.astype(f32), -1.0),
            pad(hi_z.astype(f32), 1.0),
            pad(yn.astype(f32), 1.0),
            noise_level=k0,
            resample=int(resample_steps),
            jump=int(jump),
            guidance_scale=w,
            generator=gen,
            bf16=self.config.bf16,
        )
        edited = from_frame(out.cpu().numpy()[member, slot].astype(np.float64), self.stats)
        # exact projection in float64: masked channels land exactly on the constraint
        return np.clip(edited, lo, hi)

    def rank_score(self, controls: np.ndarray) -> np.ndarray:
        """(B,) the served ranking's score of canonical controls (higher = served
        first): minus the mean distance to the :data:`SERVED_NEIGHBOURS`
        nearest of the model's best evaluated controls (``best_u``); zeros (no
        ranking: the pool's order) when the model keeps none. Measured on the
        shipped model, the surrogates' μ was anti-correlated with the
        simulated f of its own samples (Spearman -0.2), this score correlated
        (+0.5): experiments/served_samples. It ignores the requested target:
        the served samples lean toward the kept best controls."""
        if len(self.best_u) == 0:
            return np.zeros(len(controls))
        return -elite_distance(controls, self.best_u, SERVED_NEIGHBOURS)

    # -------------------------------------------------------------- bundles
    def save(self, path: Path | str) -> Path:
        """Write the bundle (see the module docstring); returns its path."""

        def weights(net):
            return {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}

        prov = {"code_version": code_version(), **self.provenance}
        bundle = {
            "format": BUNDLE_FORMAT,
            "kind": "duo-trained-model",
            "config": self.config.to_dict(),
            "stats": {
                k: [float(x) for x in v] if isinstance(v, (list, tuple)) else float(v)
                for k, v in self.stats.items()
            },
            "denoiser": weights(self.denoiser),
            "surrogate": weights(self.surrogate),
            "best_u": torch.as_tensor(self.best_u, dtype=torch.float64),
            "best_y": torch.as_tensor(self.best_y, dtype=torch.float64),
            "provenance": prov,
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(bundle, tmp)
        tmp.replace(path)
        self.provenance = prov
        return path

    @classmethod
    def load(
        cls,
        path: Path | str,
        device: str = "cpu",
        check: Callable[[dict[str, Any]], None] | None = None,
    ) -> TrainedModel:
        """Read a bundle; :class:`BundleError` when it cannot serve this checkout.

        ``check(provenance)`` may raise :class:`BundleError` to refuse it (e.g.
        another simulator physics version), before any weight is loaded."""
        path = Path(path)
        try:
            b = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise BundleError(f"no model bundle at {path}") from None
        except Exception as err:  # noqa: BLE001 - any unreadable file is one clear error
            raise BundleError(f"{path} is not a readable model bundle: {err}") from None
        if not isinstance(b, dict) or b.get("kind") != "duo-trained-model":
            raise BundleError(f"{path} is not a DUO model bundle")
        if b.get("format") != BUNDLE_FORMAT:
            raise BundleError(
                f"{path} has bundle format {b.get('format')!r}; this code reads format "
                f"{BUNDLE_FORMAT}: export it again with `duo bundle RUN`"
            )
        prov = dict(b.get("provenance") or {})
        if check is not None:
            check(prov)
        cfg = DUOConfig.from_dict(b["config"])
        if device != "cpu":
            cfg = cfg.replace(device=device)
        gen = torch.Generator().manual_seed(cfg.seed)
        den = EnsembleDenoiser(
            cfg.n_denoisers, cfg.dim, cfg.denoiser_width, cfg.denoiser_blocks,
            cfg.diffusion_steps, cfg.step_embedding_dim, generator=gen, skip=cfg.denoiser_skip,
        )
        sur = EnsembleSurrogate(
            cfg.n_surrogates, cfg.dim, cfg.surrogate_width, cfg.surrogate_blocks, generator=gen
        )
        try:
            den.load_state_dict(b["denoiser"])
            sur.load_state_dict(b["surrogate"])
        except RuntimeError as err:
            raise BundleError(
                f"{path}: the saved networks do not fit this code's layout "
                f"(trained with {prov.get('code_version')!r}): {err}"
            ) from None
        dev = torch.device(device)
        return cls(
            cfg, den.to(dev), sur.to(dev), b["stats"],
            best_u=b["best_u"].numpy(), best_y=b["best_y"].numpy(),
            provenance=prov, device=dev,
        )


def nearest_distance(u: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(B,) Euclidean distance of each row of ``u`` (B, d) to its nearest row of
    ``ref`` (k, d); +inf where ``ref`` is empty."""
    u = np.asarray(u, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if len(ref) == 0:
        return np.full(len(u), np.inf)
    d2 = (u**2).sum(1)[:, None] - 2.0 * u @ ref.T + (ref**2).sum(1)[None, :]
    return np.sqrt(np.maximum(d2.min(axis=1), 0.0))


def elite_distance(u: np.ndarray, ref: np.ndarray, k: int = SERVED_NEIGHBOURS) -> np.ndarray:
    """(B,) mean Euclidean distance of each row of ``u`` (B, d) to its k nearest
    rows of ``ref`` (k, d); +inf where ``ref`` is empty."""
    u = np.asarray(u, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if len(ref) == 0:
        return np.full(len(u), np.inf)
    k = max(1, min(int(k), len(ref)))
    d2 = (u**2).sum(1)[:, None] - 2.0 * u @ ref.T + (ref**2).sum(1)[None, :]
    near = np.partition(np.maximum(d2, 0.0), k - 1, axis=1)[:, :k]
    return np.sqrt(near).mean(axis=1)


def serve_samples(
    model: Any,
    n: int,
    y_target: float | np.ndarray | None = None,
    guidance_scale: float | None = None,
    seed: int | None = None,
    pool_ratio: int = SERVED_POOL_RATIO,
) -> dict[str, np.ndarray]:
    """The served samples (``duo sample``, ``POST /v1/samples``): a pool of
    ``pool_ratio·n`` samples u ~ p(·|y_target), the n best by the model's
    ``rank_score`` (the surrogates' μ for a model without one; the pool's
    order where the score ties), best first.

    Returns ``u`` (n, d) canonical controls, ``mu``, ``sigma`` (the surrogates'
    prediction) and ``score`` (the ranking's), each (n,)."""
    if n < 1:
        raise ValueError(f"sample: n must be >= 1, got {n}")
    if pool_ratio < 1:
        raise ValueError(f"pool_ratio must be >= 1, got {pool_ratio}")
    pool = np.asarray(model.sample(int(pool_ratio) * int(n), y_target, guidance_scale, seed))
    if not np.all(np.isfinite(pool)):
        return {"u": pool[:n], "mu": np.full(n, np.nan), "sigma": np.full(n, np.nan),
                "score": np.full(n, np.nan)}
    rank = getattr(model, "rank_score", None)
    score = np.asarray(rank(pool) if rank is not None else model.predict(pool)[0], dtype=float)
    keep = np.argsort(-score, kind="stable")[:n]
    u = pool[keep]
    # the prediction of exactly the returned controls (a batch of another size
    # rounds differently in float32)
    mu, sigma = model.predict(u)
    return {"u": u, "mu": np.asarray(mu), "sigma": np.asarray(sigma), "score": score[keep]}


def knn_score(u: np.ndarray, ref: np.ndarray, ref_y: np.ndarray, k: int = 5) -> np.ndarray:
    """(B,) mean value ``ref_y`` of the k nearest rows of ``ref`` to each row of
    ``u``; NaN where ``ref`` is empty."""
    u = np.asarray(u, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if len(ref) == 0:
        return np.full(len(u), np.nan)
    k = max(1, min(int(k), len(ref)))
    d2 = (u**2).sum(1)[:, None] - 2.0 * u @ ref.T + (ref**2).sum(1)[None, :]
    idx = np.argpartition(d2, k - 1, axis=1)[:, :k]
    return np.asarray(ref_y, dtype=np.float64)[idx].mean(axis=1)


def top_controls(u: np.ndarray, y: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k best finite-valued rows of (u, y), best first."""
    ok = np.flatnonzero(np.isfinite(y))
    order = ok[np.argsort(-y[ok], kind="stable")[: max(int(k), 0)]]
    return u[order].copy(), y[order].copy()


def bundle_megabytes(path: Path | str) -> float:
    return Path(path).stat().st_size / 2**20


__all__ = [
    "BUNDLE_FORMAT",
    "BundleError",
    "TrainedModel",
    "code_version",
    "normalise",
    "quantile_value",
    "elite_frame",
    "has_frame",
    "chain_scheduler",
    "to_frame",
    "from_frame",
    "rank_knots",
    "top_controls",
    "knn_score",
    "nearest_distance",
    "elite_distance",
    "serve_samples",
    "SERVED_NEIGHBOURS",
    "SERVED_POOL_RATIO",
    "bundle_megabytes",
]
