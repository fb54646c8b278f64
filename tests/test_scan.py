"""Depth -> heightmap: synthetic depth images and real offscreen renders of the cell."""

from __future__ import annotations

import numpy as np
import pytest

from planner.container import ContainerSpec
from planner.depth import DepthFrame
from planner.errors import InvalidInputError
from planner.scan import (
    ScanResult,
    fuse_prediction,
    heightmap_from_depth,
    heightmap_from_frames,
)
from planner.visibility import in_view, past_by
from twin.box_scene import SCAN_SCENE, box_heightmap, scan_boxes
from twin.cell import CameraSpec

CONTAINER = ContainerSpec()


def _looking_down(height: float) -> np.ndarray:
    """Camera above the container centre, looking down (-z), in the container frame."""
    pose = np.eye(4)
    pose[:3, 3] = [CONTAINER.width / 2, CONTAINER.depth / 2, height]
    return pose


def test_flat_plane_gives_a_flat_heightmap() -> None:
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), 0.8, dtype=np.float32)  # plane at z = 0.1
    result = heightmap_from_depth(depth, camera.intrinsics(), _looking_down(0.9), CONTAINER)
    np.testing.assert_allclose(result.heightmap, 0.1, atol=1e-6)
    assert result.observed.all()


def test_invalid_pixels_are_dropped_and_cells_filled() -> None:
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), 0.8, dtype=np.float32)
    depth[200:240, 300:340] = np.nan
    result = heightmap_from_depth(depth, camera.intrinsics(), _looking_down(0.9), CONTAINER)
    assert not result.observed.all()
    np.testing.assert_allclose(result.heightmap, 0.1, atol=1e-6)


@pytest.mark.parametrize("bad", [np.nan, 0.0, -1.0, np.inf])
def test_mostly_invalid_depth_is_a_clear_error(bad: float) -> None:
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), bad, dtype=np.float32)
    with pytest.raises(InvalidInputError, match="valid pixels"):
        heightmap_from_depth(depth, camera.intrinsics(), _looking_down(0.9), CONTAINER)


def test_wrong_shapes_are_errors() -> None:
    camera = CameraSpec.d435()
    with pytest.raises(InvalidInputError, match="2-D"):
        heightmap_from_depth(np.ones(10), camera.intrinsics(), _looking_down(0.9), CONTAINER)
    with pytest.raises(InvalidInputError, match="rotation"):
        heightmap_from_depth(np.ones((4, 4)), camera.intrinsics(), 2 * np.eye(4), CONTAINER)


BOXES = SCAN_SCENE


def _analytic(container: ContainerSpec, boxes=BOXES, margin: float = 0.0) -> np.ndarray:
    return box_heightmap(container, boxes, margin)


def _scan_boxes(boxes, margin: float = 0.0):
    return scan_boxes(CONTAINER, boxes, margin, camera=CameraSpec.d435())


def test_rendered_scan_matches_the_analytic_heightmap() -> None:
    result = _scan_boxes(BOXES)
    error = np.abs(result.heightmap - _analytic(CONTAINER))
    within = (error <= CONTAINER.cell_z).mean()
    assert within >= 0.98, f"only {within:.1%} of cells within one z cell (max {error.max():.4f})"
    assert result.observed.mean() > 0.95
    # Cells the camera cannot see are filled conservatively: never lower than the truth.
    hidden = ~result.observed
    assert (result.heightmap[hidden] >= _analytic(CONTAINER)[hidden] - 1e-6).all()


def test_cell_margin_drops_edges_that_barely_reach_into_a_cell() -> None:
    """With a 2.5 mm cell margin (what the twin scans with, its nudge keeping the gap), a
    box reaching 1.5 mm into a cell leaves it at the floor; one reaching 4 mm raises it."""
    margin = 0.0025
    # Off-grid edges on the sides facing the camera (above the centre): the floor beyond
    # them is in view (beyond the far sides it hides, and hidden cells take the visibility
    # bound as without a margin).
    boxes = [(0.040, 0.160, 0.1015, 0.200, 0.08),  # 1.5 mm into x cell 10
             (0.196, 0.050, 0.250, 0.090, 0.05)]  # 4 mm into x cell 19
    plain, trimmed = _scan_boxes(boxes), _scan_boxes(boxes, margin)
    raised, raised_plain = trimmed.heightmap > 0.04, plain.heightmap > 0.04
    assert raised[4:10, 18].all() and not raised[10:, 18].any()  # cell 10 stays floor
    assert raised_plain[4:11, 18].all() and not raised_plain[11:, 18].any()
    for heights in (raised, raised_plain):  # cell 19 rises either way
        assert heights[19:25, 7].all() and not heights[:19, 7].any()
    np.testing.assert_array_equal(trimmed.observed, plain.observed)
    # On the scene above: within one z cell of the heightmap of that convention on >= 95 %
    # of the cells (a box reaching just past the margin may show only its side wall in the
    # cell, seen at a grazing angle: lower than its top), never above the plain truth.
    result = _scan_boxes(BOXES, margin)
    error = np.abs(result.heightmap - _analytic(CONTAINER, BOXES, margin))
    assert (error <= CONTAINER.cell_z).mean() >= 0.95
    seen = result.observed
    assert (result.heightmap[seen] <= _analytic(CONTAINER)[seen] + CONTAINER.cell_z).all()
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), 0.8, dtype=np.float32)
    with pytest.raises(InvalidInputError, match="cell_margin"):
        heightmap_from_depth(depth, camera.intrinsics(), _looking_down(0.9), CONTAINER,
                             cell_margin=0.004)


