"""The screen's best controls re-simulated at `medium`, `medium40` and `paper`.

    python -m experiments.initial_design.bests_at_presets LABEL=RUN_DIR [...] [--json PATH]

Each RUN_DIR holds one run's store (read-only here); its best successful
control, unrounded from the store, is simulated at the three presets
(λ = 0.5, f in arm lengths). The first column repeats the run's own value
at `medium`, as a check.
"""

from __future__ import annotations

import numpy as np

from experiments._common import emit, parser

PRESETS = ("medium", "medium40", "paper")


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    args = ap.parse_args()
    from coordinator.read_api import evaluation_arrays, list_runs
    from coordinator.store import COMPLETE
    from sim.objective import CrawlObjective

    labels, bests, stored = [], [], []
    for item in args.runs:
        label, run_dir = item.split("=", 1)
        (run,) = list_runs(run_dir)
        a = evaluation_arrays(run_dir, run.id)
        y = np.where(a.status == COMPLETE, a.y, -np.inf)
        i = int(np.argmax(y))
        labels.append(label)
        bests.append(a.controls[i])
        stored.append(float(y[i]))
    u = np.array(bests, dtype=np.float64)
    pairs = zip(labels, stored, strict=True)
    out: dict = {"controls": {lab: {"stored_medium": s} for lab, s in pairs}}
    for preset in PRESETS:
        res = CrawlObjective(preset, lam=0.5, units="arm_length", threads=1).evaluate(u)
        for lab, f in zip(labels, res.values, strict=True):
            out["controls"][lab][preset] = float(f)
    for lab, by in out["controls"].items():
        print(f"{lab:>12}: stored {by['stored_medium']:+.4f}; "
              + ", ".join(f"{p} {by[p]:+.4f}" for p in PRESETS))
    emit(out, args.json)


if __name__ == "__main__":
    main()
