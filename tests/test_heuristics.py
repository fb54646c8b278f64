"""Placement heuristics on tiny cases with hand-computed winners and values."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import PlannerError, UnknownNameError
from planner.feasibility import StabilityParams, apply_placement, feasibility_map
from planner.heuristics import (
    HEURISTICS,
    NEEDS_TSDF,
    SDF_ABLATIONS,
    ScoringContext,
    SdfWeights,
    dblf,
    first_fit,
    get_heuristic,
    heightmap_min,
    max_touching_area,
    random_fit,
    sdf_min,
    size_ratio,
    touching_area,
    tsdf_column_sums,
)
from planner.placement import top_positions
from planner.tsdf import ContainerTSDF

F32 = np.float32


def _ctx(container, heightmap, *, method="dblf", seed=0, size_balance=False, buffer_index=0,
         yaw_index=0, weights=None):
    prefix = None
    if method in NEEDS_TSDF:
        tsdf = ContainerTSDF(container, 5.0, "cpu")
        tsdf.build(heightmap)
        prefix = tsdf.prefix_sums()
    return ScoringContext(container=container, heightmap=heightmap, tsdf_prefix=prefix,
                          rng=np.random.default_rng(seed), size_balance=size_balance,
                          buffer_index=buffer_index, yaw_index=yaw_index,
                          weights=weights or SdfWeights())


def _score(method, shape, heightmap, container, yaw=0, params=None, **kw):
    oriented = shape.orientations[yaw]
    fmap = feasibility_map(heightmap, container, oriented, params)
    ctx = _ctx(container, heightmap, method=method, yaw_index=yaw, **kw)
    return fmap, get_heuristic(method)(shape, oriented, fmap, ctx)


def _min_finite(cost) -> float:
    return float(cost[np.isfinite(cost)].min())


def _best(costmap):
    ix, iy, _ = top_positions(costmap.cost, 1)[0]
    return ix, iy


def _rough_heightmap(container, seed=3):
    """Blocks of random heights: plenty of feasible and infeasible positions."""
    rng = np.random.default_rng(seed)
    hm = container.empty_heightmap()
    for _ in range(12):
        x0, y0 = rng.integers(0, container.nx - 2, 2)
        w, d = rng.integers(2, 10, 2)
        hm[x0:x0 + w, y0:y0 + d] = rng.choice([0.02, 0.05, 0.12, 0.27])
    return hm


# --------------------------------------------------------------------------- registry


def test_registry_names():
    assert set(HEURISTICS) == {"sdf", "hm", "mta", "dblf", "first_fit", "random",
                               "sdf_no_tsdf", "sdf_no_tsdf_reg", "sdf_no_balance", "sdf_poses",
                               "sdf_poses_free", "sdf_poses_fallback", "sdf_yaws8", "sdf_turns"}
    assert get_heuristic("dblf") is dblf
    assert get_heuristic("sdf") is sdf_min
    assert frozenset({"sdf", "sdf_no_balance", "sdf_poses", "sdf_poses_free",
                      "sdf_poses_fallback", "sdf_yaws8", "sdf_turns"}) == NEEDS_TSDF


@pytest.mark.parametrize("name", sorted(SDF_ABLATIONS))
def test_an_ablation_is_sdf_min_without_its_terms(container, make_t, name):
    """Each ablation row scores as full SDF-Min minus the zeroed terms, which it leaves out
    (and the rows without the TSDF term need no TSDF)."""
    dropped = {"alpha": "tsdf", "beta": "regularity", "delta": "size_balance"}
    gone = {dropped[w] for w in SDF_ABLATIONS[name]}
    hm = _rough_heightmap(container, seed=7)
    shape = make_t(7, 3, 3, 0.05, 0.02)
    fmap, full = _score("sdf", shape, hm, container, size_balance=True)
    _, ablated = _score(name, shape, hm, container, size_balance=True)
    assert set(ablated.terms) == set(full.terms) - gone
    expected = full.cost - sum(np.nan_to_num(full.terms[t]) for t in gone)
    np.testing.assert_allclose(ablated.cost[fmap.feasible], expected[fmap.feasible], rtol=1e-12)
    assert np.isposinf(ablated.cost[~fmap.feasible]).all()
    assert (name in NEEDS_TSDF) == ("tsdf" not in gone)


def test_unknown_method_lists_valid_names():
    with pytest.raises(UnknownNameError) as info:
        get_heuristic("sdf-min")
    message = str(info.value)
    assert "'sdf-min'" in message
    for name in HEURISTICS:
        assert name in message
    assert isinstance(info.value, PlannerError) and isinstance(info.value, KeyError)
    assert info.value.available == sorted(HEURISTICS)


@pytest.mark.parametrize("method", sorted(HEURISTICS))
@pytest.mark.parametrize("size_balance", [False, True])
def test_cost_is_inf_exactly_where_infeasible(container, make_box, make_t, method, size_balance):
    hm = _rough_heightmap(container)
    for shape in (make_box(5, 3, 0.06, yaws=2), make_t(7, 3, 3, 0.05, 0.02, yaws=2)):
        for yaw in range(2):
            fmap, cm = _score(method, shape, hm, container, yaw=yaw, size_balance=size_balance)
            assert fmap.feasible.any() and not fmap.feasible.all()
            assert cm.cost.shape == fmap.z.shape
            np.testing.assert_array_equal(np.isposinf(cm.cost), ~fmap.feasible)
            assert np.isfinite(cm.cost[fmap.feasible]).all()
            total = np.zeros(fmap.z.shape)
            for name, values in cm.terms.items():
                assert values.shape == fmap.z.shape, name
                np.testing.assert_array_equal(np.isnan(values), ~fmap.feasible)
                total = total + np.nan_to_num(values)
            np.testing.assert_allclose(cm.cost[fmap.feasible], total[fmap.feasible], rtol=1e-12)


@pytest.mark.parametrize("method", ["dblf", "hm", "mta", "sdf"])
def test_size_term_only_when_size_balance(container, make_box, method):
    shape = make_box(10, 10, 0.10)
    hm = container.empty_heightmap()
    _, plain = _score(method, shape, hm, container)
    _, balanced = _score(method, shape, hm, container, size_balance=True)
    assert "size_balance" not in plain.terms
    expected = 80.0 * (1.0 - np.cbrt(100 * 50 / (32 * 32 * 150)))
    assert size_ratio(shape, shape.orientations[0], container) == pytest.approx(expected / 80)
    np.testing.assert_allclose(balanced.terms["size_balance"], expected)
    np.testing.assert_allclose(balanced.cost - plain.cost, expected, atol=1e-9)


# --------------------------------------------------------------------------- DBLF


def test_dblf_empty_container_picks_origin(container, make_box):
    _, cm = _score("dblf", make_box(4, 4, 0.04), container.empty_heightmap(), container)
    assert _best(cm) == (0, 0)
    assert cm.cost[0, 0] == 0.0
    # the public code's z + i + j: one cell towards the corner weighs one z voxel
    assert cm.terms["bottom_left"][3, 5] == 8.0
    np.testing.assert_array_equal(cm.cost[:, 0], np.arange(29))


def test_dblf_height_in_z_voxels(container, make_box):
    hm = np.full(container.grid_shape, 0.02, dtype=F32)
    hm[10:14, 20:24] = 0.0
    fmap, cm = _score("dblf", make_box(4, 4, 0.04), hm, container)
    assert fmap.z[10, 20] == 0.0
    assert cm.terms["height"][10, 20] == 0.0
    assert cm.terms["height"][0, 0] == 10.0  # 2 cm = 10 z voxels
    assert cm.cost[10, 20] == 30.0 and cm.cost[0, 0] == 10.0
    assert _best(cm) == (0, 0)  # the pit is 30 cells away and only 10 voxels deeper


@pytest.mark.parametrize(("depth", "cells", "pit_wins"), [(3, 2, True), (2, 2, False),
                                                          (10, 9, True), (5, 6, False)])
def test_dblf_trades_one_cell_for_one_z_voxel(container, make_box, depth, cells, pit_wins):
    """A pit ``depth`` voxels deeper than the 2 cm surface, ``cells`` cells from the corner:
    DBLF goes into it only when it is deeper by more voxels than it is far in cells."""
    hm = np.full(container.grid_shape, 0.02, dtype=F32)
    hm[cells:cells + 4, :4] = F32((10 - depth) * 0.002)
    _, cm = _score("dblf", make_box(4, 4, 0.04), hm, container)
    assert cm.cost[cells, 0] == 10 - depth + cells
    assert cm.cost[0, 0] == 10.0
    assert (_best(cm) == (cells, 0)) == pit_wins


# --------------------------------------------------------------------------- HM


def test_hm_picks_the_hole_that_keeps_the_surface_flat(container, make_box):
    """Checkerboard of 0 / 2 cm (no flat 4x4 window) with one 4x4 hole: in the hole the
    footprint's surface is the box top, 16 cells * 20 voxels; on the checkerboard the box
    sits on the 2 cm cells and its top is 30 voxels up."""
    i, j = np.indices(container.grid_shape)
    hm = np.where((i + j) % 2 == 0, 0.02, 0.0).astype(F32)
    hm[20:24, 8:12] = 0.0
    box = make_box(4, 4, 0.04)
    _, cm = _score("hm", box, hm, container)
    assert _best(cm) == (20, 8)
    assert cm.terms["surface"][20, 8] == pytest.approx(16 * 20, abs=1e-3)
    assert cm.terms["bottom_left"][20, 8] == 28.0
    assert cm.terms["surface"][0, 0] == pytest.approx(16 * 30, abs=1e-3)
    assert cm.cost[20, 8] == pytest.approx(348.0, abs=1e-3)
    _, dblf_cm = _score("dblf", box, hm, container)  # 10 voxels up, 0 cells: 10 < 0 + 28
    assert _best(dblf_cm) == (0, 0)


def test_hm_counts_the_whole_bounding_box_footprint(container, make_l):
    """An L's missing quadrant counts max(scene, z): a 10 cm block in it adds 4 * 50 voxels,
    a block lower than the L's bottom height raises the quadrant to z."""
    ell = make_l(4, 4, 0.04)  # 12 covered cells, 20 voxels tall
    hm = container.empty_heightmap()
    hm[2:4, 2:4] = 0.10
    _, cm = _score("hm", ell, hm, container)
    assert cm.terms["surface"][0, 0] == pytest.approx(12 * 20 + 4 * 50, abs=1e-3)
    hm = np.full(container.grid_shape, 0.01, dtype=F32)
    hm[2:4, 2:4] = 0.004
    _, cm = _score("hm", ell, hm, container)  # z = 5 voxels, the quadrant at max(2, 5)
    assert cm.terms["surface"][0, 0] == pytest.approx(12 * 25 + 4 * 5, abs=1e-3)


