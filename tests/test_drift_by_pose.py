"""benchmarks.drift_by_pose: settling split by pose, and one method against another."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.drift_by_pose import pose_drift, settling_difference
from planner.metrics import PackingMetrics
from sdfpack.bench_records import CaseRecord, TwinMetrics


def _record(method: str, case: int, drifts: list[float], lying: list[bool]) -> CaseRecord:
    realised = sum(d <= 0.01 for d in drifts)
    twin = TwinMetrics(
        placements=len(drifts), realised=realised, realised_share=realised / len(drifts),
        lost=0, set_aside=0, left_at_end=0, drift_median=0.0, drift_p95=0.0, drift_max=0.0,
        tilt_p95=0.0, failed_picks=0, unreachable=0, wall_hits=0, time_plan=0.0,
        time_scan=0.0, time_settle=0.0, time_rehearse=0.0, time_other=0.0,
        time_per_decision=0.0, episode_time=0.0, cell_build_time=0.0, drifts=tuple(drifts),
        tilts=(0.0,) * len(drifts), lying=tuple(lying))
    metrics = PackingMetrics(packed_volume=0.01, compactness=0.5, pyramidality=0.5, count=4,
                             failed=0, success_rate=1.0, max_height=0.1, time_per_object=0.01,
                             time_median=0.01, time_p95=0.01)
    return CaseRecord(method=method, order="fixed", buffer=5, case=case, objects=4,
                      metrics=metrics, wall_time=1.0, plan_times=(0.01,), mode="physics",
                      twin=twin)


def test_the_split_and_the_difference_count_the_right_placements() -> None:
    # every case: sdf realises 4 of 4; sdf_poses 3 of 4, its drifting placement the lying one
    records = [_record("sdf", c, [0.001] * 4, [False] * 4) for c in range(6)]
    records += [_record("sdf_poses", c, [0.001, 0.001, 0.001, 0.03], [False] * 3 + [True])
                for c in range(6)]

    lying = pose_drift(records, "fixed", "sdf_poses", lying=True)
    upright = pose_drift(records, "fixed", "sdf_poses", lying=False)
    assert (lying.placements, upright.placements) == (6, 18)
    assert lying.realised_share == 0.0 and upright.realised_share == 1.0
    assert lying.drift_max == pytest.approx(0.03)

    found = settling_difference(records, "fixed", "sdf_poses", "sdf", resamples=200)
    assert found.cases == 6
    assert found.realised == pytest.approx(-0.25)
    assert found.realised_ci == pytest.approx((-0.25, -0.25))  # alike cases: no spread
    assert found.drift_p95 > 0.02
    assert settling_difference(records, "controllable", "sdf_poses", "sdf") is None
    assert not math.isnan(found.drift_p95_ci[0])


def test_the_interval_of_the_mean_change_resamples_whole_cases() -> None:
    from benchmarks.paired import mean_change_interval

    old = np.array([10.0, 20.0, 30.0, 40.0])
    assert mean_change_interval(old * 1.05, old) == pytest.approx((5.0, 5.0))
    low, high = mean_change_interval(old + np.array([4.0, -2.0, 3.0, -1.0]), old)
    # the mean rises by 4 / 100 = 4 %; a resample of whole cases stays within their spread
    assert -10.0 <= low < 4.0 < high <= 40.0
