"""Robot mode: the Panda picks each object from the staging area with suction and places it.

scan -> plan -> pick -> place -> release -> settle -> rescan. The object waits on a staging
slot, upright or in the resting pose the placement lays it down in (a re-orienting feeder
presents it so; :mod:`twin.grip`); the arm approaches above it, descends onto its suction
point, attaches, lifts, moves at a safe height while turning to the planned yaw, descends
to the planned pose plus a small clearance, releases and retreats out of the camera's view.
A placement the IK cannot reach falls back to the object's next candidate (before the
pick any, in another resting pose too: the feeder presents it again; after it, those in
the pose it holds); one whose object ends outside the container, or is lost, counts as
failed.

:class:`RobotExecutor` runs the episode and moves the arm; the pick off the staging table
comes from :class:`twin.picking.Picking`, the tool paths down to a release from
:class:`twin.placing.Placing`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import Counter
from collections.abc import Sequence

import mujoco
import numpy as np

from planner.container import ContainerSpec
from planner.episode import ExecutionOutcome
from planner.packer import Proposal
from planner.placement import Placement
from planner.rests import Quaternion
from planner.shapes import ObjectShape
from twin.cell import ARM_JOINTS, HOME_QPOS, CameraSpec, Cell, CellLayout, wrist_collision_geoms
from twin.grip import Grip
from twin.ik import ArmIK, UnreachableError, tool_target
from twin.motion import ArmController
from twin.nudge import NudgeParams
from twin.physics import ObjectModel, PhysicsExecutor, SettleParams
from twin.picking import Picking
from twin.placing import Placing
from twin.rehearsal import RehearsalParams, candidate_pool
from twin.robot_params import RobotParams
from twin.settle import clear_warnings
from twin.settling import unstable_reason
from twin.suction import Suction, SuctionError, add_suction_welds
from twin.tool_room import tool_has_room

TOOL_BODY = "panda/tool/suction_tool"
CUP_GEOM = "panda/tool/cup_collision"
SCAN_QPOS = (math.pi / 2, *HOME_QPOS[1:])
"""Arm posture during scans: the home pose swung aside, out of the camera's view."""


class ToolRoomError(UnreachableError):
    """The suction cup would hit a wall or a taller neighbour on the way to a release."""


