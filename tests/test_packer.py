"""Packer step API: propose / commit, buffer settings and input validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, ObjectTooLargeError, PlannerError, UnknownNameError
from planner.feasibility import apply_placement, feasibility_map, validate_heightmap
from planner.packer import ORDERS, Packer, PackerConfig, Proposal
from planner.placement import Placement

F32 = np.float32


def _packer(container, method="dblf", order="fixed", **kw):
    return Packer(container, PackerConfig(method=method, order=order, device="cpu", **kw))


def _pit_heightmap(container):
    """25 cm everywhere except a 12 x 12 pit at the floor, x and y in [10, 22)."""
    hm = np.full(container.grid_shape, 0.25, dtype=F32)
    hm[10:22, 10:22] = 0.0
    return hm


# --------------------------------------------------------------------------- propose


@pytest.mark.parametrize("method", ["dblf", "hm", "mta", "sdf", "first_fit", "random"])
def test_propose_ranks_candidates_and_keeps_maps(container, make_box, method):
    shape = make_box(4, 3, 0.05, name="b", yaws=2)
    hm = container.empty_heightmap()
    hm[:8, :8] = 0.04
    packer = _packer(container, method)
    proposal = packer.propose(hm, [shape])
    assert isinstance(proposal, Proposal)
    assert len(proposal.candidates) == 10  # top_k
    assert proposal.chosen == proposal.candidates[0]
    costs = [c.cost for c in proposal.candidates]
    assert costs == sorted(costs)
    assert len({(c.yaw_index, c.ix, c.iy) for c in proposal.candidates}) == 10
    assert [(m.buffer_index, m.yaw_index) for m in proposal.score_maps] == [(0, 0), (0, 1)]
    for m in proposal.score_maps:
        o = shape.orientations[m.yaw_index]
        fmap = feasibility_map(proposal.heightmap, container, o)
        assert m.object_name == "b" and m.yaw == pytest.approx(m.yaw_index * math.pi / 2)
        assert m.cost.shape == m.z.shape == fmap.z.shape
        assert m.cost.dtype == np.float32
        np.testing.assert_array_equal(np.isinf(m.cost), ~fmap.feasible)
        np.testing.assert_allclose(m.z, fmap.z, atol=1e-7)
        assert m.terms and all(v.shape == m.cost.shape for v in m.terms.values())
    best_in_maps = min(float(np.min(m.cost)) for m in proposal.score_maps)
    assert proposal.chosen.cost == pytest.approx(best_in_maps, rel=1e-6, abs=1e-6)
    for c in proposal.candidates:
        m = proposal.score_maps[c.yaw_index]
        assert m.cost[c.ix, c.iy] == pytest.approx(c.cost, rel=1e-6, abs=1e-6)
        assert m.z[c.ix, c.iy] == pytest.approx(c.z, abs=1e-7)
    assert set(proposal.timings) >= {"tsdf", "score", "total"}
    assert all(v >= 0 for v in proposal.timings.values())


def test_placement_pose_fields(container, make_box):
    shape = make_box(4, 6, 0.05, name="b", yaws=2)
    hm = np.full(container.grid_shape, 0.02, dtype=F32)
    proposal = _packer(container, "dblf").propose(hm, [shape])
    chosen = proposal.chosen
    assert (chosen.buffer_index, chosen.object_name, chosen.ix, chosen.iy) == (0, "b", 0, 0)
    assert chosen.z == pytest.approx(0.02, abs=1e-7)
    o = shape.orientations[chosen.yaw_index]
    assert chosen.position == pytest.approx((o.origin[0], o.origin[1], 0.02 + o.origin[2]))
    w, x, y, z = chosen.quaternion
    assert w == pytest.approx(math.cos(chosen.yaw / 2)) and z == pytest.approx(
        math.sin(chosen.yaw / 2))
    assert x == y == 0.0
    record = chosen.to_dict()
    assert record["ix"] == 0 and record["object_name"] == "b" and len(record["quaternion"]) == 4


def test_top_k_and_keep_maps(container, make_box):
    shape = make_box(3, 3, 0.03, yaws=2)
    proposal = _packer(container, "dblf", top_k=3, keep_maps=False).propose(
        container.empty_heightmap(), [shape])
    assert len(proposal.candidates) == 3
    assert proposal.score_maps == ()
    assert [(c.ix, c.iy) for c in proposal.candidates][:1] == [(0, 0)]


def test_propose_returns_validated_heightmap(container, make_box):
    hm = np.zeros(container.grid_shape, dtype=np.float64)
    hm[3, 3] = 0.9  # above the rim: clipped
    proposal = _packer(container).propose(hm, [make_box(2, 2, 0.02)])
    assert proposal.heightmap.dtype == np.float32
    assert proposal.heightmap[3, 3] == pytest.approx(0.30)


def test_nothing_fits_gives_no_candidates(container, make_box):
    full = np.full(container.grid_shape, 0.30, dtype=F32)
    proposal = _packer(container, "dblf").propose(full, [make_box(3, 2, 0.03, yaws=2)])
    assert proposal.chosen is None and proposal.candidates == ()
    assert len(proposal.score_maps) == 2
    assert all(np.isinf(m.cost).all() for m in proposal.score_maps)
    # a square's quarter turn is a copy of its first yaw: one map
    square = _packer(container, "dblf").propose(full, [make_box(3, 3, 0.03, yaws=2)])
    assert len(square.score_maps) == 1


# --------------------------------------------------------------------------- buffer orders


def test_fixed_order_only_evaluates_first(container, make_box):
    first = make_box(20, 20, 0.20, name="first")
    second = make_box(4, 4, 0.04, name="second")
    hm = _pit_heightmap(container)  # `first` fits nowhere, `second` fits in the pit
    proposal = _packer(container, "dblf", "fixed").propose(hm, [first, second])
    assert proposal.chosen is None
    assert {m.buffer_index for m in proposal.score_maps} == {0}
    proposal = _packer(container, "dblf", "fixed").propose(hm, [second, first])
    assert proposal.chosen.object_name == "second"
    assert all(c.buffer_index == 0 for c in proposal.candidates)
    assert {m.object_name for m in proposal.score_maps} == {"second"}


def test_decreasing_picks_largest_that_fits(container, make_box):
    small = make_box(2, 2, 0.02, name="small")
    large = make_box(20, 20, 0.20, name="large")  # does not fit on the 25 cm shelf or pit
    medium = make_box(10, 10, 0.10, name="medium")
    proposal = _packer(container, "dblf", "decreasing").propose(
        _pit_heightmap(container), [small, large, medium])
    assert proposal.chosen.buffer_index == 2 and proposal.chosen.object_name == "medium"
    assert (proposal.chosen.ix, proposal.chosen.iy, proposal.chosen.z) == (10, 10, 0.0)
    # evaluated by bounding-box volume, stopping at the first object that fits
    assert [m.object_name for m in proposal.score_maps] == ["large", "medium"]
    assert all(c.buffer_index == 2 for c in proposal.candidates)


def test_decreasing_on_empty_floor_takes_the_biggest(container, make_box):
    buffer = [make_box(3, 3, 0.03, name="s"), make_box(5, 5, 0.05, name="m"),
              make_box(8, 8, 0.08, name="l"), make_box(6, 6, 0.06, name="m2")]
    proposal = _packer(container, "hm", "decreasing").propose(container.empty_heightmap(), buffer)
    assert proposal.chosen.object_name == "l" and proposal.chosen.buffer_index == 2
    assert [m.object_name for m in proposal.score_maps] == ["l"]


def test_decreasing_ties_keep_buffer_order(container, make_box):
    buffer = [make_box(3, 3, 0.03, name="s"), make_box(5, 5, 0.05, name="m1"),
              make_box(5, 5, 0.05, name="m2")]
    proposal = _packer(container, "dblf", "decreasing").propose(container.empty_heightmap(),
                                                               buffer)
    assert proposal.chosen.object_name == "m1"


def test_controllable_considers_all(container, make_box):
    small = make_box(2, 2, 0.02, name="small")
    large = make_box(20, 20, 0.20, name="large")
    medium = make_box(10, 10, 0.10, name="medium")
    proposal = _packer(container, "dblf", "controllable").propose(
        _pit_heightmap(container), [small, large, medium])
    assert {m.buffer_index for m in proposal.score_maps} == {0, 1, 2}
    # size term: 80 * (1 - cbrt(V / XYZ)): medium 54.5 beats small 69.0 (both at z = 0),
    # plus i + j = 20 cells at the pit's corner (10, 10)
    assert proposal.chosen.object_name == "medium"
    assert proposal.chosen.cost == pytest.approx(80 * (1 - np.cbrt(5000 / 153600)) + 20,
                                                 abs=1e-4)
    # the 9 positions of medium in the pit (74.5 to 78.5) rank before small (69.0 + 20)
    names = [c.object_name for c in proposal.candidates]
    assert names == ["medium"] * 9 + ["small"]


def test_controllable_mixes_objects_in_candidates(container, make_box):
    a = make_box(4, 4, 0.04, name="a")
    b = make_box(4, 4, 0.04, name="b")
    proposal = _packer(container, "first_fit", "controllable", top_k=5).propose(
        container.empty_heightmap(), [a, b])
    assert proposal.chosen.object_name == "a"
    assert [(c.ix, c.iy) for c in proposal.candidates] == [(0, i) for i in range(5)]


def test_first_fit_controllable_respects_buffer_order(container, make_box):
    hm = container.empty_heightmap()
    hm[:12, :] = 0.30
    first = make_box(3, 3, 0.03, name="four", yaws=4)
    second = make_box(3, 3, 0.03, name="one", yaws=1)
    proposal = _packer(container, "first_fit", "controllable").propose(hm, [first, second])
    assert proposal.chosen.object_name == "four"


def test_random_packer_is_seeded(container, make_box):
    shape = make_box(4, 4, 0.04, yaws=2)
    hm = container.empty_heightmap()
    hm[5:20, 5:20] = 0.1

    def picks(seed):
        packer = _packer(container, "random", seed=seed)
        return [(c.yaw_index, c.ix, c.iy) for c in packer.propose(hm, [shape]).candidates]

    assert picks(3) == picks(3)
    assert len({tuple(picks(s)) for s in range(5)}) == 5
    valid = validate_heightmap(hm, container)
    fmaps = [feasibility_map(valid, container, o) for o in shape.orientations]
    for s in range(10):
        for yaw, ix, iy in picks(s):
            assert fmaps[yaw].feasible[ix, iy]


def test_sdf_packer_prefers_a_corner(container, make_box):
    packer = _packer(container, "sdf")
    proposal = packer.propose(container.empty_heightmap(), [make_box(6, 6, 0.06)])
    chosen = proposal.chosen
    assert chosen.ix in (0, 26) and chosen.iy in (0, 26) and chosen.z == 0.0
    assert packer.tsdf is not None
    assert set(proposal.score_maps[0].terms) == {"tsdf", "regularity", "height"}
    assert _packer(container, "dblf").tsdf is None


# --------------------------------------------------------------------------- commit


def test_commit_returns_heightmap_with_object(container, make_box, make_t):
    hm = container.empty_heightmap()
    hm[:4, :] = 0.03
    packer = _packer(container, "dblf")
    for shape in (make_box(5, 3, 0.05, yaws=2), make_t(7, 3, 3, 0.05, 0.02, yaws=2)):
        proposal = packer.propose(hm, [shape])
        chosen = proposal.chosen
        after = packer.commit(chosen)
        o = shape.orientations[chosen.yaw_index]
        expected = apply_placement(proposal.heightmap, o, chosen.ix, chosen.iy, chosen.z)
        np.testing.assert_array_equal(after, expected)
        w, d = o.footprint
        region = after[chosen.ix:chosen.ix + w, chosen.iy:chosen.iy + d]
        np.testing.assert_allclose(region, chosen.z + o.top, atol=1e-7)
        hm = after
    # a non-chosen candidate of the last proposal can be committed too
    other = proposal.candidates[3]
    expected = apply_placement(proposal.heightmap, shape.orientations[other.yaw_index],
                               other.ix, other.iy, other.z)
    np.testing.assert_array_equal(packer.commit(other), expected)


def test_commit_before_propose(container, make_box):
    placement = Placement(0, "b", 0, 0.0, 0, 0, 0.0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(PlannerError, match="before propose"):
        _packer(container).commit(placement)


def test_commit_foreign_placement(container, make_box):
    a, b = make_box(3, 3, 0.03, name="a"), make_box(3, 3, 0.03, name="b")
    packer, other = _packer(container), _packer(container)
    packer.propose(container.empty_heightmap(), [a])
    foreign = other.propose(container.empty_heightmap(), [b]).chosen
    with pytest.raises(PlannerError, match="'b'"):
        packer.commit(foreign)
    out_of_range = Placement(3, "a", 0, 0.0, 0, 0, 0.0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(PlannerError):
        packer.commit(out_of_range)
    negative = Placement(-1, "a", 0, 0.0, 0, 0, 0.0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(PlannerError):
        packer.commit(negative)
    off_grid = Placement(0, "a", 0, 0.0, 31, 0, 0.0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(PlannerError):
        packer.commit(off_grid)


def test_commit_rejects_unknown_yaw(container, make_box):
    packer = _packer(container)
    packer.propose(container.empty_heightmap(), [make_box(3, 3, 0.03, name="a", yaws=2)])
    bad = Placement(0, "a", 5, 0.0, 0, 0, 0.0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(PlannerError):
        packer.commit(bad)


# --------------------------------------------------------------------------- bad inputs


def test_empty_buffer(container):
    with pytest.raises(InvalidInputError, match="buffer"):
        _packer(container).propose(container.empty_heightmap(), [])


@pytest.mark.parametrize(("dims", "message"), [((33, 4, 0.05), "floor"),
                                               ((4, 4, 0.31), "tall")])
def test_object_larger_than_container(container, make_box, dims, message):
    too_big = make_box(*dims, name="huge")
    with pytest.raises(ObjectTooLargeError, match="huge") as info:
        _packer(container).propose(container.empty_heightmap(), [too_big])
    assert message in str(info.value)
    # an oversized object anywhere in the buffer is reported
    with pytest.raises(ObjectTooLargeError):
        _packer(container, order="controllable").propose(
            container.empty_heightmap(), [make_box(2, 2, 0.02), too_big])


def test_rotated_fit_is_enough(container, make_box):
    """A 4 x 33 footprint in a 40 x 32 container fits only after the quarter turn."""
    wide = ContainerSpec(0.40, 0.32, 0.30)
    shape = make_box(4, 33, 0.05, yaws=2)
    proposal = _packer(wide, "dblf").propose(wide.empty_heightmap(), [shape])
    assert proposal.chosen.yaw_index == 1
    assert [m.yaw_index for m in proposal.score_maps] == [1]


def test_object_rasterised_at_other_resolution(container, make_shape):
    coarse = make_shape(np.full((2, 2), 0.04), np.zeros((2, 2)), cell=0.02)
    with pytest.raises(InvalidInputError, match="rasterised"):
        _packer(container).propose(container.empty_heightmap(), [coarse])


@pytest.mark.parametrize("bad", [
    np.full((32, 32), np.nan),
    np.zeros((32, 31)),
    np.zeros((31, 32)),
    np.full((32, 32), -0.5),
    np.full((32, 32), "x"),
])
def test_bad_heightmap(container, make_box, bad):
    with pytest.raises(InvalidInputError):
        _packer(container).propose(bad, [make_box(2, 2, 0.02)])


def test_bad_heightmap_names_the_problem(container, make_box):
    hm = container.empty_heightmap()
    hm[4, 5] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        _packer(container).propose(hm, [make_box(2, 2, 0.02)])
    with pytest.raises(InvalidInputError, match="shape"):
        _packer(container).propose(np.zeros((3, 3)), [make_box(2, 2, 0.02)])


# --------------------------------------------------------------------------- config


def test_config_defaults():
    cfg = PackerConfig()
    assert (cfg.method, cfg.order, cfg.buffer_size, cfg.top_k) == ("sdf", "fixed", 5, 10)
    assert cfg.capacity == 1
    assert PackerConfig(order="controllable", buffer_size=4).capacity == 4
    assert ORDERS == ("fixed", "decreasing", "controllable")


def test_config_unknown_order_lists_orders():
    with pytest.raises(UnknownNameError) as info:
        PackerConfig(order="sorted")
    for name in ORDERS:
        assert name in str(info.value)


def test_config_unknown_method_lists_methods():
    with pytest.raises(UnknownNameError, match="dblf") as info:
        PackerConfig(method="bogus")
    assert "'bogus'" in str(info.value)


@pytest.mark.parametrize("kwargs", [
    {"buffer_size": 0}, {"buffer_size": -2}, {"buffer_size": 2.5}, {"buffer_size": "5"},
    {"top_k": 0}, {"truncation": 0.0}, {"truncation": -1.0}, {"truncation": float("nan")},
])
def test_config_invalid_values(kwargs):
    with pytest.raises(InvalidInputError) as info:
        PackerConfig(**kwargs)
    assert next(iter(kwargs)) in str(info.value)


@pytest.mark.parametrize("kwargs", [{"buffer_size": True}, {"top_k": 2.5}])
def test_config_rejects_non_integer_counts(kwargs):
    with pytest.raises(InvalidInputError):
        PackerConfig(**kwargs)


def test_unknown_device_is_reported(container):
    with pytest.raises(InvalidInputError, match="device"):
        Packer(container, PackerConfig(method="sdf", device="warp-drive"))
