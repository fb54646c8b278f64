"""Resting poses besides the upright one (planner.rests) and the method that uses them,
``sdf_poses``: shapes, placements, the packer, the CLI and physics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from planner.container import ContainerSpec
from planner.episode import run_episode
from planner.meshgen import TriangleMesh
from planner.packer import Packer, PackerConfig
from planner.placement import make_placement
from planner.rasterize import shape_from_mesh
from planner.rests import (
    MIN_RISE,
    MIN_TIP_ANGLE,
    QUARTER_TURNS,
    REST_MARGIN,
    UPRIGHT,
    quaternion_matrix,
    resting_poses,
    support_margin,
    tilt_rise,
    tipping_angle,
)
from sdfpack.cli import main
from twin.runlog import read_run

CONTAINER = ContainerSpec(0.16, 0.16, 0.12)


def _mesh(solid: trimesh.Trimesh) -> TriangleMesh:
    return TriangleMesh(np.asarray(solid.vertices), np.asarray(solid.faces))


def _box(x: float, y: float, z: float) -> TriangleMesh:
    return _mesh(trimesh.creation.box(extents=(x, y, z)))


def test_a_book_does_not_stand_on_its_edge_a_brick_lies_on_its_side() -> None:
    """A pose must withstand a support sloping by MIN_TIP_ANGLE: a 24 x 17 x 3.2 cm book on
    its long edge tips at atan(1.6 / 8.5) = 10.7 deg (its margin 1.6 cm passes REST_MARGIN),
    a 20 x 6 x 10 cm brick laid on its 20 x 10 cm side at atan(5 / 3) = 59 deg."""
    book = _box(0.24, 0.17, 0.032)  # lying flat, as the object library stands it
    on_edge = QUARTER_TURNS[0]  # the 24 x 3.2 cm edge down, 17 cm tall
    assert support_margin(book, on_edge) >= REST_MARGIN
    assert math.degrees(tipping_angle(book, on_edge)) == pytest.approx(
        math.degrees(math.atan2(0.016, 0.085)), abs=0.1)
    assert resting_poses(book, CONTAINER.cell_z) == (UPRIGHT,)
    brick = _box(0.20, 0.06, 0.10)  # standing on its 20 x 6 cm face
    side = QUARTER_TURNS[0]  # on its 20 x 10 cm side, 6 cm tall
    assert math.degrees(tipping_angle(brick, side)) == pytest.approx(
        math.degrees(math.atan2(0.05, 0.03)), abs=0.1)
    assert tipping_angle(brick, side) >= MIN_TIP_ANGLE
    assert side in resting_poses(brick, CONTAINER.cell_z)


def test_boxes_lie_on_their_sides_cans_balls_cubes_and_plates_do_not() -> None:
    poses = resting_poses(_box(0.10, 0.05, 0.03), CONTAINER.cell_z)
    assert poses == (UPRIGHT, QUARTER_TURNS[0], QUARTER_TURNS[2])  # -x and -y: the same
    heights = [np.ptp((_box(0.10, 0.05, 0.03).vertices @ quaternion_matrix(q).T)[:, 2])
               for q in poses]
    np.testing.assert_allclose(heights, [0.03, 0.05, 0.10])
    assert resting_poses(_box(0.05, 0.05, 0.05), CONTAINER.cell_z) == (UPRIGHT,)
    # a can on its flank: the bottom 1 cm of a 3 cm radius is a 4.5 cm wide strip that holds
    # it, but it rolls (tilted, it does not rise back)
    can = _mesh(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32))
    assert support_margin(can, QUARTER_TURNS[0]) >= REST_MARGIN
    assert resting_poses(can, CONTAINER.cell_z) == (UPRIGHT,)
    ball = _mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.04))
    assert resting_poses(ball, CONTAINER.cell_z) == (UPRIGHT,)  # turned, the same block
    # a plate on edge: its bottom layer is a strip 1 cm wide, the centre 5 mm inside it
    plate = _mesh(trimesh.creation.cylinder(radius=0.05, height=0.01, sections=32))
    assert support_margin(plate, QUARTER_TURNS[0]) < REST_MARGIN
    assert resting_poses(plate, CONTAINER.cell_z) == (UPRIGHT,)
    # a square-section box has one side pose: all four quarter turns give the same block
    assert len(resting_poses(_box(0.04, 0.04, 0.10), CONTAINER.cell_z)) == 2


def test_a_cone_rests_on_its_base_not_on_its_tip_or_flank() -> None:
    """An upright cone's quarter turns rest on a line of the flank and the rim: the bottom
    layer is a thin sliver the centre of mass lies outside of."""
    cone = _mesh(trimesh.creation.cone(radius=0.04, height=0.10, sections=32))
    assert all(support_margin(cone, q) < REST_MARGIN for q in QUARTER_TURNS)
    assert resting_poses(cone, CONTAINER.cell_z) == (UPRIGHT,)


def test_a_tapered_cup_on_its_side_tips_over_a_can_rolls_a_box_falls_back() -> None:
    """A tumbler (4 cm radius at the rim, 2.5 cm at the foot) laid on its side has a broad
    bottom strip, but tilted it sinks by millimetres: it rolls onto its flank and away. A
    can is neutral there (it rolls when pushed); a box rises (it falls back)."""
    angles = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
    rings = [np.column_stack([r * np.cos(angles), r * np.sin(angles), np.full(48, z)])
             for r, z in ((0.025, 0.0), (0.04, 0.10))]
    hull = trimesh.convex.convex_hull(np.concatenate(rings))
    vertices, faces = trimesh.remesh.subdivide_to_size(hull.vertices, hull.faces, 0.005)
    tumbler = TriangleMesh(np.asarray(vertices), np.asarray(faces))
    assert support_margin(tumbler, QUARTER_TURNS[0]) >= REST_MARGIN  # the strip holds it
    assert tilt_rise(tumbler, QUARTER_TURNS[0]) < -MIN_RISE  # but it tips out of the pose
    assert resting_poses(tumbler, CONTAINER.cell_z) == (UPRIGHT,)
    can = _mesh(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32))
    assert abs(tilt_rise(can, QUARTER_TURNS[0])) < MIN_RISE
    assert tilt_rise(_box(0.10, 0.05, 0.03), QUARTER_TURNS[0]) > 0.002 > MIN_RISE


def test_the_bottom_layer_is_the_stability_tests() -> None:
    from planner.feasibility import StabilityParams
    from planner.rests import BOTTOM_LAYER

    assert StabilityParams().bottom_layer == BOTTOM_LAYER


def test_a_lying_placement_poses_the_mesh_on_its_footprint() -> None:
    """The pose a placement names puts the mesh exactly into the footprint block and the
    height the planner rasterised, for every orientation of every pose."""
    mesh = _box(0.10, 0.05, 0.03)
    shape = shape_from_mesh(mesh, "box", CONTAINER, rests=resting_poses(mesh, 0.002))
    assert len(shape.orientations) == 12 and sum(o.upright for o in shape.orientations) == 4
    for index, oriented in enumerate(shape.orientations):
        placement = make_placement(shape, CONTAINER, 0, index, 3, 2, 0.04, 0.0)
        assert placement.rest == oriented.rest
        v = mesh.vertices @ placement.rotation.T + placement.position
        cell = CONTAINER.cell_xy
        w, d = oriented.footprint
        assert v[:, 0].min() >= 3 * cell - 1e-9 and v[:, 0].max() <= (3 + w) * cell + 1e-9
        assert v[:, 1].min() >= 2 * cell - 1e-9 and v[:, 1].max() <= (2 + d) * cell + 1e-9
        np.testing.assert_allclose([v[:, 2].min(), v[:, 2].max()],
                                   [0.04, 0.04 + oriented.height], atol=1e-9)
        q = np.asarray(placement.quaternion)
        assert math.isclose(float(q @ q), 1.0)
        assert ("rest" in placement.to_dict()) == (not oriented.upright)


def test_a_lying_placement_pays_the_turn_cost() -> None:
    """On an empty floor a tall box scores lower lying (the TSDF is smallest near the
    floor): without the turn cost it lies, with it it stands, and only the lying
    orientations' score maps carry the "turn" term, of the cost the method names."""
    from planner.heuristics import TURNING

    mesh = _box(0.05, 0.03, 0.10)
    shape = shape_from_mesh(mesh, "tall", CONTAINER, rests=resting_poses(mesh, 0.002))
    floor = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)

    def propose(method: str):
        return Packer(CONTAINER, PackerConfig(method=method, keep_maps=True)).propose(
            floor, [shape])

    free, costed = propose("sdf_poses_free"), propose("sdf_poses")
    assert free.chosen.rest != UPRIGHT and costed.chosen.rest == UPRIGHT
    assert TURNING["sdf_poses"].cost > costed.chosen.cost - free.chosen.cost > 0
    for proposal, cost in ((free, 0.0), (costed, TURNING["sdf_poses"].cost)):
        for score_map in proposal.score_maps:
            upright = shape.orientations[score_map.yaw_index].upright
            turn = score_map.terms.get("turn")
            if upright or cost == 0.0:
                assert turn is None
            else:
                assert np.nanmax(turn) == np.nanmin(turn) == pytest.approx(cost)


