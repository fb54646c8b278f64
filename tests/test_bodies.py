"""Object bodies in MuJoCo: compiled mass and names, and real drop-on-floor physics."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import trimesh

from planner.catalog import builtin_catalog
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, box
from twin.bodies import BodyParams, add_object_body
from twin.hull_mass import hull_mass_properties
from twin.settle import check_warnings, drop_on_floor
from twin.world import floor_scene

DRIFT_TOL = 0.005  # [m]
TILT_TOL = math.radians(5.0)  # [rad]
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def convex_hull(mesh: TriangleMesh) -> TriangleMesh:
    """The convex hull of a mesh as a TriangleMesh."""
    hull = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).convex_hull
    return TriangleMesh(hull.vertices, hull.faces)


def flat_square(size: float = 0.05) -> TriangleMesh:
    """A zero-volume square in the z = 0 plane [m]."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float) * size
    return TriangleMesh(v, np.array([[0, 1, 2], [1, 3, 2]]))


def assert_rests(result, what: str) -> None:
    assert result.settled, f"{what} did not settle: {result}"
    assert result.position_drift < DRIFT_TOL, f"{what} drifted: {result}"
    assert result.tilt < TILT_TOL, f"{what} tilted: {result}"


def test_box_settles_and_has_exact_mass() -> None:
    hull = box(0.10, 0.06, 0.04)
    result = drop_on_floor([hull], 0.2)
    assert_rests(result, "box")
    assert result.time < 1.0

    spec = floor_scene()
    add_object_body(spec, "box", [hull], 0.2, None, [0, 0, 0.02], IDENTITY)
    model = spec.compile()
    assert model.body_mass[model.body("box").id] == pytest.approx(0.2, abs=1e-6)
    expected = 0.2 / 12 * np.array([0.06**2 + 0.04**2, 0.10**2 + 0.04**2, 0.10**2 + 0.06**2])
    got = np.sort(model.body_inertia[model.body("box").id])
    np.testing.assert_allclose(got, np.sort(expected), rtol=1e-6)


def test_explicit_com_moves_body_ipos_and_shifts_inertia() -> None:
    hull = box(0.10, 0.06, 0.04)
    com = np.array([0.01, 0.0, 0.015])
    props = hull_mass_properties([hull], 0.2, com)
    centred = hull_mass_properties([hull], 0.2, None)
    np.testing.assert_allclose(centred.com, [0, 0, 0.02], atol=1e-12)
    d = com - centred.com
    shifted = centred.inertia + 0.2 * (d @ d * np.eye(3) - np.outer(d, d))
    np.testing.assert_allclose(props.inertia, shifted, rtol=1e-9, atol=1e-15)

    spec = floor_scene()
    add_object_body(spec, "off", [hull], 0.2, com, [0, 0, 0.02], IDENTITY)
    model = spec.compile()
    np.testing.assert_allclose(model.body_ipos[model.body("off").id], com, atol=1e-9)
    assert model.body_mass[model.body("off").id] == pytest.approx(0.2, abs=1e-6)


def test_same_hulls_different_names_coexist() -> None:
    hull = box(0.05, 0.05, 0.05)
    spec = floor_scene()
    add_object_body(spec, "a", [hull], 0.1, None, [0, 0, 0.001], IDENTITY,
                    visual=hull, rgba=(1, 0, 0, 1))
    add_object_body(spec, "b", [hull], 0.1, None, [0.2, 0, 0.001], IDENTITY, visual=hull)
    model = spec.compile()
    data = mujoco.MjData(model)
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert {"a/hull0", "a/visual", "b/hull0", "b/visual"} <= names
    visual = model.geom("a/visual")
    assert (visual.contype[0], visual.conaffinity[0], visual.group[0]) == (0, 0, 2)
    collision = model.geom("a/hull0")
    assert (collision.contype[0], collision.conaffinity[0], collision.group[0]) == (1, 1, 3)
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert check_warnings(model, data) == []
    for name, x in (("a", 0.0), ("b", 0.2)):
        pos = data.xpos[model.body(name).id]
        np.testing.assert_allclose(pos, [x, 0, 0], atol=DRIFT_TOL)


def test_two_hull_l_shape_settles_upright() -> None:
    foot = box(0.12, 0.04, 0.04)  # x in [-0.06, 0.06]
    post = box(0.04, 0.04, 0.08).translated([0.04, 0.0, 0.04])  # stands on the foot's end
    result = drop_on_floor([foot, post], 0.3)
    assert_rests(result, "L shape")


