"""Convex decomposition (plane splitting, CoACD in a child process) and its quality measures."""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from objectlib.cache import ObjectCache
from objectlib.decompose import (
    RETRY_MARGIN,
    DecompositionError,
    DecompositionParams,
    DecompositionWarning,
    decompose,
)
from objectlib.hulls import convex_hull, merge_hulls, reduced_hull
from objectlib.layouts import discover
from objectlib.pipeline import import_entries
from objectlib.planes import split_pieces
from objectlib.quality import heightmap_agreement, hull_volume_ratio, outside_distance
from objectlib.records import ImportOptions
from planner.catalog import builtin_catalog
from planner.container import ContainerSpec
from planner.errors import InvalidInputError, PlannerError
from planner.meshgen import TriangleMesh, box, extrude
from planner.rasterize import shape_from_mesh

YCB = Path("/work/shared/objects/ycb")
CONTAINER = ContainerSpec()
TOLERANCE = DecompositionParams().volume_tolerance

THIN_WALLED = ("024_bowl", "029_plate")
"""YCB objects whose 256 hulls exceed the mesh volume by more than 15 % (bowl 1.42x, plate
1.39x: 0.9-1.0 mm walls); the thin-wall correction brings them within. At the 96-hull cap
eight more were over (mug, skillet lid, two clamps, three cups, lego brick); they retry
with up to ``retry_max_hulls`` (see benchmarks/RESULTS.md "Object import")."""

MAX_HULLS_ANY_OBJECT = DecompositionParams().retry_max_hulls
"""No object may need more hulls than this (simulation cost)."""


def _l_prism() -> TriangleMesh:
    """L-shaped prism, 10 x 10 cm with a 6 x 6 cm notch, 5 cm tall."""
    poly = np.array([(0, 0), (0.10, 0), (0.10, 0.04), (0.04, 0.04), (0.04, 0.10), (0, 0.10)])
    return extrude(poly, 0.05)


def _tube() -> TriangleMesh:
    """Pipe of 4 cm outer radius, 5 mm wall, 6 cm long (no single cut shrinks its hull)."""
    tm = trimesh.creation.annulus(r_min=0.035, r_max=0.04, height=0.06, sections=48)
    return TriangleMesh(np.asarray(tm.vertices), np.asarray(tm.faces))


def _agreement(mesh: TriangleMesh, hulls: tuple[TriangleMesh, ...], name: str) -> float:
    return heightmap_agreement(hulls, shape_from_mesh(mesh, name, CONTAINER), CONTAINER)


@pytest.fixture(scope="module")
def l_hulls() -> tuple[TriangleMesh, tuple[TriangleMesh, ...]]:
    mesh = _l_prism()
    return mesh, decompose(mesh)


@pytest.fixture(scope="module")
def mug_hulls() -> tuple[TriangleMesh, tuple[TriangleMesh, ...]]:
    mesh = next(e.mesh for e in builtin_catalog() if e.name == "mug")
    return mesh, decompose(mesh)


def test_box_is_one_hull() -> None:
    mesh = box(0.1, 0.06, 0.04)
    start = time.monotonic()
    hulls = decompose(mesh)
    assert time.monotonic() - start < 1.0  # convex short-circuit
    assert len(hulls) == 1
    assert hulls[0].volume == pytest.approx(mesh.volume, rel=1e-9)
    assert hulls[0].is_watertight()
    assert hull_volume_ratio(mesh, hulls) == pytest.approx(1.0, rel=1e-9)
    assert _agreement(mesh, hulls, "box") >= 0.95


def test_l_prism_splits(l_hulls) -> None:
    mesh, hulls = l_hulls
    assert convex_hull(mesh.vertices).volume > (1.0 + TOLERANCE) * mesh.volume
    assert len(hulls) >= 2
    assert all(h.is_watertight() and h.volume > 0 for h in hulls)
    assert 1.0 - 1e-6 <= hull_volume_ratio(mesh, hulls) <= 1.0 + TOLERANCE
    assert _agreement(mesh, hulls, "L") >= 0.95


def test_tube_needs_cross_cuts() -> None:
    mesh = _tube()
    hulls = decompose(mesh)
    ratio = hull_volume_ratio(mesh, hulls)
    assert convex_hull(mesh.vertices).volume > 4 * mesh.volume
    assert 4 <= len(hulls) <= DecompositionParams().max_hulls
    assert 1.0 - 1e-6 <= ratio <= 1.0 + TOLERANCE


def test_mug_ratio(mug_hulls) -> None:
    mesh, hulls = mug_hulls
    ratio = hull_volume_ratio(mesh, hulls)
    print(f"builtin mug: {len(hulls)} hulls, volume ratio {ratio:.3f}")
    assert len(hulls) <= DecompositionParams().max_hulls
    assert abs(ratio - 1.0) <= 0.15
    assert _agreement(mesh, hulls, "mug") >= 0.95