def test_occlusion_shadow_is_bounded_by_the_occluding_rays() -> None:
    """Floor hidden behind a tall tower gets the height of the rays over it, not the tower's."""
    top = 0.26
    result = _scan_boxes([(0.235, 0.135, 0.275, 0.175, top)])
    shadow = ~result.observed
    shadow[:, :13] = shadow[:, 18:] = False  # the strip behind the tower (camera at x < tower)
    rows = np.flatnonzero(shadow.any(axis=1))
    assert rows.size >= 3, "the tower should hide a strip of floor cells"
    heights = result.heightmap[rows][:, 13:18]
    assert (heights >= 0.0).all() and heights.max() < top - 0.01
    # The rays descend away from the tower: each hidden row lower than the one before.
    assert (np.diff(heights.max(axis=1)) < 0).all(), f"shadow heights {heights}"
    assert heights[-1].max() < 0.5 * top


def test_hidden_cells_take_the_prediction_capped_by_the_scan() -> None:
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), 0.8, dtype=np.float32)  # floor at 0.1
    depth[200:240, 300:340] = np.nan
    scan = heightmap_from_depth(depth, camera.intrinsics(), _looking_down(0.9), CONTAINER)
    hidden = ~scan.observed
    predicted = np.full(CONTAINER.grid_shape, 0.05, dtype=np.float32)
    predicted[hidden] = 0.25  # the planner expects a tall object where the camera is blind
    fused = fuse_prediction(scan, predicted)
    np.testing.assert_array_equal(fused[scan.observed], scan.heightmap[scan.observed])
    np.testing.assert_allclose(fused[hidden], np.minimum(scan.heightmap[hidden], 0.25))
    with pytest.raises(InvalidInputError, match="shape"):
        fuse_prediction(scan, predicted[:3])


def test_more_views_see_into_the_shadows_of_one() -> None:
    """Four cameras over the corners see the floor a tall tower hides from the centre one."""
    tower = [(0.235, 0.135, 0.275, 0.175, 0.26)]
    truth = _analytic(CONTAINER, tower)
    one = _scan_boxes(tower)
    four = scan_boxes(CONTAINER, tower, camera=CameraSpec.d435(
        views=((-0.1, -0.1), (0.1, 0.1), (-0.1, 0.1), (0.1, -0.1))))
    assert (~one.observed).sum() >= 10
    assert four.observed.all()
    assert (np.abs(four.heightmap - truth) <= CONTAINER.cell_z).mean() >= 0.99
    assert (np.abs(one.heightmap - truth) <= CONTAINER.cell_z).mean() < 0.99


def test_frames_must_come_with_matching_points_and_valid_depth() -> None:
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), 0.8, dtype=np.float32)
    frame = DepthFrame(depth, camera.intrinsics(), _looking_down(0.9))
    blind = DepthFrame(np.full_like(depth, np.nan), camera.intrinsics(), _looking_down(0.9))
    with pytest.raises(InvalidInputError, match="at least one depth frame"):
        heightmap_from_frames([], CONTAINER)
    with pytest.raises(InvalidInputError, match="depth image 1 has only 0% valid"):
        heightmap_from_frames([frame, blind], CONTAINER)
    with pytest.raises(InvalidInputError, match="2 point sets for 1 depth frames"):
        heightmap_from_frames([frame], CONTAINER, points=[frame.image_points(CONTAINER)] * 2)
    with pytest.raises(InvalidInputError, match="camera views"):
        CameraSpec.d435(views=())
    two = heightmap_from_frames([frame, frame], CONTAINER)
    np.testing.assert_allclose(two.heightmap, 0.1, atol=1e-6)


