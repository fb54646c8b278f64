"""Picking an object off the staging table with the suction cup, as the robot twin does.

:class:`Picking` is a mixin of :class:`twin.robot.RobotExecutor`: it puts the next object
on the staging table (upright, or in the resting pose its placement lays it down in, as a
re-orienting feeder presents it; :mod:`twin.grip`), hovers the cup above the object's top,
descends straight onto its suction point, attaches and lifts it as high as the transit over
the rim needs (or as high as the arm reaches above the staging table). A pick fails
(SuctionError) when the cup knocked the object over on the way in or lost it on the way up.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from planner.rests import UPRIGHT, Quaternion
from twin.cell import Cell
from twin.grip import Grip, grip_for
from twin.ik import ArmIK, UnreachableError, tool_target
from twin.motion import ArmController
from twin.physics import ObjectModel
from twin.robot_params import RobotParams
from twin.suction import Suction, SuctionError


class Picking:
    """Stages, grasps and lifts objects with the executor's arm (a mixin).

    The executor that mixes it in provides the attributes annotated below, the body
    bookkeeping methods ``_activate``, ``_qadr`` and ``_vadr``, and the container rim height
    ``_rim`` (:class:`twin.placing.Placing`).
    """

    robot: RobotParams
    cell: Cell
    model: mujoco.MjModel
    data: mujoco.MjData
    bodies: list[str]
    objects: list[ObjectModel]
    hull_points: list[np.ndarray]
    ik: ArmIK
    arm: ArmController
    suction: Suction
    _carrying: bool
    _ball_centres: list[np.ndarray | None]
    _presented: dict[int, Quaternion]
    _grips: dict[tuple[str, Quaternion], Grip]

    def _grip(self, index: int, rest: Quaternion | None = None) -> Grip:
        """Where the cup holds object ``index`` presented in ``rest`` (default: in the pose
        it was staged in)."""
        obj = self.objects[index]
        key = (obj.name, self._presented.get(index, UPRIGHT) if rest is None else rest)
        if key not in self._grips:
            self._grips[key] = grip_for([np.asarray(h.vertices) for h in obj.hulls], obj.com,
                                        obj.suction_point, key[1])
        return self._grips[key]

    def _stage(self, index: int, rest: Quaternion = UPRIGHT) -> None:
        """Puts the object on the staging table in ``rest`` (its lowest point on the table,
        its turned bounding box centred on the staging spot) and lets it rest."""
        self._presented[index] = rest
        sx, sy = self.cell.layout.staging_center_xy
        z = self.cell.layout.staging_z + 0.001
        if rest != UPRIGHT:
            grip = self._grip(index)
            sx, sy = sx - grip.middle_xy[0], sy - grip.middle_xy[1]
            z -= grip.lowest
        qadr, vadr = self._qadr(index), self._vadr(index)
        self._activate(index, True)
        self.data.qpos[qadr:qadr + 3] = [sx, sy, z]
        self.data.qpos[qadr + 3:qadr + 7] = rest
        self.data.qvel[vadr:vadr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.arm.hold(0.2)

    def _pick_yaw(self, index: int) -> float:
        """World yaw [rad] of the tool when it picks object ``index``: the yaw the object
        was put down with (:meth:`_stage` stages every object at 0), so that it keeps its yaw
        relative to the tool and arrives at its planned yaw."""
        return 0.0

    def _suction_world(self, index: int) -> np.ndarray:
        """World position [m] of object ``index``'s suction point."""
        body = self.data.body(self.bodies[index])
        return body.xmat.reshape(3, 3) @ self._grip(index).suction_point + body.xpos

    def _pick(self, index: int) -> None:
        """Approaches, descends onto the suction point, attaches and lifts (as high as the
        transit needs, or as the arm reaches above the staging table)."""
        grasp = self._suction_world(index)
        # Hover above the object's top, not above the suction point: into a mug or bowl the
        # spot lies deep inside, and a hover at spot height sweeps the cup into the rim.
        hover = max(grasp[2], self._top_world(index)) + self.robot.approach_height
        resting = self.data.body(self.bodies[index]).xmat.reshape(3, 3)[:, 2].copy()
        yaw = self._pick_yaw(index)
        self.arm.move_to([grasp[0], grasp[1], hover], yaw)
        self.arm.move_straight(grasp + [0, 0, 0.001], yaw)
        up_now = self.data.body(self.bodies[index]).xmat.reshape(3, 3)[:, 2]
        tilted = math.degrees(math.acos(float(np.clip(resting @ up_now, -1.0, 1.0))))
        if tilted > self.robot.max_pick_tilt and self._ball_centres[index] is None:
            raise SuctionError(f"the cup knocked the object over on the staging table "
                               f"(tilted it {tilted:.0f} deg)")
        self.suction.attach(self.data, self.bodies[index])
        self._carrying = True
        self.arm.move_straight(self._lift_target(index, grasp, yaw), yaw)
        if self.suction.lost:
            raise SuctionError(self.suction.lost)

    def _top_world(self, index: int) -> float:
        """World height [m] of the highest point of object ``index``'s hulls."""
        body = self.data.body(self.bodies[index])
        points = self.hull_points[index]
        return float((points @ body.xmat.reshape(3, 3).T + body.xpos)[:, 2].max())

    def _lift_target(self, index: int, grasp: np.ndarray, yaw: float = 0.0) -> np.ndarray:
        """Where to lift a grasped object: high enough to carry it over the rim, else the
        highest point above the grasp the arm reaches (the transit climbs the rest)."""
        hang = self._grip(index).hang  # the object reaches this far below the cup
        low = grasp[2] + 2 * self.robot.approach_height
        high = max(low, self._rim() + hang + self.robot.transit_clearance)
        for z in np.arange(high, low, -0.02):
            target = np.array([grasp[0], grasp[1], z])
            try:
                self.ik.solve(tool_target(target, yaw), self.arm.target)
            except UnreachableError:
                continue
            return target
        return np.array([grasp[0], grasp[1], low])
