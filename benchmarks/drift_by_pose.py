"""How the placements of a physics or robot benchmark settle, upright against lying.

Splits every executed placement of an ``sdfpack bench --mode physics|robot`` directory by
whether the method laid its object down (the records' ``twin.lying``), and prints per order
and method: placements, the share realised (within 1 cm and 5 deg), and drift p50 / p95 /
max, so a method's worse drift can be traced to its lying placements or not::

    .venv/bin/python -m benchmarks.drift_by_pose bench-out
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
from sdfpack.bench_twin import DRIFT_LIMIT, TILT_LIMIT_DEG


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
    realised = np.mean([d <= DRIFT_LIMIT and math.degrees(t) <= TILT_LIMIT_DEG
                        for d, t in zip(drifts, tilts, strict=True)])
    return PoseDrift(len(drifts), float(realised), float(np.median(values)),
                     float(np.percentile(values, 95)), float(values.max()))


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
    args = parser.parse_args(argv)
    try:
        lines = report(load_records(args.out))
    except PlannerError as exc:
        print(f"drift_by_pose: error: {exc}", file=sys.stderr)
        return 2
    if not lines:
        print(f"drift_by_pose: error: {args.out} has no physics or robot records that say "
              "which placements lay down", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
