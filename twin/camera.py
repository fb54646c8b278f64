"""The cell's top-down depth camera: offscreen rendering and scanning into a heightmap."""

from __future__ import annotations

import mujoco
import numpy as np

from planner.scan import DepthFrame, ScanResult
from twin.cell import Cell


class ScanCamera:
    """Renders the scan camera's depth image and turns it into a container heightmap.

    Owns one ``mujoco.Renderer`` (needs ``MUJOCO_GL=egl`` or ``osmesa`` without a screen);
    call :meth:`close` or use it as a context manager.
    """

    def __init__(self, cell: Cell, model: mujoco.MjModel) -> None:
        """Creates the renderer for ``model`` compiled from ``cell``."""
        self.cell = cell
        self.model = model
        self._renderer = mujoco.Renderer(model, cell.camera.height, cell.camera.width)
        self._renderer.enable_depth_rendering()

    def __enter__(self) -> ScanCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Frees the rendering context."""
        self._renderer.close()

    def depth(self, data: mujoco.MjData) -> np.ndarray:
        """Depth image ``float32[H, W]`` along the optical axis in [m]."""
        self._renderer.update_scene(data, camera=Cell.CAMERA)
        return self._renderer.render().copy()

    def T_container_camera(self, data: mujoco.MjData) -> np.ndarray:
        """Pose of the camera in the container frame (4x4)."""
        T_world_camera = np.eye(4)
        T_world_camera[:3, :3] = data.cam(Cell.CAMERA).xmat.reshape(3, 3)
        T_world_camera[:3, 3] = data.cam(Cell.CAMERA).xpos
        return np.linalg.inv(self.cell.T_world_container) @ T_world_camera

    def frame(self, data: mujoco.MjData) -> DepthFrame:
        """Renders a depth frame with the camera's intrinsics and pose."""
        return DepthFrame(self.depth(data), self.cell.camera.intrinsics(),
                          self.T_container_camera(data))

    def scan(self, data: mujoco.MjData) -> ScanResult:
        """Renders depth and returns the container heightmap (the arm must be out of view)."""
        return self.frame(data).heightmap(self.cell.container)
