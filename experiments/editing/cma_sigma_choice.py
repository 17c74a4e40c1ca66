"""The σ0 of the warm-started CMA-ES control, chosen by its screen on the earlier model.

    python -m experiments.editing.cma_sigma_choice

reads ``cma_sigma_screen/sigma_S.json`` for every S in :data:`GRID` (each
written by ``python -m experiments.editing.adaptation_budget --model
models/octopus-medium.pt --starts 4 --budget 64 --round 16 --methods cma
--sigma0 S --seed 0 --json experiments/editing/cma_sigma_screen/sigma_S.json``)
and writes ``cma_sigma_screen/choice.json``. The rule (the confirmation's
PROTOCOL.md, "The adaptation part", item 4, as amended): the score of S is
the mean over the three constraints of ``at["64"]["mean"]["cma"]`` (the mean
best f after 64 simulations over the 4 starts); the highest score rounded to
4 decimals wins, a tie going to the earlier S in :data:`GRID`'s order. All
files must be in and must have the same constrained values (the same starts
under the same constraints); otherwise nothing is chosen.
"""

from __future__ import annotations

import json
from pathlib import Path

from sim.control import CONSTRAINT_PRESETS

HERE = Path(__file__).resolve().parent / "cma_sigma_screen"
#: the screened σ0, in the order that breaks ties
GRID = (0.1, 0.05, 0.2, 0.4)
CONSTRAINTS = tuple(CONSTRAINT_PRESETS)


def choose(folder: Path = HERE) -> dict:
    """The rule applied to ``folder``'s files (raises SystemExit when they are not all in)."""
    figs = {}
    for s in GRID:
        path = folder / f"sigma_{s}.json"
        if not path.is_file():
            raise SystemExit(f"{path} is not written yet")
        figs[s] = json.loads(path.read_text())
    ref = figs[GRID[0]]
    for s, fig in figs.items():
        if fig.get("sigma0") != s or fig.get("budget") != 64 or fig.get("starts") != 4:
            raise SystemExit(f"sigma_{s}.json was not made with the screen's settings")
        if any(c not in fig.get("constraints", {}) for c in CONSTRAINTS):
            raise SystemExit(f"sigma_{s}.json is not complete (a run still going, or stopped)")
        for c in CONSTRAINTS:
            if fig["constraints"][c]["constrained"] != ref["constraints"][c]["constrained"]:
                raise SystemExit(f"sigma_{s}.json: the constrained values of {c} differ")
    scores = {s: sum(fig["constraints"][c]["at"]["64"]["mean"]["cma"] for c in CONSTRAINTS)
              / len(CONSTRAINTS) for s, fig in figs.items()}
    best = max(round(v, 4) for v in scores.values())
    chosen = next(s for s in GRID if round(scores[s], 4) == best)
    return {"rule": "highest mean over the three constraints of the mean best f after 64 "
                    "simulations; a tie to 4 decimals goes to the earlier of 0.1, 0.05, 0.2, 0.4",
            "scores": {str(s): v for s, v in scores.items()}, "chosen": chosen}


def main() -> None:
    out = choose()
    path = HERE / "choice.json"
    if path.is_file():
        raise SystemExit(f"{path} exists: the choice is made once")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
