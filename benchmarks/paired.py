"""Case-by-case comparison of two methods in one ``sdfpack bench`` output directory.

The benchmark's tables compare means; this prints, per order setting, how a method's packed
volume compares with another's on each seeded case: the mean and median change, how many
cases it wins, ties and loses (with a 95 % bootstrap interval over the cases on the change
in mean volume), the time per decision of both, and the cases it loses most
on (to look at with ``sdfpack pack --sequence``)::

    .venv/bin/python -m benchmarks.paired bench-out --method sdf_poses --against sdf
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from planner.errors import PlannerError
from sdfpack.bench_records import CaseRecord, load_records

TIE = 1e-6  # [m^3]: volumes closer than 1 cm^3 are a tie


def mean_change_interval(new: np.ndarray, old: np.ndarray, resamples: int = 2000,
                         seed: int = 0) -> tuple[float, float]:
    """95 % bootstrap interval [%] of the change in mean volume from ``old`` to ``new``
    (paired per case), resampling whole cases."""
    picks = np.random.default_rng(seed).integers(0, len(new), (resamples, len(new)))
    changes = 100.0 * (new[picks].mean(axis=1) / old[picks].mean(axis=1) - 1.0)
    low, high = np.percentile(changes, [2.5, 97.5])
    return float(low), float(high)


def paired(records: list[CaseRecord], method: str, against: str, order: str,
           worst: int = 3, first: int | None = None) -> list[str]:
    """The report lines of ``method`` against ``against`` in ``order`` on their common cases
    (those below ``first`` if given; empty when they share none)."""
    by = {(r.method, r.case): r for r in records
          if r.order == order and (first is None or r.case < first)}
    cases = sorted(c for m, c in by if m == method and (against, c) in by)
    if not cases:
        return []
    new = np.array([by[method, c].metrics.packed_volume for c in cases])
    old = np.array([by[against, c].metrics.packed_volume for c in cases])
    change = (new - old) / old * 100.0
    diff = new - old
    low, high = mean_change_interval(new, old)
    times = {m: 1e3 * float(np.median(np.concatenate(
        [by[m, c].plan_times for c in cases if by[m, c].plan_times] or [[np.nan]])))
        for m in (method, against)}
    mean = 100.0 * (new.mean() / old.mean() - 1)
    ratio = times[method] / times[against]
    lines = [
        f"{order}: {len(cases)} cases, {method} vs {against}: mean volume {mean:+.1f}% "
        f"[{low:+.1f}, {high:+.1f}] (per case: median {np.median(change):+.1f}%, "
        f"{change.min():+.1f}% to {change.max():+.1f}%)",
        f"  wins {int((diff > TIE).sum())}, ties {int((abs(diff) <= TIE).sum())}, "
        f"losses {int((diff < -TIE).sum())}; median time per decision "
        f"{times[method]:.1f} ms vs {times[against]:.1f} ms ({ratio:.2f}x)",
    ]
    for i in np.argsort(change)[:worst]:
        if diff[i] < -TIE:
            lines.append(f"  loses case {cases[i]}: {old[i] * 1e6:.0f} -> {new[i] * 1e6:.0f} cm^3 "
                         f"({change[i]:+.1f}%), {by[against, cases[i]].metrics.count} -> "
                         f"{by[method, cases[i]].metrics.count} objects")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Prints the comparison; returns 0, or 2 with a one-line message for bad input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="an sdfpack bench output directory")
    parser.add_argument("--method", required=True, help="the method to judge")
    parser.add_argument("--against", default="sdf", help="the method to compare with (sdf)")
    parser.add_argument("--first", type=int, default=None, metavar="N",
                        help="only cases 0..N-1 (to match a method run on fewer cases)")
    args = parser.parse_args(argv)
    try:
        records = load_records(args.out)
    except PlannerError as exc:
        print(f"paired: error: {exc}", file=sys.stderr)
        return 2
    lines = [line for order in ("fixed", "decreasing", "controllable")
             for line in paired(records, args.method, args.against, order, first=args.first)]
    if not lines:
        print(f"paired: error: {args.out} has no case that both {args.method} and "
              f"{args.against} ran", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
