"""Benchmark case records and their files.

A benchmark directory holds one JSON record per (order, method, case) under
``cases/{order}/{method}/{case:04d}.json``; ``results.csv`` holds one row per record.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import Path

from planner.fileio import atomic_write_bytes
from planner.metrics import PackingMetrics

RECORD_FORMAT = 1
"""Version of the case record layout."""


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

    def to_dict(self) -> dict:
        """JSON-ready flat form."""
        data = {}
        for f in fields(self):
            if f.name == "metrics":
                data.update(self.metrics.to_dict())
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
        names = {f.name for f in fields(cls)} - {"metrics"}
        metric_names = {f.name for f in fields(PackingMetrics)}
        values = {k: v for k, v in data.items() if k in names}
        values["plan_times"] = tuple(float(t) for t in values.get("plan_times", ()))
        metrics = PackingMetrics(**{k: v for k, v in data.items() if k in metric_names})
        return cls(metrics=metrics, **values)

    def csv_row(self) -> dict:
        """One CSV row (every field but the per-decision times)."""
        row = self.to_dict()
        row.pop("plan_times")
        return row


def _flat_fields() -> tuple[str, ...]:
    """The keys of :meth:`CaseRecord.to_dict`, in order."""
    names: list[str] = []
    for f in fields(CaseRecord):
        if f.name == "metrics":
            names.extend(m.name for m in fields(PackingMetrics))
        else:
            names.append(f.name)
    return tuple(names)


CSV_FIELDS: tuple[str, ...] = tuple(name for name in _flat_fields() if name != "plan_times")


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


def load_records(out: Path) -> list[CaseRecord]:
    """Reads every case record under ``out/cases``, sorted by order, method and case.

    Raises:
        ValueError: a record file is not valid JSON or misses a field.
    """
    records = []
    for path in sorted((out / "cases").glob("*/*/*.json")):
        try:
            records.append(CaseRecord.from_dict(json.loads(path.read_text())))
        except (json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f"case record '{path}' is unreadable: {exc}") from None
    return records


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
