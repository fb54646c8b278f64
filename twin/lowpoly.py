"""Lighter display meshes for software rendering: quadric decimation of a model's visual meshes.

Menagerie's Panda draws about 126,000 triangles, most of the geometry of a cell frame; with
software OpenGL (llvmpipe) every render pass transforms them all, and shadows add two passes.
:func:`decimate_visual_meshes` replaces the visual (group 2, untextured) meshes under a name
prefix by quadric-decimated copies in an uncompiled :class:`mujoco.MjSpec`, with smooth vertex
normals (MuJoCo's crease-preserving default shades the coarser triangles in streaks). Collision
meshes, and so the recorded physics, are untouched; the decimation is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

VISUAL_GROUP = 2
WELD_DECIMALS = 6  # vertices equal to 1e-6 m (files split them at normal seams) are welded


@dataclass(frozen=True)
class Decimation:
    """What :func:`decimate_visual_meshes` did.

    Attributes:
        meshes: number of meshes replaced.
        faces_before: triangles of the considered visual meshes before.
        faces_after: their triangles after.
    """

    meshes: int
    faces_before: int
    faces_after: int


def decimate_visual_meshes(spec: mujoco.MjSpec, reference: mujoco.MjModel, prefix: str,
                           keep: float, min_faces: int) -> Decimation:
    """Replaces the visual meshes named ``prefix...`` in ``spec`` by decimated copies.

    Args:
        spec: the spec to edit; it must not have been compiled itself (MuJoCo then keeps the
            file-loaded data), compile a ``spec.copy()`` for ``reference`` instead.
        reference: a model compiled from the same meshes; the vertices are read from it.
        prefix: only meshes whose name starts with it (e.g. ``"panda/"``).
        keep: fraction of the triangles to keep, in (0, 1].
        min_faces: meshes with fewer triangles are left as they are.
    """
    names = {g.meshname for g in spec.geoms
             if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.group == VISUAL_GROUP
             and g.meshname.startswith(prefix)}
    replaced = before = after = 0
    for name in sorted(names):
        mesh_id = reference.mesh(name).id
        faces = int(reference.mesh_facenum[mesh_id])
        before += faces
        if faces < min_faces or keep >= 1.0 or reference.mesh_texcoordnum[mesh_id]:
            after += faces
            continue
        vertices, triangles = _decimate(*_asset_mesh(reference, mesh_id), keep)
        mesh = spec.mesh(name)
        mesh.file = ""
        mesh.uservert = vertices.ravel().tolist()
        mesh.userface = triangles.ravel().tolist()
        mesh.smoothnormal = True
        replaced, after = replaced + 1, after + len(triangles)
    return Decimation(meshes=replaced, faces_before=before, faces_after=after)


def _asset_mesh(model: mujoco.MjModel, mesh_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices in the mesh file's frame (MuJoCo stores them recentred) and triangles."""
    start, count = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
    vertices = model.mesh_vert[start:start + count].astype(float)
    start, count = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
    triangles = model.mesh_face[start:start + count]
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, model.mesh_quat[mesh_id])
    return vertices @ rotation.reshape(3, 3).T + model.mesh_pos[mesh_id], triangles


def _decimate(vertices: np.ndarray, triangles: np.ndarray,
              keep: float) -> tuple[np.ndarray, np.ndarray]:
    """Welds coincident vertices (files split them at normal seams), then decimates."""
    import fast_simplification

    welded, index = np.unique(np.round(vertices, WELD_DECIMALS), axis=0, return_inverse=True)
    points, faces = fast_simplification.simplify(
        welded.astype(np.float32), index.reshape(-1)[triangles].astype(np.int32),
        target_reduction=1.0 - keep)
    return np.asarray(points, float), np.asarray(faces, int)
