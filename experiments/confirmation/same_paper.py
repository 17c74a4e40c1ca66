"""Do two checkouts give the same f at ``paper`` on stored best controls?

    PYTHONPATH=TREE python experiments/confirmation/same_paper.py RESULT.json ... > OUT.txt

Re-simulates each result file's ``best_u`` (as stored: rounded to 8
decimals) at ``paper`` with the result's objective (λ 0.5, arm lengths), with
the simulator of the checkout on ``PYTHONPATH``, and prints one line per file:
its name, f as a hexadecimal float, and the stored ``best_f_paper`` (which
``queue extract`` computed from the unrounded control). Two checkouts agree
when their outputs are identical (``diff``); the stored column shows what the
rounding alone does.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(files: list[str]) -> None:
    from sim.objective import CrawlObjective

    results = [json.loads(Path(f).read_text()) for f in files]
    u = np.array([r["best_u"] for r in results], dtype=np.float64)
    values = CrawlObjective("paper", lam=0.5, units="arm_length", threads=1).evaluate(u).values
    for f, r, v in zip(files, results, values, strict=True):
        stored = r.get("best_f_paper")
        print(Path(f).name, float(v).hex(), "stored", "None" if stored is None else
              float(stored).hex())


if __name__ == "__main__":
    main(sys.argv[1:])
