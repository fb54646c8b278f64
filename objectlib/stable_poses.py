"""Candidate stable resting poses of an object, as rotations of its input frame.

Holds :func:`upright_rotations` (trimesh's most probable stable poses, or the file's own
orientation), the turn about z that axis-aligns a pose's footprint and :func:`normalized`,
which sets a rotated mesh upright on the floor with its footprint centred at x = y = 0.
:mod:`objectlib.pose` measures and scores these candidates.
"""

from __future__ import annotations

import math

import numpy as np

from planner.meshgen import TriangleMesh, rotation_z

_MAX_POSES = 8
_UP_COS = math.cos(math.radians(3.0))


def normalized(mesh: TriangleMesh, rotation: np.ndarray) -> tuple[TriangleMesh, np.ndarray]:
    """``mesh`` turned by ``rotation``, then shifted to rest on z = 0 centred in x and y, and
    the 4x4 transform that does it."""
    v = mesh.vertices @ rotation.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = rotation, shift
    return mesh.transformed(rotation, shift), transform


def _yaw_aligned(mesh: TriangleMesh, rotation: np.ndarray) -> np.ndarray:
    """``rotation`` followed by the turn about z that axis-aligns the footprint rectangle."""
    import trimesh

    xy = (mesh.vertices @ rotation.T)[:, :2]
    try:
        frame, _ = trimesh.bounds.oriented_bounds_2D(xy)
    except Exception:  # degenerate footprint: keep the yaw
        return rotation
    theta = math.atan2(frame[1, 0], frame[0, 0])
    return rotation_z(theta) @ rotation


def upright_rotations(mesh: TriangleMesh, upright: object) -> list[tuple[np.ndarray, float, bool]]:
    """(rotation, probability, is the file's orientation) of each candidate pose."""
    import trimesh

    if upright is not None:
        rotation = np.eye(3) if isinstance(upright, str) else np.asarray(upright, np.float64)
        return [(rotation, 1.0, True)]
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    poses, probs = trimesh.poses.compute_stable_poses(tm, n_samples=1)
    out: list[tuple[np.ndarray, float, bool]] = []
    for i in np.argsort(-np.asarray(probs))[:_MAX_POSES]:
        rot = np.asarray(poses[i])[:3, :3]
        if rot[2] @ np.array([0.0, 0.0, 1.0]) >= _UP_COS:
            out.insert(0, (np.eye(3), float(probs[i]), True))
        else:
            out.append((_yaw_aligned(mesh, rot), float(probs[i]), False))
    return out or [(np.eye(3), 1.0, True)]