def _check_surface_matches_apply(container, shape, hm):
    """On the footprint the surface term is the heightmap after the placement; the cells of
    the bounding box the object leaves free count ``max(scene, z)``."""
    oriented = shape.orientations[0]
    w, d = oriented.footprint
    mask = oriented.mask
    fmap, cm = _score("hm", shape, hm, container, params=StabilityParams(required=False))
    checked = 0
    for ix, iy in zip(*np.nonzero(fmap.feasible), strict=True):
        z = fmap.z[ix, iy]
        after = apply_placement(hm, oriented, ix, iy, z)[ix:ix + w, iy:iy + d]
        free = np.maximum(hm[ix:ix + w, iy:iy + d][~mask].astype(np.float64), z)
        expected = (after[mask].astype(np.float64).sum() + free.sum()) / container.cell_z
        assert cm.terms["surface"][ix, iy] == pytest.approx(expected, abs=1e-2), (ix, iy)
        assert cm.terms["bottom_left"][ix, iy] == ix + iy
        checked += 1
    assert checked > 50


def test_hm_surface_matches_placed_heightmap_for_boxes(container, make_box):
    _check_surface_matches_apply(container, make_box(3, 4, 0.04), _rough_heightmap(container))


def test_hm_surface_matches_placed_heightmap_for_l_shape(container, make_l):
    _check_surface_matches_apply(container, make_l(4, 4, 0.04), _rough_heightmap(container))