def test_a_camera_sees_past_points_in_front_of_the_surface_it_saw_and_sees_them() -> None:
    camera = CameraSpec.d435()
    depth = np.full((camera.height, camera.width), 0.8, dtype=np.float32)  # floor at 0.1
    depth[:, :10] = np.nan
    frame = DepthFrame(depth, camera.intrinsics(), _looking_down(0.9))
    points = np.array([[0.16, 0.16, 0.15],  # 5 cm above the floor: empty space
                       [0.16, 0.16, 0.101],  # on the floor, within the tolerance
                       [0.16, 0.16, 0.05],  # under the floor: hidden
                       [0.16, 0.16, 0.95]])  # behind the camera
    np.testing.assert_array_equal(past_by(points, frame) > 0.002, [True, False, False, False])
    np.testing.assert_array_equal(in_view(points, frame, 0.002), [True, True, False, False])
    k = camera.intrinsics()
    x = CONTAINER.width / 2 + (5.5 - k[0, 2]) / k[0, 0] * 0.75  # pixel column 5, 0.75 m deep
    invalid = np.array([x, CONTAINER.depth / 2, 0.15])
    assert not past_by(invalid[None], frame)[0] > 0.002  # falls on an invalid pixel
    assert not in_view(invalid[None], frame, 0.002)[0]


def _roof_depth(camera: CameraSpec, pose: np.ndarray, slope: float,
                cap: float = np.inf) -> np.ndarray:
    """Depth image of a roof over the whole container, its ridge along y at the centre:
    ``z = min(0.05 + slope * min(x, W - x), cap)``, computed ray by ray (the surface is
    the lowest of three planes, so a ray meets it where it has passed all of them)."""
    k = camera.intrinsics()
    u = np.broadcast_to(np.arange(camera.width) + 0.5, (camera.height, camera.width))
    rx = (u - k[0, 2]) / k[0, 0]  # ray (rx, ., -1) in the container frame, depth = t
    ox, oz = pose[0, 3], pose[2, 3]
    w = CONTAINER.width
    near = (0.05 + slope * ox - oz) / (-1.0 - slope * rx)
    far = (0.05 + slope * (w - ox) - oz) / (-1.0 + slope * rx)
    top = np.full_like(rx, oz - cap)
    return np.maximum(np.maximum(near, far), top).astype(np.float32)


def _roof_truth(slope: float, cap: float = np.inf) -> np.ndarray:
    """Each cell's highest point of that roof: at its side nearest the ridge."""
    edges = np.arange(CONTAINER.nx) * CONTAINER.cell_xy
    near = np.minimum(np.minimum(edges + CONTAINER.cell_xy, CONTAINER.width / 2),
                      CONTAINER.width - edges)
    return np.broadcast_to(np.minimum(0.05 + slope * near, cap)[:, None], CONTAINER.grid_shape)


def test_steep_flanks_count_up_to_the_cell_side() -> None:
    """On a 56 deg roof the pixels inside a cell stop up to a pixel short of its higher side,
    2.5 mm lower at this slope; the surface between pixels gives the side's height."""
    camera, pose, slope = CameraSpec.d435(), _looking_down(0.9), 1.5
    depth = _roof_depth(camera, pose, slope)
    truth = _roof_truth(slope)
    scan = heightmap_from_depth(depth, camera.intrinsics(), pose, CONTAINER)
    pixels = heightmap_from_depth(depth, camera.intrinsics(), pose, CONTAINER, interpolate=False)
    assert (np.abs(scan.heightmap - truth) <= CONTAINER.cell_z).all()
    off = np.abs(scan.heightmap - truth)
    assert off[np.r_[:15, 17:32]].max() < 1e-4  # straight flanks: exact
    assert off.max() < 1.5e-3  # the ridge between two pixels: up to half a pixel's rise
    assert (np.abs(pixels.heightmap - truth) > CONTAINER.cell_z).mean() > 0.2
    assert (pixels.heightmap <= truth + 1e-6).all()


