"""How a placement came out: the settled pose of an object against its planned pose."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.symmetry import RevolutionAxis


@dataclass(frozen=True)
class Realisation:
    """How a placement came out: predicted vs settled pose.

    Attributes:
        position_drift: distance between planned and settled object origin in [m] (of the
            centre for a ball, see :mod:`twin.symmetry`).
        tilt: angle between the object's z axis and the container's z in [rad] (0 for a ball:
            every rotation of a ball fills the same space; for a body of revolution the
            change of its axis' elevation, a turn about the axis fills the same space).
        yaw_error: settled yaw minus planned yaw, wrapped to [-pi, pi] in [rad] (0 for a ball;
            of the axis' horizontal direction for a body of revolution, 0 if it stands).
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


def _heading(direction: np.ndarray) -> float:
    return math.atan2(direction[1], direction[0])


def _elevation(direction: np.ndarray) -> float:
    return math.asin(float(np.clip(direction[2], -1.0, 1.0)))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def measure_realisation(position: np.ndarray, rotation: np.ndarray, planned_position: np.ndarray,
                        planned_rotation: np.ndarray, ball_centre: np.ndarray | None, *,
                        in_container: bool, settle_time: float, stable: bool,
                        axis: RevolutionAxis | None = None) -> Realisation:
    """Compares a settled body pose with its planned pose (both in the world frame).

    Args:
        position: settled body origin ``float64[3]`` [m].
        rotation: settled body rotation ``float64[3, 3]``.
        planned_position: planned body origin [m].
        planned_rotation: planned body rotation (a resting pose turned about the vertical).
        ball_centre: the object's ball centre in its own frame (:func:`twin.symmetry.
            ball_centre`), or None: a ball is measured by its centre, with no tilt or yaw.
        in_container: the object rests inside the container.
        settle_time: simulated time until rest [s].
        stable: the simulation stayed finite and slow.
        axis: the object's axis if it is a body of revolution (:func:`twin.symmetry.
            revolution_axis`): measured by the centre and the direction of that axis.
    """
    if ball_centre is not None:
        planned_centre = planned_position + planned_rotation @ ball_centre
        drift = float(np.linalg.norm(position + rotation @ ball_centre - planned_centre))
        tilt = yaw_error = 0.0
    elif axis is not None:
        planned_centre = planned_position + planned_rotation @ axis.centre
        drift = float(np.linalg.norm(position + rotation @ axis.centre - planned_centre))
        settled, planned = rotation @ axis.direction, planned_rotation @ axis.direction
        tilt = abs(_elevation(settled) - _elevation(planned))
        lying = min(np.hypot(*settled[:2]), np.hypot(*planned[:2])) > 0.1
        yaw_error = _wrap(math.atan2(settled[1], settled[0]) -
                          math.atan2(planned[1], planned[0])) if lying else 0.0
    else:
        drift = float(np.linalg.norm(position - planned_position))
        up = planned_rotation[2]  # the body axis the plan points up
        tilt = float(math.acos(np.clip((rotation @ up)[2], -1.0, 1.0)))
        # the heading of the body axis the plan lays most level (x for an upright plan)
        axis = int(np.argmin(np.round(np.abs(planned_rotation[2]), 9)))
        yaw_error = _wrap(_heading(rotation[:, axis]) - _heading(planned_rotation[:, axis]))
    return Realisation(position_drift=drift, tilt=tilt, yaw_error=float(yaw_error),
                       in_container=in_container, settle_time=float(settle_time), stable=stable)
