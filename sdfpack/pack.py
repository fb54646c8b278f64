"""The ``pack`` subcommand: one episode on one sequence, written to a run directory."""

from __future__ import annotations

import argparse
import logging
import platform
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from objectlib.records import PIPELINE_VERSION
from planner.container import ContainerSpec
from planner.episode import EpisodeResult, StepRecord, run_episode
from planner.errors import InputFileError, InvalidInputError, PlannerError, UnknownNameError
from planner.fileio import check_writable
from planner.heuristics import method_yaws, turns_objects
from planner.packer import Packer, PackerConfig
from planner.sequences import generate_sequences, load_sequences
from planner.shapes import ObjectShape
from sdfpack.hosts import check_host
from sdfpack.objects import load_object_set
from sdfpack.pack_args import MODES
from sdfpack.resume import open_run, resumed_args, write_trajectory
from sdfpack.twin_setup import (
    body_records,
    twin_camera,
    twin_clearance,
    twin_executor,
    twin_shapes,
)
from twin.runlog import check_run_target

LOG = logging.getLogger(__name__)


def _sequence(args: argparse.Namespace, shapes: dict[str, ObjectShape]) -> list[ObjectShape]:
    names = getattr(args, "sequence_names", None)
    if names is not None:  # resuming: the run's own sequence
        unknown = sorted(set(names) - set(shapes))
        if unknown:
            raise InvalidInputError(f"the run's sequence names objects the object set lacks: "
                                    f"{', '.join(unknown[:5])}")
        return [shapes[n] for n in names]
    if args.sequence is None:
        return generate_sequences(list(shapes), 1, args.length, args.seed).resolve(shapes, 0)
    file, sep, index = args.sequence.rpartition(":")
    if not sep or not index.isdigit():
        file, index = args.sequence, "0"
    loaded = load_sequences(file, list(shapes))
    case = int(index)
    if case >= len(loaded.sequences):
        raise InputFileError(file, f"holds {len(loaded.sequences)} sequences: no sequence "
                                   f"{case} (--sequence FILE:IDX counts from 0)")
    try:
        return loaded.resolve(shapes, case)
    except UnknownNameError as exc:
        raise InputFileError(file, f"sequences.{case}: {exc}") from None


def _step_payload(record: StepRecord, heightmap_after: np.ndarray, tsdf) -> tuple[dict, dict]:
    proposal = record.proposal
    arrays: dict[str, np.ndarray] = {
        "heightmap_before": proposal.heightmap,
        "heightmap_after": heightmap_after,
    }
    if tsdf is not None:
        arrays["tsdf"] = tsdf.values.cpu().numpy()
    arrays.update(proposal.map_arrays())
    planned = record.placement.to_dict() if record.placement else None
    execution = dict(record.outcome.info) if record.outcome else None
    executed = execution.pop("executed", None) if execution else None
    info = {
        "buffer": list(record.buffer),
        "placement": executed or planned,  # what was carried out (rehearsal may move it)
        "planned": planned,
        "candidates": [c.to_dict() for c in proposal.candidates],
        "success": record.success,
        "failed_objects": list(record.failed_objects),
        "timings": proposal.timings,
        "maps": proposal.map_records(),
        "execution": execution,
        "episode": record.state.to_dict(),
    }
    return info, arrays


