"""Offscreen rendering of replay frames: camera views, render settings and text overlays.

Made for software OpenGL (llvmpipe, ``MUJOCO_GL=egl`` without a GPU), where every render pass
costs CPU time: bodies waiting at the parking spots far below the floor are not drawn, the
shadow map covers the cell rather than the whole model (whose extent the parking spots stretch
to ~20 m), the floor reflection is off, the skybox is drawn only when a view looks above the
horizon and multisampling is an option (:attr:`twin.video.VideoOptions.antialias`). The Panda's
display meshes are decimated when the model is rebuilt (:mod:`twin.replay`).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from twin.cell import Cell
from twin.lowpoly import VISUAL_GROUP
from twin.physics import PARKING_Z
from twin.video import VideoError, VideoOptions

ROBOT_VIEW = "robot"  # the view whose camera follows the tool site
SHADOW_HALF_WIDTH = 1.5  # [m] half width of the key light's shadow map (arm reach + tables)
SHADOW_SIZE = 1024  # [px] shadow map side: 2.9 mm per texel over 3 m
DEPTH_RANGE = 5000.0  # [m] camera far distance, also the depth range of the shadow map
MULTISAMPLES = 4  # offscreen MSAA samples with antialias (llvmpipe: 2 costs as much as 4)
HIDDEN_GROUP = 5  # geom group the renderer does not draw (parked bodies)
HORIZON_MARGIN_DEG = -1.0  # a free camera whose top edge is below this elevation sees no sky


def _free_camera(lookat: np.ndarray, distance: float, azimuth: float, elevation: float):
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance, camera.azimuth, camera.elevation = distance, azimuth, elevation
    return camera


def _views(cell: Cell, name: str) -> list[tuple[str, mujoco.MjvCamera | str]]:
    c, origin = cell.container, cell.T_world_container[:3, 3]
    centre = origin + np.array([c.width / 2, c.depth / 2, c.height / 2])
    overview = ("overview", _free_camera(np.array([centre[0] * 0.55, centre[1] + 0.1, 0.18]),
                                         2.1, 140.0, -38.0))
    robot = (ROBOT_VIEW, _free_camera(centre, 1.0, 150.0, -45.0))  # lookat: set per frame
    single = {"overview": overview, "top": ("top", Cell.CAMERA), ROBOT_VIEW: robot}
    if name != "all":
        return [single[name]]
    return [overview, ("top", Cell.CAMERA), robot,
            ("side", _free_camera(centre * np.array([0.5, 1, 1]), 1.6, 90.0, -15.0))]


def apply_render_settings(model: mujoco.MjModel, options: VideoOptions) -> None:
    """Sets the offscreen multisampling and the shadow map of ``model`` (before rendering).

    The shadow map spans :data:`SHADOW_HALF_WIDTH` around the key light's axis with
    :data:`SHADOW_SIZE` texels a side; MuJoCo scales it with the model extent, which the
    parking spots stretch far beyond the cell. Its depth range is the camera's near to far
    distance, and MuJoCo's constant depth bias a multiple of range / 2^24: the far distance
    is set to :data:`DEPTH_RANGE` (a bias of about 1 mm), as with less the floor shows
    shadow acne (dots) under the finer texels.
    """
    extent = max(float(model.stat.extent), 1e-6)
    model.vis.quality.offsamples = MULTISAMPLES if options.antialias else 0
    model.vis.quality.shadowsize = SHADOW_SIZE
    model.vis.map.shadowclip = SHADOW_HALF_WIDTH / extent
    model.vis.map.zfar = DEPTH_RANGE / extent


def _sees_sky(model: mujoco.MjModel, camera: mujoco.MjvCamera | str) -> bool:
    """Whether a view can show the skybox: a free camera whose image top is above the horizon
    (with a margin), or a model camera (not checked)."""
    if isinstance(camera, str):
        return True
    return camera.elevation + model.vis.global_.fovy / 2 > HORIZON_MARGIN_DEG


def _object_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Display geoms (group 2) of the free bodies: the objects."""
    free = {int(model.jnt_bodyid[j]) for j in range(model.njnt)
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}
    return np.array([g for g in range(model.ngeom) if model.geom_group[g] == VISUAL_GROUP
                     and int(model.geom_bodyid[g]) in free], dtype=int)


