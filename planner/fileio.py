"""Atomic file writes: a reader sees the old file or the new one, never half of one.

A writer killed mid-write (SIGKILL, power loss) leaves only its temporary file, a hidden
``.NAME.PID-XXXXXXXX.tmp`` (``.STEM.PID-XXXXXXXX.SUFFIX`` for :func:`atomic_path`) beside the
target; :func:`remove_stale_temporaries` clears those of processes that are gone.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

WRITE_FAULT_ENV = "SDFPACK_WRITE_FAULT"
"""Fault injection for the tests of a full disk: ``ENOSPC:SUFFIX`` makes every atomic write
whose target path ends with SUFFIX (``steps/0002.npz``, ``run.json``) fail with ENOSPC after
its temporary file was filled, as a disk filling up mid-write does. Off when unset (one
environment lookup per write)."""

_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)-[A-Za-z0-9_]{8}(?P<suffix>\.[^.]+)$")


def _no_space(path: Path, detail: str | None = None) -> OSError:
    text = os.strerror(errno.ENOSPC) + (f" ({detail})" if detail else "")
    return OSError(errno.ENOSPC, text, str(path))


def _injected_fault(path: Path) -> None:
    """Raises the write fault :data:`WRITE_FAULT_ENV` asks for at ``path``, if any."""
    spec = os.environ.get(WRITE_FAULT_ENV)
    if not spec:
        return
    kind, _, suffix = spec.partition(":")
    if kind == "ENOSPC" and suffix and path.as_posix().endswith(suffix):
        raise _no_space(path, f"injected by {WRITE_FAULT_ENV}")


def check_free_space(path: str | os.PathLike, size: int) -> None:
    """Raises ENOSPC, writing nothing, when ``path``'s folder has less than ``size`` bytes
    free for this user (:func:`shutil.disk_usage`).

    Raises:
        OSError: errno ENOSPC, naming ``path``, the size and the free space.
    """
    path = Path(path)
    free = shutil.disk_usage(path.parent).free
    if size > free:
        raise _no_space(path, f"{_mb(size)} to write, {_mb(free)} free")


def _mb(size: int) -> str:
    return f"{size / 1e6:.1f} MB" if size >= 100_000 else f"{size} bytes"


def file_mode() -> int:
    """The permission bits a newly created file gets here (``0o666`` less the umask, read
    from ``/proc`` without changing it; 0o644 where that cannot be read). Temporary files
    start private (0o600), so a writer sets these before renaming one into place."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o644


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None],
                 size: int | None = None) -> None:
    """Writes a file through a temporary file in the same folder, then renames it.

    Args:
        path: the file to (re)place; its folder is created.
        write: fills the open binary temporary file.
        size: the bytes ``write`` writes, when known: a disk with less free space fails
            before anything is written (:func:`check_free_space`).

    Raises:
        OSError: the write failed (ENOSPC: the disk is full); the target is as it was and
            no temporary file is left.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if size is not None:
        check_free_space(path, size)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}-",
                               suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            _injected_fault(path)
            os.fsync(handle.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically (failing early when the disk lacks the room)."""
    atomic_write(path, lambda handle: handle.write(data), size=len(data))


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Removes the temporary files atomic writers left in ``folder`` when they were killed
    (their process no longer runs); a live writer's temporary stays.

    Returns:
        The files removed.
    """
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for path in folder.iterdir():
        match = _TEMPORARY.match(path.name)
        if match is None or not path.is_file() or _alive(int(match["pid"])):
            continue
        path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (on this machine)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary file beside ``path`` for a writer that wants a file name (a video
    encoder), renamed onto ``path`` when the block ends and removed when it raises.

    The temporary name keeps ``path``'s suffix, so writers that pick a format by it work.
    Stale ones of killed writers are removed first (:func:`remove_stale_temporaries`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.{os.getpid()}-",
                               suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, file_mode())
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
