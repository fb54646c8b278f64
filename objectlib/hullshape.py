"""Planner shapes rasterised from an object's collision hulls.

The planner and the physics twin should see one geometry: the hulls the simulation collides
with. So the top and bottom heightmaps of an imported object are rasterised from the union of
its convex hulls (where hulls bridge a dent of the scan, the planner is conservative), while
the volume and centre of mass stay those of the mesh (the hulls overlap and slightly
over-fill it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from objectlib.quality import concatenate
from planner.container import ContainerSpec
from planner.meshgen import TriangleMesh, rotation_z
from planner.rasterize import shape_from_mesh
from planner.rests import UPRIGHT, Quaternion, quaternion_matrix, resting_poses
from planner.shapes import DEFAULT_YAWS, ObjectShape


def shape_from_hulls(hulls: Sequence[TriangleMesh], name: str, container: ContainerSpec,
                     com: np.ndarray, volume: float, yaws: Sequence[float] = DEFAULT_YAWS,
                     metadata: dict | None = None, clearance: float = 0.0,
                     rests: Sequence[Quaternion] = (UPRIGHT,)) -> ObjectShape:
    """The planner shape of the union of ``hulls``, with the mesh's volume and COM.

    Args:
        hulls: convex hulls in the object frame [m].
        name: object name.
        container: container whose grid is used.
        com: ``float[3]`` centre of mass in the object frame [m].
        volume: object volume [m^3] (the mesh's, not the hulls').
        yaws: in-plane rotations [rad].
        metadata: copied into the shape.
        clearance: footprint slack [m] (see :func:`planner.rasterize.shape_from_mesh`).
        rests: resting poses, the upright one first (see ``shape_from_mesh``).

    Raises:
        planner.errors.InvalidInputError: no hulls, or they enclose no volume.
        planner.errors.ObjectTooLargeError: the hulls fit the container at no yaw.
    """
    shape = shape_from_mesh(concatenate(hulls), name, container, yaws, metadata=metadata,
                            clearance=clearance, rests=rests)
    centre = np.asarray(com, dtype=np.float64)
    orientations = []
    for o in shape.orientations:  # the shape's grid frame is the object frame turned, shifted
        turned = rotation_z(o.yaw) @ quaternion_matrix(o.rest) @ centre
        x, y = turned[:2] + np.asarray(o.origin[:2])
        orientations.append(replace(o, com_xy=(float(x), float(y))))
    return replace(shape, volume=float(volume), orientations=tuple(orientations))


def object_shape(name: str, mesh: TriangleMesh, hulls: Sequence[TriangleMesh],
                 container: ContainerSpec, yaws: Sequence[float] = DEFAULT_YAWS,
                 metadata: dict | None = None, clearance: float = 0.0,
                 rests: bool | Sequence[Quaternion] = False) -> ObjectShape:
    """The planner shape of an object: from its ``hulls``, or from ``mesh`` if it has none.
    With ``rests`` True it also gets the resting poses besides the upright one that ``mesh``
    has (:func:`planner.rests.resting_poses`); a sequence of poses names them (a run's
    record of what it planned with: the rule may have changed since), upright or not.

    Raises:
        planner.errors.InvalidInputError: unusable geometry.
        planner.errors.ObjectTooLargeError: the object fits the container at no yaw.
    """
    if isinstance(rests, bool):
        poses = resting_poses(mesh, container.cell_z) if rests else (UPRIGHT,)
    else:
        poses = (UPRIGHT, *dict.fromkeys(tuple(float(v) for v in q) for q in rests
                                         if tuple(q) != UPRIGHT))
    if not hulls:
        return shape_from_mesh(mesh, name, container, yaws, metadata=metadata,
                               clearance=clearance, rests=poses)
    return shape_from_hulls(hulls, name, container, mesh.centroid, mesh.volume, yaws,
                            metadata, clearance, poses)
