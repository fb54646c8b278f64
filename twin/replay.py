"""Replay data of a twin run: its trajectory, its rebuilt model, frame timing and captions.

The run's model is rebuilt from ``run.json`` (same cell, one free body per ``"bodies"`` entry in
order, so the trajectory's qpos fits), with the Panda's display meshes decimated
(:mod:`twin.lowpoly`) because every render pass costs CPU time with software OpenGL. Each output
frame shows the nearest trajectory frame; each step gets a caption for the overlay.
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from twin.bodies import add_object_body
from twin.captions import packed_volumes
from twin.cell import CameraSpec, Cell, build_cell
from twin.lowpoly import decimate_visual_meshes
from twin.physics import PARKING_PITCH, PARKING_Z, ObjectModel
from twin.runlog import RunData, RunDirError, RunFileError
from twin.scan_scene import scan_scene_cell
from twin.world import apply_physics_options

NO_TRAJECTORY = "run has no trajectory: record needs a physics or robot run"
LAYOUT_MISMATCH = "run was recorded with another cell layout"
ROBOT_PREFIX = "panda/"  # names of the arm's meshes in the cell
ROBOT_KEEP = 0.12  # fraction of the arm's display triangles kept (126,562 -> about 16,000:
# with software GL the arm's triangles cost most of a frame, three times over with shadows)
ROBOT_MIN_FACES = 400  # smaller arm meshes are drawn as they are


def load_trajectory(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """The run's trajectory: times ``[T]`` [s] and qpos ``[T, nq]``.

    Raises:
        RunDirError: a geometric run, no ``trajectory.npz``, or one that is damaged or does
            not hold the run's bodies (:class:`twin.runfiles.RunFileError` naming it).
    """
    file = run.path / "trajectory.npz"
    if run.run.get("mode") == "geometric" or "bodies" not in run.run or not file.exists():
        raise RunDirError(f"run '{run.path}': {NO_TRAJECTORY}")
    trajectory = run.trajectory()
    nq = trajectory.qpos.shape[1]
    for body, record in run.run["bodies"].items():
        if record["qposadr"] + 7 > nq:
            raise RunFileError(file, f"qpos has {nq} columns, but body {body} of run.json "
                                     f"has its free joint at {record['qposadr']}")
    return trajectory.time, trajectory.qpos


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
    try:
        camera = CameraSpec.from_record(run.run.get("camera"))
        cell = _run_cell(run, container, camera)
    except InvalidInputError as exc:
        raise RunDirError(f"run '{run.path}': {exc}") from None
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


def _run_cell(run: RunData, container: ContainerSpec, camera: CameraSpec) -> Cell:
    """The run's cell: the standard one, or a rehearsal's scene built from its scan
    (``run.json["scene"]``, :func:`twin.scan_scene.scan_scene_cell`)."""
    scene = run.run.get("scene")
    if run.run.get("kind") != "rehearsal" or not scene:
        return build_cell(container, camera=camera)
    heightmap = run.step_arrays(0).get("heightmap_before")
    if heightmap is None:
        raise InvalidInputError("the rehearsal's step file has no scanned heightmap")
    return scan_scene_cell(container, camera, scene, heightmap)


def frame_indices(times: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Trajectory frame shown in each output frame (nearest in time)."""
    count = int(np.floor(float(times[-1] - times[0]) * fps / speed + 1e-9)) + 1
    wanted = times[0] + np.arange(count) * speed / fps
    if len(times) == 1:
        return np.zeros(count, dtype=int)
    right = np.clip(np.searchsorted(times, wanted), 1, len(times) - 1)
    return (right - (wanted - times[right - 1] <= times[right] - wanted)).astype(int)


def _packing_after_steps(run: RunData) -> list[tuple[float, float]]:
    """(packed volume [m^3], highest point [m]) after each step
    (:func:`twin.captions.packed_volumes`; the peak of the step files' heightmaps)."""
    height, after = 0.0, []
    for k, (step, volume) in enumerate(zip(run.steps, packed_volumes(run), strict=True)):
        arrays = run.step_arrays(int(step.get("index", k)), keys=("heightmap_after",))
        if arrays["heightmap_after"].size:
            height = max(height, float(np.max(arrays["heightmap_after"])))
        after.append((volume, height))
    return after


def _caption(run: RunData, step: dict | None, volume: float, height: float) -> str:
    """A step's overlay caption (``step`` None: the final one)."""
    floor_area = float(run.run["container"]["width"]) * float(run.run["container"]["depth"])
    method = run.run.get("config", {}).get("method", "?")
    compact = volume / (height * floor_area) if height > 0 else 0.0
    packed = f"packed {volume * 1e6:,.0f} cm3  compactness {compact:.3f}"
    if step is None:
        return f"done  {method}\n{packed}"
    name = (step.get("placement") or {}).get("object_name") or "-"
    return f"step {int(step.get('index', 0))}  {name}  {method}\n{packed}"


def step_captions(run: RunData, times: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Step index of every trajectory frame and one overlay caption per step (+1 final):
    the packing as the step starts (:func:`rest_captions`: once it has come to rest)."""
    after = _packing_after_steps(run)
    before = [(0.0, 0.0), *after[:-1]]
    caption = [_caption(run, step, *before[k]) for k, step in enumerate(run.steps)]
    caption.append(_caption(run, None, *(after[-1] if after else (0.0, 0.0))))
    starts = []
    for k, step in enumerate(run.steps):
        arrays = run.step_arrays(int(step.get("index", k)), keys=("trajectory_time",))
        times_of_step = arrays.get("trajectory_time", np.zeros(0))
        starts.append(float(times_of_step[0]) if times_of_step.size else np.inf)
    # a step without frames (nothing executed) starts where the next one does: it owns none
    starts = np.minimum.accumulate(np.asarray(starts)[::-1])[::-1]
    steps = np.maximum(np.searchsorted(starts, times, side="right") - 1, 0)
    return steps, caption


def rest_captions(run: RunData) -> list[str]:
    """One overlay caption per step (+1 final) for the frames after the step's object came
    to rest: the packed volume includes it."""
    after = _packing_after_steps(run)
    caption = [_caption(run, step, *after[k]) for k, step in enumerate(run.steps)]
    caption.append(_caption(run, None, *(after[-1] if after else (0.0, 0.0))))
    return caption