# --------------------------------------------------------------------------- MTA


def test_touching_area_of_box_in_empty_container(container, make_box):
    """10x10x10 cm box: bottom 100 cells^2 + 10 cells^2 per wall face cell (10 faces per
    wall): corner 100 + 2 * 100, along one wall 200, middle of the floor 100."""
    box = make_box(10, 10, 0.10)
    hm = container.empty_heightmap()
    fmap = feasibility_map(hm, container, box.orientations[0])
    area = touching_area(box.orientations[0], fmap, _ctx(container, hm))
    assert area[0, 0] == pytest.approx(300.0)
    assert area[22, 22] == pytest.approx(300.0)
    assert area[0, 22] == pytest.approx(300.0)
    assert area[0, 5] == pytest.approx(200.0)
    assert area[11, 22] == pytest.approx(200.0)
    assert area[5, 5] == pytest.approx(100.0)
    _, cm = _score("mta", box, hm, container)
    assert _best(cm) == (0, 0)
    assert cm.terms["touching_area"][0, 0] == pytest.approx(-300.0)
    corner_cost, middle_cost = cm.cost[0, 0], cm.cost[11, 11]
    assert corner_cost < middle_cost


def test_touching_area_counts_neighbour_columns(container, make_box):
    """Next to a 5 cm block the side contact is min(top, block) - bottom per face."""
    box = make_box(10, 10, 0.10)
    hm = container.empty_heightmap()
    hm[5:11, :] = 0.05
    fmap = feasibility_map(hm, container, box.orientations[0])
    area = touching_area(box.orientations[0], fmap, _ctx(container, hm))
    # at (11, 0): floor 100 + the y=0 wall 100 + 10 faces against the 5 cm block * 5
    assert area[11, 0] == pytest.approx(250.0)
    # on top of the block at (5, 0): x in 5..14 -> 6 columns on the block support (z=5 cm);
    # the rest hangs 5 cm above the floor (> 1 cm tolerance); wall contact 10 faces * 10
    assert fmap.z[5, 0] == pytest.approx(0.05, abs=1e-7)
    assert area[5, 0] == pytest.approx(60.0 + 100.0 + 0.0, abs=1e-4)


