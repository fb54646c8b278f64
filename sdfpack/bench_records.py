"""Benchmark case records and their files.

A benchmark directory holds one JSON record per (order, method, case) under
``cases/{order}/{method}/{case:04d}.json``; ``results.csv`` holds one row per record.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import Path

from planner.errors import InputFileError
from planner.fileio import atomic_write_bytes
from planner.inputfiles import read_json, shown
from planner.metrics import PackingMetrics
from planner.packer import ORDERS
from sdfpack.bench_args import METHODS, MODES
from sdfpack.bench_files import MAX_BENCH_JSON_BYTES, check_fields

RECORD_FORMAT = 1
"""Version of the case record layout (twin records add ``mode`` and ``twin``)."""

_TWIN_SERIES = ("drifts", "tilts", "step_volumes", "lying")
"""Per-placement or per-step lists of :class:`TwinMetrics` (kept out of the CSV)."""
_FLAG_SERIES = ("lying",)
"""Of :data:`_TWIN_SERIES`, the lists of booleans."""
_ADDED_LATER = {"tilt_p95": math.nan, "failed_picks": 0, "unreachable": 0, "wall_hits": 0}
"""Values of the :class:`TwinMetrics` fields that records of the same format written before
them lack (read as unknown/none)."""


@dataclass(frozen=True)
class TwinMetrics:
    """What the twin adds to a physics or robot case record (SI units).

    Attributes:
        placements: placements executed in the twin.
        realised: those that came to rest within 1 cm and 5 deg of the executed pose.
        realised_share: ``realised / placements`` (NaN without placements).
        lost: executed placements that left the container or went unstable.
        set_aside: objects not executed because every rehearsal of them missed.
        left_at_end: placed objects that were outside the container at the end.
        drift_median, drift_p95, drift_max: position drift of the executed placements [m].
        tilt_p95: 95th percentile of their tilt [rad].
        failed_picks: robot mode: picks that failed (the object was not lifted).
        unreachable: robot mode: placements the arm reached no candidate pose of, or
            dropped in transit.
        wall_hits: robot mode: placements during which the arm or the tool touched a wall.
        time_plan, time_scan, time_settle, time_rehearse, time_other: seconds of the case in
            planning, scanning (rendering or the exact heightmap), settling the executed
            placements, rehearsing candidates, and the rest of execution (nudges, the arm).
        time_per_decision: episode seconds per decision.
        episode_time: seconds of the episode (without building the cell).
        cell_build_time: seconds this case spent building or growing the worker's cell.
        drifts: position drift of every executed placement [m].
        tilts: tilt of every executed placement [rad].
        step_volumes: volume of the objects in the container after every decision [m^3].
        lying: whether every executed placement laid its object down (a resting pose other
            than upright; empty in records written before it was kept).
    """

    placements: int
    realised: int
    realised_share: float
    lost: int
    set_aside: int
    left_at_end: int
    drift_median: float
    drift_p95: float
    drift_max: float
    tilt_p95: float
    failed_picks: int
    unreachable: int
    wall_hits: int
    time_plan: float
    time_scan: float
    time_settle: float
    time_rehearse: float
    time_other: float
    time_per_decision: float
    episode_time: float
    cell_build_time: float
    drifts: tuple[float, ...] = ()
    tilts: tuple[float, ...] = ()
    step_volumes: tuple[float, ...] = ()
    lying: tuple[bool, ...] = ()

    def to_dict(self) -> dict:
        """JSON-ready form (NaN stays NaN: Python's JSON writes and reads it)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in _TWIN_SERIES:
            data[name] = list(data[name])
        return data

    @classmethod
    def from_dict(cls, data: dict) -> TwinMetrics:
        """From :meth:`to_dict`'s form, ignoring unknown keys.

        Raises:
            TypeError: a field is missing.
        """
        names = {f.name for f in fields(cls)}
        values = {**_ADDED_LATER, **{k: v for k, v in data.items() if k in names}}
        for name in _TWIN_SERIES:
            kind = bool if name in _FLAG_SERIES else float
            values[name] = tuple(kind(v) for v in values.get(name, ()))
        return cls(**values)


TWIN_CSV_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(TwinMetrics)
                                         if f.name not in _TWIN_SERIES)


