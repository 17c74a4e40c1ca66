"""``duo edit``: the paper's adaptation experiment on a stored run.

Loads the run's DUO from its latest checkpoint (frozen, nothing is
trained), takes its best evaluated controls, imposes a constraint, edits them
and evaluates the original-vs-constrained-vs-edited objective in process,
printing the recovery (paper, "Adaptation evaluation", Fig. 5).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer


def register(app: typer.Typer) -> None:
    app.command("edit")(edit)


def _parse_channels(text: str, dim: int) -> np.ndarray:
    mask = np.zeros(dim, dtype=bool)
    try:
        idx = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise typer.BadParameter(
            f"--channels must be comma-separated integers, got {text!r}"
        ) from None
    if not idx or min(idx) < 0 or max(idx) >= dim:
        raise typer.BadParameter(f"--channels must name indices in 0..{dim - 1}, got {text!r}")
    mask[idx] = True
    return mask


def _constraints(constraint: str | None, channels: str | None, value: float, u: np.ndarray):
    """[(label, mask (d,), values (B, d))] for the request."""
    dim = u.shape[1]
    if (constraint is None) == (channels is None):
        raise typer.BadParameter("give exactly one of --constraint or --channels")
    if channels is not None:
        if not -1.0 <= value <= 1.0:
            raise typer.BadParameter(f"--value must lie in [-1, 1], got {value}")
        mask = _parse_channels(channels, dim)
        return [(f"channels {channels} = {value:g}", mask, np.where(mask, value, u))]
    from sim.control import CONSTRAINT_PRESETS, DIM, constraint_preset

    if dim != DIM:
        raise typer.BadParameter(
            f"--constraint presets are CyberOctopus controls (d = {DIM}); this run has d = {dim}"
        )
    names = CONSTRAINT_PRESETS if constraint == "all" else (constraint,)
    if constraint != "all" and constraint not in CONSTRAINT_PRESETS:
        raise typer.BadParameter(
            f"--constraint must be one of {CONSTRAINT_PRESETS} or 'all', got {constraint!r}"
        )
    return [(name, *constraint_preset(name, u)) for name in names]


def edit(
    run: Annotated[str, typer.Argument(help="run id (see `duo runs`)")],
    constraint: Annotated[
        str | None,
        typer.Option(
            help="CyberOctopus preset: muscles_x0.75 | suction_x0.25 | arms_1357_off | all"
        ),
    ] = None,
    channels: Annotated[
        str | None, typer.Option(help="instead of a preset: comma-separated channel indices to fix")
    ] = None,
    value: Annotated[
        float, typer.Option(help="value the --channels are fixed to, in [-1, 1]")
    ] = 0.0,
    top: Annotated[
        int, typer.Option(min=1, help="edit the TOP best evaluated controls (paper: 64)")
    ] = 64,
    noise_level: Annotated[int | None, typer.Option(help="k0 in 1..K (default K/2)")] = None,
    resample: Annotated[
        int, typer.Option(min=1, help="RePaint traversals per segment (1 = none)")
    ] = 4,
    jump: Annotated[int, typer.Option(min=1, help="RePaint jump length")] = 4,
    seed: Annotated[int, typer.Option(help="seed of the edit's noise")] = 0,
    out: Annotated[
        Path | None, typer.Option(help="write all controls and values to this .npz")
    ] = None,
    run_dir: Annotated[
        Path | None,
        typer.Option("--run-dir", help="folder of the runs (default: $DUO_RUN_DIR or ./runs)"),
    ] = None,
) -> None:
    """Edit a run's best controls under a constraint and report the recovery."""
    from rich.console import Console
    from rich.table import Table

    from coordinator.checkpoint import CheckpointError
    from coordinator.loop import default_root
    from coordinator.read_api import load_optimizer
    from coordinator.store import StorageError
    from duo.adaptation import adapt
    from workers.factory import make_evaluator

    root = run_dir if run_dir is not None else default_root()
    try:
        loaded = load_optimizer(root, run, device="cpu")
    except (CheckpointError, StorageError, ValueError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(1) from None
    opt = loaded.optimizer
    if not hasattr(opt, "edit"):
        typer.echo(
            f"error: run {run} was not optimised by DUO; editing needs its denoiser", err=True
        )
        raise typer.Exit(1)
    if not opt.has_model:
        typer.echo(f"error: run {run} has no trained DUO model in its checkpoint yet", err=True)
        raise typer.Exit(1)
    u_all, y_all = opt.data
    ok = np.flatnonzero(np.isfinite(y_all))
    best = ok[np.argsort(-y_all[ok], kind="stable")[:top]]
    u, y0 = u_all[best], y_all[best]
    table = Table(
        title=f"editing run {run}: {len(u)} best controls, "
        f"k0={noise_level or 'K/2'}, r={resample}, j={jump}"
    )
    for col in (
        "constraint",
        "initial",
        "constrained",
        "edited",
        "recovery (mean)",
        "recovery (of means)",
    ):
        table.add_column(col)
    saved: dict[str, np.ndarray] = {"initial_controls": u, "initial_values": y0}
    with make_evaluator(loaded.objective) as evaluator:
        for label, mask, values in _constraints(constraint, channels, value, u):
            res = adapt(
                opt,
                u,
                mask,
                values,
                lambda c: evaluator.evaluate(c).values,
                initial_values=y0,
                noise_level=noise_level,
                resample_steps=resample,
                jump=jump,
                seed=seed,
            )
            table.add_row(
                label,
                f"{np.nanmean(res.initial):.4g}",
                f"{np.nanmean(res.constrained):.4g}",
                f"{np.nanmean(res.edited):.4g}",
                f"{100 * res.mean_recovery:.1f} %",
                f"{100 * res.recovery_of_means:.1f} %",
            )
            key = label.replace(" ", "_")
            saved.update(
                {
                    f"{key}.mask": mask,
                    f"{key}.edited_controls": res.controls_edited,
                    f"{key}.constrained_values": res.constrained,
                    f"{key}.edited_values": res.edited,
                }
            )
    Console(width=160).print(table)
    if out is not None:
        np.savez(out, **saved)
        typer.echo(f"written {out}")
