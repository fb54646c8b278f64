"""Scan accuracy from noisy depth frames: a D435-like camera over a sloped tote, against the truth.

A real cell's frames are not the twin's clean renders. Here the twin packs built-in objects
with physics into a 45 x 32 x 20 cm tote whose walls lean 5 deg outwards, with clutter
beside it rising above the rim, and a D435-like camera (58 deg lens) 0.5 m above the rim.
After every ``--every``-th placement the depth frame is rendered, made noisy
(:func:`twin.sensor_noise.noisy_depth`: axial noise, stereo shadows, dropout, flying pixels,
speckles, millimetre steps) and its pose reported off by 3 mm and 1 deg
(:func:`twin.sensor_noise.perturb_extrinsics`), and heightmaps from it are compared with the
settled scene's exact heightmap (:mod:`twin.truth`) on the cells each scan observed:

- ``noise-free``: the clean render at the exact pose (what the twin scans today);
- ``plain``: ``heightmap_from_frames`` on the noisy frame at the reported pose;
- ``plain, refined pose``: the same at the pose ``scan_frames`` refined on the tote;
- ``cleaned, highest point, refined pose``: ``scan_frames``' cleaned frames at its refined
  pose, per-cell highest points (``heightmap_from_frames``' default);
- ``scan_frames, reported pose``: :func:`realcell.scan.scan_frames` with ``refine=False``
  (:func:`planner.denoise.clean_depth`, robust heights, no pose refinement);
- ``scan_frames, interpolate=True`` / ``=False``: :func:`realcell.scan.scan_frames` as
  ``sdfpack rehearse`` runs it (clean_depth, :func:`realcell.calibrate.refine_container_pose`
  with the slope fitted, robust heights :data:`realcell.scan.REAL_HEIGHTS`), with and without
  the surface between pixels counted at the cells' sides; the default's row is bold.

Prints per pipeline over all measured scans: the share of observed cells within 5 mm (mean
and worst scan), the observed share, the mean and the 95th percentile of the absolute error;
and how often the pose fit was used and how far its pose is from the exact one.

Run from the repository root (``MUJOCO_GL=egl``; offline also ``MENAGERIE_ROOT``)::

    .venv/bin/python -m benchmarks.noisy_scan --seeds 4 [--max-objects 20 --every 5
        --missing 0.05,0.30 --pose-error 3,1]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from rich.console import Console
from rich.table import Table

from planner.container import ContainerSpec
from planner.depth import DepthFrame
from planner.episode import StepRecord, run_episode
from planner.packer import PackerConfig
from planner.scan import ScanResult, heightmap_from_frames
from planner.sequences import generate_sequences
from planner.shapes import ObjectShape
from realcell.camera_info import CameraInfo
from realcell.poses import invert
from realcell.scan import REAL_INTERPOLATE, RealScan, scan_frames
from sdfpack.objects import load_object_set
from sdfpack.twin_setup import hulled_objects, nudge_params, rehearsal_params, twin_shapes
from twin.box_scene import Box
from twin.cell import CameraSpec, Cell, CellLayout
from twin.physics import PhysicsExecutor
from twin.sensor_noise import SensorNoise, noisy_depth, perturb_extrinsics
from twin.truth import settled_heightmap

CONTAINER = ContainerSpec.parse("0.45x0.32x0.20")
WALL_SLOPE_DEG = 5.0
CAMERA = CameraSpec.d435(height_above_rim=0.5)
"""A D435's depth lens 0.5 m above the rim, 0.7 m above the tote's floor."""
TOLERANCE = 0.005
"""[m] a cell is right within this of the truth."""
_W, _D, _H = CONTAINER.width, CONTAINER.depth, CONTAINER.height
CLUTTER: tuple[Box, ...] = (
    (_W + 0.030, 0.05, _W + 0.07, 0.15, _H + 0.08),
    (0.10, _D + 0.032, 0.25, _D + 0.06, _H + 0.04),
    (-0.07, 0.22, -0.032, 0.30, _H + 0.02),
)
"""Boxes beside the tote ``(x0, y0, x1, y1, top)`` in the container frame [m], on its table,
their tops above the rim (2.5-5 mm clear of the rim's outer edge)."""
INTERPOLATED = "scan_frames, interpolate=True"
NOT_INTERPOLATED = "scan_frames, interpolate=False"
REHEARSE = INTERPOLATED if REAL_INTERPOLATE else NOT_INTERPOLATED
"""The pipeline ``sdfpack rehearse`` runs (:func:`realcell.scan.scan_frames`' default)."""
PIPELINES = ("noise-free", "plain", "plain, refined pose", "cleaned, highest point, refined pose",
             "scan_frames, reported pose", INTERPOLATED, NOT_INTERPOLATED)
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])  # its own inverse


