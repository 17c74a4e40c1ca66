"""Pictures of a crawl: a top-view PNG and a GIF animation (matplotlib + pillow).

Both take the ``frames`` dict of a recorded simulation
(:func:`sim.octopus.run_cycles` / ``evaluate_batch(..., record=True)`` /
:func:`sim.waypoints.track_waypoints`) for ONE robot: ``t_s`` (F,), ``arms``
(F, 8, 3, n+1) [m], ``activation`` (F, 8, 9), ``body`` (F, 12). Pass
``frames_of(result.frames, b)`` to pick robot b of a batch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.octopus.presets import get_preset


def frames_of(frames: dict, b: int = 0) -> dict:
    """Robot ``b``'s trajectory out of a batched ``frames`` dict."""
    return {k: (v if k == "t_s" else v[b]) for k, v in frames.items()}


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _check(frames: dict) -> None:
    arms = frames.get("arms")
    if arms is None or arms.ndim != 4 or arms.shape[1] != 8 or arms.shape[2] != 3:
        raise ValueError(
            "frames must hold one robot: arms (F, 8, 3, n+1); use frames_of(frames, b)"
        )
    if len(frames["t_s"]) != arms.shape[0] or arms.shape[0] < 2:
        raise ValueError("frames need at least two time points")


def _limits(frames: dict, waypoints, margin: float = 0.03):
    xs = frames["arms"][:, :, 0].ravel()
    ys = frames["arms"][:, :, 1].ravel()
    if waypoints is not None:
        xs = np.concatenate([xs, waypoints[:, 0]])
        ys = np.concatenate([ys, waypoints[:, 1]])
    cx, cy = 0.5 * (xs.min() + xs.max()), 0.5 * (ys.min() + ys.max())
    half = 0.5 * max(xs.max() - xs.min(), ys.max() - ys.min()) + margin
    return (cx - half, cx + half), (cy - half, cy + half)


def plot_top_view(
    frames: dict,
    path: str | Path,
    preset: str = "fast",
    n_poses: int = 5,
    title: str = "",
    waypoints_m: np.ndarray | None = None,
) -> Path:
    """Top view: the body's path and the arm poses at ``n_poses`` evenly spaced times."""
    _check(frames)
    plt = _mpl()
    from matplotlib.patches import Circle

    p = get_preset(preset)
    wp = None if waypoints_m is None else np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 2)
    t, arms, body = frames["t_s"], frames["arms"], frames["body"]
    idx = np.unique(np.linspace(0, len(t) - 1, max(n_poses, 2)).round().astype(int))
    cmap = plt.get_cmap("viridis")
    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=110)
    for j, f in enumerate(idx):
        c = cmap(j / max(len(idx) - 1, 1))
        for m in range(8):
            ax.plot(
                arms[f, m, 0],
                arms[f, m, 1],
                color=c,
                lw=1.6,
                alpha=0.85,
                solid_capstyle="round",
                label=f"pose at t = {t[f]:.2f} s" if m == 0 else None,
            )
        ax.add_patch(
            Circle((body[f, 0], body[f, 1]), p.body_radius_m, fc=c, ec="k", lw=0.6, alpha=0.5)
        )
    ax.plot(body[:, 0], body[:, 1], "r-", lw=2.0, label="body path")
    if wp is not None:
        ax.plot(wp[:, 0], wp[:, 1], "k--", lw=1.0, marker="x", label="waypoints")
    # arm 1 marked so the numbering can be read off the picture
    ax.plot(arms[idx[0], 0, 0, -1], arms[idx[0], 0, 1, -1], "k^", ms=5, label="arm 1 tip")
    xl, yl = _limits(frames, wp)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    d = body[-1, :2] - body[0, :2]
    ax.set_title(title or f"CyberOctopus, top view: dx={d[0] * 100:.1f} cm, dy={d[1] * 100:.1f} cm")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


def animate(
    frames: dict,
    path: str | Path,
    preset: str = "fast",
    fps: int = 15,
    max_frames: int = 120,
    waypoints_m: np.ndarray | None = None,
) -> Path:
    """GIF of the crawl from above: arms coloured by their mean muscle activation,
    dots where a sucker group is gripping (activation > 0.3), the body path so far."""
    _check(frames)
    plt = _mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    p = get_preset(preset)
    wp = None if waypoints_m is None else np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 2)
    t, arms, body, act = frames["t_s"], frames["arms"], frames["body"], frames["activation"]
    sel = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).round().astype(int))
    nn = arms.shape[-1]
    groups = [
        np.arange(int(round(a * (nn - 1))), int(round(b * (nn - 1))) + 1)
        for a, b in (p.sp_range, p.sm_range)
    ]
    cmap = plt.get_cmap("plasma")
    fig, ax = plt.subplots(figsize=(5.6, 5.6), dpi=90)
    xl, yl = _limits(frames, wp)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    if wp is not None:
        ax.plot(wp[:, 0], wp[:, 1], "k--", lw=1.0, marker="x")
    lines = [ax.plot([], [], lw=2.2, solid_capstyle="round")[0] for _ in range(8)]
    grips = ax.plot([], [], "o", color="tab:cyan", ms=3, ls="none")[0]
    trail = ax.plot([], [], "r-", lw=1.5)[0]
    disc = Circle((body[0, 0], body[0, 1]), p.body_radius_m, fc="0.6", ec="k")
    ax.add_patch(disc)
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)

    def draw(i):
        f = sel[i]
        gx, gy = [], []
        for m in range(8):
            lines[m].set_data(arms[f, m, 0], arms[f, m, 1])
            lines[m].set_color(cmap(float(np.clip(act[f, m, :7].mean() * 2.0, 0.0, 1.0))))
            for g, nodes in enumerate(groups):
                if act[f, m, 7 + g] > 0.3:
                    gx.extend(arms[f, m, 0, nodes])
                    gy.extend(arms[f, m, 1, nodes])
        grips.set_data(gx, gy)
        trail.set_data(body[: f + 1, 0], body[: f + 1, 1])
        disc.center = (body[f, 0], body[f, 1])
        label.set_text(f"t = {t[f]:.2f} s")
        return [*lines, grips, trail, disc, label]

    anim = FuncAnimation(fig, draw, frames=len(sel), blit=False)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    anim.save(out, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return out
