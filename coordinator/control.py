"""A control run (``duo run --control METHOD``) beside the run it controls.

The control is the same objective, budget and seed under another method
(random search, CMA-ES …). It runs in a child process started as soon as
the main run's D_0 is stored, so that it can copy that D_0
(``start_run(reuse_from=…)``: bitwise equal controls of the same objective)
rather than simulate it again, and it runs at the lowest CPU priority
(Linux ``SCHED_IDLE``, inherited by its Ray workers): it takes the cores
the main run leaves idle, chiefly while DUO trains on one torch thread, and
never slows the main run's dispatch. On the two-core demo this hides most
of the control's cost behind the main run (``docs/coordinator.md``).

With ``dispatch.address`` set (a Ray cluster) the control runs after the
main run, in this process: the cluster's scheduler, not the local CPU
priority, decides who runs, and the control's actors would only queue.

The child is ``python -m coordinator.control CONFIG_JSON RUN_ID DONOR``; its
output goes to ``RUN_DIR/MAIN_RUN/control.log``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from coordinator.config import RunConfig
from coordinator.loop import RunResult, new_run_id, run_folder, start_run
from coordinator.optimizers import build_optimizer, objective_dim
from coordinator.progress import RunProgress

__all__ = ["ControlRun", "control_config"]


def control_config(config: RunConfig, method: str) -> RunConfig:
    """The control's configuration: ``config`` with another method and name (and
    none of the main method's options, which are the main method's own)."""
    return config.model_copy(
        update={
            "name": f"{config.name}-{method}-control",
            "optimizer": config.optimizer.model_copy(update={"method": method, "options": {}}),
        }
    )


def _lowest_priority(pid: int) -> None:
    """Put process ``pid`` at SCHED_IDLE (else nice 19). Called right after the
    child starts, while it still imports, so the Ray processes it starts
    later inherit the policy (no ``preexec_fn``: this process has threads)."""
    if hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
            return
        except OSError:
            pass
    try:
        os.setpriority(os.PRIO_PROCESS, pid, 19)
    except (OSError, AttributeError):
        pass  # not fatal: the control then competes with the run at equal priority


class ControlRun:
    """The control of one main run: started beside it after its D_0, or after it."""

    def __init__(self, config: RunConfig, idle: bool = True) -> None:
        # refused here, before the main run starts, not in the child later
        build_optimizer(config, objective_dim(config.objective))
        self.config = config
        self.idle = idle
        self.run_id = new_run_id(config)
        self.donor: str | None = None
        self.log_path: Path | None = None
        self._proc: subprocess.Popen | None = None
        self._log = None
        #: concurrent only on this machine's cores (see the module docstring)
        self.concurrent = config.dispatch.address is None

    def on_iteration(self, run_id: str, index: int) -> None:
        """The main run's per-iteration hook: start the child once D_0 is stored."""
        if index != 0 or self._proc is not None or not self.concurrent:
            return
        self.donor = run_id
        root = Path(self.config.run_dir)
        self.log_path = run_folder(root, run_id) / "control.log"
        self._log = open(self.log_path, "w")  # noqa: SIM115 (closed in wait/stop)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "coordinator.control", self.config.to_json(), self.run_id,
             run_id],
            stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        )
        if self.idle:
            _lowest_priority(self._proc.pid)

    def wait(self, main: RunResult, progress: RunProgress | None = None) -> RunResult:
        """The control's result: wait for the child, or run the control here now.

        Raises ``RuntimeError`` (with the log's tail) when the child failed;
        the control run stays in the store and ``duo run --resume`` goes on."""
        if self._proc is None:
            return start_run(self.config, run_id=self.run_id, reuse_from=main.run_id,
                             progress=progress)
        try:
            rc = self._proc.wait()
        except BaseException:  # Ctrl-C while waiting: the child stops too (resumable)
            self.stop()
            raise
        self._log.close()
        if rc != 0:
            tail = self.log_path.read_text()[-2000:]
            raise RuntimeError(
                f"the control run {self.run_id} exited with {rc}; its log "
                f"{self.log_path} ends:\n{tail}"
            )
        from coordinator.read_api import run_progress

        p = run_progress(main.store_path.parent, self.run_id)
        return RunResult(self.run_id, main.store_path, run_folder(main.store_path.parent,
                         self.run_id), p.best_y, p.evals_done, p.evals_failed)

    def stop(self) -> None:
        """Terminate a running child (the main run failed); it stays resumable."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self._proc.kill()
        if self._log is not None:
            self._log.close()


def main(argv: list[str]) -> int:
    config_json, run_id, donor = argv
    config = RunConfig.from_json(config_json)
    result = start_run(config, run_id=run_id, reuse_from=donor,
                       progress=RunProgress(config.budget.total_evals, quiet=True))
    print(f"control run {result.run_id}: {result.evaluations} evaluations, best y {result.best_y}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
