"""The run directory: the interface between an episode and everything that looks at it.

Layout (see DESIGN.md)::

    run.json          config, versions, sequence, objects, per-step records, status
    steps/NNNN.npz    arrays of step NNNN: heightmap before/after, TSDF, cost maps
    trajectory.npz    time [T] and qpos [T, nq] of every body (physics and robot runs)
    metrics.json      metrics of the episode so far

Every file is written atomically (temporary file + rename), step by step, so a crashed run
keeps each finished step. No pickle anywhere: arrays go to ``.npz``. Every file is read back
through its validating loader in :mod:`twin.runfiles`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.container import ContainerSpec
from planner.fileio import (
    atomic_write,
    atomic_write_bytes,
    remove_stale_temporaries,
    unwritable,
)
from twin.runfiles import (
    RUN_FORMAT,
    RUN_FORMAT_VERSION,
    RunDirError,
    RunFileError,
    Trajectory,
    load_metrics,
    load_run_json,
    load_step,
    load_trajectory_file,
)

__all__ = ["RUN_FORMAT", "RUN_FORMAT_VERSION", "RunData", "RunDirError", "RunFileError",
           "RunWriter", "atomic_write_json", "atomic_write_npz", "check_run_target",
           "read_run"]


def _encode(payload: Any) -> bytes:
    """JSON bytes; NaN and inf raise ValueError (they are not JSON)."""
    return json.dumps(payload, indent=1, allow_nan=False).encode()


def atomic_write_json(path: Path, payload: Any) -> None:
    """Writes JSON atomically (NaN and inf are not allowed: they are not JSON)."""
    atomic_write_bytes(path, _encode(payload))


def atomic_write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Writes a compressed ``.npz`` atomically."""
    atomic_write(path, lambda handle: np.savez_compressed(
        handle, **{k: np.asarray(v) for k, v in arrays.items()}))


def check_run_target(run_dir: str | os.PathLike) -> None:
    """Checks, creating nothing, that ``run_dir`` can be (or is) a run directory.

    Raises:
        RunFileError: a file stands where the folder or one of its parents must be, or it
            cannot be written.
    """
    problem = unwritable(run_dir, folder=True)
    if problem is not None:
        raise RunFileError(problem[0], f"{problem[1]}: cannot write the run directory "
                                       f"'{run_dir}' there")


class RunWriter:
    """Writes a run directory step by step; a file it cannot write raises
    :class:`RunFileError` naming it."""

    def __init__(self, run_dir: str | os.PathLike, meta: Mapping[str, Any]) -> None:
        """Starts a run: creates the folder and writes ``run.json`` with no steps yet.

        Args:
            run_dir: folder of the run (created; an existing finished run is replaced).
            meta: JSON-ready config, versions, sequence and object records.
        """
        self.path = Path(run_dir)
        check_run_target(self.path)
        self._run = {
            "format": RUN_FORMAT,
            "version": RUN_FORMAT_VERSION,
            **meta,
            "status": "running",
            "steps": [],
        }
        with _writing(self.path):
            self.path.mkdir(parents=True, exist_ok=True)
            for stale in (self.path / "steps").glob("*.npz"):
                stale.unlink()
            _remove_temporaries(self.path)
            atomic_write_json(self.path / "run.json", self._run)

    @classmethod
    def resume(cls, run_dir: str | os.PathLike) -> RunWriter:
        """Reopens an unfinished run to append steps; a step file its ``run.json`` does not
        list yet (a crash between the two writes) is removed, and so are the temporary files
        of a killed writer.

        Raises:
            RunDirError: not a run directory, or the run already finished.
        """
        data = read_run(run_dir)
        if data.run.get("status") == "finished":
            raise RunDirError(f"run '{data.path}' already finished: nothing to resume")
        writer = cls.__new__(cls)
        writer.path = data.path
        writer._run = data.run
        done = len(data.steps)
        data.check_steps()
        for stale in (writer.path / "steps").glob("*.npz"):
            if not stale.stem.isdigit() or int(stale.stem) >= done:
                stale.unlink()
        _remove_temporaries(writer.path)
        return writer

    @property
    def steps(self) -> list[dict]:
        """The step records written so far."""
        return list(self._run["steps"])

    def write_step(self, record: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   metrics: Mapping[str, Any]) -> None:
        """Appends one step: its arrays first, then the records that point at them.

        Both JSON documents are encoded before anything is written, so a record that cannot
        be stored (NaN, a non-JSON type) leaves the run directory as it was.
        """
        index = len(self._run["steps"])
        steps = [*self._run["steps"], {"index": index, **record}]
        run_bytes = _encode({**self._run, "steps": steps})
        metrics_bytes = _encode(dict(metrics))
        with _writing(self.path):
            atomic_write_npz(self.path / "steps" / f"{index:04d}.npz", arrays)
            atomic_write_bytes(self.path / "run.json", run_bytes)
            atomic_write_bytes(self.path / "metrics.json", metrics_bytes)
        self._run["steps"] = steps

    def finish(self, metrics: Mapping[str, Any]) -> None:
        """Marks the run finished and writes the final metrics."""
        finished = {**self._run, "status": "finished"}
        run_bytes, metrics_bytes = _encode(finished), _encode(dict(metrics))
        with _writing(self.path):
            atomic_write_bytes(self.path / "metrics.json", metrics_bytes)
            atomic_write_bytes(self.path / "run.json", run_bytes)
        self._run = finished


