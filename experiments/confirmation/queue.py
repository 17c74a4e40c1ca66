"""The pre-registered confirmation runs (experiments/confirmation/PROTOCOL.md).

    python -m experiments.confirmation.queue screen     # the CMA-ES development screen
    python -m experiments.confirmation.queue confirm    # the confirmation runs, in order
    python -m experiments.confirmation.queue dibo       # the DiBO-protocol part, in order
    python -m experiments.confirmation.queue frame      # the frame part (duo_frame), in order
    python -m experiments.confirmation.queue extract NAME   # one finished run's result file
    python -m experiments.confirmation.queue analyse    # README table + figures

Each run is a plain ``duo run`` (started, or resumed after an interruption,
through ``deploy/resume_or_start.py``) with its store under
``runs/confirmation/NAME`` (ignored by git). When it is COMPLETE its result
file ``results/NAME.json`` (``screen/NAME.json``, ``results/dibo_protocol/NAME.json``)
is written: the best so far after every evaluation in proposal order, the wall
clock and optimizer times per iteration, the best control and (octopus
confirmation runs) its f re-simulated at ``paper``.
A run whose result file exists is skipped, so the queue can be stopped and
started again at any time (the work spans sessions).
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
RUNS = ROOT / "runs" / "confirmation"
RESULTS = HERE / "results"
SCREEN = HERE / "screen"
CHOICE = SCREEN / "choice.json"
CMA_CANDIDATES = ("cma_p100_s03", "cma_p20_s03", "cma_p20_s05")
DEV_SEEDS = (0, 1)
#: populations of the candidates (the tie rule prefers the larger)
POPULATION = {"cma_p100_s03": 100, "cma_p20_s03": 20, "cma_p20_s05": 20}
BASELINES = ("duo_paper", "cma", "dibo_faithful", "diffbbo", "random")
SEEDS_MAIN = tuple(range(100, 108))
SEEDS_OTHER = tuple(range(100, 104))
#: the DiBO-protocol part: its functions (config suffixes) and methods, in run order
DIBO_FUNCTIONS = ("ackley", "rastrigin")
DIBO_LABELS = ("cma", "duo", "duo_paper", "dibo_faithful")
#: the frame part: our DUO with the elite frame, against the main part's cma and duo
FRAME_LABEL = "duo_frame"


@dataclass(frozen=True)
class Entry:
    """One run of the queue."""

    label: str  # method label of the protocol ("duo", "cma", ...)
    config: str  # file under configs/ (without .toml); "cma" = the screen's choice
    seed: int
    screen: bool = False  # a development-screen run (medium, in-process)
    evals: int = 2000
    function: str | None = None  # the DiBO-protocol part: "ackley" or "rastrigin"

    @property
    def name(self) -> str:
        if self.function is not None:
            return f"dibo-{self.label}-{self.function}-s{self.seed}"
        tag = self.config if self.screen else self.label
        extra = "" if self.evals == 2000 else f"-{self.evals}"
        return f"{'screen' if self.screen else 'confirm'}-{tag}{extra}-s{self.seed}"

    @property
    def result(self) -> Path:
        if self.function is not None:
            return RESULTS / "dibo_protocol" / f"{self.name}.json"
        return (SCREEN if self.screen else RESULTS) / f"{self.name}.json"


def screen_entries() -> list[Entry]:
    return [Entry("cma", c, s, screen=True) for s in DEV_SEEDS for c in CMA_CANDIDATES]


def confirm_entries() -> list[Entry]:
    out = [Entry("duo", "duo", 100), Entry("duo", "duo", 101)]
    for s in SEEDS_MAIN:
        out.append(Entry("cma", "cma", s))
        if s + 2 in SEEDS_MAIN:
            out.append(Entry("duo", "duo", s + 2))
    for label in ("duo_paper", "diffbbo", "random", "dibo_faithful"):
        out += [Entry(label, label, s) for s in SEEDS_OTHER]
    out += [Entry("duo", "duo", 200, evals=8000), Entry("cma", "cma", 200, evals=8000)]
    return out


def dibo_entries() -> list[Entry]:
    """The DiBO-protocol part (PROTOCOL.md's amendment): seed by seed, both
    functions, the four methods; 10,000 evaluations each, as configured."""
    return [Entry(label, f"dibo_protocol/{label}_{fn}", s, evals=10_000, function=fn)
            for s in SEEDS_OTHER for fn in DIBO_FUNCTIONS for label in DIBO_LABELS]


def frame_entries() -> list[Entry]:
    """The frame part (PROTOCOL.md's amendment): ``duo_frame`` seeds 100-107 in order."""
    return [Entry(FRAME_LABEL, FRAME_LABEL, s) for s in SEEDS_MAIN]


def chosen_cma() -> str | None:
    """The screen's choice (a config name), or None before the screen is done."""
    if not CHOICE.is_file():
        return None
    return json.loads(CHOICE.read_text())["chosen"]


def _config_file(entry: Entry) -> Path:
    name = entry.config
    if name == "cma" and entry.function is None:
        name = chosen_cma()
        if name is None:
            raise RuntimeError("the CMA-ES screen has not chosen yet")
    return HERE / "configs" / f"{name}.toml"


def _budget_overrides(entry: Entry, config: Path) -> list[str]:
    """``--set`` items that stretch a config's budget to ``entry.evals``."""
    from coordinator.config import load_config

    b = load_config(config).budget
    if entry.evals == b.total_evals:
        return []
    extra = entry.evals - b.total_evals
    if extra % b.evals_per_iteration:
        raise ValueError(f"{entry.evals} is not reachable in batches of {b.evals_per_iteration}")
    return [f"budget.iterations={b.iterations + extra // b.evals_per_iteration}"]


def command(entry: Entry) -> list[str]:
    config = _config_file(entry)
    sets = [f"seed={entry.seed}", f"name={entry.name}", *_budget_overrides(entry, config)]
    if entry.screen:
        sets += ["objective.preset=medium", "dispatch.backend=inprocess"]
    cmd = [sys.executable, str(ROOT / "deploy" / "resume_or_start.py"),
           "duo", "run", "-c", str(config)]
    for s in sets:
        cmd += ["--set", s]
    return cmd + ["--run-dir", str(RUNS / entry.name), "--quiet"]


def _store(entry_or_name) -> Path:
    name = entry_or_name.name if isinstance(entry_or_name, Entry) else entry_or_name
    return RUNS / name / "duo.sqlite"


def _runs(store: Path) -> list[tuple[str, str]]:
    if not store.is_file():
        return []
    con = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    try:
        return list(con.execute("SELECT id, status FROM runs ORDER BY created_at"))
    finally:
        con.close()


def _complete_run(store: Path) -> str | None:
    done = [rid for rid, status in _runs(store) if status == "COMPLETE"]
    return done[-1] if done else None


def _paper_f(u: np.ndarray, config: Path) -> float:
    from coordinator.config import load_config
    from sim.objective import CrawlObjective

    obj = load_config(config).objective
    res = CrawlObjective("paper", lam=obj.lam, units=obj.units, threads=1).evaluate(u[None])
    return float(res.values[0])


def extract(entry: Entry) -> dict:
    """The result file of a COMPLETE run (see the module docstring)."""
    store = _store(entry)
    run_id = _complete_run(store)
    if run_id is None:
        raise SystemExit(f"{store} holds no COMPLETE run")
    con = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    try:
        rows = con.execute(
            "SELECT y, status, control FROM evaluations WHERE run_id = ? "
            "AND status IN ('COMPLETE', 'FAILED') ORDER BY iteration, candidate", (run_id,)
        ).fetchall()
        its = con.execute(
            "SELECT \"index\", n_candidates, train_s, propose_s, simulate_s, started_at, "
            "finished_at, sim_digest, git_describe FROM iterations WHERE run_id = ? "
            "ORDER BY \"index\"", (run_id,)
        ).fetchall()
        cfg = json.loads(con.execute("SELECT config_json FROM runs WHERE id = ?",
                                     (run_id,)).fetchone()[0])
    finally:
        con.close()
    y = np.array([r[0] if r[1] == "COMPLETE" and r[0] is not None else -np.inf for r in rows])
    best_so_far = np.maximum.accumulate(y)
    i_best = int(np.argmax(y))
    u_best = np.frombuffer(rows[i_best][2], dtype="<f8").copy()
    digests = sorted({r[7] for r in its if r[7]})

    def _t(s):
        from datetime import datetime

        return datetime.fromisoformat(s).timestamp() if s else None

    t0 = _t(its[0][5]) if its else None
    out = {
        "name": entry.name, "label": entry.label, "seed": entry.seed, "run_id": run_id,
        "config": cfg, "evals": len(y), "n_failed": int(np.sum(~np.isfinite(y))),
        "best_f": float(best_so_far[-1]), "best_index": i_best,
        "best_u": [round(float(v), 8) for v in u_best],
        "best_so_far": [float(v) if np.isfinite(v) else None for v in best_so_far],
        "iterations": [
            {"index": r[0], "n": r[1], "train_s": r[2], "propose_s": r[3], "simulate_s": r[4],
             "finished_wall_s": (_t(r[6]) - t0) if (r[6] and t0) else None}
            for r in its
        ],
        "sim_digests": digests, "git_describe": sorted({r[8] for r in its if r[8]}),
        "void": len(digests) > 1,
    }
    if not entry.screen and entry.function is None:
        c0 = time.process_time()
        out["best_f_paper"] = _paper_f(u_best, _config_file(entry))
        out["paper_cpu_s"] = time.process_time() - c0
    entry.result.parent.mkdir(parents=True, exist_ok=True)
    entry.result.write_text(json.dumps(out, indent=1) + "\n")
    return out


def run(entry: Entry, log) -> None:
    """Start or resume ``entry``'s run, then write its result file."""
    if entry.result.is_file():
        return
    if _complete_run(_store(entry)) is None:
        cmd = command(entry)
        print(f"[{time.strftime('%H:%M:%S')}] {entry.name}: {' '.join(cmd)}", file=log, flush=True)
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        if entry.screen:
            env["NUMBA_NUM_THREADS"] = "1"
        rc = subprocess.call(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        if rc != 0:
            raise SystemExit(f"{entry.name}: duo run exited {rc} (resumable: run the queue again)")
    out = extract(entry)
    print(f"[{time.strftime('%H:%M:%S')}] {entry.name}: best f {out['best_f']:.4f}"
          + (f", at paper {out['best_f_paper']:.4f}" if "best_f_paper" in out else ""),
          file=log, flush=True)


def choose() -> str | None:
    """Apply the screen's rule once all its runs are in; write ``choice.json``."""
    if CHOICE.is_file():
        return chosen_cma()
    entries = screen_entries()
    if not all(e.result.is_file() for e in entries):
        return None
    means = {c: float(np.mean([json.loads(e.result.read_text())["best_f"]
                               for e in entries if e.config == c])) for c in CMA_CANDIDATES}
    ranked = sorted(CMA_CANDIDATES, key=lambda c: (round(means[c], 4), POPULATION[c]),
                    reverse=True)
    choice = {"rule": "highest mean best f over development seeds 0-1 at medium; a tie to 4 "
                      "decimals goes to the larger population",
              "means": means, "chosen": ranked[0]}
    CHOICE.write_text(json.dumps(choice, indent=1) + "\n")
    return ranked[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["screen", "confirm", "dibo", "frame", "extract", "analyse"])
    ap.add_argument("name", nargs="?", help="extract: the run's name")
    ap.add_argument("--only", default=None, help="confirm: comma-separated labels to run")
    args = ap.parse_args()
    if args.what == "analyse":
        from experiments.confirmation.analyse import main as analyse

        analyse()
        return
    if args.what == "extract":
        match = [e for e in screen_entries() + confirm_entries() + dibo_entries()
                 + frame_entries() if e.name == args.name]
        if not match:
            raise SystemExit(f"no queue entry named {args.name!r}")
        print(json.dumps({k: v for k, v in extract(match[0]).items()
                          if k not in ("best_so_far", "best_u", "iterations", "config")}))
        return
    log = sys.stdout
    if args.what == "dibo":
        for e in dibo_entries():
            if args.only is None or e.label in args.only.split(","):
                run(e, log)
        return
    if args.what == "frame":
        for e in frame_entries():
            run(e, log)
        return
    if args.what == "screen":
        for e in screen_entries():
            run(e, log)
        print(f"chosen: {choose()}", file=log, flush=True)
        return
    only = set(args.only.split(",")) if args.only else None
    pending = [e for e in confirm_entries() if only is None or e.label in only]
    while pending:
        ready = [e for e in pending if e.config != "cma" or choose() is not None]
        if not ready:
            time.sleep(60)
            continue
        e = ready[0]
        run(e, log)
        pending.remove(e)


if __name__ == "__main__":
    main()
