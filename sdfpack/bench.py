"""``sdfpack bench``: every (method, order, case) over the same sequences, resumable.

Each task packs one sequence with one method in one buffer setting. Finished tasks are written
at once, atomically, as ``OUT/cases/{order}/{method}/{case:04d}.json``; a rerun with the same
``--out`` skips cases that already have a record. ``OUT/results.csv`` and ``OUT/RESULTS.md``
are rebuilt from the records at the end (also after an interrupt), ``OUT/sequences.json`` and
``OUT/config.json`` say what was run. ``--mode physics|robot`` executes every placement in
the MuJoCo twin (:mod:`sdfpack.bench_twin`); ``--backend process|ray`` says where the
workers run (:mod:`sdfpack.bench_backends`). A case that fails (raises, kills its worker,
times out) is retried once; ``OUT/retried.json`` lists first failures, ``OUT/errors.json``
the cases that failed twice.

The options are in :mod:`sdfpack.bench_args`, the output directory setup and resume checks in
:mod:`sdfpack.bench_setup`, the tasks and their workers in :mod:`sdfpack.bench_tasks`, their
run in :mod:`sdfpack.bench_run`; this module takes the steps in turn.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import asdict

from rich.console import Console

from planner.errors import PlannerError
from planner.fileio import remove_stale_temporaries
from sdfpack.bench_args import settings_from_args
from sdfpack.bench_files import load_config, load_retried
from sdfpack.bench_records import write_atomic
from sdfpack.bench_run import execute
from sdfpack.bench_setup import pending_tasks, prepare_run
from sdfpack.report import build_report

LOG = logging.getLogger(__name__)


def _fail(message: object) -> int:
    LOG.error("error: %s", message)
    print(f"sdfpack bench: error: {message}", file=sys.stderr)
    return 2


def _write_retries(out, retried: list) -> None:
    """Adds this run's first failures to ``retried.json`` (kept across resumed runs; checked
    by :func:`sdfpack.bench_setup.prepare_run` before the run)."""
    path = out / "retried.json"
    old = load_retried(out)
    new = [{**asdict(e.task), "error": e.error} for e in retried]
    write_atomic(path, json.dumps(old + new, indent=1))


def run_bench(args: argparse.Namespace, console: Console | None = None) -> int:
    """Runs (or resumes) the benchmark described by ``args`` and writes its report.

    Args:
        args: options from a parser set up by
            :func:`sdfpack.bench_args.add_bench_arguments`.
        console: where the progress bar and the tables go (default: standard output).

    Returns:
        0 on success, 1 if some tasks failed (they have no record and are retried by a rerun),
        2 for bad input (a one-line message on standard error), 130 when interrupted.
    """
    console = console or Console()
    if args.report_only:
        if not (args.out / "cases").is_dir():
            return _fail(f"{args.out}: no case records (expected {args.out / 'cases'})")
        try:
            load_config(args.out)  # the report reads it too, unchecked
            path = build_report(args.out, console)
        except (ValueError, OSError) as exc:
            return _fail(exc)
        LOG.info("report: %s", path)
        console.print(f"report: {path}")
        return 0
    try:
        settings = settings_from_args(args)
        ctx, tasks, _, stale = prepare_run(settings, console)
    except (PlannerError, ValueError, OSError) as exc:
        return _fail(exc)
    pending = pending_tasks(settings.out, tasks, stale if settings.stale == "rerun" else set())
    for folder in [settings.out, *settings.out.glob("cases/*/*")]:  # a killed run's leftovers
        remove_stale_temporaries(folder)
    LOG.info("%d tasks (%s; orders %s; mode %s), %d already done, %d to run with %d "
             "worker(s) on %s", len(tasks), ",".join(settings.methods),
             ",".join(settings.orders), settings.mode, len(tasks) - len(pending), len(pending),
             settings.workers, settings.backend)
    console.print(f"{len(tasks)} tasks, {len(tasks) - len(pending)} already done, "
                  f"{len(pending)} to run with {settings.workers} worker(s)")
    notes: list[str] = []
    code = 0
    retried: list = []
    try:
        errors = execute(settings, ctx, pending, console, retried) if pending else []
        if errors:
            write_atomic(settings.out / "errors.json", json.dumps(
                [{**asdict(e.task), "error": e.error} for e in errors], indent=1))
            notes.append(f"{len(errors)} tasks failed (see errors.json); rerun to retry them.")
            code = 1
        else:
            (settings.out / "errors.json").unlink(missing_ok=True)
    except KeyboardInterrupt:
        LOG.warning("interrupted")
        notes.append("The run was interrupted; rerun with the same --out to finish it.")
        code = 130
    finally:
        if retried:
            _write_retries(settings.out, retried)
            notes.append(f"{len(retried)} cases failed once and were retried "
                         "(see retried.json).")
        path = build_report(settings.out, console, notes)
    for note in notes:
        LOG.info("note: %s", note)
    LOG.info("report: %s", path)
    console.print(f"report: {path}")
    return code
