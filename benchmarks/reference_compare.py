"""Best-so-far of several stored runs against evaluations, in one table and one plot.

    python -m benchmarks.reference_compare --runs LABEL=RUN_DIR[:RUN] ... \
        [--at 1000,2000,4000,8000] [--json PATH] [--png PATH]

Each ``--runs`` item names a run store (``RUN_DIR/duo.sqlite``) and,
optionally, the run id in it (default: the store's only run). Evaluations
are ordered as they were proposed (iteration, then candidate), so the
curve is what the optimizer had found after n evaluations; FAILED ones
count toward n and never toward the best. Reads the stores read-only, so it
works on runs still in progress (the table then stops where the run is).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from benchmarks._common import emit, parser


def best_so_far(store: Path, run: str | None) -> tuple[str, np.ndarray]:
    """(run id, best-so-far (N,) in proposal order) of one run of a store."""
    if not store.is_file():
        raise SystemExit(f"no run store at {store}")
    from coordinator.store.records import EvaluationState as S

    con = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    try:
        ids = [r[0] for r in con.execute("SELECT id FROM runs ORDER BY id")]
        if run is None:
            if len(ids) != 1:
                raise SystemExit(f"{store} holds runs {ids}: name one as RUN_DIR:RUN")
            run = ids[0]
        elif run not in ids:
            raise SystemExit(f"{store} has no run {run!r} (it has {ids})")
        rows = con.execute(
            "SELECT y, status FROM evaluations WHERE run_id = ? AND status IN (?, ?) "
            "ORDER BY iteration, candidate",
            (run, str(S.COMPLETE), str(S.FAILED)),
        ).fetchall()
    finally:
        con.close()
    y = np.array([r[0] if r[1] == S.COMPLETE and r[0] is not None else -np.inf for r in rows])
    return run, np.maximum.accumulate(y) if len(y) else y


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", required=True, metavar="LABEL=RUN_DIR[:RUN]")
    ap.add_argument("--at", default="1000,2000,4000,8000")
    ap.add_argument("--png", type=Path, default=None)
    a = ap.parse_args()
    at = [int(v) for v in a.at.split(",")]
    figures: dict = {"at": at, "runs": {}}
    curves = {}
    for item in a.runs:
        label, sep, where = item.partition("=")
        if not sep or not label:
            raise SystemExit(f"--runs item {item!r} must look like LABEL=RUN_DIR[:RUN]")
        folder, _, run = where.partition(":")
        run_id, curve = best_so_far(Path(folder) / "duo.sqlite", run or None)
        curves[label] = curve
        vals = [float(curve[n - 1]) if len(curve) >= n else None for n in at]
        figures["runs"][label] = {"run": run_id, "evaluations": len(curve), "best_at": vals,
                                  "final_best": float(curve[-1]) if len(curve) else None}
        shown = "  ".join(f"{n:>6}: " + (f"{v:+.4f}" if v is not None else "   —   ")
                          for n, v in zip(at, vals, strict=True))
        print(f"{label:>12} ({run_id}, {len(curve)} evaluations)  {shown}", flush=True)
    if a.png is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        for label, curve in curves.items():
            ax.plot(np.arange(1, len(curve) + 1), curve, label=label)
        ax.set_xlabel("evaluations")
        ax.set_ylabel("best f so far [L0]")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(a.png, dpi=110)
        print(f"plot written to {a.png}")
    emit(figures, a.json)


if __name__ == "__main__":
    main()
