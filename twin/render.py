"""Offscreen rendering of replay frames: camera views, the video look and text captions.

Made for software OpenGL (llvmpipe, ``MUJOCO_GL=egl`` without a GPU), where every render pass
costs CPU time: the floor is drawn in one flat colour (its checker texture cost more than the
rest of the frame together), bodies waiting at the parking spots far below the floor are not
drawn, the shadow map covers the cell rather than the whole model (whose extent the parking
spots stretch to ~20 m), the floor reflection is off, the skybox is drawn only when a view
looks above the horizon, multisampling is an option (:attr:`twin.video.VideoOptions.antialias`)
and a frame whose pose and caption equal the previous one's is not rendered again. The
Panda's display meshes are decimated when the model is rebuilt (:mod:`twin.replay`).

Each object is drawn in its step's colour (:mod:`twin.palette`), and the container walls
between a view's camera and the inside are cut away (:func:`twin.framing.near_walls`): not
drawn, only their foot and side edges as thin bars, so nothing stands between the camera and
what is packed (a translucent wall seen at a slant tints what is behind it).
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np

from twin.camera import RendererError, open_renderer
from twin.cell import Cell
from twin.framing import View, cell_views, near_walls, project
from twin.lowpoly import VISUAL_GROUP
from twin.overlay import font, paste, text_patch
from twin.physics import PARKING_Z
from twin.video import VideoError, VideoOptions

SHADOW_HALF_WIDTH = 1.5  # [m] half width of the key light's shadow map (arm reach + tables)
SHADOW_SIZE = 768  # [px] shadow map side: 3.9 mm per texel over 3 m
DEPTH_RANGE = 5000.0  # [m] camera far distance, also the depth range of the shadow map
MULTISAMPLES = 4  # offscreen MSAA samples with antialias (llvmpipe: 2 costs as much as 4)
HIDDEN_GROUP = 5  # geom group the renderer does not draw (parked bodies)
HORIZON_MARGIN_DEG = -1.0  # a free camera whose top edge is below this elevation sees no sky
FLOOR_RGBA = (0.25, 0.27, 0.29, 1.0)  # the floor, flat (no texture)
HEADLIGHT = (0.30, 0.18)  # diffuse and ambient of the camera's headlight: with the cell's two
# lights a full-strength headlight washes out the objects' colours
RIM_RADIUS = 0.003  # [m] of the bars outlining the cut-away walls
RIM_RGBA = (0.80, 0.82, 0.85, 1.0)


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


def apply_video_look(model: mujoco.MjModel,
                     colours: Mapping[str, tuple[int, int, int]] | None = None) -> None:
    """A dimmer headlight, a flat floor and object colours: every geom of body ``name`` in
    ``colours[name]`` ([0-255] RGB, e.g. :func:`twin.palette.body_rgb`); other bodies keep
    theirs."""
    model.vis.headlight.diffuse[:] = HEADLIGHT[0]
    model.vis.headlight.ambient[:] = HEADLIGHT[1]
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if floor >= 0:
        model.geom_matid[floor] = -1
        model.geom_rgba[floor] = FLOOR_RGBA
    for name, rgb in (colours or {}).items():
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body >= 0:
            geoms = np.flatnonzero(model.geom_bodyid == body)
            model.geom_rgba[geoms, :3] = np.asarray(rgb, dtype=float) / 255.0


def _sees_sky(view: View) -> bool:
    """Whether a view can show the skybox: a free camera whose image top is above the horizon
    (with a margin), or a model camera (not checked)."""
    return view.camera is not None or view.elevation + view.fovy / 2 > HORIZON_MARGIN_DEG


def object_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Display geoms (group 2) of the free bodies: the objects."""
    free = {int(model.jnt_bodyid[j]) for j in range(model.njnt)
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}
    return np.array([g for g in range(model.ngeom) if model.geom_group[g] == VISUAL_GROUP
                     and int(model.geom_bodyid[g]) in free], dtype=int)