def test_pieces_tile_the_solid() -> None:
    mesh = _tube()
    parts = split_pieces(mesh, 0.05, 200, time.monotonic() + 60)
    volumes = [convex_hull(p).volume for p in parts]
    assert sum(volumes) >= mesh.volume * (1 - 1e-6)  # no gaps: the hulls cover the solid
    assert sum(volumes) <= mesh.volume * 1.05 or len(parts) + 3 > 200


def test_merge_hulls_budget_and_cap() -> None:
    left = box(0.05, 0.06, 0.04).vertices + [0.025, 0.0, 0.0]
    right = box(0.05, 0.06, 0.04).vertices - [0.025, 0.0, 0.0]
    far = box(0.02, 0.02, 0.02).vertices + [0.3, 0.0, 0.0]
    volume = 0.1 * 0.06 * 0.04 + 0.02**3
    merged = merge_hulls([left, right, far], 10, 1.01 * volume)
    assert len(merged) == 2  # the halves merge for free; the far box would add a lot
    assert len(merge_hulls([left, right, far], 1, 1.01 * volume)) == 1  # the cap forces it


def test_hulls_are_convex_and_outward() -> None:
    rng = np.random.default_rng(0)
    hull = convex_hull(rng.normal(size=(200, 3)))
    assert hull is not None and hull.is_watertight()
    signed = np.einsum("ij,ij->i", hull.vertices[hull.faces[:, 0]],
                       np.cross(hull.vertices[hull.faces[:, 1]], hull.vertices[hull.faces[:, 2]]))
    assert signed.sum() > 0  # outward: positive signed volume
    small = reduced_hull(rng.normal(size=(500, 3)), 16)
    assert small is not None and len(small.vertices) <= 16 and small.is_watertight()
    assert convex_hull(np.zeros((5, 3))) is None  # degenerate


def test_coacd_method_in_a_child_process() -> None:
    mesh = _l_prism()
    hulls = decompose(mesh, DecompositionParams(method="coacd"))
    assert 2 <= len(hulls) <= DecompositionParams().max_hulls
    assert abs(hull_volume_ratio(mesh, hulls) - 1.0) <= 0.15


def test_coacd_timeout_raises_quickly() -> None:
    start = time.monotonic()
    with pytest.raises(DecompositionError, match="timeout"):
        decompose(_l_prism(), DecompositionParams(method="coacd", timeout=0.01))
    assert time.monotonic() - start < 5.0
    assert issubclass(DecompositionError, PlannerError)


def test_planes_timeout_merges_what_it_has() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        hulls = decompose(_tube(), DecompositionParams(timeout=0.01))
    assert hulls and all(h.is_watertight() for h in hulls)
    assert any(issubclass(w.category, DecompositionWarning) and "timeout" in str(w.message)
               for w in caught)


def test_cap_warns_when_over_tolerance() -> None:
    mesh = _tube()
    with pytest.warns(DecompositionWarning, match="exceed the mesh volume"):
        hulls = decompose(mesh, DecompositionParams(max_hulls=2, retry_max_hulls=2,
                                                    thin_wall_shift=0.0))
    assert len(hulls) <= 2


def test_adaptive_budget_retries_only_objects_over_the_retry_tolerance() -> None:
    tube = _tube()
    with pytest.warns(DecompositionWarning, match="cap 4 hulls"):
        capped = decompose(tube, DecompositionParams(max_hulls=4, retry_max_hulls=4,
                                                     thin_wall_shift=0.0))
    assert hull_volume_ratio(tube, capped) > 1.15  # four hulls cannot follow the ring
    with warnings.catch_warnings():
        warnings.simplefilter("error", DecompositionWarning)  # the retry reaches the target
        hulls = decompose(tube, DecompositionParams(max_hulls=4, retry_max_hulls=48))
    assert 4 < len(hulls) <= 48
    assert 1.0 - 1e-6 <= hull_volume_ratio(tube, hulls) <= 1.15 - RETRY_MARGIN + 1e-9
    # Within the retry tolerance at the first cap: exactly the hulls made without a retry.
    mesh = _l_prism()
    plain = decompose(mesh, DecompositionParams(retry_max_hulls=1))
    adaptive = decompose(mesh, DecompositionParams(retry_max_hulls=1024))
    assert len(plain) == len(adaptive)
    for a, b in zip(plain, adaptive, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)


@pytest.mark.parametrize(("field", "value"), [
    ("method", "vhacd"), ("volume_tolerance", -0.1), ("volume_tolerance", 2.0),
    ("threshold", 0.0), ("threshold", 1.5), ("threshold", math.nan), ("threshold", "0.05"),
    ("max_hulls", 0), ("max_hulls", 2.5), ("max_hulls", True), ("max_hulls", 5000),
    ("preprocess_resolution", 5), ("resolution", 10), ("max_hull_vertices", 3),
    ("timeout", 0.0), ("timeout", -1.0), ("timeout", math.inf), ("seed", -1),
    ("retry_tolerance", -0.5), ("retry_tolerance", math.nan), ("retry_max_hulls", 0),
    ("retry_max_hulls", 2000), ("retry_max_hulls", 1.5),
])
def test_invalid_params(field: str, value: object) -> None:
    with pytest.raises(InvalidInputError, match=field):
        DecompositionParams(**{field: value})


