"""Physics mode: objects spawned at planned poses settle in real MuJoCo and are rescanned."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.catalog import builtin_catalog
from planner.container import ContainerSpec
from planner.episode import run_episode
from planner.feasibility import apply_placement
from planner.meshgen import TriangleMesh
from planner.packer import PackerConfig
from planner.rasterize import shape_from_mesh
from twin.physics import PhysicsExecutor


@dataclass(frozen=True)
class ConvexObject:
    """A convex catalogue object: its own mesh is its only collision hull."""

    name: str
    hulls: tuple[TriangleMesh, ...]
    mass: float
    com: np.ndarray
    visual: TriangleMesh
    color_rgb: tuple[float, float, float]
    suction_point: np.ndarray


NAMES = ("shoe_box", "tissue_box", "tea_box", "soup_can", "pudding_box", "milk_carton")


def convex_objects() -> list[ConvexObject]:
    entries = {e.name: e for e in builtin_catalog()}
    out = []
    for name in NAMES:
        e = entries[name]
        top = np.array([0.0, 0.0, e.mesh.extents[2]])  # box-like: suction at the top centre
        out.append(ConvexObject(name, (e.mesh,), e.mesh.volume * e.density, e.mesh.centroid,
                                e.mesh, e.color_rgb, top))
    return out


def assert_realised(result, count: int) -> list:
    """Every one of ``count`` executed placements succeeded within 1 cm and 5 degrees."""
    executed = [s for s in result.steps if s.outcome is not None]
    assert len(executed) == count
    for step in executed:
        info = step.outcome.info
        assert step.success, info
        assert info["position_drift"] < 0.01, info
        assert info["tilt"] < np.radians(5), info
    return executed


def test_physics_episode_realises_the_plan_and_scans_it() -> None:
    container = ContainerSpec()
    objects = convex_objects()
    shapes = [shape_from_mesh(o.visual, o.name, container) for o in objects]
    executor = PhysicsExecutor(objects, container)
    try:
        result = run_episode(shapes, container, PackerConfig(method="sdf"), executor=executor)
    finally:
        executor.close()
    executed = assert_realised(result, len(NAMES))
    # Each rescan sees what the plan predicted (the planner's own heightmap update) for the
    # pose executed: rehearsal may have taken another of the planner's candidates.
    by_name = {s.name: s for s in shapes}
    for step in executed:
        p = step.outcome.info["executed"]
        predicted = apply_placement(step.proposal.heightmap,
                                    by_name[step.placement.object_name].orientations[
                                        p["yaw_index"]], p["ix"], p["iy"], p["z"])
        agree = np.abs(step.outcome.heightmap - predicted) <= 0.005
        assert agree.mean() > 0.9, (step.step, agree.mean())
