"""Realisation over many sequences: does the twin put objects where the planner said?

For every method and seed, packs the same built-in sequence in a twin mode (robot or physics)
and in geometric mode, then prints per method: placements within 1 cm and 5 deg, the drift
and tilt distribution, objects that left the container, arm/tool-vs-wall contact steps, and
the twin's packed volume against geometric mode's on the same sequences.

Runs are kept under ``--out`` (one run directory each); finished runs are reused, crashed
ones resumed, so the benchmark can be stopped and restarted.

Run from the repository root (``MUJOCO_GL=egl``; offline also ``MENAGERIE_ROOT``)::

    .venv/bin/python -m benchmarks.twin_realisation --mode robot --methods sdf --seeds 20 \\
        --out bench-twin
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import shlex
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

DRIFT_LIMIT = 0.01  # [m]
TILT_LIMIT = 5.0  # [deg]


@dataclass(frozen=True)
class Job:
    """One episode to run."""

    mode: str
    method: str
    seed: int
    max_objects: int
    out: Path
    extra: tuple[str, ...] = ()  # more ``sdfpack pack`` options (twin modes)

    @property
    def run_dir(self) -> Path:
        return self.out / f"{self.mode}_{self.method}_{self.seed:03d}"


def _run(job: Job) -> Path:
    """Runs (or resumes, or reuses) one episode in this worker process."""
    from objectlib.records import PIPELINE_VERSION
    from planner.threads import limit_threads
    from sdfpack.cli import main

    limit_threads(1)
    run_json = job.run_dir / "run.json"
    quiet = io.StringIO()  # each episode's own summary would drown the benchmark's
    if run_json.is_file():
        run = json.loads(run_json.read_text())
        if run.get("versions", {}).get("objectlib") != PIPELINE_VERSION:
            raise RuntimeError(f"{job.run_dir} was recorded with another object library: "
                               "use a new --out")
        if run.get("status") == "finished":
            return job.run_dir
        args = ["pack", "--resume", "--out", str(job.run_dir)]
    else:
        args = ["pack", "--mode", job.mode, "--method", job.method, "--seed", str(job.seed),
                "--max-objects", str(job.max_objects), "--out", str(job.run_dir), *job.extra]
    with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
        status = main(args)
    if status != 0:
        raise RuntimeError(f"sdfpack {' '.join(args)} failed: {quiet.getvalue()[-500:]}")
    return job.run_dir


@functools.cache
def _record(path: Path) -> dict:
    """A finished run's ``run.json`` or ``metrics.json``, read once per table."""
    return json.loads(path.read_text())


def _executions(run_dir: Path) -> list[dict]:
    run = _record(run_dir / "run.json")
    return [s["execution"] for s in run["steps"]
            if s.get("execution") and "position_drift" in s["execution"]]


def _failures(run_dir: Path) -> dict[str, int]:
    """Placements the planner made that were not carried out, counted by why."""
    run = _record(run_dir / "run.json")
    counts = {"pick": 0, "set aside": 0, "unreachable": 0, "transit": 0, "other": 0}
    for step in run["steps"]:
        error = (step.get("execution") or {}).get("error")
        if error is None:
            continue
        kind = ("pick" if error.startswith("pick failed") else
                "unreachable" if "reaches no candidate" in error
                or error.startswith("no candidate reachable") else
                "set aside" if error.startswith("set aside") else
                "transit" if error.startswith("dropped in transit") else "other")
        counts[kind] += 1
    return counts


def _volume(run_dir: Path) -> float:
    return _record(run_dir / "metrics.json")["packed_volume"]


