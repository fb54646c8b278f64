"""Thin-wall correction: hulls of curved thin walls pressed back onto the wall."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from objectlib.decompose import DecompositionParams, DecompositionWarning, decompose
from objectlib.hulls import convex_hull
from objectlib.planes import SolidColumns
from objectlib.quality import hull_volume_ratio, outside_distance
from objectlib.thinwall import press, solid_volume
from planner.meshgen import TriangleMesh, box, extrude

RADIUS, WALL, LENGTH = 0.05, 0.001, 0.03  # [m]


def _wall(span_deg: float) -> TriangleMesh:
    """A piece of a 1 mm tube wall (outer radius 5 cm, 3 cm long) spanning ``span_deg``
    about +x: convex outside, concave inside."""
    a = np.radians(np.linspace(-span_deg / 2, span_deg / 2, 25))
    outer = np.c_[RADIUS * np.cos(a), RADIUS * np.sin(a)]
    inner = np.c_[(RADIUS - WALL) * np.cos(a), (RADIUS - WALL) * np.sin(a)][::-1]
    return extrude(np.r_[outer, inner], LENGTH, center=False)


def test_solid_volume_measures_the_wall_inside_a_hull() -> None:
    piece = _wall(30.0)
    columns = SolidColumns.of(piece)
    hull = convex_hull(piece.vertices)
    assert hull.volume > 1.9 * piece.volume  # the chord of the inner face doubles it
    assert solid_volume(columns, hull) == pytest.approx(piece.volume, rel=0.01)
    half = convex_hull(piece.vertices[piece.vertices[:, 1] <= 1e-12])
    assert solid_volume(columns, half) == pytest.approx(piece.volume / 2, rel=0.03)
    far = convex_hull(box(0.01, 0.01, 0.01).vertices + [0.2, 0.0, 0.0])
    assert solid_volume(columns, far) == 0.0


def test_press_keeps_the_convex_face_and_takes_the_wall_volume() -> None:
    piece = _wall(30.0)
    columns = SolidColumns.of(piece)
    hull = convex_hull(piece.vertices)
    pressed = press(hull, columns, tolerance=0.10, max_shift=0.002)
    assert pressed.volume == pytest.approx(1.10 * solid_volume(columns, hull), rel=0.01)
    moved = np.linalg.norm(pressed.vertices - hull.vertices, axis=1)
    assert moved.max() <= 0.002 + 1e-9
    # The outer (convex) face stays covered: to 5 % of the wall in the middle, within half at
    # the ends of this strongly curved piece (sagitta 1.7 walls); the inner chord moved
    # onto the wall.
    a = np.radians(np.linspace(-15.0, 15.0, 31))
    mid_outer = np.c_[RADIUS * np.cos(a), RADIUS * np.sin(a), np.full_like(a, LENGTH / 2)]
    off = outside_distance(mid_outer, [pressed])
    assert off[np.abs(a) <= np.radians(10.0)].max() < 0.05 * WALL and off.max() < 0.5 * WALL
    inner_middle = np.array([[RADIUS - WALL, 0.0, LENGTH / 2]])
    assert outside_distance(inner_middle, [hull])[0] == 0.0
    gap_before = RADIUS - WALL - hull.vertices[:, 0].min()
    gap_after = RADIUS - WALL - pressed.vertices[:, 0].min()
    assert gap_before > WALL and abs(gap_after) < 0.6 * gap_before


def test_press_shift_is_capped_and_convex_pieces_are_left_alone() -> None:
    piece = _wall(30.0)
    columns = SolidColumns.of(piece)
    hull = convex_hull(piece.vertices)
    capped = press(hull, columns, tolerance=0.10, max_shift=0.0005)
    assert np.linalg.norm(capped.vertices - hull.vertices, axis=1).max() <= 0.0005 + 1e-9
    assert capped.volume > 1.2 * piece.volume
    block = box(0.04, 0.03, 0.02)
    block_hull = convex_hull(block.vertices)
    assert press(block_hull, SolidColumns.of(block), 0.10, 0.002) is block_hull


def test_decompose_presses_thin_walls_beyond_the_retry_tolerance() -> None:
    wall = _wall(90.0)
    budget = {"max_hulls": 2, "retry_max_hulls": 4}
    with pytest.warns(DecompositionWarning, match="exceed the mesh volume"):
        plain = decompose(wall, DecompositionParams(**budget, thin_wall_shift=0.0))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        pressed = decompose(wall, DecompositionParams(**budget))
    assert hull_volume_ratio(wall, plain) > 1.5
    assert hull_volume_ratio(wall, pressed) < 1.2
    assert len(pressed) == len(plain)
    points = wall.vertices
    cover = outside_distance(points, pressed)
    assert cover.max() < DecompositionParams().thin_wall_shift + 1e-6
    # An object within the retry tolerance is not touched.
    notch = extrude(np.array([(0, 0), (0.1, 0), (0.1, 0.04), (0.04, 0.04), (0.04, 0.1),
                              (0, 0.1)]), 0.05)
    a = decompose(notch)
    b = decompose(notch, DecompositionParams(thin_wall_shift=0.0))
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.vertices, y.vertices)


@pytest.mark.parametrize("value", [-0.001, 0.05, math.nan, "1mm"])
def test_invalid_shift(value: object) -> None:
    from planner.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="thin_wall_shift"):
        DecompositionParams(thin_wall_shift=value)
