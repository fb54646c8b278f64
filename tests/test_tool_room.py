"""Room for the suction cup at a release pose, from the container heightmap."""

from __future__ import annotations

import numpy as np
import pytest

from planner.container import ContainerSpec
from planner.placement import Placement
from twin.ik import UnreachableError
from twin.tool_room import TOOL_ROOM_MARGIN, tool_has_room

CUP = 0.021


def test_the_cup_fits_over_an_empty_floor_but_not_across_a_wall() -> None:
    container = ContainerSpec()
    empty = container.empty_heightmap()
    assert tool_has_room(empty, container, (0.16, 0.16), 0.05, CUP)
    reach = CUP + TOOL_ROOM_MARGIN
    assert tool_has_room(empty, container, (reach + 1e-4, 0.16), 0.05, CUP)
    assert not tool_has_room(empty, container, (reach - 1e-3, 0.16), 0.05, CUP)
    assert not tool_has_room(empty, container, (0.16, container.depth - 0.01), 0.05, CUP)


def test_a_taller_neighbour_under_the_cup_blocks_it_an_equal_one_does_not() -> None:
    container = ContainerSpec()
    heightmap = container.empty_heightmap()
    heightmap[18:, :] = 0.12  # a tall block from x = 18 cm on
    # suction point 2 cm from the block: the 24 mm disc reaches into it
    assert not tool_has_room(heightmap, container, (0.16, 0.16), 0.10, CUP)
    assert tool_has_room(heightmap, container, (0.16, 0.16), 0.12, CUP)  # cup above its top
    assert tool_has_room(heightmap, container, (0.15, 0.16), 0.10, CUP)  # 3 cm away: clear
    # only cells the disc really covers count: a corner cell 2.5 cm off diagonally does not
    corner = container.empty_heightmap()
    corner[18, 18] = 0.2
    assert tool_has_room(corner, container, (0.162, 0.162), 0.05, CUP)
    assert not tool_has_room(corner, container, (0.165, 0.165), 0.05, CUP)


def test_the_robot_refuses_a_release_whose_cup_would_hit_the_wall() -> None:
    from test_physics import ConvexObject
    from test_robot import staged_robot

    from planner.meshgen import box

    container = ContainerSpec()
    mesh = box(0.03, 0.03, 0.10)  # a narrow stick: its top is narrower than the cup
    centre = mesh.vertices.mean(axis=0)
    top = np.array([centre[0], centre[1], 0.10])
    stick = ConvexObject("stick", (mesh,), 0.05, centre, mesh, (0.5, 0.5, 0.5), top)
    with staged_robot(stick) as executor:
        executor._heightmap = container.empty_heightmap()
        origin = -mesh.vertices.min(axis=0)  # the stick's corner on the container corner
        middle = Placement(0, "stick", 0, 0.0, 15, 15, 0.0, 0.0,
                           (0.15 + origin[0], 0.15 + origin[1], 0.0))
        executor._solve_place(0, middle)
        # 1 mm from the x wall the stick fits, the 21 mm cup over its centre does not
        wall = Placement(0, "stick", 0, 0.0, 0, 15, 0.0, 0.0,
                         (0.001 + origin[0], 0.15 + origin[1], 0.0))
        with pytest.raises(UnreachableError, match="room for the suction cup"):
            executor._solve_place(0, wall)
        # nudged off the wall (at most 5 mm) the cup still does not fit: no such candidate
        assert executor._prepared(0, wall) is None
        assert executor._skipped["no room for the cup"] == 1
