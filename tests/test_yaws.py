"""Yaws per method: the half turns of ``sdf_yaws8`` and ``sdf_turns`` (the project's own
method), shapes loaded for several methods, and the packer planning only at its own yaws."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from planner import meshgen
from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.heuristics import TURNING, method_yaws, yaws_for
from planner.meshgen import TriangleMesh
from planner.packer import Packer, PackerConfig
from planner.rasterize import shape_from_mesh
from planner.rests import UPRIGHT, resting_poses
from planner.shapes import DEFAULT_YAWS, FULL_TURN_YAWS
from sdfpack.bench_records import load_records
from sdfpack.cli import main
from twin.runlog import read_run

CONTAINER = ContainerSpec(0.16, 0.16, 0.12)


def _hook() -> TriangleMesh:
    """An inverted L, 10 x 8 x 10 cm: a 5 cm wide post at x in [5, 10] cm and an arm 2 cm
    thick reaching from its top to x = 0, its underside 8 cm up (a prism of the L profile in
    x-z extruded 8 cm along y)."""
    profile = [(0.05, 0.0), (0.10, 0.0), (0.10, 0.10), (0.05, 0.10), (0.0, 0.10),
               (0.0, 0.08), (0.05, 0.08)]
    n = len(profile)
    vertices = [(x, y, z) for y in (0.0, 0.08) for x, z in profile]
    cap = [(1, 2, 3), (1, 3, 6), (1, 6, 0), (6, 3, 4), (6, 4, 5)]
    faces = [f for a, b, c in cap for f in ((a, b, c), (a + n, c + n, b + n))]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j + n, j), (i, i + n, j + n)]
    solid = trimesh.Trimesh(vertices, faces, process=True)
    trimesh.repair.fix_normals(solid)
    assert solid.is_watertight and solid.volume > 0
    return TriangleMesh(np.asarray(solid.vertices), np.asarray(solid.faces))


def _channel() -> np.ndarray:
    """A 6 cm channel on the floor at x in [4, 10] cm between an 11 cm wall (x < 4 cm) and a
    6 cm ledge (x >= 10 cm): the hook's post stands in it only with its arm over the ledge."""
    heightmap = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)
    x = (np.arange(CONTAINER.nx) + 0.5) * CONTAINER.cell_xy
    heightmap[x < 0.04] = 0.11
    heightmap[x >= 0.10] = 0.06
    return heightmap


def test_the_methods_yaws() -> None:
    assert method_yaws("sdf") == DEFAULT_YAWS == method_yaws("dblf")
    assert method_yaws("sdf_yaws8") == FULL_TURN_YAWS == method_yaws("sdf_turns")
    assert len(set(FULL_TURN_YAWS)) == 8 and FULL_TURN_YAWS[:4] == DEFAULT_YAWS
    assert yaws_for(["sdf", "dblf", "genetic_dblf"]) == DEFAULT_YAWS
    assert yaws_for(["sdf", "sdf_turns"]) == FULL_TURN_YAWS
    assert yaws_for([]) == DEFAULT_YAWS


def test_a_half_turn_places_what_four_yaws_cannot() -> None:
    shape = shape_from_mesh(_hook(), "hook", CONTAINER, FULL_TURN_YAWS)
    assert [o.yaw for o in shape.orientations] == list(FULL_TURN_YAWS)
    four = Packer(CONTAINER, PackerConfig(method="sdf", yaws=method_yaws("sdf")))
    proposal = four.propose(_channel(), [shape])
    assert proposal.chosen is None
    assert sorted(m.yaw for m in proposal.score_maps) == sorted(DEFAULT_YAWS)
    eight = Packer(CONTAINER, PackerConfig(method="sdf_yaws8", yaws=method_yaws("sdf_yaws8")))
    chosen = eight.propose(_channel(), [shape]).chosen
    assert chosen is not None and chosen.yaw == pytest.approx(math.pi)
    assert chosen.z == pytest.approx(0.0, abs=1e-6)
    # the post stands in the channel, the arm reaches over the ledge
    footprint = shape.orientations[chosen.yaw_index].footprint[0]
    assert chosen.ix * CONTAINER.cell_xy >= 0.04 - 1e-9
    assert (chosen.ix + footprint) * CONTAINER.cell_xy > 0.10


def test_the_packer_plans_only_at_its_yaws_and_names_a_shape_without_them() -> None:
    shape = shape_from_mesh(_hook(), "hook", CONTAINER, FULL_TURN_YAWS)
    empty = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)
    every = Packer(CONTAINER, PackerConfig(method="sdf")).propose(empty, [shape])
    assert len(every.score_maps) == 8  # no yaws given: every yaw the shape has
    with pytest.raises(InvalidInputError, match="'hook' has no upright orientation at"):
        Packer(CONTAINER, PackerConfig(yaws=(0.1,))).propose(empty, [shape])
    # yaws compare modulo a full turn
    wrapped = Packer(CONTAINER, PackerConfig(yaws=(2 * math.pi,))).propose(empty, [shape])
    assert [m.yaw for m in wrapped.score_maps] == [0.0]
    for bad in ((), (math.nan,)):
        with pytest.raises(InvalidInputError, match="yaws must be finite"):
            PackerConfig(yaws=bad)


