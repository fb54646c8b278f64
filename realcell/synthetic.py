"""Real-looking rehearsal jobs rendered by the twin: a stand-in for a real cell.

:class:`SyntheticCell` is a simulated cell playing the real one: a tote with sloped walls,
objects settled in it under physics, a RealSense-like camera over it. :meth:`SyntheticCell.
write_job` renders its depth frame, adds a real sensor's flaws (:mod:`twin.sensor_noise`:
noise growing with distance squared, shadows, flying pixels) and reports the camera pose off
by a few millimetres and a degree, as a hand-eye calibration would, then writes the job
files a real cell would hand over (ROS conventions: optical frame, ``CameraInfo`` names,
16-bit PNG depth in millimetres). The same cell then executes the plan open loop
(:func:`realcell.replay.execute_trajectory`): it is the ground truth the plan is judged by.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from planner.container import ContainerSpec
from planner.meshgen import rotation_z
from planner.packer import Packer, PackerConfig
from planner.shapes import ObjectShape
from realcell.poses import gl_from_optical, pose_record
from realcell.replay import execute_trajectory
from twin.cell import CameraSpec, CellLayout
from twin.physics import ObjectModel
from twin.robot import RobotExecutor
from twin.sensor_noise import SensorNoise, noisy_depth, perturb_extrinsics
from twin.trajectory import JointTrajectory

TOTE = ContainerSpec(width=0.45, depth=0.32, height=0.20)
"""The paper's real tote: 45 x 32 x 20 cm inside."""
TOTE_LAYOUT = CellLayout(container_center_xy=(0.55, 0.0), wall_slope_deg=5.0)
"""The tote in front of the robot, its walls leaning 5 deg outwards."""
D435_OVER_TOTE = CameraSpec.d435(height_above_rim=0.5)
"""A D435's depth lens 0.7 m above the tote's floor (0.5 m above its 20 cm rim)."""


