"""A full suction pick and place in the cell: real IK, real physics, real welds."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from planner.meshgen import box
from twin.bodies import add_object_body
from twin.cell import ARM_JOINTS, HOME_QPOS, Cell, build_cell, wrist_collision_geoms
from twin.ik import ArmIK
from twin.motion import ArmController
from twin.suction import Suction, SuctionError, add_suction_welds

SIZE = (0.08, 0.06, 0.05)
MASS = 0.25


def _world():
    cell = build_cell()
    ik_model = cell.spec.compile()  # arm only: IK never sees the free objects
    ik = ArmIK(ik_model, Cell.TOOL_SITE, HOME_QPOS, Cell.WALL_GEOMS,
               wrist_collision_geoms(ik_model))
    sx, sy = cell.layout.staging_center_xy
    add_object_body(cell.spec, "boxA", [box(*SIZE)], MASS, None,
                    pos=[sx, sy, cell.layout.staging_z], quat=[1, 0, 0, 0])  # origin: bottom
    add_suction_welds(cell.spec, "panda/tool/suction_tool", ["boxA"])
    model = cell.spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    controller = ArmController(model, data, ik, ARM_JOINTS)
    suction = Suction(model, "panda/tool/suction_tool", "panda/tool/cup_collision")
    return cell, model, data, controller, suction


def _yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@pytest.mark.parametrize("yaw", [math.pi / 4, math.pi, 7 * math.pi / 4])
def test_pick_and_place_lands_the_box_at_the_planned_pose(yaw: float) -> None:
    """At a yaw of SDF-Min's and at two of the half turns ``sdf_turns`` adds (the tool
    turns the short way, so 7 pi / 4 is -pi / 4)."""
    cell, _, data, arm, suction = _world()
    top = data.body("boxA").xpos + [0, 0, SIZE[2]]
    arm.move_to(top + [0, 0, 0.10], 0.0)
    arm.move_straight(top + [0, 0, 0.001], 0.0)
    suction.attach(data, "boxA")
    arm.move_straight(top + [0, 0, 0.15], 0.0)
    assert data.body("boxA").xpos[2] > top[2] + 0.1 - SIZE[2]  # it came along
    assert suction.slip(data) < 0.003

    origin = cell.T_world_container[:3, 3]
    planned = origin + [0.10, 0.15, 0.0]  # box bottom centre resting on the floor
    place_top = planned + [0, 0, SIZE[2]]
    arm.move_to(place_top + [0, 0, 0.30], yaw)
    arm.move_straight(place_top + [0, 0, 0.005], yaw)
    suction.release(data)
    arm.hold(0.3)
    arm.move_straight(place_top + [0, 0, 0.15], yaw)
    arm.hold(0.5)

    final = data.body("boxA")
    assert np.linalg.norm(final.xpos - planned) < 0.01
    assert abs(math.remainder(_yaw(final.xquat) - yaw, 2 * math.pi)) < math.radians(5)
    assert np.linalg.norm(data.body("boxA").cvel) < 0.05  # at rest
    warnings = [i for i in range(len(data.warning)) if data.warning[i].number]
    assert warnings == []


def test_attach_without_contact_is_refused() -> None:
    _, _, data, _, suction = _world()
    with pytest.raises(SuctionError, match="no contact"):
        suction.attach(data, "boxA")
    with pytest.raises(SuctionError, match="Available: boxA"):
        suction.attach(data, "ghost")
