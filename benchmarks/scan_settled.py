"""Scan accuracy on settled twin scenes: the scans of physics episodes against the truth.

Runs ``physics``-mode episodes of the built-in objects and, after every step, compares four
heightmaps with the analytic heightmap of the settled scene (:mod:`twin.truth`: the visual
meshes of the objects in the container at their simulated poses, each cell's highest point
over its interior, exact): the scan from the pixels alone, the scan (with the surface
between pixels at the cell sides, what ``heightmap_from_frames`` gives by default), the scan
with the twin's cell margin (against the truth of that convention), and the heightmap the
planner got (the margin scan fused with the planner's prediction of the hidden cells).
Prints, per episode and over all of them, the share of cells within one z cell and what
kind of cells the scan missed. ``--camera``, ``--fovy``, ``--above-rim``, ``--views`` and
``--resolution`` give the cell other cameras.

Measured (session 7, ``benchmarks/RESULTS.md``): with the twin's overhead camera (640x480,
6.9 deg, 3 m above the rim) the scan is within one z cell on 98.35 % of the cells over eight
35-object episodes (97.8-99.1 % per episode); with a D435 0.6 m above the rim 95.0 % (seeds
0, 1).

Run from the repository root (``MUJOCO_GL=egl``; offline also ``MENAGERIE_ROOT``)::

    .venv/bin/python -m benchmarks.scan_settled --seeds 8 [--camera d435]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace

import numpy as np
from rich.console import Console
from rich.table import Table

from planner.container import ContainerSpec
from planner.episode import StepRecord, run_episode
from planner.packer import PackerConfig
from planner.scan import ScanResult, heightmap_from_frames
from planner.sequences import generate_sequences
from planner.visibility import in_view
from sdfpack.objects import load_object_set
from sdfpack.twin_setup import twin_executor, twin_shapes
from twin.cell import CameraSpec
from twin.truth import settled_heightmap, settled_tops

GOAL = 0.98
CORNERS = ((-0.1, -0.1), (0.1, 0.1), (-0.1, 0.1), (0.1, -0.1))
VIEWS = {"centre": ((0.0, 0.0),), "corners": CORNERS, "centre+corners": ((0.0, 0.0), *CORNERS)}
"""Camera layouts to compare: x, y offsets [m] of the views from the container centre."""
CAMERAS = {"overhead": CameraSpec(), "d435": CameraSpec.d435()}
"""Lens and mounting presets: the twin's default camera and a D435 0.6 m above the rim."""


@dataclass
class EpisodeScans:
    """Per step of one episode: the share of cells within one z cell of the pixels-only
    scan, the scan, the margin scan and the planner's heightmap; the scan's misses; the
    cells whose highest point a camera sees.

    Attributes:
        seed: the sequence's seed.
        cells: cells of the heightmap.
        within: ``[steps, 4]`` shares of the cells, one column per heightmap.
        misses: per step: missed cells, of them no pixel reached, seen and low.
        sighted: per step: cells whose top a camera sees, and of them the scan is within.
    """

    seed: int
    cells: int
    within: list[list[float]] = field(default_factory=list)
    misses: list[tuple[int, int, int]] = field(default_factory=list)
    sighted: list[tuple[int, int]] = field(default_factory=list)


def measure_episode(seed: int, camera: CameraSpec, max_objects: int,
                    console: Console) -> EpisodeScans:
    """Runs the physics episode of ``seed`` and measures every step's scans."""
    container = ContainerSpec()
    shapes = load_object_set("builtin", container).shapes
    sequence = generate_sequences(list(shapes), 1, 80, seed).resolve(shapes, 0)
    setup = argparse.Namespace(mode="physics", objects="builtin", rehearse=True, nudge=True)
    executor = twin_executor(setup, container, sequence, console, camera=camera)
    sequence = twin_shapes(sequence, executor)
    margin = executor.nudger.params.cell_margin
    cz = container.cell_z
    result = EpisodeScans(seed, container.nx * container.ny)

    def measure(record: StepRecord, heightmap: np.ndarray) -> None:
        if record.outcome is None:
            return
        frames = executor.camera.frames(executor.data)
        (truth, tops), truth_margin = settled_tops(executor), settled_heightmap(executor, margin)
        points = [frame.image_points(container) for frame in frames]

        def scan(**options) -> ScanResult:
            return heightmap_from_frames(frames, container, points=points, **options)

        pixels, plain = scan(interpolate=False).heightmap, scan()
        trimmed = scan(cell_margin=margin).heightmap
        missed = np.abs(plain.heightmap - truth) > cz
        seen_top = np.any([in_view(tops.reshape(-1, 3), frame, cz) for frame in frames], axis=0)
        seen_top = seen_top.reshape(missed.shape)
        result.sighted.append((int(seen_top.sum()), int((seen_top & ~missed).sum())))
        result.misses.append((int(missed.sum()), int((missed & ~plain.observed).sum()),
                              int((missed & plain.observed & (plain.heightmap < truth)).sum())))
        pairs = ((pixels, truth), (plain.heightmap, truth), (trimmed, truth_margin),
                 (heightmap, truth_margin))
        result.within.append([float((np.abs(estimate - reference) <= cz).mean())
                              for estimate, reference in pairs])

    try:
        run_episode(sequence, container, PackerConfig(method="sdf"), executor=executor,
                    max_objects=max_objects, on_step=measure)
    finally:
        executor.close()
    return result


