"""Balls are recognised from their surface; other round or boxy shapes are not."""

from __future__ import annotations

import numpy as np

from planner.catalog import builtin_catalog
from planner.meshgen import box, spheroid
from twin.symmetry import ball_centre, surface_samples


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
