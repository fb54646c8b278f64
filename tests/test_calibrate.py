"""realcell.calibrate: the container's pose from the frame itself, on a twin-rendered cell.

Real MuJoCo rendering: a 45 x 32 x 20 cm tote with walls leaning 5 deg outwards, turned
0.2 rad in the world, a D435-like camera 0.5 m above the rim, boxes covering most of the
floor. The reported camera pose is off by 3 mm and 1 deg (a hand-eye calibration's error:
1 deg moves the floor 12 mm 0.7 m away), the depth carries 1.5 mm noise, 15 % missing
pixels and a few speckles.
"""

from __future__ import annotations

import argparse
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest
from rich.console import Console

from planner.container import ContainerSpec
from planner.depth import DepthFrame
from planner.errors import InvalidInputError
from planner.scan import heightmap_from_frames
from realcell.calibrate import (
    FEATURES,
    CalibrationError,
    calibrate_container_pose,
    refine_container_pose,
)
from realcell.poses import gl_from_optical, invert, parse_pose, pose_record
from sdfpack.calibrate_cli import add_calibrate_arguments, run_calibrate
from twin.camera import ScanCamera
from twin.cell import CameraSpec, CellLayout, build_cell

TOTE = ContainerSpec.parse("0.45x0.32x0.20")
SIZE = (TOTE.width, TOTE.depth, TOTE.height)
BOXES = (  # (x0, y0, x1, y1, top) in the container frame [m]: 70 % of the floor
    (0.000, 0.000, 0.160, 0.120, 0.080),
    (0.200, 0.080, 0.420, 0.300, 0.150),
    (0.020, 0.170, 0.170, 0.320, 0.050),
    (0.300, 0.000, 0.450, 0.070, 0.120),
)
CORNERS = np.array([[x, y, z, 1.0] for x in (0.0, TOTE.width) for y in (0.0, TOTE.depth)
                    for z in (0.0, TOTE.height)]).T


@dataclass(frozen=True)
class Scene:
    """Clean depth images of the tote with and without the boxes, and the true poses."""

    full: np.ndarray
    empty: np.ndarray
    intrinsics: np.ndarray
    T_container_camera: np.ndarray
    T_world_container: np.ndarray

    @property
    def T_world_optical(self) -> np.ndarray:
        return gl_from_optical(self.T_world_container @ self.T_container_camera)

    def camera_in(self, T_world_container: np.ndarray) -> np.ndarray:
        """The camera's pose in a container frame at ``T_world_container``."""
        return invert(T_world_container) @ self.T_world_container @ self.T_container_camera


@pytest.fixture(scope="module")
def scene() -> Scene:
    return render_scene()


