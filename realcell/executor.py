"""The twin's robot in a scene built from a real cell's scan.

The contents of the real tote are known only as the scan's top surface, so they enter the
simulation as a static height field (:mod:`twin.heightfield`); the object to place waits at
the real cell's pick pose on a support as large as the staging table. The arm moves within
the Panda's published limits (:func:`twin.trajectory.time_path`), and every joint command and
suction switch of a rehearsed step is logged: that log is the trajectory a real controller
runs (:class:`twin.trajectory.JointTrajectory`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from planner.container import ContainerSpec
from planner.errors import PlannerError
from planner.packer import Proposal
from planner.placement import Placement
from planner.rests import UPRIGHT, Quaternion
from planner.scan import ScanResult
from planner.shapes import ObjectShape
from twin.cell import ARM_JOINTS, CameraSpec, Cell, CellLayout
from twin.heightfield import set_heightfield
from twin.ik import UnreachableError
from twin.motion import CommandLog
from twin.nudge import NudgeParams
from twin.physics import ObjectModel
from twin.rehearsal import RehearsalParams, candidate_pool, error
from twin.robot import CUP_GEOM, SCAN_QPOS, TOOL_BODY, RobotExecutor
from twin.robot_params import RobotParams
from twin.scan_scene import add_scan_scene
from twin.suction import Suction, SuctionError
from twin.trajectory import PANDA_LIMITS, JointLimits, JointTrajectory, SuctionEvent, time_path

_QUIET_CAMERA = CameraSpec(width=64, height=48, fovy_deg=120.0, height_above_rim=5.0)
"""The scan scene never renders: a camera whose view holds any container up to 17 m."""


class PickError(PlannerError):
    """The arm cannot pick the object at the job's pick pose."""


class _LoggedSuction(Suction):
    """Suction whose switches go into the arm's command log while one is kept; with a
    kinematic arm nothing follows the cup, so nothing slips either."""

    def __init__(self, model: mujoco.MjModel, executor: RobotExecutor) -> None:
        super().__init__(model, TOOL_BODY, CUP_GEOM)
        self._executor = executor

    def slip(self, data: mujoco.MjData) -> float:
        return 0.0 if self._executor.arm.kinematic else super().slip(data)

    def attach(self, data: mujoco.MjData, name: str) -> None:
        super().attach(data, name)
        log = self._executor.arm.log
        if log is not None:
            log.suction.append((float(data.time), True))

    def release(self, data: mujoco.MjData) -> None:
        was_held = self.held is not None
        super().release(data)
        log = self._executor.arm.log
        if log is not None and was_held:
            log.suction.append((float(data.time), False))


@dataclass(frozen=True)
class Attempt:
    """One candidate the arm executed in the scanned scene.

    Attributes:
        placement: the executed pose (nudged into the scanned free space).
        rank: its rank in the candidate pool (0: the planner's choice).
        passed: it settled within the rehearsal tolerances.
        drift: settled position drift [m] (None: not settled).
        tilt_deg: settled tilt [deg] (None: not settled).
        error: why it failed, or None.
        trajectory: the arm's commands from the start posture back to it.
        frames: the scene during the attempt: times ``[T]`` [s] and every body's qpos
            ``[T, nq]`` at the record rate (a kinematic attempt moves only the arm).
    """

    placement: Placement
    rank: int
    passed: bool
    drift: float | None
    tilt_deg: float | None
    error: str | None
    trajectory: JointTrajectory | None = field(repr=False)
    frames: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """JSON-ready record (without the trajectory)."""
        return {"placement": self.placement.to_dict(), "rank": self.rank,
                "passed": self.passed, "drift": self.drift, "tilt_deg": self.tilt_deg,
                "error": self.error}


@dataclass(frozen=True)
class StepRehearsal:
    """What rehearsing one step found.

    Attributes:
        attempts: the candidates the arm executed, in order; the last passed if any did.
        drop_tests: drop-test record of the last attempt (:func:`twin.rehearsal.
            choose_candidate`): rehearsals simulated, error, rank.
        skipped: candidates not executable, by reason (no room, unreachable).
    """

    attempts: tuple[Attempt, ...]
    drop_tests: dict
    skipped: dict

    @property
    def chosen(self) -> Attempt | None:
        """The attempt that passed, else the one that missed least, else None."""
        passed = [a for a in self.attempts if a.passed]
        if passed:
            return passed[-1]
        settled = [a for a in self.attempts if a.drift is not None and a.trajectory is not None]
        return min(settled, key=lambda a: a.drift) if settled else None


