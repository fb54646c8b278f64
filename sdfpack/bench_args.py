"""Options of ``sdfpack bench``: the parser arguments, the method and order names and the
validated :class:`BenchSettings` they turn into."""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, UnknownNameError
from planner.heuristics import HEURISTICS
from planner.packer import ORDERS
from planner.sequences import DEFAULT_LENGTH

GENETIC = "genetic_dblf"
"""Method name of Genetic-DBL (an order search, so controllable order only)."""
GENETIC_GENERATIONS = 10
GENETIC_POPULATION = 10
"""Genetic-DBL's search: generations and population size."""
METHODS: tuple[str, ...] = (*HEURISTICS, GENETIC)
DEFAULT_METHODS = "sdf,hm,mta,dblf,first_fit,random,genetic_dblf"
MODES: tuple[str, ...] = ("geometric", "physics", "robot")
SCANS: tuple[str, ...] = ("render", "exact")
BACKENDS: tuple[str, ...] = ("process", "ray")
STALE_CHOICES: tuple[str, ...] = ("refuse", "rerun", "keep")
"""What a resumed run does with records of another build (:mod:`sdfpack.bench_build`)."""
DEFAULT_CASES = 100


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``bench`` options to ``parser``."""
    parser.add_argument("--mode", default="geometric",
                        help="geometric (planned poses exact), physics (dropped at the planned "
                             "pose with a random mass, settled, rescanned) or robot (placed by "
                             "the simulated Panda)")
    parser.add_argument("--scan", default="render",
                        help="twin modes: rescan with the depth camera (render, default) or "
                             "from the exact settled meshes (exact, faster)")
    parser.add_argument("--no-rehearse", dest="rehearse", action="store_false",
                        help="twin modes: execute the planner's choice without rehearsing it")
    parser.add_argument("--backend", default="process",
                        help="process (local worker processes, default) or ray")
    parser.add_argument("--ray-address", default=None,
                        help="with --backend ray: 'auto' or HOST:PORT of a running cluster's "
                             "head (default: a Ray instance on this machine)")
    parser.add_argument("--case-timeout", type=float, default=None,
                        help="seconds a case may take before its worker is stopped and the "
                             "case recorded as failed and retried once (default: no limit)")
    parser.add_argument("--cases", type=int, default=None,
                        help=f"number of sequences (default {DEFAULT_CASES}, or all in "
                             "--sequences)")
    parser.add_argument("--methods", default=DEFAULT_METHODS,
                        help=f"comma list of methods (default {DEFAULT_METHODS})")
    parser.add_argument("--order", default="all",
                        help="fixed, decreasing, controllable, a comma list of them, or all")
    parser.add_argument("--buffer", type=int, default=5, help="buffer size K (default 5)")
    parser.add_argument("--container", default="0.32x0.32x0.30",
                        help="inner container size WxDxH in metres (default 0.32x0.32x0.30)")
    parser.add_argument("--objects", default="builtin",
                        help="object set: builtin, a mesh folder, or a comma list of them")
    parser.add_argument("--sequences", type=Path, default=None,
                        help="sequence file (JSON); default: generated from --seed and --length")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of generated sequences (default 0)")
    parser.add_argument("--length", type=int, default=DEFAULT_LENGTH,
                        help=f"objects per generated sequence (default {DEFAULT_LENGTH})")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="worker processes (default: number of CPUs)")
    parser.add_argument("--genetic-cases", type=int, default=None,
                        help="run genetic_dblf on only the first N cases (default: all)")
    parser.add_argument("--out", type=Path, required=True, help="benchmark output directory")
    parser.add_argument("--stale", default="refuse", choices=STALE_CHOICES,
                        help="records in --out made by another build of the planner, twin or "
                             "object library: refuse to resume (default), rerun those cases, "
                             "or keep them")
    parser.add_argument("--report-only", action="store_true",
                        help="only rebuild results.csv and RESULTS.md from the records in --out")


@dataclass(frozen=True)
class BenchSettings:
    """Validated benchmark options (see :func:`add_bench_arguments`)."""

    mode: str
    cases: int | None
    methods: tuple[str, ...]
    orders: tuple[str, ...]
    buffer: int
    container: ContainerSpec
    objects: str
    sequences: Path | None
    seed: int
    length: int
    workers: int
    genetic_cases: int | None
    out: Path
    scan: str = "render"
    rehearse: bool = True
    backend: str = "process"
    ray_address: str | None = None
    case_timeout: float | None = None
    stale: str = "refuse"


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _positive(name: str, value: int | None, minimum: int = 1) -> None:
    if value is not None and value < minimum:
        raise InvalidInputError(f"--{name} must be at least {minimum}, got {value}")


def parse_methods(text: str) -> tuple[str, ...]:
    """Validates a comma list of methods, keeping its order and dropping repeats."""
    methods = tuple(dict.fromkeys(_split(text)))
    if not methods:
        raise InvalidInputError("--methods is empty")
    for method in methods:
        if method not in METHODS:
            raise UnknownNameError("method", method, METHODS)
    return methods


def parse_orders(text: str) -> tuple[str, ...]:
    """Validates ``all`` or a comma list of order settings, returned in :data:`ORDERS` order."""
    names = _split(text)
    if names == ["all"]:
        return ORDERS
    for name in names:
        if name not in ORDERS:
            raise UnknownNameError("order", name, (*ORDERS, "all"))
    if not names:
        raise InvalidInputError("--order is empty")
    return tuple(o for o in ORDERS if o in names)


def settings_from_args(args: argparse.Namespace) -> BenchSettings:
    """Validates the parsed arguments.

    Raises:
        InvalidInputError: a value is out of range or malformed (the message names it).
        UnknownNameError: an unknown mode, method or order.
    """
    if args.mode not in MODES:
        raise UnknownNameError("mode", args.mode, MODES)
    scan = getattr(args, "scan", "render")
    if scan not in SCANS:
        raise UnknownNameError("scan", scan, SCANS)
    backend = getattr(args, "backend", "process")
    if backend not in BACKENDS:
        raise UnknownNameError("backend", backend, BACKENDS)
    address = getattr(args, "ray_address", None)
    if address is not None and backend != "ray":
        raise InvalidInputError("--ray-address needs --backend ray")
    timeout = getattr(args, "case_timeout", None)
    if timeout is not None and not timeout > 0:  # NaN fails too
        raise InvalidInputError(f"--case-timeout must be a positive number of seconds, "
                                f"got {timeout}")
    for name in ("cases", "buffer", "length", "workers"):
        _positive(name, getattr(args, name))
    _positive("genetic-cases", args.genetic_cases, minimum=0)
    return BenchSettings(
        mode=args.mode, cases=args.cases, methods=parse_methods(args.methods),
        orders=parse_orders(args.order), buffer=args.buffer,
        container=ContainerSpec.parse(args.container), objects=args.objects,
        sequences=args.sequences, seed=args.seed, length=args.length, workers=args.workers,
        genetic_cases=args.genetic_cases, out=args.out, scan=scan,
        rehearse=getattr(args, "rehearse", True), backend=backend, ray_address=address,
        case_timeout=timeout, stale=getattr(args, "stale", "refuse"),
    )


def case_seed(seed: int, case: int) -> int:
    """Seed of a case's random choices (Random heuristic, genetic search)."""
    return int(np.random.SeedSequence([seed, case]).generate_state(1)[0])