def test_mta_prefers_corner_of_l_shape_next_to_block(container, make_box):
    """A 2-cell gap between a wall and a 10 cm block along x: a 2x10 box fills it and touches
    the wall, the block and the y wall."""
    box = make_box(2, 10, 0.10)
    hm = container.empty_heightmap()
    hm[2:12, :] = 0.10
    fmap, cm = _score("mta", box, hm, container)
    assert fmap.z[0, 0] == 0.0
    assert _best(cm) == (0, 0)
    # bottom 20 + x wall 10 * 10 + block 10 * 10 + y wall 2 * 10
    assert -cm.terms["touching_area"][0, 0] == pytest.approx(20 + 100 + 100 + 20)


# --------------------------------------------------------------------------- First-Fit


def test_first_fit_first_feasible_in_scan_order(container, make_box):
    hm = container.empty_heightmap()
    hm[:5, :] = 0.30  # full columns: nothing fits for x < 5
    hm[5:8, :4] = 0.30
    box = make_box(3, 3, 0.03)
    fmap, cm = _score("first_fit", box, hm, container)
    assert _best(cm) == (5, 4)
    scan = [(ix, iy) for ix in range(fmap.z.shape[0]) for iy in range(fmap.z.shape[1])
            if fmap.feasible[ix, iy]]
    assert scan[0] == (5, 4)
    order = np.argsort(cm.cost.ravel(), kind="stable")[: len(scan)]
    assert [divmod(int(k), fmap.z.shape[1]) for k in order] == scan


