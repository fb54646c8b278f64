"""How the placements of a physics or robot benchmark settle, upright against lying.

Splits every executed placement of an ``sdfpack bench --mode physics|robot`` directory by
whether the method laid its object down (the records' ``twin.lying``), and prints per order
and method: placements, the share realised (within 1 cm and 5 deg), and drift p50 / p95 /
max, so a method's worse drift can be traced to its lying placements or not. With
``--method M --against A`` it also prints how M's realised share and drift p95 differ from
A's on their common cases, with 95 % intervals from a bootstrap over the cases::

    .venv/bin/python -m benchmarks.drift_by_pose bench-out --method sdf_poses --against sdf
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.errors import PlannerError
from planner.packer import ORDERS
from sdfpack.bench_build import build_counts
from sdfpack.bench_records import CaseRecord, load_records
from sdfpack.bench_twin import is_realised


@dataclass(frozen=True)
class PoseDrift:
    """How one group of placements settled (drifts in [m])."""

    placements: int
    realised_share: float
    drift_p50: float
    drift_p95: float
    drift_max: float


def pose_drift(records: list[CaseRecord], order: str, method: str,
               lying: bool) -> PoseDrift | None:
    """The placements of ``method`` in ``order`` that lay down (``lying``) or stood; None
    when no record of them says which (written before the records kept it)."""
    drifts, tilts = [], []
    for record in records:
        twin = record.twin
        if record.order != order or record.method != method or twin is None:
            continue
        if len(twin.lying) != len(twin.drifts):
            continue
        for d, t, down in zip(twin.drifts, twin.tilts, twin.lying, strict=True):
            if down == lying:
                drifts.append(d)
                tilts.append(t)
    if not drifts:
        return None
    values = np.array(drifts)
    realised = np.mean([is_realised(d, t) for d, t in zip(drifts, tilts, strict=True)])
    return PoseDrift(len(drifts), float(realised), float(np.median(values)),
                     float(np.percentile(values, 95)), float(values.max()))


@dataclass(frozen=True)
class SettlingDifference:
    """``method`` minus ``against`` on their common cases, with 95 % bootstrap intervals.

    Attributes:
        cases: common cases.
        realised: difference of the realised share (a fraction).
        realised_ci: its interval.
        drift_p95: difference of the 95th-percentile drift [m].
        drift_p95_ci: its interval.
    """

    cases: int
    realised: float
    realised_ci: tuple[float, float]
    drift_p95: float
    drift_p95_ci: tuple[float, float]


def settling_difference(records: list[CaseRecord], order: str, method: str, against: str,
                        resamples: int = 2000, seed: int = 0) -> SettlingDifference | None:
    """How ``method``'s placements settle against ``against``'s in ``order`` (None without
    common cases); the intervals resample whole cases, as a case's placements go together."""
    by = {m: {r.case: r.twin for r in records
              if r.order == order and r.method == m and r.twin is not None}
          for m in (method, against)}
    cases = sorted(set(by[method]) & set(by[against]))
    if not cases:
        return None

    def measures(picks: np.ndarray) -> tuple[float, float]:
        shares, p95s = [], []
        for m in (method, against):
            twins = [by[m][cases[i]] for i in picks]
            placed = sum(t.placements for t in twins)
            shares.append(sum(t.realised for t in twins) / placed if placed else math.nan)
            drifts = np.concatenate([t.drifts for t in twins]) if twins else np.zeros(0)
            p95s.append(float(np.percentile(drifts, 95)) if drifts.size else math.nan)
        return shares[0] - shares[1], p95s[0] - p95s[1]

    rng = np.random.default_rng(seed)
    realised, drift = measures(np.arange(len(cases)))
    samples = np.array([measures(rng.integers(0, len(cases), len(cases)))
                        for _ in range(resamples)])
    low, high = np.nanpercentile(samples, [2.5, 97.5], axis=0)
    return SettlingDifference(len(cases), realised, (float(low[0]), float(high[0])), drift,
                              (float(low[1]), float(high[1])))


def report(records: list[CaseRecord]) -> list[str]:
    """One line per (order, method, pose) that has placements (and a line naming the builds
    when the records come from several)."""
    builds = build_counts(records)
    lines = [] if len(builds) < 2 else [
        "records of several builds: " + ", ".join(f"{b} x{n}" for b, n in sorted(builds.items()))]
    for order in ORDERS:
        for method in sorted({r.method for r in records if r.order == order}):
            for lying in (False, True):
                found = pose_drift(records, order, method, lying)
                if found is None:
                    continue
                lines.append(
                    f"{order:12s} {method:20s} {'lying' if lying else 'upright':8s} "
                    f"{found.placements:6d} placements, "
                    f"realised {100 * found.realised_share:5.1f}%, "
                    f"drift p50 / p95 / max {1e3 * found.drift_p50:.1f} / "
                    f"{1e3 * found.drift_p95:.1f} / {1e3 * found.drift_max:.1f} mm")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Prints the split; returns 0, or 2 with a one-line message for bad input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="an sdfpack bench output directory")
    parser.add_argument("--method", default=None, help="compare this method's settling ...")
    parser.add_argument("--against", default="sdf", help="... with this one's (sdf)")
    args = parser.parse_args(argv)
    try:
        records = load_records(args.out)
    except PlannerError as exc:
        print(f"drift_by_pose: error: {exc}", file=sys.stderr)
        return 2
    lines = report(records)
    for order in ORDERS if args.method else ():
        found = settling_difference(records, order, args.method, args.against)
        if found is not None:
            lines.append(
                f"{order} {args.method} vs {args.against}, {found.cases} cases: realised "
                f"{100 * found.realised:+.1f} points [{100 * found.realised_ci[0]:+.1f}, "
                f"{100 * found.realised_ci[1]:+.1f}], drift p95 {1e3 * found.drift_p95:+.1f} "
                f"mm [{1e3 * found.drift_p95_ci[0]:+.1f}, {1e3 * found.drift_p95_ci[1]:+.1f}]"
                " (95 % bootstrap over cases)")
    if not lines:
        print(f"drift_by_pose: error: {args.out} has no physics or robot records that say "
              "which placements lay down", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
