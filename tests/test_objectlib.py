"""Tests of the object library: layouts, units, repair, pose, suction, cache, bad input, CLI."""

from __future__ import annotations

import argparse
import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from rich.console import Console

from objectlib.cache import ObjectCache
from objectlib.layouts import discover
from objectlib.pipeline import builtin_entries, import_entries, import_folder
from objectlib.pose import choose_pose
from objectlib.records import ImportOptions, ImportSummary
from planner.catalog import builtin_catalog, builtin_shapes
from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, extrude
from sdfpack.objects_cli import add_objects_arguments, run_objects

SHARED = Path("/work/shared/objects")
YCB = SHARED / "ycb"
FAST = ImportOptions(decompose=False)


def _box(path: Path, size=(0.1, 0.06, 0.03), transform: np.ndarray | None = None,
         scale: float = 1.0) -> Path:
    mesh = trimesh.creation.box(extents=np.asarray(size) * scale)
    if transform is not None:
        mesh.apply_transform(transform)
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


def _import(folder: Path, cache: Path, options: ImportOptions = FAST) -> ImportSummary:
    return import_folder(folder, options, ObjectCache(cache))


def _reasons(summary: ImportSummary) -> dict[str, str]:
    return {s.name: s.message() for s in summary.skipped}


# ----------------------------------------------------------------------------- layouts


def test_flat_folder_of_every_format(tmp_path: Path) -> None:
    for name in ("a.obj", "b.stl", "c.ply", "d.glb"):
        _box(tmp_path / "in" / name)
    (tmp_path / "in" / "readme.txt").write_text("not a mesh")
    summary = _import(tmp_path / "in", tmp_path / "cache")
    assert list(summary.objects) == ["a", "b", "c", "d"]
    assert summary.skipped == ()
    for obj in summary.objects.values():
        assert obj.volume == pytest.approx(0.1 * 0.06 * 0.03, rel=1e-6)


def test_ycb_nested_layouts(tmp_path: Path) -> None:
    _box(tmp_path / "in" / "001_thing" / "google_16k" / "textured.obj")
    _box(tmp_path / "in" / "002_other" / "textured.obj")
    entries, skipped = discover(tmp_path / "in")
    assert [e.name for e in entries] == ["001_thing", "002_other"] and skipped == []
    assert list(_import(tmp_path / "in", tmp_path / "cache").objects) == ["001_thing",
                                                                            "002_other"]


def test_gso_layout_uses_collision_parts(tmp_path: Path) -> None:
    root = tmp_path / "in" / "toy"
    _box(root / "model.obj", (0.1, 0.06, 0.03))
    for i, dx in enumerate((-0.025, 0.025)):
        shift = trimesh.transformations.translation_matrix([dx, 0.0, 0.0])
        _box(root / "collision" / f"part{i}.obj", (0.05, 0.06, 0.03), shift)
    obj = _import(tmp_path / "in", tmp_path / "cache").objects["toy"]
    assert len(obj.hulls) == 2
    assert sum(h.volume for h in obj.hulls) == pytest.approx(obj.volume, rel=1e-3)
    assert min(h.vertices[:, 2].min() for h in obj.hulls) == pytest.approx(0.0, abs=1e-9)


def test_folder_of_sets_with_their_own_manifests(tmp_path: Path) -> None:
    for sub in ("set_a", "set_b"):
        _box(tmp_path / "in" / sub / "crate.obj")
        records = [{"name": f"{sub}_crate", "file": "crate.obj"}]
        (tmp_path / "in" / sub / "manifest.json").write_text(json.dumps(records))
    _box(tmp_path / "in" / "loose.obj")
    entries, skipped = discover(tmp_path / "in")
    assert sorted(e.name for e in entries) == ["loose", "set_a_crate", "set_b_crate"]
    assert skipped == []


def test_manifest_fields_scale_mass_upright(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    _box(folder / "cm_box.obj", (10.0, 6.0, 3.0))
    _box(folder / "stand.obj", (0.1, 0.06, 0.03))
    quarter = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]  # 90 deg about x
    records = [{"name": "cm_box", "file": "cm_box.obj", "scale": 0.01, "mass": 0.3,
                "color_rgb": [1, 0, 0], "licence": "CC0"},
               {"name": "stand", "file": "stand.obj", "upright": quarter}]
    (folder / "manifest.json").write_text(json.dumps(records))
    summary = _import(folder, tmp_path / "cache")
    box, stand = summary.objects["cm_box"], summary.objects["stand"]
    assert box.scale == 0.01 and box.mass == pytest.approx(0.3)
    assert box.density == pytest.approx(0.3 / 1.8e-4)
    assert box.color_rgb == (1.0, 0.0, 0.0) and box.shape.metadata["licence"] == "CC0"
    assert np.allclose(stand.mesh.extents, [0.1, 0.03, 0.06], atol=1e-9)


