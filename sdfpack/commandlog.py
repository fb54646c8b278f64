"""``log.txt`` of the long-running commands: what was run, its milestones and why it failed.

``sdfpack pack``, ``bench``, ``record`` and ``rehearse`` append to ``log.txt`` in their run,
bench or output directory (never truncating it: a ``--resume`` or rerun adds to the same
file), through Python's :mod:`logging`: a handler on the ``sdfpack`` logger attached for one
command (:func:`command_log`) and detached after it, so nothing leaks between commands or
tests. Modules log with ``logging.getLogger(__name__)`` (``sdfpack.bench_run``, ...).

A command that fails before its directory exists (a bad option, a refused input) writes no
directory just for its log: the handler keeps the records in memory until the directory is
the command's own (``owned``: it holds the command's ``run.json``, ``config.json`` or
``plan.json``) and drops them if it never becomes so; the one-line error is on stderr.
"""

from __future__ import annotations

import logging
import os
import platform
import shlex
import socket
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path
from typing import TextIO

LOG_FILE = "log.txt"
"""Name of the log in a command's directory."""

LOGGER = "sdfpack"
"""The logger every command module logs under."""

MAX_BUFFERED = 10_000
"""Most records kept while the directory does not exist yet."""

_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


class FolderLogHandler(logging.Handler):
    """Appends records to ``FOLDER/log.txt`` once ``owned(FOLDER)`` holds, buffered before.

    Args:
        folder: the command's directory.
        owned: whether ``folder`` is (now) the command's own directory.
    """

    def __init__(self, folder: Path, owned: Callable[[Path], bool]) -> None:
        super().__init__(logging.INFO)
        self.folder = Path(folder)
        self.owned = owned
        self._pending: list[str] = []
        self._file: TextIO | None = None
        self._broken = False
        self.setFormatter(logging.Formatter(_FORMAT))

    @property
    def path(self) -> Path:
        """The log file."""
        return self.folder / LOG_FILE

    def _open(self) -> None:
        if self._file is not None or self._broken:
            return
        try:
            if not self.owned(self.folder):
                return
            self._file = self.path.open("a", encoding="utf-8")
            for text in self._pending:
                self._file.write(text + "\n")
            self._file.flush()
        except OSError:  # an unwritable folder: the log is lost, the command goes on
            self._broken = True
            self._file = None
        self._pending = []

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = self.format(record)
            self._open()
            if self._file is not None:
                self._file.write(text + "\n")
                self._file.flush()
            elif not self._broken and len(self._pending) < MAX_BUFFERED:
                self._pending.append(text)
        except Exception:  # never fail a command over its log
            self._broken = True

    def close(self) -> None:
        """Writes what is still buffered (if the folder is now the command's) and closes."""
        self.acquire()
        try:
            self._open()
            if self._file is not None:
                self._file.close()
                self._file = None
            self._pending = []
        finally:
            self.release()
            super().close()


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def versions() -> dict[str, str]:
    """Versions of Python and the packages a run depends on (without importing them)."""
    found = {"sdfpack": _version("sdfpack"), "python": platform.python_version()}
    for package in ("numpy", "torch", "mujoco", "trimesh", "ray"):
        found[package] = _version(package)
    return found


@contextmanager
def command_log(folder: str | os.PathLike, owned: Callable[[Path], bool], command: str,
                argv: Sequence[str] | None = None) -> Iterator[logging.Logger]:
    """Attaches a :class:`FolderLogHandler` to the ``sdfpack`` logger for one command and
    logs what is run: the command line, versions, host, working directory.

    Args:
        folder: the command's directory (``log.txt`` goes there).
        owned: whether the folder is the command's own (see the module docstring).
        command: the sub-command (``pack``, ``bench``, ...).
        argv: its arguments (default: ``sys.argv[1:]``).

    Yields:
        The ``sdfpack`` logger.
    """
    logger = logging.getLogger(LOGGER)
    handler = FolderLogHandler(Path(folder), owned)
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        args = list(sys.argv[1:] if argv is None else argv)
        logger.info("run: sdfpack %s", shlex.join(args) if args else command)
        logger.info("versions: %s", ", ".join(f"{k} {v}" for k, v in versions().items()))
        logger.info("host %s, pid %d, cwd %s", socket.gethostname(), os.getpid(), Path.cwd())
        yield logger
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        handler.close()