class ClutteredPhysics(PhysicsExecutor):
    """The physics executor in a cell with :data:`CLUTTER` beside the container."""

    def _before_objects(self, cell: Cell) -> None:
        origin = cell.T_world_container[:3, 3]
        floor = -cell.layout.wall_thickness  # the table's top under the container
        for k, (x0, y0, x1, y1, top) in enumerate(CLUTTER):
            cell.spec.worldbody.add_geom(
                name=f"clutter{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[(x1 - x0) / 2, (y1 - y0) / 2, (top - floor) / 2],
                pos=[origin[0] + (x0 + x1) / 2, origin[1] + (y0 + y1) / 2,
                     origin[2] + (top + floor) / 2],
                rgba=[0.35, 0.35, 0.75, 1.0], contype=0, conaffinity=0)


def cluttered_executor(sequence: Sequence[ObjectShape], console: Console
                       ) -> tuple[ClutteredPhysics, list[ObjectShape]]:
    """The cluttered sloped-tote cell with one body per arrival of ``sequence`` (shapes of
    :data:`CONTAINER`), and the sequence's shapes rasterised from the twin's hulls."""
    args = argparse.Namespace(mode="physics", objects="builtin", rehearse=True, nudge=True)
    hulled = hulled_objects(args, CONTAINER, {s.name for s in sequence}, console)
    missing = sorted({s.name for s in sequence} - set(hulled))
    if missing:
        raise RuntimeError(f"objects without collision hulls: {', '.join(missing)}")
    executor = ClutteredPhysics([hulled[s.name] for s in sequence], CONTAINER,
                                layout=CellLayout(wall_slope_deg=WALL_SLOPE_DEG),
                                rehearsal=rehearsal_params(args), nudge=nudge_params(args),
                                camera=CAMERA)
    return executor, twin_shapes(list(sequence), executor)


@dataclass(frozen=True)
class ScanError:
    """One heightmap against the truth, on the cells its scan observed.

    Attributes:
        within: share of the observed cells within :data:`TOLERANCE`.
        observed: share of the cells observed.
        mean: mean absolute error [m] over the observed cells.
        p95: 95th percentile of the absolute error [m] over the observed cells.
    """

    within: float
    observed: float
    mean: float
    p95: float


def scan_error(scan: ScanResult, truth: np.ndarray) -> ScanError:
    """``scan`` against ``truth`` (``[nx, ny]`` [m]) on its observed cells."""
    error = np.abs(scan.heightmap - truth)[scan.observed]
    if error.size == 0:
        return ScanError(0.0, 0.0, float("nan"), float("nan"))
    return ScanError(float((error <= TOLERANCE).mean()), float(scan.observed.mean()),
                     float(error.mean()), float(np.percentile(error, 95)))


@dataclass(frozen=True)
class FrameErrors:
    """What happens to a rendered frame before the scan sees it.

    Attributes:
        noise: the sensor model.
        translation: how far [m] the reported camera pose is off.
        rotation_deg: how far [deg] it is turned.
    """

    noise: SensorNoise = field(default_factory=SensorNoise.d435)
    translation: float = 0.003
    rotation_deg: float = 1.0


@dataclass(frozen=True)
class MeasuredScan:
    """The pipelines on one noisy frame.

    Attributes:
        errors: per pipeline of :data:`PIPELINES` its heightmap against the truth.
        pose_fit: ``scan_frames``' pose-fit record (``used``; ``why`` when not).
        pose_error: how far [m] the pose the rehearsal scan used is from the exact one
            (camera centre).
        pose_error_deg: how far [deg] it is turned from the exact one.
    """

    errors: dict[str, ScanError]
    pose_fit: dict
    pose_error: float
    pose_error_deg: float


