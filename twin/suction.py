"""Suction as weld equalities: one inactive weld per object, switched on at contact.

At attach time the weld's relative pose is set from the current tool and object poses, so
the object does not jump; ``data.eq_active`` toggles it. The weld data layout is MuJoCo's:
anchor (3), relative pose of body2 in body1's frame (position 3, quaternion 4), torque
scale (1), with body1 the tool and body2 the object.

Vacuum loss: a weld holds any load, a suction cup does not. :meth:`Suction.load` is the
force the cup must apply while the held object touches nothing but the cup: its weight and
inertia, mass times acceleration against gravity. Pushing the object away from the cup is
free (compression); pulling it (tension) and shear (divided by the lip friction) draw on the
vacuum's holding force. Above it the seal breaks and the object drops
(:meth:`Suction.check_vacuum`). While it touches something else (pressed onto the table or
the pile) the load is mostly compression, which a cup takes, so it is not checked.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from planner.errors import PlannerError

WELD_PREFIX = "suction/"


class SuctionError(PlannerError):
    """Attach without contact, an unknown object, or vacuum lost in transit."""


CUP_HOLDING_FORCE = 55.0
"""[N] load a cup holds before the seal breaks: a 42 mm cup at -60 kPa holds about 83 N,
derated by a safety factor of 1.5 for moving loads."""

CUP_FRICTION = 0.5
"""Friction coefficient of the cup lip on the object: shear costs 1/mu times its force."""

SEAL_TIME_CONSTANT = 0.02
"""[s] a seal breaks under a sustained load, not a single-step spike: the load is low-pass
filtered with this time constant before it is compared with the holding force."""


def add_suction_welds(spec: mujoco.MjSpec, tool_body: str, object_bodies: Sequence[str]) -> None:
    """Declares one inactive weld between the tool body and each object body."""
    for name in object_bodies:
        spec.add_equality(name=f"{WELD_PREFIX}{name}", type=mujoco.mjtEq.mjEQ_WELD,
                          objtype=mujoco.mjtObj.mjOBJ_BODY, name1=tool_body, name2=name,
                          active=False, solref=[0.004, 1.0])


def _conj(q: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_negQuat(out, q)
    return out


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


class Suction:
    """Switches the suction welds of a compiled model."""

    def __init__(self, model: mujoco.MjModel, tool_body: str, cup_geom: str,
                 max_gap: float = 0.006, holding_force: float = CUP_HOLDING_FORCE) -> None:
        """Finds the welds.

        Args:
            model: the simulation model (with the welds of :func:`add_suction_welds`).
            tool_body: body carrying the cup.
            cup_geom: collision geom of the cup face.
            max_gap: an object closer than this to the cup can be attached [m].
            holding_force: load above which the vacuum is lost [N].
        """
        self.model = model
        self.tool = model.body(tool_body).id
        self.cup = model.geom(cup_geom).id
        self.max_gap = max_gap
        self.holding_force = holding_force
        self.lost: str | None = None
        self._filtered = np.zeros(3)
        self.welds = {model.eq(i).name[len(WELD_PREFIX):]: i for i in range(model.neq)
                      if model.eq(i).name.startswith(WELD_PREFIX)}
        self.held: str | None = None

    def _geoms(self, name: str) -> list[int]:
        body = self.model.body(name).id
        return [g for g in range(self.model.ngeom)
                if self.model.geom_bodyid[g] == body and self.model.geom_contype[g]]

    def gap(self, data: mujoco.MjData, name: str) -> float:
        """Distance between the cup and the object's collision geoms [m] (capped at 0.1)."""
        fromto = np.zeros(6)
        return min((mujoco.mj_geomDistance(self.model, data, self.cup, g, 0.1, fromto)
                    for g in self._geoms(name)), default=0.1)

    def attach(self, data: mujoco.MjData, name: str) -> None:
        """Activates the weld of ``name`` at the current relative pose.

        Raises:
            SuctionError: unknown object, or the cup is not touching it.
        """
        if name not in self.welds:
            raise SuctionError(f"object '{name}' has no suction weld. Available: "
                               f"{', '.join(sorted(self.welds))}")
        gap = self.gap(data, name)
        if gap > self.max_gap:
            raise SuctionError(f"cup is {gap * 1000:.1f} mm from '{name}': no contact to attach")
        tool, obj = data.body(self.tool), data.body(name)
        eq = self.welds[name]
        self.model.eq_data[eq, :3] = 0.0
        self.model.eq_data[eq, 3:6] = tool.xmat.reshape(3, 3).T @ (obj.xpos - tool.xpos)
        self.model.eq_data[eq, 6:10] = _mul(_conj(tool.xquat), obj.xquat)
        self.model.eq_data[eq, 10] = 1.0
        data.eq_active[eq] = 1
        self.held = name
        self.lost = None
        self._filtered = np.zeros(3)

    def release(self, data: mujoco.MjData) -> None:
        """Switches every suction weld off."""
        for eq in self.welds.values():
            data.eq_active[eq] = 0
        self.held = None

    def slip(self, data: mujoco.MjData) -> float:
        """How far the held object has moved from its attached pose in the tool frame [m]."""
        if self.held is None:
            return 0.0
        tool, obj = data.body(self.tool), data.body(self.held)
        relpos = tool.xmat.reshape(3, 3).T @ (obj.xpos - tool.xpos)
        return float(np.linalg.norm(relpos - self.model.eq_data[self.welds[self.held], 3:6]))

    def load(self, data: mujoco.MjData) -> np.ndarray:
        """Force ``float64[3]`` the cup must apply to the held object [N]: mass times its
        centre of mass's acceleration against gravity (0 when nothing is held). Meaningful
        while the object touches nothing else; runs ``mj_rnePostConstraint``."""
        if self.held is None:
            return np.zeros(3)
        mujoco.mj_rnePostConstraint(self.model, data)
        body = self.model.body(self.held).id
        acceleration = np.zeros(6)  # [angular, linear] at the body's centre of mass
        mujoco.mj_objectAcceleration(self.model, data, mujoco.mjtObj.mjOBJ_BODY, body,
                                     acceleration, 0)
        mass = float(self.model.body_mass[body])
        return mass * (acceleration[3:] - self.model.opt.gravity)

    def seal_load(self, data: mujoco.MjData) -> float:
        """What the low-pass filtered load of :meth:`check_vacuum` asks of the vacuum [N]:
        its tension (pulling the object towards the cup) plus its shear over the lip
        friction; pushing the object away costs nothing."""
        axis = data.geom_xpos[self.cup] - data.xpos[self.tool]  # flange -> cup face
        axis = axis / np.linalg.norm(axis)
        along = float(self._filtered @ axis)  # > 0: pushes the object away from the cup
        shear = float(np.linalg.norm(self._filtered - along * axis))
        return max(0.0, -along) + shear / CUP_FRICTION

    def touching(self, data: mujoco.MjData) -> bool:
        """Whether the held object is in contact with anything but the tool."""
        if self.held is None:
            return False
        if data.ncon == 0:
            return False
        held = self.model.body(self.held).id
        first = self.model.geom_bodyid[data.contact.geom1]  # one entry per active contact
        second = self.model.geom_bodyid[data.contact.geom2]
        mine = (first == held) | (second == held)
        with_tool = (first == self.tool) | (second == self.tool)
        return bool(np.any(mine & ~with_tool))

    def check_vacuum(self, data: mujoco.MjData) -> bool:
        """Drops the held object when, hanging free, its load (low-pass filtered with
        :data:`SEAL_TIME_CONSTANT`) exceeds the holding force;
        returns whether the vacuum holds. The loss is kept in :attr:`lost` until the next
        attach."""
        if self.held is None or self.touching(data):
            return True
        blend = min(1.0, self.model.opt.timestep / SEAL_TIME_CONSTANT)
        self._filtered += blend * (self.load(data) - self._filtered)
        load = self.seal_load(data)
        if load <= self.holding_force:
            return True
        self.lost = f"vacuum lost: the load on the cup reached {load:.0f} N " \
                    f"(holds {self.holding_force:.0f} N)"
        self.release(data)
        return False