def test_more_views_keep_the_surface_between_pixels_on_steep_flanks() -> None:
    """A 68 deg roof seen by three cameras: the crossings of each lie between the others'
    pixel centres, and the merged scan keeps them, within one z cell everywhere like the
    centre camera alone (the offset ones see the far flank at a grazing angle, where pixels
    are not joined)."""
    camera, slope, cap = CameraSpec.d435(), 2.5, 0.25
    truth = _roof_truth(slope, cap)
    frames = []
    for dx in (0.0, -0.1, 0.1):
        pose = _looking_down(0.9)
        pose[0, 3] += dx
        frames.append(DepthFrame(_roof_depth(camera, pose, slope, cap), camera.intrinsics(),
                                 pose))
    alone = heightmap_from_frames(frames[:1], CONTAINER).heightmap
    assert (np.abs(alone - truth) <= CONTAINER.cell_z).all()
    merged = heightmap_from_frames(frames, CONTAINER)
    assert (np.abs(merged.heightmap - truth) <= CONTAINER.cell_z).all()


def test_a_low_step_next_to_a_cell_side_does_not_raise_the_next_cell() -> None:
    """A 6 mm slab ending 0.2 mm short of a cell side: the segment from its edge down to
    the floor is a step (flat, steep, flat), not a flank, so the next cell stays floor."""
    camera, pose = CameraSpec.d435(), _looking_down(0.9)
    k = camera.intrinsics()
    u = np.broadcast_to(np.arange(camera.width) + 0.5, (camera.height, camera.width))
    rx = (u - k[0, 2]) / k[0, 0]
    edge, top = 0.1198, 0.006  # the slab covers x < edge
    depth_top, depth_floor = pose[2, 3] - top, pose[2, 3]
    x_top = pose[0, 3] + rx * depth_top  # where each ray reaches the slab's top plane
    depth = np.where(x_top < edge, depth_top, depth_floor).astype(np.float32)
    scan = heightmap_from_depth(depth, k, pose, CONTAINER)
    assert np.allclose(scan.heightmap[:12], top, atol=1e-4)
    assert np.allclose(scan.heightmap[12:], 0.0, atol=1e-4), scan.heightmap[12:14, 0]


def test_merged_frames_bound_a_cell_no_camera_saw_by_what_one_saw_past() -> None:
    """A tower hides a strip of floor from the centre camera; a second camera over the far
    side sees part of it. Cells neither sees are bounded where either camera saw free
    space, so no lower than the truth and no higher than one camera alone allows."""
    tower = [(0.235, 0.135, 0.275, 0.175, 0.26)]
    truth = _analytic(CONTAINER, tower)
    one = _scan_boxes(tower)
    two = scan_boxes(CONTAINER, tower, camera=CameraSpec.d435(views=((0.0, 0.0), (0.12, 0.0))))
    assert (~one.observed).sum() > (~two.observed).sum()
    assert two.valid_fraction <= one.valid_fraction + 1e-9
    hidden = ~two.observed
    assert (two.heightmap[hidden] >= truth[hidden] - 1e-6).all()
    assert (two.heightmap[hidden] <= one.heightmap[hidden] + 1e-6).all()


def test_crossings_count_inside_the_margin_band_only_where_no_point_is_farther_in() -> None:
    """With a cell margin the crossings, on the cell sides, are in the band: on a roof each
    cell takes its highest pixel inside the band, up to a pixel's rise below the band's
    edge, never above it."""
    camera, pose, slope = CameraSpec.d435(), _looking_down(0.9), 1.5
    depth = _roof_depth(camera, pose, slope)
    margin = 0.0025
    trimmed = heightmap_from_depth(depth, camera.intrinsics(), pose, CONTAINER,
                                   cell_margin=margin).heightmap
    edges = np.arange(CONTAINER.nx) * CONTAINER.cell_xy
    near = np.minimum(np.minimum(edges + CONTAINER.cell_xy - margin, CONTAINER.width / 2),
                      CONTAINER.width - edges - margin)  # nearest the ridge, inside the band
    expected = np.broadcast_to((0.05 + slope * near)[:, None], CONTAINER.grid_shape)
    short = expected - trimmed
    assert short.min() > -1e-6 and short.max() < 0.004
    assert (trimmed < _roof_truth(slope) - 0.002).mean() > 0.9  # the side itself is left out


def test_the_overhead_camera_sees_more_of_the_box_scene_than_a_d435() -> None:
    """The cell's default camera, 3 m up with a narrow lens, looks almost straight down: the
    towers hide less floor than under a D435's wide lens 0.6 m up, at finer pixels."""
    overhead, d435 = scan_boxes(CONTAINER, BOXES), _scan_boxes(BOXES)
    truth = _analytic(CONTAINER)

    def within(scan: ScanResult) -> float:
        return float((np.abs(scan.heightmap - truth) <= CONTAINER.cell_z).mean())

    assert overhead.observed.sum() > d435.observed.sum()
    assert within(overhead) >= 0.995 and within(overhead) > within(d435), (
        within(overhead), within(d435))