def test_params_key_is_json_and_ignores_timeout() -> None:
    a, b = DecompositionParams(timeout=5.0), DecompositionParams(timeout=50.0)
    assert json.dumps(a.key(), sort_keys=True) == json.dumps(b.key(), sort_keys=True)
    assert a.key() != DecompositionParams(max_hulls=32).key()
    assert a.key() != DecompositionParams(method="coacd").key()
    assert a.key() != DecompositionParams(retry_max_hulls=384).key()
    assert a.key() != DecompositionParams(thin_wall_shift=0.002).key()
    no_retry = DecompositionParams(max_hulls=256, retry_tolerance=0.5, thin_wall_shift=0.0)
    # retry and correction off: neither setting is in the key
    assert no_retry.key() == DecompositionParams(max_hulls=256, thin_wall_shift=0.0).key()
    assert DecompositionParams(method="coacd", thin_wall_shift=0.002).key() == \
        DecompositionParams(method="coacd").key()


def test_bad_inputs() -> None:
    with pytest.raises(InvalidInputError):
        decompose("not a mesh")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError):
        decompose(box(0.1, 0.1, 0.1), params={"threshold": 0.05})  # type: ignore[arg-type]
    flat = TriangleMesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]]))
    with pytest.raises(InvalidInputError):
        decompose(flat)
    with pytest.raises(InvalidInputError):
        hull_volume_ratio(box(0.1, 0.1, 0.1), [])


def test_agreement_detects_wrong_frame() -> None:
    mesh = box(0.1, 0.06, 0.04)
    shape = shape_from_mesh(mesh, "box", CONTAINER)
    hulls = decompose(mesh)
    moved = np.eye(4)
    moved[2, 3] = 0.01  # lifted by 1 cm: heights disagree everywhere
    assert heightmap_agreement(hulls, shape, CONTAINER, transform=moved) == 0.0
    assert heightmap_agreement(hulls, shape, CONTAINER) == 1.0


@pytest.mark.slow
@pytest.mark.skipif(not (YCB / "manifest.json").exists(), reason="shared YCB meshes missing")
def test_ycb_hull_quality() -> None:
    """Every shared YCB object: hull volume within 15 % (the thin-walled ones after the
    correction, their hulls still covering the scanned wall) with at most
    ``retry_max_hulls`` hulls, planner heightmaps (rasterised from the hulls) within one z
    cell of the hulls on >= 95 % of the footprint cells. Uses the default cache (shared
    with the physics test)."""
    entries, _ = discover(YCB)
    summary = import_entries(entries, ImportOptions(), ObjectCache(), workers=2)
    assert not summary.skipped
    rows, failures = [], []
    for name, obj in summary.objects.items():
        ratio = hull_volume_ratio(obj.mesh, obj.hulls)
        agreement = heightmap_agreement(obj.hulls, obj.shape, CONTAINER)
        mesh_agreement = _agreement(obj.mesh, obj.hulls, name)
        rows.append(f"{name:28s} {len(obj.hulls):3d} {ratio:6.3f} {agreement:6.3f} "
                    f"{mesh_agreement:6.3f}")
        if abs(ratio - 1.0) > 0.15 or agreement < 0.95 or len(obj.hulls) > MAX_HULLS_ANY_OBJECT:
            failures.append(f"{name}: {len(obj.hulls)} hulls, ratio {ratio:.3f}, agreement "
                            f"{agreement:.3f}")
    for name in THIN_WALLED:  # pressed hulls still cover the scanned wall
        obj = summary.objects[name]
        points = obj.mesh.vertices[:: max(1, len(obj.mesh.vertices) // 4000)]
        outside = outside_distance(points, obj.hulls)
        if np.percentile(outside, 95) > 0.0005 or outside.max() > 0.0015:
            failures.append(f"{name}: mesh surface up to {outside.max() * 1000:.2f} mm outside "
                            f"its hulls (p95 {np.percentile(outside, 95) * 1000:.2f} mm)")
    print("\nname hulls volume-ratio agreement(hull shape) agreement(mesh shape)")
    print("\n".join(rows))
    assert not failures, "\n".join(failures)


def test_a_failed_retry_keeps_the_first_hulls(monkeypatch: pytest.MonkeyPatch) -> None:
    import objectlib.decompose as module

    tube, first_pass = _tube(), module._hulls
    calls = []

    def fails_on_retry(*args, **kwargs):
        calls.append(args[4])  # the hull cap of this pass
        if len(calls) > 1:
            raise DecompositionError("planes returned no part with a positive volume")
        return first_pass(*args, **kwargs)

    monkeypatch.setattr(module, "_hulls", fails_on_retry)
    with pytest.warns(DecompositionWarning, match="cap 4 hulls"):
        hulls = decompose(tube, DecompositionParams(max_hulls=4, retry_max_hulls=48,
                                                    thin_wall_shift=0.0))
    assert calls == [4, 48] and 0 < len(hulls) <= 4
