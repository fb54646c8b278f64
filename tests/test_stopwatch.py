"""Wall-clock totals per category for the benchmarks."""

from __future__ import annotations

from twin.stopwatch import Stopwatch


def test_stopwatch_totals_taken_and_added_back() -> None:
    watch = Stopwatch()
    with watch.measure("render"):
        pass
    with watch.measure("render"):
        pass
    taken = watch.take()
    assert set(taken) == {"render"} and taken["render"] >= 0.0 and watch.take() == {}
    watch.add(taken)
    watch.add({"ik": 0.5})
    assert watch.take() == {"render": taken["render"], "ik": 0.5}
