"""``twin.lowpoly``: the decimated Panda renders like the full one and keeps its physics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from twin.cell import HOME_QPOS, build_cell
from twin.lowpoly import VISUAL_GROUP, decimate_visual_meshes


def _mesh_faces(model: mujoco.MjModel, group: int) -> dict[str, np.ndarray]:
    """Triangles (as vertex coordinates) of the arm's meshes used by geoms of ``group``."""
    out = {}
    for g in range(model.ngeom):
        mesh = int(model.geom_dataid[g])
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_group[g] == group \
                and model.mesh(mesh).name.startswith("panda/"):
            verts = model.mesh_vert[model.mesh_vertadr[mesh]:][:model.mesh_vertnum[mesh]]
            faces = model.mesh_face[model.mesh_faceadr[mesh]:][:model.mesh_facenum[mesh]]
            out[model.mesh(mesh).name] = verts[faces]
    return out


def _render(model: mujoco.MjModel) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:7] = HOME_QPOS
    mujoco.mj_kinematics(model, data)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.2, 0.0, 0.45)
    camera.distance, camera.azimuth, camera.elevation = 1.4, 150.0, -25.0
    with mujoco.Renderer(model, 240, 320) as renderer:
        renderer.update_scene(data, camera=camera)
        return renderer.render().astype(int)


@pytest.fixture(scope="module")
def models() -> tuple[mujoco.MjModel, mujoco.MjModel, object]:
    """The cell at full detail, the cell with a decimated arm and the decimation record."""
    cell = build_cell()
    full = cell.spec.copy().compile()
    result = decimate_visual_meshes(cell.spec, full, "panda/", keep=0.3, min_faces=400)
    return full, cell.spec.compile(), result


def test_arm_triangles_are_reduced(models) -> None:
    full, low, result = models
    before, after = _mesh_faces(full, VISUAL_GROUP), _mesh_faces(low, VISUAL_GROUP)
    assert result.faces_before == sum(len(f) for f in before.values()) > 100_000
    assert result.faces_after == sum(len(f) for f in after.values())
    assert result.faces_after < 0.35 * result.faces_before
    assert result.meshes == sum(len(f) >= 400 for f in before.values())
    small = [name for name, faces in before.items() if len(faces) < 400]
    assert small and all(np.array_equal(before[n], after[n]) for n in small)


def test_collision_meshes_are_untouched(models) -> None:
    full, low, _ = models
    before, after = _mesh_faces(full, 3), _mesh_faces(low, 3)
    assert before and before.keys() == after.keys()
    assert all(np.array_equal(before[n], after[n]) for n in before)


def test_decimated_arm_renders_like_the_full_arm(models) -> None:
    full, low, _ = models
    a, b = _render(full), _render(low)
    assert a.std() > 10
    diff = np.abs(a - b).max(axis=-1)
    assert diff.mean() < 2.0
    assert (diff > 60).mean() < 0.01


def test_decimation_is_deterministic() -> None:
    verts = []
    for _ in range(2):
        cell = build_cell()
        decimate_visual_meshes(cell.spec, cell.spec.copy().compile(), "panda/", 0.3, 400)
        verts.append(np.concatenate([np.asarray(m.uservert) for m in cell.spec.meshes
                                     if m.name.startswith("panda/") and not m.file]))
    assert len(verts[0]) > 0 and np.array_equal(verts[0], verts[1])
