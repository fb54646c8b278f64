"""Dropping an object into the scene and letting physics settle it, as the physics twin does.

:class:`Settling` is a mixin of :class:`twin.physics.PhysicsExecutor`: it puts an object live at
its planned pose just above its rest height, steps MuJoCo until every object in the container
rests (or the simulation blows up), and measures where the object came to rest
(:mod:`twin.realisation`). :meth:`Settling.rehearse` does all of that on trial and puts the
scene back exactly. (:mod:`twin.settle` is the object-model sanity check on a bare floor.)
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from planner.placement import Placement
from twin.cell import Cell
from twin.realisation import Realisation, measure_realisation
from twin.rehearsal import RehearsalParams
from twin.settle import check_warnings, clear_warnings
from twin.symmetry import RevolutionAxis


@dataclass(frozen=True)
class SettleParams:
    """When a placed object counts as settled.

    Attributes:
        drop_clearance: spawn height above the planned rest height in [m].
        max_time: settling time cap in [s].
        linear_tolerance: speed below which a body is at rest in [m/s].
        angular_tolerance: angular speed below which a body is at rest in [rad/s].
        hold_time: all bodies must stay at rest this long in [s].
        max_speed: any body faster than this means the simulation exploded in [m/s].
    """

    drop_clearance: float = 0.002
    max_time: float = 2.0
    linear_tolerance: float = 5e-3
    angular_tolerance: float = 5e-2
    hold_time: float = 0.1
    max_speed: float = 20.0


def unstable_reason(model: mujoco.MjModel, data: mujoco.MjData, speed: float,
                    max_speed: float) -> str | None:
    """Why the simulation is no longer trustworthy, or None: a non-finite state, a MuJoCo
    warning (bad qpos/qvel/qacc resets the data), or a body faster than ``max_speed`` [m/s]."""
    if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
        return "the simulation diverged (non-finite state)"
    warnings = check_warnings(model, data)
    if warnings:
        return f"the simulation diverged ({warnings[0]})"
    if speed > max_speed:
        return f"an object moved at {speed:.3g} m/s (over {max_speed:g} m/s)"
    return None


class Settling:
    """Spawns, settles and measures objects in the executor's scene (a mixin).

    The executor that mixes it in provides the attributes annotated below and the body
    bookkeeping methods ``_activate``, ``_qadr``, ``_vadr`` and the frame hook ``_record``.
    """

    params: SettleParams
    rehearsal_params: RehearsalParams
    cell: Cell
    model: mujoco.MjModel
    data: mujoco.MjData
    bodies: list[str]
    _collision: dict[int, list[int]]
    _placed: list[int]
    _moving: int | None
    _frames: list[np.ndarray]
    _frame_times: list[float]
    _ball_centres: list[np.ndarray | None]
    _axes: list[RevolutionAxis | None]
    instability: str | None = None

    def _spawn(self, index: int, placement: Placement) -> np.ndarray:
        """Puts the object at ``placement`` just above its rest height; returns the planned
        world position of its origin."""
        T = self.cell.T_world_container
        planned_world = T[:3, :3] @ np.asarray(placement.position) + T[:3, 3]
        qadr, vadr = self._qadr(index), self._vadr(index)
        self._activate(index, True)
        self.data.qpos[qadr:qadr + 3] = planned_world + [0, 0, self.params.drop_clearance]
        turn = np.zeros(4)  # the container's rotation in the world, then the placement's
        mujoco.mju_mat2Quat(turn, np.ascontiguousarray(T[:3, :3]).ravel())
        mujoco.mju_mulQuat(self.data.qpos[qadr + 3:qadr + 7], turn,
                           np.asarray(placement.quaternion, dtype=float))
        self.data.qvel[vadr:vadr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._moving = index
        return planned_world

    def rehearse(self, index: int, placement: Placement) -> Realisation:
        """Drops object ``index`` at ``placement`` in the current scene, settles it for at most
        the rehearsal time cap, measures the outcome and restores the scene exactly."""
        state_kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, state_kind))
        mujoco.mj_getState(self.model, self.data, state, state_kind)
        was_active = bool(self.model.geom_contype[self._collision[index]].any())
        moving, frames = self._moving, len(self._frames)
        try:
            planned_world = self._spawn(index, placement)
            settle_time, stable = self._settle(record=False,
                                               max_time=self.rehearsal_params.max_time)
            return self._realisation(index, planned_world, placement.rotation, settle_time,
                                    stable)
        finally:
            self._activate(index, was_active)
            mujoco.mj_setState(self.model, self.data, state, state_kind)
            mujoco.mj_forward(self.model, self.data)
            self._moving = moving
            del self._frames[frames:], self._frame_times[frames:]

    def _settle(self, record: bool = True, max_time: float | None = None) -> tuple[float, bool]:
        """Steps until every object in the container rests; returns (time, stayed stable).

        A simulation that blows up (NaN or huge state, which MuJoCo answers by resetting
        it, or a body faster than ``max_speed``) stops at once and is unstable;
        ``instability`` then says why (None after a stable settle)."""
        p, dt = self.params, self.model.opt.timestep
        max_time = p.max_time if max_time is None else max_time
        clear_warnings(self.data)  # count only this settle's warnings
        rest, elapsed = 0.0, 0.0
        self.instability = None
        while elapsed < max_time:
            mujoco.mj_step(self.model, self.data)
            if record:
                self._record()
            elapsed += dt
            speeds = self._speeds()
            self.instability = unstable_reason(self.model, self.data, speeds[0], p.max_speed)
            if self.instability is not None:
                return elapsed, False
            rest = rest + dt if speeds[0] < p.linear_tolerance and \
                speeds[1] < p.angular_tolerance else 0.0
            if rest >= p.hold_time:
                break
        return elapsed, True

    def _speeds(self) -> tuple[float, float]:
        """Largest linear [m/s] and angular [rad/s] speed of the objects in the container."""
        lin, ang = 0.0, 0.0
        for i in [*self._placed, self._moving]:
            if i is None:
                continue
            v = self.data.qvel[self._vadr(i):self._vadr(i) + 6]
            lin = max(lin, float(np.linalg.norm(v[:3])))
            ang = max(ang, float(np.linalg.norm(v[3:])))
        return lin, ang

    def _inside(self, index: int) -> bool:
        """Whether the object's origin lies inside the container walls and below the rim."""
        T, c = self.cell.T_world_container, self.cell.container
        local = np.linalg.inv(T) @ np.append(self.data.body(self.bodies[index]).xpos, 1.0)
        return bool(0.0 <= local[0] <= c.width and 0.0 <= local[1] <= c.depth
                    and -0.01 <= local[2] <= c.height)

    def _realisation(self, index: int, planned_world: np.ndarray, planned_rotation: np.ndarray,
                     settle_time: float, stable: bool) -> Realisation:
        """How object ``index`` came to rest against its planned world position and its
        planned rotation in the container frame (:attr:`planner.placement.Placement.rotation`)."""
        body = self.data.body(self.bodies[index])
        T = self.cell.T_world_container
        return measure_realisation(
            body.xpos, body.xmat.reshape(3, 3), planned_world,
            T[:3, :3] @ planned_rotation, self._ball_centres[index],
            in_container=self._inside(index) and stable, settle_time=settle_time,
            stable=stable, axis=self._axes[index])
