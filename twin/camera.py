"""The cell's top-down depth cameras: offscreen rendering and scanning into a heightmap."""

from __future__ import annotations

import mujoco
import numpy as np

from planner.depth import DepthFrame
from planner.scan import ScanResult, heightmap_from_frames
from twin.cell import Cell, cell_camera_names


class ScanCamera:
    """Renders the scan cameras' depth images and turns them into a container heightmap.

    Owns one ``mujoco.Renderer`` (needs ``MUJOCO_GL=egl`` or ``osmesa`` without a screen),
    made at the first render, so a cell that never renders needs no GL context; call
    :meth:`close` or use it as a context manager.
    """

    def __init__(self, cell: Cell, model: mujoco.MjModel) -> None:
        """Prepares the renderer for ``model`` compiled from ``cell``."""
        self.cell = cell
        self.model = model
        self.names = cell_camera_names(cell.camera)
        self._made: mujoco.Renderer | None = None

    @property
    def _renderer(self) -> mujoco.Renderer:
        if self._made is None:
            self._made = mujoco.Renderer(self.model, self.cell.camera.height,
                                         self.cell.camera.width)
            self._made.enable_depth_rendering()
        return self._made

    def __enter__(self) -> ScanCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Frees the rendering context (if one was made)."""
        if self._made is not None:
            self._made.close()
            self._made = None

    def depth(self, data: mujoco.MjData, name: str = Cell.CAMERA) -> np.ndarray:
        """Depth image ``float32[H, W]`` of camera ``name`` along its optical axis in [m]."""
        self._renderer.update_scene(data, camera=name)
        return self._renderer.render().copy()

    def T_container_camera(self, data: mujoco.MjData, name: str = Cell.CAMERA) -> np.ndarray:
        """Pose of camera ``name`` in the container frame (4x4)."""
        T_world_camera = np.eye(4)
        T_world_camera[:3, :3] = data.cam(name).xmat.reshape(3, 3)
        T_world_camera[:3, 3] = data.cam(name).xpos
        return np.linalg.inv(self.cell.T_world_container) @ T_world_camera

    def frame(self, data: mujoco.MjData, name: str = Cell.CAMERA) -> DepthFrame:
        """Renders a depth frame of camera ``name`` with its intrinsics and pose."""
        return DepthFrame(self.depth(data, name), self.cell.camera.intrinsics(),
                          self.T_container_camera(data, name))

    def frames(self, data: mujoco.MjData) -> list[DepthFrame]:
        """Renders a depth frame of every scan camera."""
        return [self.frame(data, name) for name in self.names]

    def scan(self, data: mujoco.MjData) -> ScanResult:
        """Renders every camera and returns the container heightmap (the arm must be out of
        view)."""
        return heightmap_from_frames(self.frames(data), self.cell.container)
