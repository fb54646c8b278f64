"""The run directory: the interface between an episode and everything that looks at it.

Layout (see DESIGN.md)::

    run.json          config, versions, sequence, objects, per-step records, status
    steps/NNNN.npz    arrays of step NNNN: heightmap before/after, TSDF, cost maps
    metrics.json      metrics of the episode so far

Every file is written atomically (temporary file + rename), step by step, so a crashed run
keeps each finished step. No pickle anywhere: arrays go to ``.npz`` and are read back with
``allow_pickle=False``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.fileio import atomic_write, atomic_write_bytes

RUN_FORMAT = "sdfpack-run"
RUN_FORMAT_VERSION = 1


class RunDirError(Exception):
    """A run directory is missing, truncated, or of an unknown format."""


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


class RunWriter:
    """Writes a run directory step by step."""

    def __init__(self, run_dir: str | os.PathLike, meta: Mapping[str, Any]) -> None:
        """Starts a run: creates the folder and writes ``run.json`` with no steps yet.

        Args:
            run_dir: folder of the run (created; an existing finished run is replaced).
            meta: JSON-ready config, versions, sequence and object records.
        """
        self.path = Path(run_dir)
        self.path.mkdir(parents=True, exist_ok=True)
        for stale in (self.path / "steps").glob("*.npz"):
            stale.unlink()
        self._run = {
            "format": RUN_FORMAT,
            "version": RUN_FORMAT_VERSION,
            **meta,
            "status": "running",
            "steps": [],
        }
        atomic_write_json(self.path / "run.json", self._run)

    @classmethod
    def resume(cls, run_dir: str | os.PathLike) -> RunWriter:
        """Reopens an unfinished run to append steps; a step file its ``run.json`` does not
        list yet (a crash between the two writes) is removed.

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
        for index in range(done):
            data.step_arrays(index)  # every listed step must be readable
        for stale in (writer.path / "steps").glob("*.npz"):
            if not stale.stem.isdigit() or int(stale.stem) >= done:
                stale.unlink()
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
        atomic_write_npz(self.path / "steps" / f"{index:04d}.npz", arrays)
        atomic_write_bytes(self.path / "run.json", run_bytes)
        atomic_write_bytes(self.path / "metrics.json", metrics_bytes)
        self._run["steps"] = steps

    def finish(self, metrics: Mapping[str, Any]) -> None:
        """Marks the run finished and writes the final metrics."""
        atomic_write_json(self.path / "metrics.json", dict(metrics))
        self._run["status"] = "finished"
        atomic_write_json(self.path / "run.json", self._run)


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

    def step_arrays(self, index: int) -> dict[str, np.ndarray]:
        """Arrays of step ``index`` (never unpickled)."""
        file = self.path / "steps" / f"{index:04d}.npz"
        if not file.is_file():
            raise RunDirError(f"run '{self.path}': step file {file.name} is missing")
        try:
            with np.load(file, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise RunDirError(
                f"run '{self.path}': step file {file.name} is unreadable: {exc}"
            ) from None


def read_run(run_dir: str | os.PathLike) -> RunData:
    """Reads a run directory, checking its format.

    Raises:
        RunDirError: missing folder or run.json, unreadable JSON, unknown format or version.
    """
    path = Path(run_dir)
    run_file = path / "run.json"
    if not run_file.is_file():
        raise RunDirError(f"'{path}' is not a run directory: run.json is missing")
    try:
        run = json.loads(run_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunDirError(f"run '{path}': run.json is unreadable: {exc}") from None
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT:
        raise RunDirError(f"run '{path}': run.json is not an sdfpack run")
    if run.get("version") != RUN_FORMAT_VERSION:
        raise RunDirError(
            f"run '{path}' has format version {run.get('version')}; this sdfpack reads "
            f"version {RUN_FORMAT_VERSION}"
        )
    metrics_file = path / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else {}
    return RunData(path=path, run=run, metrics=metrics)
