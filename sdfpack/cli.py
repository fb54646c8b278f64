"""Command line entry point ``sdfpack``: the composition root of planner, twin and web.

Every bad input ends in one line on stderr naming the problem and exit status 2. The
long-running commands (``pack``, ``bench``, ``record``, ``rehearse``) also append what was
run, their milestones and any failure (with the traceback of an unexpected one) to
``log.txt`` in their directory (:mod:`sdfpack.commandlog`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from rich.console import Console

from planner.errors import PlannerError
from planner.threads import limit_threads
from sdfpack.commandlog import LOGGER, command_log


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    from sdfpack.bench_args import add_bench_arguments
    from sdfpack.calibrate_cli import add_calibrate_arguments
    from sdfpack.objects_cli import add_objects_arguments
    from sdfpack.pack_args import add_pack_arguments
    from sdfpack.record import add_record_arguments
    from sdfpack.rehearse import add_rehearse_arguments
    from sdfpack.serve import add_serve_arguments
    from web.view import add_view_arguments

    parser = argparse.ArgumentParser(prog="sdfpack", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    add_pack_arguments(commands.add_parser("pack", help="pack one sequence, write a run directory"))
    add_bench_arguments(commands.add_parser("bench", help="benchmark methods over many sequences"))
    add_view_arguments(commands.add_parser("view", help="replay a run directory in the browser"))
    add_objects_arguments(commands.add_parser("objects", help="import, list and show objects"))
    add_record_arguments(commands.add_parser("record", help="render a twin run to MP4 or GIF"))
    add_rehearse_arguments(commands.add_parser(
        "rehearse", help="plan and rehearse a real cell's next placement from its frames"))
    add_calibrate_arguments(commands.add_parser(
        "calibrate", help="fit a job's container pose from a frame of the empty tote"))
    add_serve_arguments(commands.add_parser(
        "serve", help="the rehearsal as a local HTTP service for a cell controller"))
    return parser


RUNNERS: dict[str, tuple[str, str]] = {
    "pack": ("sdfpack.pack", "run_pack"),
    "record": ("sdfpack.record", "run_record"),
    "objects": ("sdfpack.objects_cli", "run_objects"),
    "rehearse": ("sdfpack.rehearse", "run_rehearse"),
    "calibrate": ("sdfpack.calibrate_cli", "run_calibrate"),
    "serve": ("sdfpack.serve", "run_serve"),
    "view": ("web.view", "run_view"),
    "bench": ("sdfpack.bench", "run_bench"),
}
"""The module and function that run each sub-command (imported on demand: a command loads
only what it needs)."""


def _dispatch(args: argparse.Namespace, console: Console) -> int:
    """Runs the sub-command ``args.command``; returns its exit status."""
    if args.command == "view":
        from sdfpack.hosts import check_host

        check_host(args.host, args.allow_remote, console, "see the run")
    module, name = RUNNERS[args.command]
    return getattr(importlib.import_module(module), name)(args, console)


def _has(name: str) -> Callable[[Path], bool]:
    return lambda folder: (folder / name).is_file()


LOGGED: dict[str, tuple[str, Callable[[Path], bool]]] = {
    "pack": ("out", _has("run.json")),
    "bench": ("out", lambda folder: (folder / "config.json").is_file()
              or (folder / "cases").is_dir()),
    "record": ("run_dir", _has("run.json")),
    "rehearse": ("out", _has("plan.json")),
}
"""Commands that write ``log.txt``: the argument naming their directory, and when that
directory is theirs (:mod:`sdfpack.commandlog`)."""


def _gl_backend_error() -> str | None:
    """Why MuJoCo cannot be imported with this ``MUJOCO_GL`` (an unknown backend), or None.

    Every command imports MuJoCo, which refuses an unknown backend at import time."""
    try:
        import mujoco  # noqa: F401
    except RuntimeError as exc:
        if "MUJOCO_GL" not in str(exc):
            raise
        return f"{exc} (use egl, osmesa or glfw)"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``sdfpack``; returns the process exit status."""
    problem = _gl_backend_error()
    if problem is not None:
        print(f"sdfpack: error: {problem}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    limit_threads(1)
    console = Console(stderr=False)
    logged = LOGGED.get(args.command)
    folder = getattr(args, logged[0], None) if logged else None
    with (command_log(Path(folder), logged[1], args.command, argv) if folder is not None
          else contextlib.nullcontext(logging.getLogger(LOGGER))) as log:
        try:
            code = _dispatch(args, console)
        except PlannerError as exc:
            log.error("error: %s", exc)
            print(f"sdfpack {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            log.warning("interrupted")
            print(f"sdfpack {args.command}: interrupted", file=sys.stderr)
            return 130
        except BaseException:
            log.exception("unexpected error")
            raise
        log.info("finished: exit status %d", code)
        return code


if __name__ == "__main__":
    sys.exit(main())