def test_score_map_records_and_the_viewer_name_lying_maps() -> None:
    from web.scoremap import map_choices

    mesh = _box(0.05, 0.03, 0.10)
    shape = shape_from_mesh(mesh, "tall", CONTAINER, rests=resting_poses(mesh, 0.002))
    proposal = Packer(CONTAINER, PackerConfig(method="sdf_poses", keep_maps=True)).propose(
        np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32), [shape])
    records = proposal.map_records()
    lying = [shape.orientations[int(r["key"].split("_r")[1])].rest for r in records
             if "rest" in r]
    assert len(lying) == 8 and UPRIGHT not in lying and len(records) == 12
    labels = [label for label, _ in map_choices({"maps": records})]
    assert sum(label.endswith("lying") for label in labels) == 8


def _shelf() -> np.ndarray:
    """A floor raised to 8 cm: a 10 cm upright box no longer fits under the 12 cm top."""
    return np.full((CONTAINER.nx, CONTAINER.ny), 0.08, dtype=np.float32)


def test_only_the_turning_method_plans_with_the_side_poses() -> None:
    mesh = _box(0.05, 0.03, 0.10)  # standing upright: 10 cm tall
    shape = shape_from_mesh(mesh, "tall", CONTAINER, rests=resting_poses(mesh, 0.002))
    upright_only = shape_from_mesh(mesh, "tall", CONTAINER)
    assert Packer(CONTAINER, PackerConfig(method="sdf")).propose(_shelf(), [shape]).chosen \
        is None
    lying = Packer(CONTAINER, PackerConfig(method="sdf_poses")).propose(_shelf(), [shape])
    assert lying.chosen is not None and lying.chosen.rest != UPRIGHT
    assert lying.chosen.z == pytest.approx(0.08)
    # on an empty floor SDF-Min plans the same with and without the extra orientations
    empty = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)
    a = Packer(CONTAINER, PackerConfig(method="sdf")).propose(empty, [shape]).chosen
    b = Packer(CONTAINER, PackerConfig(method="sdf")).propose(empty, [upright_only]).chosen
    assert a == b


