"""Scan accuracy on settled twin scenes: the scans of a physics episode against the truth.

Runs one ``physics``-mode episode of the built-in objects and, after every step, compares
four heightmaps with the analytic heightmap of the settled scene (:mod:`twin.truth`: the
visual meshes of the objects in the container at their simulated poses, each cell's highest
point exact over the closed cell): the scan from the pixels alone, the scan (with the
surface between pixels at the cell sides, what ``heightmap_from_frames`` gives by default),
the scan with the twin's cell margin (against the truth of that convention), and the
heightmap the planner got (the margin scan fused with the planner's prediction of the hidden
cells). Prints the share of cells within one z cell, over the steps, and what kind of cells
the scan missed. ``--views`` and ``--resolution`` give the cell other cameras.

Measured (session 6, ``benchmarks/RESULTS.md``): with the twin's one 640x480 camera the scan
averages 94.7 % (seed 0) and 95.0 % (seed 1), the pixels alone 91.6 % and 89.8 %; about half
the misses are cells no pixel reached, most of the rest seen cells whose highest part is
hidden or reaches less than a pixel into the cell. Five views at 1280x960: 98.6 % and 98.9 %.

Run from the repository root (``MUJOCO_GL=egl``; offline also ``MENAGERIE_ROOT``)::

    .venv/bin/python -m benchmarks.scan_settled --seed 0 --max-objects 35
"""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table

from planner.container import ContainerSpec
from planner.episode import StepRecord, run_episode
from planner.packer import PackerConfig
from planner.scan import ScanResult, heightmap_from_frames
from planner.sequences import generate_sequences
from planner.visibility import in_view
from sdfpack.objects import load_object_set
from sdfpack.twin_setup import twin_executor, twin_shapes
from twin.cell import CameraSpec
from twin.truth import settled_heightmap, settled_tops

GOAL = 0.98
CORNERS = ((-0.1, -0.1), (0.1, 0.1), (-0.1, 0.1), (0.1, -0.1))
VIEWS = {"centre": ((0.0, 0.0),), "corners": CORNERS, "centre+corners": ((0.0, 0.0), *CORNERS)}
"""Camera layouts to compare: x, y offsets [m] of the views from the container centre."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-objects", type=int, default=35)
    parser.add_argument("--views", choices=sorted(VIEWS), default="centre",
                        help="where the depth cameras stand (default: the twin's one camera)")
    parser.add_argument("--resolution", default="640x480", help="camera image, WxH [px]")
    parser.add_argument("--fovy", type=float, default=CameraSpec.fovy_deg,
                        help="vertical field of view [deg]")
    parser.add_argument("--above-rim", type=float, default=CameraSpec.height_above_rim,
                        help="camera height above the container rim [m]")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.lower().split("x"))
    camera = CameraSpec(width=width, height=height, fovy_deg=args.fovy,
                        height_above_rim=args.above_rim, views=VIEWS[args.views])
    container = ContainerSpec()
    loaded = load_object_set("builtin", container)
    shapes = loaded.shapes
    sequence = generate_sequences(list(shapes), 1, 80, args.seed).resolve(shapes, 0)
    console = Console()
    setup = argparse.Namespace(mode="physics", objects="builtin", rehearse=True, nudge=True)
    executor = twin_executor(setup, container, sequence, console, camera=camera)
    sequence = twin_shapes(sequence, executor)
    margin = executor.nudger.params.cell_margin
    rows: list[tuple] = []
    misses: list[tuple[int, int, int]] = []  # per step: all, unseen, seen and low
    in_sight: list[tuple[int, int]] = []  # per step: cells whose top a camera sees, within

    def measure(record: StepRecord, heightmap: np.ndarray) -> None:
        if record.outcome is None:
            return
        frames = executor.camera.frames(executor.data)
        cz = container.cell_z
        (truth, tops), truth_margin = settled_tops(executor), settled_heightmap(executor, margin)
        points = [frame.image_points(container) for frame in frames]

        def scan(**options) -> ScanResult:
            return heightmap_from_frames(frames, container, points=points, **options)

        pixels, plain = scan(interpolate=False).heightmap, scan()
        trimmed = scan(cell_margin=margin).heightmap
        missed = np.abs(plain.heightmap - truth) > cz
        seen_top = np.any([in_view(tops.reshape(-1, 3), frame, cz) for frame in frames], axis=0)
        seen_top = seen_top.reshape(missed.shape)
        in_sight.append((int(seen_top.sum()), int((seen_top & ~missed).sum())))
        misses.append((int(missed.sum()), int((missed & ~plain.observed).sum()),
                       int((missed & plain.observed & (plain.heightmap < truth)).sum())))
        pairs = ((pixels, truth), (plain.heightmap, truth), (trimmed, truth_margin),
                 (heightmap, truth_margin))
        rows.append((record.step, record.placement.object_name,
                     *(float((np.abs(estimate - reference) <= cz).mean())
                       for estimate, reference in pairs)))

    try:
        run_episode(sequence, container, PackerConfig(method="sdf"), executor=executor,
                    max_objects=args.max_objects, on_step=measure)
    finally:
        executor.close()
    table = Table(title=f"cells within one z cell of the settled scene, seed {args.seed}, "
                        f"{len(camera.views)} x {width}x{height} depth")
    for col in ("", "pixels only", "scan", f"scan, {margin * 1000:g} mm margin",
                "planner's heightmap"):
        table.add_column(col)
    values = np.array([r[2:] for r in rows])
    for label, stat in (("mean", values.mean(axis=0)), ("min", values.min(axis=0)),
                        ("last step", values[-1])):
        table.add_row(label, *(f"{v:.2%}" for v in stat))
    table.add_row(f"steps >= {GOAL:.0%}", *(f"{int((values[:, k] >= GOAL).sum())}/{len(rows)}"
                                             for k in range(values.shape[1])))
    console.print(table)
    total, unseen, low = np.sum(misses, axis=0)
    console.print(f"scan misses over {len(misses)} steps: {total} cells, {unseen} of them no "
                  f"pixel reached, {low} seen and low, {total - unseen - low} seen and high")
    sighted, within = np.sum(in_sight, axis=0)
    cells = len(in_sight) * container.nx * container.ny
    console.print(f"cells whose highest point a camera sees: {sighted / cells:.1%} of all; "
                  f"the scan is within one z cell on {within / sighted:.2%} of them")


if __name__ == "__main__":
    main()