def _remove_temporaries(run_dir: Path) -> None:
    """Clears what a killed writer left half-written in a run directory."""
    remove_stale_temporaries(run_dir)
    remove_stale_temporaries(run_dir / "steps")


@contextmanager
def _writing(path: Path) -> Iterator[None]:
    """Turns an OSError of a write into :class:`RunFileError` naming the file."""
    try:
        yield
    except OSError as exc:
        where = Path(exc.filename) if exc.filename else path
        raise RunFileError(where, f"cannot write: {exc.strerror or exc}") from None


@dataclass(frozen=True)
class RunData:
    """A run directory read back."""

    path: Path
    run: dict
    metrics: dict

    @property
    def steps(self) -> list[dict]:
        """Per-step records."""
        return self.run["steps"]

    @property
    def container(self) -> ContainerSpec:
        """The run's container (validated with ``run.json``)."""
        return ContainerSpec(**self.run["container"])

    def step_file(self, index: int) -> Path:
        """Path of step ``index``'s file."""
        return self.path / "steps" / f"{index:04d}.npz"

    def step_arrays(self, index: int,
                    keys: Collection[str] | None = None) -> dict[str, np.ndarray]:
        """Arrays of step ``index`` (:func:`twin.runfiles.load_step`; only ``keys`` if given).

        Raises:
            RunFileError: the step file is missing, damaged or malformed.
        """
        return load_step(self.step_file(index), self.container, keys)

    def check_steps(self) -> None:
        """Loads every listed step file once (a run to continue must have them all whole).

        Raises:
            RunFileError: the first missing, damaged or malformed step file.
        """
        for index in range(len(self.steps)):
            self.step_arrays(index)

    def trajectory(self) -> Trajectory:
        """``trajectory.npz`` (:func:`twin.runfiles.load_trajectory_file`).

        Raises:
            RunFileError: the file is missing, damaged or malformed.
        """
        return load_trajectory_file(self.path / "trajectory.npz")


def read_run(run_dir: str | os.PathLike) -> RunData:
    """Reads a run directory's ``run.json`` and ``metrics.json`` (none yet: no metrics).

    Raises:
        RunFileError: no run directory, or a missing, damaged or malformed file.
    """
    path = Path(run_dir)
    run_file = path / "run.json"
    if not run_file.is_file():
        raise RunFileError(run_file, f"no such file: '{path}' is not a run directory "
                                     f"(run.json is missing)")
    run = load_run_json(run_file)
    metrics_file = path / "metrics.json"
    metrics = load_metrics(metrics_file) if metrics_file.exists() else {}
    return RunData(path=path, run=run, metrics=metrics)
