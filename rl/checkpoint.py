"""Checkpoints: written atomically, read back only if they are ours, of the right task and preset.

A checkpoint is one ``torch.save`` file holding plain data only (tensors, lists, numbers,
strings), so it loads with ``weights_only=True``: nothing in it can run code. It is written with
:func:`envs._io.atomic_write` (a temporary file in the same folder, fsynced, renamed over the old
one), so a process killed mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from combrl.envs._io import atomic_write

__all__ = ["FORMAT", "CheckpointError", "load_checkpoint", "load_weights", "save_checkpoint"]

FORMAT = "combrl-checkpoint"
VERSION = 2
"""2: the file carries the SHA-256 of its content (:func:`content_digest`), checked on load."""
READS = (1, 2)
"""Versions this combrl loads (1: the same content, without a digest)."""


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, foreign, or for another task or preset."""


def to_plain(value: Any) -> Any:
    """numpy arrays -> tensors (recursively), so that the file loads with weights_only=True."""
    if isinstance(value, np.ndarray):
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(value)), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    return value


def from_plain(value: Any) -> Any:
    """The inverse of :func:`to_plain`."""
    if isinstance(value, dict):
        if "__ndarray__" in value:
            return value["__ndarray__"].numpy().astype(value["dtype"], copy=True)
        return {k: from_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_plain(v) for v in value]
    return value


def content_digest(value: Any) -> str:
    """SHA-256 of a checkpoint's content (keys, numbers, strings and every tensor's dtype, shape
    and bytes), independent of how torch lays the file out. torch does not check its zip's CRCs,
    so a damaged tensor would otherwise load and run."""
    digest = hashlib.sha256()

    def feed(item: Any) -> None:
        if isinstance(item, dict):
            digest.update(b"{%d" % len(item))
            for key in sorted(item, key=str):
                feed(str(key))
                feed(item[key])
        elif isinstance(item, list | tuple):
            digest.update(b"[%d" % len(item))
            for element in item:
                feed(element)
        elif isinstance(item, torch.Tensor):
            flat = item.detach().contiguous().cpu().reshape(-1)
            digest.update(f"T{item.dtype}{tuple(item.shape)}".encode())
            digest.update(flat.view(torch.uint8).numpy().tobytes() if flat.numel() else b"")
        else:
            digest.update(f"{type(item).__name__}:{item!r}".encode())

    feed(value)
    return digest.hexdigest()


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` (plus the format marker and its content digest) to ``path`` atomically."""
    data = {"format": FORMAT, "version": VERSION, **to_plain(payload)}
    data["sha256"] = content_digest(data)
    return atomic_write(path, lambda handle: torch.save(data, handle), binary=True)


def load_checkpoint(path: str | Path, *, task: str | None = None, preset: str | None = None) -> dict:
    """Read a checkpoint; with ``task``/``preset`` given, refuse one written for others."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for damaged or foreign files
        raise CheckpointError(f"{path} is not a readable checkpoint ({type(error).__name__}: {error})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a combrl checkpoint (no '{FORMAT}' marker)")
    if data.get("version") not in READS:
        raise CheckpointError(f"{path} has checkpoint version {data.get('version')}, this combrl reads {READS}")
    if data["version"] >= 2:  # version 1 files were written before the digest
        recorded = data.pop("sha256", None)
        if recorded != content_digest(data):
            raise CheckpointError(
                f"{path} is damaged: its content does not match the SHA-256 recorded when it was written"
                + ("" if recorded else " (none was recorded)")
            )
    if task is not None and data.get("task") != task:
        raise CheckpointError(f"{path} was trained on {data.get('task')}, not {task}")
    if preset is not None and data.get("preset") != preset:
        raise CheckpointError(f"{path} was trained with preset {data.get('preset')!r}, not {preset!r}")
    return from_plain(data)


def load_weights(module: torch.nn.Module, weights: dict, path: str | Path, what: str = "policy") -> None:
    """``module.load_state_dict(weights)``, a mismatch reported as a one-line CheckpointError."""
    try:
        module.load_state_dict(weights)
    except RuntimeError as error:
        lines = str(error).splitlines()
        detail = (lines[1] if len(lines) > 1 else lines[0]).strip()
        detail = detail if len(detail) <= 160 else detail[:157] + "..."
        raise CheckpointError(
            f"{path}: its {what} weights do not fit the {what} network that combrl builds from its "
            f"configuration ({detail}); it was written by another version of combrl"
        ) from None
