"""Command-line options of ``sdfpack pack``."""

from __future__ import annotations

import argparse

from planner.heuristics import HEURISTICS
from planner.packer import ORDERS
from planner.sequences import DEFAULT_LENGTH
from sdfpack.twin_setup import TWIN_CLEARANCE

MODES = ("robot", "physics", "geometric")


def add_pack_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``pack`` options to ``parser``."""
    parser.add_argument(
        "--objects", default="builtin", help="builtin, a mesh folder, or both comma-separated"
    )
    parser.add_argument("--sequence", default=None, help="FILE:IDX, a case of a sequence file")
    parser.add_argument("--method", default="sdf", help=f"one of {', '.join(HEURISTICS)}")
    parser.add_argument("--order", default="fixed", help=f"one of {', '.join(ORDERS)}")
    parser.add_argument(
        "--buffer", type=int, default=5,
        help="buffer size K (an episode ends when K objects found no placement)"
    )
    parser.add_argument("--mode", default="geometric", help=f"one of {', '.join(MODES)}")
    parser.add_argument("--container", default="0.32x0.32x0.30", help="inner size WxDxH in metres")
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated sequence")
    parser.add_argument(
        "--length", type=int, default=DEFAULT_LENGTH, help="objects in a generated sequence"
    )
    parser.add_argument(
        "--max-objects", type=int, default=None, help="stop after packing this many"
    )
    parser.add_argument("--out", default="runs/latest", help="run directory to write")
    parser.add_argument("--resume", action="store_true",
                        help="continue the unfinished run in --out with its own settings")
    parser.add_argument("--no-rehearse", dest="rehearse", action="store_false",
                        help="physics/robot: execute the planner's choice without first "
                             "trying candidates in simulation")
    parser.add_argument("--clearance", type=float, default=None, metavar="MM",
                        help="physics/robot: footprint slack of the planner's shapes in mm "
                             f"(default {TWIN_CLEARANCE * 1000:g})")
    parser.add_argument("--no-nudge", dest="nudge", action="store_false",
                        help="physics/robot: execute grid poses without centring them in "
                             "the free space the scan shows")
    parser.add_argument("--camera", default=None, metavar="WxH",
                        help="physics/robot: scan camera image size (default 640x480)")
    parser.add_argument("--camera-views", default=None, metavar="X,Y[;X,Y...]",
                        help="physics/robot: scan cameras' offsets from the container centre "
                             "in metres, all looking down (default 0,0: one camera)")
    parser.add_argument("--camera-fovy", type=float, default=None, metavar="DEG",
                        help="physics/robot: scan cameras' vertical field of view (default "
                             "6.9 deg, an overhead camera; a RealSense D435's lens: 58)")
    parser.add_argument("--camera-above-rim", type=float, default=None, metavar="M",
                        help="physics/robot: scan cameras' height above the container rim "
                             "(default 3.0 m, which frames containers up to 48 x 36 cm; "
                             "with a D435's lens 0.6)")
    parser.add_argument("--view", action="store_true", help="stream the run to the web viewer")
    parser.add_argument("--video", default=None, help="also record the run to this .mp4 or .gif")
    parser.add_argument("--host", default="127.0.0.1", help="viewer address (with --view; "
                        "default 127.0.0.1, another needs --allow-remote)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="let --view bind to a non-loopback address")
    parser.add_argument("--port", type=int, default=8080, help="viewer port (with --view)")
    parser.add_argument("--view-linger", type=float, default=-1.0,
                        help="seconds to keep serving after the episode (default: until Ctrl-C)")