class RobotExecutor(Picking, Placing, PhysicsExecutor):
    """Executes placements with the simulated arm (planner ``Executor`` protocol); the pick
    comes from :class:`twin.picking.Picking`, the release paths from
    :class:`twin.placing.Placing`."""

    def __init__(self, objects: Sequence[ObjectModel], container: ContainerSpec | None = None,
                 layout: CellLayout | None = None, settle: SettleParams | None = None,
                 params: RobotParams | None = None,
                 rehearsal: RehearsalParams | None = None,
                 nudge: NudgeParams | None = None, camera: CameraSpec | None = None) -> None:
        """Builds the cell, the arm-only IK model, suction welds and the controller
        (arguments as :class:`twin.physics.PhysicsExecutor`'s)."""
        self.robot = params or RobotParams()
        self._arm_wall_contacts = 0
        self._max_load = 0.0
        self._carrying = False  # vacuum checked from the lift to the start of the descent
        self._wall_mask = self._arm_mask = np.zeros(0, dtype=bool)  # per geom, set below
        super().__init__(objects, container, layout, settle, self.robot.record_rate, rehearsal,
                         nudge, camera)
        self._wall_mask = np.zeros(self.model.ngeom, dtype=bool)
        self._wall_mask[[self.model.geom(n).id for n in Cell.WALL_GEOMS]] = True
        tool = self.model.body(TOOL_BODY).id
        self._arm_mask = self.model.geom_bodyid == tool
        self._arm_mask[list(wrist_collision_geoms(self.model))] = True
        self.suction = Suction(self.model, TOOL_BODY, CUP_GEOM)
        self._cup_radius = float(self.model.geom(CUP_GEOM).size[0])
        self._heightmap: np.ndarray | None = None  # the scan the current plan was made on
        self._grips: dict[tuple[str, Quaternion], Grip] = {}  # by object name and pose
        self._presented: dict[int, Quaternion] = {}  # the pose each object was staged in
        self.arm = ArmController(self.model, self.data, self.ik, ARM_JOINTS,
                                 on_step=self._record)

    def _before_objects(self, cell: Cell) -> None:
        ik_model = cell.spec.compile()  # before objects: the IK never sees free bodies
        self.ik = ArmIK(ik_model, Cell.TOOL_SITE, HOME_QPOS, Cell.WALL_GEOMS,
                        wrist_collision_geoms(ik_model), stopwatch=self.stopwatch)

    def _after_objects(self, cell: Cell) -> None:
        add_suction_welds(cell.spec, TOOL_BODY, self.bodies)

    def _record(self) -> None:
        if self._carrying and self.suction.held is not None:
            self.suction.check_vacuum(self.data)
            self._max_load = max(self._max_load, self.suction.seal_load(self.data))
        if self.data.ncon and self._wall_mask.size:
            first, second = self.data.contact.geom1, self.data.contact.geom2
            wall, arm = self._wall_mask, self._arm_mask
            hits = (wall[first] & arm[second]) | (wall[second] & arm[first])
            self._arm_wall_contacts += int(hits.sum())
        super()._record()

    # -- episode --------------------------------------------------------------------------
    def reset(self, container: ContainerSpec) -> np.ndarray:
        """Resets the cell with the arm in its scan posture and returns the first scan."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        self.data.qpos[self.arm.qpos_adr] = SCAN_QPOS
        self.data.ctrl[self.arm.actuators] = SCAN_QPOS
        self.arm.target = np.array(SCAN_QPOS)
        mujoco.mj_forward(self.model, self.data)
        self._used, self._placed, self._moving = set(), [], None
        for i in range(len(self.bodies)):
            self._activate(i, False)
        self.suction.release(self.data)
        self._heightmap = None
        heightmap = self._take_scan().heightmap
        self.stopwatch.take()  # the first scan belongs to no step's timings
        return heightmap

    def restore(self, snapshot: dict[str, np.ndarray]) -> None:
        """Puts the scene back as :meth:`snapshot` saw it, the arm holding its posture."""
        super().restore(snapshot)
        self._heightmap = None
        self.suction.release(self.data)
        self.arm.target = self.data.ctrl[self.arm.actuators].copy()

    def execute(self, shape: ObjectShape, placement: Placement,
                proposal: Proposal) -> ExecutionOutcome:
        """Picks the object from staging, places it as planned (or the next reachable
        candidate of the same object), settles and rescans."""
        start = time.perf_counter()
        outcome = self._execute(shape, placement, proposal)
        timings = self.stopwatch.take()
        timings["physics"] = time.perf_counter() - start - sum(timings.values())
        outcome.info["timings"] = timings
        return outcome

    def _execute(self, shape: ObjectShape, placement: Placement,
                 proposal: Proposal) -> ExecutionOutcome:
        self._begin_execution()
        saved, frames = self._state(), len(self._frames)
        index = self._arrival(shape.name)
        body = self.bodies[index]
        self._heightmap = proposal.heightmap
        self._stage(index, placement.rest)
        ranked = candidate_pool(shape, self.cell.container, placement, proposal)
        self._nudges, self._skipped = {}, Counter()
        chosen, rehearsal = self._rehearsed(index, ranked, lambda c: self._prepared(index, c))
        if chosen is None:
            outcome = self._set_aside(index, proposal, rehearsal)
            self.stopwatch.add(outcome.info.pop("timings"))  # execute() reports them
            return outcome
        if chosen.rest != self._presented[index]:  # the pose the arm reaches is another one
            self._stage(index, chosen.rest)
        first = rehearsal.get("candidate_rank", 0)
        info: dict = {"body": body, "unreachable": 0, **rehearsal}
        self._arm_wall_contacts, self._max_load = 0, 0.0
        clear_warnings(self.data)  # count only the warnings of this placement's motion
        try:
            self._pick(index)
        except (UnreachableError, SuctionError) as exc:
            if self._motion_diverged():
                return self._diverged(index, info, saved, frames, proposal)
            return self._fail(index, info, f"pick failed: {exc}",
                              dropped=self.suction.lost is not None)
        # the chosen pose, else the next one the arm reaches from here in the pose it holds
        order = [first] + [rank for rank in range(len(ranked))
                           if rank != first and ranked[rank].rest == chosen.rest]
        for rank in order:
            pose = chosen if rank == first else self._prepared(index, ranked[rank])
            if pose is None:
                info["unreachable"] += 1
                continue
            try:
                self._place(index, pose)
            except UnreachableError:
                info["unreachable"] += 1
                continue
            except SuctionError as exc:
                if self._motion_diverged():
                    return self._diverged(index, info, saved, frames, proposal)
                return self._fail(index, info, f"dropped in transit: {exc}", dropped=True)
            info["candidate_rank"] = rank
            info["executed"] = pose.to_dict()
            info.update(self._preparation_record(pose))
            break
        else:
            if self._motion_diverged():
                return self._diverged(index, info, saved, frames, proposal)
            return self._fail(index, info, "no candidate reachable")
        info["max_cup_load"] = self._max_load
        self.suction.release(self.data)
        self.arm.hold(0.1)
        self._retreat()
        if self._motion_diverged():
            return self._diverged(index, info, saved, frames, proposal)
        self._moving = index
        if self._fault_now == "blowup":
            self.data.qvel[self._vadr(index):self._vadr(index) + 6] = np.nan
        settle_time, stable = self._settle()
        if not stable and self.instability and "diverged" in self.instability:
            return self._diverged(index, info, saved, frames, proposal)
        T = self.cell.T_world_container
        planned_world = T[:3, :3] @ np.asarray(pose.position) + T[:3, 3]
        realisation = self._realisation(index, planned_world, pose.rotation, settle_time,
                                        stable)
        success = realisation.in_container
        if success:
            self._placed.append(index)
        info.update(realisation.to_dict())
        info["arm_wall_contacts"] = self._arm_wall_contacts
        scan = self._scan(proposal, shape, pose if success else None)
        return ExecutionOutcome(heightmap=scan, success=success, info=info)

    def _motion_diverged(self) -> bool:
        """Whether the arm's motion since the pick began left the simulation untrustworthy
        (a non-finite state, or a bad qpos/qvel/qacc warning: MuJoCo then resets the whole
        scene); ``instability`` says why."""
        self.instability = unstable_reason(self.model, self.data, 0.0, math.inf)
        return self.instability is not None

    def _diverged(self, index: int, info: dict, saved: np.ndarray, frames: int,
                  proposal: Proposal) -> ExecutionOutcome:
        """A placement whose simulation blew up (MuJoCo reset its state): the scene is put
        back as it was before the pick, its frames dropped, and the placement fails."""
        self._set_state(saved)
        del self._frames[frames:], self._frame_times[frames:]
        self._park(index)
        self.suction.release(self.data)
        self.arm.target = self.data.ctrl[self.arm.actuators].copy()
        mujoco.mj_forward(self.model, self.data)
        info["error"] = f"unstable: {self.instability}; the scene was put back as before"
        info.update(stable=False, in_container=False)
        return ExecutionOutcome(heightmap=self._scan(proposal, None, None), success=False,
                                info=info)

    def _fail(self, index: int, info: dict, reason: str,
              dropped: bool = False) -> ExecutionOutcome:
        """A failed placement. An object dropped in transit falls and settles where it may;
        one that came to rest inside the container stays (the scan sees it), any other is
        cleared away (parked)."""
        self.suction.release(self.data)
        kept = False
        if dropped:
            self._moving = index
            self._settle()
            self._moving = None
            kept = self._inside(index)
        if kept:
            self._placed.append(index)
        else:
            self._park(index)
        self._retreat()
        mujoco.mj_forward(self.model, self.data)
        info["error"] = reason
        info["dropped_in_container"] = kept
        return ExecutionOutcome(heightmap=self._take_scan().heightmap, success=False,
                                info=info)

    def _solve_place(self, index: int, placement: Placement) -> list[np.ndarray]:
        """The tool's waypoints to ``placement`` (:meth:`_place_paths`): the first path the
        IK reaches all along, after checking that the cup finds room between walls and
        neighbours (:func:`twin.tool_room.tool_has_room`; raises UnreachableError)."""
        if self._fault_now == "unreachable":
            raise UnreachableError("injected IK failure (SDFPACK_TWIN_FAULT)")
        if self._heightmap is not None:
            grasp = np.asarray(placement.position) + self._suction_offset(index, placement)
            if not tool_has_room(self._heightmap, self.cell.container, (grasp[0], grasp[1]),
                                 grasp[2] + self.robot.place_clearance, self._cup_radius):
                raise ToolRoomError("no room for the suction cup between the walls and the "
                                    "neighbours at this pose")
        failure = UnreachableError("no path reaches the release")
        for path in self._place_paths(index, placement):
            q = self.arm.target
            try:
                for point in path:
                    q = self.ik.solve(tool_target(point, self.cell.world_yaw(placement.yaw)), q)
            except UnreachableError as exc:
                failure = exc
                continue
            return path
        raise failure

    def _prepared(self, index: int, placement: Placement) -> Placement | None:
        """``placement`` nudged into the scanned free space (:mod:`twin.nudge`), if it has
        room there, the cup finds room between walls and neighbours
        (:func:`twin.tool_room.tool_has_room`) and the IK reaches the whole descent; else
        None."""
        pose = self._nudged(index, placement)
        if pose is None:
            return None
        try:
            self._solve_place(index, pose)
        except UnreachableError as exc:
            self._skipped["no room for the cup" if isinstance(exc, ToolRoomError)
                          else "unreachable"] += 1
            return None
        return pose

    def _place(self, index: int, placement: Placement) -> None:
        """Moves the held object to ``placement`` (raises UnreachableError before moving)."""
        path = self._solve_place(index, placement)
        if self._fault_now == "armblowup":
            arm = np.isin(self.model.jnt_qposadr, self.arm.qpos_adr)
            self.data.qvel[self.model.jnt_dofadr[arm]] = np.nan
        # Straight lines at safe heights: a joint-space move could sag into the walls.
        lifted = self.data.site(Cell.TOOL_SITE).xpos
        yaw = self.cell.world_yaw(placement.yaw)
        self.arm.move_straight([path[0][0], path[0][1], max(path[0][2], lifted[2])],
                               yaw, start_yaw=_yaw_of_tool(self.data))
        for point in path[1:-1]:
            self.arm.move_straight(point, yaw)
        self._carrying = False  # the slow final descent may press the object onto the pile
        if self.suction.lost:
            raise SuctionError(self.suction.lost)
        self.arm.move_straight(path[-1], yaw)
        if self.suction.lost:
            raise SuctionError(self.suction.lost)
        if self.suction.slip(self.data) > self.robot.max_slip:
            raise SuctionError("object slipped off the cup during transport")

    def _retreat(self) -> None:
        tool = self.data.site(Cell.TOOL_SITE).xpos.copy()
        rim = self.cell.T_world_container[2, 3] + self.cell.container.height
        with contextlib.suppress(UnreachableError):  # the scan posture still clears the view
            self.arm.move_straight([tool[0], tool[1], max(tool[2], rim) + 0.1],
                                   _yaw_of_tool(self.data))
        self.arm.move_joints([np.array(SCAN_QPOS)])


def _yaw_of_tool(data: mujoco.MjData) -> float:
    x_axis = data.site(Cell.TOOL_SITE).xmat.reshape(3, 3)[:, 0]
    return math.atan2(x_axis[1], x_axis[0])