class FrameRenderer:
    """Renders frames of one model from one or four views, with a text overlay."""

    def __init__(self, cell: Cell, model: mujoco.MjModel, options: VideoOptions,
                 colours: Mapping[str, tuple[int, int, int]] | None = None) -> None:
        """Creates the offscreen renderer (raises :class:`VideoError` without a GL context).

        Applies :func:`apply_render_settings` and :func:`apply_video_look` (``colours``: RGB
        by body name) to ``model`` and changes its object and wall geoms' groups while
        rendering (parked bodies and near walls are hidden): use the model for video only.
        """
        self.model, self.options = model, options
        self.data = mujoco.MjData(model)
        grid = 2 if options.camera == "all" else 1
        self.tile = (options.width // grid, options.height // grid)
        self.views = cell_views(cell, model, options.camera, self.tile[0] / self.tile[1])
        self._cameras = [view.mjv_camera() for view in self.views]
        self._tool_site = model.site(Cell.TOOL_SITE).id
        c = cell.container
        self._centre = cell.T_world_container[:3, :3] @ [c.width / 2, c.depth / 2, c.height / 2]
        self._centre = self._centre + cell.T_world_container[:3, 3]
        self._corners = _container_corners(cell)
        apply_render_settings(model, options)
        apply_video_look(model, colours)
        self._objects = object_geoms(model)
        self._walls = np.array([model.geom(n).id for n in Cell.WALL_GEOMS])
        self._wall_groups = model.geom_group[self._walls].copy()
        try:
            self._renderer = open_renderer(model, self.tile[1], self.tile[0])
        except RendererError as exc:
            raise VideoError(str(exc)) from None
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = options.shadows
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = any(
            _sees_sky(view) for view in self.views)
        self._fonts = (font(max(10, options.height // 28)),
                       font(max(10, options.height // (28 * grid))))
        self._last: tuple[np.ndarray, str, np.ndarray] | None = None
        self._patches: dict[tuple[str, int], np.ndarray] = {}
        self._warm_up()

    def _warm_up(self) -> None:
        """Renders once: the first image of a new context differs (by up to 3 levels with
        shadows, llvmpipe) from later renders of the same scene."""
        mujoco.mj_kinematics(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._cameras[0])
        self._renderer.render()

    def close(self) -> None:
        """Frees the rendering context."""
        self._renderer.close()

    def container_box(self) -> tuple[int, int, int, int] | None:
        """Pixel box (x0, y0, x1, y1) of the container in a single fixed free view's frame
        (None for a model camera, the tool-following view or the ``all`` grid)."""
        view = self.views[0]
        if len(self.views) > 1 or view.camera is not None or view.follow_tool:
            return None
        uv = project(view, self._corners, *self.tile)
        x0, y0 = np.floor(uv.min(axis=0)).astype(int)
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
        w, h = self.tile
        return int(np.clip(x0, 0, w)), int(np.clip(y0, 0, h)), int(np.clip(x1, 0, w)), \
            int(np.clip(y1, 0, h))

    def _pose(self, qpos: np.ndarray) -> None:
        """Sets the pose and hides the parked bodies."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        parked = self.data.xpos[self.model.geom_bodyid[self._objects], 2] < PARKING_Z / 2
        self.model.geom_group[self._objects] = np.where(parked, HIDDEN_GROUP, VISUAL_GROUP)

    def _update(self, renderer: mujoco.Renderer, k: int,
                hidden: np.ndarray | None = None) -> None:
        """Points ``renderer`` at view ``k``: look-at, lens, near walls cut away and
        outlined (or the geoms ``hidden`` not drawn, and no outline)."""
        view, camera = self.views[k], self._cameras[k]
        if view.camera is None:
            if view.follow_tool:  # halfway between the tool and the container centre
                camera.lookat[:] = (self.data.site_xpos[self._tool_site] + self._centre) / 2
            self.model.vis.global_.fovy = view.fovy
            position = camera.lookat - camera.distance * view.forward()
        else:
            position = self.data.cam(view.camera).xpos
        near = near_walls(self.model, self.data, position)
        self.model.geom_group[self._walls] = self._wall_groups
        self.model.geom_group[near] = HIDDEN_GROUP
        if hidden is not None:
            self.model.geom_group[hidden] = HIDDEN_GROUP
        renderer.update_scene(self.data, camera=camera)
        for g in near if hidden is None else ():  # no outline over a partial scene
            _outline_wall(renderer.scene, self.model, self.data, g)

    def render(self, qpos: np.ndarray, caption: str) -> np.ndarray:
        """One ``uint8[H, W, 3]`` frame of the model at ``qpos`` with ``caption`` drawn (the
        previous frame again when both are unchanged; do not modify it)."""
        if self._last is not None and self._last[1] == caption and \
                np.array_equal(self._last[0], qpos):
            return self._last[2]
        self._pose(qpos)
        tiles = []
        for k, view in enumerate(self.views):
            self._update(self._renderer, k)
            tile = self._renderer.render()  # a new array each time
            if len(self.views) > 1:
                paste(tile, self._patch(view.label, 1), bottom=True)
            tiles.append(tile)
        frame = tiles[0] if len(tiles) == 1 else np.vstack(
            [np.hstack(tiles[:2]), np.hstack(tiles[2:])])
        if caption:
            paste(frame, self._patch(caption, 0))
        self._last = (np.array(qpos, copy=True), caption, frame)
        return frame

    def _patch(self, text: str, size: int) -> np.ndarray:
        """The caption box of ``text`` in font ``size`` (0: frame, 1: tile), drawn once."""
        key = (text, size)
        if key not in self._patches:
            if len(self._patches) > 256:
                self._patches.clear()
            self._patches[key] = text_patch(text, self._fonts[size])
        return self._patches[key]

    def segment(self, qpos: np.ndarray, shown: np.ndarray | None = None) -> np.ndarray:
        """Geom id owning each pixel of the first view at ``qpos`` (``int[H, W]``, -1 for
        none), MuJoCo's segmentation rendering; ``shown``: draw only these geoms."""
        self._pose(qpos)
        groups = self.model.geom_group.copy()
        hidden = None
        if shown is not None:
            hidden = np.ones(self.model.ngeom, bool)
            hidden[np.asarray(shown, dtype=int)] = False
        renderer = mujoco.Renderer(self.model, self.tile[1], self.tile[0])
        try:
            renderer.enable_segmentation_rendering()
            self._update(renderer, 0, hidden)
            ids = renderer.render()
        finally:
            renderer.close()
            self.model.geom_group[:] = groups
        geom = ids[..., 0].copy()
        geom[ids[..., 1] != mujoco.mjtObj.mjOBJ_GEOM] = -1
        return geom


def _outline_wall(scene: mujoco.MjvScene, model: mujoco.MjModel, data: mujoco.MjData,
                  wall: int) -> None:
    """Adds bars along the foot and up the two side edges of the box geom ``wall`` to
    ``scene`` (decoration: no object behind them in segmentation). Not along the rim: seen
    from outside and above, the rim crosses the picture of whatever stands by the wall,
    while every sight line into the container passes the wall above its foot."""
    rotation = data.geom_xmat[wall].reshape(3, 3)
    _, along, up = (rotation[:, i] * model.geom_size[wall][i] for i in range(3))
    centre = data.geom_xpos[wall]
    ends = (centre - along, centre + along)
    for start, stop in ((ends[0] - up, ends[1] - up), (ends[0] - up, ends[0] + up),
                        (ends[1] - up, ends[1] + up)):
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), np.asarray(RIM_RGBA, np.float32))
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, RIM_RADIUS, start, stop)
        geom.category = mujoco.mjtCatBit.mjCAT_DECOR
        geom.segid = -1
        scene.ngeom += 1


def _container_corners(cell: Cell) -> np.ndarray:
    """World corners of the container's inside (floor and rim)."""
    c = cell.container
    local = np.array([[x, y, z] for x in (0, c.width) for y in (0, c.depth)
                      for z in (0, c.height)], dtype=float)
    return local @ cell.T_world_container[:3, :3].T + cell.T_world_container[:3, 3]