def render_scene() -> Scene:
    """Renders the tote with the boxes, then without."""
    layout = CellLayout(wall_slope_deg=5.0, container_yaw=0.2)
    cell = build_cell(TOTE, layout, CameraSpec.d435(height_above_rim=0.5))
    T = cell.T_world_container
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, T[:3, :3].ravel())
    for k, (x0, y0, x1, y1, top) in enumerate(BOXES):
        centre = T[:3, :3] @ [(x0 + x1) / 2, (y0 + y1) / 2, top / 2] + T[:3, 3]
        cell.spec.worldbody.add_geom(name=f"box{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                     size=[(x1 - x0) / 2, (y1 - y0) / 2, top / 2],
                                     pos=centre.tolist(), quat=quat.tolist())
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qpos[0] = np.pi / 2  # the arm out of view
    mujoco.mj_forward(model, data)
    with ScanCamera(cell, model) as camera:
        full = camera.depth(data)
        for k in range(len(BOXES)):  # the same cell emptied
            model.geom(f"box{k}").pos[2] -= 10.0
        mujoco.mj_forward(model, data)
        empty = camera.depth(data)
        return Scene(full, empty, cell.camera.intrinsics(), camera.T_container_camera(data), T)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _turn(axis: np.ndarray, degrees: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = math.radians(degrees)
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * k @ k


def _camera_off(T: np.ndarray, rng: np.random.Generator, metres: float,
                degrees: float) -> np.ndarray:
    """The camera pose turned about its own centre and moved, in random directions."""
    off = T.copy()
    off[:3, :3] = _turn(_unit(rng), degrees) @ T[:3, :3]
    off[:3, 3] += metres * _unit(rng)
    return off


def _container_off(T: np.ndarray, rng: np.random.Generator, metres: float,
                   degrees: float) -> np.ndarray:
    """The container pose turned about its floor centre and moved, in random directions."""
    centre = np.array([TOTE.width / 2, TOTE.depth / 2, 0.0])
    R = _turn(_unit(rng), degrees)
    local = np.eye(4)
    local[:3, :3] = R
    local[:3, 3] = centre - R @ centre
    moved = T @ local
    moved[:3, 3] += metres * _unit(rng)
    return moved


def _noisy(depth: np.ndarray, rng: np.random.Generator, sigma: float = 0.0015,
           missing: float = 0.15, speckles: float = 0.002) -> np.ndarray:
    """Gaussian depth noise, missing pixels (NaN) and a few outliers 2-10 cm off."""
    noisy = depth + rng.normal(0.0, sigma, depth.shape)
    speckled = rng.random(depth.shape) < speckles
    noisy[speckled] += rng.choice([-1.0, 1.0], int(speckled.sum())) * rng.uniform(
        0.02, 0.10, int(speckled.sum()))
    noisy[rng.random(depth.shape) < missing] = np.nan
    return noisy.astype(np.float32)


def _errors(T: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Camera centre error [m], orientation error [deg] and the largest distance a
    container corner (floor and rim) lands from where it is [m]."""
    R = T[:3, :3] @ truth[:3, :3].T
    angle = math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    moved = (T @ invert(truth) @ CORNERS)[:3] - CORNERS[:3]
    return (float(np.linalg.norm(T[:3, 3] - truth[:3, 3])), angle,
            float(np.linalg.norm(moved, axis=0).max()))


@pytest.mark.parametrize(("seed", "slope"), [(0, None), (1, 5.0)])
def test_refine_corrects_a_camera_pose_3mm_and_1deg_off(scene: Scene, seed: int,
                                                        slope: float | None) -> None:
    rng = np.random.default_rng(seed)
    guess = _camera_off(scene.T_container_camera, rng, 0.003, 1.0)
    assert _errors(guess, scene.T_container_camera)[2] > 0.006  # a 1 deg error: cm on the floor
    frame = DepthFrame(_noisy(scene.full, rng), scene.intrinsics, guess)
    fit = refine_container_pose([frame], SIZE, wall_slope_deg=slope)
    centre, angle, shift = _errors(fit.T_container_camera, scene.T_container_camera)
    # measured (seeds 0-9, this noise and D435-like noise): < 0.15 mm, < 0.01 deg, < 0.1 mm
    assert centre < 0.0005 and angle < 0.05 and shift < 0.001, (centre, angle, shift)
    assert fit.wall_slope_deg == pytest.approx(5.0, abs=0.1)
    assert fit.features == FEATURES  # the uncovered floor helps too
    assert fit.rotation_deg == pytest.approx(1.0, abs=0.05)
    np.testing.assert_allclose(fit.translation, scene.T_container_camera[:3, 3] - guess[:3, 3],
                               atol=0.0005)
    assert fit.rms < 0.002 and min(fit.points.values()) > 1000
    np.testing.assert_array_equal(fit.applied([frame])[0].T_container_camera,
                                  fit.T_container_camera)


def test_the_refined_pose_gives_the_true_poses_heightmap(scene: Scene) -> None:
    rng = np.random.default_rng(7)
    guess = _camera_off(scene.T_container_camera, rng, 0.003, 1.0)
    depth = _noisy(scene.full, rng)
    frames = [DepthFrame(depth, scene.intrinsics, guess)]
    fit = refine_container_pose(frames, TOTE)
    truth = heightmap_from_frames([DepthFrame(depth, scene.intrinsics,
                                              scene.T_container_camera)], TOTE).heightmap
    off = heightmap_from_frames(frames, TOTE).heightmap
    fitted = heightmap_from_frames(fit.applied(frames), TOTE).heightmap
    assert np.mean(np.abs(off - truth) <= TOTE.cell_z) < 0.95  # box edges a cell off
    assert np.mean(np.abs(fitted - truth) <= TOTE.cell_z) > 0.995


def test_calibrate_finds_an_empty_totes_pose_from_a_guess_3cm_and_5deg_off(
        scene: Scene) -> None:
    rng = np.random.default_rng(2)
    guess = _container_off(scene.T_world_container, rng, 0.03, 5.0)
    calibration = calibrate_container_pose([_noisy(scene.empty, rng)], scene.intrinsics, TOTE,
                                           guess, scene.T_world_optical)
    _, angle, shift = _errors(scene.camera_in(calibration.T_base_container),
                              scene.T_container_camera)
    assert angle < 0.05 and shift < 0.001, (angle, shift)
    assert calibration.rotation_deg == pytest.approx(5.0, abs=0.05)
    assert np.linalg.norm(calibration.translation) == pytest.approx(0.03, abs=0.001)
    assert calibration.fit.points["floor"] > 20000


@pytest.mark.parametrize("frame", ["empty.npy", None])
def test_calibrate_cli_writes_the_pose_to_paste_into_the_job(scene: Scene, tmp_path: Path,
                                                             frame: str | None) -> None:
    """From the empty tote's frame (--frame), or the job's own frame of the filled tote
    (30 % of its floor in view), 4 cm and 8 deg off."""
    rng = np.random.default_rng(4)
    guess = _container_off(scene.T_world_container, rng, 0.04, 8.0)
    np.save(tmp_path / "empty.npy", _noisy(scene.empty, rng))
    np.save(tmp_path / "full.npy", _noisy(scene.full, rng))
    K = scene.intrinsics.copy()
    K[:2, 2] -= 0.5  # ROS puts pixel centres at integers
    job = {"container": {"size": list(SIZE), "pose": pose_record(guess)},
           "camera": {"info": {"width": 640, "height": 480, "k": K.ravel().tolist()},
                      "pose": pose_record(scene.T_world_optical)},
           "frames": ["full.npy"], "buffer": ["cracker_box"]}
    (tmp_path / "job.json").write_text(json.dumps(job))
    parser = argparse.ArgumentParser()
    add_calibrate_arguments(parser)
    out = tmp_path / "poses" / "container_pose.json"
    argv = [str(tmp_path / "job.json"), "--out", str(out)]
    args = parser.parse_args(argv + (["--frame", str(tmp_path / frame)] if frame else []))
    printed = io.StringIO()
    assert run_calibrate(args, Console(file=printed, width=120)) == 0
    record = json.loads(out.read_text())
    assert set(record) == {"translation", "rotation_xyzw"}
    fitted = parse_pose(record, "container.pose")
    _, angle, shift = _errors(scene.camera_in(fitted), scene.T_container_camera)
    assert angle < 0.05 and shift < 0.001, (angle, shift)
    text = printed.getvalue()
    assert "floor centre moved [mm]" in text and "RMS [mm]" in text and "wall_y1" in text
    assert f"{out}: paste it into job.json as container.pose" in " ".join(text.split())
    assert not list(out.parent.glob("*.tmp"))


def _hidden(scene: Scene, depth: np.ndarray, height: float) -> np.ndarray:
    """``depth`` (of the full tote) with every pixel whose true point is within 2 cm of
    ``height`` [m] NaN."""
    frame = DepthFrame(scene.full, scene.intrinsics, scene.T_container_camera)
    z = frame.image_points(TOTE).grid[..., 2]
    hidden = depth.copy()
    hidden[np.abs(z - height) < 0.02] = np.nan
    return hidden


@pytest.mark.parametrize("case", ["cropped", "rim invalid"])
def test_a_frame_without_the_rim_is_a_one_line_error(scene: Scene, case: str) -> None:
    rng = np.random.default_rng(5)
    guess = _camera_off(scene.T_container_camera, rng, 0.003, 1.0)
    depth = _noisy(scene.full, rng)
    if case == "cropped":  # only the middle of the image: floor and boxes
        cropped = np.full_like(depth, np.nan)
        cropped[120:360, 160:480] = depth[120:360, 160:480]
        depth = cropped
    else:
        depth = _hidden(scene, depth, TOTE.height)
    with pytest.raises(CalibrationError, match=r"^container\.pose: the rim is not visible in "
                       r"the frame: \d+ points near the rim height, 500 needed$"):
        refine_container_pose([DepthFrame(depth, scene.intrinsics, guess)], SIZE)


def test_a_guess_beyond_the_limits_is_rejected(scene: Scene) -> None:
    rng = np.random.default_rng(6)
    guess = _camera_off(scene.T_container_camera, rng, 0.02, 3.0)
    frame = DepthFrame(_noisy(scene.full, rng), scene.intrinsics, guess)
    fit = refine_container_pose([frame], SIZE)  # within the limits: found
    assert _errors(fit.T_container_camera, scene.T_container_camera)[2] < 0.001
    with pytest.raises(CalibrationError, match=r"^container\.pose: the fit moves the camera by "
                       r"\d+ mm and 3\.0 deg from the guess \(at most 30 mm and 2 deg\)"):
        refine_container_pose([frame], SIZE, max_rotation_deg=2.0)


def test_calibrate_needs_the_floor(scene: Scene) -> None:
    rng = np.random.default_rng(8)
    guess = _container_off(scene.T_world_container, rng, 0.03, 5.0)
    no_floor = _hidden(scene, _noisy(scene.full, rng), 0.0)  # only the box tops in the middle
    with pytest.raises(CalibrationError, match=r"^container\.pose: the floor is not visible in "
                       r"the frame: no plane where the guess puts the floor has the rim 20 cm "
                       r"above it \(\d+ points there, 500 needed\); is the tote empty"):
        calibrate_container_pose([no_floor], scene.intrinsics, TOTE, guess,
                                 scene.T_world_optical)


def test_bad_arguments_are_one_line_errors(scene: Scene) -> None:
    frame = DepthFrame(scene.full, scene.intrinsics, scene.T_container_camera)
    other = DepthFrame(scene.full, scene.intrinsics, _camera_off(
        scene.T_container_camera, np.random.default_rng(0), 0.001, 0.1))
    with pytest.raises(InvalidInputError, match=r"rim shape 'flat' is not known\. Available: "
                                                r"square, level"):
        refine_container_pose([frame], SIZE, rim="flat")
    with pytest.raises(InvalidInputError, match="different camera poses"):
        refine_container_pose([frame, other], SIZE)
    with pytest.raises(InvalidInputError, match="container size must be"):
        refine_container_pose([frame], (0.45, 0.32))
    with pytest.raises(InvalidInputError, match=r"wall slope must be in \[0, 30\] deg"):
        refine_container_pose([frame], SIZE, wall_slope_deg=45.0)
    with pytest.raises(InvalidInputError, match="at least one depth frame"):
        refine_container_pose([], SIZE)


def main() -> None:
    """``MUJOCO_GL=egl python tests/test_calibrate.py [SEEDS]``: the errors over SEEDS seeds
    (default 10): refine from 3 mm / 1 deg on the filled tote, calibrate from 3 cm / 5 deg
    on the empty one and from 5 cm / 10 deg on the filled one."""
    import sys

    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    truth = render_scene()
    rows = {"refine, filled, 3 mm / 1 deg": [], "calibrate, empty, 3 cm / 5 deg": [],
            "calibrate, filled, 5 cm / 10 deg": []}
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        guess = _camera_off(truth.T_container_camera, rng, 0.003, 1.0)
        fit = refine_container_pose([DepthFrame(_noisy(truth.full, rng), truth.intrinsics,
                                                guess)], SIZE)
        rows["refine, filled, 3 mm / 1 deg"].append(
            _errors(fit.T_container_camera, truth.T_container_camera))
        for name, depth, metres, degrees in (("calibrate, empty, 3 cm / 5 deg", truth.empty,
                                              0.03, 5.0),
                                             ("calibrate, filled, 5 cm / 10 deg", truth.full,
                                              0.05, 10.0)):
            guess = _container_off(truth.T_world_container, rng, metres, degrees)
            found = calibrate_container_pose([_noisy(depth, rng)], truth.intrinsics, TOTE, guess,
                                             truth.T_world_optical).T_base_container
            rows[name].append(_errors(truth.camera_in(found), truth.T_container_camera))
    print(f"{seeds} seeds; max (median) of: camera centre [mm], orientation [deg], "
          "largest container corner shift [mm]")
    for name, errors in rows.items():
        e = np.array(errors) * [1e3, 1.0, 1e3]
        worst, median = e.max(axis=0), np.median(e, axis=0)
        print(f"{name:34s} " + "  ".join(f"{w:.3f} ({m:.3f})" for w, m in zip(worst, median,
                                                                              strict=True)))


if __name__ == "__main__":
    main()
