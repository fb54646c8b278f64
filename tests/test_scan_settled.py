"""Scan accuracy on settled physics scenes: real MuJoCo physics, real offscreen depth."""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console

from planner.catalog import builtin_shapes
from planner.container import ContainerSpec
from planner.episode import StepRecord, run_episode
from planner.packer import PackerConfig
from planner.scan import heightmap_from_depth, heightmap_from_frames
from sdfpack.twin_setup import twin_executor, twin_shapes
from twin.cell import CameraSpec
from twin.truth import settled_heightmap

# Curved objects (on their natural rest) among boxes: steep flanks between pixels.
NAMES = ["apple", "soup_can", "tennis_ball", "tea_box", "baseball", "milk_carton"]


def test_scans_of_settled_objects_match_the_analytic_heightmap() -> None:
    container = ContainerSpec()
    shapes = builtin_shapes(container)
    args = argparse.Namespace(mode="physics", objects="builtin", rehearse=True, nudge=True)
    executor = twin_executor(args, container, [shapes[n] for n in NAMES], Console(quiet=True))
    sequence = twin_shapes([shapes[n] for n in NAMES], executor)
    cz = container.cell_z
    within, pixels_within, above = [], [], []

    def measure(record: StepRecord, heightmap: np.ndarray) -> None:
        if record.outcome is None:
            return
        truth = settled_heightmap(executor)
        frame = executor.camera.frame(executor.data)
        scan = heightmap_from_frames([frame], container)
        pixels = heightmap_from_depth(frame.depth, frame.intrinsics, frame.T_container_camera,
                                      container, interpolate=False)
        within.append((np.abs(scan.heightmap - truth) <= cz).mean())
        pixels_within.append((np.abs(pixels.heightmap - truth) <= cz).mean())
        seen = scan.observed
        above.append((scan.heightmap[seen] > truth[seen] + cz).mean())

    try:
        result = run_episode(sequence, container, PackerConfig(method="sdf"),
                             executor=executor, on_step=measure)
    finally:
        executor.close()
    assert sum(s.success for s in result.steps) >= len(NAMES) - 1
    assert len(within) >= len(NAMES) - 1
    # The goal: >= 98 % of the cells within one z cell, on every step. Measured 99.4-99.8 %
    # per step here with the overhead camera; whole 35-object episodes 97.8-99.1 % per
    # episode, 98.35 % over eight (benchmarks/scan_settled.py).
    assert min(within) >= 0.98, f"cells within one z cell per step: {within}"
    # The surface between pixels is what lifts the scan to the cell sides on the flanks...
    assert np.mean(within) > np.mean(pixels_within), (within, pixels_within)
    # ...and joining pixels never makes up height: seen cells are not above the truth.
    assert max(above) <= 0.002, f"share of seen cells above the truth per step: {above}"


def test_scans_of_a_full_bin_episode_match_on_98_percent_of_the_cells() -> None:
    """A whole 35-object physics episode (seed 0, 28 placements): over all its scans >= 98 %
    of the cells within one z cell of the settled scene (measured 98.50 %; single scans of
    the full bin go down to 97.4 %: objects reaching less than a pixel into a cell)."""
    from benchmarks.scan_settled import measure_episode

    episode = measure_episode(0, CameraSpec(), 35, Console(quiet=True))
    within = np.asarray(episode.within)[:, 1]  # the scan's column
    assert len(within) >= 20, "a full bin takes 20 and more placements"
    assert within.mean() >= 0.98, f"cells within one z cell per step: {within}"
    assert within.min() >= 0.95, f"cells within one z cell per step: {within}"
