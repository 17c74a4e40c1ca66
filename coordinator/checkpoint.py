"""Optimizer checkpoints: atomic files, verified on load.

A checkpoint is ``torch.save`` of ``{"format": 2, "run_id", "iteration",
"phase", "method", "state": optimizer.state_dict()}``. It is written to a
temporary file in the same folder, fsynced and renamed over the final name
(``os.replace`` is atomic on POSIX), so a crash never leaves a half-written
checkpoint under the name the store points to. The store keeps each file's
SHA-256; loading checks it, so a truncated or altered file is refused with a
clear message instead of resuming from garbage.

Checkpoints load with ``torch.load(weights_only=True)``: no pickled code runs
while a file is read. So the state is stored in the types that loader
accepts: numpy arrays become tagged tensors (``{"__ndarray__": tensor}``,
numeric dtypes bit for bit; text arrays as lists of str) and come back as
numpy arrays of the same dtype and shape. Every method's state is plain
data: the library objects of CMA-ES, Multi-CMA-ES (pycma) and AutoQD (ribs)
are written as data trees by :mod:`contract.statetree` (allowlisted classes
rebuilt without running their code, no pickle anywhere in the file), and a
state that still holds a pickled ``blob`` (written by an older version) is
refused, not unpickled.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coordinator.store import CheckpointRecord, StorageError
from coordinator.store.store import now

FORMAT = 2
_NDARRAY = "__ndarray__"
_TEXT = "__text_ndarray__"


def _to_safe(obj: Any) -> Any:
    """The state with every numpy array (and numpy scalar) in a weights-only type."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "US":
            return {_TEXT: [str(v) for v in obj.ravel().tolist()], "shape": list(obj.shape),
                    "dtype": obj.dtype.str}
        if obj.dtype.kind not in "biuf":
            raise CheckpointError(f"checkpoint: cannot store a numpy array of dtype {obj.dtype}")
        return {_NDARRAY: torch.from_numpy(np.ascontiguousarray(obj).copy())}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: _to_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_safe(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_to_safe(v) for v in obj)
    if isinstance(obj, str):
        return str(obj)  # a StrEnum member (a state, a phase) as its plain value
    if obj is None or isinstance(obj, (bool, int, float, bytes, torch.Tensor)):
        return obj
    raise CheckpointError(
        f"checkpoint: a {type(obj).__module__}.{type(obj).__qualname__} cannot be stored "
        "weights-only; an optimizer's state_dict must be plain data, arrays and tensors"
    )


def _from_safe(obj: Any) -> Any:
    """Inverse of :func:`_to_safe`."""
    if isinstance(obj, dict):
        if set(obj) == {_NDARRAY}:
            return obj[_NDARRAY].numpy()
        if _TEXT in obj and set(obj) == {_TEXT, "shape", "dtype"}:
            return np.array(obj[_TEXT], dtype=obj["dtype"]).reshape(obj["shape"])
        return {k: _from_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_from_safe(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_from_safe(v) for v in obj)
    return obj


class CheckpointError(StorageError):
    """A checkpoint that is missing, corrupt or does not belong where it is used."""


class CheckpointWriteError(CheckpointError, OSError):
    """A checkpoint that could not be written: a :class:`~coordinator.store.StorageError`
    (``duo run`` reports it in a line) and still the ``OSError`` it was, with its
    ``errno`` (its ``__cause__`` is the original)."""

    @classmethod
    def of(cls, rel: str, err: OSError) -> CheckpointWriteError:
        out = cls(f"writing checkpoint {rel} failed: {err}")
        out.errno = err.errno  # not strerror nor filename: str() would show those alone
        return out


def checkpoint_relpath(run_id: str, iteration: int, phase: str) -> str:
    """Where a checkpoint lives, relative to the store's root folder."""
    return f"{run_id}/checkpoints/it{iteration:04d}-{phase.lower()}.pt"


def save_checkpoint(
    root: Path, run_id: str, iteration: int, phase: str, method: str, state: dict[str, Any]
) -> CheckpointRecord:
    """Write a checkpoint atomically; return the record to store (not yet stored).

    Raises:
        CheckpointWriteError: the file could not be written (a full disk, a
            lost mount); no temporary file is left, an earlier checkpoint
            under another name is untouched.
    """
    rel = checkpoint_relpath(run_id, iteration, phase)
    path = Path(root) / rel
    buf = io.BytesIO()
    torch.save(
        {
            "format": FORMAT,
            "run_id": str(run_id),
            "iteration": int(iteration),
            "phase": str(phase),
            "method": str(method),
            "state": _to_safe(state),
        },
        buf,
    )
    data = buf.getvalue()
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            # a full disk, a signal: leave no half-written temporary file behind
            tmp.unlink(missing_ok=True)
            raise
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError as err:
        raise CheckpointWriteError.of(rel, err) from err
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
        raise CheckpointError(
            f"{where} is marked deleted (pruned by checkpoint.keep_last, or left out of a "
            "`duo db snapshot` that could not copy it); cannot resume from it"
        )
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
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means a bad file
        raise CheckpointError(
            f"{where} cannot be read as a weights-only checkpoint ({str(err).splitlines()[0]}). "
            "A checkpoint written before format 2 is a full pickle: if you trust the "
            "store, `duo db upgrade-checkpoints RUN_DIR --trust` rewrites it"
        ) from err
    if (
        payload.get("format") != FORMAT
        or payload.get("run_id") != record.run_id
        or payload.get("iteration") != record.iteration
        or payload.get("phase") != record.phase
    ):
        raise CheckpointError(
            f"{where} does not match its store record (format/run/iteration/phase)"
        )
    return _from_safe(payload["state"])


def upgrade_checkpoint(root: Path, record: CheckpointRecord) -> CheckpointRecord | None:
    """Rewrite a format-1 checkpoint (a full pickle) as format 2, in place.

    Unpickles the file, so only for a store you trust. Verifies the recorded
    SHA-256 first. Returns the new record (the caller stores its digest), or
    None when the file is already format 2 or was pruned.
    """
    path = Path(root) / record.path
    if record.deleted or not path.is_file():
        return None
    data = path.read_bytes()
    if hashlib.sha256(data).hexdigest() != record.sha256:
        raise CheckpointError(f"checkpoint {record.path} does not match its recorded SHA-256")
    try:
        torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        return None  # already weights-only
    except Exception:  # noqa: BLE001 - not weights-only: a legacy pickle
        pass
    payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)
    if payload.get("format") != 1:
        raise CheckpointError(f"checkpoint {record.path}: unknown format {payload.get('format')!r}")
    return save_checkpoint(
        root, record.run_id, record.iteration, record.phase, payload["method"], payload["state"]
    )


def delete_checkpoint_file(root: Path, record: CheckpointRecord) -> None:
    (Path(root) / record.path).unlink(missing_ok=True)
