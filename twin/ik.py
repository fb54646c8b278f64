"""Inverse kinematics for the tool site with mink: joint, velocity and collision limits.

The IK runs on its own arm-only model and ``mink.Configuration`` (never on the simulation's
``MjData``): free-jointed objects would otherwise enter the QP. A target the solver cannot
reach within tolerance raises :class:`UnreachableError`, which the executor recovers from
(next candidate), instead of being forced.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from planner.errors import PlannerError
from twin.stopwatch import Stopwatch

R_TOOL_DOWN = np.diag([1.0, -1.0, -1.0])
"""Tool-site orientation with the cup facing straight down (site z = world -z)."""


class UnreachableError(PlannerError):
    """The IK did not reach the target pose within tolerance and iteration budget."""


@dataclass(frozen=True)
class IKParams:
    """IK solver settings.

    Attributes:
        dt: integration step of the differential IK in [s].
        max_iterations: iterations before giving up.
        position_tolerance: accepted tool position error in [m].
        orientation_tolerance: accepted tool orientation error in [rad].
        damping: Levenberg-Marquardt damping of the QP.
        posture_cost: weight pulling the arm towards its rest posture (keeps the elbow up).
        max_joint_speed: joint velocity limit in [rad/s].
        min_wall_distance: arm links keep this far from the container walls in [m].
    """

    dt: float = 0.02
    max_iterations: int = 300
    position_tolerance: float = 1e-3
    orientation_tolerance: float = 1e-2
    damping: float = 1e-3
    posture_cost: float = 1e-4
    max_joint_speed: float = math.pi
    min_wall_distance: float = 0.01


def tool_target(position: Sequence[float], yaw: float) -> np.ndarray:
    """4x4 world pose of the tool site pointing down, rotated by ``yaw`` about world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_TOOL_DOWN
    pose[:3, 3] = position
    return pose


class ArmIK:
    """Solves tool-site poses for the arm of an arm-only cell model."""

    def __init__(self, model: mujoco.MjModel, tool_site: str, rest_q: Sequence[float],
                 wall_geoms: Sequence[str | int] = (), arm_geoms: Sequence[str | int] = (),
                 params: IKParams | None = None, stopwatch: Stopwatch | None = None) -> None:
        """Sets up tasks and limits.

        Args:
            model: arm-only model (no free joints).
            tool_site: name of the tool site.
            rest_q: rest posture for the posture task [rad].
            wall_geoms: container geoms the arm must not touch.
            arm_geoms: arm and tool collision geoms checked against ``wall_geoms``.
            params: solver settings.
            stopwatch: solving time is added to its ``ik`` category (benchmarks).
        """
        if any(model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE for j in range(model.njnt)):
            raise PlannerError("ArmIK needs an arm-only model: it has free joints")
        self.model = model
        self.params = params or IKParams()
        self.stopwatch = stopwatch or Stopwatch()
        self.configuration = mink.Configuration(model)
        self.tool_site = tool_site
        self.frame_task = mink.FrameTask(tool_site, "site", position_cost=1.0,
                                         orientation_cost=1.0, lm_damping=1e-3)
        self.posture_task = mink.PostureTask(model, cost=self.params.posture_cost)
        self.rest_q = np.asarray(rest_q, dtype=float)
        self.posture_task.set_target(self.rest_q)
        joint_names = [model.joint(j).name for j in range(model.njnt)]
        self.limits: list = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, {n: self.params.max_joint_speed for n in joint_names}),
        ]
        if wall_geoms and arm_geoms:
            self.limits.append(mink.CollisionAvoidanceLimit(
                model, [(list(arm_geoms), list(wall_geoms))],
                minimum_distance_from_collisions=self.params.min_wall_distance,
                collision_detection_distance=self.params.min_wall_distance + 0.05))

    def error(self) -> tuple[float, float]:
        """Current (position [m], orientation [rad]) error of the frame task."""
        err = self.frame_task.compute_error(self.configuration)
        return float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))

    def solve(self, T_world_tool: np.ndarray, q_start: Sequence[float]) -> np.ndarray:
        """Joint positions that put the tool site at ``T_world_tool``.

        Args:
            T_world_tool: 4x4 target pose of the tool site in the world.
            q_start: joint positions to start from [rad] (the current arm state).

        Raises:
            UnreachableError: no convergence within the tolerances and iterations, from
                ``q_start`` nor from the rest posture (a second start escapes the local
                minima a joint or wall limit can hold the first in).
        """
        with self.stopwatch.measure("ik"):
            try:
                return self._solve_from(T_world_tool, q_start)
            except UnreachableError:
                if np.allclose(q_start, self.rest_q):
                    raise
                return self._solve_from(T_world_tool, self.rest_q)

    def _solve_from(self, T_world_tool: np.ndarray, q_start: Sequence[float]) -> np.ndarray:
        p = self.params
        self.configuration.update(np.asarray(q_start, dtype=float))
        rotation = mink.SO3.from_matrix(np.asarray(T_world_tool[:3, :3]))
        target = mink.SE3.from_rotation_and_translation(rotation, np.asarray(T_world_tool[:3, 3]))
        self.frame_task.set_target(target)
        tasks = [self.frame_task, self.posture_task]
        for _ in range(p.max_iterations):
            pos_err, rot_err = self.error()
            if pos_err <= p.position_tolerance and rot_err <= p.orientation_tolerance:
                return self.configuration.q.copy()
            try:
                velocity = mink.solve_ik(self.configuration, tasks, p.dt, "daqp",
                                         damping=p.damping, limits=self.limits)
            except (mink.NoSolutionFound, AssertionError) as exc:  # infeasible QP
                raise UnreachableError(f"IK has no solution towards {T_world_tool[:3, 3]}: "
                                       f"{exc or type(exc).__name__}") from None
            self.configuration.integrate_inplace(velocity, p.dt)
        pos_err, rot_err = self.error()
        raise UnreachableError(
            f"tool pose at {np.round(T_world_tool[:3, 3], 3).tolist()} not reached: "
            f"error {pos_err * 1000:.1f} mm, {math.degrees(rot_err):.1f} deg after "
            f"{p.max_iterations} iterations"
        )
