"""The benchmark's figures: PNG plots rebuilt from the case records, like the report.

Per order setting: the packed volume per method as box plots; in the twin modes also the
volume in the container over the decisions of an episode (mean over cases) and a histogram
of the placements' drift. Figures are drawn with matplotlib's object API on the Agg canvas
(no pyplot state) and written atomically under ``OUT/plots/``.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from planner.fileio import atomic_write_bytes
from planner.heuristics import METHOD_LABELS
from sdfpack.bench_records import CaseRecord
from sdfpack.bench_stats import METHOD_ORDER, ORDER_TITLES

PLOTS_DIR = "plots"
DRIFT_BINS_MM = np.arange(0.0, 30.5, 1.0)
"""Drift histogram bins [mm]; larger drifts land in the last bin."""


def _by_method(records: Sequence[CaseRecord], order: str) -> dict[str, list[CaseRecord]]:
    """The records of one order setting per method, in the tables' row order."""
    groups: dict[str, list[CaseRecord]] = {}
    for record in records:
        if record.order == order:
            groups.setdefault(record.method, []).append(record)
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return {m: groups[m] for m in sorted(groups, key=lambda m: (rank.get(m, len(rank)), m))}


def _save(figure: Figure, path: Path) -> Path:
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _label(axes, xlabel: str, ylabel: str, title: str) -> None:
    """Axis labels, title, a light grid and the legend of a line or outline plot."""
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize="small")


def _title(order: str, mode: str, cases: int) -> str:
    return f"{order} order, {mode} mode, {cases} cases"


def volume_boxes(groups: dict[str, list[CaseRecord]], title: str) -> Figure:
    """Packed volume [cm^3] per method as box plots (median, quartiles, 1.5 IQR whiskers)
    with the mean as a marker."""
    figure = Figure(figsize=(1.2 * len(groups) + 2.5, 4.2))
    axes = figure.add_subplot()
    volumes = [[r.metrics.packed_volume * 1e6 for r in g] for g in groups.values()]
    axes.boxplot(volumes, showmeans=True, widths=0.6)
    axes.set_xticks(range(1, len(groups) + 1),
                    [textwrap.fill(METHOD_LABELS.get(m, m), 14) for m in groups])
    axes.set_ylabel("packed volume [cm$^3$]")
    axes.set_title(title)
    axes.grid(axis="y", alpha=0.3)
    return figure


def step_volume_curves(groups: dict[str, list[CaseRecord]], title: str) -> Figure:
    """Volume in the container [cm^3] after every decision, mean over the cases (an ended
    episode keeps its last volume)."""
    figure = Figure(figsize=(6.5, 4.2))
    axes = figure.add_subplot()
    for method, group in groups.items():
        series = [np.asarray(r.twin.step_volumes) for r in group
                  if r.twin is not None and r.twin.step_volumes]
        if not series:
            continue
        steps = max(len(s) for s in series)
        padded = np.array([np.pad(s, (0, steps - len(s)), mode="edge") for s in series])
        axes.plot(np.arange(1, steps + 1), padded.mean(axis=0) * 1e6,
                  label=METHOD_LABELS.get(method, method))
    _label(axes, "decision", "volume in the container [cm$^3$]", title)
    return figure


def drift_histogram(groups: dict[str, list[CaseRecord]], title: str) -> Figure:
    """Share of placements per drift bin [mm] (log scale: the tail matters), one outline
    per method."""
    figure = Figure(figsize=(6.5, 4.2))
    axes = figure.add_subplot()
    for method, group in groups.items():
        drifts = np.array([d for r in group if r.twin is not None for d in r.twin.drifts]) * 1e3
        if drifts.size == 0:
            continue
        clipped = np.clip(drifts, 0.0, DRIFT_BINS_MM[-1] - 1e-9)
        axes.hist(clipped, bins=DRIFT_BINS_MM, histtype="step", linewidth=1.4,
                  weights=np.full(drifts.size, 1.0 / drifts.size),
                  label=METHOD_LABELS.get(method, method))
    axes.axvline(10.0, color="0.4", linestyle="--", linewidth=1)
    axes.set_yscale("log")
    _label(axes, "drift of the placement [mm] (last bin: 30 mm and more)",
           "share of placements", title)
    return figure


def write_plots(out: Path, records: Sequence[CaseRecord]) -> list[Path]:
    """Draws every figure of the records under ``out/plots`` and returns their paths
    (``volume_{order}.png``; twin modes also ``steps_{order}.png`` and ``drift_{order}.png``).
    """
    paths: list[Path] = []
    orders = [o for o in ORDER_TITLES if any(r.order == o for r in records)]
    for order in orders:
        groups = _by_method(records, order)
        mode = next(iter(groups.values()))[0].mode
        title = _title(order, mode, max(len(g) for g in groups.values()))
        paths.append(_save(volume_boxes(groups, title), out / PLOTS_DIR / f"volume_{order}.png"))
        if any(r.twin is not None for g in groups.values() for r in g):
            paths.append(_save(step_volume_curves(groups, title),
                               out / PLOTS_DIR / f"steps_{order}.png"))
            paths.append(_save(drift_histogram(groups, title),
                               out / PLOTS_DIR / f"drift_{order}.png"))
    return paths
