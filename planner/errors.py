"""Exception hierarchy of the planner.

One root exception, :class:`PlannerError`, with typed subclasses. Every message names the
offending value and, where there is a closed set of valid choices, lists them.
"""

from __future__ import annotations

from collections.abc import Iterable


class PlannerError(Exception):
    """Root of every error raised by :mod:`planner`."""


class InvalidInputError(PlannerError, ValueError):
    """An argument has the wrong shape, type, unit or value (NaN, negative size, ...)."""


class ObjectTooLargeError(InvalidInputError):
    """An object does not fit the container in any of its orientations."""


class UnknownNameError(PlannerError, KeyError):
    """A name (method, object, order setting) is not one of the known ones."""

    def __init__(self, kind: str, name: str, available: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.available = sorted(available)
        super().__init__(
            f"{kind} '{name}' does not exist. Available: {', '.join(self.available)}"
        )

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class InputFileError(InvalidInputError):
    """A file a user hands in (or one a command reads back) is missing, damaged or
    malformed: the one error of every input file loader outside the run directory and the
    real-cell inputs. The message is one line that starts with the file's path.

    Attributes:
        path: the file (or folder) at fault.
        problem: what is wrong with it, without the ``PATH: `` prefix.
    """

    def __init__(self, path: object, problem: str) -> None:
        self.path = path
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{path}: {self.problem}")
