"""Setup of a ``sdfpack bench`` output directory: the sequences, ``config.json``, the checks
that a resumed run keeps the same protocol, and the tasks still to run."""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Collection, Iterable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
from rich.console import Console

from planner.errors import InputFileError, InvalidInputError, UnknownNameError
from planner.fileio import check_writable
from planner.heuristics import turns_objects, yaws_for
from planner.sequences import SequenceSet, generate_sequences, load_sequences, save_sequences
from planner.shapes import ObjectShape
from sdfpack.bench_args import (
    DEFAULT_CASES,
    GENETIC,
    GENETIC_GENERATIONS,
    GENETIC_POPULATION,
    BenchSettings,
)
from sdfpack.bench_build import describe_records, source_build, stale_records
from sdfpack.bench_files import load_config, load_retried
from sdfpack.bench_records import CaseRecord, load_records, record_path, write_atomic
from sdfpack.bench_tasks import Task, WorkerContext, plan_tasks
from sdfpack.bench_twin import TwinOptions
from sdfpack.objects import load_object_set

PROTOCOL_KEYS = ("mode", "container_spec", "objects", "object_names", "buffer", "twin")
"""Config entries that must agree between a run and the records it resumes."""


def _sequences(settings: BenchSettings, names: Sequence[str]) -> SequenceSet:
    if settings.sequences is None:
        cases = settings.cases or DEFAULT_CASES
        return generate_sequences(names, cases, settings.length, settings.seed)
    loaded = load_sequences(settings.sequences, objects=sorted(names))
    cases = settings.cases or len(loaded.sequences)
    if cases > len(loaded.sequences):
        raise InputFileError(settings.sequences, f"holds only {len(loaded.sequences)} "
                                                 f"sequences, --cases asks for {cases}")
    used = loaded.sequences[:cases]
    unknown = sorted({n for s in used for n in s} - set(names))
    if unknown:
        raise InputFileError(settings.sequences,
                             str(UnknownNameError("object", unknown[0], names)))
    return SequenceSet(seed=loaded.seed, objects=loaded.objects, sequences=used)


def _config(settings: BenchSettings, shapes: dict[str, ObjectShape], sequences: SequenceSet,
            notes: Sequence[str], warnings: Sequence[str]) -> dict:
    import torch

    return {
        "format": 1, "mode": settings.mode, "container": settings.container.label(),
        "container_spec": asdict(settings.container), "objects": settings.objects,
        "object_names": sorted(shapes), "buffer": settings.buffer, "seed": settings.seed,
        "length": max((len(s) for s in sequences.sequences), default=0),
        "cases": len(sequences.sequences),
        "sequences_source": str(settings.sequences) if settings.sequences else "generated",
        "methods": list(settings.methods), "orders": list(settings.orders),
        "workers": settings.workers, "genetic_cases": settings.genetic_cases,
        "genetic": {"generations": GENETIC_GENERATIONS, "population": GENETIC_POPULATION},
        "twin": _twin_protocol(settings),
        "backend": settings.backend, "case_timeout": settings.case_timeout,
        "notes": list(notes), "object_warnings": list(warnings),
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "torch": torch.__version__},
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def twin_options(settings: BenchSettings) -> TwinOptions | None:
    """How the twin executes the cases (None in geometric mode)."""
    if settings.mode == "geometric":
        return None
    return TwinOptions(mode=settings.mode, scan=settings.scan, rehearse=settings.rehearse)


def _twin_protocol(settings: BenchSettings) -> dict | None:
    options = twin_options(settings)
    if options is None:
        return None
    return {"mode": options.mode, "scan": options.scan, "rehearse": options.rehearse,
            "density_range": list(options.density_range)}


def _prepare_hulls(settings: BenchSettings, sequences: SequenceSet, console: Console) -> None:
    """Computes (or finds cached) the collision hulls of every object the cases use, with all
    CPUs, so local workers find them in the cache.

    Raises:
        InvalidInputError: an object has no usable hulls.
    """
    import os

    from objectlib.cache import ObjectCache
    from objectlib.pipeline import import_entries
    from objectlib.records import ImportOptions
    from sdfpack.objects import set_entries
    from twin.cell import CameraSpec, check_in_view

    check_in_view(CameraSpec(), settings.container)
    names = {n for s in sequences.sequences for n in s}
    entries = [e for e in set_entries(settings.objects)[0] if e.name in names]
    console.print(f"collision hulls of {len(entries)} objects ...")
    summary = import_entries(entries, ImportOptions(container=settings.container,
                                                    decompose=True), ObjectCache(),
                             workers=min(settings.workers, os.cpu_count() or 1))
    lacking = sorted(names - set(summary.objects))
    if lacking:
        why = "; ".join(s.message() for s in summary.skipped[:1])
        raise InvalidInputError(f"objects without collision hulls: {', '.join(lacking[:5])}"
                                + (f" ({why})" if why else ""))