def test_the_fallback_lays_an_object_down_only_when_it_cannot_stand() -> None:
    mesh = _box(0.10, 0.05, 0.03)  # lying flat: its side poses stand it up
    shape = shape_from_mesh(mesh, "flat", CONTAINER, rests=resting_poses(mesh, 0.002))
    empty = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)
    proposals = {m: Packer(CONTAINER, PackerConfig(method=m)).propose(empty, [shape])
                 for m in ("sdf", "sdf_poses", "sdf_poses_fallback")}
    assert proposals["sdf_poses_fallback"].chosen == proposals["sdf"].chosen
    assert len(proposals["sdf_poses_fallback"].score_maps) == 4  # the upright yaws only
    assert len(proposals["sdf_poses"].score_maps) == 12
    tall = shape_from_mesh(_box(0.05, 0.03, 0.10), "tall", CONTAINER,
                           rests=resting_poses(_box(0.05, 0.03, 0.10), 0.002))
    stuck = Packer(CONTAINER, PackerConfig(method="sdf_poses_fallback")).propose(_shelf(), [tall])
    assert stuck.chosen is not None and stuck.chosen.rest != UPRIGHT


def test_lying_boxes_pack_more_of_a_sequence_of_tall_ones() -> None:
    container = ContainerSpec(0.16, 0.16, 0.16)  # room for a layer of lying ones on top
    mesh = _box(0.05, 0.03, 0.10)
    shape = shape_from_mesh(mesh, "tall", container, rests=resting_poses(mesh, 0.002))
    sequence = [shape] * 40
    packed = {m: len(run_episode(sequence, container, PackerConfig(method=m)).packed)
              for m in ("sdf", "sdf_poses", "sdf_poses_fallback")}
    assert packed["sdf_poses"] > packed["sdf"] and packed["sdf_poses_fallback"] > packed["sdf"]


