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



def test_a_lying_plan_is_measured_against_its_own_rotation() -> None:
    lying = rotation_z(math.radians(30)) @ _tilted(math.radians(90))  # on its side
    settled = rotation_z(math.radians(3)) @ lying
    r = measure_realisation(np.zeros(3), settled, np.zeros(3), lying, None,
                            in_container=True, settle_time=0.2, stable=True)
    assert math.degrees(r.tilt) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(r.yaw_error) == pytest.approx(3.0)
    tipped = _tilted(math.radians(5)) @ lying  # tipped 5 deg about the world x axis
    r = measure_realisation(np.zeros(3), tipped, np.zeros(3), lying, None,
                            in_container=True, settle_time=0.2, stable=True)
    assert math.degrees(r.tilt) == pytest.approx(5.0)
    upright = measure_realisation(np.zeros(3), lying, np.zeros(3), np.eye(3), None,
                                  in_container=True, settle_time=0.2, stable=True)
    assert math.degrees(upright.tilt) == pytest.approx(90.0)  # against an upright plan
