"""Twin modes of ``sdfpack pack``: the executor, its objects with collision hulls, and the
planner shapes that go with them."""

from __future__ import annotations

import argparse
import os
from dataclasses import replace
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from objectlib.cache import ObjectCache
from objectlib.pipeline import import_entries
from objectlib.records import ImportOptions
from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.shapes import ObjectShape
from sdfpack.objects import set_entries

if TYPE_CHECKING:
    from twin.cell import CameraSpec


def hulled_objects(args: argparse.Namespace, container: ContainerSpec, names: set[str],
                    console: Console) -> dict:
    """Processed objects with collision hulls (cached) for the named objects only."""
    entries, _ = set_entries(args.objects)
    wanted = [e for e in entries if e.name in names]
    columns = (TextColumn("[bold]collision hulls"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[name]}"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task("import", total=len(wanted), name="")

        def done(name: str) -> None:
            progress.update(task, advance=1, name=name)

        summary = import_entries(wanted, ImportOptions(container=container, decompose=True),
                                 ObjectCache(), workers=os.cpu_count() or 1, progress=done)
    for skipped in summary.skipped:
        console.print(f"[yellow]warning:[/] {skipped.message()}")
    return summary.objects


def twin_executor(args: argparse.Namespace, container: ContainerSpec,
                  sequence: list[ObjectShape], console: Console,
                  camera: CameraSpec | None = None):
    """The twin executor of ``--mode physics|robot`` (None in geometric mode); ``camera``: a
    :class:`twin.cell.CameraSpec` for the scan cameras (default: the cell's one camera).

    Every arrival of the sequence gets a body: an object the twin loses (set aside, dropped)
    does not end the episode, so no bound short of the sequence holds. Parked bodies are
    weightless and collide with nothing (80 bodies step about 30 % slower than 41).
    """
    if args.mode == "geometric":
        return None
    from twin.physics import PhysicsExecutor
    from twin.robot import RobotExecutor

    count = len(sequence)
    hulled = hulled_objects(args, container, {s.name for s in sequence[:count]}, console)
    missing = sorted({s.name for s in sequence[:count]} - set(hulled))
    if missing:
        raise InvalidInputError(f"objects without collision hulls: {', '.join(missing[:5])}")
    objects = [hulled[s.name] for s in sequence[:count]]
    console.print(f"building the MuJoCo cell with {len(objects)} object bodies ...")
    cls = RobotExecutor if args.mode == "robot" else PhysicsExecutor
    return cls(objects, container, rehearsal=rehearsal_params(args), nudge=nudge_params(args),
               camera=camera)


def rehearsal_params(args: argparse.Namespace):
    """Rehearsal settings of a twin run (``--no-rehearse`` switches it off)."""
    from twin.rehearsal import RehearsalParams

    return RehearsalParams(enabled=getattr(args, "rehearse", True))


TWIN_CLEARANCE = 0.0
"""[m] footprint slack of planner shapes in physics and robot modes. None by default: the
twin nudges each placement into the free space its depth frame shows (:mod:`twin.nudge`),
which keeps the gaps placing with millimetre errors needs without costing a whole cell for
every object within a few millimetres of a whole number of cells (``--clearance 4`` was the
default before)."""


def nudge_params(args: argparse.Namespace):
    """Nudge settings of a twin run (``--no-nudge`` switches it off)."""
    from twin.nudge import NudgeParams

    enabled = getattr(args, "nudge", True)
    margin = getattr(args, "scan_margin", None)  # only a resumed run has one: it keeps it
    if margin is None:
        return NudgeParams(enabled=enabled)
    return NudgeParams(enabled=enabled, scan_margin=float(margin))


def twin_clearance(args: argparse.Namespace) -> float:
    """Footprint clearance [m] of a twin run (``--clearance`` in mm, default
    :data:`TWIN_CLEARANCE`)."""
    mm = getattr(args, "clearance", None)
    if mm is None:
        return TWIN_CLEARANCE
    if not 0.0 <= mm < 50.0:  # NaN fails too
        raise InvalidInputError(f"--clearance must be in [0, 50) mm, got {mm}")
    return mm / 1000.0


def twin_camera(args: argparse.Namespace) -> CameraSpec:
    """The scan cameras of a twin run: ``--camera WxH`` [px], ``--camera-views X,Y;...``,
    the cameras' offsets from the container centre [m], ``--camera-fovy`` [deg] and
    ``--camera-above-rim`` [m] above the rim (default: :class:`twin.cell.CameraSpec`'s one
    640x480 camera over the centre).

    Raises:
        InvalidInputError: a malformed or implausible size, view, field of view or height.
    """
    from twin.cell import CAMERA_ABOVE_RIM_M, CAMERA_FOVY_DEG, CAMERA_SIDE_PX, CameraSpec

    size = getattr(args, "camera", None) or "640x480"
    views = getattr(args, "camera_views", None) or "0,0"
    try:
        width, height = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise InvalidInputError(f"--camera must be WxH in pixels, got '{size}'") from None
    lo, hi = CAMERA_SIDE_PX
    if not (lo <= width <= hi and lo <= height <= hi):
        raise InvalidInputError(f"--camera {size}: each side must be {lo}-{hi} pixels")
    try:
        offsets = tuple((float(x), float(y)) for x, y in
                        (view.split(",") for view in views.split(";")))
    except ValueError:
        raise InvalidInputError(f"--camera-views must be X,Y[;X,Y...] in metres, got "
                                f"'{views}'") from None
    if not all(abs(c) <= 0.5 for view in offsets for c in view):  # NaN fails too
        raise InvalidInputError(f"--camera-views {views}: offsets must be within 0.5 m of "
                                f"the container centre")
    fovy = getattr(args, "camera_fovy", None)
    fovy = CameraSpec.fovy_deg if fovy is None else fovy
    lo, hi = CAMERA_FOVY_DEG
    if not lo <= fovy <= hi:  # NaN fails too
        raise InvalidInputError(f"--camera-fovy must be in [{lo:g}, {hi:g}] degrees, got {fovy}")
    above = getattr(args, "camera_above_rim", None)
    above = CameraSpec.height_above_rim if above is None else above
    lo, hi = CAMERA_ABOVE_RIM_M
    if not lo <= above <= hi:
        raise InvalidInputError(f"--camera-above-rim must be in [{lo:g}, {hi:g}] m above the rim, "
                                f"got {above}")
    return CameraSpec(width=width, height=height, fovy_deg=fovy, height_above_rim=above,
                      views=offsets)


def twin_shapes(sequence: list[ObjectShape], executor,
                clearance: float = TWIN_CLEARANCE) -> list[ObjectShape]:
    """The sequence's shapes rasterised again from the twin's collision hulls with
    ``clearance`` [m] of footprint slack: in physics and robot modes the planner plans with
    the geometry the simulation collides with."""
    objects = {o.name: o for o in executor.objects}
    shapes: dict[str, ObjectShape] = {}
    for s in sequence:
        if s.name not in shapes:
            obj = objects.get(s.name)
            if obj is None:
                shapes[s.name] = s
                continue
            shapes[s.name] = shape_like(obj, executor.cell.container, s, clearance)
    return [shapes[s.name] for s in sequence]


def shape_like(obj, container: ContainerSpec, base: ObjectShape,
               clearance: float = 0.0) -> ObjectShape:
    """The planner shape of processed object ``obj`` (rasterised from its hulls) with the
    yaws and resting poses of ``base`` and its metadata, ``clearance`` [m] of slack."""
    shape = obj.planner_shape(container, tuple(o.yaw for o in base.orientations if o.upright),
                              clearance=clearance,
                              rests=tuple(dict.fromkeys(o.rest for o in base.orientations)))
    return replace(shape, metadata={**shape.metadata, **base.metadata})


def body_records(executor) -> dict:
    """Which MuJoCo body holds which arrival, and where its free joint lives in qpos."""
    return {body: {"object": obj.name,
                   "qposadr": int(executor.model.joint(f"{body}/free").qposadr[0])}
            for body, obj in zip(executor.bodies, executor.objects, strict=True)}
