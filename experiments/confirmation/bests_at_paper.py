"""The confirmation's best controls at `medium40` and at `paper`, with their fold diagnostics.

    python -m experiments.confirmation.bests_at_paper [--names NAME,...] [--json PATH]

For each result file's best control (``results/<name>.json``, ``best_u``;
default: every result file), simulate it at ``medium40`` (the optimisation
preset) and at ``paper`` and report f, the canonical run's displacement
[cm] and the fold diagnostics (``sim.octopus.simulate.DIAG_NAMES``, the
larger of the two runs'; curvature × radius, shear [deg], node speed
[m/s], stretch [-]). Exploratory: it asks whether an over-rating at
``medium40`` comes with a fold. ``best_u`` is stored to 8 decimals, so f
can differ from the run's stored value in the fourth decimal.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments._common import emit, parser

HERE = Path(__file__).resolve().parent
SHOWN = ("centre_curvature", "shear_deg", "node_speed_m_s", "stretch", "director_curvature")


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--names", default=None, help="comma-separated result names (default: all)")
    args = ap.parse_args()
    from sim.objective import CrawlObjective

    files = sorted((HERE / "results").glob("confirm-*.json"))
    if args.names:
        wanted = [n.strip() for n in args.names.split(",") if n.strip()]
        files = [HERE / "results" / f"{n}.json" for n in wanted]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise SystemExit(f"no result file: {', '.join(missing)}")
    names = [f.stem for f in files]
    if args.quick:
        names, files = names[:1], files[:1]
    u = np.array([json.loads(f.read_text())["best_u"] for f in files], dtype=np.float64)
    out: dict = {"controls": {}}
    for preset in ("medium40", "paper"):
        res = CrawlObjective(preset, lam=0.5, units="arm_length", threads=1).evaluate(u)
        for i, name in enumerate(names):
            out["controls"].setdefault(name, {})[preset] = {
                "f": float(res.values[i]),
                "dx_cm": 100 * float(res.info["dx_m"][i]),
                "dy_cm": 100 * float(res.info["dy_m"][i]),
                **{k: float(res.info[f"fold_{k}"][i]) for k in SHOWN},
            }
    for name, by in out["controls"].items():
        a, b = by["medium40"], by["paper"]
        by["rel_err"] = (a["f"] - b["f"]) / abs(b["f"]) if b["f"] else float("nan")
        print(f"{name:>24}: f {a['f']:+.4f} / {b['f']:+.4f} ({100 * by['rel_err']:+.1f} %), "
              f"dx {a['dx_cm']:.2f} / {b['dx_cm']:.2f} cm, "
              + ", ".join(f"{k} {a[k]:.3g} / {b[k]:.3g}" for k in SHOWN))
    emit(out, args.json)


if __name__ == "__main__":
    main()
