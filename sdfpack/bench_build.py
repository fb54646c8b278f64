"""Which build of the code a benchmark case record came from.

A record's ``build`` is a digest of the sources that decide a case's outcome: the planner,
the object library, the twin, the cell's MJCF scenes and the benchmark's case runners
(:data:`_SOURCES`; not the robot's Menagerie model, which the installed package pins). A
resumed benchmark compares it with the running code's (:func:`stale_records`), so one
results table never mixes two definitions of a method silently. Any edit of those files, a
comment too, changes the digest; ``--stale keep`` keeps older records knowingly.
"""

from __future__ import annotations

import functools
import hashlib
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

from sdfpack.bench_records import CaseRecord

BUILD_DIGEST_CHARS = 12
"""Hex digits of a build digest."""

_REPO = Path(__file__).resolve().parents[1]
_SOURCES = (("planner", "*.py"), ("objectlib", "*.py"), ("twin", "*.py"), ("scenes", "*.xml"),
            ("sdfpack", "bench_t*.py"), ("sdfpack", "objects.py"), ("sdfpack", "twin_setup.py"))
"""The folders (beside ``sdfpack/``) and file patterns a build digest covers."""


@functools.cache
def source_build() -> str:
    """Digest of the running code's planner, object library, twin, scenes and case runners
    (see the module docstring): the first :data:`BUILD_DIGEST_CHARS` hex digits of a SHA-256
    over their relative paths and bytes."""
    digest = hashlib.sha256()
    for folder, pattern in _SOURCES:
        for path in sorted((_REPO / folder).rglob(pattern)):
            digest.update(path.relative_to(_REPO).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:BUILD_DIGEST_CHARS]


def stale_records(records: Iterable[CaseRecord], build: str) -> list[CaseRecord]:
    """The records not made by ``build`` (records without a build, written before builds
    were kept, count as stale)."""
    return [r for r in records if r.build != build]


def describe_records(records: Iterable[CaseRecord]) -> str:
    """A short list of which (order, method) pairs and how many cases ``records`` hold."""
    counts = Counter((record.order, record.method) for record in records)
    parts = [f"{method} {order} x{count}" for (order, method), count in sorted(counts.items())]
    return ", ".join(parts[:4]) + (", ..." if len(parts) > 4 else "")


def build_counts(records: Iterable[CaseRecord]) -> dict[str, int]:
    """How many records each build made (``"unknown"`` for records without one)."""
    return dict(Counter(record.build or "unknown" for record in records))
