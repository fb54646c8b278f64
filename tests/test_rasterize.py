"""Tests of planner.rasterize: footprints, heightmaps, frames and the conservative property."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, ObjectTooLargeError
from planner.meshgen import TriangleMesh, box, extrude, rotation_z
from planner.rasterize import shape_from_mesh
from planner.revolution import revolve, spheroid
from planner.shapes import DEFAULT_YAWS, ObjectShape

CONTAINER = ContainerSpec()
CELL = CONTAINER.cell_xy
TOL = 1e-6


def _cup() -> TriangleMesh:
    profile = [(0, 0), (0.04, 0), (0.04, 0.10), (0.036, 0.10), (0.036, 0.008), (0, 0.008)]
    return revolve(np.asarray(profile, dtype=float), 48)


def _sliver() -> TriangleMesh:
    """A 1 mm wide, 12 cm long diagonal bar: thinner than the ray spacing."""
    bar = np.array([(0, 0), (0.12, 0), (0.12, 0.001), (0, 0.001)])
    return extrude(bar, 0.02).transformed(rotation_z(0.5), np.zeros(3))


MESHES = {
    "box": box(0.10, 0.06, 0.04),
    "cup": _cup(),
    "sphere": spheroid(0.04, 0.08, segments=48, rings=24),
    "l_shape": extrude(np.array([(0, 0), (0.1, 0), (0.1, 0.03), (0.03, 0.03), (0.03, 0.1),
                                 (0, 0.1)]), 0.05),
    "offset_box": box(0.07, 0.05, 0.03).translated(np.array([0.2, -0.1, 0.05])),
    "sliver": _sliver(),
}


@pytest.fixture(scope="module")
def shapes() -> dict[str, ObjectShape]:
    return {name: shape_from_mesh(mesh, name, CONTAINER) for name, mesh in MESHES.items()}


def _footprint_frame_vertices(mesh: TriangleMesh, o: object) -> np.ndarray:
    """Mesh vertices posed by the orientation's yaw and origin (placement at cell (0, 0))."""
    return mesh.vertices @ rotation_z(o.yaw).T + np.asarray(o.origin)  # type: ignore[attr-defined]


