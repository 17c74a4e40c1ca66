"""Do two run stores hold the same controls (and values) iteration by iteration?

    python experiments/confirmation/same_batches.py STORE_A STORE_B [--iterations 0,1]

Each STORE is a run's ``duo.sqlite`` (one run in it; opened read-only). For
each iteration, the candidates present in both are compared: the control
with ``np.array_equal`` and, where both are evaluated, the stored value y.
Exits 1 if any compared control or value differs. The frame part's check
that the ``duo`` code is the same at ``06a0a28`` and ``95c7bf0``
(experiments/confirmation/README.md).
"""

from __future__ import annotations

import argparse
import sqlite3

import numpy as np


def _rows(store: str, iteration: int) -> dict[int, tuple[np.ndarray, float | None, str]]:
    con = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT candidate, control, y, status FROM evaluations "
                           "WHERE iteration = ? ORDER BY candidate", (iteration,)).fetchall()
    finally:
        con.close()
    return {c: (np.frombuffer(b, "<f8"), y, s) for c, b, y, s in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--iterations", default="0,1")
    args = ap.parse_args()
    bad = 0
    for it in (int(i) for i in args.iterations.split(",")):
        ra, rb = _rows(args.a, it), _rows(args.b, it)
        common = sorted(set(ra) & set(rb))
        same_u = sum(np.array_equal(ra[c][0], rb[c][0]) for c in common)
        done = [c for c in common if ra[c][2] in ("COMPLETE", "FAILED")
                and rb[c][2] in ("COMPLETE", "FAILED")]
        same_y = sum(ra[c][1] == rb[c][1] for c in done)
        bad += (len(common) - same_u) + (len(done) - same_y)
        print(f"iteration {it}: {len(ra)} / {len(rb)} candidates; controls identical "
              f"{same_u} of {len(common)}; values identical {same_y} of {len(done)} evaluated")
    raise SystemExit(1 if bad else 0)


if __name__ == "__main__":
    main()