class SyntheticCell:
    """A simulated cell that plays a real one (the robot twin with a real-looking camera)."""

    def __init__(self, objects: Sequence[ObjectModel], container: ContainerSpec = TOTE,
                 layout: CellLayout = TOTE_LAYOUT, camera: CameraSpec = D435_OVER_TOTE) -> None:
        """Builds the cell with one body per object (arrival order)."""
        self.executor = RobotExecutor(list(objects), container, layout, camera=camera)
        self.container = container
        self.executor.reset(container)

    @property
    def T_world_container(self) -> np.ndarray:
        """True 4x4 pose of the container frame in the world (= robot base) frame."""
        return self.executor.cell.T_world_container

    def T_world_pick(self) -> np.ndarray:
        """Where the cell's staging table holds the next object (origin at its bottom)."""
        layout = self.executor.cell.layout
        T = np.eye(4)
        T[:3, 3] = [*layout.staging_center_xy, layout.staging_z]
        return T

    def fill(self, shapes: Sequence[ObjectShape], count: int, method: str = "sdf") -> int:
        """Places the first ``count`` of ``shapes`` with the twin's own planner and camera
        (physics settles them); returns how many were placed."""
        packer = Packer(self.container, PackerConfig(method=method, order="fixed"))
        heightmap = self.executor._take_scan().heightmap
        placed = 0
        for shape in shapes[:count]:
            proposal = packer.propose(heightmap, [shape])
            if proposal.chosen is None:
                continue
            outcome = self.executor.execute(shape, proposal.chosen, proposal)
            heightmap = outcome.heightmap
            placed += bool(outcome.success)
        return placed

    def render(self, rng: np.random.Generator, noise: SensorNoise | None,
               extrinsics_error: tuple[float, float] = (0.003, 1.0)
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A real-looking frame of the scene as it is now (the arm out of view).

        Args:
            rng: randomness of the noise and of the calibration error.
            noise: the sensor's flaws (None: a clean frame).
            extrinsics_error: the reported pose is off by this translation [m] and rotation
                [deg].

        Returns:
            The depth image ``[H, W]`` in [m] (NaN missing), the ROS ``K`` (3x3) and the
            reported 4x4 pose of the optical frame in the base frame.
        """
        camera = self.executor.camera
        frame = camera.frame(self.executor.data)
        depth = np.asarray(frame.depth, dtype=np.float32)
        if noise is not None:
            depth = noisy_depth(depth, frame.intrinsics, rng, noise)
        T_world_gl = self.T_world_container @ frame.T_container_camera
        T_world_optical = gl_from_optical(T_world_gl)  # the flip is its own inverse
        translation, degrees = extrinsics_error
        if translation > 0 or degrees > 0:
            T_world_optical = perturb_extrinsics(T_world_optical, rng, translation, degrees)
        K = np.array(frame.intrinsics, dtype=float)
        K[0, 2] -= 0.5  # ROS puts pixel centres at integers
        K[1, 2] -= 0.5
        return depth, K, T_world_optical

    def write_job(self, folder: str | Path, buffer: Sequence[str], rng: np.random.Generator,
                  noise: SensorNoise | None = None, extrinsics_error: tuple[float, float] = (
                      0.003, 1.0), objects: str = "builtin", name: str = "job.yaml") -> Path:
        """Renders a frame and writes ``job.yaml``, ``camera_info.json`` and ``depth_0.png``
        (16-bit, millimetres) into ``folder``; returns the job file's path."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        depth, K, T_base_optical = self.render(rng, noise, extrinsics_error)
        height, width = depth.shape
        info = {"width": width, "height": height, "k": K.ravel().tolist(), "d": [0.0] * 5,
                "distortion_model": "plumb_bob", "depth_scale": 0.001}
        (folder / "camera_info.json").write_text(json.dumps(info, indent=1))
        millimetres = np.where(np.isfinite(depth), np.rint(depth * 1000.0), 0)
        iio.imwrite(folder / "depth_0.png", np.clip(millimetres, 0, 65535).astype(np.uint16))
        c = self.container
        job = {
            "container": {"size": [c.width, c.depth, c.height],
                          "pose": _rounded(pose_record(self.T_world_container))},
            "camera": {"info": "camera_info.json",
                       "pose": _rounded(pose_record(T_base_optical))},
            "frames": ["depth_0.png"],
            "objects": objects,
            "buffer": list(buffer),
            "method": "sdf",
            "order": "controllable",
            "pick": {"pose": _rounded(pose_record(self.T_world_pick()))},
        }
        path = folder / name
        path.write_text(json.dumps(job, indent=1) if path.suffix == ".json"
                        else _yaml(job))
        return path


    def execute(self, name: str, trajectory: JointTrajectory,
                T_container_object: np.ndarray) -> PlacementCheck:
        """Executes a plan's trajectory open loop (:func:`realcell.replay.
        execute_trajectory`) on the next arrival of ``name``, staged at the pick pose, lets
        it settle and measures it against the planned pose.

        Args:
            name: the object the plan places.
            trajectory: the plan's joint trajectory and suction switches.
            T_container_object: the planned object pose in the (true) container frame.
        """
        executor = self.executor
        index = executor._arrival(name)
        body = executor.bodies[index]
        executor._stage(index)
        replay = execute_trajectory(executor, trajectory, [body])
        executor._moving = index
        settle_time, stable = executor._settle()
        T = self.T_world_container
        planned = T[:3, :3] @ T_container_object[:3, 3] + T[:3, 3]
        outcome = executor._realisation(index, planned, rotation_z(yaw_of(T_container_object)),
                                        settle_time, stable)
        if outcome.in_container:
            executor._placed.append(index)
        executor._moving = None
        return PlacementCheck(attached=replay.attached == body, drift=outcome.position_drift,
                              tilt_deg=math.degrees(outcome.tilt),
                              yaw_error_deg=math.degrees(abs(outcome.yaw_error)),
                              in_container=outcome.in_container,
                              tracking_error=replay.tracking_error)


@dataclass(frozen=True)
class PlacementCheck:
    """How an open-loop execution of a plan came out in the ground-truth cell.

    Attributes:
        attached: the vacuum gripped the planned object.
        drift: settled position minus planned position [m].
        tilt_deg: settled tilt [deg].
        yaw_error_deg: settled yaw minus planned yaw, absolute [deg] (0 for round objects).
        in_container: the object came to rest inside the container.
        tracking_error: largest joint error against the trajectory [rad].
    """

    attached: bool
    drift: float
    tilt_deg: float
    yaw_error_deg: float
    in_container: bool
    tracking_error: float

    def within(self, drift: float = 0.01, degrees: float = 5.0) -> bool:
        """Placed within ``drift`` [m] and ``degrees`` [deg] (tilt and yaw) of the plan."""
        return bool(self.attached and self.in_container and self.drift <= drift
                    and self.tilt_deg <= degrees and self.yaw_error_deg <= degrees)


def _rounded(record: dict) -> dict:
    """A pose record with its numbers rounded to 1e-9 (files people read)."""
    return {k: [round(float(v), 9) + 0.0 for v in values] for k, values in record.items()}


def _yaml(job: dict) -> str:
    import yaml

    return yaml.safe_dump(job, sort_keys=False, default_flow_style=None)


def yaw_of(T: np.ndarray) -> float:
    """Yaw [rad] of a 4x4 pose's x axis about the vertical."""
    return math.atan2(T[1, 0], T[0, 0])
