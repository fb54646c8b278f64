"""Headless demo videos of twin runs: replay ``trajectory.npz`` with MuJoCo's offscreen renderer.

The run's model is rebuilt (same cell, same bodies in ``run.json`` ``"bodies"`` order); each
output frame takes the nearest trajectory frame's qpos, renders, gets a PIL text overlay and
goes through a bounded queue to a writer thread encoding H.264 MP4 or GIF (imageio) into a
temporary file renamed over the output. The same run and options give the same frames.

Made for software OpenGL (llvmpipe, ``MUJOCO_GL=egl`` without a GPU), where every render pass
costs CPU time: the Panda's display meshes are decimated (:mod:`twin.lowpoly`), bodies waiting
at the parking spots far below the floor are not drawn, the shadow map covers the cell rather
than the whole model (whose extent the parking spots stretch to ~20 m), the floor reflection
is off, the skybox is drawn only when a view looks above the horizon and multisampling is an
option (:attr:`VideoOptions.antialias`).
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, PlannerError
from twin.bodies import add_object_body, apply_physics_options
from twin.cell import Cell, build_cell
from twin.lowpoly import VISUAL_GROUP, decimate_visual_meshes
from twin.physics import PARKING_PITCH, PARKING_Z, ObjectModel
from twin.runlog import RunData, RunDirError

CAMERAS = ("overview", "top", "robot", "all")
ROBOT_VIEW = "robot"  # the view whose camera follows the tool site
FORMATS = (".mp4", ".gif")
NO_TRAJECTORY = "run has no trajectory: record needs a physics or robot run"
LAYOUT_MISMATCH = "run was recorded with another cell layout"
ROBOT_PREFIX = "panda/"  # names of the arm's meshes in the cell
ROBOT_KEEP = 0.3  # fraction of the arm's display triangles kept (126,562 -> about 40,000)
ROBOT_MIN_FACES = 400  # smaller arm meshes are drawn as they are
SHADOW_HALF_WIDTH = 1.5  # [m] half width of the key light's shadow map (arm reach + tables)
SHADOW_SIZE = 1024  # [px] shadow map side: 2.9 mm per texel over 3 m
DEPTH_RANGE = 5000.0  # [m] camera far distance, also the depth range of the shadow map
MULTISAMPLES = 4  # offscreen MSAA samples with antialias (llvmpipe: 2 costs as much as 4)
HIDDEN_GROUP = 5  # geom group the renderer does not draw (parked bodies)
HORIZON_MARGIN_DEG = -1.0  # a free camera whose top edge is below this elevation sees no sky
X264_PARAMS = ("-preset", "veryfast")  # half the encoder CPU time of "medium", same CRF


class VideoError(PlannerError):
    """The video cannot be rendered or encoded (no GL context, encoder failure)."""


@dataclass(frozen=True)
class VideoOptions:
    """What to render.

    Attributes:
        camera: ``overview`` (3/4 view), ``top`` (the scan camera), ``robot`` (closer,
            following the suction tool) or ``all`` (2x2 grid of the three and a side view).
        fps: output frames per second.
        width: frame width in [px].
        height: frame height in [px].
        speed: simulated seconds per video second.
        shadows: shadows of the key light (about 2x slower with software GL; off by default
            so that a headless server records at least at half real time).
        antialias: 4x multisample antialiasing (about 2x slower with software GL).
        inset: draw the step's heightmap and the executed object's cost map in a corner
            (:mod:`twin.inset`).
    """

    camera: str = "overview"
    fps: float = 30.0
    width: int = 1280
    height: int = 720
    speed: float = 2.0
    shadows: bool = False
    antialias: bool = False
    inset: bool = False

    def __post_init__(self) -> None:
        if self.camera not in CAMERAS:
            raise InvalidInputError(
                f"camera '{self.camera}' does not exist. Available: {', '.join(CAMERAS)}")
        if not 1.0 <= self.fps <= 120.0:  # NaN fails too
            raise InvalidInputError(f"--fps must be between 1 and 120, got {self.fps}")
        if not 0.01 <= self.speed <= 1000.0:  # NaN fails too
            raise InvalidInputError(f"--speed must be between 0.01 and 1000, got {self.speed}")
        w, h = self.width, self.height
        if not (16 <= w <= 4096 and 16 <= h <= 4096) or w % 2 or h % 2:
            raise InvalidInputError(
                f"--size '{w}x{h}': width and height must be even and between 16 and 4096 px")


def load_trajectory(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """The run's trajectory: times ``[T]`` [s] and qpos ``[T, nq]``.

    Raises:
        RunDirError: a geometric run, no or an unreadable ``trajectory.npz``.
    """
    file = run.path / "trajectory.npz"
    if run.run.get("mode") == "geometric" or "bodies" not in run.run or not file.is_file():
        raise RunDirError(f"run '{run.path}': {NO_TRAJECTORY}")
    try:
        with np.load(file, allow_pickle=False) as data:
            times, qpos = np.asarray(data["time"], float), np.asarray(data["qpos"], float)
    except (OSError, ValueError, KeyError) as exc:
        raise RunDirError(f"run '{run.path}': trajectory.npz is unreadable: {exc}") from None
    if times.ndim != 1 or qpos.ndim != 2 or len(times) != len(qpos) or len(times) == 0:
        raise RunDirError(f"run '{run.path}': trajectory.npz has inconsistent shapes")
    return times, qpos


def build_replay_model(run: RunData, objects: Mapping[str, ObjectModel], nq: int,
                       size: tuple[int, int]) -> tuple[Cell, mujoco.MjModel]:
    """Rebuilds the run's model: its cell plus one free body per ``run.json`` body, in order.

    ``objects`` are the processed objects (with hulls) by name, ``nq`` the trajectory's qpos
    width, ``size`` the largest offscreen frame (width, height). The arm's display meshes are
    decimated to :data:`ROBOT_KEEP` of their triangles (collision meshes are kept).

    Raises:
        RunDirError: an unknown object, or nq / free-joint addresses differ from the run.
    """
    try:
        container = ContainerSpec(**run.run["container"])
    except (KeyError, TypeError, ValueError) as exc:
        raise RunDirError(f"run '{run.path}': bad container record: {exc}") from None
    cell = build_cell(container)
    apply_physics_options(spec := cell.spec)
    decimate_visual_meshes(spec, spec.copy().compile(), ROBOT_PREFIX, ROBOT_KEEP,
                           ROBOT_MIN_FACES)
    bodies: dict = run.run["bodies"]
    side = max(1, int(np.ceil(np.sqrt(len(bodies)))))
    for i, (body, record) in enumerate(bodies.items()):
        obj = objects.get(record.get("object"))
        if obj is None:
            raise RunDirError(f"run '{run.path}': object '{record.get('object')}' of body "
                              f"{body} is not in the object set '{run.run.get('objects_spec')}'")
        park = [(i % side) * PARKING_PITCH, (i // side) * PARKING_PITCH, PARKING_Z]
        add_object_body(spec, body, obj.hulls, obj.mass, np.asarray(obj.com), park,
                        [1, 0, 0, 0], visual=obj.visual, rgba=(*obj.color_rgb, 1.0))
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, size[0])
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, size[1])
    model = spec.compile()
    same = model.nq == nq and all(
        int(model.joint(f"{body}/free").qposadr[0]) == int(record.get("qposadr", -1))
        for body, record in bodies.items())
    if not same:
        raise RunDirError(f"run '{run.path}': {LAYOUT_MISMATCH} (model nq {model.nq}, "
                          f"trajectory nq {nq})")
    return cell, model


def frame_indices(times: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Trajectory frame shown in each output frame (nearest in time)."""
    count = int(np.floor(float(times[-1] - times[0]) * fps / speed + 1e-9)) + 1
    wanted = times[0] + np.arange(count) * speed / fps
    if len(times) == 1:
        return np.zeros(count, dtype=int)
    right = np.clip(np.searchsorted(times, wanted), 1, len(times) - 1)
    return (right - (wanted - times[right - 1] <= times[right] - wanted)).astype(int)


