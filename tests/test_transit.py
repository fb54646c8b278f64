"""Transit over the container: tall objects reach the far side by sloping over the contents."""

from __future__ import annotations

import numpy as np
import pytest
from test_physics import ConvexObject
from test_robot import staged_robot

from planner.container import ContainerSpec
from planner.meshgen import box
from planner.packer import Proposal
from planner.placement import make_placement
from planner.rasterize import shape_from_mesh
from twin.ik import UnreachableError, tool_target
from twin.transit import corridor_height, entry_points

CONTAINER = ContainerSpec()


def test_the_corridor_sees_only_cells_near_the_way() -> None:
    heights = CONTAINER.empty_heightmap()
    heights[5, 5] = 0.20  # far off the way
    heights[16, 20] = 0.08  # 4 cm beside it
    heights[16, 10] = 0.03  # on it
    way = ((0.165, 0.02), (0.165, 0.16))
    assert corridor_height(heights, CONTAINER, *way, radius=0.01) == pytest.approx(0.03)
    assert corridor_height(heights, CONTAINER, *way, radius=0.04) == pytest.approx(0.08)
    assert corridor_height(heights, CONTAINER, *way, radius=0.16) == pytest.approx(0.20)


def test_entry_points_head_for_the_robot_and_stay_inside_the_walls() -> None:
    points = entry_points((0.30, 0.16), (-0.36, 0.16), CONTAINER, inset=0.05)
    assert [round(float(p[0]), 3) for p in points] == [0.26, 0.22, 0.18, 0.14, 0.10, 0.06,
                                                       0.05]
    assert all(p[1] == pytest.approx(0.16) for p in points)
    assert entry_points((0.1, 0.1), (0.0, 0.0), CONTAINER, inset=0.2) == []


def test_a_tall_object_reaches_the_far_wall_by_sloping_down_inside_the_container() -> None:
    mesh = box(0.06, 0.06, 0.22)  # a 22 cm bottle-like box: rim height + 27 cm is too far
    top = np.array([0.0, 0.0, 0.22])
    tall = ConvexObject("tall_box", (mesh,), 0.3, mesh.centroid, mesh, (0.3, 0.5, 0.7), top)
    shape = shape_from_mesh(mesh, "tall_box", CONTAINER)
    far = CONTAINER.nx - shape.orientations[0].footprint[0]  # flush with the far wall
    placement = make_placement(shape, CONTAINER, 0, 0, far, 13, 0.0, 0.0)
    with staged_robot(tall) as executor:
        executor._heightmap = CONTAINER.empty_heightmap()
        direct = next(executor._place_paths(0, placement))
        with pytest.raises(UnreachableError):
            executor.ik.solve(tool_target(direct[0], 0.0), executor.arm.target)
        path = executor._solve_place(0, placement)
        assert len(path) == 3 and path[1][2] < direct[0][2] - 0.1  # entered, then sloped
        heightmap = CONTAINER.empty_heightmap()
        outcome = executor.execute(shape, placement,
                                   Proposal(placement, (placement,), (), heightmap, {}))
    info = outcome.info
    assert outcome.success and info["unreachable"] == 0, info
    assert info["position_drift"] < 0.01 and np.degrees(info["tilt"]) < 5, info
    assert info["arm_wall_contacts"] == 0