# ----------------------------------------------------------------------------- units


def test_mm_mesh_rescaled_under_auto_and_rejected_under_m(tmp_path: Path) -> None:
    _box(tmp_path / "in" / "mm_box.obj", (0.1, 0.06, 0.03), scale=1000.0)
    _box(tmp_path / "in" / "ok.obj")
    auto = _import(tmp_path / "in", tmp_path / "c1")
    obj = auto.objects["mm_box"]
    assert obj.scale == 0.001
    assert np.allclose(sorted(obj.mesh.extents), [0.03, 0.06, 0.1], atol=1e-9)
    assert any("read as mm" in w for w in obj.warnings)
    strict = _import(tmp_path / "in", tmp_path / "c2", ImportOptions(decompose=False, scale="m"))
    assert "ok" in strict.objects and "mm_box" not in strict.objects
    reason = _reasons(strict)["mm_box"]
    assert "mm_box.obj" in reason and "--scale m" in reason and "mm" in reason


# ----------------------------------------------------------------------------- repair, pose


def test_repair_duplicated_vertices_and_flipped_faces(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(0.08, 0.05, 0.04))
    tri = box.vertices[box.faces]
    faces = np.arange(len(tri) * 3).reshape(-1, 3)
    faces[::3] = faces[::3, ::-1]  # a third of the faces wound inward
    soup = trimesh.Trimesh(tri.reshape(-1, 3), faces, process=False)
    (tmp_path / "in").mkdir()
    soup.export(tmp_path / "in" / "soup.obj")
    obj = _import(tmp_path / "in", tmp_path / "cache").objects["soup"]
    assert obj.mesh.is_watertight()
    assert len(obj.mesh.vertices) == 8
    assert obj.volume == pytest.approx(0.08 * 0.05 * 0.04, rel=1e-6)
    assert any("re-oriented" in w for w in obj.warnings)


def test_open_mesh_is_voxel_closed_or_rejected(tmp_path: Path) -> None:
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.08, sections=32)
    top = cyl.face_normals[:, 2] > 0.9
    cyl.update_faces(~top)
    (tmp_path / "in").mkdir()
    cyl.export(tmp_path / "in" / "open_cup.obj")
    closed = _import(tmp_path / "in", tmp_path / "c1").objects["open_cup"]
    assert any("voxel-closed" in w for w in closed.warnings)
    assert 0.05 * math.pi * 0.04**2 * 0.08 < closed.volume < math.pi * 0.04**2 * 0.08
    assert np.allclose(closed.mesh.extents, [0.08, 0.08, 0.08], atol=0.005)
    rejected = _import(tmp_path / "in", tmp_path / "c2",
                       ImportOptions(decompose=False, voxel_close=False))
    assert "not watertight" in _reasons(rejected)["open_cup"]


def test_tilted_box_comes_to_rest_flat_with_suction_on_top(tmp_path: Path) -> None:
    tilt = trimesh.transformations.euler_matrix(0.5, 0.3, 0.2)
    _box(tmp_path / "in" / "tilted.obj", (0.1, 0.06, 0.03), tilt)
    obj = _import(tmp_path / "in", tmp_path / "cache").objects["tilted"]
    assert np.allclose(obj.mesh.extents, [0.1, 0.06, 0.03], atol=1e-6) or \
        np.allclose(obj.mesh.extents, [0.06, 0.1, 0.03], atol=1e-6)
    assert obj.mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-9)
    assert obj.suction_point[2] == pytest.approx(0.03, abs=1e-6)
    assert np.hypot(*(obj.suction_point[:2] - obj.com[:2])) < 0.006
    assert np.allclose(obj.approach, [0, 0, -1])
    raw = trimesh.load(tmp_path / "in" / "tilted.obj", force="mesh").vertices
    moved = raw @ obj.transform[:3, :3].T + obj.transform[:3, 3]
    assert np.allclose(moved.min(axis=0)[2], 0.0, atol=1e-9)