def _closed_cells(o: object, xy: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The up to four cells whose closed square (1 nm tolerance) contains each point."""
    limits = np.array(o.footprint) - 1  # type: ignore[attr-defined]
    low = np.clip(np.floor((xy - 1e-9) / CELL).astype(int), 0, limits)
    high = np.clip(np.floor((xy + 1e-9) / CELL).astype(int), 0, limits)
    return [(a[:, 0], b[:, 1]) for a in (low, high) for b in (low, high)]


def _in_covered_cell(o: object, points: np.ndarray, check_z: bool) -> np.ndarray:
    """Per point: does a covered cell containing it exist (with z between bottom and top)?"""
    ok = np.zeros(len(points), dtype=bool)
    for i, j in _closed_cells(o, points[:, :2]):
        good = o.mask[i, j]  # type: ignore[attr-defined]
        if check_z:
            good &= (points[:, 2] >= o.bottom[i, j] - TOL)  # type: ignore[attr-defined]
            good &= (points[:, 2] <= o.top[i, j] + TOL)  # type: ignore[attr-defined]
        ok |= good
    return ok


def test_box_footprints_and_heights() -> None:
    shape = shape_from_mesh(box(0.10, 0.06, 0.04), "box", CONTAINER, yaws=(0.0, math.pi / 2))
    o0, o90 = shape.orientations
    assert o0.footprint == (10, 6)
    assert o90.footprint == (6, 10)
    for o in (o0, o90):
        assert o.top.dtype == np.float32 and o.bottom.dtype == np.float32
        np.testing.assert_allclose(o.top, 0.04, atol=1e-7)
        np.testing.assert_allclose(o.bottom, 0.0, atol=1e-7)
        assert o.voxel_count == 60 * 20
        assert o.height == pytest.approx(0.04)
    assert o0.com_xy == pytest.approx((0.05, 0.03), abs=1e-9)
    assert o0.origin == pytest.approx((0.05, 0.03, 0.0), abs=1e-9)
    assert shape.extents == pytest.approx((0.10, 0.06, 0.04))
    assert shape.volume == pytest.approx(0.10 * 0.06 * 0.04)
    assert (shape.cell_xy, shape.cell_z) == (CONTAINER.cell_xy, CONTAINER.cell_z)


def test_box_at_45_degrees_is_centred_with_corners_uncovered() -> None:
    shape = shape_from_mesh(box(0.10, 0.06, 0.04), "box", CONTAINER, yaws=(math.pi / 4,))
    o = shape.orientations[0]
    side = math.ceil((0.10 + 0.06) / math.sqrt(2) / CELL)
    assert o.footprint == (side, side)
    assert not o.mask[0, 0] and not o.mask[-1, -1]
    assert np.all(o.top[~o.mask] == 0) and np.all(np.isinf(o.bottom[~o.mask]))
    assert o.com_xy == pytest.approx((side * CELL / 2, side * CELL / 2), abs=1e-9)


def test_cup_top_is_low_inside_and_high_at_rim(shapes: dict[str, ObjectShape]) -> None:
    o = shapes["cup"].orientations[0]
    w, d = o.footprint
    assert (w, d) == (8, 8)
    centre = o.top[w // 2 - 1: w // 2 + 1, d // 2 - 1: d // 2 + 1]
    np.testing.assert_allclose(centre, 0.008, atol=1e-6)  # inner bottom
    assert o.top[0, d // 2] == pytest.approx(0.10, abs=1e-6)  # rim
    assert o.top.max() == pytest.approx(0.10, abs=1e-6)
    np.testing.assert_allclose(o.bottom[o.mask].max(), 0.0, atol=1e-6)  # flat base everywhere


def test_sphere_bottom_lowest_and_top_highest_at_centre(shapes: dict[str, ObjectShape]) -> None:
    for o in shapes["sphere"].orientations:
        w, d = o.footprint
        assert (w, d) == (8, 8)
        centre = (slice(w // 2 - 1, w // 2 + 1), slice(d // 2 - 1, d // 2 + 1))
        assert o.bottom[centre].max() < 0.002
        assert o.bottom[centre].max() < o.bottom[0, d // 2] - 0.01
        assert o.top[centre].min() > 0.078
        assert o.top[centre].min() > o.top[0, d // 2] + 0.01
        assert np.all(o.top[o.mask] >= o.bottom[o.mask])


@pytest.mark.parametrize("name", list(MESHES))
def test_com_and_origin_map_mesh_into_footprint(shapes: dict[str, ObjectShape],
                                                name: str) -> None:
    mesh = MESHES[name]
    for o in shapes[name].orientations:
        w, d = o.footprint
        assert 0 < o.com_xy[0] < w * CELL and 0 < o.com_xy[1] < d * CELL
        posed = _footprint_frame_vertices(mesh, o)
        lo, hi = posed.min(axis=0), posed.max(axis=0)
        assert lo[2] == pytest.approx(0.0, abs=1e-9)
        assert hi[2] == pytest.approx(o.height, abs=1e-9)
        for axis, cells in ((0, w), (1, d)):
            assert lo[axis] >= -1e-9 and hi[axis] <= cells * CELL + 1e-9
            assert lo[axis] == pytest.approx(cells * CELL - hi[axis], abs=1e-9)  # centred
            assert cells == max(1, math.ceil((hi[axis] - lo[axis]) / CELL - 1e-6))
        com = (rotation_z(o.yaw) @ mesh.centroid + np.asarray(o.origin))[:2]
        assert o.com_xy == pytest.approx(tuple(com), abs=1e-12)


@pytest.mark.parametrize("name", list(MESHES))
def test_every_vertex_lies_in_a_covered_cell_between_bottom_and_top(
        shapes: dict[str, ObjectShape], name: str) -> None:
    for o in shapes[name].orientations:
        posed = _footprint_frame_vertices(MESHES[name], o)
        assert _in_covered_cell(o, posed, check_z=True).all()


@pytest.mark.parametrize("name", ["sliver", "sphere", "l_shape"])
def test_no_surface_point_projects_outside_the_covered_cells(
        shapes: dict[str, ObjectShape], name: str) -> None:
    rng = np.random.default_rng(7)
    mesh = MESHES[name]
    weights = rng.dirichlet(np.ones(3), size=(len(mesh.faces), 30))
    for o in shapes[name].orientations:
        tri = _footprint_frame_vertices(mesh, o)[mesh.faces]
        points = np.einsum("fsk,fkd->fsd", weights, tri).reshape(-1, 3)
        assert _in_covered_cell(o, points, check_z=False).all()


def test_l_shape_on_cell_boundaries_covers_exactly_its_cells(
        shapes: dict[str, ObjectShape]) -> None:
    o = shapes["l_shape"].orientations[0]
    expected = np.zeros((10, 10), dtype=bool)
    expected[:, :3] = True
    expected[:3, :] = True
    np.testing.assert_array_equal(o.mask, expected)
    np.testing.assert_allclose(o.top[expected], 0.05, atol=1e-7)


def test_sliver_keeps_a_connected_diagonal_footprint(shapes: dict[str, ObjectShape]) -> None:
    o = shapes["sliver"].orientations[0]
    rows = np.flatnonzero(o.mask.any(axis=1))
    assert len(rows) == o.footprint[0]  # every column of cells along the bar is covered
    assert o.mask.sum() < 0.5 * o.mask.size  # but not the whole bounding block


def test_heightmaps_are_bounded_and_voxel_counts_consistent(
        shapes: dict[str, ObjectShape]) -> None:
    cz = CONTAINER.cell_z
    for shape in shapes.values():
        for o in shape.orientations:
            m = o.mask
            assert np.all(o.top[m] <= o.height + 1e-7) and np.all(o.bottom[m] >= 0)
            assert np.all(o.top[~m] == 0)
            layers = np.round(o.top[m] / cz) - np.round(o.bottom[m] / cz)
            assert o.voxel_count == int(np.maximum(layers, 1).sum())
            assert o.voxel_count * CELL * CELL * cz >= 0.9 * shape.volume


def test_offset_mesh_origin_recovers_its_frame(shapes: dict[str, ObjectShape]) -> None:
    o = shapes["offset_box"].orientations[0]
    assert o.footprint == (7, 5)
    assert o.origin == pytest.approx((0.035 - 0.2, 0.025 + 0.1, -0.05), abs=1e-9)


def test_supersampling_finds_inner_bottom_of_cup() -> None:
    coarse = shape_from_mesh(_cup(), "cup", CONTAINER, yaws=(0.0,), supersample=1)
    fine = shape_from_mesh(_cup(), "cup", CONTAINER, yaws=(0.0,), supersample=4)
    assert coarse.orientations[0].mask.sum() <= fine.orientations[0].mask.sum()
    o = fine.orientations[0]
    assert o.top[o.mask].min() == pytest.approx(0.008, abs=1e-6)


def test_metadata_is_copied() -> None:
    meta = {"colour": "red"}
    shape = shape_from_mesh(box(0.05, 0.05, 0.05), "cube", CONTAINER, metadata=meta)
    meta["colour"] = "blue"
    assert shape.metadata == {"colour": "red"}
    assert len(shape.orientations) == len(DEFAULT_YAWS)


def test_too_large_objects_raise() -> None:
    with pytest.raises(ObjectTooLargeError, match="plank"):
        shape_from_mesh(box(0.45, 0.05, 0.05), "plank", CONTAINER)
    with pytest.raises(ObjectTooLargeError, match="tower"):
        shape_from_mesh(box(0.05, 0.05, 0.35), "tower", CONTAINER)
    # a 0.40 m stick fits only diagonally: accepted with 45 degrees, rejected without
    stick = box(0.40, 0.03, 0.03)
    assert shape_from_mesh(stick, "stick", CONTAINER).orientations[1].footprint == (31, 31)
    with pytest.raises(ObjectTooLargeError):
        shape_from_mesh(stick, "stick", CONTAINER, yaws=(0.0, math.pi / 2))


def test_zero_volume_and_non_finite_meshes_raise_naming_the_object() -> None:
    flat = TriangleMesh(np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], dtype=float),
                        np.array([[0, 1, 2], [0, 2, 1]]))
    with pytest.raises(InvalidInputError, match="pancake"):
        shape_from_mesh(flat, "pancake", CONTAINER)
    broken = object.__new__(TriangleMesh)  # bypasses validation, as a corrupted object would
    object.__setattr__(broken, "vertices", np.array([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0]]))
    object.__setattr__(broken, "faces", np.array([[0, 1, 2]]))
    with pytest.raises(InvalidInputError, match="ghost"):
        shape_from_mesh(broken, "ghost", CONTAINER)
    with pytest.raises(InvalidInputError, match="not-a-mesh"):
        shape_from_mesh("mesh.obj", "not-a-mesh", CONTAINER)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs", [{"supersample": 0}, {"supersample": 2.5}, {"yaws": ()}, {"yaws": (float("nan"),)}]
)
def test_bad_arguments_raise(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        shape_from_mesh(box(0.05, 0.05, 0.05), "cube", CONTAINER, **kwargs)


def test_a_3000_face_spheroid_is_about_yaw_invariant() -> None:
    mesh = spheroid(0.06, 0.11, segments=60, rings=26)
    assert len(mesh.faces) == 3000
    shape = shape_from_mesh(mesh, "ball", CONTAINER)
    counts = [o.voxel_count for o in shape.orientations]
    assert max(counts) - min(counts) <= 0.05 * max(counts)  # round: about yaw-invariant


def test_clearance_keeps_the_object_off_its_footprint_edges() -> None:
    exact = shape_from_mesh(box(0.10, 0.06, 0.04), "box", CONTAINER, yaws=(0.0,))
    padded = shape_from_mesh(box(0.10, 0.06, 0.04), "box", CONTAINER, yaws=(0.0,),
                             clearance=0.004)
    assert exact.orientations[0].footprint == (10, 6)
    assert padded.orientations[0].footprint == (11, 7)
    ox, oy, _ = padded.orientations[0].origin  # the box is centred: its edge sits 5 mm in
    assert ox - 0.05 == pytest.approx(0.005) and oy - 0.03 == pytest.approx(0.005)
    assert padded.orientations[0].mask.all()  # the border cells hold part of the box
    with pytest.raises(InvalidInputError, match="clearance"):
        shape_from_mesh(box(0.1, 0.1, 0.1), "box", CONTAINER, clearance=-0.001)
