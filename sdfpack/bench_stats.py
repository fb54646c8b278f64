"""Statistics of benchmark case records: the rows of the results and timing tables, the
volume change against DBLF and Student's t confidence intervals."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.heuristics import METHOD_LABELS
from sdfpack.bench_records import CaseRecord

METHOD_ORDER: tuple[str, ...] = tuple(METHOD_LABELS)
"""Row order of the tables (as in the paper, the ablation rows last)."""

ORDER_TITLES: dict[str, str] = {
    "fixed": "Fixed packing order (paper Table I)",
    "decreasing": "Buffer in bounding-box-volume-decreasing order (paper Table II)",
    "controllable": "Controllable order: object and placement chosen jointly (paper Table III)",
}
BASELINE = "dblf"

# Two-sided 97.5% quantiles of Student's t for 1..30 degrees of freedom.
_T975 = (12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
         2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
         2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423)
_Z975 = 1.959964


def t_quantile_975(df: int) -> float:
    """Two-sided 95% quantile of Student's t with ``df`` degrees of freedom.

    Exact to four decimals from a table up to 30, then the Cornish-Fisher expansion around
    the normal quantile (error below 1e-4).
    """
    if df < 1:
        return math.nan
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """Mean and 95% confidence half-width (Student's t) of ``values``.

    Returns:
        ``(mean, half_width)``; the half-width is NaN for fewer than two values.
    """
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        return math.nan, math.nan
    mean = float(data.mean())
    if data.size < 2:
        return mean, math.nan
    sem = float(data.std(ddof=1)) / math.sqrt(data.size)
    return mean, t_quantile_975(data.size - 1) * sem


@dataclass(frozen=True)
class MethodRow:
    """One row of a results table (volumes in [m^3], times in [s])."""

    method: str
    cases: int
    volume_mean: float
    volume_ci: float
    volume_change: float | None
    paired_cases: int
    compactness: float
    count: float
    time_per_object: float


def _volume_change(mine: dict[int, CaseRecord],
                   base: dict[int, CaseRecord]) -> tuple[float | None, int]:
    common = sorted(set(mine) & set(base))
    if not common:
        return None, 0
    base_total = sum(base[c].metrics.packed_volume for c in common)
    if base_total <= 0:
        return None, len(common)
    return sum(mine[c].metrics.packed_volume for c in common) / base_total - 1.0, len(common)


def summarize(records: Sequence[CaseRecord], order: str) -> list[MethodRow]:
    """Table rows of one order setting, in :data:`METHOD_ORDER` (unknown methods last).

    The volume change is the ratio of mean packed volumes to DBLF's over the cases both ran.
    """
    by_method: dict[str, dict[int, CaseRecord]] = {}
    for record in records:
        if record.order == order:
            by_method.setdefault(record.method, {})[record.case] = record
    base = by_method.get(BASELINE, {})
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    rows = []
    for method in sorted(by_method, key=lambda m: (rank.get(m, len(rank)), m)):
        cases = by_method[method]
        mean, ci = mean_ci([r.metrics.packed_volume for r in cases.values()])
        change, paired = _volume_change(cases, base)
        rows.append(MethodRow(
            method=method, cases=len(cases), volume_mean=mean, volume_ci=ci,
            volume_change=change, paired_cases=paired,
            compactness=float(np.mean([r.metrics.compactness for r in cases.values()])),
            count=float(np.mean([r.metrics.count for r in cases.values()])),
            time_per_object=float(np.mean([r.metrics.time_per_object for r in cases.values()])),
        ))
    return rows


@dataclass(frozen=True)
class TimingRow:
    """Per-decision planning time statistics of one (method, order) in [s]."""

    method: str
    order: str
    decisions: int
    median: float
    p95: float


def timing_rows(records: Sequence[CaseRecord], method: str = "sdf") -> list[TimingRow]:
    """Median and 95th percentile of every decision's plan time, per order, for ``method``."""
    rows = []
    for order in ORDER_TITLES:
        times = [t for r in records if r.method == method and r.order == order
                 for t in r.plan_times]
        if times:
            rows.append(TimingRow(method, order, len(times), float(np.median(times)),
                                  float(np.percentile(times, 95))))
    return rows