class FrameRenderer:
    """Renders frames of one model from one or four views, with a text overlay."""

    def __init__(self, cell: Cell, model: mujoco.MjModel, options: VideoOptions) -> None:
        """Creates the offscreen renderer (raises :class:`VideoError` without a GL context).

        Applies :func:`apply_render_settings` to ``model`` and changes its object geoms'
        groups while rendering (parked bodies are hidden): use the model for video only.
        """
        self.model, self.options = model, options
        self.data = mujoco.MjData(model)
        self.views = _views(cell, options.camera)
        self._tool_site = model.site(Cell.TOOL_SITE).id
        c = cell.container
        self._centre = cell.T_world_container[:3, 3] + [c.width / 2, c.depth / 2, c.height / 2]
        grid = 2 if len(self.views) > 1 else 1
        self.tile = (options.width // grid, options.height // grid)
        apply_render_settings(model, options)
        self._objects = _object_geoms(model)
        try:
            self._renderer = mujoco.Renderer(model, self.tile[1], self.tile[0])
        except Exception as exc:  # every GL backend fails differently
            raise VideoError("cannot create the MuJoCo offscreen renderer with MUJOCO_GL="
                             f"{os.environ.get('MUJOCO_GL', '(unset)')} ({exc}); try "
                             "MUJOCO_GL=osmesa (needs libOSMesa) or MUJOCO_GL=egl") from None
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = options.shadows
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = any(
            _sees_sky(model, camera) for _, camera in self.views)
        self._fonts = (_font(max(10, options.height // 28)),
                       _font(max(10, options.height // (28 * grid))))
        self._warm_up()

    def _warm_up(self) -> None:
        """Renders once: the first image of a new context differs (by up to 3 levels with
        shadows, llvmpipe) from later renders of the same scene."""
        mujoco.mj_kinematics(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.views[0][1])
        self._renderer.render()

    def close(self) -> None:
        """Frees the rendering context."""
        self._renderer.close()

    def render(self, qpos: np.ndarray, caption: str) -> np.ndarray:
        """One ``uint8[H, W, 3]`` frame of the model at ``qpos`` with ``caption`` drawn."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        parked = self.data.xpos[self.model.geom_bodyid[self._objects], 2] < PARKING_Z / 2
        self.model.geom_group[self._objects] = np.where(parked, HIDDEN_GROUP, VISUAL_GROUP)
        tiles = []
        for label, camera in self.views:
            if label == ROBOT_VIEW:  # halfway between the tool and the container centre
                camera.lookat[:] = (self.data.site_xpos[self._tool_site] + self._centre) / 2
            self._renderer.update_scene(self.data, camera=camera)
            tile = Image.fromarray(self._renderer.render())
            if len(self.views) > 1:
                _text(tile, label, self._fonts[1], anchor_bottom=True)
            tiles.append(np.asarray(tile))
        frame = tiles[0] if len(tiles) == 1 else np.vstack(
            [np.hstack(tiles[:2]), np.hstack(tiles[2:])])
        image = Image.fromarray(np.ascontiguousarray(frame))
        _text(image, caption, self._fonts[0])
        return np.asarray(image)


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ValueError, OSError, ImportError):  # old Pillow or no FreeType
        return ImageFont.load_default()


def _text(image: Image.Image, text: str, font, anchor_bottom: bool = False) -> None:
    """Draws ``text`` on a dark box in a corner of ``image``."""
    draw, pad = ImageDraw.Draw(image), 4
    box = draw.multiline_textbbox((0, 0), text, font=font)
    x, y = pad, pad if not anchor_bottom else image.height - (box[3] - box[1]) - 3 * pad
    draw.rectangle((x - pad + box[0], y - pad + box[1], x + box[2] + pad, y + box[3] + pad),
                   fill=(20, 20, 20))
    draw.multiline_text((x, y), text, font=font, fill=(255, 255, 255))
