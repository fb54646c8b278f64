"""Physics mode (as the paper did in PyBullet): spawn each object at its planned pose just
above its rest height, let it settle under MuJoCo physics, rescan with the depth camera.

Every object of the sequence is a free body from the start, parked weightless and without
contacts on its own spot far below the cell until it is placed, so the model compiles once.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Protocol

import mujoco
import numpy as np

from planner.container import ContainerSpec
from planner.episode import ExecutionOutcome
from planner.errors import PlannerError
from planner.feasibility import apply_placement
from planner.meshgen import TriangleMesh
from planner.packer import Proposal
from planner.placement import Placement
from planner.scan import ScanResult, fuse_prediction, heightmap_from_frames
from planner.shapes import ObjectShape
from twin.bodies import add_object_body
from twin.camera import ScanCamera
from twin.cell import CameraSpec, Cell, CellLayout, build_cell
from twin.nudge import Nudge, NudgeParams, Nudger
from twin.realisation import Realisation
from twin.rehearsal import RehearsalParams, candidate_pool, choose_candidate
from twin.settling import SettleParams, Settling
from twin.stopwatch import Stopwatch
from twin.symmetry import ball_centre, revolution_axis
from twin.world import apply_physics_options

PARKING_Z = -20.0  # [m] height of the parking spots
PARKING_PITCH = 0.6  # [m] spacing of parking spots

TWIN_FAULT_ENV = "SDFPACK_TWIN_FAULT"
"""Fault injection for the tests of the twin's failure handling: ``KIND:N`` with KIND
``blowup`` (a NaN velocity is put into the placed object as its settling starts, so MuJoCo's
state diverges), ``armblowup`` (robot mode: a NaN velocity is put into the arm as it sets off
with the object, so the state diverges during the arm's motion) or ``unreachable`` (robot
mode: the IK reaches no release pose), at the N-th
placement (from 0) an executor executes. Read once when the executor is built; off when
unset."""


def _twin_fault() -> tuple[str, int] | None:
    """The fault :data:`TWIN_FAULT_ENV` asks for, or None."""
    spec = os.environ.get(TWIN_FAULT_ENV)
    if not spec:
        return None
    kind, _, at = spec.partition(":")
    if kind not in ("blowup", "armblowup", "unreachable") or not at.isdigit():
        raise PlannerError(
            f"{TWIN_FAULT_ENV}='{spec}' is not blowup:N, armblowup:N or unreachable:N")
    return kind, int(at)


class ObjectModel(Protocol):
    """What the twin needs of an object (``objectlib.records.ProcessedObject`` has it)."""

    name: str
    hulls: tuple[TriangleMesh, ...]
    mass: float
    com: np.ndarray
    visual: TriangleMesh
    color_rgb: tuple[float, float, float]
    suction_point: np.ndarray


class PhysicsExecutor(Settling):
    """Executes placements by spawning and settling objects (planner ``Executor`` protocol);
    spawning, settling and measuring come from :class:`twin.settling.Settling`."""

    def __init__(self, objects: Sequence[ObjectModel], container: ContainerSpec | None = None,
                 layout: CellLayout | None = None, params: SettleParams | None = None,
                 record_rate: float = 30.0, rehearsal: RehearsalParams | None = None,
                 nudge: NudgeParams | None = None, camera: CameraSpec | None = None) -> None:
        """Builds the cell with one free body per sequence object.

        Args:
            objects: the sequence's objects in arrival order (names may repeat: each arrival
                gets its own body).
            container: the container.
            layout: cell layout.
            params: settling criteria.
            record_rate: trajectory frames per simulated second [Hz].
            rehearsal: how placements are rehearsed before execution (default: on).
            nudge: how placements are centred in the free space the scan shows (default:
                on, see :mod:`twin.nudge`).
            camera: the scan cameras (default: one, see :class:`twin.cell.CameraSpec`).
        """
        self.params = params or SettleParams()
        self.rehearsal_params = rehearsal or RehearsalParams()
        self.record_rate = record_rate
        self._frames: list[np.ndarray] = []
        self._frame_times: list[float] = []
        self.stopwatch = Stopwatch()
        self._fault = _twin_fault()
        self._executions = 0  # placements executed, for the fault injection
        self._fault_now: str | None = None
        self.cell: Cell = build_cell(container or ContainerSpec(), layout, camera)
        spec = self.cell.spec
        apply_physics_options(spec)
        self._before_objects(self.cell)
        self.bodies: list[str] = []
        side = max(1, math.ceil(math.sqrt(len(objects))))
        for i, obj in enumerate(objects):
            body = f"obj{i:03d}"
            park = [(i % side) * PARKING_PITCH, (i // side) * PARKING_PITCH, PARKING_Z]
            add_object_body(spec, body, obj.hulls, obj.mass, np.asarray(obj.com), park,
                            [1, 0, 0, 0], visual=obj.visual, rgba=(*obj.color_rgb, 1.0))
            self.bodies.append(body)
        self.objects = list(objects)
        self.hull_points = [np.concatenate([np.asarray(h.vertices) for h in obj.hulls])
                            for obj in objects]  # per object, in its own frame [m]
        self._after_objects(self.cell)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.camera = ScanCamera(self.cell, self.model)
        self.nudger = Nudger(self.cell.container, nudge)
        self._nudges: dict[Placement, Nudge] = {}  # prepared pose -> its nudge, this step
        self._skipped: Counter[str] = Counter()  # candidates not prepared this step, by reason
        self._used: set[int] = set()
        self._placed: list[int] = []
        self._moving: int | None = None
        distinct = {o.name: o.visual for o in self.objects}  # once per object, not per arrival
        balls = {name: ball_centre(visual) for name, visual in distinct.items()}
        axes = {name: revolution_axis(visual) for name, visual in distinct.items()}
        self._ball_centres = [balls[obj.name] for obj in self.objects]
        self._axes = [axes[obj.name] for obj in self.objects]
        self._collision = {i: [g for g in range(self.model.ngeom)
                               if self.model.geom_bodyid[g] == self.model.body(b).id
                               and self.model.geom_contype[g]]
                           for i, b in enumerate(self.bodies)}
        for i in range(len(self.bodies)):
            self._activate(i, False)

    def _activate(self, index: int, active: bool) -> None:
        """Switches an object between parked (weightless, no contacts) and live."""
        geoms = self._collision[index]
        self.model.geom_contype[geoms] = int(active)
        self.model.geom_conaffinity[geoms] = int(active)
        self.model.body_gravcomp[self.model.body(self.bodies[index]).id] = 0.0 if active else 1.0
        vadr = self._vadr(index)
        self.data.qvel[vadr:vadr + 6] = 0.0

    def _before_objects(self, cell: Cell) -> None:
        """Hook for subclasses: edit the cell before the object bodies are added."""

    def _after_objects(self, cell: Cell) -> None:
        """Hook for subclasses: edit the cell after the object bodies were added."""

    def _record(self) -> None:
        """Keeps a frame of every body's pose at ``record_rate`` (called after each step)."""
        if not self._frame_times or \
                self.data.time - self._frame_times[-1] >= 1.0 / self.record_rate - 1e-9:
            self._frames.append(self.data.qpos.copy())
            self._frame_times.append(float(self.data.time))

    def take_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Frames recorded since the last call: times ``[T]`` [s] and qpos ``[T, nq]``."""
        times = np.array(self._frame_times)
        frames = np.array(self._frames).reshape(len(self._frames), self.model.nq)
        self._frames, self._frame_times = [], []
        return times, frames

    def close(self) -> None:
        """Frees the renderer."""
        self.camera.close()

    def _take_scan(self) -> ScanResult:
        """Renders and back-projects the depth cameras (timed as ``render``); the nudger
        keeps their points."""
        with self.stopwatch.measure("render"):
            frames = self.camera.frames(self.data)
            points = [frame.image_points(self.cell.container) for frame in frames]
            self.nudger.observe(np.concatenate([p.cloud for p in points]))
            return heightmap_from_frames(frames, self.cell.container, points=points,
                                         cell_margin=self.nudger.params.cell_margin)

    def _nudged(self, index: int, placement: Placement) -> Placement | None:
        """``placement`` centred in the scanned free space (:mod:`twin.nudge`), or None when
        even the best shift leaves less than the minimum gap."""
        params = self.nudger.params
        if not params.enabled:
            return placement
        with self.stopwatch.measure("nudge"):
            moved, found = self.nudger.apply(self.objects[index].name,
                                             self.objects[index].hulls, placement)
        if found.gap < params.min_gap:
            self._skipped["no room for the object"] += 1
            return None
        self._nudges[moved] = found
        return moved

    def _preparation_record(self, placement: Placement) -> dict:
        """How ``placement`` was prepared: its nudge, and the candidates skipped before it."""
        found = self._nudges.get(placement)
        return {"skipped": dict(self._skipped),
                **({} if found is None else {"nudge": found.to_dict()})}

    def _qadr(self, index: int) -> int:
        return int(self.model.joint(f"{self.bodies[index]}/free").qposadr[0])

    def _vadr(self, index: int) -> int:
        return int(self.model.joint(f"{self.bodies[index]}/free").dofadr[0])

    def reset(self, container: ContainerSpec) -> np.ndarray:
        """Resets the cell (arm swung out of view) and returns the first scan."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        self.data.qpos[0] = math.pi / 2  # arm out of the camera's view
        self.data.ctrl[0] = math.pi / 2
        mujoco.mj_forward(self.model, self.data)
        self._used, self._placed, self._moving = set(), [], None
        for i in range(len(self.bodies)):
            self._activate(i, False)
        heightmap = self._take_scan().heightmap
        self.stopwatch.take()  # the first scan belongs to no step's timings
        return heightmap

    def execute(self, shape: ObjectShape, placement: Placement,
                proposal: Proposal) -> ExecutionOutcome:
        """Spawns the next arrival of ``shape`` at the planned pose (or, with rehearsal, at
        the best-ranked candidate of the same object that rehearses well) and lets it settle."""
        self._begin_execution()
        index = self._arrival(shape.name)
        candidates = candidate_pool(shape, self.cell.container, placement, proposal)
        self._nudges, self._skipped = {}, Counter()
        chosen, rehearsal = self._rehearsed(index, candidates,
                                            lambda c: self._nudged(index, c))
        if chosen is None:
            return self._set_aside(index, proposal, rehearsal)
        saved, frames = self._state(), len(self._frames)
        planned_world = self._spawn(index, chosen)
        if self._fault_now == "blowup":
            self.data.qvel[self._vadr(index):self._vadr(index) + 6] = np.nan
        settle_time, stable = self._settle()
        error = None
        if not stable:  # restore the last good state (its frames too), count a failure
            error = f"unstable: {self.instability}; the scene was put back as before"
            self._set_state(saved)
            del self._frames[frames:], self._frame_times[frames:]
            self._park(index)
            mujoco.mj_forward(self.model, self.data)
        realisation = self._realisation(index, planned_world, chosen.rotation, settle_time,
                                        stable)
        success = stable and realisation.in_container
        if success:
            self._placed.append(index)
        scan = self._scan(proposal, shape, chosen if success else None)
        return ExecutionOutcome(heightmap=scan, success=success,
                                info={"body": self.bodies[index], **realisation.to_dict(),
                                      **rehearsal, **self._preparation_record(chosen),
                                      "executed": chosen.to_dict(),
                                      **({} if error is None else {"error": error}),
                                      "timings": self.stopwatch.take()})

    def _begin_execution(self) -> None:
        """Counts a placement and arms the injected fault (:data:`TWIN_FAULT_ENV`) for it."""
        at, self._executions = self._executions, self._executions + 1
        self._fault_now = self._fault[0] if self._fault and self._fault[1] == at else None

    def _state(self) -> np.ndarray:
        """MuJoCo's whole integration state (positions, velocities, controls, welds, time)."""
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, kind))
        mujoco.mj_getState(self.model, self.data, state, kind)
        return state

    def _set_state(self, state: np.ndarray) -> None:
        """Puts back a state of :meth:`_state`."""
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)

    def _set_aside(self, index: int, proposal: Proposal, rehearsal: dict) -> ExecutionOutcome:
        """A failed placement without executing it: no candidate rehearsed well enough, or
        the arm reaches none."""
        self._park(index)
        mujoco.mj_forward(self.model, self.data)
        why = "no candidate pose has room and is reachable" \
            if rehearsal.get("reachable") is False \
            else "no candidate rehearsed within the veto tolerance"
        info = {"body": self.bodies[index], **rehearsal, "set_aside": True,
                "skipped": dict(self._skipped), "error": f"set aside: {why}"}
        return ExecutionOutcome(heightmap=self._scan(proposal, None, None), success=False,
                                info={**info, "timings": self.stopwatch.take()})

    def _scan(self, proposal: Proposal, shape: ObjectShape | None,
              placed: Placement | None) -> np.ndarray:
        """Rescans the container; cells the camera cannot see take the planner's prediction
        (the proposal's heightmap with ``placed`` added), capped by the scan
        (:func:`planner.scan.fuse_prediction`)."""
        scan = self._take_scan()
        predicted = proposal.heightmap if placed is None else apply_placement(
            proposal.heightmap, shape.orientations[placed.yaw_index], placed.ix, placed.iy,
            placed.z)
        return fuse_prediction(scan, predicted)

    def _rehearsed(self, index: int, candidates: list[Placement],
                   prepare: Callable[[Placement], Placement | None]
                   ) -> tuple[Placement | None, dict]:
        """The pose to execute and what rehearsing it found (see :mod:`twin.rehearsal`);
        without rehearsal the first candidate ``prepare`` accepts."""
        if not self.rehearsal_params.enabled:
            for rank, candidate in enumerate(candidates):
                pose = prepare(candidate)
                if pose is not None:
                    return pose, {"candidate_rank": rank}
            return None, {"reachable": False}
        def timed(candidate: Placement) -> Realisation:
            with self.stopwatch.measure("rehearse"):
                return self.rehearse(index, candidate)

        return choose_candidate(candidates, timed, self.rehearsal_params,
                                self.cell.container.cell_xy, prepare)

    def snapshot(self) -> dict[str, np.ndarray]:
        """The scene between two steps, as arrays for a step file: MuJoCo's integration
        state and which bodies are used and placed (see :meth:`restore`)."""
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, kind))
        mujoco.mj_getState(self.model, self.data, state, kind)
        return {"sim_state": state, "sim_used": np.array(sorted(self._used), dtype=np.int64),
                "sim_placed": np.array(self._placed, dtype=np.int64)}

    def restore(self, snapshot: dict[str, np.ndarray]) -> None:
        """Puts the scene back as :meth:`snapshot` saw it (``--resume``).

        Raises:
            PlannerError: the snapshot was taken in another cell (other bodies or model).
        """
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        try:
            state = np.asarray(snapshot["sim_state"], dtype=np.float64)
            used = [int(i) for i in snapshot["sim_used"]]
            placed = [int(i) for i in snapshot["sim_placed"]]
        except KeyError as exc:
            raise PlannerError(f"step file has no simulation snapshot ({exc})") from None
        if state.shape != (mujoco.mj_stateSize(self.model, kind),) or \
                not set(used) | set(placed) <= set(range(len(self.bodies))):
            raise PlannerError("the simulation snapshot was taken in another cell")
        self._used, self._placed, self._moving = set(used), placed, None
        for i in range(len(self.bodies)):
            self._activate(i, i in self._placed)
        mujoco.mj_setState(self.model, self.data, state, kind)
        mujoco.mj_forward(self.model, self.data)
        self._frames, self._frame_times = [], []
        self._take_scan()  # the frame the next nudge reads

    def _arrival(self, name: str) -> int:
        """The first unused body of an object called ``name`` (buffers reorder arrivals)."""
        for i, obj in enumerate(self.objects):
            if obj.name == name and i not in self._used:
                self._used.add(i)
                return i
        raise PlannerError(f"object '{name}' has no free body left in the physics cell")

    def _park(self, index: int) -> None:
        qadr = self._qadr(index)
        self.data.qpos[qadr:qadr + 3] = [index * PARKING_PITCH, -5.0, PARKING_Z + 1.0]
        self._activate(index, False)