def test_first_fit_orders_buffer_then_x_then_y_then_yaw(container, make_box):
    box = make_box(3, 2, 0.03, yaws=2)
    hm = container.empty_heightmap()
    costs = {}
    for b in range(2):
        for y in range(2):
            _, cm = _score("first_fit", box, hm, container, yaw=y, buffer_index=b)
            costs[b, y] = cm.cost
    assert costs[0, 0][4, 7] < costs[0, 1][4, 7] < costs[0, 0][4, 8] < costs[0, 0][5, 0]
    last_of_first = max(float(c[np.isfinite(c)].max()) for (b, _), c in costs.items() if b == 0)
    assert last_of_first < costs[1, 0][0, 0]


def test_first_fit_buffer_order_with_different_yaw_counts(container, make_box):
    hm = container.empty_heightmap()
    hm[:12, :] = 0.30  # first feasible x is 12 for both
    first = make_box(3, 3, 0.03, name="four_yaws", yaws=4)
    second = make_box(3, 3, 0.03, name="one_yaw", yaws=1)
    _, a = _score("first_fit", first, hm, container, buffer_index=0)
    _, b = _score("first_fit", second, hm, container, buffer_index=1)
    assert _min_finite(a.cost) < _min_finite(b.cost)


# --------------------------------------------------------------------------- Random


def test_random_is_seeded_and_feasible(container, make_box):
    hm = _rough_heightmap(container)
    box = make_box(4, 4, 0.05)
    fmap, a = _score("random", box, hm, container, seed=11)
    _, b = _score("random", box, hm, container, seed=11)
    _, c = _score("random", box, hm, container, seed=12)
    np.testing.assert_array_equal(a.cost, b.cost)
    assert not np.array_equal(a.cost, c.cost)
    picks = set()
    for seed in range(20):
        _, cm = _score("random", box, hm, container, seed=seed)
        ix, iy = _best(cm)
        assert fmap.feasible[ix, iy]
        picks.add((ix, iy))
    assert len(picks) >= 15  # 20 draws over hundreds of feasible positions
    values = a.terms["random"][fmap.feasible]
    assert ((values >= 0) & (values < 1)).all()


# --------------------------------------------------------------------------- SDF-Min


def test_sdf_corner_beats_centre_in_empty_container(container, make_box):
    box = make_box(6, 6, 0.06)
    fmap, cm = _score("sdf", box, container.empty_heightmap(), container)
    tsdf = cm.terms["tsdf"]
    assert tsdf[0, 0] < tsdf[2, 2] < tsdf[13, 13]
    assert tsdf[0, 0] < tsdf[0, 13]  # touching two walls beats touching one
    assert cm.cost[0, 0] < cm.cost[13, 13]
    np.testing.assert_allclose(cm.terms["regularity"][fmap.feasible], 0.0, atol=1e-12)
    np.testing.assert_allclose(cm.terms["height"][fmap.feasible], 0.0)
    ix, iy = _best(cm)
    assert ix in (0, 26) and iy in (0, 26)


