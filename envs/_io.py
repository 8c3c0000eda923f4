"""Atomic file writes, shared by every layer (checkpoints, exports, reports, benchmarks, videos).

A file written here is either its old self or the complete new contents, never half of either:
the bytes go to a temporary file with a unique name in the target's own folder (so the rename
stays within one file system, where ``os.replace`` is atomic), are flushed and fsynced, and only
then renamed over the target; the folder is fsynced too where the OS allows, so that the rename
itself survives a crash. Any error removes the temporary file and leaves the target untouched.

Unique temporary names (``mkstemp``) matter: with one fixed name, two writers of the same path
truncate each other's temporary file and one of them may rename a mix of both into place.

This module is the base layer: it imports nothing from the rest of combrl and does nothing at
import time.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_path", "atomic_write"]

_NEW_FILE_MODE = 0o644
"""Permissions of a new file: mkstemp makes it 0600, but what we write is meant to be read by
others as a plainly created file would be (the umask cannot be read without changing it, which
would race with other threads creating files)."""


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable; a no-op where folders cannot be opened or fsynced
    (Windows, some network file systems)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _mode_for(path: Path) -> int:
    """A replaced file keeps its permissions; a new one gets the usual 0644."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        return _NEW_FILE_MODE


@contextmanager
def _replacing(path: Path, suffix: str, *, fsync_by_name: bool) -> Iterator[Path]:
    """The temporary file's life: made beside ``path``, renamed over it on success, removed on
    any error. ``fsync_by_name``: fsync it here, for writers whose handle we never saw."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # The ".{name}.tmp-" prefix keeps temporaries hidden and recognisable beside their target.
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, _mode_for(path))
        yield tmp
        if fsync_by_name:
            # The bytes must be on disk before the rename makes them current
            # ("r+b": Windows only fsyncs writable handles).
            with open(tmp, "r+b") as handle:
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(path.parent)


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str = "") -> Iterator[Path]:
    """A fresh temporary path beside ``path``: write it by name, and on a clean exit it replaces
    ``path`` atomically; on an exception it is removed and ``path`` is left as it was.

    For writers that want a file name rather than a handle (ffmpeg, ``savefig``). ``suffix`` ends
    the temporary name, for tools that pick a format from the extension (``".mp4"``). The file
    exists (empty) when the block starts; the writer may overwrite or truncate it.
    """
    with _replacing(Path(path), suffix, fsync_by_name=True) as tmp:
        yield tmp


def atomic_write(
    path: str | os.PathLike[str],
    data: str | bytes | Callable[[IO[Any]], object],
    *,
    binary: bool = False,
    encoding: str = "utf-8",
    newline: str | None = None,
) -> Path:
    """Write ``data`` to ``path`` atomically and return ``path`` as a :class:`Path`.

    Args:
        data: the text (written with ``encoding``), the bytes, or a callable ``write(handle)``
            that writes through an open file handle (``torch.save``, ``csv.writer``, ...).
        binary: for a callable, whether its handle is binary; str and bytes choose for themselves.
        encoding, newline: as for :func:`open`, for text; ``newline=""`` leaves line ends alone
            (what ``csv`` wants), ``None`` translates ``"\\n"`` to the platform's line end.

    Missing parent folders are created. On any error (including one raised by ``write``) the
    target keeps its old contents, or stays absent, and no temporary file is left behind.
    """
    if isinstance(data, (bytes, bytearray, memoryview)):
        binary = True
    elif isinstance(data, str):
        binary = False
    elif not callable(data):
        raise TypeError(f"data must be str, bytes or a callable, got {type(data).__name__}")
    path = Path(path)
    with _replacing(path, "", fsync_by_name=False) as tmp:
        text = not binary
        with open(
            tmp, "w" if text else "wb", encoding=encoding if text else None, newline=newline if text else None
        ) as handle:
            if callable(data):
                data(handle)
            else:
                handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    return path
