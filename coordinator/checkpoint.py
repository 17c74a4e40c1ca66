"""Optimizer checkpoints: atomic files, verified on load.

A checkpoint is ``torch.save`` of ``{"format": 1, "run_id", "iteration",
"phase", "method", "state": optimizer.state_dict()}``. It is written to a
temporary file in the same folder, fsynced and renamed over the final name
(``os.replace`` is atomic on POSIX), so a crash never leaves a half-written
checkpoint under the name the store points to. The store keeps each file's
SHA-256; loading checks it, so a truncated or altered file is refused with a
clear message instead of resuming from garbage.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
from typing import Any

import torch

from coordinator.store import CheckpointRecord, StorageError
from coordinator.store.store import now

FORMAT = 1


class CheckpointError(StorageError):
    """A checkpoint that is missing, corrupt or does not belong where it is used."""


def checkpoint_relpath(run_id: str, iteration: int, phase: str) -> str:
    """Where a checkpoint lives, relative to the store's root folder."""
    return f"{run_id}/checkpoints/it{iteration:04d}-{phase.lower()}.pt"


def save_checkpoint(
    root: Path, run_id: str, iteration: int, phase: str, method: str, state: dict[str, Any]
) -> CheckpointRecord:
    """Write a checkpoint atomically; return the record to store (not yet stored)."""
    rel = checkpoint_relpath(run_id, iteration, phase)
    path = Path(root) / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(
        {
            "format": FORMAT,
            "run_id": run_id,
            "iteration": iteration,
            "phase": phase,
            "method": method,
            "state": state,
        },
        buf,
    )
    data = buf.getvalue()
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return CheckpointRecord(
        run_id=run_id,
        iteration=iteration,
        phase=phase,
        path=rel,
        sha256=hashlib.sha256(data).hexdigest(),
        size_bytes=len(data),
        deleted=False,
        created_at=now(),
    )


def load_checkpoint(root: Path, record: CheckpointRecord) -> dict[str, Any]:
    """Read and verify a checkpoint; return the optimizer's state_dict.

    Raises:
        CheckpointError: missing file, size or SHA-256 mismatch, unreadable, or
            a file that belongs to another run/iteration.
    """
    path = Path(root) / record.path
    where = (
        f"checkpoint {record.path} (run {record.run_id}, iteration {record.iteration}, "
        f"{record.phase})"
    )
    if record.deleted:
        raise CheckpointError(f"{where} was pruned (checkpoint.keep_last); cannot resume from it")
    if not path.is_file():
        raise CheckpointError(
            f"{where} is missing at {path}; nothing was changed. Restore the file "
            "(e.g. from a backup) to resume this run"
        )
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    if len(data) != record.size_bytes or digest != record.sha256:
        raise CheckpointError(
            f"{where} is corrupt: {len(data)} bytes with SHA-256 {digest[:12]}…, the "
            f"store recorded {record.size_bytes} bytes, {record.sha256[:12]}…; "
            "nothing was changed"
        )
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means a bad file
        raise CheckpointError(f"{where} cannot be read: {err}") from err
    if (
        payload.get("format") != FORMAT
        or payload.get("run_id") != record.run_id
        or payload.get("iteration") != record.iteration
        or payload.get("phase") != record.phase
    ):
        raise CheckpointError(
            f"{where} does not match its store record (format/run/iteration/phase)"
        )
    return payload["state"]


def delete_checkpoint_file(root: Path, record: CheckpointRecord) -> None:
    (Path(root) / record.path).unlink(missing_ok=True)
