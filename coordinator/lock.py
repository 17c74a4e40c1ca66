"""One coordinator per run: an advisory ``flock`` on ``<run>/coordinator.lock``.

The kernel drops the lock when its holder dies (even by SIGKILL), so a crashed
run can be resumed at once, while a second ``duo run --resume`` of a run that
is still going is refused instead of becoming a second writer.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from coordinator.store import StorageError


class RunLock:
    def __init__(self, run_folder: Path) -> None:
        self.path = Path(run_folder) / "coordinator.lock"
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise StorageError(
                f"run folder {self.path.parent} is in use by another coordinator "
                f"(pid {holder}); wait for it or stop it first"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
