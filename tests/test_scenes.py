"""Model tests for scenes/ and the assembled cell: real MuJoCo, real offscreen rendering."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from planner.container import ContainerSpec
from planner.depth import DepthFrame
from planner.errors import InvalidInputError
from planner.scan import ScanResult
from twin.camera import ScanCamera
from twin.cell import HOME_QPOS, CameraSpec, Cell, CellLayout, build_cell, rotation_about_z
from twin.robot import SCAN_QPOS

ROOT = Path(__file__).resolve().parents[1]


def _warnings(data: mujoco.MjData) -> list[str]:
    return [mujoco.mjtWarning(i).name for i in range(len(data.warning)) if data.warning[i].number]


def _step(model: mujoco.MjModel, data: mujoco.MjData, seconds: float) -> None:
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)


@pytest.mark.parametrize("xml", sorted((ROOT / "scenes").glob("*.xml")), ids=lambda p: p.name)
def test_every_scene_file_steps_one_second_without_warnings(xml: Path) -> None:
    model = mujoco.MjModel.from_xml_path(str(xml))
    data = mujoco.MjData(model)
    _step(model, data, 1.0)
    assert _warnings(data) == []


@pytest.mark.parametrize("size", ["0.32x0.32x0.30", "0.45x0.32x0.20"])
def test_assembled_cell_holds_still_at_home(size: str) -> None:
    container = ContainerSpec.parse(size)
    cell = build_cell(container)
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    start = data.site(Cell.TOOL_SITE).xpos.copy()
    np.testing.assert_allclose(data.site(Cell.TOOL_SITE).xmat.reshape(3, 3)[:, 2], [0, 0, -1],
                               atol=1e-6)  # the cup faces down at home
    _step(model, data, 1.0)
    assert _warnings(data) == []
    assert np.linalg.norm(data.site(Cell.TOOL_SITE).xpos - start) < 0.02
    np.testing.assert_allclose(data.qpos[:7], HOME_QPOS, atol=0.05)


@pytest.mark.parametrize(("yaw", "slope"), [(0.0, 0.0), (0.7, 0.0), (-0.3, 6.0)])
def test_container_walls_match_the_spec(yaw: float, slope: float) -> None:
    container = ContainerSpec.parse("0.45x0.32x0.20")
    cell = build_cell(container, CellLayout(container_yaw=yaw, wall_slope_deg=slope))
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    T_container_world = np.linalg.inv(cell.T_world_container)

    def in_container(point: np.ndarray) -> np.ndarray:
        return T_container_world[:3, :3] @ point + T_container_world[:3, 3]

    def inner_face(name: str) -> tuple[np.ndarray, np.ndarray]:
        """Foot and top of the wall's inner face (centre line), container frame."""
        geom, size = data.geom(name), model.geom(name).size
        axes = geom.xmat.reshape(3, 3)
        centre = geom.xpos - axes[:, 0] * size[0]  # the box's x axis points outwards
        return in_container(centre - axes[:, 2] * size[2]), in_container(
            centre + axes[:, 2] * size[2])

    lean = container.height * np.tan(np.radians(slope))
    expected = {"container_wall_x0": (0, 0.0, -1), "container_wall_x1": (0, container.width, 1),
                "container_wall_y0": (1, 0.0, -1), "container_wall_y1": (1, container.depth, 1)}
    for name, (axis, at, outward) in expected.items():
        foot, top = inner_face(name)
        assert foot[axis] == pytest.approx(at, abs=1e-9)
        assert foot[2] == pytest.approx(0.0, abs=1e-9)
        assert top[axis] == pytest.approx(at + outward * lean, abs=1e-9)
        assert top[2] == pytest.approx(container.height, abs=1e-9)
    floor = data.geom("container_floor")
    floor_half_z = model.geom("container_floor").size[2]
    top_of_floor = floor.xpos + floor.xmat.reshape(3, 3)[:, 2] * floor_half_z
    assert in_container(top_of_floor)[2] == pytest.approx(0.0, abs=1e-9)


