"""Tests of planner.catalog: the built-in object set."""

from __future__ import annotations

import numpy as np
import pytest

from planner.catalog import CatalogEntry, builtin_catalog, builtin_names, builtin_shapes
from planner.container import ContainerSpec
from planner.errors import InvalidInputError, UnknownNameError
from planner.shapes import ObjectShape

PAPER = ContainerSpec(0.32, 0.32, 0.30)
FLAT_BIN = ContainerSpec(0.45, 0.32, 0.20)
CATALOG = builtin_catalog()
IDS = [e.name for e in CATALOG]


@pytest.fixture(scope="module")
def paper_shapes() -> dict[str, ObjectShape]:
    return builtin_shapes(PAPER)


def _cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (monotone chain) of 2-D points."""
    pts = sorted(set(map(tuple, np.round(points, 12))))
    if len(pts) < 3:
        return np.asarray(pts)

    def half(seq: list) -> list:
        out: list = []
        for p in seq:
            while len(out) >= 2 and _cross2(np.subtract(out[-1], out[-2]),
                                            np.subtract(p, out[-2])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.asarray(lower[:-1] + upper[:-1])


def _strictly_inside(hull: np.ndarray, p: np.ndarray, margin: float) -> bool:
    """True if ``p`` is inside the counter-clockwise hull, ``margin`` [m] from every edge."""
    if len(hull) < 3:
        return False
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        edge = b - a
        if _cross2(edge, p - a) / np.linalg.norm(edge) < margin:
            return False
    return True


def test_catalog_size_names_and_determinism() -> None:
    assert len(CATALOG) >= 40
    assert len(set(IDS)) == len(IDS)
    assert builtin_names() == IDS
    assert builtin_catalog() is CATALOG
    rebuilt = builtin_catalog.__wrapped__()
    for a, b in zip(CATALOG, rebuilt, strict=True):
        assert a.name == b.name
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
        np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)


def test_categories_cover_the_required_kinds() -> None:
    categories = {e.category for e in CATALOG}
    assert {"box", "can", "bottle", "jar", "cup", "bowl", "round", "flat"} <= categories
    for category in categories:
        assert sum(e.category == category for e in CATALOG) >= 3


@pytest.mark.parametrize("entry", CATALOG, ids=IDS)
def test_entry_mesh_is_a_valid_upright_solid(entry: CatalogEntry) -> None:
    mesh = entry.mesh
    assert mesh.is_watertight()
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0  # outward normals
    assert len(mesh.faces) <= 1500
    lo, hi = mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)
    extents = mesh.extents
    assert np.all(extents >= 0.03 - 1e-9) and np.all(extents <= 0.25 + 1e-9)
    assert extents[2] <= 0.20
    assert 0 < mesh.volume <= np.prod(extents) * (1 + 1e-9)
    assert all(0.0 <= ch <= 1.0 for ch in entry.color_rgb)
    assert 10.0 <= entry.density <= 3000.0
    assert 0.001 < entry.mass < 3.0  # [kg]


@pytest.mark.parametrize("entry", CATALOG, ids=IDS)
def test_entry_rests_stably(entry: CatalogEntry) -> None:
    mesh = entry.mesh
    centroid = mesh.centroid
    base = mesh.vertices[mesh.vertices[:, 2] < 0.001][:, :2]
    hull = _convex_hull(base)
    if _strictly_inside(hull, centroid[:2], margin=0.002):
        return
    assert entry.category == "round", f"{entry.name}: centre of mass outside its base"
    lowest = mesh.vertices[np.argmin(mesh.vertices[:, 2])]
    assert np.linalg.norm(lowest[:2] - centroid[:2]) <= 0.005


def test_all_objects_fit_both_containers(paper_shapes: dict[str, ObjectShape]) -> None:
    shapes = paper_shapes
    flat = builtin_shapes(FLAT_BIN)
    for container, built in ((PAPER, shapes), (FLAT_BIN, flat)):
        assert list(built) == IDS
        for shape in built.values():
            shape.check_fits(container)
            assert any(o.footprint[0] <= container.nx and o.footprint[1] <= container.ny
                       for o in shape.orientations)


def test_shapes_carry_metadata_and_volume(paper_shapes: dict[str, ObjectShape]) -> None:
    shapes = paper_shapes
    for entry in CATALOG:
        shape = shapes[entry.name]
        assert shape.volume == pytest.approx(entry.mesh.volume, rel=1e-12)
        assert shape.metadata["category"] == entry.category
        assert shape.metadata["density"] == entry.density
        assert shape.metadata["mass"] == pytest.approx(entry.mass)
        assert tuple(shape.metadata["color_rgb"]) == entry.color_rgb
        assert len(shape.orientations) == 4


def test_selected_names_and_order() -> None:
    shapes = builtin_shapes(PAPER, names=["mug", "soda_can"])
    assert list(shapes) == ["mug", "soda_can"]
    assert list(builtin_shapes(PAPER, names="apple")) == ["apple"]
    one_yaw = builtin_shapes(PAPER, yaws=(0.0,), names=["book"])
    assert len(one_yaw["book"].orientations) == 1


def test_unknown_name_lists_the_available_ones() -> None:
    with pytest.raises(UnknownNameError) as info:
        builtin_shapes(PAPER, names=["mug", "flux_capacitor"])
    assert info.value.name == "flux_capacitor"
    assert "soda_can" in info.value.available
    assert "flux_capacitor" in str(info.value) and "mug" in str(info.value)
    with pytest.raises(InvalidInputError):
        builtin_shapes(PAPER, names=[3])  # type: ignore[list-item]
