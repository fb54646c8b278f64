"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> None:
    """Writes a file through a temporary file in the same folder, then renames it.

    Args:
        path: the file to (re)place; its folder is created.
        write: fills the open binary temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically."""
    atomic_write(path, lambda handle: handle.write(data))


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary file beside ``path`` for a writer that wants a file name (a video
    encoder), renamed onto ``path`` when the block ends and removed when it raises.

    The temporary name keeps ``path``'s suffix, so writers that pick a format by it work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def unwritable(path: str | os.PathLike, folder: bool = False) -> tuple[Path, str] | None:
    """Why ``path`` cannot be written (as a file, or as a ``folder``), without creating
    anything: the path at fault and the reason, or None when it can be.

    A missing folder on the way is fine (writers create it); an existing file where a folder
    must be, or a folder one may not write into, is not.
    """
    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            return path, "exists and is not a directory"
        if not folder and path.is_dir():
            return path, "is a directory"
        target = path if folder else path.parent
        if not os.access(target, os.W_OK | os.X_OK):
            return target, "permission denied"
        return None
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        return parent, "is not a directory"
    if not os.access(parent, os.W_OK | os.X_OK):
        return parent, "permission denied"
    return None


def check_writable(path: str | os.PathLike, folder: bool = False) -> None:
    """Raises, creating nothing, when ``path`` cannot be written (:func:`unwritable`).

    Raises:
        InvalidInputError: ``PATH: reason`` of the path at fault.
    """
    from planner.errors import InvalidInputError

    problem = unwritable(path, folder)
    if problem is not None:
        where, reason = problem
        detail = "" if where == Path(path) else f" (cannot write '{path}')"
        raise InvalidInputError(f"{where}: {reason}{detail}")
