"""Geometric episodes: buffer management, stop rules, replay and metrics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner.episode import EpisodeState, ExecutionOutcome, GeometricExecutor, run_episode
from planner.feasibility import apply_placement
from planner.metrics import compute_metrics
from planner.packer import Packer, PackerConfig


def _config(method="dblf", order="fixed", buffer_size=5, **kw):
    return PackerConfig(method=method, order=order, buffer_size=buffer_size, device="cpu", **kw)


def _random_boxes(make_box, n, seed):
    rng = np.random.default_rng(seed)
    boxes = []
    for i in range(n):
        w, d = (int(v) for v in rng.integers(4, 15, 2))
        h = int(rng.integers(20, 81)) * 0.002
        boxes.append(make_box(w, d, h, name=f"box{i:02d}", yaws=2))
    return boxes


@pytest.mark.parametrize("method", ["dblf", "hm", "mta", "sdf", "first_fit"])
@pytest.mark.parametrize("order", ["fixed", "decreasing", "controllable"])
def test_random_box_episode_invariants(container, make_box, method, order):
    seq = _random_boxes(make_box, 40, seed=2024)
    by_name = {s.name: s for s in seq}
    seen = []
    result = run_episode(seq, container, _config(method, order, buffer_size=3),
                         on_step=lambda rec, hm: seen.append((rec, hm.copy())))
    # on_step: once per step, in order, with the heightmap after the step
    assert [rec for rec, _ in seen] == list(result.steps)
    assert [rec.step for rec in result.steps] == list(range(len(result.steps)))
    # replay: the final heightmap is the successive apply_placement of the chosen poses
    hm = container.empty_heightmap()
    for (_, after), step in zip(seen, result.steps, strict=True):
        np.testing.assert_array_equal(step.proposal.heightmap, hm)
        if step.placement is not None:
            assert step.success and step.outcome is not None
            assert step.placement.object_name in step.buffer
            o = by_name[step.placement.object_name].orientations[step.placement.yaw_index]
            hm = apply_placement(hm, o, step.placement.ix, step.placement.iy, step.placement.z)
            assert step.failed_objects == ()
        else:
            assert not step.success and step.outcome is None and step.failed_objects
        np.testing.assert_array_equal(after, hm)
    np.testing.assert_array_equal(result.heightmap, hm)
    # bookkeeping: every object is packed, failed or never reached, each at most once
    assert len(set(result.packed)) == len(result.packed)
    assert not set(result.packed) & set(result.failed)
    assert set(result.packed) | set(result.failed) <= set(by_name)
    packed_volume = sum(by_name[n].volume for n in result.packed)
    assert result.metrics.packed_volume == pytest.approx(packed_volume, rel=1e-12)
    assert result.metrics.count == len(result.packed) > 0
    assert result.metrics.failed == len(result.failed)
    # stop rule
    reached = len(result.packed) + len(result.failed)
    assert reached < len(seq)  # the container fills up before the sequence ends
    if order == "fixed":
        assert len(result.failed) == 3
        assert all(len(s.buffer) == 1 for s in result.steps)
    else:
        assert result.steps[-1].placement is None
        assert set(result.steps[-1].failed_objects) == set(result.failed)
        assert all(len(s.buffer) <= 3 for s in result.steps)
    assert result.heightmap.max() <= container.height + 1e-6


def test_fixed_order_stops_after_k_failures(container, make_box):
    """30x30x10 cm slabs stack three high; 25 cm towers never fit once a slab is in."""
    slab = [make_box(30, 30, 0.10, name=f"slab{i}") for i in range(4)]
    tower = [make_box(10, 10, 0.25, name=f"tower{i}") for i in range(4)]
    seq = [slab[0], tower[0], slab[1], tower[1], slab[2], tower[2], slab[3], tower[3]]
    result = run_episode(seq, container, _config("dblf", "fixed", buffer_size=3))
    assert result.packed == ("slab0", "slab1", "slab2")
    assert result.failed == ("tower0", "tower1", "tower2")
    assert len(result.steps) == 6
    assert [s.success for s in result.steps] == [True, False] * 3
    assert [s.failed_objects for s in result.steps[1::2]] == [("tower0",), ("tower1",),
                                                               ("tower2",)]
    assert [s.placement.z for s in result.steps[::2]] == pytest.approx([0.0, 0.10, 0.20],
                                                                       abs=1e-6)
    assert result.metrics.max_height == pytest.approx(0.30, abs=1e-6)


def test_fixed_order_keeps_going_until_k_failures(container, make_box):
    seq = [make_box(30, 30, 0.10, name=f"slab{i}") for i in range(10)]
    result = run_episode(seq, container, _config("dblf", "fixed", buffer_size=2))
    assert result.packed == ("slab0", "slab1", "slab2")
    assert result.failed == ("slab3", "slab4")
    assert len(result.steps) == 5


def test_buffer_modes_stop_when_nothing_fits(container, make_box):
    """Buffer of 4 slabs: three are packed, then the two left in the buffer fail together
    and the episode ends although fewer than K = 4 objects failed."""
    seq = [make_box(30, 30, 0.10, name=f"slab{i}") for i in range(5)]
    for order in ("decreasing", "controllable"):
        result = run_episode(seq, container, _config("dblf", order, buffer_size=4))
        assert len(result.packed) == 3
        assert len(result.failed) == 2
        assert set(result.failed) | set(result.packed) == {s.name for s in seq}
        last = result.steps[-1]
        assert last.placement is None and set(last.failed_objects) == set(result.failed)
        assert len(result.steps) == 4
        assert result.steps[0].buffer == ("slab0", "slab1", "slab2", "slab3")
        assert result.steps[1].buffer == ("slab1", "slab2", "slab3", "slab4")


def test_buffer_mode_stops_without_reading_the_rest(container, make_box):
    seq = [make_box(30, 30, 0.10, name=f"slab{i}") for i in range(8)]
    result = run_episode(seq, container, _config("dblf", "decreasing", buffer_size=3))
    assert len(result.packed) == 3
    assert len(result.failed) == 3
    assert {"slab6", "slab7"}.isdisjoint(result.packed + result.failed)


def test_decreasing_episode_packs_largest_first(container, make_box):
    seq = [make_box(4, 4, 0.04, name="s"), make_box(8, 8, 0.08, name="l"),
           make_box(6, 6, 0.06, name="m"), make_box(2, 2, 0.02, name="xs")]
    result = run_episode(seq, container, _config("dblf", "decreasing", buffer_size=3))
    assert result.packed == ("l", "m", "s", "xs")
    assert result.failed == ()


@pytest.mark.parametrize("order", ["fixed", "controllable"])
def test_max_objects(container, make_box, order):
    seq = _random_boxes(make_box, 20, seed=1)
    result = run_episode(seq, container, _config("dblf", order, buffer_size=3), max_objects=4)
    assert len(result.packed) == 4
    assert result.steps[-1].success
    assert run_episode(seq, container, _config("dblf", order), max_objects=0).steps == ()


def test_sequence_exhausted(container, make_box):
    seq = _random_boxes(make_box, 3, seed=5)
    result = run_episode(seq, container, _config("dblf", "controllable", buffer_size=5))
    assert set(result.packed) == {s.name for s in seq}
    assert len(result.steps) == 3
    empty = run_episode([], container, _config())
    assert empty.steps == () and empty.packed == () and empty.metrics.count == 0
    assert empty.metrics.compactness == 0.0 and empty.metrics.success_rate == 0.0


def test_metrics_recomputed_by_hand(container, make_box):
    seq = _random_boxes(make_box, 30, seed=77)
    by_name = {s.name: s for s in seq}
    result = run_episode(seq, container, _config("hm", "fixed", buffer_size=2))
    m = result.metrics
    hm = result.heightmap.astype(np.float64)
    volume = sum(by_name[n].volume for n in result.packed)
    max_height = hm.max()
    assert m.max_height == pytest.approx(max_height)
    assert m.compactness == pytest.approx(volume / (max_height * 0.32 * 0.32), rel=1e-6)
    assert m.pyramidality == pytest.approx(volume / (hm.sum() * 1e-4), rel=1e-6)
    assert m.success_rate == pytest.approx(len(result.packed) / (len(result.packed)
                                                                 + len(result.failed)))
    assert 0 < m.compactness <= 1 + 1e-9 and 0 < m.pyramidality <= 1 + 1e-6
    times = [s.plan_time for s in result.steps]
    assert m.time_per_object == pytest.approx(np.mean(times))
    assert m.time_median == pytest.approx(np.median(times))
    assert m.time_p95 == pytest.approx(np.percentile(times, 95))
    assert m.to_dict()["count"] == len(result.packed)


def test_compute_metrics_known_values(container):
    hm = container.empty_heightmap()
    hm[:10, :10] = 0.10  # 1000 cm^3 under the heightmap, 10 cm max height
    m = compute_metrics(container, hm, [0.0004, 0.0002], failed=2, decision_times=[1.0, 3.0])
    assert m.packed_volume == pytest.approx(0.0006)
    assert m.compactness == pytest.approx(0.0006 / (0.10 * 0.1024))
    assert m.pyramidality == pytest.approx(0.0006 / 0.001, rel=1e-6)
    assert m.count == 2 and m.failed == 2 and m.success_rate == 0.5
    assert m.time_per_object == 2.0 and m.time_median == 2.0
    assert m.time_p95 == pytest.approx(2.9)
    empty = compute_metrics(container, container.empty_heightmap(), [], 0, [])
    assert (empty.compactness, empty.pyramidality, empty.success_rate) == (0.0, 0.0, 0.0)
    assert empty.time_p95 == 0.0


class _LosingExecutor(GeometricExecutor):
    """Loses every second object (the heightmap stays as it was)."""

    def __init__(self):
        self.calls = 0

    def execute(self, shape, placement, proposal):
        self.calls += 1
        if self.calls % 2 == 0:
            return ExecutionOutcome(heightmap=proposal.heightmap, success=False,
                                    info={"lost": shape.name})
        return super().execute(shape, placement, proposal)


def test_lost_objects_count_as_failures_but_do_not_end_the_episode(container, make_box):
    seq = [make_box(4, 4, 0.04, name=f"b{i}") for i in range(10)]
    result = run_episode(seq, container, _config("dblf", "fixed", buffer_size=2),
                         executor=_LosingExecutor())
    # K=2, yet 5 losses: only objects the planner cannot place end an episode (the paper).
    assert result.packed == ("b0", "b2", "b4", "b6", "b8")
    assert result.failed == ("b1", "b3", "b5", "b7", "b9")
    assert [s.success for s in result.steps] == [True, False] * 5
    assert result.steps[1].failed_objects == ("b1",)
    assert result.steps[1].placement is not None
    assert result.steps[1].outcome.info == {"lost": "b1"}
    assert result.steps[-1].state.lost == result.failed
    assert result.metrics.success_rate == 0.5
    np.testing.assert_array_equal(result.steps[1].outcome.heightmap,
                                  result.steps[1].proposal.heightmap)


def test_unplaceable_objects_still_end_an_episode_with_losses(container, make_box):
    small = [make_box(4, 4, 0.04, name=f"b{i}") for i in range(4)]
    huge = [make_box(30, 30, 0.29, name=f"slab{i}") for i in range(3)]
    seq = [*small, *huge, make_box(4, 4, 0.04, name="late")]
    result = run_episode(seq, container, _config("dblf", "fixed", buffer_size=2),
                         executor=_LosingExecutor())
    assert result.packed == ("b0", "b2")
    assert result.steps[-1].state.lost == ("b1", "b3")
    assert result.failed == ("b1", "b3", "slab0", "slab1")  # K=2 unplaceable: stop
    assert "late" not in result.packed + result.failed


def test_episode_state_round_trip_keeps_lost_objects(container, make_box):
    seq = [make_box(4, 4, 0.04, name=f"b{i}") for i in range(4)]
    result = run_episode(seq, container, _config("dblf", "fixed", buffer_size=2),
                         executor=_LosingExecutor())
    state = result.steps[-1].state
    again = EpisodeState.from_dict(json.loads(json.dumps(state.to_dict())), state.heightmap)
    assert again == state and again.lost == ("b1", "b3")
    legacy = {k: v for k, v in state.to_dict().items() if k != "lost"}  # runs before "lost"
    assert EpisodeState.from_dict(legacy, state.heightmap).lost == ()


def test_episode_is_deterministic(container, make_box):
    seq = _random_boxes(make_box, 25, seed=9)
    for method in ("random", "sdf"):
        a = run_episode(seq, container, _config(method, "controllable", buffer_size=3, seed=4))
        b = run_episode(seq, container, _config(method, "controllable", buffer_size=3, seed=4))
        assert a.packed == b.packed
        assert [s.placement for s in a.steps] == [s.placement for s in b.steps]
        np.testing.assert_array_equal(a.heightmap, b.heightmap)


def test_given_packer_config_wins(container, make_box):
    seq = [make_box(30, 30, 0.10, name=f"slab{i}") for i in range(10)]
    packer = Packer(container, _config("dblf", "fixed", buffer_size=1))
    result = run_episode(seq, container, _config("dblf", "fixed", buffer_size=4), packer=packer)
    assert result.config.buffer_size == 1
    assert len(result.failed) == 1 and len(result.packed) == 3
