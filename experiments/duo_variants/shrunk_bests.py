"""What a pull toward the centre costs on the CyberOctopus: f of good controls scaled toward 0.

    python -m experiments.duo_variants.shrunk_bests [--scales 1,0.9,0.8,0.7] [--json PATH]

DUO's DDPM returns samples whose location sits at 0.71-0.85 of its data's
(``sampler_contraction``). This evaluates f at ``medium40`` (λ 0.5, arm
lengths, the confirmation's objective) of the best controls of the
confirmation's first four ``cma`` seeds, of its ``duo`` 8,000-evaluation run
and of ``duo_frame`` seed 101, and of the hand-made reference gait, each
scaled as λ·u for every λ of ``--scales``: how much f a control keeps when
the whole of it is pulled toward the box centre by that factor.
"""

from __future__ import annotations

import json

import numpy as np

from experiments._common import emit, parser
from experiments.confirmation.queue import RESULTS

RUNS = ("confirm-cma-s100", "confirm-cma-s101", "confirm-cma-s102", "confirm-cma-s103",
        "confirm-duo-8000-s200", "confirm-duo_frame-s101")


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--scales", default="1,0.9,0.8,0.7")
    args = ap.parse_args()
    from sim.objective import CrawlObjective
    from sim.octopus.gaits import reference_gait

    scales = [float(v) for v in args.scales.split(",")]
    names = [*RUNS, "hand-made gait"]
    controls = [np.asarray(json.loads((RESULTS / f"{n}.json").read_text())["best_u"])
                for n in RUNS] + [reference_gait()]
    x = np.array([s * u for u in controls for s in scales])
    f = CrawlObjective("medium40", lam=0.5, units="arm_length", threads=2).evaluate(x).values
    f = f.reshape(len(controls), len(scales))
    rows = []
    print("control | mean |u| | f at scale " + " / ".join(map(str, scales)))
    for n, u, row in zip(names, controls, f, strict=True):
        print(f"{n} | {np.abs(u).mean():.3f} | " + " / ".join(f"{v:+.3f}" for v in row))
        rows.append({"control": n, "mean_abs_u": float(np.abs(u).mean()),
                     "f": dict(zip(map(str, scales), map(float, row), strict=True))})
    emit({"preset": "medium40", "scales": scales, "rows": rows}, args.json)


if __name__ == "__main__":
    main()
