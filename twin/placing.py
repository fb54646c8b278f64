"""Where the suction tool goes to release a held object, as the robot twin places it.

:class:`Placing` is a mixin of :class:`twin.robot.RobotExecutor`: it turns a planned
placement into candidate tool paths (world waypoints) down to the release point, a small
clearance above the planned pose, in order of preference: straight down from transit height
above the release, else an entry nearer the robot that slopes down over the scanned contents
(:mod:`twin.transit`). Whether the IK reaches a path, and moving along it, is the
executor's business (``RobotExecutor._solve_place`` and ``_place``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from planner.meshgen import rotation_z
from planner.placement import Placement
from planner.rests import Quaternion
from twin.cell import Cell
from twin.grip import Grip
from twin.robot_params import RobotParams
from twin.transit import corridor_height, entry_points


class Placing:
    """Plans the tool's release paths into the executor's container (a mixin).

    The executor that mixes it in provides the attributes annotated below (``_heightmap``:
    the scan the current plan was made on, None: no sloped entries) and ``_grip``, where the
    cup holds the object in a placement's resting pose (:class:`twin.picking.Picking`).
    """

    robot: RobotParams
    cell: Cell
    _heightmap: np.ndarray | None
    _grip: Callable[[int, Quaternion | None], Grip]

    def _place_paths(self, index: int, placement: Placement) -> Iterator[list[np.ndarray]]:
        """Tool waypoints (world) down to the release of ``placement``, in order of
        preference: straight above the release at transit height (the held object clears the
        rim), then entries at transit height nearer the robot that slope down over the
        contents to above the release (:mod:`twin.transit`; tall objects on the far side)."""
        T = self.cell.T_world_container
        grasp_c = np.asarray(placement.position) + self._suction_offset(index, placement)
        release = T[:3, :3] @ grasp_c + T[:3, 3] + [0, 0, self.robot.place_clearance]
        hang = self._grip(index, placement.rest).hang  # the object reaches this far below
        high = max(release[2], self._rim() + hang + self.robot.transit_clearance)
        yield [np.array([release[0], release[1], high]), release]
        if self._heightmap is None:
            return
        container = self.cell.container
        radius = self._grip(index, placement.rest).radius
        base = np.linalg.inv(T)[:3, 3]  # the robot's base (world origin), container frame
        for entry in entry_points(grasp_c[:2], base[:2], container, radius + 0.005):
            over = corridor_height(self._heightmap, container, entry, grasp_c[:2], radius)
            low = max(release[2], T[2, 3] + over + hang + self.robot.transit_clearance)
            if low >= high - 0.01:  # hardly lower than going straight: no better
                continue
            door = T[:3, :3] @ [entry[0], entry[1], 0.0] + T[:3, 3]
            yield [np.array([door[0], door[1], high]), np.array([release[0], release[1], low]),
                   release]

    def _suction_offset(self, index: int, placement: Placement) -> np.ndarray:
        """Suction point of object ``index`` relative to its origin at ``placement`` [m]."""
        return rotation_z(placement.yaw) @ self._grip(index, placement.rest).offset

    def _rim(self) -> float:
        """World height of the container's rim [m]."""
        return float(self.cell.T_world_container[2, 3] + self.cell.container.height)
