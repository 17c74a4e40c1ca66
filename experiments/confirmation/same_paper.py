"""Do two checkouts give the same f at ``paper`` on stored best controls?

    PYTHONPATH=TREE python experiments/confirmation/same_paper.py [--stores DIR] RESULT.json ...

Re-simulates each result file's best control at ``paper`` with the result's
objective (λ 0.5, arm lengths), one control per call as ``queue extract``
does, with the simulator of the checkout on ``PYTHONPATH``. It prints a header
naming that checkout (``sim``'s path and its simulator digest), then per file:
f of ``best_u`` as stored (rounded to 8 decimals), and with ``--stores`` (the
folder holding ``<name>/duo.sqlite``) f of the unrounded control read from
the run's store at ``best_index``, each as a hexadecimal float, beside the
stored ``best_f_paper``. Two checkouts agree when their lines after the
header are identical (``diff``); the unrounded column equal to the stored one
shows the result file's value is reproduced.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _unrounded(stores: Path, result: dict) -> np.ndarray:
    from coordinator.read_api import evaluation_arrays
    from coordinator.store import COMPLETE, FAILED

    a = evaluation_arrays(stores / result["name"], result["run_id"])
    done = np.isin(a.status, (COMPLETE, FAILED))  # in proposal order, as best_index counts
    return a.controls[done][result["best_index"]].copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--stores", type=Path, default=None)
    args = ap.parse_args()
    import sim
    from coordinator.versions import sim_digest
    from sim.objective import CrawlObjective

    print(f"# sim {Path(sim.__file__).parent} digest {sim_digest()}")
    obj = CrawlObjective("paper", lam=0.5, units="arm_length", threads=1)

    def f(u: np.ndarray) -> str:
        return float(obj.evaluate(u[None]).values[0]).hex()

    for name in args.files:
        r = json.loads(Path(name).read_text())
        cols = [Path(name).name, "rounded", f(np.asarray(r["best_u"], dtype=np.float64))]
        if args.stores is not None:
            cols += ["unrounded", f(_unrounded(args.stores, r))]
        stored = r.get("best_f_paper")
        cols += ["stored", "None" if stored is None else float(stored).hex()]
        print(" ".join(cols), flush=True)


if __name__ == "__main__":
    main()
