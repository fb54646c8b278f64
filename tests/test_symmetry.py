"""Balls and bodies of revolution are recognised from their surface, boxes are not."""

from __future__ import annotations

import numpy as np
import pytest

from planner.catalog import builtin_catalog
from planner.meshgen import box
from planner.revolution import spheroid
from twin.realisation import measure_realisation
from twin.symmetry import ball_centre, revolution_axis, surface_samples


def test_a_sphere_is_a_ball_with_its_centre() -> None:
    centre = ball_centre(spheroid(0.035, 0.07, segments=32, rings=16))
    assert centre is not None
    np.testing.assert_allclose(centre, [0.0, 0.0, 0.035], atol=1e-9)


def test_boxes_spheroids_and_flat_bottomed_fruit_are_not_balls() -> None:
    assert ball_centre(box(0.06, 0.06, 0.06)) is None  # a cube: equal extents, not a ball
    assert ball_centre(spheroid(0.035, 0.06, segments=32, rings=16)) is None  # 14% flatter
    assert ball_centre(spheroid(0.035, 0.07, segments=32, rings=16, flat_base=0.012)) is None


def test_the_built_in_balls_are_the_balls_of_the_catalogue() -> None:
    balls = {e.name for e in builtin_catalog() if ball_centre(e.mesh) is not None}
    assert balls == {"tennis_ball", "baseball"}


def test_surface_samples_lie_on_the_surface() -> None:
    points = surface_samples(box(0.1, 0.2, 0.3), count=500)
    half = np.array([0.05, 0.1, 0.15])
    centred = np.abs(points - [0.0, 0.0, 0.15])
    assert (centred <= half + 1e-12).all()
    assert np.isclose(centred / half, 1.0).any(axis=1).all()  # on a face


def test_bodies_of_revolution_have_their_axis_boxes_and_balls_none() -> None:
    catalogue = {e.name: e.mesh for e in builtin_catalog()}
    can = revolution_axis(catalogue["soup_can"])
    lemon = revolution_axis(catalogue["lemon"])  # lying on its side, long axis along y
    assert can is not None and abs(can.direction[2]) > 0.999
    assert lemon is not None and abs(lemon.direction[1]) > 0.999
    for name in ("shoe_box", "hex_candle", "star_box", "tennis_ball"):
        assert revolution_axis(catalogue[name]) is None, name


def test_a_lemon_rolled_about_its_axis_is_where_it_was_planned() -> None:
    lemon = revolution_axis(next(e.mesh for e in builtin_catalog() if e.name == "lemon"))
    c, s = np.cos(np.radians(6)), np.sin(np.radians(6))
    roll = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # 6 deg about y, its long axis
    planned = np.array([0.1, 0.1, 0.0])
    position = planned + lemon.centre - roll @ lemon.centre  # rolled in place
    rolled = measure_realisation(position, roll, planned, np.eye(3), None, in_container=True,
                                 settle_time=0.1, stable=True, axis=lemon)
    assert rolled.tilt == pytest.approx(0.0, abs=1e-9)
    assert rolled.position_drift == pytest.approx(0.0, abs=1e-9)
    plain = measure_realisation(position, roll, planned, np.eye(3), None, in_container=True,
                                settle_time=0.1, stable=True)
    assert np.degrees(plain.tilt) == pytest.approx(6.0)  # what it counted before
    c, s = np.cos(np.radians(7)), np.sin(np.radians(7))
    tip = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # its axis tips 7 deg up: a real tilt
    tipped = measure_realisation(planned, tip, planned, np.eye(3), None, in_container=True,
                                 settle_time=0.1, stable=True, axis=lemon)
    assert np.degrees(tipped.tilt) == pytest.approx(7.0)
