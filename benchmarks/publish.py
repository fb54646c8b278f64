"""Regenerates the result tables of README.md and benchmarks/RESULTS.md from benchmark records.

Each ``--bench NAME=DIR[,DIR...]`` names ``sdfpack bench`` output directories of the same
sequences (their records together); every block marked ``<!-- bench NAME TABLE -->`` ...
``<!-- /bench -->`` in the files is rebuilt from those records (:mod:`sdfpack.report_blocks`),
and with ``--plots NAME`` the first directory's figures are copied to
``benchmarks/plots/NAME/`` for RESULTS.md to show. The text around the blocks (dates, commits,
commands, discussion) is written by hand.

Run from the repository root::

    .venv/bin/python -m benchmarks.publish --bench physics=/tmp/b/physics --plots physics
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from planner.fileio import atomic_write_bytes
from sdfpack.bench_records import load_records
from sdfpack.report_blocks import fill_blocks

FILES = (Path("README.md"), Path("benchmarks/RESULTS.md"))
PLOTS = Path("benchmarks/plots")


def main(argv: list[str] | None = None) -> int:
    """Fills the blocks; returns 0, or 2 with a one-line message for bad input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", action="append", default=[], metavar="NAME=DIR",
                        help="a benchmark directory and the name its blocks use (repeatable)")
    parser.add_argument("--plots", action="append", default=[], metavar="NAME",
                        help="copy the plots of this benchmark to benchmarks/plots/NAME")
    args = parser.parse_args(argv)
    try:
        sources = {}
        dirs = {}
        for item in args.bench:
            name, sep, folders = item.partition("=")
            paths = [Path(f) for f in folders.split(",")]
            if not sep or not name or not all((p / "cases").is_dir() for p in paths):
                raise ValueError(f"--bench {item}: expected NAME=DIR[,DIR...] of benchmark "
                                 "directories")
            dirs[name] = paths[0]
            sources[name] = [r for p in paths for r in load_records(p)]
        for path in FILES:
            text, filled = fill_blocks(path.read_text(), sources)
            atomic_write_bytes(path, text.encode())
            print(f"{path}: {filled} tables")
        for name in args.plots:
            if name not in dirs:
                raise ValueError(f"--plots {name}: no --bench of that name")
            target = PLOTS / name
            target.mkdir(parents=True, exist_ok=True)
            for png in sorted((dirs[name] / "plots").glob("*.png")):
                shutil.copyfile(png, target / png.name)
                print(f"{target / png.name}")
    except (ValueError, OSError) as exc:
        print(f"benchmarks.publish: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