def summary_table(episodes: list[EpisodeScans], title: str) -> Table:
    """Per episode and over all: the scan's share of cells within one z cell (over the
    steps' cells), its worst step and the steps at the goal, the other heightmaps' shares,
    the misses and the cells whose top a camera sees."""
    table = Table(title=title)
    for column in ("seed", "steps", "scan", "worst step", f">= {GOAL:.0%}", "pixels only",
                   "margin scan", "planner's", "misses: unseen/low/high",
                   "tops in view: within"):
        table.add_column(column)

    def row(label: str, parts: list[EpisodeScans]) -> list[str]:
        within = np.concatenate([np.asarray(p.within) for p in parts])
        total, unseen, low = np.concatenate([np.asarray(p.misses) for p in parts]).sum(axis=0)
        sighted, good = np.concatenate([np.asarray(p.sighted) for p in parts]).sum(axis=0)
        others = [f"{within[:, k].mean():.2%}" for k in (0, 2, 3)]
        return [label, str(len(within)), f"{within[:, 1].mean():.2%}",
                f"{within[:, 1].min():.2%}", f"{int((within[:, 1] >= GOAL).sum())}",
                *others, f"{total}: {unseen}/{low}/{total - unseen - low}",
                f"{sighted / (parts[0].cells * len(within)):.1%}: {good / max(sighted, 1):.2%}"]

    measured = [episode for episode in episodes if episode.within]
    for episode in measured:
        table.add_row(*row(str(episode.seed), [episode]))
    if len(measured) > 1:
        table.add_row(*row("all", measured), style="bold")
    return table


def main() -> None:
    """Measures the episodes the options ask for and prints the summary table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--seeds", type=int, default=1, help="episodes (seeds from --seed on)")
    parser.add_argument("--max-objects", type=int, default=35)
    parser.add_argument("--camera", choices=sorted(CAMERAS), default="overhead",
                        help="lens and mounting (default: the twin's overhead camera)")
    parser.add_argument("--fovy", type=float, default=None,
                        help="vertical field of view [deg] (default: the preset's)")
    parser.add_argument("--above-rim", type=float, default=None,
                        help="camera height above the container rim [m] (default: the preset's)")
    parser.add_argument("--views", choices=sorted(VIEWS), default="centre",
                        help="where the depth cameras stand (default: the twin's one camera)")
    parser.add_argument("--resolution", default="640x480", help="camera image, WxH [px]")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.lower().split("x"))
    camera = replace(CAMERAS[args.camera], width=width, height=height, views=VIEWS[args.views])
    if args.fovy is not None:
        camera = replace(camera, fovy_deg=args.fovy)
    if args.above_rim is not None:
        camera = replace(camera, height_above_rim=args.above_rim)
    console = Console(width=132)
    episodes = []
    for seed in range(args.seed, args.seed + args.seeds):
        episodes.append(measure_episode(seed, camera, args.max_objects, console))
        console.print(f"seed {seed}: {len(episodes[-1].within)} steps measured")
    console.print(summary_table(
        episodes, f"cells within one z cell of the settled scene: {len(camera.views)} x "
                  f"{width}x{height} depth, {camera.fovy_deg:g} deg, "
                  f"{camera.height_above_rim:g} m above the rim"))


if __name__ == "__main__":
    main()