def step_captions(run: RunData, times: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Step index of every trajectory frame and one overlay caption per step (+1 final)."""
    starts, caption, volume, height = [], [], 0.0, 0.0
    floor_area = float(run.run["container"]["width"]) * float(run.run["container"]["depth"])
    method = run.run.get("config", {}).get("method", "?")
    objects = run.run.get("objects", {})
    for step in run.steps:
        index = int(step.get("index", len(starts)))
        name = (step.get("placement") or {}).get("object_name") or "-"
        compact = volume / (height * floor_area) if height > 0 else 0.0
        caption.append(f"step {index}  {name}  {method}\npacked {volume * 1e6:,.0f} cm3  "
                       f"compactness {compact:.3f}")
        arrays = _step_arrays(run.path / "steps" / f"{index:04d}.npz")
        starts.append(float(arrays["trajectory_time"][0]) if "trajectory_time" in arrays
                      else np.inf)
        if "heightmap_after" in arrays:
            height = max(height, float(np.max(arrays["heightmap_after"])))
        if step.get("success") and name in objects:
            volume += float(objects[name].get("volume", 0.0))
    compact = volume / (height * floor_area) if height > 0 else 0.0
    caption.append(f"done  {method}\npacked {volume * 1e6:,.0f} cm3  compactness {compact:.3f}")
    steps = np.maximum(np.searchsorted(np.asarray(starts), times, side="right") - 1, 0)
    return steps, caption


def _step_arrays(file: Path) -> dict[str, np.ndarray]:
    """The non-empty trajectory times and heightmap of a step file ({} if it is missing)."""
    if not file.is_file():
        return {}
    with np.load(file, allow_pickle=False) as data:
        return {k: data[k] for k in ("trajectory_time", "heightmap_after")
                if k in data.files and data[k].size}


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


class FrameSink:
    """Encodes frames in a writer thread fed through a bounded queue."""

    def __init__(self, path: Path, fps: float, maxsize: int = 8) -> None:
        """Opens the encoder for ``path`` (``.mp4``: H.264 via ffmpeg; ``.gif``: Pillow).

        H.264 uses :data:`X264_PARAMS`: encoding runs beside the renderer on the same cores.
        """
        import imageio.v2 as iio

        if path.suffix.lower() == ".gif":
            self._writer = iio.get_writer(path, format="GIF", mode="I",
                                          duration=1000.0 / fps, loop=0)
        else:
            self._writer = iio.get_writer(path, format="FFMPEG", mode="I", fps=fps,
                                          codec="libx264", pixelformat="yuv420p",
                                          macro_block_size=2, ffmpeg_log_level="error",
                                          output_params=list(X264_PARAMS))
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(maxsize)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="video-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._writer.append_data(frame)
                except Exception as exc:  # reported by put and close
                    self._error = exc

    def put(self, frame: np.ndarray) -> None:
        """Queues a frame (blocks while the queue is full)."""
        self._check()
        self._queue.put(frame)

    def _check(self) -> None:
        if self._error is not None:
            raise VideoError(f"encoding failed: {self._error}")

    def close(self) -> None:
        """Flushes the queue, finishes the file; raises :class:`VideoError` on failure."""
        self._queue.put(None)
        self._thread.join()
        try:
            self._writer.close()
        except Exception as exc:
            self._error = self._error or exc
        self._check()