def test_degenerate_hulls_are_dropped_and_flat_visual_compiles() -> None:
    spec = floor_scene()
    add_object_body(spec, "plate", [box(0.05, 0.05, 0.01), flat_square()], 0.05, None,
                    [0, 0, 0.01], IDENTITY, visual=flat_square())
    model = spec.compile()  # no "mesh volume is too small"
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert "plate/hull0" in names
    assert "plate/hull1" not in names
    assert model.body_mass[model.body("plate").id] == pytest.approx(0.05, abs=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hulls": []}, "at least one"),
        ({"hulls": [flat_square()]}, "no hull"),
        ({"mass": 0.0}, "mass"),
        ({"mass": -1.0}, "mass"),
        ({"mass": float("nan")}, "mass"),
        ({"com": [0.0, float("nan"), 0.0]}, "com"),
        ({"pos": [0.0, 0.0, float("inf")]}, "pos"),
        ({"quat": [0.0, 0.0, 0.0, 0.0]}, "quat"),
        ({"rgba": (1.0, 0.0, 0.0, 2.0)}, "rgba"),
    ],
)
def test_invalid_inputs_name_the_object(kwargs: dict, match: str) -> None:
    args = {"hulls": [box(0.05, 0.05, 0.05)], "mass": 0.1, "com": None,
            "pos": [0.0, 0.0, 0.1], "quat": IDENTITY, "rgba": (0.5, 0.5, 0.5, 1.0)}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=match) as info:
        add_object_body(floor_scene(), "widget", **args)
    assert "widget" in str(info.value)


def test_duplicate_name_and_bad_params_rejected() -> None:
    spec = floor_scene()
    add_object_body(spec, "dup", [box(0.05, 0.05, 0.05)], 0.1, None, [0, 0, 0.1], IDENTITY)
    with pytest.raises(InvalidInputError, match="dup"):
        add_object_body(spec, "dup", [box(0.05, 0.05, 0.05)], 0.1, None, [0, 0, 0.3], IDENTITY)
    with pytest.raises(InvalidInputError, match="condim"):
        BodyParams(condim=5)
    with pytest.raises(InvalidInputError, match="finite"):
        BodyParams(margin=float("nan"))
    with pytest.raises(InvalidInputError, match="max_time"):
        drop_on_floor([box(0.05, 0.05, 0.05)], 0.1, max_time=0.0)


def test_soda_can_hull_settles() -> None:
    can = next(e for e in builtin_catalog() if e.name == "soda_can")
    result = drop_on_floor([convex_hull(can.mesh)], can.mass)
    assert_rests(result, "soda_can")


def test_tall_box_released_tilted_falls_over() -> None:
    """A 3x3x20 cm box released at 30 deg is past its tipping angle (8.5 deg): it must fall."""
    half = math.radians(30.0) / 2
    result = drop_on_floor([box(0.03, 0.03, 0.20)], 0.1,
                           quat=(math.cos(half), math.sin(half), 0.0, 0.0))
    assert result.tilt > math.radians(60.0)
    assert result.position_drift > DRIFT_TOL


def test_check_warnings_clean_run_and_blow_up() -> None:
    spec = floor_scene()
    add_object_body(spec, "cube", [box(0.05, 0.05, 0.05)], 0.1, None, [0, 0, 0.01], IDENTITY)
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(250):
        mujoco.mj_step(model, data)
    assert check_warnings(model, data) == []
    data.qvel[:] = 1e10
    mujoco.mj_step(model, data)
    messages = check_warnings(model, data)
    assert messages
    assert any("BADQ" in m for m in messages)


def _convex_entries() -> list:
    """Catalogue entries whose volume is within 10% of their convex hull's."""
    entries = []
    for entry in builtin_catalog():
        hull = convex_hull(entry.mesh)
        if entry.mesh.volume >= 0.9 * hull.volume:
            entries.append(pytest.param(entry, hull, id=entry.name))
    return entries


@pytest.mark.parametrize(("entry", "hull"), _convex_entries())
def test_convex_catalogue_entries_settle(entry, hull: TriangleMesh) -> None:
    result = drop_on_floor([hull], entry.mass)
    assert_rests(result, entry.name)