def twin_camera_info(frame: DepthFrame) -> CameraInfo:
    """The twin camera of ``frame`` as a real camera's info (ROS pixel centres, no lens
    distortion)."""
    k = np.array(frame.intrinsics, dtype=np.float64)
    k[0, 2] -= 0.5  # planner pixel centres at u + 0.5, ROS at u
    k[1, 2] -= 0.5
    height, width = np.shape(frame.depth)
    return CameraInfo.from_mapping({"width": width, "height": height, "k": k.tolist(),
                                    "d": []}, "twin camera")


def rehearse_scan(depth: np.ndarray, info: CameraInfo, T_container_camera: np.ndarray,
                  **options) -> RealScan:
    """:func:`realcell.scan.scan_frames` on one frame whose camera pose (planner convention)
    is reported in the container frame (the robot base frame taken as the container's)."""
    return scan_frames([depth], info, T_container_camera @ _OPTICAL_TO_GL, np.eye(4), CONTAINER,
                       "noisy_scan", **options)


def pipeline_scans(frame: DepthFrame, rng: np.random.Generator,
                   errors: FrameErrors | None = None) -> tuple[dict[str, ScanResult], RealScan]:
    """The scans of :data:`PIPELINES` from one clean rendered ``frame`` at its exact pose:
    one noisy frame and one reported pose drawn from ``rng``, shared by all of them; and the
    :data:`REHEARSE` pipeline's :class:`realcell.scan.RealScan`."""
    errors = errors or FrameErrors()
    k = frame.intrinsics
    raw = noisy_depth(frame.depth, k, rng, errors.noise)
    reported = perturb_extrinsics(frame.T_container_camera, rng, errors.translation,
                                  errors.rotation_deg)
    info = twin_camera_info(frame)
    real = {interpolate: rehearse_scan(raw, info, reported, interpolate=interpolate)
            for interpolate in (True, False)}
    unrefined = rehearse_scan(raw, info, reported, refine=False)
    refined = real[REAL_INTERPOLATE]

    def scan(depth: np.ndarray, pose: np.ndarray) -> ScanResult:
        return heightmap_from_frames([DepthFrame(depth, k, pose)], CONTAINER)

    scans = {"noise-free": scan(frame.depth, frame.T_container_camera),
             "plain": scan(raw, reported),
             "plain, refined pose": scan(raw, refined.T_container_camera),
             "cleaned, highest point, refined pose": heightmap_from_frames(
                 list(refined.frames), CONTAINER),
             "scan_frames, reported pose": unrefined.result,
             INTERPOLATED: real[True].result,
             NOT_INTERPOLATED: real[False].result}
    return scans, refined


