"""Virtual-to-real rehearsal: a real cell's frames in, a rehearsed plan and trajectory out.

:func:`rehearse` scans the job's frames into the container heightmap, plans the next
placement for the buffer with the planner's step API, and rehearses it with the simulated
Panda in a scene built from the scan (:class:`realcell.executor.ScanSceneExecutor`): the
arm picks the object at the pick pose, places it, releases and returns; the first candidate
that settles within tolerance wins. The result holds what a real controller needs: the
object's pose in the container and base frames, the suction point, and the joint
trajectory with its suction switches (:class:`twin.trajectory.JointTrajectory`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, ObjectTooLargeError, UnknownNameError
from planner.feasibility import apply_placement
from planner.heuristics import TURNING_METHODS, method_yaws
from planner.meshgen import rotation_z
from planner.packer import Packer, PackerConfig, Proposal
from planner.placement import Placement
from planner.shapes import DEFAULT_YAWS, ObjectShape
from realcell.errors import JobError
from realcell.executor import Attempt, ScanSceneExecutor, StepRehearsal
from realcell.job import Job
from realcell.poses import pose_record
from realcell.scan import RealScan, scan_frames
from twin.cell import CellLayout
from twin.nudge import NudgeParams
from twin.physics import ObjectModel
from twin.rehearsal import RehearsalParams
from twin.robot import SCAN_QPOS

TRAJECTORY_PERIOD = 0.01
"""[s] spacing of the trajectory points written to ``plan.json`` (100 Hz)."""
REAL_NUDGE = NudgeParams(support_band=0.006)
"""The nudge into the scanned free space (:mod:`twin.nudge`) on a real camera's points:
what lies up to 6 mm above an object's underside supports it (three times a D435's depth
noise at 0.7 m), so noise on the surface below is not mistaken for an obstacle."""


class PlannableObject(ObjectModel):
    """An object the rehearsal can plan (planner shape) and simulate (collision hulls):
    ``objectlib.records.ProcessedObject`` is one."""

    def planner_shape(self, container: ContainerSpec, yaws: tuple[float, ...] = DEFAULT_YAWS,
                      clearance: float = 0.0) -> ObjectShape: ...


@dataclass(frozen=True)
class RehearseOptions:
    """How a job is rehearsed.

    Attributes:
        rehearse: simulate the step (False: plan and time the motion only, no drop tests,
            no settling).
        speed_scale: fraction of the Panda's velocity, acceleration and jerk limits used.
    """

    rehearse: bool = True
    speed_scale: float = 0.5

    def __post_init__(self) -> None:
        if not 0.05 <= self.speed_scale <= 0.9:  # NaN fails too
            raise InvalidInputError(f"speed scale must be in [0.05, 0.9], got {self.speed_scale}")


@dataclass(frozen=True)
class PlannedStep:
    """One planned and rehearsed placement.

    Attributes:
        object: the object's name.
        placement: the pose executed (container frame, nudged into the scanned free space).
        T_container_object: 4x4 object pose in the container frame.
        T_base_object: 4x4 object pose in the robot base frame.
        suction_point_base: ``[3]`` where the cup touches the object, base frame [m].
        rehearsal: what rehearsing found (:class:`realcell.executor.StepRehearsal`).
        attempt: the attempt whose trajectory is the plan.
        predicted_heightmap: the heightmap expected after the step [m].
    """

    object: str
    placement: Placement
    T_container_object: np.ndarray = field(repr=False)
    T_base_object: np.ndarray = field(repr=False)
    suction_point_base: np.ndarray = field(repr=False)
    rehearsal: StepRehearsal = field(repr=False)
    attempt: Attempt = field(repr=False)
    predicted_heightmap: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class RehearsalPlan:
    """The outcome of :func:`rehearse`.

    Attributes:
        container: the container the planner used (the job's size floored to its grid).
        scan: the real scan.
        proposal: the planner's proposal on it.
        steps: the planned steps (empty when nothing could be planned or executed).
        status: ``planned``, ``no feasible placement`` or ``no executable candidate``.
        message: one line on why nothing was planned (empty when planned).
        timings: seconds spent on ``scan``, ``plan``, ``scene``, ``rehearse``, ``total``.
        scene: how the rehearsal scene was built (``layout``, ``pick``, ``start_q``,
            ``bodies``: body -> object and qpos address), for rebuilding it in a replay;
            empty when nothing was rehearsed.
    """

    container: ContainerSpec
    scan: RealScan = field(repr=False)
    proposal: Proposal = field(repr=False)
    steps: tuple[PlannedStep, ...]
    status: str
    message: str
    timings: dict[str, float]
    scene: dict = field(default_factory=dict)


class SceneCache:
    """Keeps the compiled scan scene between rehearsals of the same cell (container, pick
    pose and buffered objects): a later scan only replaces the height field's surface."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._executor: ScanSceneExecutor | None = None

    def scene(self, key: tuple, build: Callable[[], ScanSceneExecutor]) -> ScanSceneExecutor:
        """The cached scene for ``key``, else a new one from ``build`` (closing the old)."""
        if self._executor is None or key != self._key:
            self.close()
            self._executor, self._key = build(), key
        return self._executor

    def close(self) -> None:
        """Frees the cached scene."""
        if self._executor is not None:
            self._executor.close()
        self._executor, self._key = None, None


def job_container(job: Job) -> ContainerSpec:
    """The job's container on the planner's grid: each side floored to whole cells (1 cm,
    2 mm up), so the planner never plans beyond the real walls."""
    width, depth, height = job.container_size
    base = ContainerSpec()

    def floored(size: float, cell: float) -> float:
        return round(math.floor(size / cell + 1e-6) * cell, 9)

    return ContainerSpec(width=floored(width, base.cell_xy), depth=floored(depth, base.cell_xy),
                         height=floored(height, base.cell_z))


def _shapes(job: Job, objects: Mapping[str, PlannableObject],
            container: ContainerSpec) -> list[ObjectShape]:
    shapes = []
    for k, name in enumerate(job.buffer):
        if name not in objects:
            error = UnknownNameError("object", name, objects)
            raise JobError(str(job.source.name), f"buffer.{k}", str(error))
        try:
            shapes.append(objects[name].planner_shape(container, method_yaws(job.method)))
        except ObjectTooLargeError as exc:
            raise JobError(str(job.source.name), f"buffer.{k}", str(exc)) from None
    return shapes


def rehearse(job: Job, objects: Mapping[str, PlannableObject],
             options: RehearseOptions | None = None,
             cache: SceneCache | None = None) -> RehearsalPlan:
    """Plans and rehearses the next placement of a real cell's job.

    Args:
        job: the loaded job (:func:`realcell.job.load_job`).
        objects: processed objects by name (at least the buffer's).
        options: rehearsal settings.
        cache: keeps the compiled scene for the next call (a service, a benchmark);
            None: a scene for this call only.

    Raises:
        JobError: an unknown or too large object, a container the camera does not see,
            unusable frames.
        realcell.executor.PickError: the arm cannot pick at the pick pose.
    """
    options = options or RehearseOptions()
    timings: dict[str, float] = {}
    start = clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    source = job.source.name
    if job.method in TURNING_METHODS:
        raise InvalidInputError(
            f"{source}: method '{job.method}' lays objects on their sides; the cell picks each "
            "object as its camera sees it, upright (laying it down needs a re-orienting "
            "feeder)")
    container = job_container(job)
    shapes = _shapes(job, objects, container)
    scan = scan_frames(job.frames, job.camera, job.T_base_optical, job.T_base_container,
                       container, source, container_size=job.container_size)
    lap("scan")
    config = PackerConfig(method=job.method, order=job.order, buffer_size=len(shapes))
    packer = Packer(container, config)
    proposal = packer.propose(scan.result.heightmap, shapes[:config.capacity])
    lap("plan")

    def finish(steps: tuple[PlannedStep, ...], status: str, message: str,
               scene: dict | None = None) -> RehearsalPlan:
        timings["total"] = time.perf_counter() - start
        return RehearsalPlan(container=container, scan=scan, proposal=proposal, steps=steps,
                             status=status, message=message, timings=timings,
                             scene=scene or {})

    if proposal.chosen is None:
        return finish((), "no feasible placement",
                      "no buffered object has a feasible placement in the scanned container")
    shape = shapes[proposal.chosen.buffer_index]
    layout = CellLayout.from_container_pose(job.T_base_container, container)
    names = tuple(dict.fromkeys(job.buffer))
    pick = None if job.T_base_pick is None else job.T_base_pick.tobytes()
    start_q = job.start_q or SCAN_QPOS
    key = (container, layout, pick, names, options.speed_scale, tuple(start_q))
    own = cache is None
    cache = cache or SceneCache()

    def build() -> ScanSceneExecutor:
        return ScanSceneExecutor([objects[n] for n in names], container, layout, scan.result,
                                 scan.cloud, T_world_pick=job.T_base_pick, nudge=REAL_NUDGE,
                                 speed_scale=options.speed_scale, start_q=start_q)

    executor = cache.scene(key, build)
    executor.set_scan(scan.result, scan.cloud)
    scene = {"layout": dataclasses.asdict(layout),
             "pick": None if job.T_base_pick is None else pose_record(job.T_base_pick),
             "start_q": [float(q) for q in start_q],
             "bodies": {body: {"object": obj.name,
                               "qposadr": int(executor.model.joint(f"{body}/free").qposadr[0])}
                        for body, obj in zip(executor.bodies, executor.objects, strict=True)}}
    executor.rehearsal_params = RehearsalParams(enabled=options.rehearse)
    lap("scene")
    try:
        step = executor.rehearse_step(shape, proposal.chosen, proposal,
                                      max_attempts=job.candidates, settle=options.rehearse)
    finally:
        if own:
            cache.close()
    lap("rehearse")
    attempt = step.chosen
    if attempt is None:
        reasons = [a.error for a in step.attempts if a.error] or \
            [f"{n} candidates {why}" for why, n in step.skipped.items()]
        return finish((), "no executable candidate",
                      "no candidate could be executed: " + "; ".join(reasons[:3]), scene)
    return finish((_planned(job, shape, attempt, step, proposal, objects),), "planned", "",
                  scene)


def _planned(job: Job, shape: ObjectShape, attempt: Attempt, step: StepRehearsal,
             proposal: Proposal, objects: Mapping[str, PlannableObject]) -> PlannedStep:
    pose = attempt.placement
    T_container_object = np.eye(4)
    T_container_object[:3, :3] = rotation_z(pose.yaw)
    T_container_object[:3, 3] = pose.position
    T_base_object = job.T_base_container @ T_container_object
    suction = np.asarray(objects[shape.name].suction_point, dtype=float)
    suction_base = T_base_object[:3, :3] @ suction + T_base_object[:3, 3]
    predicted = apply_placement(proposal.heightmap, shape.orientations[pose.yaw_index],
                                pose.ix, pose.iy, pose.z)
    return PlannedStep(object=shape.name, placement=pose, T_container_object=T_container_object,
                       T_base_object=T_base_object, suction_point_base=suction_base,
                       rehearsal=step, attempt=attempt, predicted_heightmap=predicted)
