"""Following a run that is still being written: which steps are whole, and watching run.json.

The run writer (``twin.runlog.RunWriter``) writes a step's arrays, then the records that list
it, each to a temporary file renamed into place; another writer (a copy, a network file
system) may not. A step is shown only once its ``.npz`` reads back whole and valid
(:func:`twin.runfiles.load_step`): a zip archive keeps its directory at the end, so a file
still being written does not open. The first step that is not whole hides the ones listed
after it too, until it is.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path

from twin.runlog import RunData, RunDirError


def step_file_whole(run: RunData, index: int) -> bool:
    """Whether step ``index``'s file is all there and valid (its loader accepts it)."""
    try:
        run.step_arrays(index)
    except RunDirError:
        return False
    return True


def complete_steps(run: RunData, checked: int = 0) -> tuple[RunData, int, bool]:
    """``run`` cut to its steps up to the first whose file is not whole.

    Args:
        run: the run as ``run.json`` lists it.
        checked: how many leading steps were found whole before (not opened again; reset
            when the run lists fewer, i.e. it was started again).

    Returns:
        The run (the same object when every listed step is whole), the number of whole
        leading steps, and whether a listed step is not whole yet.
    """
    steps = run.steps
    if len(steps) < checked:
        checked = 0
    while checked < len(steps) and step_file_whole(run, checked):
        checked += 1
    if checked == len(steps):
        return run, checked, False
    cut = RunData(path=run.path, run={**run.run, "steps": steps[:checked]}, metrics=run.metrics)
    return cut, checked, True


def watch(run_file: Path, interval: float, stop: threading.Event,
          pending: Callable[[], bool], changed: Callable[[], None]) -> None:
    """Calls ``changed`` whenever ``run_file`` changes (its modification time or size), or
    every ``interval`` [s] while ``pending()`` (a listed step was not whole), until ``stop``
    is set."""
    seen: tuple[int, int] | None = None
    while not stop.wait(interval):
        try:
            stat = os.stat(run_file)
        except OSError:
            continue
        stamp = (stat.st_mtime_ns, stat.st_size)
        if stamp != seen or pending():
            seen = stamp
            changed()