def test_layout_from_a_container_pose_round_trips() -> None:
    container = ContainerSpec.parse("0.45x0.32x0.20")
    T = np.eye(4)
    T[:3, :3] = rotation_about_z(0.4)
    T[:3, 3] = [0.35, -0.2, -0.05]
    layout = CellLayout.from_container_pose(T, container)
    np.testing.assert_allclose(layout.T_world_container(container), T, atol=1e-12)
    tilted = T.copy()
    tilted[:3, :3] = tilted[:3, :3] @ np.array(
        [[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    with pytest.raises(InvalidInputError, match=r"tilts its floor by 5\.7 deg"):
        CellLayout.from_container_pose(tilted, container)


def test_scan_camera_renders_the_empty_container_floor() -> None:
    cell = build_cell()
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qpos[0] = np.pi / 2  # swing the arm out of the camera's view
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, cell.camera.height, cell.camera.width) as renderer:
        renderer.enable_depth_rendering()
        renderer.update_scene(data, camera=Cell.CAMERA)
        depth = renderer.render()
        renderer.disable_depth_rendering()
        renderer.update_scene(data, camera=Cell.CAMERA)
        rgb = renderer.render()
    expected = data.cam(Cell.CAMERA).xpos[2] - cell.T_world_container[2, 3]
    h, w = depth.shape
    centre = depth[h // 2 - 5:h // 2 + 5, w // 2 - 5:w // 2 + 5]
    np.testing.assert_allclose(centre, expected, atol=0.003)
    assert depth.min() < expected - 0.25  # the rims are closer than the floor
    assert rgb.std() > 5  # an image with content, not a blank frame


def _scan_with_the_arm_parked(cell: Cell) -> tuple[list[DepthFrame], ScanResult]:
    """Every scan camera's frame of ``cell`` with the arm at its scan pose, and the scan."""
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qpos[:7] = SCAN_QPOS
    mujoco.mj_forward(model, data)
    with ScanCamera(cell, model) as cameras:
        return cameras.frames(data), cameras.scan(data)


def test_every_scan_view_sees_the_empty_container_clear_of_the_parked_arm() -> None:
    camera = CameraSpec(views=((0.0, 0.0), (-0.1, -0.1), (0.1, 0.1), (-0.1, 0.1), (0.1, -0.1)))
    frames, scan = _scan_with_the_arm_parked(build_cell(camera=camera))
    assert len(frames) == 5 and len({f.T_container_camera[0, 3] for f in frames}) == 3
    assert scan.observed.all()
    np.testing.assert_allclose(scan.heightmap, 0.0, atol=1e-3)


def test_the_scan_camera_frames_the_container_or_the_cell_is_an_error() -> None:
    wide = ContainerSpec(width=0.45, depth=0.32, height=0.20)  # the other size
    cell = build_cell(wide)
    half_x, half_y = cell.camera.footprint(cell.camera.height_above_rim)
    assert half_x >= 0.225 and half_y >= 0.16  # its rim fits the default image...
    _, scan = _scan_with_the_arm_parked(cell)
    assert scan.observed.all()  # ...which really shows all of its floor, the long side along x
    np.testing.assert_allclose(scan.heightmap, 0.0, atol=1e-3)
    with pytest.raises(InvalidInputError, match="part of the 32 x 45 cm container is outside"):
        build_cell(ContainerSpec(width=0.32, depth=0.45, height=0.20))
    with pytest.raises(InvalidInputError, match="part of the 60 x 40 cm container is outside"):
        build_cell(ContainerSpec(width=0.60, depth=0.40, height=0.30))
    corners = ((-0.1, -0.1), (0.1, 0.1), (-0.1, 0.1), (0.1, -0.1))
    build_cell(camera=CameraSpec(views=corners))  # together the four narrow views see it all
    with pytest.raises(InvalidInputError, match="is outside every scan camera's image"):
        build_cell(camera=CameraSpec(views=corners[:2]))
    # Two views side by side leaving a 1 mm strip between 1.5 and 2.5 mm off the centre,
    # no cell corner in it: the check tests the footprints' own edges too.
    strip = ((0.0015 - half_x, 0.0), (0.0025 + half_x, 0.0))
    with pytest.raises(InvalidInputError, match="is outside every scan camera's image"):
        build_cell(camera=CameraSpec(views=strip))
    build_cell(camera=CameraSpec(views=((0.002 - half_x, 0.0), (0.002 + half_x, 0.0))))
    for bad, message in (({"fovy_deg": 0.5}, "field of view"), ({"fovy_deg": np.nan}, "field"),
                         ({"height_above_rim": 20.0}, "above the rim"),
                         ({"width": 4}, "each side must be")):
        with pytest.raises(InvalidInputError, match=message):
            CameraSpec(**bad)
