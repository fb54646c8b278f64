"""Room for the suction tool at a release pose, read from the container heightmap.

The tool comes straight down onto the held object's suction point. Its cup is wider than a
narrow object's top (a bottle neck, a lying pen), so on the way down it can catch a wall or
a taller neighbour the object itself clears. A release pose has room when no wall and no
heightmap cell lies within the cup's radius (plus a margin) of the suction point above the
cup face.
"""

from __future__ import annotations

import numpy as np

from planner.container import ContainerSpec

TOOL_ROOM_MARGIN = 0.003
"""Clearance [m] kept between the cup's rim and walls or neighbours (arm tracking error)."""


def tool_has_room(heightmap: np.ndarray, container: ContainerSpec, xy: tuple[float, float],
                  cup_face_z: float, cup_radius: float,
                  margin: float = TOOL_ROOM_MARGIN) -> bool:
    """Whether the cup can come down to ``cup_face_z`` above ``xy`` without a collision.

    Args:
        heightmap: container heightmap ``float32[X, Y]`` in [m] (the scan the plan used).
        container: the container (grid and wall positions).
        xy: suction point in the container frame [m].
        cup_face_z: height [m] of the cup's face at the release, container frame.
        cup_radius: radius [m] of the suction cup.
        margin: extra clearance [m] around the cup.

    Returns:
        False if the cup's disc (radius + margin) crosses a wall, or covers part of a cell
        whose height is above the cup face.
    """
    reach = cup_radius + margin
    x, y = float(xy[0]), float(xy[1])
    if x - reach < 0.0 or y - reach < 0.0 or x + reach > container.width \
            or y + reach > container.depth:
        return False
    cell = container.cell_xy
    nx, ny = heightmap.shape
    lo_x, lo_y = np.arange(nx) * cell, np.arange(ny) * cell
    # distance from the point to the nearest point of each cell's square
    dx = np.maximum(np.maximum(lo_x - x, x - (lo_x + cell)), 0.0)
    dy = np.maximum(np.maximum(lo_y - y, y - (lo_y + cell)), 0.0)
    under = dx[:, None] ** 2 + dy[None, :] ** 2 < reach**2
    return bool(np.all(heightmap[under] <= cup_face_z + 1e-6))  # float32 heights
