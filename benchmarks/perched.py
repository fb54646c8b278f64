"""Perched placements: how many a method makes when every footprint cell may support.

Packs the benchmark's sequences with the stability test counting any footprint cell within
1 cm of the surface below as a contact (``StabilityParams(bottom_layer=None)``, the rule
before the bottom-layer one) and checks every chosen placement against the default rule
(only cells in the object's bottom 1 cm are contacts). A placement the default rule
rejects is perched: the object rests on its flank or rim with its base over a void. Prints
their share and the objects they involve; ``--list FILE`` writes them as JSON.

``--runs DIR...`` instead reads twin run directories (physics or robot mode), finds the
executed placements the default rule rejects on the heightmap the planner saw (with the
shapes the twin plans with: rasterised from the collision hulls), and prints
their drift and tilt against the other placements'.

Run from the repository root::

    .venv/bin/python -m benchmarks.perched --objects ../shared/objects/ycb --cases 50
    .venv/bin/python -m benchmarks.perched --objects ../shared/objects/ycb --runs RUN...
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from objectlib.records import ImportOptions
from planner.container import ContainerSpec
from planner.episode import run_episode
from planner.feasibility import StabilityParams, feasibility_map
from planner.packer import PackerConfig
from planner.sequences import generate_sequences
from planner.threads import limit_threads
from sdfpack.bench_args import case_seed
from sdfpack.objects import load_object_set
from twin.runlog import read_run


def perched_steps(sequence, container: ContainerSpec, config: PackerConfig) -> tuple[int, list]:
    """Packs one sequence; returns the number of placements and the perched ones."""
    placements = 0
    perched: list[dict] = []
    strict = StabilityParams()

    def check(record, _heightmap) -> None:
        nonlocal placements
        placement = record.placement
        if placement is None:
            return
        placements += 1
        shape = next(s for s in sequence if s.name == placement.object_name)
        oriented = shape.orientations[placement.yaw_index]
        fmap = feasibility_map(record.proposal.heightmap, container, oriented, strict)
        if not fmap.stable[placement.ix, placement.iy]:
            perched.append({"step": record.step, "object": placement.object_name,
                            "yaw_index": placement.yaw_index, "ix": placement.ix,
                            "iy": placement.iy, "z": placement.z})

    run_episode(sequence, container, config, on_step=check)
    return placements, perched


DRIFT_LIMIT = 0.01  # [m]
TILT_LIMIT = 5.0  # [deg]


def _row(label: str, rows: list[dict]) -> str:
    if not rows:
        return f"  {label}: none"
    drift = np.array([r["drift"] for r in rows]) * 1000
    tilt = np.array([r["tilt"] for r in rows])
    within = (drift <= DRIFT_LIMIT * 1000) & (tilt <= TILT_LIMIT)
    return (f"  {label}: {len(rows)} placements, {within.mean():.1%} within 1 cm and 5 deg, "
            f"drift p50 / p95 / max {np.median(drift):.1f} / {np.percentile(drift, 95):.1f} / "
            f"{drift.max():.1f} mm, tilt p50 / max {np.median(tilt):.1f} / {tilt.max():.1f} deg")


def classify_runs(runs: list[Path], objects: str) -> None:
    """Prints drift of the perched executed placements of twin runs against the others."""
    loaded: dict[str, dict] = {}
    rows: list[dict] = []
    for run_dir in runs:
        data = read_run(run_dir)
        run, container = data.run, data.container
        key = repr(run["container"])
        if key not in loaded:  # the twin plans with shapes rasterised from its hulls
            loaded[key] = load_object_set(objects, container,
                                          options=ImportOptions(decompose=True)).objects
        clearance = float(run.get("clearance", 0.0))
        for index, step in enumerate(run["steps"]):
            execution, placement = step.get("execution") or {}, step.get("placement")
            if placement is None or "position_drift" not in execution:
                continue
            arrays = data.step_arrays(index, keys=("heightmap_before",))
            name = placement["object_name"]
            record = run["objects"][name]
            shape = loaded[key][name].planner_shape(container, tuple(record["yaws"]),
                                                    clearance=clearance,
                                                    rests=record.get("resting_poses", ()))
            oriented = shape.orientations[placement["yaw_index"]]
            fmap = feasibility_map(arrays["heightmap_before"], container, oriented)
            rows.append({"run": run_dir.name, "step": index, "object": placement["object_name"],
                         "perched": fmap is None or not fmap.stable[placement["ix"],
                                                                     placement["iy"]],
                         "drift": execution["position_drift"],
                         "tilt": float(np.degrees(execution["tilt"]))})
    perched = [r for r in rows if r["perched"]]
    print(f"{len(runs)} runs, {len(rows)} executed placements, {len(perched)} perched "
          f"({len(perched) / max(len(rows), 1):.1%}: rejected by the bottom-layer rule)")
    print(_row("perched", perched))
    print(_row("others", [r for r in rows if not r["perched"]]))
    for r in perched:
        print(f"    {r['run']} step {r['step']}: {r['object']}, drift {r['drift'] * 1000:.1f} mm,"
              f" tilt {r['tilt']:.1f} deg")


def main() -> None:
    """Runs the cases and prints the share of perched placements."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="builtin")
    parser.add_argument("--cases", type=int, default=50)
    parser.add_argument("--method", default="sdf")
    parser.add_argument("--order", default="fixed")
    parser.add_argument("--container", default="0.32x0.32x0.30")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--list", type=Path, default=None, help="write the perched ones here")
    parser.add_argument("--runs", type=Path, nargs="+", default=None,
                        help="twin run directories to classify instead of packing")
    args = parser.parse_args()
    limit_threads(1)
    if args.runs:
        classify_runs(args.runs, args.objects)
        return
    container = ContainerSpec.parse(args.container)
    shapes = load_object_set(args.objects, container).shapes
    sequences = generate_sequences(list(shapes), args.cases, seed=args.seed)  # as bench
    total, found = 0, []
    for case in range(args.cases):
        config = PackerConfig(method=args.method, order=args.order, keep_maps=False,
                              seed=case_seed(args.seed, case),
                              stability=StabilityParams(bottom_layer=None))
        placements, perched = perched_steps(sequences.resolve(shapes, case), container, config)
        total += placements
        found.extend({"case": case, **p} for p in perched)
    print(f"{args.method}, {args.order} order, {args.cases} cases of {args.objects}: "
          f"{len(found)} of {total} placements perched ({len(found) / max(total, 1):.1%})")
    for name, count in Counter(p["object"] for p in found).most_common():
        print(f"  {name}: {count}")
    if args.list is not None:
        args.list.write_text(json.dumps(found, indent=1))


if __name__ == "__main__":
    main()