@dataclass(frozen=True)
class CaseRecord:
    """Outcome of one benchmark case (SI units).

    The JSON form and the CSV row are flat: the metrics' fields stand in the place of
    ``metrics``, between ``objects`` and ``wall_time``.

    Attributes:
        method: method name (a heuristic or ``genetic_dblf``).
        order: buffer setting (fixed, decreasing, controllable).
        buffer: buffer size K.
        case: index of the sequence.
        objects: number of objects in the sequence.
        metrics: the episode's packing metrics (volume, compactness, planning times...).
        wall_time: wall-clock time of the whole episode in [s].
        plan_times: planning time of every decision in [s].
        format: record layout version.
        mode: ``geometric``, ``physics`` or ``robot``.
        twin: the twin's figures (physics and robot modes), else None; in the JSON form
            under ``twin``, in the CSV flat after the rest.
        build: digest of the code that ran the case (:func:`sdfpack.bench_build.source_build`;
            empty in records written before builds were kept).
    """

    method: str
    order: str
    buffer: int
    case: int
    objects: int
    metrics: PackingMetrics
    wall_time: float
    plan_times: tuple[float, ...]
    format: int = RECORD_FORMAT
    mode: str = "geometric"
    twin: TwinMetrics | None = None
    build: str = ""

    def to_dict(self) -> dict:
        """JSON-ready flat form."""
        data = {}
        for f in fields(self):
            if f.name == "metrics":
                data.update(self.metrics.to_dict())
            elif f.name == "twin":
                if self.twin is not None:
                    data["twin"] = self.twin.to_dict()
            else:
                data[f.name] = getattr(self, f.name)
        data["plan_times"] = list(self.plan_times)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> CaseRecord:
        """Builds a record from its flat JSON form, ignoring unknown keys.

        Raises:
            TypeError: a field is missing.
        """
        names = {f.name for f in fields(cls)} - {"metrics", "twin"}
        metric_names = {f.name for f in fields(PackingMetrics)}
        values = {k: v for k, v in data.items() if k in names}
        values["plan_times"] = tuple(float(t) for t in values.get("plan_times", ()))
        metrics = PackingMetrics(**{k: v for k, v in data.items() if k in metric_names})
        twin = TwinMetrics.from_dict(data["twin"]) if data.get("twin") else None
        return cls(metrics=metrics, twin=twin, **values)

    def csv_row(self) -> dict:
        """One CSV row (every field but the per-decision and per-step lists)."""
        row = self.to_dict()
        row.pop("plan_times")
        twin = row.pop("twin", None)
        if twin is not None:
            row.update({k: twin[k] for k in TWIN_CSV_FIELDS})
        return row


def _flat_fields() -> tuple[str, ...]:
    """The keys of :meth:`CaseRecord.to_dict`, in order."""
    names: list[str] = []
    for f in fields(CaseRecord):
        if f.name == "metrics":
            names.extend(m.name for m in fields(PackingMetrics))
        elif f.name != "twin":
            names.append(f.name)
    return tuple(names)


CSV_FIELDS: tuple[str, ...] = (*(name for name in _flat_fields() if name != "plan_times"),
                               *TWIN_CSV_FIELDS)


def record_path(out: Path, order: str, method: str, case: int) -> Path:
    """Where the record of one case lives."""
    return out / "cases" / order / method / f"{case:04d}.json"


def write_atomic(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file and a rename."""
    atomic_write_bytes(path, text.encode())


def write_record(out: Path, record: CaseRecord) -> Path:
    """Writes one case record atomically and returns its path."""
    path = record_path(out, record.order, record.method, record.case)
    write_atomic(path, json.dumps(record.to_dict(), indent=1))
    return path


def load_record(path: Path) -> CaseRecord:
    """One case record file, checked: field types, counts and numbers in range, order,
    method and case those of its path, a known mode and format.

    Raises:
        InputFileError: a missing, damaged or malformed record (``PATH: problem``).
    """
    path = Path(path)
    data = read_json(path, MAX_BENCH_JSON_BYTES, allow_nan=True)
    check_fields(path, data, CaseRecord, skip=("metrics", "twin"))
    check_fields(path, data, PackingMetrics)
    if data.get("twin") is not None:
        check_fields(path, data["twin"], TwinMetrics, "twin.", optional=tuple(_ADDED_LATER))
    expected = {"order": path.parent.parent.name, "method": path.parent.name,
                "case": int(path.stem) if path.stem.isdigit() else None}
    for key, value in expected.items():
        if data[key] != value:
            raise InputFileError(path, f"{key}: {shown(data[key])}, but the record's path "
                                       f"says {shown(value)}")
    choices = {"order": ORDERS, "method": METHODS, "mode": MODES}
    for key, allowed in choices.items():
        if key in data and data[key] not in allowed:
            raise InputFileError(path, f"{key}: {shown(data[key])} is not one of "
                                       f"{', '.join(allowed)}")
    if data.get("format", RECORD_FORMAT) != RECORD_FORMAT:
        raise InputFileError(path, f"format: {shown(data['format'])}; this sdfpack reads "
                                   f"case records of format {RECORD_FORMAT}")
    if data["buffer"] < 1:
        raise InputFileError(path, f"buffer: must be at least 1, got {data['buffer']}")
    return CaseRecord.from_dict(data)


def load_records(out: Path) -> list[CaseRecord]:
    """Reads every case record under ``out/cases``, sorted by order, method and case.

    Raises:
        InputFileError: a record file is missing, damaged or malformed (:func:`load_record`);
            it is an :class:`planner.errors.InvalidInputError`, so a ``ValueError`` too.
    """
    return [load_record(path) for path in sorted((Path(out) / "cases").glob("*/*/*.json"))]


def write_csv(out: Path, records: Iterable[CaseRecord]) -> Path:
    """Writes ``out/results.csv`` (one row per case) atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for record in records:
        writer.writerow(record.csv_row())
    path = out / "results.csv"
    write_atomic(path, buffer.getvalue())
    return path