def test_sdf_tsdf_term_is_mean_tsdf_over_filled_voxels(container, make_box, make_t):
    hm = _rough_heightmap(container, seed=5)
    tsdf = ContainerTSDF(container, 5.0, "cpu")
    values = tsdf.build(hm).cpu().numpy().astype(np.float64)
    ctx = _ctx(container, hm, method="sdf")
    for shape in (make_box(3, 4, 0.05), make_t(7, 3, 3, 0.05, 0.02)):
        o = shape.orientations[0]
        fmap = feasibility_map(hm, container, o)
        sums = tsdf_column_sums(o, fmap, ctx)
        cm = sdf_min(shape, o, fmap, ctx)
        positions = list(zip(*np.nonzero(fmap.feasible), strict=True))[:: 17]
        assert len(positions) > 5
        for ix, iy in positions:
            z = fmap.z[ix, iy]
            expected = 0.0
            for i, j in zip(*np.nonzero(o.mask), strict=True):
                lo = int(np.rint((z + o.bottom[i, j]) / container.cell_z))
                hi = max(int(np.rint((z + o.top[i, j]) / container.cell_z)), lo + 1)
                expected += values[ix + i, iy + j, lo:hi].sum()
            assert sums[ix, iy] == pytest.approx(expected, abs=1e-3)
            assert cm.terms["tsdf"][ix, iy] == pytest.approx(2.5 * expected / o.voxel_count,
                                                             abs=1e-4)
            assert cm.terms["height"][ix, iy] == pytest.approx(z / container.cell_z)
        assert np.isnan(sums[~fmap.feasible]).all()


def test_sdf_regularity_term(container, make_l, make_bowl):
    hm = container.empty_heightmap()
    ell = make_l(4, 4, 0.04)  # 12 of 16 columns, 20 voxels each
    assert ell.orientations[0].voxel_count == 240
    _, cm = _score("sdf", ell, hm, container)
    assert cm.terms["regularity"][0, 0] == pytest.approx(10.0 * (1 - np.cbrt(240 / 320)))
    bowl = make_bowl(4, 4, 0.04, 0.02)  # 12 rim columns of 20 voxels + 4 of 10
    assert bowl.orientations[0].voxel_count == 280
    _, cm = _score("sdf", bowl, hm, container)
    assert cm.terms["regularity"][0, 0] == pytest.approx(10.0 * (1 - np.cbrt(280 / 320)))


def test_sdf_size_term_prefers_large_box_on_empty_floor(container, make_box):
    hm = container.empty_heightmap()
    large, small = make_box(10, 10, 0.10, name="large"), make_box(4, 4, 0.04, name="small")
    best = {}
    for balance in (False, True):
        for shape in (large, small):
            _, cm = _score("sdf", shape, hm, container, size_balance=balance)
            best[balance, shape.name] = float(np.min(cm.cost))
    # without the size term the small box hugs the corner better (lower mean TSDF) ...
    assert best[False, "small"] < best[False, "large"]
    # ... the size term (delta = 80) flips the choice to the large box
    assert best[True, "large"] < best[True, "small"]
    gap = 80 * (np.cbrt(5000 / 153600) - np.cbrt(320 / 153600))
    assert best[True, "small"] - best[True, "large"] == pytest.approx(
        gap - (best[False, "large"] - best[False, "small"]), abs=1e-9)


def test_sdf_weights_scale_terms(container, make_box):
    box = make_box(4, 4, 0.04)
    hm = np.full(container.grid_shape, 0.02, dtype=F32)
    _, base = _score("sdf", box, hm, container)
    _, scaled = _score("sdf", box, hm, container,
                       weights=SdfWeights(alpha=5.0, beta=10.0, gamma=3.0, delta=80.0))
    np.testing.assert_allclose(scaled.terms["tsdf"], 2 * base.terms["tsdf"], rtol=1e-12)
    np.testing.assert_allclose(scaled.terms["height"], 3 * base.terms["height"], rtol=1e-12)
    assert base.terms["height"][0, 0] == pytest.approx(10.0)


def test_random_and_first_fit_have_no_size_term(container, make_box):
    box = make_box(4, 4, 0.04)
    hm = container.empty_heightmap()
    for fn in (random_fit, first_fit):
        fmap = feasibility_map(hm, container, box.orientations[0])
        ctx = _ctx(container, hm, size_balance=True)
        assert set(fn(box, box.orientations[0], fmap, ctx).terms) in ({"random"}, {"scan_order"})
    for fn in (dblf, heightmap_min, max_touching_area):
        fmap = feasibility_map(hm, container, box.orientations[0])
        assert "size_balance" in fn(box, box.orientations[0], fmap,
                                    _ctx(container, hm, size_balance=True)).terms