def _pose_error(T: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Camera-centre distance [m] and angle [deg] between two camera poses."""
    error = invert(truth) @ T
    cosine = np.clip((np.trace(error[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(T[:3, 3] - truth[:3, 3])), float(np.degrees(np.arccos(cosine)))


def measure_episode(seed: int, max_objects: int, every: int, console: Console,
                    on_scan: Callable[[int], None] | None = None,
                    errors: FrameErrors | None = None) -> list[MeasuredScan]:
    """Packs the built-in sequence of ``seed`` into the cluttered tote and measures the
    pipelines after every ``every``-th placement (frame ``errors`` seeded by ``seed`` and
    the step)."""
    shapes = load_object_set("builtin", CONTAINER).shapes
    sequence = generate_sequences(list(shapes), 1, 80, seed).resolve(shapes, 0)
    sequence = sequence[:max_objects + 10]  # bodies for the objects a run can reach
    executor, sequence = cluttered_executor(sequence, console)
    measured: list[MeasuredScan] = []
    placed = [0]

    def measure(record: StepRecord, heightmap: np.ndarray) -> None:
        if record.outcome is None:
            return
        placed[0] += 1
        if placed[0] % every:
            return
        rng = np.random.default_rng([seed, placed[0]])
        truth = settled_heightmap(executor)
        frame = executor.camera.frame(executor.data)
        scans, real = pipeline_scans(frame, rng, errors)
        measured.append(MeasuredScan(
            {name: scan_error(scan, truth) for name, scan in scans.items()}, real.pose_fit,
            *_pose_error(real.T_container_camera, frame.T_container_camera)))
        if on_scan is not None:
            on_scan(placed[0])

    try:
        run_episode(sequence, CONTAINER, PackerConfig(method="sdf"), executor=executor,
                    max_objects=max_objects, on_step=measure)
    finally:
        executor.close()
    return measured


def summary_table(scans: list[MeasuredScan], title: str) -> Table:
    """Per pipeline over ``scans``: share within 5 mm (mean, worst), observed share, mean
    and 95th-percentile absolute error [mm]; the pose fit's use and error as the caption."""
    table = Table(title=title)
    for column in ("pipeline", "within 5 mm", "worst scan", "observed", "mean error",
                   "p95 error"):
        table.add_column(column, justify="left" if column == "pipeline" else "right")
    for name in PIPELINES:
        rows = [scan.errors[name] for scan in scans]
        table.add_row(name, f"{np.mean([r.within for r in rows]):.2%}",
                      f"{np.min([r.within for r in rows]):.2%}",
                      f"{np.mean([r.observed for r in rows]):.1%}",
                      f"{np.mean([r.mean for r in rows]) * 1000:.2f} mm",
                      f"{np.mean([r.p95 for r in rows]) * 1000:.2f} mm",
                      style="bold" if name == REHEARSE else None)
    used = sum(bool(scan.pose_fit.get("used")) for scan in scans)
    table.caption = (f"pose fit used on {used}/{len(scans)} scans; the rehearsal's pose off the "
                     f"exact one by {np.mean([s.pose_error for s in scans]) * 1000:.2f} mm, "
                     f"{np.mean([s.pose_error_deg for s in scans]):.3f} deg on average (worst "
                     f"{np.max([s.pose_error for s in scans]) * 1000:.2f} mm, "
                     f"{np.max([s.pose_error_deg for s in scans]):.3f} deg); bold: "
                     f"scan_frames' default")
    return table


def main() -> None:
    """Measures the episodes the options ask for and prints one table per seed and one
    over all."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--seeds", type=int, default=4, help="episodes (seeds from --seed on)")
    parser.add_argument("--max-objects", type=int, default=20)
    parser.add_argument("--every", type=int, default=5, help="measure every N-th placement")
    parser.add_argument("--missing", default="0.05,0.30",
                        help="range LO,HI of the share of invalid pixels per frame")
    parser.add_argument("--pose-error", default="3,1",
                        help="MM,DEG the reported camera pose is off by")
    args = parser.parse_args()
    if args.seeds < 1 or args.max_objects < 1 or args.every < 1:
        parser.error("--seeds, --max-objects and --every must be positive")
    try:
        low, high = (float(v) for v in args.missing.split(","))
        mm, degrees = (float(v) for v in args.pose_error.split(","))
        errors = FrameErrors(SensorNoise(missing=(low, high)), mm / 1000.0, degrees)
        perturb_extrinsics(np.eye(4), np.random.default_rng(0), mm / 1000.0, degrees)
    except ValueError as exc:  # InvalidInputError is one too
        parser.error(f"--missing LO,HI and --pose-error MM,DEG: {exc}")
    console = Console(width=132)
    everything = []
    for seed in range(args.seed, args.seed + args.seeds):
        def progress(placed: int, seed: int = seed) -> None:
            console.print(f"seed {seed}: scan after {placed} placements")

        scans = measure_episode(seed, args.max_objects, args.every, console, progress, errors)
        everything.extend(scans)
        if scans:
            console.print(summary_table(scans, f"seed {seed}: {len(scans)} scans"))
    if everything:
        console.print(summary_table(
            everything, f"all seeds: {len(everything)} scans of a {CONTAINER.label()} m tote "
                        f"(walls {WALL_SLOPE_DEG:g} deg), {CAMERA.width}x{CAMERA.height} depth, "
                        f"{CAMERA.fovy_deg:g} deg, {CAMERA.height_above_rim:g} m above the rim; "
                        f"{low:.0%}-{high:.0%} missing, pose off {mm:g} mm, {degrees:g} deg"))


if __name__ == "__main__":
    main()