class ScanSceneExecutor(RobotExecutor):
    """The simulated Panda in a container holding the scan of a real one."""

    def __init__(self, objects: Sequence[ObjectModel], container: ContainerSpec,
                 layout: CellLayout, scan: ScanResult, cloud: np.ndarray,
                 T_world_pick: np.ndarray | None = None, params: RobotParams | None = None,
                 rehearsal: RehearsalParams | None = None, nudge: NudgeParams | None = None,
                 limits: JointLimits = PANDA_LIMITS, speed_scale: float = 0.5,
                 start_q: Sequence[float] = SCAN_QPOS) -> None:
        """Builds the scanned scene.

        Args:
            objects: the buffered objects (one body each; :meth:`set_scan` and
                :meth:`rehearse_step` reuse the scene for later scans).
            container: the real container's inner size.
            layout: where the container stands (:meth:`twin.cell.CellLayout.
                from_container_pose`).
            scan: the real scan (heightmap and observed cells) in the container frame.
            cloud: ``[N, 3]`` the real frames' points inside the container [m] (for the
                nudge into free space).
            T_world_pick: 4x4 pose of an object at the pick position (origin at its
                bottom, upright); None: the staging table.
            params: pick-and-place settings.
            rehearsal: drop tests and tolerances.
            nudge: centring in the scanned free space.
            limits: the arm's joint limits.
            speed_scale: fraction of the velocity, acceleration and jerk limits used.
            start_q: arm posture at the start and end of every step [rad].
        """
        self._scanned = scan
        self._cloud = np.asarray(cloud, dtype=float).reshape(-1, 3)
        self._T_world_pick = None if T_world_pick is None else np.asarray(T_world_pick, float)
        self._start_q = np.asarray(start_q, dtype=float)
        super().__init__(objects, container, layout, params=params, rehearsal=rehearsal,
                         nudge=nudge, camera=_QUIET_CAMERA)
        self.suction = _LoggedSuction(self.model, self)
        self.arm.time_law = lambda points, dt: time_path(points, limits, dt, speed_scale)

    def _before_objects(self, cell: Cell) -> None:
        super()._before_objects(cell)
        add_scan_scene(cell, self._scanned.heightmap, self._T_world_pick)

    def set_scan(self, scan: ScanResult, cloud: np.ndarray) -> None:
        """Puts a new scan of the same container into the scene (the height field's
        surface and the nudge's points)."""
        set_heightfield(self.model, scan.heightmap, self.cell.container)
        self._scanned = scan
        self._cloud = np.asarray(cloud, dtype=float).reshape(-1, 3)

    def _take_scan(self) -> ScanResult:
        """The real scan (nothing is rendered); the nudge sees the real points."""
        self.nudger.observe(self._cloud)
        return self._scanned

    def _stage(self, index: int, rest: Quaternion = UPRIGHT) -> None:
        """Puts the object at the pick pose and lets it rest (without a pick pose, on the
        staging table in ``rest``)."""
        if self._T_world_pick is None:
            super()._stage(index, rest)
            return
        self._presented[index] = UPRIGHT  # the real cell's camera saw it in the pick pose
        qadr, vadr = self._qadr(index), self._vadr(index)
        self._activate(index, True)
        self.data.qpos[qadr:qadr + 3] = self._T_world_pick[:3, 3] + [0.0, 0.0, 0.001]
        mujoco.mju_mat2Quat(self.data.qpos[qadr + 3:qadr + 7],
                            np.ascontiguousarray(self._T_world_pick[:3, :3]).ravel())
        self.data.qvel[vadr:vadr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.arm.hold(0.2)

    def _pick_yaw(self, index: int) -> float:
        if self._T_world_pick is None:
            return 0.0
        return math.atan2(self._T_world_pick[1, 0], self._T_world_pick[0, 0])

    def _start(self) -> None:
        """The scene at the start of a step: every object parked, the arm at rest in its
        start posture."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        self.data.qpos[self.arm.qpos_adr] = self._start_q
        self.data.ctrl[self.arm.actuators] = self._start_q
        self.arm.target = self._start_q.copy()
        mujoco.mj_forward(self.model, self.data)
        self._used, self._placed, self._moving = set(), [], None
        for i in range(len(self.bodies)):
            self._activate(i, False)
        self.suction.release(self.data)
        self.arm.log = None
        self.nudger.observe(self._cloud)

    def _retreat(self) -> None:
        super()._retreat()
        if not np.allclose(self._start_q, SCAN_QPOS):
            self.arm.move_joints([self._start_q])

    def rehearse_step(self, shape: ObjectShape, placement: Placement, proposal: Proposal,
                      max_attempts: int = 5, settle: bool = True) -> StepRehearsal:
        """Executes the planned step with the arm, from the pick to the retreat.

        Candidates come from the proposal (:func:`twin.rehearsal.candidate_pool`); with
        drop tests enabled the first that settles in a drop test is executed. The arm picks
        the object at the pick pose, places it, releases and returns to its start posture;
        the object settles on the scanned contents. An attempt that misses (or that the arm
        cannot complete) is undone and the next candidate is tried, up to ``max_attempts``.

        Args:
            shape: the object's planner shape.
            placement: the planner's choice.
            proposal: the proposal it came from.
            max_attempts: candidates to execute at most.
            settle: settle and measure after the release (False: only the motion).

        Raises:
            PickError: the arm cannot pick the object at the pick pose.
        """
        pool = candidate_pool(shape, self.cell.container, placement, proposal)
        attempts: list[Attempt] = []
        tried: set[Placement] = set()
        drop_tests: dict = {}
        skipped: Counter[str] = Counter()
        for _ in range(max_attempts):
            self._start()
            index = self._arrival(shape.name)
            self._heightmap = proposal.heightmap
            remaining = [c for c in pool if c not in tried]
            self._nudges, self._skipped = {}, Counter()
            chosen, drop_tests = self._rehearsed(index, remaining,
                                                 lambda c, i=index: self._prepared(i, c))
            skipped.update(self._skipped)
            if chosen is None:
                break
            rank = pool.index(remaining[drop_tests.get("candidate_rank", 0)])
            tried.add(remaining[drop_tests.get("candidate_rank", 0)])
            attempt = self._attempt(index, chosen, rank, settle)
            attempts.append(attempt)
            if attempt.passed or not settle:
                break
        return StepRehearsal(attempts=tuple(attempts), drop_tests=drop_tests,
                             skipped=dict(skipped))

    def _attempt(self, index: int, pose: Placement, rank: int, settle: bool) -> Attempt:
        """Picks, places ``pose``, releases, retreats and (with ``settle``) measures; without
        ``settle`` the arm moves kinematically (the motion is planned and timed, not
        simulated).

        Raises:
            PickError: the arm cannot pick the object at the pick pose, or ``pose`` lays it
                down while the job's pick pose presents it upright.
        """
        if self._T_world_pick is not None and pose.rest != UPRIGHT:
            raise PickError("pick.pose: the object is picked upright at the pick pose; a "
                            "pose that lays it down needs it presented lying")
        self._stage(index, pose.rest)
        self.take_trajectory()  # the frames of this attempt only
        log = self.arm.start_log()
        self.arm.kinematic = not settle
        try:
            try:
                self._pick(index)
            except (UnreachableError, SuctionError) as exc:
                raise PickError(f"pick.pose: the arm cannot pick the object there "
                                f"({exc})") from None
            try:
                self._place(index, pose)
            except (UnreachableError, SuctionError) as exc:
                return Attempt(pose, rank, False, None, None, f"place failed: {exc}", None)
            self.suction.release(self.data)
            self.arm.hold(0.1)
            self._retreat()
        finally:
            self.arm.kinematic = False
            self.arm.log = None
        trajectory = trajectory_from_log(log)
        if not settle:
            return Attempt(pose, rank, True, None, None, None, trajectory,
                           self._kinematic_frames(log))
        self._moving = index
        settle_time, stable = self._settle()
        T = self.cell.T_world_container
        planned_world = T[:3, :3] @ np.asarray(pose.position) + T[:3, 3]
        outcome = self._realisation(index, planned_world, pose.rotation, settle_time, stable)
        miss = error(outcome, self.rehearsal_params)
        return Attempt(pose, rank, miss <= 1.0,
                       float(outcome.position_drift) if math.isfinite(miss) else None,
                       math.degrees(outcome.tilt) if math.isfinite(miss) else None,
                       None if miss <= 1.0 else _why(outcome, miss), trajectory,
                       self.take_trajectory())

    def _kinematic_frames(self, log: CommandLog) -> tuple[np.ndarray, np.ndarray]:
        """Frames of a kinematic attempt at the record rate: the scene as staged, the arm
        where the log commanded it."""
        times = np.asarray(log.times)
        wanted = np.arange(times[0], times[-1] + 1e-9, 1.0 / self.record_rate)
        rows = np.clip(np.searchsorted(times, wanted), 0, len(times) - 1)
        frames = np.repeat(self.data.qpos[None, :], len(rows), axis=0)
        frames[:, self.arm.qpos_adr] = np.asarray(log.q)[rows]
        return times[rows], frames


def _why(outcome, miss: float) -> str:
    if not math.isfinite(miss):
        return "the object left the container or the simulation went unstable"
    return (f"settled {outcome.position_drift * 1000:.1f} mm and "
            f"{math.degrees(outcome.tilt):.1f} deg from the pose")


def trajectory_from_log(log: CommandLog, joint_names: Sequence[str] = ARM_JOINTS
                        ) -> JointTrajectory:
    """The joint trajectory of a command log, from 0 at its first command; joint names
    without the model's ``panda/`` prefix (the real Panda's ``joint1`` ... ``joint7``)."""
    times = np.asarray(log.times) - log.times[0]
    names = tuple(n.split("/")[-1] for n in joint_names)
    return JointTrajectory(
        joint_names=names, time_from_start=times, positions=np.asarray(log.q),
        velocities=np.asarray(log.qd), accelerations=np.asarray(log.qdd),
        suction=tuple(SuctionEvent(time_from_start=t - log.times[0], on=on)
                      for t, on in log.suction))