def test_sdf_turns_scores_every_pose_and_the_fallback_only_when_stuck() -> None:
    assert TURNING["sdf_turns"] == TURNING["sdf_poses"]  # at 8 yaws instead of 4
    mesh = trimesh.creation.box(extents=(0.10, 0.05, 0.03))  # lying flat: two side poses
    mesh = TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    rests = resting_poses(mesh, CONTAINER.cell_z)
    assert len(rests) == 3
    shape = shape_from_mesh(mesh, "flat", CONTAINER, FULL_TURN_YAWS, rests=rests)
    empty = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)
    assert len(shape.orientations) == 8 * 3
    upright = {shape.first_copy[i] for i, o in enumerate(shape.orientations) if o.upright}
    assert len(upright) == 4  # a box's half turns are copies of its first four yaws
    for order in ("fixed", "controllable"):
        turns = Packer(CONTAINER, PackerConfig(method="sdf_turns", order=order))
        maps = turns.propose(empty, [shape]).score_maps
        assert len(maps) == len(set(shape.first_copy)) and len({m.rest for m in maps}) == 3
    fallback = Packer(CONTAINER, PackerConfig(method="sdf_poses_fallback", order="controllable",
                                              yaws=method_yaws("sdf_poses_fallback")))
    maps = fallback.propose(empty, [shape]).score_maps
    assert len(maps) == 4 and all(m.rest == UPRIGHT for m in maps)  # it can stand


def test_the_cli_packs_and_benches_each_method_at_its_own_yaws(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["pack", "--method", "sdf_yaws8", "--length", "8", "--out", str(out)]) == 0
    objects = read_run(out).run["objects"]
    assert objects and all(len(o["yaws"]) == 8 for o in objects.values())
    both, alone = tmp_path / "both", tmp_path / "alone"
    common = ["bench", "--cases", "2", "--length", "12", "--order", "fixed", "--workers", "1"]
    assert main([*common, "--methods", "sdf,sdf_turns", "--out", str(both)]) == 0
    assert main([*common, "--methods", "sdf", "--out", str(alone)]) == 0
    records = {(r.method, r.case, p.name): (r.metrics.packed_volume, r.metrics.compactness,
                                            r.metrics.count, r.metrics.max_height)
               for p in (both, alone) for r in load_records(p)}
    for case in (0, 1):  # SDF-Min plans at its 4 yaws though the shapes hold 8
        assert records[("sdf", case, "both")] == records[("sdf", case, "alone")]
        assert ("sdf_turns", case, "both") in records


def test_copies_of_an_orientation_are_scored_once() -> None:
    """A box's half turns are the placements of its first four yaws, a hexagonal prism's
    every sixth of a turn likewise: each is scored once, so neither the score maps nor the
    ranked candidates (which the twin rehearses in turn) repeat a placement."""
    box = shape_from_mesh(meshgen.box(0.06, 0.04, 0.05), "box", CONTAINER, FULL_TURN_YAWS)
    assert box.first_copy == (0, 1, 2, 3, 0, 1, 2, 3)
    hook = shape_from_mesh(_hook(), "hook", CONTAINER, FULL_TURN_YAWS)
    assert hook.first_copy == tuple(range(8))
    hexagon = meshgen.extrude(meshgen.regular_polygon(0.05, 6), 0.05)
    prism = shape_from_mesh(hexagon, "prism", CONTAINER, (0.0, math.pi / 3, math.pi / 2))
    assert prism.first_copy[:2] == (0, 0) and prism.first_copy[2] == 2
    floor = np.zeros((CONTAINER.nx, CONTAINER.ny), dtype=np.float32)
    eight = Packer(CONTAINER, PackerConfig(method="sdf_yaws8", yaws=method_yaws("sdf_yaws8")))
    proposal = eight.propose(floor, [box])
    assert sorted(m.yaw_index for m in proposal.score_maps) == [0, 1, 2, 3]
    placements = [(box.first_copy[c.yaw_index], c.ix, c.iy) for c in proposal.candidates]
    assert len(set(placements)) == len(placements) == 10
    assert len(eight.propose(floor, [hook]).score_maps) == 8
    four = Packer(CONTAINER, PackerConfig(method="sdf")).propose(floor, [box]).chosen
    assert eight.propose(floor, [box]).chosen == four
