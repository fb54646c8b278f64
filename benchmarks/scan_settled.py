"""Scan accuracy on settled twin scenes: the scans of a physics episode against the truth.

Runs one ``physics``-mode episode of the built-in objects and, after every step, compares
three heightmaps with the analytic heightmap of the settled scene (the collision hulls of
the objects in the container, at their simulated poses, rasterised per cell): the plain scan
of the depth camera, the scan with the twin's cell margin (against the truth of that
convention), and the heightmap the planner got (the margin scan fused with the planner's
prediction of the hidden cells). Prints the share of cells within one z cell per step.

Status: first runs are not explained yet. Seed 0, 26 steps: plain scan 91.9 % on average,
4 of 26 steps at >= 98 %. The first placements agree on every cell; the misses start with
objects against a wall (after step 5: 35 cells where the reference is about 2 cm above the
scan, along the espresso cup touching the x = 0 wall). The reference rasterises the hulls
conservatively (a cell holding a hull vertex counts as covered) and the scan drops points
within 1.5 mm of a wall; either may be the cause, so check this reference before reading
its numbers as the scan's error.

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
from planner.rasterize import cell_heights
from planner.sequences import generate_sequences
from sdfpack.objects import load_object_set
from sdfpack.twin_setup import twin_executor, twin_shapes

GOAL = 0.98


def settled_heightmap(executor, margin: float = 0.0) -> np.ndarray:
    """Each cell's highest hull point of the objects in the container (with ``margin``
    [m]: over the cell shrunk by the margin, sampled on a 0.5 mm raster)."""
    container: ContainerSpec = executor.cell.container
    inverse = np.linalg.inv(executor.cell.T_world_container)
    fine = 20 if margin > 0 else 1  # raster cells per planner cell
    step = container.cell_xy / fine
    size = (container.nx * fine, container.ny * fine)
    top = np.zeros(size)
    for index in executor._placed:
        body = executor.data.body(executor.bodies[index])
        rotation = inverse[:3, :3] @ body.xmat.reshape(3, 3)
        offset = inverse[:3, :3] @ body.xpos + inverse[:3, 3]
        for hull in executor.objects[index].hulls:
            v = np.asarray(hull.vertices) @ rotation.T + offset
            hull_top, _ = cell_heights(v, np.asarray(hull.faces), size, step)
            top = np.maximum(top, hull_top)
    if fine == 1:
        return np.clip(top, 0.0, container.height)
    band = round(margin / step)
    blocks = top.reshape(container.nx, fine, container.ny, fine)
    inner = blocks[:, band:fine - band, :, band:fine - band].max(axis=(1, 3))
    return np.clip(inner, 0.0, container.height)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-objects", type=int, default=35)
    args = parser.parse_args()
    container = ContainerSpec()
    loaded = load_object_set("builtin", container)
    shapes = loaded.shapes
    sequence = generate_sequences(list(shapes), 1, 80, args.seed).resolve(shapes, 0)
    console = Console()
    setup = argparse.Namespace(mode="physics", objects="builtin", rehearse=True, nudge=True)
    executor = twin_executor(setup, container, sequence, console)
    sequence = twin_shapes(sequence, executor)
    margin = executor.nudger.params.cell_margin
    rows: list[tuple[int, str, float, float, float]] = []

    def measure(record: StepRecord, heightmap: np.ndarray) -> None:
        if record.outcome is None:
            return
        frame = executor.camera.frame(executor.data)
        cz = container.cell_z
        truth, truth_margin = settled_heightmap(executor), settled_heightmap(executor, margin)
        plain = frame.heightmap(container).heightmap
        trimmed = frame.heightmap(container, cell_margin=margin).heightmap
        rows.append((record.step, record.placement.object_name,
                     float((np.abs(plain - truth) <= cz).mean()),
                     float((np.abs(trimmed - truth_margin) <= cz).mean()),
                     float((np.abs(heightmap - truth_margin) <= cz).mean())))

    try:
        run_episode(sequence, container, PackerConfig(method="sdf"), executor=executor,
                    max_objects=args.max_objects, on_step=measure)
    finally:
        executor.close()
    table = Table(title=f"cells within one z cell of the settled scene, seed {args.seed}")
    for col in ("", "plain scan", f"scan, {margin * 1000:g} mm margin", "planner's heightmap"):
        table.add_column(col)
    values = np.array([r[2:] for r in rows])
    for label, stat in (("mean", values.mean(axis=0)), ("min", values.min(axis=0)),
                        ("last step", values[-1])):
        table.add_row(label, *(f"{v:.2%}" for v in stat))
    table.add_row(f"steps >= {GOAL:.0%}", *(f"{int((values[:, k] >= GOAL).sum())}/{len(rows)}"
                                             for k in range(3)))
    console.print(table)


if __name__ == "__main__":
    main()
