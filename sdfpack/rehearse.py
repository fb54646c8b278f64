"""``sdfpack rehearse JOB --out DIR``: plan and rehearse a real cell's next placement.

The composition root of the real-cell path: the job (:mod:`realcell.job`), the objects it
names (:mod:`objectlib`, with collision hulls), the rehearsal (:mod:`realcell.rehearse`) and
the output directory (:mod:`realcell.plan_dir`).
"""

from __future__ import annotations

import argparse
import logging
import os
from collections.abc import Mapping

from rich.console import Console
from rich.table import Table

from objectlib.cache import ObjectCache
from objectlib.pipeline import import_entries
from objectlib.records import ImportOptions, ProcessedObject
from planner.container import ContainerSpec
from planner.errors import UnknownNameError
from planner.shapes import ObjectShape
from realcell.errors import JobError
from realcell.job import Job, load_job
from realcell.rehearse import RehearsalPlan, RehearseOptions, job_container
from sdfpack.objects import BUILTIN, set_entries


def add_rehearse_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``sdfpack rehearse``."""
    parser.add_argument("job", help="job file (YAML or JSON); its paths are relative to it")
    parser.add_argument("--out", required=True, help="output directory (must not exist, or be "
                        "empty): plan.json, scan.npz")
    parser.add_argument("--no-rehearse", dest="rehearse", action="store_false",
                        help="plan and time the motion without simulating the step")
    parser.add_argument("--speed-scale", type=float, default=0.5,
                        help="fraction of the Panda's velocity, acceleration and jerk limits "
                             "the trajectory uses (default 0.5)")
    parser.add_argument("--after", metavar="NEXT_FRAME", default=None,
                        help="compare the next real frame with the prediction in --out (a "
                             "directory of an earlier rehearse) instead of planning")


def hulled_models(spec: str, names: list[str] | tuple[str, ...], container: ContainerSpec,
                  console: Console | None = None) -> dict[str, ProcessedObject]:
    """The named objects of object set ``spec`` with collision hulls (cached in the object
    cache); a name the set lacks is left out."""
    entries, _ = set_entries(spec)
    wanted = [e for e in entries if e.name in set(names)]
    options = ImportOptions(container=container, decompose=True)
    summary = import_entries(wanted, options, ObjectCache(), workers=os.cpu_count() or 1)
    for skipped in summary.skipped:
        if console is not None:
            console.print(f"[yellow]warning:[/] {skipped.message()}")
    return dict(summary.objects)


def builtin_models(names: tuple[str, ...], container: ContainerSpec
                   ) -> tuple[dict[str, ProcessedObject], dict[str, ObjectShape]]:
    """Built-in objects with collision hulls and their planner shapes for ``container``."""
    models = hulled_models(BUILTIN, names, container)
    return models, {n: m.planner_shape(container) for n, m in models.items()}


def job_objects(job: Job, console: Console | None = None) -> dict[str, ProcessedObject]:
    """The buffer's objects with collision hulls.

    Raises:
        JobError: a buffer name the object set does not have (the message lists them).
    """
    entries, _ = set_entries(job.objects)
    known = {e.name for e in entries}
    for k, name in enumerate(job.buffer):
        if name not in known:
            raise JobError(job.source.name, f"buffer.{k}",
                           str(UnknownNameError("object", name, known)))
    return hulled_models(job.objects, job.buffer, job_container(job), console)


def run_rehearse(args: argparse.Namespace, console: Console) -> int:
    """Runs ``sdfpack rehearse``; returns the exit status."""
    from realcell.plan_dir import write_plan_dir
    from realcell.rehearse import rehearse

    job = load_job(args.job)
    if args.after is not None:
        from sdfpack.rehearse_after import run_after

        return run_after(job, args, console)
    options = RehearseOptions(rehearse=args.rehearse, speed_scale=args.speed_scale)
    objects = job_objects(job, console)
    log = logging.getLogger(__name__)
    log.info("job %s: %d frames, buffer %s", args.job, len(job.frames), ", ".join(job.buffer))
    plan = rehearse(job, objects, options)
    log.info("rehearsal: %s; %d step(s)%s", plan.status, len(plan.steps),
             f"; {plan.message}" if plan.message else "")
    out = write_plan_dir(args.out, job, plan)
    log.info("wrote %s", out)
    _print_plan(console, plan, out, objects)
    return 0


def _print_plan(console: Console, plan: RehearsalPlan, out, objects: Mapping) -> None:
    table = Table(title=f"rehearsal: {plan.status}", show_header=False)
    scan = plan.scan.result
    table.add_row("scan", f"{scan.observed.mean():.0%} of the cells observed, "
                  f"{scan.valid_fraction:.0%} valid pixels")
    fit = plan.scan.pose_fit
    table.add_row("camera pose", "corrected by " + ", ".join(
        f"{v:+.1f}" for v in fit["translation_mm"]) + f" mm, {fit['rotation_deg']:.2f} deg "
        "(fitted to the tote)" if fit.get("used") else
        f"as given ({fit.get('why', 'not refined')})")
    for step in plan.steps:
        attempt = step.attempt
        x, y, z = step.T_base_object[:3, 3]
        table.add_row("object", step.object)
        table.add_row("pose (base)", f"x {x:.3f}  y {y:.3f}  z {z:.3f} m, yaw "
                      f"{step.placement.yaw * 57.29578:.0f} deg")
        drift = "not simulated" if attempt.drift is None else \
            f"drift {attempt.drift * 1000:.1f} mm, tilt {attempt.tilt_deg:.1f} deg"
        table.add_row("rehearsal", f"{'passed' if attempt.passed else 'MISSED'}: {drift} "
                      f"({len(step.rehearsal.attempts)} executed)")
        table.add_row("trajectory", f"{attempt.trajectory.duration:.1f} s, "
                      f"{len(step.rehearsal.attempts)} attempt(s)")
    if plan.message:
        table.add_row("why", plan.message)
    table.add_row("time", ", ".join(f"{k} {v:.2f} s" for k, v in plan.timings.items()))
    console.print(table)
    console.print(f"wrote {out}/plan.json and {out}/scan.npz")
