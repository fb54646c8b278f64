"""How many heightmap cells a placement raises, twin mode against geometric mode.

For every successful placement of the runs under ``--runs`` (the run directories of
``benchmarks.twin_realisation``), counts the cells whose height rose by more than 5 mm from
the step's ``heightmap_before`` to its ``heightmap_after``, and prints per object the mean
count in the twin runs and in the geometric runs, with their ratio: a ratio above 1 is the
footprint the scan adds (objects off the grid, tilted, or spread by a coarse scan).

Run from the repository root::

    .venv/bin/python -m benchmarks.footprint_growth --runs /tmp/s4/final2 --mode robot
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

RISE = 0.005  # [m] a cell counts as raised by a placement above this


def raised_cells(runs: Path, mode: str, method: str) -> dict[str, list[int]]:
    """Per object name, the raised-cell count of each of its successful placements."""
    counts: dict[str, list[int]] = defaultdict(list)
    for run_dir in sorted(runs.glob(f"{mode}_{method}_*")):
        run = json.loads((run_dir / "run.json").read_text())
        if run.get("status") != "finished":
            continue
        for step in run["steps"]:
            if not step["success"] or step["placement"] is None:
                continue
            with np.load(run_dir / "steps" / f"{step['index']:04d}.npz") as arrays:
                rise = arrays["heightmap_after"] - arrays["heightmap_before"]
            counts[step["placement"]["object_name"]].append(int((rise > RISE).sum()))
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("--mode", default="robot", choices=("robot", "physics"))
    parser.add_argument("--method", default="sdf")
    args = parser.parse_args()
    twin = raised_cells(args.runs, args.mode, args.method)
    geometric = raised_cells(args.runs, "geometric", args.method)
    table = Table(title=f"cells raised per placement, {args.mode} vs geometric")
    for col in ("object", "placements", args.mode, "geometric", "ratio"):
        table.add_column(col)
    totals = np.zeros(2)
    for name in sorted(set(twin) & set(geometric)):
        a, b = float(np.mean(twin[name])), float(np.mean(geometric[name]))
        totals += (a, b)
        table.add_row(name, str(len(twin[name])), f"{a:.1f}", f"{b:.1f}", f"{a / b:.2f}")
    table.add_row("all (sum of means)", "", f"{totals[0]:.0f}", f"{totals[1]:.0f}",
                  f"{totals[0] / totals[1]:.3f}")
    Console().print(table)


if __name__ == "__main__":
    main()
