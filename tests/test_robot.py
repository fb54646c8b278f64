"""Robot mode: the arm picks every object from staging and places it as planned."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from test_physics import ConvexObject, assert_realised, convex_objects

from planner.container import ContainerSpec
from planner.episode import run_episode
from planner.meshgen import TriangleMesh, box
from planner.packer import PackerConfig
from planner.rasterize import shape_from_mesh
from planner.rests import QUARTER_TURNS, UPRIGHT, Quaternion, quaternion_matrix
from twin.cell import Cell, wrist_collision_geoms
from twin.robot import RobotExecutor
from twin.suction import CUP_HOLDING_FORCE, SuctionError


@contextmanager
def staged_robot(obj: ConvexObject, rest: Quaternion = UPRIGHT) -> Iterator[RobotExecutor]:
    """A robot cell holding ``obj`` alone, reset, with the object resting on staging in
    ``rest``."""
    container = ContainerSpec()
    executor = RobotExecutor([obj], container)
    try:
        executor.reset(container)
        executor._stage(0, rest)
        yield executor
    finally:
        executor.close()


def test_robot_episode_places_every_object_within_a_centimetre() -> None:
    container = ContainerSpec()
    objects = convex_objects()[:4]
    shapes = [shape_from_mesh(o.visual, o.name, container) for o in objects]
    executor = RobotExecutor(objects, container)
    try:
        result = run_episode(shapes, container, PackerConfig(method="sdf"), executor=executor)
        times, frames = executor.take_trajectory()
    finally:
        executor.close()
    for step in assert_realised(result, len(objects)):
        assert step.outcome.info["arm_wall_contacts"] == 0, step.outcome.info
        timings = step.outcome.info["timings"]  # what the benchmark splits the time into
        assert {"ik", "render", "rehearse", "physics"} <= set(timings), timings
        assert all(t > 0 for t in timings.values()), timings
    assert len(times) == len(frames) > 30 * 5  # seconds of arm motion at 30 Hz
    assert np.all(np.diff(times) > 0)


def test_a_load_beyond_the_cups_holding_force_loses_the_vacuum_and_the_episode_goes_on(
) -> None:
    container = ContainerSpec()
    heavy, normal = convex_objects()[2], convex_objects()[3]
    heavy = replace(heavy, mass=8.0)  # 78 N of weight alone on a 55 N cup
    objects = [heavy, normal]
    shapes = [shape_from_mesh(o.visual, o.name, container) for o in objects]
    executor = RobotExecutor(objects, container)
    try:
        result = run_episode(shapes, container, PackerConfig(method="sdf"), executor=executor)
    finally:
        executor.close()
    lost, placed = (s for s in result.steps if s.outcome is not None)
    assert not lost.success
    assert "vacuum lost" in lost.outcome.info["error"], lost.outcome.info
    assert placed.success and placed.outcome.info["max_cup_load"] < CUP_HOLDING_FORCE
    assert placed.outcome.info["position_drift"] < 0.01


def test_a_pick_that_finds_the_object_knocked_over_fails_clearly() -> None:
    box = convex_objects()[2]
    with staged_robot(box) as executor:
        qadr, start = executor._qadr(0), executor.data.time
        record = executor.arm.on_step

        def knock() -> None:  # a disturbance while the arm approaches: the box falls over
            if executor.data.time - start > 0.2 and executor.data.qpos[qadr + 3] > 0.9:
                executor.data.qpos[qadr + 3:qadr + 7] = [np.sqrt(0.5), np.sqrt(0.5), 0, 0]
                executor.data.qpos[qadr + 2] += 0.05
                mujoco.mj_forward(executor.model, executor.data)
            record()

        executor.arm.on_step = knock
        with pytest.raises(SuctionError, match="knocked the object over"):
            executor._pick(0)


@pytest.mark.parametrize("turn", [0, 2])
def test_an_object_presented_lying_is_picked_from_its_top_and_stays_lying(turn: int) -> None:
    """The feeder presents a can on its flank: it rests there, the cup comes down on the
    flank above its centre of mass and lifts it without turning it."""
    can = convex_objects()[3]
    rest = QUARTER_TURNS[turn]
    with staged_robot(can, rest) as executor:
        body = executor.data.body(executor.bodies[0])
        staging_top = executor.cell.layout.staging_z
        axis = body.xmat.reshape(3, 3)[:, 2]
        assert abs(axis[2]) < math.sin(math.radians(3)), "the can did not rest on its flank"
        lowest = (executor.hull_points[0] @ body.xmat.reshape(3, 3).T + body.xpos)[:, 2].min()
        assert lowest == pytest.approx(staging_top, abs=0.002)
        grip = executor._grip(0)
        assert grip.hang == pytest.approx(float(np.ptp(
            (executor.hull_points[0] @ quaternion_matrix(rest).T)[:, 2])), abs=1e-6)
        start = body.xpos.copy()
        executor._pick(0)
        assert executor.suction.held == executor.bodies[0]
        assert body.xpos[2] > start[2] + 0.05  # lifted
        axis = body.xmat.reshape(3, 3)[:, 2]
        assert abs(axis[2]) < math.sin(math.radians(5)), "the can turned in the cup"
        cup = executor.data.site(Cell.TOOL_SITE).xpos
        # still over the contact, give or take the arm's tracking error under the load
        assert np.hypot(*(cup[:2] - executor._suction_world(0)[:2])) < 0.01


def _open_pot(outer: float = 0.08, wall: float = 0.006, height: float = 0.10) -> ConvexObject:
    """A square pot, opening up, suction spot on its floor inside (a mug's pose)."""
    def piece(w: float, d: float, h: float, x: float, y: float, z: float) -> TriangleMesh:
        mesh = box(w, d, h)
        offset = np.array([x, y, z]) - [w / 2, d / 2, 0.0] - mesh.vertices.min(axis=0) * [1, 1, 0]
        return TriangleMesh(mesh.vertices + offset, mesh.faces)

    half = (outer - wall) / 2
    hulls = (piece(outer, outer, wall, 0, 0, 0),
             piece(wall, outer, height, -half, 0, 0), piece(wall, outer, height, half, 0, 0),
             piece(outer - 2 * wall, wall, height, 0, -half, 0),
             piece(outer - 2 * wall, wall, height, 0, half, 0))
    volume = sum(h.volume for h in hulls)
    visual = TriangleMesh(np.concatenate([h.vertices for h in hulls]),
                          np.concatenate([h.faces + 8 * i for i, h in enumerate(hulls)]))
    return ConvexObject("pot", hulls, 700.0 * volume, np.array([0.0, 0.0, height / 3]), visual,
                        (0.8, 0.3, 0.2), np.array([0.0, 0.0, wall]))


def test_a_pick_into_an_open_vessel_comes_down_through_its_opening() -> None:
    pot = _open_pot()
    with staged_robot(pot) as executor:
        body = executor.data.body(executor.bodies[0])
        start, tool_path = body.xpos.copy(), []
        record = executor.arm.on_step

        def watch() -> None:
            tool_path.append(executor.data.site("panda/tool/tool_site").xpos.copy())
            record()

        executor.arm.on_step = watch
        executor._pick(0)  # raises if the cup tipped the pot over on the way in
        tool_path = np.array(tool_path)
        top = start[2] + 0.10
        below_rim = tool_path[tool_path[:, 2] < top + 0.005]
        assert len(below_rim) > 0  # it did go down into the pot
        # ... only inside the opening (the cup is 21 mm in radius, the opening 68 mm wide)
        assert np.abs(below_rim[:, :2] - start[:2]).max() < 0.034 - 0.021
        assert executor.suction.held == executor.bodies[0]
        assert not executor.suction.touching(executor.data)  # hangs free from the cup
        assert body.xpos[2] > start[2] + 0.05  # lifted, still level
        assert body.xmat[8] > np.cos(np.radians(3))


def test_contacts_of_the_tool_with_a_wall_are_counted() -> None:
    box = convex_objects()[2]
    with staged_robot(box) as executor:
        model, data = executor.model, executor.data
        executor._record()
        assert executor._arm_wall_contacts == 0
        # find an arm posture that drives the tool or wrist into a wall (MuJoCo's contacts)
        walls = {model.geom(n).id for n in Cell.WALL_GEOMS}
        tool = model.body("panda/tool/suction_tool").id
        arm = set(wrist_collision_geoms(model)) | {
            g for g in range(model.ngeom) if model.geom_bodyid[g] == tool}
        rng, adr = np.random.default_rng(0), executor.arm.qpos_adr
        low, high = model.jnt_range[model.jnt_qposadr.searchsorted(adr)].T
        for _ in range(2000):
            data.qpos[adr] = rng.uniform(low, high)
            mujoco.mj_forward(model, data)
            pairs = [{a, b} for a, b in zip(data.contact.geom1, data.contact.geom2, strict=True)]
            if any(p & walls and p & arm for p in pairs):
                break
        else:
            pytest.fail("no posture drove the arm into a wall")
        executor._record()
        assert executor._arm_wall_contacts > 0
