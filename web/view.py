"""The ``sdfpack view RUN_DIR`` subcommand: its arguments and serving a ``ReplayApp``."""

from __future__ import annotations

import argparse
import sys
import time

from rich.console import Console

from twin.runlog import RunDirError
from web.app import ReplayApp


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sdfpack view``."""
    parser.add_argument("run_dir", metavar="RUN_DIR", help="run directory written by pack")
    parser.add_argument("--port", type=int, default=8080, help="TCP port (0: any free port)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1; another needs "
                        "--allow-remote)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow binding to a non-loopback address (prints a warning)")
    parser.add_argument("--compare", metavar="RUN_DIR",
                        help="second run directory shown beside the first")


def run_view(args: argparse.Namespace, console: Console) -> int:
    """Serves the viewer until Ctrl-C; returns the exit status (2 for a bad run directory).

    The command line checks ``--host`` first (:func:`sdfpack.hosts.check_host`: loopback
    unless ``--allow-remote``)."""
    try:
        app = ReplayApp(args.run_dir, host=args.host, port=args.port,
                        compare=getattr(args, "compare", None))
        app.start()
    except RunDirError as exc:
        print(f"sdfpack view: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sdfpack view: error: cannot serve on {args.host}:{args.port}: {exc}",
              file=sys.stderr)
        return 2
    try:
        console.print(f"Viewer of [bold]{app.run_dir}[/] at [bold]{app.url}[/] (Ctrl-C to stop)")
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        return 0
    finally:
        app.stop()
