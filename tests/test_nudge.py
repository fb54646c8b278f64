"""Sub-cell nudge: placements are centred in the free space a fine scan shows."""

from __future__ import annotations

import numpy as np
import pytest
from test_physics import ConvexObject

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import box
from planner.packer import Proposal
from planner.placement import make_placement
from planner.rasterize import shape_from_mesh
from planner.revolution import revolve
from twin.nudge import NudgeParams, footprint, nudge
from twin.physics import PhysicsExecutor

CONTAINER = ContainerSpec(0.32, 0.32, 0.30)
PARAMS = NudgeParams()
CELL = 0.002  # of the synthetic scenes: a height per 2 mm cell, sampled by points
N = round(0.32 / CELL)


def _map() -> np.ndarray:
    return np.zeros((N, N))


def _points(heights: np.ndarray, spacing: float = 0.001) -> np.ndarray:
    """A camera's view of a height field: a point every ``spacing`` [m]."""
    x = np.arange(spacing / 2, 0.32, spacing)
    gx, gy = np.meshgrid(x, x, indexing="ij")
    z = heights[(gx / CELL).astype(int), (gy / CELL).astype(int)]
    return np.stack([gx.ravel(), gy.ravel(), z.ravel()], axis=1)


def test_a_box_planned_flush_against_the_wall_moves_inward() -> None:
    print_ = footprint((box(0.06, 0.04, 0.05),), 0.0, PARAMS)
    found = nudge(_points(_map()), CONTAINER, print_, (0.03, 0.16), 0.0, PARAMS)
    assert found.gap_before < 0.001
    assert found.gap >= PARAMS.target_gap
    assert PARAMS.target_gap <= found.shift[0] < PARAMS.target_gap + 0.002
    assert found.shift[1] == 0.0 and found.lift == 0.0


def test_a_box_with_room_all_round_stays_put() -> None:
    print_ = footprint((box(0.06, 0.04, 0.05),), 0.0, PARAMS)
    found = nudge(_points(_map()), CONTAINER, print_, (0.16, 0.16), 0.0, PARAMS)
    assert found.shift == (0.0, 0.0) and found.gap == found.gap_before >= PARAMS.target_gap


def test_a_taller_neighbour_pushes_the_box_away_a_lower_one_does_not() -> None:
    print_ = footprint((box(0.06, 0.04, 0.05),), 0.0, PARAMS)
    heights = _map()
    heights[: round(0.10 / CELL), :] = 0.08  # a tall neighbour up to x = 10 cm
    found = nudge(_points(heights), CONTAINER, print_, (0.13, 0.16), 0.0, PARAMS)
    assert found.gap_before < 0.0005 <= PARAMS.target_gap <= found.gap
    assert 0.002 <= found.shift[0] <= 0.004 and found.shift[1] == 0.0
    # the same neighbour lower than the box's underside (the box sits on a 9 cm shelf)
    heights[round(0.10 / CELL):, :] = 0.09
    found = nudge(_points(heights), CONTAINER, print_, (0.13, 0.16), 0.09, PARAMS)
    assert found.shift == (0.0, 0.0) and found.lift == 0.0


def test_a_box_squeezed_between_two_walls_has_no_room() -> None:
    print_ = footprint((box(0.318, 0.04, 0.05),), 0.0, PARAMS)
    found = nudge(_points(_map()), CONTAINER, print_, (0.16, 0.16), 0.0, PARAMS)
    assert found.shift == (0.0, 0.0)  # 1 mm each side, no shift gives more
    assert found.gap == pytest.approx(0.001) and found.gap < PARAMS.target_gap


def test_a_bowl_rim_may_overhang_a_low_neighbour() -> None:
    # a bowl: 4 cm foot, 12 cm rim 5 cm up; a 2 cm high box reaches under the rim (its
    # underside is 3.1 cm up where the box ends, 4.5 cm from the bowl's axis)
    profile = np.array([[0.0, 0.0], [0.02, 0.0], [0.06, 0.05], [0.0, 0.05]])
    print_ = footprint((revolve(profile, segments=32),), 0.0, PARAMS)
    heights = _map()
    heights[: round(0.10 / CELL), :] = 0.02
    found = nudge(_points(heights), CONTAINER, print_, (0.145, 0.16), 0.0, PARAMS)
    assert found.shift == (0.0, 0.0) and found.gap >= PARAMS.target_gap and found.lift == 0
    heights[: round(0.10 / CELL), :] = 0.045  # up to just under the rim: in its way
    found = nudge(_points(heights), CONTAINER, print_, (0.145, 0.16), 0.0, PARAMS)
    assert found.gap_before < 0.0