def _catalog_mesh_file(path: Path, name: str, rotation: np.ndarray) -> Path:
    """Writes a built-in catalogue mesh, turned by ``rotation``, as an OBJ file."""
    mesh = next(e.mesh for e in builtin_catalog() if e.name == name)
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(mesh.vertices @ rotation.T, mesh.faces).export(path)
    return path


_FLIP_X = np.diag([1.0, -1.0, -1.0])
_QUARTER_X = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def test_open_vessels_rest_opening_up(tmp_path: Path) -> None:
    for name in ("bowl", "mug"):
        _catalog_mesh_file(tmp_path / "in" / f"{name}.obj", name, _FLIP_X)  # upside down
    summary = _import(tmp_path / "in", tmp_path / "cache")
    for name in ("bowl", "mug"):
        obj = summary.objects[name]
        height = obj.mesh.extents[2]
        assert obj.com[2] < 0.45 * height, name  # opening up: the mass is low
        assert obj.suction_point[2] < 0.3 * height, name  # the cup reaches the inner bottom


def test_a_cup_too_narrow_for_the_suction_cup_rests_upside_down() -> None:
    """The espresso cup's floor (42 mm inside) leaves the 21 mm cup no room to come down:
    only its flat bottom can be picked, so it rests on its rim; the wider mug stays up.
    Both are fed opening up (the catalogue keeps the espresso cup upside down already)."""
    options = ImportOptions()
    for name, upside_down in (("espresso_cup", True), ("mug", False)):
        mesh = next(e.mesh for e in builtin_catalog() if e.name == name)
        if name == "espresso_cup":
            mesh = TriangleMesh(mesh.vertices @ _FLIP_X.T, mesh.faces)
        pose = choose_pose(mesh, options.container, None, options.suction_radius,
                           options.tool_radius, name)
        height = pose.mesh.extents[2]
        assert (pose.mesh.centroid[2] > 0.5 * height) == upside_down, name  # base on top
        assert (pose.suction_point[2] > 0.9 * height) == upside_down, name
        assert not any("suction" in w for w in pose.warnings), pose.warnings


@pytest.mark.skipif(not YCB.is_dir(), reason="../shared/objects/ycb is not here")
def test_a_flat_spot_on_a_side_the_object_rolls_off_does_not_win() -> None:
    """The YCB peach's only flat top spot is on a side whose centre of mass sinks when
    tilted: it rests on its base instead (no flat spot, a warning)."""
    peach = trimesh.load(YCB / "015_peach.obj", force="mesh")
    pose = choose_pose(TriangleMesh(peach.vertices, peach.faces), ContainerSpec(), None,
                       0.01, 0.021, "peach")
    assert pose.tilt_rise > 0
    assert any("no reachable flat" in w for w in pose.warnings)


def test_lying_can_stands_up_and_balls_roll(tmp_path: Path) -> None:
    _catalog_mesh_file(tmp_path / "in" / "can.obj", "soda_can", _QUARTER_X)  # on its side
    _catalog_mesh_file(tmp_path / "in" / "ball.obj", "tennis_ball", np.eye(3))
    _box(tmp_path / "in" / "crate.obj")
    summary = _import(tmp_path / "in", tmp_path / "cache")
    can, ball, crate = (summary.objects[n] for n in ("can", "ball", "crate"))
    can_mesh = next(e.mesh for e in builtin_catalog() if e.name == "soda_can")
    assert can.mesh.extents[2] == pytest.approx(can_mesh.extents[2], abs=1e-6)
    assert can.suction_point[2] == pytest.approx(can.mesh.extents[2], abs=0.003)
    assert ball.shape.metadata["rolls"] and any("rolls" in w for w in ball.warnings)
    assert not can.shape.metadata["rolls"] and not crate.shape.metadata["rolls"]
    assert crate.shape.metadata["tilt_rise_mm"] > 2.0


def _imported_ell(tmp_path: Path):
    """An L-shaped prism (not convex) written as OBJ and imported with hulls."""
    ell = extrude(np.array([[0, 0], [0.1, 0], [0.1, 0.03], [0.03, 0.03], [0.03, 0.08],
                            [0, 0.08]]), 0.04)
    (tmp_path / "in").mkdir()
    trimesh.Trimesh(ell.vertices, ell.faces).export(tmp_path / "in" / "ell.obj")
    return _import(tmp_path / "in", tmp_path / "cache", ImportOptions()).objects["ell"]


