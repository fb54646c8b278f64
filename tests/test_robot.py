"""Robot mode: the arm picks every object from staging and places it as planned."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest
from test_physics import assert_realised, convex_objects

from planner.container import ContainerSpec
from planner.episode import run_episode
from planner.packer import PackerConfig
from planner.rasterize import shape_from_mesh
from twin.robot import RobotExecutor
from twin.suction import CUP_HOLDING_FORCE, SuctionError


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
    container = ContainerSpec()
    box = convex_objects()[2]
    executor = RobotExecutor([box], container)
    try:
        executor.reset(container)
        executor._stage(0)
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
    finally:
        executor.close()
