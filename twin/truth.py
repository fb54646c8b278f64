"""The analytic heightmap of the settled scene: what a perfect top-down scan would give."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.cell_max import cell_max_points

if TYPE_CHECKING:
    from twin.physics import PhysicsExecutor


def settled_heightmap(executor: PhysicsExecutor, margin: float = 0.0) -> np.ndarray:
    """Each cell's highest point of the objects in the container at their simulated poses.

    The objects are their visual meshes (what the camera renders; the hulls of objects
    without one), exact over each cell's interior (:func:`planner.cell_max.cell_max_heights`).

    Args:
        executor: a :class:`twin.physics.PhysicsExecutor` (or robot executor) between steps.
        margin: with a margin [m], over each cell shrunk by that much (the convention of a
            scan with that cell margin).

    Returns:
        ``float64[nx, ny]`` heights [m], clipped to the container.
    """
    return settled_tops(executor, margin)[0]


def settled_tops(executor: PhysicsExecutor, margin: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`settled_heightmap` and where each cell's highest point is.

    Returns:
        ``float64[nx, ny]`` heights [m] and ``float64[nx, ny, 3]`` the highest points in the
        container frame [m]: on the floor at the cell centre where no object is over it.
    """
    container = executor.cell.container
    inverse = np.linalg.inv(executor.cell.T_world_container)
    top = np.zeros(container.grid_shape)
    centres = (np.stack(np.indices(container.grid_shape), axis=-1) + 0.5) * container.cell_xy
    where = np.concatenate([centres, np.zeros((*container.grid_shape, 1))], axis=-1)
    for index in executor.snapshot()["sim_placed"]:  # the objects in the container
        body = executor.data.body(executor.bodies[index])
        rotation = inverse[:3, :3] @ body.xmat.reshape(3, 3)
        offset = inverse[:3, :3] @ body.xpos + inverse[:3, 3]
        obj = executor.objects[index]
        for mesh in (obj.hulls if obj.visual is None else (obj.visual,)):
            v = np.asarray(mesh.vertices) @ rotation.T + offset
            heights, points = cell_max_points(v, np.asarray(mesh.faces), container.grid_shape,
                                              container.cell_xy, margin)
            higher = heights > top
            top[higher], where[higher] = heights[higher], points[higher]
    where[..., 2] = np.clip(where[..., 2], 0.0, container.height)
    return np.clip(top, 0.0, container.height), where