def test_planner_shape_is_rasterised_from_the_hulls(tmp_path: Path) -> None:
    from objectlib.quality import heightmap_agreement

    obj = _imported_ell(tmp_path)
    container = ContainerSpec()
    assert heightmap_agreement(obj.hulls, obj.shape, container) == 1.0
    assert obj.shape.volume == pytest.approx(obj.volume)
    assert obj.shape.metadata["hulls"] == len(obj.hulls)
    assert obj.shape.metadata["hull_volume_ratio"] <= 1.1 + 1e-9
    roomy = obj.planner_shape(container, clearance=0.004)
    assert roomy.orientations[0].voxel_count >= obj.shape.orientations[0].voxel_count
    o = obj.shape.orientations[0]
    x, y = obj.com[:2] + np.asarray(o.origin[:2])
    assert o.com_xy == pytest.approx((x, y))  # the mesh's centre of mass, not the hulls'


# ----------------------------------------------------------------------------- cache


def test_cache_hit_on_second_import_and_key_changes(tmp_path: Path) -> None:
    for name in ("a", "b"):
        _box(tmp_path / "in" / f"{name}.obj")
    first = _import(tmp_path / "in", tmp_path / "cache")
    second = _import(tmp_path / "in", tmp_path / "cache")
    assert (first.processed, second.processed, second.cache_hits) == (2, 0, 2)
    assert second.objects["a"].mass == pytest.approx(first.objects["a"].mass)
    dense = _import(tmp_path / "in", tmp_path / "cache", ImportOptions(decompose=False,
                                                                       density=1000.0))
    assert dense.processed == 2 and dense.keys["a"] != first.keys["a"]
    assert dense.objects["a"].mass == pytest.approx(1000.0 * first.objects["a"].volume)
    budget = _import(tmp_path / "in", tmp_path / "cache", ImportOptions(decompose=False,
                                                                        face_budget=100))
    assert budget.processed == 2


# ----------------------------------------------------------------------------- bad input