def _difference(key: str, old: object, new: object) -> str:
    if isinstance(old, list) and isinstance(new, list):
        gone = sorted(set(map(str, old)) - set(map(str, new)))[:3]
        added = sorted(set(map(str, new)) - set(map(str, old)))[:3]
        return f"{key} differ: missing now {gone or 'none'}, new {added or 'none'}"
    return f"{key} was {old!r}, now {new!r}"


def _check_resume(out: Path, config: dict, sequences: SequenceSet) -> SequenceSet:
    """Refuses to mix records of another protocol; returns the sequences to store."""
    old = load_config(out)
    if old is not None:
        for key in PROTOCOL_KEYS:
            if old.get(key) != config[key]:
                raise InvalidInputError(
                    f"'{out}' holds results of another run "
                    f"({_difference(key, old.get(key), config[key])}); use another --out"
                )
    seq_path = out / "sequences.json"
    if not seq_path.is_file():
        return sequences
    old_set = load_sequences(seq_path)
    for case, (a, b) in enumerate(zip(old_set.sequences, sequences.sequences, strict=False)):
        if a != b:
            raise InvalidInputError(
                f"'{seq_path}' differs from this run's sequences at case {case}; use another "
                f"--out or pass --sequences {seq_path}"
            )
    return old_set if len(old_set.sequences) > len(sequences.sequences) else sequences


def _stale_tasks(settings: BenchSettings, records: Sequence[CaseRecord],
                 tasks: Sequence[Task]) -> set[tuple[str, str, int]]:
    """The ``(order, method, case)`` of the run's tasks whose record another build made
    (:mod:`sdfpack.bench_build`).

    Raises:
        InvalidInputError: there are such records and ``settings.stale`` is ``refuse``.
    """
    scheduled = {(t.order, t.method, t.case) for t in tasks}
    build = source_build()
    stale = [r for r in stale_records(records, build)
             if (r.order, r.method, r.case) in scheduled]
    if stale and settings.stale == "refuse":
        raise InvalidInputError(
            f"'{settings.out}' holds {len(stale)} case records of another build of the "
            f"planner, twin or object library ({describe_records(stale)}); pass --stale rerun "
            f"to run them again, --stale keep to keep them, or use another --out")
    return {(r.order, r.method, r.case) for r in stale}


def prepare_run(settings: BenchSettings, console: Console
                ) -> tuple[WorkerContext, list[Task], list[str], set[tuple[str, str, int]]]:
    """Loads the objects and sequences, plans the tasks and writes ``sequences.json`` and
    ``config.json`` (after checking that a resumed ``--out`` used the same protocol).

    Returns:
        The context the tasks run in, every task of the run, notes about skipped ones, and
        the ``(order, method, case)`` of the tasks whose record another build made.

    Raises:
        InvalidInputError: bad sequences, an unavailable method or another run's ``--out``.
    """
    check_writable(settings.out, folder=True)  # a file in the way fails before any work
    loaded = load_object_set(settings.objects, settings.container, yaws_for(settings.methods),
                             rests=turns_objects(settings.methods))
    for warning in loaded.warnings:
        console.print(f"[yellow]warning[/] {warning}")
    if GENETIC in settings.methods and "controllable" in settings.orders:
        try:
            import planner.genetic  # noqa: F401
        except ImportError as exc:
            raise InvalidInputError(f"method '{GENETIC}' is unavailable: {exc}") from None
    sequences = _sequences(settings, list(loaded.shapes))
    tasks, notes = plan_tasks(settings, len(sequences.sequences))
    if settings.mode != "geometric" and GENETIC in settings.methods:
        notes.append("Genetic-DBL searches its order geometrically; the twin executes the "
                     "best order with DBLF in fixed order.")
    config = _config(settings, loaded.shapes, sequences, notes, loaded.warnings)
    stored = _check_resume(settings.out, config, sequences)
    # a damaged record or retry list, or records of another build, fail before any case runs
    stale = _stale_tasks(settings, load_records(settings.out), tasks)
    load_retried(settings.out)
    if settings.mode != "geometric":
        _prepare_hulls(settings, stored, console)
    save_sequences(stored, settings.out / "sequences.json")
    write_atomic(settings.out / "config.json", json.dumps(config, indent=1))
    ctx = WorkerContext(settings.container, loaded.shapes, stored, settings.buffer,
                        settings.seed, settings.mode, settings.objects, twin_options(settings))
    return ctx, tasks, notes, stale


def pending_tasks(out: Path, tasks: Iterable[Task],
                  rerun: Collection[tuple[str, str, int]] = ()) -> list[Task]:
    """The tasks that have no record under ``out`` yet, and those in ``rerun`` (whose record
    another build made: the new record replaces it)."""
    return [t for t in tasks if (t.order, t.method, t.case) in rerun
            or not record_path(out, t.order, t.method, t.case).is_file()]
