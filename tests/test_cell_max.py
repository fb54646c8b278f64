"""The analytic heightmap: exact highest point of a mesh over each cell."""

from __future__ import annotations

import numpy as np
import trimesh

from planner.cell_max import SIDE_TOL, cell_max_heights, cell_max_points
from planner.container import ContainerSpec
from planner.rasterize import ray_heights
from twin.box_scene import SCAN_SCENE, box_heightmap

CELL = 0.01


def _box(x0: float, y0: float, x1: float, y1: float, top: float) -> trimesh.Trimesh:
    box = trimesh.creation.box([x1 - x0, y1 - y0, top])
    box.apply_translation([(x0 + x1) / 2, (y0 + y1) / 2, top / 2])
    return box


def test_boxes_give_their_tops_over_every_cell_they_reach() -> None:
    container = ContainerSpec()
    heights = np.zeros(container.grid_shape)
    for box in SCAN_SCENE:
        mesh = _box(*box)
        heights = np.maximum(heights, cell_max_heights(mesh.vertices, mesh.faces,
                                                       container.grid_shape, CELL))
    np.testing.assert_allclose(heights, box_heightmap(container, SCAN_SCENE), atol=1e-9)
    mesh = _box(*SCAN_SCENE[1])
    shrunk = cell_max_heights(mesh.vertices, mesh.faces, container.grid_shape, CELL, 0.0025)
    np.testing.assert_allclose(np.maximum(shrunk, 0.0),
                               box_heightmap(container, SCAN_SCENE[1:2], 0.0025), atol=1e-9)


def test_a_sphere_peaks_at_the_cell_sides_above_any_ray_inside() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.035)
    v = sphere.vertices + [0.0503, 0.0517, 0.035]
    exact = cell_max_heights(v, sphere.faces, (10, 10), CELL)
    rays, _ = ray_heights(v, sphere.faces, (1000, 1000), CELL / 100)
    sampled = rays.reshape(10, 100, 10, 100).max(axis=(1, 3))
    hit = np.isfinite(sampled)
    assert np.isfinite(exact[hit]).all()
    gap = exact[hit] - sampled[hit]
    assert gap.min() >= -1e-9, "the exact maximum is never below a ray's hit"
    assert gap.max() < 2e-3, "rays 0.1 mm apart come close to it"
    assert gap.max() > 1e-4, "on the steep flanks the rays inside the cell fall short"
    assert np.isclose(exact.max(), v[:, 2].max())


def test_vertical_faces_and_slivers_count() -> None:
    wall = np.array([[0.0195, 0.005, 0.0], [0.0195, 0.015, 0.0], [0.0195, 0.012, 0.03]])
    heights = cell_max_heights(wall, np.array([[0, 1, 2]]), (3, 3), CELL)
    assert np.isclose(heights[1, 1], 0.03)  # a vertical triangle, its apex in cell (1, 1)
    # its edge at the side of cell (1, 0), up to the side tolerance times its slope
    assert np.isclose(heights[1, 0], 0.03 * 5 / 7, atol=10 * SIDE_TOL)
    assert np.isinf(heights[0]).all() and np.isinf(heights[2]).all()
    sliver = _box(0.0, 0.0, 0.0103, 0.02, 0.05)  # 0.3 mm into x cell 1
    heights = cell_max_heights(sliver.vertices, sliver.faces, (3, 3), CELL)
    np.testing.assert_allclose(heights[:2, :2], 0.05)
    assert np.isinf(heights[2]).all()


def test_a_face_flush_with_a_cell_side_is_not_over_the_cell_beyond() -> None:
    flush = _box(0.0, 0.0, 0.02, 0.02, 0.05)  # its sides on the cell sides x, y = 0.02
    heights = cell_max_heights(flush.vertices, flush.faces, (3, 3), CELL)
    np.testing.assert_allclose(heights[:2, :2], 0.05)
    assert np.isinf(heights[2]).all() and np.isinf(heights[:, 2]).all()
    inside = _box(0.0, 0.0, 0.02 + 5 * SIDE_TOL, 0.02, 0.05)  # 5 um into x cell 2
    heights = cell_max_heights(inside.vertices, inside.faces, (3, 3), CELL)
    np.testing.assert_allclose(heights[2, :2], 0.05)
    assert np.isinf(heights[:, 2]).all()


def test_each_cells_highest_point_is_on_the_mesh_and_in_the_cell() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.035)
    centre = np.array([0.0503, 0.0517, 0.035])
    heights, points = cell_max_points(sphere.vertices + centre, sphere.faces, (10, 10), CELL)
    hit = np.isfinite(heights)
    np.testing.assert_array_equal(np.isfinite(points[..., 0]), hit)
    np.testing.assert_allclose(points[hit][:, 2], heights[hit])
    radius = np.linalg.norm(points[hit] - centre, axis=1)
    assert radius.max() <= 0.035 + 1e-9 and radius.min() > 0.034  # on the faceted sphere
    cells = np.stack(np.nonzero(hit), axis=1) * CELL
    offset = points[hit][:, :2] - cells
    assert offset.min() >= -1e-9 and offset.max() <= CELL + 1e-9