def _tall_boxes(folder: Path) -> Path:
    folder.mkdir()
    trimesh.creation.box(extents=(0.05, 0.03, 0.10)).export(folder / "tall.obj")
    trimesh.creation.box(extents=(0.06, 0.04, 0.09)).export(folder / "post.obj")
    (folder / "manifest.json").write_text(json.dumps([  # standing, as the files have them
        {"name": "tall", "file": "tall.obj", "upright": "as_is", "density": 400},
        {"name": "post", "file": "post.obj", "upright": "as_is", "density": 400}]))
    return folder


def test_in_physics_lying_placements_come_to_rest_as_planned(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDFPACK_CACHE", str(tmp_path / "cache"))
    objects = _tall_boxes(tmp_path / "objects")
    out = tmp_path / "run"
    argv = ["pack", "--method", "sdf_poses", "--mode", "physics", "--no-rehearse",
            "--objects", str(objects), "--container", "0.16x0.16x0.12", "--length", "10",
            "--out", str(out)]
    assert main(argv) == 0
    steps = [s for s in read_run(out).steps if s.get("placement")]
    lying = [s for s in steps if "rest" in s["placement"]]
    assert lying, "no placement on a side"
    for step in lying:
        assert step["success"]
        assert step["execution"]["position_drift"] < 0.01
        assert step["execution"]["tilt"] < math.radians(5)



def test_in_robot_mode_the_arm_places_boxes_it_was_presented_lying(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Robot mode: the staging table presents a box the plan lays down in that pose
    (:mod:`twin.grip`); the arm picks it from its top and puts it down lying as planned."""
    monkeypatch.setenv("SDFPACK_CACHE", str(tmp_path / "cache"))
    objects = _tall_boxes(tmp_path / "objects")
    out = tmp_path / "run"
    assert main(["pack", "--method", "sdf_poses", "--mode", "robot", "--no-rehearse",
                 "--objects", str(objects), "--container", "0.16x0.16x0.14", "--length", "10",
                 "--out", str(out)]) == 0
    lying = [s for s in read_run(out).steps if s.get("placement") and "rest" in s["placement"]]
    assert len(lying) >= 2, "fewer than two boxes on their sides"
    for step in lying:
        assert step["success"], step["execution"].get("error")
        assert step["execution"]["position_drift"] < 0.01
        assert step["execution"]["tilt"] < math.radians(5)
        assert step["execution"]["max_cup_load"] > 0.5  # the cup carried a box's weight


def test_the_paired_comparison_counts_cases_won_and_lost(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from benchmarks.paired import main as paired

    out = tmp_path / "bench"
    assert main(["bench", "--cases", "3", "--length", "30", "--methods", "sdf,sdf_poses",
                 "--order", "fixed", "--workers", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    assert paired([str(out), "--method", "sdf_poses"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("fixed: 3 cases, sdf_poses vs sdf: mean volume ")
    mean = float(lines[0].split("mean volume ")[1].split("%")[0])
    low, high = (float(v) for v in lines[0].split("[")[1].split("]")[0].split(", "))
    assert low <= mean <= high  # the bootstrap interval over the cases holds the mean
    counts = [int(w) for w in lines[1].replace(",", " ").replace(";", " ").split()
              if w.isdigit()]
    assert sum(counts[:3]) == 3  # wins + ties + losses
    assert paired([str(out), "--method", "dblf"]) == 2
    assert "no case that both dblf and sdf ran" in capsys.readouterr().err


def test_the_twins_hull_shapes_keep_the_resting_poses(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Physics and robot runs plan with shapes rasterised again from the collision hulls
    (``pack`` and ``bench`` alike): they keep the loaded shapes' yaws and resting poses."""
    from sdfpack.objects import load_object_set
    from sdfpack.twin_setup import shape_like

    monkeypatch.setenv("SDFPACK_CACHE", str(tmp_path / "cache"))
    loaded = load_object_set(str(_tall_boxes(tmp_path / "objects")), CONTAINER, rests=True)
    base = loaded.shapes["tall"]
    again = shape_like(loaded.objects["tall"], CONTAINER, base, clearance=0.004)
    assert [(o.yaw, o.rest) for o in again.orientations] == \
        [(o.yaw, o.rest) for o in base.orientations]
    assert sum(not o.upright for o in again.orientations) == 8
    upright = load_object_set(str(tmp_path / "objects"), CONTAINER).shapes["tall"]
    assert all(o.upright for o in shape_like(loaded.objects["tall"], CONTAINER,
                                             upright).orientations)


def test_a_run_records_its_objects_resting_poses(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["pack", "--method", "sdf_poses", "--length", "12", "--out", str(out)]) == 0
    objects = read_run(out).run["objects"]
    lying = [name for name, record in objects.items() if "resting_poses" in record]
    assert lying and all(len(objects[n]["yaws"]) == 4 for n in objects)
    assert all(len(objects[n]["resting_poses"]) in (1, 2, 3, 4) for n in lying)


def test_a_shape_rebuilt_from_a_runs_record_has_its_orientations(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The record lists the poses in planning order, and a shape built from it has the
    orientations the run's yaw indices name, whatever today's rule says."""
    from sdfpack.objects import load_object_set

    monkeypatch.setenv("SDFPACK_CACHE", str(tmp_path / "cache"))
    loaded = load_object_set(str(_tall_boxes(tmp_path / "objects")), CONTAINER, rests=True)
    base = loaded.shapes["tall"]
    out = tmp_path / "run"
    assert main(["pack", "--method", "sdf_poses", "--objects", str(tmp_path / "objects"),
                 "--container", "0.16x0.16x0.12", "--length", "4", "--out", str(out)]) == 0
    record = read_run(out).run["objects"]["tall"]
    assert [tuple(q) for q in record["resting_poses"]] == list(
        dict.fromkeys(o.rest for o in base.orientations if not o.upright))
    obj = loaded.objects["tall"]
    again = obj.planner_shape(CONTAINER, tuple(record["yaws"]), rests=record["resting_poses"])
    assert [(o.yaw, o.rest) for o in again.orientations] == \
        [(o.yaw, o.rest) for o in base.orientations]
    one = obj.planner_shape(CONTAINER, tuple(record["yaws"]), rests=record["resting_poses"][1:])
    assert len(one.orientations) == 8  # the poses named, not the rule's