def test_bad_inputs_are_named_and_others_import(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    _box(folder / "good.obj")
    (folder / "empty.obj").write_text("")
    (folder / "garbage.stl").write_bytes(b"\x00\x01 definitely not a mesh")
    (folder / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\n"
                                    "f 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    (folder / "flat.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n")
    _box(folder / "huge.obj", (0.9, 0.8, 0.7))
    summary = _import(folder, tmp_path / "cache")
    assert list(summary.objects) == ["good"]
    reasons = _reasons(summary)
    assert set(reasons) == {"empty", "garbage", "nan", "flat", "huge"}
    for name, reason in reasons.items():
        assert name in reason
    assert "empty" in reasons["empty"] and "not finite" in reasons["nan"]
    assert "zero volume" in reasons["flat"] and "does not fit" in reasons["huge"]
    assert len(list((tmp_path / "cache").glob("??/*/meta.json"))) == 1


def test_bad_manifest_records_are_skipped(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    _box(folder / "good.obj")
    records = [{"name": "good", "file": "good.obj"}, {"name": "ghost", "file": "ghost.obj"},
               {"name": "heavy", "file": "good.obj", "mass": "heavy"},
               {"name": 3, "file": "good.obj"}, "not a record",
               {"name": "tilt", "file": "good.obj", "upright": [1, 2]}]
    (folder / "manifest.json").write_text(json.dumps(records))
    summary = _import(folder, tmp_path / "cache")
    assert list(summary.objects) == ["good"]
    reasons = _reasons(summary)
    assert "ghost.obj" in reasons["ghost"] and "does not exist" in reasons["ghost"]
    assert "'mass'" in reasons["heavy"] and "manifest.json" in reasons["heavy"]
    assert "'name'" in reasons["record 3"] and "record 4" in reasons
    assert "'upright'" in reasons["tilt"]


# ----------------------------------------------------------------------------- builtin, CoACD


def test_builtin_objects_go_through_the_pipeline(tmp_path: Path) -> None:
    entries = builtin_entries()[:3]
    summary = import_entries(entries, FAST, ObjectCache(tmp_path))
    direct = builtin_shapes(ContainerSpec(), names=[e.name for e in entries])
    for entry in entries:
        obj = summary.objects[entry.name]
        assert obj.source == "builtin"
        assert obj.shape.orientations[0].voxel_count == \
            direct[entry.name].orientations[0].voxel_count
        assert obj.mass == pytest.approx(direct[entry.name].metadata["mass"], rel=1e-6)


def test_hulls_of_a_non_convex_object(tmp_path: Path) -> None:
    obj = _imported_ell(tmp_path)
    assert len(obj.hulls) >= 2
    assert sum(h.volume for h in obj.hulls) == pytest.approx(obj.volume, rel=0.15)


# ----------------------------------------------------------------------------- CLI


def _cli(argv: list[str]) -> tuple[int, str]:
    parser = argparse.ArgumentParser()
    add_objects_arguments(parser)
    out = io.StringIO()
    code = run_objects(parser.parse_args(argv), Console(file=out, width=200))
    return code, out.getvalue()


def test_cli_import_list_show(tmp_path: Path) -> None:
    _box(tmp_path / "in" / "crate.obj")
    (tmp_path / "in" / "broken.obj").write_text("")
    cache = ["--cache", str(tmp_path / "cache")]
    code, text = _cli(["import", str(tmp_path / "in"), "--no-hulls", "--workers", "1", *cache])
    assert code == 0 and "imported 1 objects" in text and "broken.obj" in text
    code, text = _cli(["list", *cache])
    assert code == 0 and "crate" in text
    png = tmp_path / "crate.png"
    code, _ = _cli(["show", "crate", "-o", str(png), *cache])
    assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_cli_decomposer_options(tmp_path: Path) -> None:
    _box(tmp_path / "in" / "crate.obj")
    cache = ["--cache", str(tmp_path / "cache")]
    code, text = _cli(["import", str(tmp_path / "in"), "--decomposer", "coacd",
                       "--max-hulls", "8", "--workers", "1", *cache])
    assert code == 0 and "imported 1 objects" in text
    with pytest.raises(InvalidInputError, match="max_hulls"):
        _cli(["import", str(tmp_path / "in"), "--max-hulls", "0", *cache])
    with pytest.raises(InvalidInputError, match="tool_radius"):
        ImportOptions(tool_radius=0.5)


# ----------------------------------------------------------------------------- shared YCB set


@pytest.mark.slow
def test_shared_ycb_set_cold_then_warm(tmp_path: Path) -> None:
    if not (YCB / "manifest.json").is_file():
        pytest.skip(f"shared YCB objects not found at {YCB}")
    entries, _ = discover(SHARED)  # the folder of sets: ycb/ has its own manifest
    start = time.perf_counter()
    cold = import_entries(entries, ImportOptions(), ObjectCache(tmp_path), workers=2)
    cold_s = time.perf_counter() - start
    start = time.perf_counter()
    warm = import_entries(entries, ImportOptions(), ObjectCache(tmp_path), workers=2)
    warm_s = time.perf_counter() - start
    print(f"\nYCB {len(entries)} objects: cold {cold_s:.1f} s, warm {warm_s:.2f} s, "
          f"skipped {[s.message() for s in cold.skipped]}")
    assert warm.cache_hits == len(cold.objects) and warm.processed == len(cold.skipped)
    assert len(cold.objects) >= 0.9 * len(entries)
    assert warm_s < 10  # cold goal is < 300 s on 2 idle cores; not asserted (load-dependent)


def test_mixed_sets_give_sequences_of_object_names(tmp_path: Path) -> None:
    from planner.sequences import generate_sequences, load_sequences, save_sequences
    from sdfpack.objects import load_object_set

    _box(tmp_path / "in" / "my_crate.obj")
    loaded = load_object_set(f"builtin,{tmp_path / 'in'}", ContainerSpec(),
                             cache=ObjectCache(tmp_path / "cache"))
    assert loaded.objects["my_crate"].source.endswith("my_crate.obj")
    assert all(o.source == "builtin" for n, o in loaded.objects.items() if n != "my_crate")
    seqs = generate_sequences(list(loaded.shapes), cases=3, length=40, seed=1)
    save_sequences(seqs, tmp_path / "seq.json")
    names = {n for s in load_sequences(tmp_path / "seq.json").sequences for n in s}
    assert names <= set(loaded.shapes) and "my_crate" in json.loads(
        (tmp_path / "seq.json").read_text())["objects"]


def test_a_max_hulls_given_on_the_command_line_is_a_hard_cap() -> None:
    from objectlib.decompose import DecompositionParams
    from sdfpack.objects_cli import _decomposition

    assert _decomposition("planes", None) == DecompositionParams()  # adaptive default
    capped = _decomposition("planes", 32)
    assert capped.max_hulls == capped.retry_max_hulls == 32
    assert capped.key() == DecompositionParams(max_hulls=32, retry_max_hulls=1).key()
