"""``sdfpack pack --resume``: reopen an unfinished run directory and continue its episode."""

from __future__ import annotations

import argparse

import numpy as np

from planner.episode import EpisodeState
from twin.runlog import RunDirError, RunFileError, RunWriter, atomic_write_npz, read_run


def resumed_args(args: argparse.Namespace) -> argparse.Namespace:
    """The options of the unfinished run in ``args.out``: the run's own settings win.

    Raises:
        RunDirError: no run, a finished one, or a missing or damaged file of it (before
            anything is built).
    """
    data = read_run(args.out)
    run = data.run
    if run.get("status") == "finished":
        raise RunDirError(f"run '{args.out}' already finished: nothing to resume")
    data.check_steps()
    cfg = run.get("config", {})
    c = run.get("container", {})
    try:
        resumed = {"mode": run["mode"], "objects": run["objects_spec"], "seed": run["seed"],
                   "method": cfg["method"], "order": cfg["order"], "buffer": cfg["buffer_size"],
                   "max_objects": cfg.get("max_objects"), "length": cfg.get("length"),
                   "container": f"{c['width']}x{c['depth']}x{c['height']}",
                   "sequence_names": list(run["sequence"]),
                   "rehearse": run.get("rehearsal", {}).get("enabled", True),
                   # runs before the nudge: grid poses, 4 mm clearance
                   "nudge": run.get("nudge", {}).get("enabled", False),
                   "scan_margin": run.get("nudge", {}).get("scan_margin", 0.0),
                   "clearance": 1000 * run.get("clearance", 0.004)}
        from twin.cell import CameraSpec

        camera = CameraSpec.from_record(run.get("camera"))  # before camera options: D435
        resumed["camera"] = f"{camera.width}x{camera.height}"
        resumed["camera_views"] = ";".join(f"{x!r},{y!r}" for x, y in camera.views)
        resumed["camera_fovy"] = camera.fovy_deg
        resumed["camera_above_rim"] = camera.height_above_rim
    except (KeyError, TypeError) as exc:
        raise RunDirError(f"run '{args.out}' lacks the settings to resume it: {exc}") from None
    return argparse.Namespace(**{**vars(args), **resumed})


def open_run(args: argparse.Namespace, meta: dict, executor):
    """The run writer and, when resuming, the episode state to continue from (the
    executor's scene restored to it)."""
    if not getattr(args, "resume", False):
        return RunWriter(args.out, meta), None
    writer = RunWriter.resume(args.out)
    data = read_run(args.out)
    recorded = data.run
    library = recorded.get("versions", {}).get("objectlib")
    if library != meta["versions"]["objectlib"]:
        raise RunDirError(f"run '{args.out}' was recorded with object library {library}, this "
                          f"sdfpack has {meta['versions']['objectlib']}: its objects differ, "
                          f"start a new run")
    if recorded.get("bodies") != meta.get("bodies") or \
            recorded.get("sequence") != meta["sequence"]:
        raise RunDirError(f"run '{args.out}' was recorded with other objects or bodies: "
                          f"cannot resume it with this object set")
    if not writer.steps:
        return writer, None
    last = writer.steps[-1]
    if "episode" not in last:
        raise RunDirError(f"run '{args.out}' was written by an sdfpack without --resume")
    arrays = data.step_arrays(len(writer.steps) - 1)
    start = EpisodeState.from_dict(last["episode"], arrays["heightmap_after"])
    if executor is not None:
        executor.restore(arrays)
    return writer, start


def write_trajectory(writer: RunWriter) -> None:
    """``trajectory.npz``: every step's trajectory chunk, in order (resumed runs too)."""
    data = read_run(writer.path)
    times, frames = [], []
    for index in range(len(writer.steps)):  # only the two trajectory arrays of each file
        step = data.step_arrays(index, keys=("trajectory_time", "trajectory_qpos"))
        if "trajectory_time" in step:
            times.append(step["trajectory_time"])
            frames.append(step["trajectory_qpos"])
            if frames[-1].shape[1] != frames[0].shape[1]:
                raise RunFileError(data.step_file(index), f"trajectory_qpos has "
                                   f"{frames[-1].shape[1]} columns, earlier steps "
                                   f"{frames[0].shape[1]}")
    if times:
        atomic_write_npz(writer.path / "trajectory.npz",
                         {"time": np.concatenate(times), "qpos": np.concatenate(frames)})
