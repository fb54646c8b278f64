"""Where the twin's packed volume goes: planner shapes or execution?

In physics and robot modes the planner plans with shapes rasterised from the collision hulls
(``sdfpack pack --clearance MM`` adds footprint slack, default
``sdfpack.twin_setup.TWIN_CLEARANCE``); geometric mode plans with the objects' own shapes.
This script packs the built-in sequences of ``sdfpack pack --seed S`` in geometric mode with
the objects' shapes, with the hull shapes, and with the hull shapes plus ``--clearance`` mm of
slack, so the volume the twin gives up to its shapes is told apart from what execution costs
(``sdfpack bench --mode physics`` measures the rest).

Run from the repository root::

    .venv/bin/python -m benchmarks.twin_shape_volume --seeds 20
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from rich.console import Console
from rich.table import Table

from objectlib.cache import ObjectCache
from objectlib.pipeline import builtin_entries, import_entries
from objectlib.records import ImportOptions
from planner.container import ContainerSpec
from planner.episode import run_episode
from planner.packer import PackerConfig
from planner.sequences import DEFAULT_LENGTH, generate_sequences
from planner.threads import limit_threads
from sdfpack.objects import load_object_set


def main() -> None:
    """Packs the sequences with each kind of shape and prints the volume table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--method", default="sdf")
    parser.add_argument("--max-objects", type=int, default=35)
    parser.add_argument("--clearance", type=float, default=4.0,
                        help="footprint slack [mm] of the third kind of shapes")
    args = parser.parse_args()
    limit_threads(1)
    container = ContainerSpec()
    shapes = load_object_set("builtin", container).shapes
    hulled = import_entries(builtin_entries(), ImportOptions(container=container, decompose=True),
                            ObjectCache(), workers=1).objects

    def hull_shapes(clearance: float) -> dict:
        return {name: replace(hulled[name].planner_shape(
                    container, tuple(o.yaw for o in s.orientations), clearance=clearance),
                    metadata=s.metadata) for name, s in shapes.items()}

    kinds = {"object shapes (geometric mode)": shapes, "hull shapes": hull_shapes(0.0),
             f"hull shapes + {args.clearance:g} mm clearance": hull_shapes(args.clearance / 1000)}
    totals = dict.fromkeys(kinds, 0.0)
    for seed in range(args.seeds):
        names = [s.name for s in generate_sequences(list(shapes), 1, DEFAULT_LENGTH, seed)
                 .resolve(shapes, 0)]
        for kind, by_name in kinds.items():
            result = run_episode([by_name[n] for n in names], container,
                                 PackerConfig(method=args.method), max_objects=args.max_objects)
            # the packed objects' own volumes, whatever shape planned them
            totals[kind] += sum(shapes[n].volume for n in result.packed)
    reference = totals["object shapes (geometric mode)"]
    table = Table(title=f"geometric packing of {args.seeds} built-in sequences, {args.method}")
    table.add_column("planner shapes")
    table.add_column("packed [cm³]", justify="right")
    table.add_column("vs geometric mode", justify="right")
    for kind, total in totals.items():
        table.add_row(kind, f"{total * 1e6:,.0f}", f"{total / reference:.3f}")
    Console().print(table)


if __name__ == "__main__":
    main()
