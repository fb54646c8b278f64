"""Settled against planned pose: drift, tilt and yaw error (balls by their centre)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.meshgen import rotation_z
from twin.realisation import measure_realisation


def _tilted(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_drift_tilt_and_wrapped_yaw_error() -> None:
    planned = rotation_z(math.radians(175))
    settled = rotation_z(math.radians(-178)) @ _tilted(math.radians(4))
    r = measure_realisation(np.array([0.1, 0.2, 0.03]), settled, np.array([0.1, 0.203, 0.034]),
                            planned, None, in_container=True, settle_time=0.4, stable=True)
    assert r.position_drift == pytest.approx(0.005)
    assert math.degrees(r.tilt) == pytest.approx(4.0)
    assert math.degrees(r.yaw_error) == pytest.approx(7.0)  # across +-180 deg, not -353
    assert r.to_dict()["in_container"] is True


def test_a_rolled_ball_is_measured_by_its_centre() -> None:
    centre = np.array([0.0, 0.0, 0.033])
    rolled = _tilted(math.radians(30))  # rolled in place about x: the centre stays put
    position = np.array([0.2, 0.2, 0.0]) + centre - rolled @ centre
    r = measure_realisation(position, rolled, np.array([0.2, 0.2, 0.0]), np.eye(3), centre,
                            in_container=True, settle_time=0.2, stable=True)
    assert r.position_drift == pytest.approx(0.0, abs=1e-12)
    assert r.tilt == 0.0 and r.yaw_error == 0.0
    plain = measure_realisation(position, rolled, np.array([0.2, 0.2, 0.0]), np.eye(3), None,
                                in_container=True, settle_time=0.2, stable=True)
    assert plain.position_drift > 0.005 and math.degrees(plain.tilt) == pytest.approx(30.0)