def _table(mode: str, jobs: list[Job], geometric: dict[tuple[str, int], Path]) -> Table:
    table = Table(title=f"{mode} mode vs geometric, built-in objects, "
                        f"{len({j.seed for j in jobs})} sequences")
    for column in ("method", "placed", "≤1cm&5°", "drift p50", "p95", "max [mm]",
                   "tilt p95 [°]", "left", "wall hits", "picks failed", "set aside",
                   "unreachable", "lost in transit", "vol. twin/geo"):
        table.add_column(column, justify="right")
    for method in dict.fromkeys(j.method for j in jobs):
        runs = [j for j in jobs if j.method == method]
        infos = [i for j in runs for i in _executions(j.run_dir)]
        drift = np.array([i["position_drift"] for i in infos]) * 1000
        tilt = np.degrees([i["tilt"] for i in infos])
        within = (drift <= DRIFT_LIMIT * 1000) & (tilt <= TILT_LIMIT)
        twin = sum(_volume(j.run_dir) for j in runs)
        geo = sum(_volume(geometric[(method, j.seed)]) for j in runs)
        failures = [_failures(j.run_dir) for j in runs]
        failed = {k: sum(f[k] for f in failures) for k in failures[0]}
        table.add_row(method, str(len(infos)), f"{within.mean():.1%}",
                      f"{np.median(drift):.1f}", f"{np.percentile(drift, 95):.1f}",
                      f"{drift.max():.1f}", f"{np.percentile(tilt, 95):.1f}",
                      str(sum(not i["in_container"] for i in infos)),
                      str(sum(i.get("arm_wall_contacts", 0) > 0 for i in infos)),
                      str(failed["pick"]), str(failed["set aside"]),
                      str(failed["unreachable"]), str(failed["transit"] + failed["other"]),
                      f"{twin / geo:.3f}" if geo > 0 else "n/a")
    return table


def main() -> None:
    """Runs the episodes (2 workers by default) and prints the realisation table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="robot", choices=("robot", "physics"))
    parser.add_argument("--methods", default="sdf")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--max-objects", type=int, default=35)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("bench-twin"))
    parser.add_argument("--twin-args", default="",
                        help="more sdfpack pack options for the twin episodes, e.g. "
                             "'--clearance 2 --no-nudge'")
    args = parser.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    extra = tuple(shlex.split(args.twin_args))
    twin = [Job(args.mode, m, s, args.max_objects, args.out, extra)
            for m in methods for s in range(args.seeds)]
    geo = [Job("geometric", m, s, args.max_objects, args.out)
           for m in methods for s in range(args.seeds)]
    console = Console()
    columns = (TextColumn("[bold]episodes"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    with Progress(*columns, console=console) as progress, \
            ProcessPoolExecutor(max_workers=args.workers) as pool:
        task = progress.add_task("episodes", total=len(twin) + len(geo))
        for _ in pool.map(_run, geo + twin):
            progress.advance(task)
    console.print(_table(args.mode, twin, {(j.method, j.seed): j.run_dir for j in geo}))
    console.print(_timings(twin))
    console.print(f"run directories in {args.out}")


def _timings(jobs: list[Job]) -> Table:
    """Seconds per executed placement, split as the executors record them."""
    totals: dict[str, float] = {"plan": 0.0}
    executed = 0
    episodes: list[tuple[float, int]] = []  # (wall seconds, placements) of each episode
    for job in jobs:
        steps = _record(job.run_dir / "run.json")["steps"]
        wall = _record(job.run_dir / "metrics.json").get("wall_time")
        if wall is not None:
            episodes.append((wall, sum(bool(s.get("execution")) for s in steps)))
        for step in steps:
            totals["plan"] += step["timings"]["total"]
            execution = step.get("execution") or {}
            executed += bool(execution)
            for key, value in execution.get("timings", {}).items():
                totals[key] = totals.get(key, 0.0) + value
    table = Table(title=f"time per executed placement ({executed} placements)")
    table.add_column("part")
    table.add_column("mean [s]", justify="right")
    for key, value in totals.items():
        table.add_row(key, f"{value / max(executed, 1):.2f}")
    if episodes:
        longest = max(episodes)
        table.add_row("episode wall time, mean", f"{np.mean([e[0] for e in episodes]):.0f}")
        table.add_row(f"episode wall time, max ({longest[1]} placements)", f"{longest[0]:.0f}")
    return table


if __name__ == "__main__":
    main()
