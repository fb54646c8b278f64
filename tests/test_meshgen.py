"""Tests of planner.meshgen: analytic volumes and centroids, watertightness, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, box, extrude, regular_polygon, rotation_z
from planner.polygons import polygon_area, triangulate_polygon
from planner.revolution import cylinder, revolve, spheroid

L_SHAPE = np.array([(0, 0), (0.10, 0), (0.10, 0.03), (0.03, 0.03), (0.03, 0.10), (0, 0.10)])


def _signed_volume(mesh: TriangleMesh) -> float:
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _cup_profile(r_out: float, r_in: float, h: float, base: float) -> np.ndarray:
    return np.array([(0, 0), (r_out, 0), (r_out, h), (r_in, h), (r_in, base), (0, base)])


def test_box_volume_centroid_bounds() -> None:
    mesh = box(0.10, 0.06, 0.04)
    assert mesh.volume == pytest.approx(0.10 * 0.06 * 0.04, rel=1e-12)
    np.testing.assert_allclose(mesh.centroid, [0, 0, 0.02], atol=1e-12)
    np.testing.assert_allclose(mesh.extents, [0.10, 0.06, 0.04], atol=1e-12)
    np.testing.assert_allclose(mesh.bounds, [[-0.05, -0.03, 0], [0.05, 0.03, 0.04]], atol=1e-12)
    assert mesh.is_watertight()
    assert _signed_volume(mesh) > 0  # outward normals
    assert len(mesh.faces) == 12


def test_chamfered_box_volume() -> None:
    c = 0.01
    mesh = box(0.10, 0.06, 0.04, chamfer=c)
    assert mesh.volume == pytest.approx((0.10 * 0.06 - 2 * c * c) * 0.04, rel=1e-12)
    assert mesh.is_watertight()
    np.testing.assert_allclose(mesh.extents, [0.10, 0.06, 0.04], atol=1e-12)


@pytest.mark.parametrize("segments", [48, 64, 128])
def test_cylinder_by_revolve_matches_analytic(segments: int) -> None:
    r, h = 0.03, 0.10
    mesh = revolve(np.array([(0, 0), (r, 0), (r, h), (0, h)]), segments)
    polygon = 0.5 * segments * r * r * math.sin(2 * math.pi / segments) * h
    assert mesh.volume == pytest.approx(polygon, rel=1e-9)
    assert mesh.volume == pytest.approx(math.pi * r * r * h, rel=0.01)
    np.testing.assert_allclose(mesh.centroid, [0, 0, h / 2], atol=1e-9)
    assert mesh.is_watertight()
    assert _signed_volume(mesh) > 0


def test_cylinder_helper_with_bevel() -> None:
    r, h, b = 0.03, 0.10, 0.004
    mesh = cylinder(r, h, segments=128, bevel=b)
    cone_loss = 2 * (math.pi * r * r * b - math.pi * b * (r * r + r * (r - b) + (r - b) ** 2) / 3)
    assert mesh.volume == pytest.approx(math.pi * r * r * h - cone_loss, rel=0.005)
    assert mesh.is_watertight()


def test_sphere_volume_and_centroid() -> None:
    r = 0.05
    mesh = spheroid(r, 2 * r, segments=64, rings=32)
    assert mesh.volume == pytest.approx(4 / 3 * math.pi * r**3, rel=0.01)
    np.testing.assert_allclose(mesh.centroid, [0, 0, r], atol=1e-9)
    np.testing.assert_allclose(mesh.bounds[0, 2], 0.0, atol=1e-15)
    assert mesh.is_watertight()
    assert _signed_volume(mesh) > 0


def test_spheroid_with_flat_base_sits_on_it() -> None:
    mesh = spheroid(0.04, 0.07, flat_base=0.01)
    base = mesh.vertices[mesh.vertices[:, 2] < 1e-9]
    assert len(base) > 3
    np.testing.assert_allclose(np.hypot(base[:, 0], base[:, 1]).max(), 0.01, atol=1e-9)
    assert mesh.is_watertight()


def test_open_cup_volume_and_centroid_above_base() -> None:
    r_out, r_in, h, base = 0.04, 0.036, 0.10, 0.008
    mesh = revolve(_cup_profile(r_out, r_in, h, base), 128)
    solid, hollow = math.pi * r_out**2 * h, math.pi * r_in**2 * (h - base)
    volume = solid - hollow
    z_c = (solid * h / 2 - hollow * (base + (h - base) / 2)) / volume
    assert mesh.volume == pytest.approx(volume, rel=0.01)
    assert mesh.centroid[2] == pytest.approx(z_c, rel=0.01)
    assert base < mesh.centroid[2] < h / 2  # shifted up from the base, below the solid's
    assert mesh.is_watertight()
    assert _signed_volume(mesh) > 0


def test_revolve_accepts_either_direction_and_rebases_z() -> None:
    profile = _cup_profile(0.04, 0.036, 0.10, 0.008) + np.array([0.0, 0.5])
    forward, backward = revolve(profile, 32), revolve(profile[::-1], 32)
    assert forward.volume == pytest.approx(backward.volume, rel=1e-12)
    assert _signed_volume(backward) > 0
    assert forward.bounds[0, 2] == 0.0


def test_extrude_prisms() -> None:
    tri = extrude(np.array([(0, 0), (0.035, 0), (0.0175, 0.03)]), 0.2)
    assert tri.volume == pytest.approx(0.5 * 0.035 * 0.03 * 0.2, rel=1e-12)
    np.testing.assert_allclose(tri.bounds, [[-0.0175, -0.015, 0], [0.0175, 0.015, 0.2]],
                               atol=1e-12)
    hexagon = extrude(regular_polygon(0.04, 6), 0.1)
    assert hexagon.volume == pytest.approx(1.5 * math.sqrt(3) * 0.04**2 * 0.1, rel=1e-12)
    for mesh in (tri, hexagon):
        assert mesh.is_watertight()
        assert _signed_volume(mesh) > 0


def test_extrude_non_convex_and_clockwise() -> None:
    area = 0.10 * 0.03 + 0.07 * 0.03
    for polygon in (L_SHAPE, L_SHAPE[::-1]):
        mesh = extrude(polygon, 0.05, center=False)
        assert mesh.volume == pytest.approx(area * 0.05, rel=1e-12)
        assert mesh.is_watertight()
        assert _signed_volume(mesh) > 0
    tris = triangulate_polygon(L_SHAPE)
    assert len(tris) == len(L_SHAPE) - 2
    assert sum(polygon_area(L_SHAPE[t]) for t in tris) == pytest.approx(area, rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.01, 0.08), min_size=3, max_size=14), st.floats(0.01, 0.2))
def test_extrude_random_star_polygons(radii: list[float], height: float) -> None:
    angles = 2 * math.pi * np.arange(len(radii)) / len(radii)
    polygon = np.c_[np.cos(angles), np.sin(angles)] * np.asarray(radii)[:, None]
    mesh = extrude(polygon, height)
    assert mesh.is_watertight()
    assert _signed_volume(mesh) > 0
    assert mesh.volume == pytest.approx(abs(polygon_area(polygon)) * height, rel=1e-9)


def test_transforms() -> None:
    mesh = box(0.10, 0.06, 0.04)
    rotated = mesh.transformed(rotation_z(0.3), np.array([0.1, 0.2, 0.3]))
    assert rotated.volume == pytest.approx(mesh.volume, rel=1e-12)
    np.testing.assert_allclose(rotated.centroid, [0.1, 0.2, 0.32], atol=1e-12)
    mirrored = mesh.transformed(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    assert mirrored.is_watertight() and _signed_volume(mirrored) > 0
    moved = mesh.translated(np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(moved.centroid, [0, 0, 1.02], atol=1e-12)
    with pytest.raises(InvalidInputError):
        mesh.transformed(np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(InvalidInputError):
        mesh.transformed(np.eye(2), np.zeros(3))


def test_watertight_detects_holes_and_flips() -> None:
    mesh = box(0.1, 0.1, 0.1)
    assert not TriangleMesh(mesh.vertices, mesh.faces[1:]).is_watertight()
    flipped = mesh.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not TriangleMesh(mesh.vertices, flipped).is_watertight()
    degenerate = mesh.faces.copy()
    degenerate[0, 1] = degenerate[0, 0]
    assert not TriangleMesh(mesh.vertices, degenerate).is_watertight()


def test_arrays_are_read_only_copies() -> None:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    mesh = TriangleMesh(vertices, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    vertices[0] = 5.0
    assert mesh.vertices[0, 0] == 0.0
    with pytest.raises(ValueError):
        mesh.vertices[0, 0] = 1.0
    assert mesh.faces.dtype == np.int64
    assert mesh.volume == pytest.approx(1 / 6)


@pytest.mark.parametrize(
    ("vertices", "faces", "message"),
    [
        (np.zeros((3, 2)), [[0, 1, 2]], "shape"),
        (np.zeros((3, 3)), [[0, 1]], "shape"),
        (np.zeros((0, 3)), np.zeros((0, 3), dtype=int), "empty"),
        (np.zeros((3, 3)), np.zeros((0, 3), dtype=int), "empty"),
        ([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]], [[0, 1, 2]], "finite"),
        ([[0, 0, 0], [1, 0, np.inf], [0, 1, 0]], [[0, 1, 2]], "finite"),
        (np.eye(3), [[0, 1, 3]], "indices"),
        (np.eye(3), [[0, 1, -1]], "indices"),
        (np.eye(3), [[0.0, 1.0, 2.0]], "integers"),
    ],
)
def test_bad_meshes_raise(vertices: object, faces: object, message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        TriangleMesh(np.asarray(vertices, dtype=float), np.asarray(faces))


def test_non_numeric_mesh_raises_and_repr_is_short() -> None:
    with pytest.raises(InvalidInputError, match="numeric"):
        TriangleMesh("vertices.obj", [[0, 1, 2]])  # type: ignore[arg-type]
    assert repr(box(0.1, 0.1, 0.1)) == "TriangleMesh(8 vertices, 12 faces)"


@pytest.mark.parametrize(
    "profile",
    [
        [(0.01, 0), (0.03, 0), (0.03, 0.1), (0, 0.1)],  # does not start on the axis
        [(0, 0), (0.03, 0), (0, 0.05), (0.03, 0.1), (0, 0.1)],  # interior point on the axis
        [(0, 0), (0.03, 0), (0.01, 0.1), (0.03, 0.1), (0.01, 0.0), (0, 0.05)],  # crosses itself
        [(0, 0), (0.03, 0), (0.03, 0), (0, 0.1)],  # repeated point
        [(0, 0), (0.03, 0)],  # too short
        [(0, 0), (0.03, np.nan), (0, 0.1)],
    ],
)
def test_bad_profiles_raise(profile: list) -> None:
    with pytest.raises(InvalidInputError):
        revolve(np.asarray(profile, dtype=float), 16)


@pytest.mark.parametrize(
    "call",
    [
        lambda: extrude(np.array([(0, 0), (1, 1), (1, 0), (0, 1)]) * 0.1, 0.1),  # bow-tie
        lambda: extrude(np.array([(0, 0), (0.1, 0), (0.2, 0)]), 0.1),  # zero area
        lambda: extrude(L_SHAPE, -0.1),
        lambda: box(0.1, 0.0, 0.1),
        lambda: box(0.1, 0.1, 0.1, chamfer=0.06),
        lambda: revolve(np.array([(0, 0), (0.03, 0), (0, 0.1)]), 2),
        lambda: spheroid(0.05, 0.1, rings=1),
        lambda: cylinder(0.03, 0.1, bevel=0.06),
    ],
)
def test_bad_generator_arguments_raise(call: object) -> None:
    with pytest.raises(InvalidInputError):
        call()  # type: ignore[operator]
