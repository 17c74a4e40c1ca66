"""Progress of a run on the terminal (rich): iteration, evaluations, best y, throughput, ETA.

On a terminal a live bar follows the evaluations of the current iteration;
otherwise (logs, CI, tests) one line per phase is printed, so a run's output
stays readable in a file.
"""

from __future__ import annotations

import math
import time

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn


def _fmt_s(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


class RunProgress:
    """Receives the loop's events and shows them.

    Args:
        total_evals: evaluations the run will have when complete.
        done_evals: evaluations already in the store (resumed runs).
        console: where to print (default: stdout).
        quiet: print nothing.
    """

    def __init__(
        self,
        total_evals: int,
        done_evals: int = 0,
        console: Console | None = None,
        quiet: bool = False,
    ) -> None:
        self.console = console or Console()
        self.quiet = quiet
        self.total = total_evals
        self.done = done_evals
        self.best: float | None = None
        self._t0 = time.perf_counter()
        self._done_at_start = done_evals
        self._bar: Progress | None = None
        self._task = None
        self._label = ""

    def restart_clock(self) -> None:
        """Measure throughput from now on (after workers are up)."""
        self._t0 = time.perf_counter()
        self._done_at_start = self.done

    # -------------------------------------------------------------- figures
    @property
    def throughput(self) -> float:
        """Evaluations per second in this session, training included [1/s]."""
        elapsed = time.perf_counter() - self._t0
        return (self.done - self._done_at_start) / elapsed if elapsed > 0 else 0.0

    @property
    def eta_s(self) -> float:
        rate = self.throughput
        return (self.total - self.done) / rate if rate > 0 else math.inf

    def summary(self) -> str:
        best = "—" if self.best is None else f"{self.best:.5g}"
        return (
            f"evals {self.done}/{self.total} | best y {best} | {self.throughput:.2f} evals/s | "
            f"ETA {_fmt_s(self.eta_s)}"
        )

    # --------------------------------------------------------------- events
    def say(self, text: str, markup: bool = True) -> None:
        if not self.quiet:
            self.console.print(text, highlight=False, markup=markup)

    def phase(self, label: str, what: str) -> None:
        self._label = label
        self.say(f"[bold]{label}[/bold] {what}")

    def start_dispatch(self, n: int, done_already: int) -> None:
        if self.quiet or not self.console.is_terminal:
            self.say(f"{self._label} dispatching {n - done_already} of {n} evaluations")
            return
        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.fields[summary]}"),
            console=self.console,
            transient=True,
        )
        self._bar.start()
        self._task = self._bar.add_task(
            f"{self._label} simulating", total=n, completed=done_already, summary=self.summary()
        )

    def evaluated(self, n: int, best: float | None) -> None:
        self.done += n
        if best is not None and (self.best is None or best > self.best):
            self.best = best
        if self._bar is not None:
            self._bar.update(self._task, advance=n, summary=self.summary())

    def end_dispatch(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def iteration_done(
        self, index: int, y_max: float | None, best: float | None, wall_s: float
    ) -> None:
        if best is not None and (self.best is None or best > self.best):
            self.best = best
        batch = "—" if y_max is None else f"{y_max:.5g}"
        self.say(f"{self._label} done in {_fmt_s(wall_s)}: batch max {batch} | {self.summary()}")
