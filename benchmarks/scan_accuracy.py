"""Scan accuracy over jittered box scenes: raw and fused heightmaps, with and without margin.

The scan tests check one scene (``twin.box_scene.SCAN_SCENE``). Here every free box edge of
that scene is moved by a uniform random offset of up to ``--jitter`` per scene, each scene is
rendered and scanned (plain, and with the twin's cell margin), and the share of cells within
one z cell of the exact heightmap (of the matching convention) is reported: for the raw scan,
and fused with an exact prediction of the hidden cells (``planner.scan.fuse_prediction``, as
the twin plans when the planner's poses are where the objects are).

Run from the repository root (``MUJOCO_GL=egl``)::

    .venv/bin/python -m benchmarks.scan_accuracy --scenes 20
"""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table

from planner.container import ContainerSpec
from planner.scan import fuse_prediction
from twin.box_scene import SCAN_SCENE, Box, box_heightmap, scan_boxes
from twin.nudge import NudgeParams

GOAL = 0.98  # share of cells within one z cell (issue: scan accuracy)


def jittered(scene: tuple[Box, ...], container: ContainerSpec, jitter: float,
             rng: np.random.Generator) -> list[Box]:
    """``scene`` with every edge not on a wall moved by up to ``jitter`` [m]."""
    walls = (0.0, container.width, container.depth)

    def move(v: float, high: float) -> float:
        return v if v in walls else float(np.clip(v + rng.uniform(-jitter, jitter), 0, high))

    return [(move(x0, container.width), move(y0, container.depth), move(x1, container.width),
             move(y1, container.depth), top) for x0, y0, x1, y1, top in scene]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--jitter", type=float, default=0.005, help="[m]")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    container, rng = ContainerSpec(), np.random.default_rng(args.seed)
    margins = (0.0, NudgeParams().scan_margin)
    shares: dict[tuple[float, bool], list[float]] = {(m, f): [] for m in margins
                                                     for f in (False, True)}
    for _ in range(args.scenes):
        boxes = jittered(SCAN_SCENE, container, args.jitter, rng)
        truth = box_heightmap(container, boxes)
        for margin in margins:
            scan = scan_boxes(container, boxes, margin)
            expected = box_heightmap(container, boxes, margin)
            for fused in (False, True):
                heights = fuse_prediction(scan, truth) if fused else scan.heightmap
                within = np.abs(heights - expected) <= container.cell_z
                shares[(margin, fused)].append(float(within.mean()))
    table = Table(title=f"cells within one z cell, {args.scenes} scenes, "
                        f"edges jittered by up to {args.jitter * 1000:g} mm")
    for col in ("cell margin [mm]", "hidden cells", "mean", "min", f"scenes >= {GOAL:.0%}"):
        table.add_column(col)
    for (margin, fused), values in shares.items():
        table.add_row(f"{margin * 1000:g}", "exact prediction" if fused else "raw scan",
                      f"{np.mean(values):.2%}", f"{np.min(values):.2%}",
                      f"{sum(v >= GOAL for v in values)}/{len(values)}")
    Console().print(table)


if __name__ == "__main__":
    main()
