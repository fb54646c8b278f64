"""Boxes in the cell's container, rendered and scanned, against their exact heightmap.

A box is ``(x0, y0, x1, y1, top)`` in the container frame [m], standing on the floor. Used by
the scan tests and ``benchmarks/scan_accuracy.py`` to measure the depth camera's heightmaps
against the truth.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from planner.cell_max import SIDE_TOL
from planner.container import ContainerSpec
from planner.scan import ScanResult, heightmap_from_frames
from twin.camera import ScanCamera
from twin.cell import CameraSpec, build_cell

Box = tuple[float, float, float, float, float]

SCAN_SCENE: tuple[Box, ...] = (
    (0.000, 0.000, 0.125, 0.083, 0.064),
    (0.143, 0.000, 0.257, 0.137, 0.151),
    (0.000, 0.187, 0.088, 0.320, 0.212),
    (0.201, 0.203, 0.303, 0.296, 0.037),
)
"""The scan tests' scene: edges off the 1 cm grid, tall boxes against a wall as packing
leaves them (a gap behind a tall box is occluded)."""


def box_heightmap(container: ContainerSpec, boxes: Sequence[Box],
                  margin: float = 0.0) -> np.ndarray:
    """Each cell's highest box top over the cell (with ``margin`` [m]: over the cell shrunk
    by the margin on every side, the convention of a scan with that cell margin)."""
    heights = np.zeros(container.grid_shape)
    edges = np.arange(container.nx + 1) * container.cell_xy
    for x0, y0, x1, y1, top in boxes:
        xs = (edges[1:] - margin > x0 + SIDE_TOL) & (edges[:-1] + margin < x1 - SIDE_TOL)
        ys = (edges[1:] - margin > y0 + SIDE_TOL) & (edges[:-1] + margin < y1 - SIDE_TOL)
        heights[np.ix_(xs, ys)] = np.maximum(heights[np.ix_(xs, ys)], top)
    return heights


def scan_boxes(container: ContainerSpec, boxes: Sequence[Box], margin: float = 0.0,
               camera: CameraSpec | None = None) -> ScanResult:
    """Renders the cell with ``boxes`` in the container, the arm out of view, and returns
    the scan of its ``camera`` (heightmap with ``margin`` [m] as its cell margin)."""
    cell = build_cell(container, camera=camera)
    origin = cell.T_world_container[:3, 3]
    for k, (x0, y0, x1, y1, top) in enumerate(boxes):
        cell.spec.worldbody.add_geom(
            name=f"box{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(x1 - x0) / 2, (y1 - y0) / 2, top / 2],
            pos=[origin[0] + (x0 + x1) / 2, origin[1] + (y0 + y1) / 2, origin[2] + top / 2],
            rgba=[0.8, 0.3, 0.2, 1])
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qpos[0] = np.pi / 2  # arm out of view
    mujoco.mj_forward(model, data)
    with ScanCamera(cell, model) as cameras:
        return heightmap_from_frames(cameras.frames(data), container, cell_margin=margin)