def _meta(
    args: argparse.Namespace,
    container: ContainerSpec,
    config: PackerConfig,
    sequence: list[ObjectShape],
) -> dict:
    from importlib.metadata import version

    import torch

    objects = {
        s.name: {
            "volume": s.volume,
            "extents": list(s.extents),
            "yaws": [o.yaw for o in s.orientations if o.upright],
            **({"resting_poses": [list(q) for q in dict.fromkeys(
                o.rest for o in s.orientations if not o.upright)]}
               if not all(o.upright for o in s.orientations) else {}),
            **s.metadata,
        }
        for s in sequence
    }
    return {
        "mode": args.mode,
        "objects_spec": args.objects,
        "seed": args.seed,
        "container": asdict(container),
        "config": {
            "method": config.method,
            "order": config.order,
            "buffer_size": config.buffer_size,
            "weights": asdict(config.weights),
            "stability": asdict(config.stability),
            "truncation": config.truncation,
            "max_objects": args.max_objects,
            "length": args.length,
        },
        "versions": {
            "sdfpack": version("sdfpack"),
            "objectlib": PIPELINE_VERSION,
            "numpy": np.__version__,
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
        "sequence": [s.name for s in sequence],
        "objects": objects,
    }


def run_pack(args: argparse.Namespace, console: Console) -> int:
    """Runs one packing episode (or continues one) and writes its run directory; returns the
    exit code."""
    started = time.perf_counter()
    if getattr(args, "resume", False):
        args = resumed_args(args)
    if args.mode not in MODES:
        raise InvalidInputError(f"mode '{args.mode}' does not exist. Available: {', '.join(MODES)}")
    if args.video and args.mode == "geometric":
        raise InvalidInputError("--video needs --mode physics or robot (a trajectory to render)")
    if args.video and Path(args.video).suffix.lower() not in (".mp4", ".gif"):
        raise InvalidInputError(f"--video '{args.video}' must end in .mp4 or .gif")
    if args.max_objects is not None and args.max_objects < 1:
        raise InvalidInputError(f"--max-objects must be positive, got {args.max_objects}")
    check_run_target(args.out)  # a file in the way fails before anything is built or written
    if args.video:
        check_writable(args.video)
    twin_clearance(args)  # a bad --clearance or camera fails before the cell is built
    camera = twin_camera(args)
    container = ContainerSpec.parse(args.container)
    if args.mode != "geometric":
        from twin.cell import check_in_view

        check_in_view(camera, container)
    config = PackerConfig(method=args.method, order=args.order, buffer_size=args.buffer)
    loaded = load_object_set(args.objects, container, method_yaws(args.method),
                             rests=turns_objects([args.method]))
    for warning in loaded.warnings:
        console.print(f"[yellow]warning:[/] {warning}")
    sequence = _sequence(args, loaded.shapes)
    LOG.info("%s: %d objects loaded, a sequence of %d, method %s, order %s, buffer %d, "
             "mode %s, container %s", args.out, len(loaded.shapes), len(sequence), args.method,
             args.order, args.buffer, args.mode, container.label())
    if args.view:
        check_host(args.host, getattr(args, "allow_remote", False), console, "see the run")
    executor = twin_executor(args, container, sequence, console, camera)
    if executor is not None:
        try:
            executor.camera.open()  # no GL context: one error before the run is written
        except PlannerError:
            executor.close()
            raise
        sequence = twin_shapes(sequence, executor, twin_clearance(args))
    meta = _meta(args, container, config, sequence)
    if executor is not None:
        meta["rehearsal"] = asdict(executor.rehearsal_params)
        meta["nudge"] = asdict(executor.nudger.params)
        meta["clearance"] = twin_clearance(args)
        meta["camera"] = asdict(executor.cell.camera)
        meta["bodies"] = body_records(executor)
        meta["T_world_container"] = executor.cell.T_world_container.tolist()
    writer, start = open_run(args, meta, executor)
    live = _start_live_view(args, console) if args.view else None
    packed_volume = sum(loaded.shapes[n].volume for n in start.packed) if start else 0.0
    total = min(len(sequence), args.max_objects or len(sequence))
    with Progress(
        TextColumn("[bold]packing"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("pack", total=total, status="",
                                 completed=len(start.packed) if start else 0)
        packer = Packer(container, config)

        def on_step(record: StepRecord, heightmap: np.ndarray) -> None:
            nonlocal packed_volume
            if record.success and record.placement is not None:
                packed_volume += loaded.shapes[record.placement.object_name].volume
                progress.advance(task)
            info, arrays = _step_payload(record, heightmap, packer.tsdf)
            if executor is not None:
                times, frames = executor.take_trajectory()
                arrays["trajectory_time"], arrays["trajectory_qpos"] = times, frames
                arrays.update(executor.snapshot())
            writer.write_step(
                info, arrays, {"packed_volume": packed_volume, "steps": record.step + 1}
            )
            chosen = record.placement.object_name if record.placement is not None else None
            LOG.info("step %d: %s %s; %.1f cm3 packed, %.2f s planning", record.step,
                     chosen or "nothing fitted of", "placed" if record.success else
                     f"failed ({', '.join(record.failed_objects) or chosen})",
                     packed_volume * 1e6, record.plan_time)
            if live is not None:
                live.refresh()
                live.select_step(record.step)
            progress.update(task, status=f"{packed_volume * 1e6:,.0f} cm³")

        try:
            result = run_episode(sequence, container, config, executor=executor,
                                 max_objects=args.max_objects, on_step=on_step, packer=packer,
                                 start=start)
        finally:
            if executor is not None:
                executor.close()
    if executor is not None:
        write_trajectory(writer)
    metrics = result.metrics.to_dict()
    metrics.update(_drift_summary([s["execution"] for s in writer.steps
                                   if s.get("execution")]))
    # set-up, episode and records, without the video (since the resume, for a resumed run)
    metrics["wall_time"] = time.perf_counter() - started
    writer.finish(metrics)
    LOG.info("finished: %d objects packed, %d failed, %.1f cm3, %.1f s", result.metrics.count,
             result.metrics.failed, result.metrics.packed_volume * 1e6, metrics["wall_time"])
    _print_summary(console, result, Path(args.out))
    if args.video:
        from sdfpack.record import record
        from twin.video import VideoOptions

        frames = record(args.out, args.video, VideoOptions(), console)
        LOG.info("video: %s (%d frames)", args.video, frames)
        console.print(f"video: [bold]{args.video}[/] ({frames} frames)")
    if live is not None:
        _linger(live, args.view_linger, console)
    else:
        console.print(f"View it: [bold]sdfpack view {args.out}[/]")
    return 0


def _start_live_view(args: argparse.Namespace, console: Console):
    """Starts the replay viewer on the run being written (``pack --view``)."""
    from web.app import ReplayApp

    app = ReplayApp(args.out, host=args.host, port=args.port).start()
    console.print(f"live view: [bold]{app.url}[/]")
    return app


def _linger(app, seconds: float, console: Console) -> None:
    """Keeps the live viewer up after the episode: ``seconds`` (< 0: until Ctrl-C)."""
    app.refresh()
    try:
        if seconds < 0:
            console.print(f"episode done; still serving {app.url} (Ctrl-C to stop)")
            while True:
                time.sleep(1.0)
        time.sleep(seconds)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


def _drift_summary(executions: list[dict]) -> dict:
    """Predicted-vs-settled statistics of the executed placements (twin modes)."""
    infos = [i for i in executions if "position_drift" in i]
    if not infos:
        return {}
    drift = np.array([i["position_drift"] for i in infos])
    tilt = np.degrees([i["tilt"] for i in infos])
    within = (drift <= 0.01) & (tilt <= 5.0)
    return {"drift_median": float(np.median(drift)), "drift_max": float(drift.max()),
            "tilt_max_deg": float(tilt.max()), "realised_fraction": float(within.mean()),
            "left_container": int(sum(not i["in_container"] for i in infos)),
            "arm_wall_contacts": int(sum(i.get("arm_wall_contacts", 0) for i in infos))}


def _print_summary(console: Console, result: EpisodeResult, out: Path) -> None:
    m = result.metrics
    table = Table(title=f"{result.config.method} · {result.config.order} order · "
                  f"{result.container.label()} m container")
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [
        ("packed volume", f"{m.packed_volume * 1e6:,.0f} cm³"),
        ("objects packed", str(m.count)),
        ("failed placements", str(m.failed)),
        ("compactness", f"{m.compactness:.3f}"),
        ("pyramidality", f"{m.pyramidality:.3f}"),
        ("max height", f"{m.max_height * 100:.1f} cm"),
        ("plan time median", f"{m.time_median * 1e3:.1f} ms"),
        ("plan time p95", f"{m.time_p95 * 1e3:.1f} ms"),
    ]
    for name, value in rows:
        table.add_row(name, value)
    console.print(table)
    console.print(f"Run directory: [bold]{out}[/] (run.json, steps/*.npz, metrics.json)")
