"""Seconds per physics-mode benchmark case, split into plan, scan, settle and rehearse.

Runs the cases of ``sdfpack bench --mode physics`` (SDF-Min, fixed order, K = 5, sequences
of 80 built-in objects by default) one after the other in this process, on one worker's
kept cell (:class:`sdfpack.bench_twin.TwinWorker`) as a benchmark worker would, and prints
per case and as medians: CPU seconds of this process (the share of one core a case needs,
whatever else loads the machine), wall seconds, and the split. The cell is built first (with
the bodies every case needs) and its build time is printed apart.

Run from the repository root (``MUJOCO_GL=egl``; offline also ``MENAGERIE_ROOT``)::

    .venv/bin/python -m benchmarks.physics_case_speed --cases 5 [--scan exact]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter

from rich.console import Console
from rich.table import Table

from planner.container import ContainerSpec
from planner.sequences import generate_sequences
from planner.threads import limit_threads
from sdfpack.bench_args import case_seed
from sdfpack.bench_twin import TwinOptions, TwinWorker, run_twin_case
from sdfpack.objects import load_object_set

PARTS = ("plan", "scan", "settle", "rehearse", "other")


def main() -> None:
    """Runs the cases and prints the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=5)
    parser.add_argument("--length", type=int, default=80)
    parser.add_argument("--method", default="sdf")
    parser.add_argument("--order", default="fixed")
    parser.add_argument("--scan", default="render", choices=("render", "exact"))
    parser.add_argument("--no-rehearse", dest="rehearse", action="store_false")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    limit_threads(1)
    console = Console(width=160)
    container = ContainerSpec()
    shapes = load_object_set("builtin", container).shapes
    sequences = generate_sequences(list(shapes), args.cases, args.length, args.seed)
    worker = TwinWorker("builtin", container, TwinOptions(scan=args.scan,
                                                          rehearse=args.rehearse))
    table = Table(title=f"physics cases: {args.method}, {args.order} order, {args.length} "
                        f"objects, scan {args.scan}, rehearsal {'on' if args.rehearse else 'off'}")
    for column in ("case", "packed", "placed", "decisions", "CPU [s]", "wall [s]",
                   *(f"{p} [s]" for p in PARTS), "cell build [s]"):
        table.add_column(column, justify="right")
    cpu_times, wall_times, splits = [], [], {p: [] for p in PARTS}
    universe = {n for s in sequences.sequences for n in s}
    start = time.perf_counter()
    worker._hulls(universe)  # the cell a worker ends up with, built before the clock starts
    most = Counter()
    for sequence in sequences.sequences:
        most |= Counter(sequence)
    worker.pool.executor_for(list(most.elements()))
    console.print(f"cell with {len(worker.pool.executor.bodies)} bodies built in "
                  f"{time.perf_counter() - start:.1f} s (once per worker)")
    try:
        for case in range(args.cases):
            cpu, wall = time.process_time(), time.perf_counter()
            record = run_twin_case(worker, args.method, args.order, 5, case,
                                   sequences.sequences[case], shapes, args.seed,
                                   case_seed(args.seed, case),
                                   universe)
            twin = record.twin
            cpu = time.process_time() - cpu
            wall = time.perf_counter() - wall
            build = twin.cell_build_time
            cpu_times.append(cpu)
            wall_times.append(wall - build)
            parts = {"plan": twin.time_plan, "scan": twin.time_scan,
                     "settle": twin.time_settle, "rehearse": twin.time_rehearse,
                     "other": twin.time_other}
            for p in PARTS:
                splits[p].append(parts[p])
            table.add_row(str(case), str(record.metrics.count), str(twin.placements),
                          str(len(record.plan_times)), f"{cpu_times[-1]:.1f}",
                          f"{wall_times[-1]:.1f}", *(f"{parts[p]:.1f}" for p in PARTS),
                          f"{build:.1f}")
    finally:
        worker.close()
    table.add_row("median", "", "", "", f"{statistics.median(cpu_times):.1f}",
                  f"{statistics.median(wall_times):.1f}",
                  *(f"{statistics.median(splits[p]):.1f}" for p in PARTS), "")
    console.print(table)


if __name__ == "__main__":
    main()
