"""The ``record`` subcommand: a headless MP4 or GIF of a physics or robot run, a still frame
(``--still PNG --step N``) or a contact sheet of its steps (``--sheet PNG``)."""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.fileio import atomic_path, check_writable
from twin.captions import end_lines, title_lines
from twin.encode import FrameSink
from twin.inset import paste_inset, run_insets
from twin.overlay import card
from twin.palette import body_rgb
from twin.physics import ObjectModel
from twin.render import FrameRenderer
from twin.replay import build_replay_model, load_trajectory, rest_captions, step_captions
from twin.runlog import RunData, RunDirError, read_run
from twin.stills import sheet_image, still_frame, write_png
from twin.timeline import END, TITLE, video_timeline
from twin.video import CAMERAS, FORMATS, VideoError, VideoOptions


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``record`` options to ``parser``."""
    parser.add_argument("run_dir", help="run directory of a physics or robot run")
    parser.add_argument("-o", "--output", default=None,
                        help="video file, .mp4 or .gif (default: RUN_DIR/demo.mp4, unless "
                             "only --still or --sheet is asked for)")
    parser.add_argument("--camera", default="overview", help=f"one of {', '.join(CAMERAS)}")
    parser.add_argument("--fps", default="30", help="frames per second of the video")
    parser.add_argument("--size", default="1280x720", help="frame size WIDTHxHEIGHT in pixels")
    parser.add_argument("--speed", default="2.0", help="simulated seconds per video second")
    parser.add_argument("--shadows", action="store_true",
                        help="shadows of the key light (about 2x slower with software GL, "
                             "which servers without a GPU use)")
    parser.add_argument("--inset", action="store_true",
                        help="show each step's heightmap and cost map in a corner")
    parser.add_argument("--antialias", action="store_true",
                        help="4x multisample antialiasing (about 2x slower with software GL)")
    parser.add_argument("--hold", default=None, metavar="S",
                        help="physics runs: seconds of video per step (descent, settling, "
                             "settled scene; default 1); robot runs: pause after each step")
    parser.add_argument("--no-cards", dest="cards", action="store_false",
                        help="no title card and no end card with the metrics")
    parser.add_argument("--still", default=None, metavar="PNG",
                        help="write the state after --step (default: the last step) as a PNG")
    parser.add_argument("--step", default=None, metavar="N", help="the step of --still")
    parser.add_argument("--sheet", default=None, metavar="PNG",
                        help="write a contact sheet: the state after every --every-th step")
    parser.add_argument("--every", default=None, metavar="K",
                        help="steps between contact-sheet tiles (default: up to 12 tiles)")
    parser.add_argument("--columns", default="4", metavar="C", help="contact-sheet columns")


def parse_size(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> ``(1280, 720)``; sizes must be even and within 16..4096 px."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise InvalidInputError(f"--size '{text}' is not WIDTHxHEIGHT in pixels, e.g. 1280x720")
    width, height = (int(p) for p in parts)
    if not (16 <= width <= 4096 and 16 <= height <= 4096) or width % 2 or height % 2:
        raise InvalidInputError(
            f"--size '{text}': width and height must be even and between 16 and 4096 px")
    return width, height


def _number(name: str, text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise InvalidInputError(f"--{name} '{text}' is not a number") from None


def _integer(name: str, text: str | None) -> int | None:
    if text is None:
        return None
    try:
        return int(str(text))
    except ValueError:
        raise InvalidInputError(f"--{name} '{text}' is not a whole number") from None


def video_options(args: argparse.Namespace) -> VideoOptions:
    """The validated :class:`VideoOptions` of parsed ``record`` arguments."""
    width, height = parse_size(str(args.size))
    hold = getattr(args, "hold", None)
    return VideoOptions(camera=args.camera, fps=_number("fps", args.fps), width=width,
                        height=height, speed=_number("speed", args.speed),
                        shadows=getattr(args, "shadows", False),
                        antialias=getattr(args, "antialias", False),
                        inset=getattr(args, "inset", False),
                        hold=None if hold is None else _number("hold", hold),
                        cards=getattr(args, "cards", True))


def run_objects(run: RunData, console: Console | None = None) -> dict:
    """Processed objects with collision hulls (``decompose=True``, cached) of the run's bodies.

    Uses the run's object set spec ``run.json["objects_spec"]`` and ``$SDFPACK_CACHE``.

    Raises:
        RunDirError: the object set no longer has an object the run used.
    """
    from objectlib.cache import ObjectCache
    from objectlib.pipeline import import_entries
    from objectlib.records import ImportOptions
    from sdfpack.objects import set_entries

    names = {b.get("object") for b in run.run["bodies"].values()}
    container = ContainerSpec(**run.run["container"])
    entries, _ = set_entries(str(run.run.get("objects_spec", "builtin")))
    wanted = [e for e in entries if e.name in names]
    summary = import_entries(wanted, ImportOptions(container=container, decompose=True),
                             ObjectCache(), workers=os.cpu_count() or 1)
    missing = sorted(n for n in names if n not in summary.objects)
    if missing:
        raise RunDirError(f"run '{run.path}': objects {', '.join(map(str, missing[:5]))} are "
                          f"not in the object set '{run.run.get('objects_spec')}'")
    if console is not None:
        for skipped in summary.skipped:
            console.print(f"[yellow]warning:[/] {skipped.message()}")
    return summary.objects


def record_video(run: RunData, objects: Mapping[str, ObjectModel], output: str | os.PathLike,
                 options: VideoOptions,
                 progress: Callable[[int, int], None] | None = None) -> int:
    """Renders the run to ``output`` (``.mp4`` or ``.gif``); returns the number of frames.

    Args:
        run: a physics or robot run.
        objects: processed objects with hulls by name (the run's object set).
        output: video file; written to a temporary file next to it, then renamed.
        options: camera, fps, size, speed, hold, cards, shadows and antialiasing.
        progress: called with (frames done, frames total) after each frame.
    """
    out = Path(output)
    if out.suffix.lower() not in FORMATS:
        raise InvalidInputError(f"output '{out}' must end in {' or '.join(FORMATS)}")
    times, qpos = load_trajectory(run)
    cell, model = build_replay_model(run, objects, qpos.shape[1], (options.width, options.height))
    steps, captions = step_captions(run, times)
    rested = rest_captions(run)
    rim = float(cell.T_world_container[2, 3]) + cell.container.height
    timeline = video_timeline(run, times, qpos, steps, options, rim)
    insets = run_insets(run, options.height // 4) if options.inset else []
    renderer = FrameRenderer(cell, model, options, body_rgb(run.run))
    cards = {TITLE: title_lines(run), END: end_lines(run)}
    keep_clear = {TITLE: None, END: renderer.container_box()}
    try:
        with atomic_path(out) as tmp:
            sink = FrameSink(tmp, options.fps)
            try:
                shown, frame = None, None
                for n in range(len(timeline)):
                    row, step, kind = (int(timeline.row[n]), int(timeline.step[n]),
                                       int(timeline.card[n]))
                    rest = bool(timeline.rest[n])
                    if (row, step, kind, rest) != shown:  # a held frame is rendered once
                        text = "" if kind else (rested if rest else captions)[step]
                        frame = renderer.render(timeline.rows[row], text)
                        if insets and not kind:
                            frame = paste_inset(frame, insets[min(step, len(insets) - 1)])
                        if kind:
                            frame = card(frame, cards[kind], keep_clear[kind])
                        shown = (row, step, kind, rest)
                    sink.put(frame)
                    if progress is not None:
                        progress(n + 1, len(timeline))
            finally:
                sink.close()
    finally:
        renderer.close()
    return len(timeline)


def record(run_dir: str | os.PathLike, output: str | os.PathLike, options: VideoOptions,
           console: Console | None = None) -> int:
    """Records ``run_dir`` to ``output``; returns the number of frames (``pack --video``)."""
    if Path(output).suffix.lower() not in FORMATS:
        raise InvalidInputError(f"output '{output}' must end in {' or '.join(FORMATS)}")
    run = read_run(run_dir)
    load_trajectory(run)  # fail fast, before the object library is touched
    check_writable(output)
    objects = run_objects(run, console)
    columns = (TextColumn("[bold]rendering"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=True,
                  disable=console is None) as progress:
        task = progress.add_task("record", total=None)

        def advance(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        return record_video(run, objects, output, options, advance)


OSMESA_RETRY = "SDFPACK_OSMESA_RETRY"
"""Set in the environment of the osmesa retry, so that it does not retry again."""


def record_images(run_dir: str | os.PathLike, options: VideoOptions, still: str | None,
                  step: int | None, sheet: str | None, every: int | None = None,
                  columns: int = 4, console: Console | None = None) -> list[Path]:
    """Writes ``still`` (the state after ``step``) and ``sheet`` (a contact sheet) PNGs of
    ``run_dir``; returns the files written."""
    for name, path in (("--still", still), ("--sheet", sheet)):
        if path is not None and Path(path).suffix.lower() != ".png":
            raise InvalidInputError(f"{name} '{path}' must end in .png")
    run = read_run(run_dir)
    load_trajectory(run)
    for path in (still, sheet):
        if path is not None:
            check_writable(path)
    objects = run_objects(run, console)
    written = []
    if still is not None:
        write_png(still, still_frame(run, objects, options, step))
        written.append(Path(still))
    if sheet is not None:
        write_png(sheet, sheet_image(run, objects, options, every, columns))
        written.append(Path(sheet))
    return written


def run_record(args: argparse.Namespace, console: Console) -> int:
    """Runs ``sdfpack record``; returns the exit code. When EGL cannot render, the command
    runs again with ``MUJOCO_GL=osmesa`` (MuJoCo picks its GL backend once per process)."""
    options = video_options(args)
    still, sheet = getattr(args, "still", None), getattr(args, "sheet", None)
    step, every = _integer("step", getattr(args, "step", None)), _integer(
        "every", getattr(args, "every", None))
    columns = _integer("columns", getattr(args, "columns", "4")) or 0
    video = args.output is not None or (still is None and sheet is None)
    output = Path(args.output) if args.output else Path(args.run_dir) / "demo.mp4"
    start = time.perf_counter()
    try:
        if still is not None or sheet is not None:
            for path in record_images(args.run_dir, options, still, step, sheet, every,
                                      columns, console):
                logging.getLogger(__name__).info("wrote %s", path)
                console.print(f"wrote [bold]{path}[/]")
        if not video:
            return 0
        frames = record(args.run_dir, output, options, console)
    except VideoError as exc:
        if os.environ.get(OSMESA_RETRY) or os.environ.get("MUJOCO_GL", "egl") != "egl":
            raise
        return _retry_with_osmesa(args, output if video else None, exc, console)
    seconds = time.perf_counter() - start
    logging.getLogger(__name__).info("wrote %s: %d frames at %dx%d, %g fps, in %.1f s", output,
                                     frames, options.width, options.height, options.fps,
                                     seconds)
    console.print(f"wrote [bold]{output}[/]: {frames} frames, {frames / options.fps:.1f} s of "
                  f"video at {options.width}x{options.height}, {options.fps:g} fps "
                  f"(rendered in {seconds:.1f} s)")
    return 0


def _retry_with_osmesa(args: argparse.Namespace, output: Path | None, egl_error: VideoError,
                       console: Console) -> int:
    """Runs this record command again in a process that renders with OSMesa."""
    console.print("[yellow]EGL offscreen rendering failed; trying MUJOCO_GL=osmesa[/]")
    argv = ["record", str(args.run_dir), "--camera", args.camera, "--fps", str(args.fps),
            "--size", str(args.size), "--speed", str(args.speed)]
    argv += [] if output is None else ["-o", str(output)]
    argv += [flag for flag, on in (("--shadows", args.shadows), ("--antialias", args.antialias),
                                   ("--inset", args.inset),
                                   ("--no-cards", not getattr(args, "cards", True))) if on]
    for name in ("hold", "still", "step", "sheet", "every", "columns"):
        if getattr(args, name, None) is not None:
            argv += [f"--{name}", str(getattr(args, name))]
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa",
           OSMESA_RETRY: "1"}
    retry = subprocess.run([sys.executable, "-m", "sdfpack.cli", *argv], env=env,
                           capture_output=True, text=True)
    if retry.returncode == 0:
        console.print(retry.stdout.strip())
        return 0
    raise VideoError(f"neither MUJOCO_GL=egl nor MUJOCO_GL=osmesa can render here (egl: "
                     f"{egl_error}; osmesa: {retry.stderr.strip().splitlines()[-1:] or '?'}); "
                     f"install an EGL driver (GPU or Mesa) or libOSMesa")
