"""Transit over the container: a held object need not cross all of it at rim height.

Carrying an object straight to the point above its release at rim height plus the object's
own length puts the tool out of the arm's reach on the container's far side when the object
is tall (a 20 cm bottle: the tool 25 cm above the rim). Once the object is inside the walls it
only has to clear what lies under its way. So the twin may enter at rim height closer to the
robot, then slope down over the contents (their highest cell along the way, read from the
scan the plan used) to above the release. Pure numpy: heightmaps in, waypoints out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner.container import ContainerSpec


def corridor_height(heightmap: np.ndarray, container: ContainerSpec,
                    start_xy: Sequence[float], end_xy: Sequence[float], radius: float) -> float:
    """Highest cell [m] of ``heightmap`` within ``radius`` [m] of the segment from
    ``start_xy`` to ``end_xy`` (container frame), any part of a cell counting."""
    cell = container.cell_xy
    nx, ny = heightmap.shape
    cx, cy = np.meshgrid((np.arange(nx) + 0.5) * cell, (np.arange(ny) + 0.5) * cell,
                         indexing="ij")
    a, b = np.asarray(start_xy, dtype=float)[:2], np.asarray(end_xy, dtype=float)[:2]
    ab = b - a
    length2 = float(ab @ ab)
    t = np.zeros_like(cx) if length2 == 0.0 else np.clip(
        ((cx - a[0]) * ab[0] + (cy - a[1]) * ab[1]) / length2, 0.0, 1.0)
    distance = np.hypot(cx - (a[0] + t * ab[0]), cy - (a[1] + t * ab[1]))
    near = distance <= radius + cell / np.sqrt(2.0)  # the cell's nearest corner
    return float(heightmap[near].max()) if near.any() else 0.0


def entry_points(release_xy: Sequence[float], toward_xy: Sequence[float],
                 container: ContainerSpec, inset: float, step: float = 0.04,
                 count: int = 8) -> list[np.ndarray]:
    """Points [m] (container frame) from ``release_xy`` toward ``toward_xy`` (the robot's
    base), ``step`` apart, at least ``inset`` inside the walls, nearest first; points the
    inset pushes together are given once. Empty when the container is narrower than twice
    the inset."""
    lo = np.array([inset, inset])
    hi = np.array([container.width - inset, container.depth - inset])
    if np.any(hi < lo):
        return []
    start = np.asarray(release_xy, dtype=float)[:2]
    direction = np.asarray(toward_xy, dtype=float)[:2] - start
    norm = float(np.linalg.norm(direction))
    direction = direction / norm if norm > 0 else np.zeros(2)
    points: list[np.ndarray] = []
    for k in range(1, count + 1):
        point = np.clip(start + k * step * direction, lo, hi)
        if not points or np.linalg.norm(point - points[-1]) > 1e-6:
            points.append(point)
    return points
