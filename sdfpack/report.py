"""The benchmark report: ``RESULTS.md`` and the console tables, rebuilt from the case records.

Everything here is rebuilt from the records under ``cases/`` (see :mod:`sdfpack.bench_records`),
so a report can be made from a partial or resumed run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from planner.heuristics import METHOD_LABELS
from sdfpack.bench_build import build_counts
from sdfpack.bench_plots import PLOTS_DIR, write_plots
from sdfpack.bench_records import CaseRecord, load_records, write_atomic, write_csv
from sdfpack.bench_stats import (
    METHOD_ORDER,
    ORDER_TITLES,
    MethodRow,
    TimingRow,
    summarize,
    timing_rows,
)


def _cells(row: MethodRow) -> list[str]:
    ci = f" ± {row.volume_ci * 1e6:.0f}" if math.isfinite(row.volume_ci) else ""
    if row.volume_change is None:
        change = "n/a"
    else:
        change = f"{row.volume_change * 100:+.1f}%"
        if row.paired_cases != row.cases:
            change += f" ({row.paired_cases} cases)"
    return [METHOD_LABELS.get(row.method, row.method), str(row.cases),
            f"{row.volume_mean * 1e6:.0f}{ci}", change, f"{row.compactness:.3f}",
            f"{row.count:.2f}", f"{row.time_per_object * 1e3:.1f}"]


TABLE_HEADER = ("Method", "Cases", "Packed vol. [cm^3] (mean ± 95% CI)", "Vol. change vs DBLF",
                "Compactness", "Obj. packed", "Time/obj. [ms]")
CONSOLE_HEADER = ("Method", "Cases", "Vol. cm³ ± CI95", "vs DBLF", "Compact.", "Objects",
                  "ms/obj")
TIMING_HEADER = ("Order", "Decisions", "Median [ms]", "95th pct. [ms]")


def _orders(records: Sequence[CaseRecord]) -> list[str]:
    present = {r.order for r in records}
    return [o for o in ORDER_TITLES if o in present] + sorted(present - set(ORDER_TITLES))


def _markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines.extend("| " + " | ".join(row) + " |" for row in rows)
    return lines


def _timing_cells(row: TimingRow) -> list[str]:
    return [row.order, str(row.decisions), f"{row.median * 1e3:.1f}", f"{row.p95 * 1e3:.1f}"]


ROBOT_COLUMN = "Picks failed / unreachable / wall hits"
TWIN_HEADER = ("Method", "Placements", "Realised (1 cm, 5 deg)", "Drift p50 / p95 [mm]",
               "Tilt p95 [deg]", "Lost", "Set aside", ROBOT_COLUMN,
               "s/decision", "plan / scan / settle / rehearse [s/case]")


def volume_table(records: Sequence[CaseRecord], order: str) -> list[str]:
    """The markdown lines of one order setting's results table (the paper's columns)."""
    return _markdown_table(TABLE_HEADER, (_cells(r) for r in summarize(records, order)))


def twin_table(records: Sequence[CaseRecord], order: str) -> list[str]:
    """The markdown lines of one order setting's execution table (twin records; [] without).
    The arm's column (failed picks, unreachable placements, wall hits) only with robot
    records."""
    rows = _twin_rows(records, order)
    if not rows:
        return []
    if not any(r.mode == "robot" for r in records if r.order == order):
        column = TWIN_HEADER.index(ROBOT_COLUMN)
        return _markdown_table(TWIN_HEADER[:column] + TWIN_HEADER[column + 1:],
                               (row[:column] + row[column + 1:] for row in rows))
    return _markdown_table(TWIN_HEADER, rows)


def timing_table(records: Sequence[CaseRecord]) -> list[str]:
    """The markdown lines of SDF-Min's planning time table ([] without SDF-Min records)."""
    rows = timing_rows(records)
    return _markdown_table(TIMING_HEADER, (_timing_cells(r) for r in rows)) if rows else []


def _twin_rows(records: Sequence[CaseRecord], order: str) -> list[list[str]]:
    """The twin's execution figures per method of one order setting (twin records only)."""
    by_method: dict[str, list[CaseRecord]] = {}
    for r in records:
        if r.order == order and r.twin is not None:
            by_method.setdefault(r.method, []).append(r)
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    rows = []
    for method in sorted(by_method, key=lambda m: (rank.get(m, len(rank)), m)):
        twins = [r.twin for r in by_method[method] if r.twin is not None]
        placed = sum(t.placements for t in twins)
        realised = sum(t.realised for t in twins)
        drifts = np.array([d for t in twins for d in t.drifts]) * 1e3
        drift = (f"{np.median(drifts):.1f} / {np.percentile(drifts, 95):.1f}"
                 if drifts.size else "n/a")
        split = " / ".join(f"{np.mean([getattr(t, f'time_{p}') for t in twins]):.1f}"
                           for p in ("plan", "scan", "settle", "rehearse"))
        tilts = np.degrees([a for t in twins for a in t.tilts])
        robot = " / ".join(str(sum(getattr(t, k) for t in twins))
                           for k in ("failed_picks", "unreachable", "wall_hits"))
        rows.append([METHOD_LABELS.get(method, method), str(placed),
                     f"{realised / placed:.1%}" if placed else "n/a", drift,
                     f"{np.percentile(tilts, 95):.1f}" if tilts.size else "n/a",
                     str(sum(t.lost for t in twins)), str(sum(t.set_aside for t in twins)),
                     robot,
                     f"{np.nanmean([t.time_per_decision for t in twins]):.2f}", split])
    return rows