def test_supports_just_above_the_plan_lift_the_object() -> None:
    print_ = footprint((box(0.06, 0.04, 0.05),), 0.0, PARAMS)
    heights = _map()
    heights[60:100, 60:100] = 0.0015  # within the support band
    found = nudge(_points(heights), CONTAINER, print_, (0.16, 0.16), 0.0, PARAMS)
    assert found.lift == pytest.approx(0.0015)


def test_a_turned_footprint_is_the_turned_box() -> None:
    straight = footprint((box(0.06, 0.02, 0.05),), 0.0, PARAMS)
    turned = footprint((box(0.06, 0.02, 0.05),), np.pi / 2, PARAMS)
    assert straight.underside.shape == turned.underside.shape[::-1] == (120, 40)


@pytest.mark.parametrize("field,value", [("cell", 0.0), ("step", 0.0), ("max_shift", -0.001),
                                         ("target_gap", float("nan")), ("min_gap", 0.01)])
def test_invalid_nudge_params_are_errors(field: str, value: float) -> None:
    with pytest.raises(InvalidInputError, match="nudge"):
        NudgeParams(**{field: value})


def test_scan_margin_follows_the_nudge() -> None:
    assert NudgeParams().cell_margin == NudgeParams().scan_margin > 0
    assert NudgeParams(enabled=False).cell_margin == 0.0
    with pytest.raises(InvalidInputError, match="scan_margin"):
        NudgeParams(scan_margin=0.006)  # more than max_shift: the nudge could not clear it
    with pytest.raises(InvalidInputError, match="scan_margin"):
        NudgeParams(scan_margin=-0.001)


def _box_object(name: str, size: float) -> ConvexObject:
    mesh = box(size, size, 0.05)
    return ConvexObject(name, (mesh,), 0.2, mesh.centroid, mesh, (0.6, 0.4, 0.2),
                        np.array([0.0, 0.0, 0.05]))


def test_the_twin_executes_nudged_poses_that_keep_clear_of_walls_and_neighbours() -> None:
    # whole-centimetre cubes: on the grid they would touch the walls and each other exactly
    objects = [_box_object("cube6", 0.06), _box_object("cube5", 0.05)]
    shapes = [shape_from_mesh(o.visual, o.name, CONTAINER) for o in objects]
    executor = PhysicsExecutor(objects, CONTAINER)
    try:
        scan = executor.reset(CONTAINER)
        # the 6 cm cube against the y wall, then the 5 cm one against it and that wall
        for shape, ix in ((shapes[0], 6), (shapes[1], 1)):
            planned = make_placement(shape, CONTAINER, 0, 0, ix, 0, 0.0, 0.0)
            outcome = executor.execute(shape, planned, Proposal(planned, (planned,), (), scan,
                                                                {}))
            scan = outcome.heightmap
            assert outcome.success and outcome.info["position_drift"] < 0.003, outcome.info
            assert outcome.info["nudge"]["gap"] > outcome.info["nudge"]["gap_before"]
            assert outcome.info["executed"]["position"] != list(planned.position)
        # The scan the planner gets ignores the 1.5-2.5 mm the nudged cubes reach past their
        # cells (``scan_margin``): the 6 cm cube spans y cells 0-5 plus its gap to the wall.
        assert scan[6:12, :6].min() > 0.04 and scan[6:12, 6].max() < 0.01
        inverse = np.linalg.inv(executor.cell.T_world_container)
        cube6, cube5 = (inverse[:3, :3] @ executor.data.body(b).xpos + inverse[:3, 3]
                        for b in executor.bodies)
    finally:
        executor.close()
    assert cube6[1] - 0.03 > 0.0015 and cube5[1] - 0.025 > 0.0015  # off the y wall
    assert (cube6[0] - 0.03) - (cube5[0] + 0.025) > 0.0015  # off its neighbour
    assert cube5[0] - 0.025 > 0.005  # the nudge used the room towards the free side only


def test_a_lying_placement_gets_the_footprint_of_its_pose() -> None:
    from planner.rests import QUARTER_TURNS, quaternion_matrix

    upright = footprint((box(0.10, 0.05, 0.03),), 0.0, PARAMS)
    lying = footprint((box(0.10, 0.05, 0.03),), quaternion_matrix(QUARTER_TURNS[0]), PARAMS)
    np.testing.assert_allclose(np.subtract(upright.hi, upright.lo), [0.10, 0.05], atol=1e-9)
    np.testing.assert_allclose(np.subtract(lying.hi, lying.lo), [0.10, 0.03], atol=1e-9)
