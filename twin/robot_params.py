"""The pick-and-place settings of the simulated arm (:class:`twin.robot.RobotExecutor` and
the picking and placing steps it is made of)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotParams:
    """Pick-and-place settings.

    Attributes:
        approach_height: tool height above the object's top before descending onto its
            suction point (into a mug: down through the opening) in [m].
        transit_clearance: gap between the held object's bottom and the rim in transit [m].
        place_clearance: the object is released this far above its planned rest height [m].
        max_slip: held-object displacement that counts as lost suction in [m].
        max_pick_tilt: an object the approach tilted by more than this (from how it rested
            on the staging table; turning about the vertical, or a ball rolling, is fine) was
            knocked by the cup; the pick fails in [deg].
        record_rate: trajectory frames per simulated second [Hz].
    """

    approach_height: float = 0.08
    transit_clearance: float = 0.05
    place_clearance: float = 0.004
    max_slip: float = 0.01
    max_pick_tilt: float = 8.0
    record_rate: float = 30.0
