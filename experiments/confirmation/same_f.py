"""Do two checkouts give the same f at ``medium40``? (the frame part's check, PROTOCOL.md)

    PYTHONPATH=TREE python experiments/confirmation/same_f.py save OUT.npz
    python experiments/confirmation/same_f.py compare A.npz B.npz

``save`` runs the simulator of the checkout on ``PYTHONPATH`` on a fixed set of
controls (the hand-made gait toward 0° and 90° and at half amplitude, 3
uniform random controls of seed 7, and the best controls of the main part's
``duo`` seeds 100-102 from ``results/``), and saves every output of
``sim.octopus.evaluate_batch`` at ``medium40`` (displacements, rotation,
steps, residual speed, status, reasons) and f
(``sim.objective.CrawlObjective("medium40")``). ``compare`` checks every array
of two such files with ``np.array_equal`` and exits 1 if any differs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
KEYS = ("dx_m", "dy_m", "dphi_rad", "steps", "rest_speed_m_s")


def controls() -> np.ndarray:
    from sim.octopus.gaits import reference_gait
    from sim.symmetry import direction_control

    ref = reference_gait()
    best = [json.loads((RESULTS / f"confirm-duo-s{s}.json").read_text())["best_u"]
            for s in (100, 101, 102)]
    return np.vstack([ref[None], direction_control(ref, np.pi / 2)[None], 0.5 * ref[None],
                      np.random.default_rng(7).uniform(-1, 1, (3, ref.size)), np.array(best)])


def save(path: str) -> None:
    from sim.objective import CrawlObjective
    from sim.octopus import evaluate_batch

    u = controls()
    r = evaluate_batch(u, "medium40")
    out = {k: np.asarray(getattr(r, k)) for k in KEYS}
    out["status"], out["reasons"] = np.array(r.status), np.array(r.reasons)
    out["f"] = np.asarray(CrawlObjective("medium40", threads=1).evaluate(u).values)
    np.savez(path, **out)
    print("f:", np.round(out["f"], 4).tolist())


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    if sorted(a.files) != sorted(b.files):
        print(f"different arrays: {sorted(a.files)} against {sorted(b.files)}")
        return 1
    differ = [k for k in a.files if not np.array_equal(a[k], b[k])]
    print(f"{len(a.files)} arrays, {len(a['f'])} controls: "
          + ("identical" if not differ else f"DIFFER in {differ}"))
    return 1 if differ else 0


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "save":
        save(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        raise SystemExit(compare(sys.argv[2], sys.argv[3]))
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main()
