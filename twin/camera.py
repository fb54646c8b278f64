"""The cell's top-down depth cameras: offscreen rendering and scanning into a heightmap."""

from __future__ import annotations

import os
import warnings

import mujoco
import numpy as np

from planner.depth import DepthFrame
from planner.errors import PlannerError
from planner.scan import ScanResult, heightmap_from_frames
from twin.cell import Cell, cell_camera_names


class RendererError(PlannerError):
    """MuJoCo cannot make an offscreen rendering context here (no GL backend, no display)."""


def open_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer``, or one clear error naming the GL backend when none can be made.

    Raises:
        RendererError: ``MUJOCO_GL``'s backend cannot create a context (its own message, in
            one line).
    """
    try:
        with warnings.catch_warnings():  # GLFW warns on stderr before it fails
            warnings.simplefilter("ignore")
            return mujoco.Renderer(model, height, width)
    except Exception as exc:  # every GL backend fails differently
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise RendererError(f"cannot create the MuJoCo offscreen renderer with MUJOCO_GL="
                            f"{os.environ.get('MUJOCO_GL', '(unset)')} ({detail}); try "
                            "MUJOCO_GL=osmesa (needs libOSMesa) or MUJOCO_GL=egl") from None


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
            self._made = open_renderer(self.model, self.cell.camera.height,
                                       self.cell.camera.width)
            self._made.enable_depth_rendering()
        return self._made

    def open(self) -> None:
        """Makes the rendering context now (a command checks it before writing anything).

        Raises:
            RendererError: no context can be made here.
        """
        self._renderer  # noqa: B018 - made on first use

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
