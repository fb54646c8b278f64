"""How a placement came out: the settled pose of an object against its planned pose."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Realisation:
    """How a placement came out: predicted vs settled pose.

    Attributes:
        position_drift: distance between planned and settled object origin in [m] (of the
            centre for a ball, see :mod:`twin.symmetry`).
        tilt: angle between the object's z axis and the container's z in [rad] (0 for a ball:
            every rotation of a ball fills the same space).
        yaw_error: settled yaw minus planned yaw, wrapped to [-pi, pi] in [rad] (0 for a ball).
        in_container: the object rests inside the container walls and below the rim.
        settle_time: simulated time until rest in [s].
        stable: the simulation stayed finite and slow.
    """

    position_drift: float
    tilt: float
    yaw_error: float
    in_container: bool
    settle_time: float
    stable: bool

    def to_dict(self) -> dict:
        """JSON-ready record."""
        return {k: float(v) if isinstance(v, float) else v for k, v in self.__dict__.items()}


def _yaw(rotation: np.ndarray) -> float:
    return math.atan2(rotation[1, 0], rotation[0, 0])


def measure_realisation(position: np.ndarray, rotation: np.ndarray, planned_position: np.ndarray,
                        planned_rotation: np.ndarray, ball_centre: np.ndarray | None, *,
                        in_container: bool, settle_time: float, stable: bool) -> Realisation:
    """Compares a settled body pose with its planned pose (both in the world frame).

    Args:
        position: settled body origin ``float64[3]`` [m].
        rotation: settled body rotation ``float64[3, 3]``.
        planned_position: planned body origin [m].
        planned_rotation: planned body rotation (a turn about the vertical).
        ball_centre: the object's ball centre in its own frame (:func:`twin.symmetry.
            ball_centre`), or None: a ball is measured by its centre, with no tilt or yaw.
        in_container: the object rests inside the container.
        settle_time: simulated time until rest [s].
        stable: the simulation stayed finite and slow.
    """
    if ball_centre is not None:
        planned_centre = planned_position + planned_rotation @ ball_centre
        drift = float(np.linalg.norm(position + rotation @ ball_centre - planned_centre))
        tilt = yaw_error = 0.0
    else:
        drift = float(np.linalg.norm(position - planned_position))
        tilt = float(math.acos(np.clip(rotation[2, 2], -1.0, 1.0)))
        yaw_error = (_yaw(rotation) - _yaw(planned_rotation) + math.pi) % (2 * math.pi) - math.pi
    return Realisation(position_drift=drift, tilt=tilt, yaw_error=float(yaw_error),
                       in_container=in_container, settle_time=float(settle_time), stable=stable)