PAPER_PROTOCOL_CASES = 1000 * 7 * 3
"""The paper's full protocol: 1000 sequences x 7 methods x 3 buffer settings."""


def protocol_rate(records: Sequence[CaseRecord]) -> str:
    """The measured rate (one worker is one core) and the core-hours the paper's full
    protocol would take at it, or "" without records."""
    if not records:
        return ""
    groups: dict[tuple[str, str], list[float]] = {}
    for r in records:
        groups.setdefault((r.method, r.order), []).append(r.wall_time)
    core_seconds = sum(sum(times) for times in groups.values())
    per_case = float(np.mean([np.mean(times) for times in groups.values()]))
    return (f"{len(records)} cases took {core_seconds / 3600:.2f} core-hours of worker time, "
            f"{per_case:.1f} s per case on average over the {len(groups)} (method, order) "
            f"pairs ({3600 / per_case:.0f} cases per core-hour). At that rate the paper's "
            f"full protocol (1000 sequences x 7 methods x 3 settings, {PAPER_PROTOCOL_CASES} "
            f"cases) takes {PAPER_PROTOCOL_CASES * per_case / 3600:.0f} core-hours"
            + ("" if any(r.method == "genetic_dblf" for r in records) else
               " (Genetic-DBL not measured here; its cases cost more)") + ".")


def render_markdown(records: Sequence[CaseRecord], config: dict | None = None,
                    notes: Sequence[str] = (), plots: Sequence[Path] = ()) -> str:
    """The text of ``RESULTS.md``.

    Args:
        records: every case record of the run.
        config: the run configuration (``config.json``), summarised at the top.
        notes: extra remarks listed under the tables (skipped methods, failures...).
        plots: the figures of :func:`sdfpack.bench_plots.write_plots`, linked from the text.
    """
    lines = ["# Benchmark results", ""]
    if config:
        lines += [f"Mode `{config.get('mode')}`, container `{config.get('container')}` m, "
                  f"objects `{config.get('objects')}`, buffer K = {config.get('buffer')}, "
                  f"sequences of {config.get('length')} objects (seed {config.get('seed')}).", ""]
    if not records:
        lines += ["No case records yet.", ""]
    for order in _orders(records):
        lines += [f"## {ORDER_TITLES.get(order, order)}", "", *volume_table(records, order), ""]
        twin = twin_table(records, order)
        if twin:
            lines += ["Execution in the twin:", "", *twin, ""]
    if plots:
        lines += ["## Plots", ""]
        lines += [f"![{path.stem}]({PLOTS_DIR}/{path.name})" for path in plots]
        lines.append("")
    timing = timing_table(records)
    if timing:
        lines += ["## SDF-Min planning time per decision", "", *timing, ""]
    rate = protocol_rate(records)
    if rate:
        lines += ["## Rate", "", rate, ""]
    lines += ["## Notes", "",
              "- Packed volume: true volume of the packed objects (in physics and robot modes, "
              "of the objects inside the container at the end); the CI is Student's t on the "
              "per-case volumes.",
              "- Vol. change vs DBLF: mean packed volume over mean DBLF volume minus one, on the "
              "cases both methods ran.",
              "- Time/obj.: mean planning time per decision (wall-clock, one process per worker)."]
    if any(r.method == "genetic_dblf" for r in records):
        lines.append("- Genetic-DBL's time per object is its whole order search divided by the "
                     "objects it packed (as in the paper's Table IV).")
    lines += [f"- {note}" for note in notes]
    return "\n".join(lines) + "\n"


def print_tables(records: Sequence[CaseRecord], console: Console) -> None:
    """Prints the same tables as the report to the console."""
    for order in _orders(records):
        table = Table(title=ORDER_TITLES.get(order, order), box=box.SIMPLE)
        for i, name in enumerate(CONSOLE_HEADER):
            table.add_column(name, justify="left" if i == 0 else "right")
        for row in summarize(records, order):
            table.add_row(*_cells(row))
        console.print(table)
    timing = timing_rows(records)
    if timing:
        table = Table(title="SDF-Min planning time per decision", box=box.SIMPLE)
        for name in TIMING_HEADER:
            table.add_column(name, justify="right")
        for row in timing:
            table.add_row(*_timing_cells(row))
        console.print(table)


def build_report(out: Path, console: Console | None = None,
                 notes: Sequence[str] = ()) -> Path:
    """Rebuilds ``results.csv``, the plots and ``RESULTS.md`` from the records under ``out``.

    Args:
        out: the benchmark directory.
        console: where to print the tables (None: print nothing).
        notes: extra remarks for the report; the ones stored in ``config.json`` are added.

    Returns:
        The path of ``RESULTS.md``.
    """
    records = load_records(out)
    config_path = out / "config.json"
    config = json.loads(config_path.read_text()) if config_path.is_file() else None
    all_notes = list((config or {}).get("notes", [])) + [n for n in notes if n]
    builds = build_counts(records)
    if len(builds) > 1:
        all_notes.append("The records come from several builds of the code (digest: cases): "
                         + ", ".join(f"{b}: {n}" for b, n in sorted(builds.items())) + ".")
    write_csv(out, records)
    plots = write_plots(out, records)
    path = out / "RESULTS.md"
    write_atomic(path, render_markdown(records, config, all_notes, plots))
    if console is not None:
        print_tables(records, console)
        rate = protocol_rate(records)
        if rate:
            console.print(rate)
        for note in all_notes:
            console.print(f"note: {note}")
    return path
