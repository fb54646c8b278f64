"""Rehearsal: candidates are tried in real MuJoCo physics before the twin executes one."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from test_physics import ConvexObject, convex_objects

from planner.catalog import builtin_catalog
from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.packer import Proposal
from planner.placement import Placement, make_placement
from planner.rasterize import shape_from_mesh
from twin.nudge import NudgeParams
from twin.physics import PhysicsExecutor
from twin.rehearsal import RehearsalParams, choose_candidate

CONTAINER = ContainerSpec()


@dataclass(frozen=True)
class Result:
    position_drift: float
    tilt: float
    in_container: bool = True
    stable: bool = True


def _at(ix: int, iy: int, yaw_index: int = 0) -> Placement:
    return Placement(buffer_index=0, object_name="x", yaw_index=yaw_index, yaw=0.0, ix=ix,
                     iy=iy, z=0.0, cost=float(ix + iy), position=(ix * 0.01, iy * 0.01, 0.0))


def test_the_first_good_candidate_wins_and_neighbours_of_bad_ones_are_skipped() -> None:
    outcomes = {(0, 0): Result(0.02, 0.0), (1, 0): Result(0.0, 0.0),
                (5, 5): Result(0.001, math.radians(1.0)), (6, 6): Result(0.0, 0.0)}
    tried: list[tuple[int, int]] = []

    def rehearse(c: Placement) -> Result:
        tried.append((c.ix, c.iy))
        return outcomes[(c.ix, c.iy)]

    candidates = [_at(0, 0), _at(1, 0, yaw_index=1), _at(5, 5), _at(6, 6)]
    chosen, record = choose_candidate(candidates, rehearse, RehearsalParams(), 0.01)
    assert (chosen.ix, chosen.iy) == (5, 5)
    assert tried == [(0, 0), (5, 5)]  # (1, 0) is next to the bad (0, 0), whatever its yaw
    assert record["rehearsals"] == 2 and record["rehearsal_passed"]


def test_when_nothing_rehearses_well_the_least_bad_reachable_candidate_is_kept() -> None:
    outcomes = {(0, 0): Result(0.0, 0.0, in_container=False), (5, 5): Result(0.02, 0.0),
                (9, 9): Result(0.007, 0.0), (20, 20): Result(0.0, 0.0)}
    candidates = [_at(0, 0), _at(5, 5), _at(9, 9), _at(20, 20)]
    chosen, record = choose_candidate(candidates, lambda c: outcomes[(c.ix, c.iy)],
                                      RehearsalParams(), 0.01,
                                      prepare=lambda c: c if c.ix < 20 else None)
    assert (chosen.ix, chosen.iy) == (9, 9)  # 1.4 tolerances: under the 1.6 veto
    assert record == {"rehearsals": 3, "rehearsal_error": pytest.approx(1.4),
                      "rehearsal_passed": False, "candidate_rank": 2}


def test_the_prepared_pose_is_what_gets_rehearsed_and_executed() -> None:
    rehearsed: list[Placement] = []
    nudged = {(0, 0): None, (5, 5): replace(_at(5, 5), position=(0.052, 0.049, 0.0))}

    def rehearse(c: Placement) -> Result:
        rehearsed.append(c)
        return Result(0.0, 0.0)

    chosen, record = choose_candidate([_at(0, 0), _at(5, 5)], rehearse, RehearsalParams(),
                                      0.01, prepare=lambda c: nudged[(c.ix, c.iy)])
    assert rehearsed == [nudged[(5, 5)]] and chosen == nudged[(5, 5)]
    assert record["candidate_rank"] == 1


def test_an_object_the_arm_reaches_nowhere_is_set_aside_before_the_pick() -> None:
    rehearsed = []
    chosen, record = choose_candidate([_at(0, 0), _at(9, 9)],
                                      lambda c: rehearsed.append(c) or Result(0.0, 0.0),
                                      RehearsalParams(), 0.01, prepare=lambda c: None)
    assert chosen is None and not rehearsed
    assert record == {"rehearsals": 0, "rehearsal_passed": False, "reachable": False}


def test_an_object_whose_every_rehearsal_fails_badly_is_not_placed() -> None:
    outcomes = {(0, 0): Result(0.03, 0.0), (9, 9): Result(0.0, math.radians(40.0))}
    chosen, record = choose_candidate([_at(0, 0), _at(9, 9)], lambda c: outcomes[(c.ix, c.iy)],
                                      RehearsalParams(), 0.01)
    assert chosen is None
    assert record["rehearsals"] == 2 and record["rehearsal_error"] == pytest.approx(6.0)


@pytest.mark.parametrize("field", ["max_candidates", "max_drift", "max_tilt_deg", "max_time",
                                   "veto"])
def test_invalid_rehearsal_params_are_errors(field: str) -> None:
    with pytest.raises(InvalidInputError, match=field):
        RehearsalParams(**{field: 0})


def _ball() -> ConvexObject:
    e = {e.name: e for e in builtin_catalog()}["baseball"]
    return ConvexObject("baseball", (e.mesh,), e.mesh.volume * e.density, e.mesh.centroid,
                        e.mesh, e.color_rgb, np.array([0.0, 0.0, e.mesh.extents[2]]))


def test_rehearsal_restores_the_scene_and_vetoes_a_ball_on_an_edge() -> None:
    box = convex_objects()[2]  # tea box
    ball = _ball()
    # grid poses as planned: a nudge would move the box off the edge the ball is put on
    executor = PhysicsExecutor([box, ball], CONTAINER, nudge=NudgeParams(enabled=False))
    try:
        empty = executor.reset(CONTAINER)
        box_shape = shape_from_mesh(box.visual, box.name, CONTAINER)
        first = make_placement(box_shape, CONTAINER, 0, 0, 0, 0, 0.0, 0.0)
        scan = executor.execute(box_shape, first, Proposal(first, (first,), (), empty, {}))
        executor.take_trajectory()

        ball_shape = shape_from_mesh(ball.visual, ball.name, CONTAINER)
        w = box_shape.orientations[0].footprint[0]
        top = box.visual.extents[2]
        # Centred over the box's far edge: it rolls off. Then a free spot on the floor.
        on_edge = make_placement(ball_shape, CONTAINER, 0, 0, w - 4, 1, top, 1.0)
        on_floor = make_placement(ball_shape, CONTAINER, 0, 0, 20, 20, 0.0, 2.0)
        before = (executor.data.qpos.copy(), executor.data.qvel.copy(), executor.data.time)
        rolled = executor.rehearse(1, on_edge)
        assert rolled.position_drift > 0.01
        np.testing.assert_array_equal(executor.data.qpos, before[0])
        np.testing.assert_array_equal(executor.data.qvel, before[1])
        assert executor.data.time == before[2]
        assert len(executor.take_trajectory()[0]) == 0  # rehearsals record no frames

        proposal = Proposal(on_edge, (on_edge, on_floor), (), scan.heightmap, {})
        outcome = executor.execute(ball_shape, on_edge, proposal)
    finally:
        executor.close()
    info = outcome.info
    assert outcome.success and info["candidate_rank"] == 1 and info["rehearsal_passed"]
    assert info["rehearsals"] == 2
    assert info["position_drift"] < 0.005 and info["tilt"] == 0.0  # a ball: no tilt
