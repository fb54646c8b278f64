"""``sdfpack objects import|list|show``: build and inspect the processed object library."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from objectlib.cache import ObjectCache
from objectlib.decompose import METHODS, DecompositionParams
from objectlib.pipeline import import_entries
from objectlib.records import SCALE_MODES, ImportOptions, ProcessedObject
from planner.container import ContainerSpec
from planner.errors import InputFileError, InvalidInputError
from planner.fileio import atomic_write_bytes


def add_objects_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``import``, ``list`` and ``show`` sub-commands to ``parser``."""
    sub = parser.add_subparsers(dest="objects_command", required=True)
    imp = sub.add_parser("import", help="process a mesh folder (or 'builtin') into the cache")
    imp.add_argument("source", help="mesh folder, 'builtin', or a comma list of them")
    imp.add_argument("--scale", default="auto", choices=SCALE_MODES, help="file units")
    imp.add_argument("--density", type=float, default=None,
                     help="density in kg/m^3 for every object (default: per object, else 500)")
    imp.add_argument("--container", default="0.32x0.32x0.30", help="inner size WxDxH in metres")
    imp.add_argument("--face-budget", type=int, default=2000, help="faces of the visual mesh")
    imp.add_argument("--no-hulls", action="store_true", help="skip the convex decomposition")
    imp.add_argument("--decomposer", default="planes", choices=METHODS,
                     help="convex decomposition: volume-driven plane cuts or CoACD")
    defaults = DecompositionParams()
    imp.add_argument("--max-hulls", type=int, default=None,
                     help=f"most collision hulls per object, a hard cap (default: "
                          f"{defaults.max_hulls}, up to {defaults.retry_max_hulls} for an object "
                          f"whose {defaults.max_hulls} exceed its volume by more than "
                          f"{defaults.retry_tolerance:.0%})")
    imp.add_argument("--workers", type=int, default=2, help="processes for uncached objects")
    for p in (imp, sub.add_parser("list", help="list the last imported objects"),
              show := sub.add_parser("show", help="write a PNG of one object")):
        p.add_argument("--cache", default=None, help="cache folder (default $SDFPACK_CACHE "
                                                     "or ~/.cache/sdfpack/objects)")
    show.add_argument("name", help="object name (from 'sdfpack objects list')")
    show.add_argument("-o", "--out", default=None, help="PNG path (default NAME.png)")


def run_objects(args: argparse.Namespace, console: Console) -> int:
    """Runs one ``objects`` sub-command; returns the exit status (0 ok, 1 nothing imported).

    Raises:
        planner.errors.PlannerError: bad arguments or inputs (the CLI prints them, status 2).
    """
    cache = ObjectCache(args.cache)
    if args.objects_command == "import":
        return _import(args, cache, console)
    if args.objects_command == "list":
        return _list(cache, console)
    return _show(args, cache, console)


def _import(args: argparse.Namespace, cache: ObjectCache, console: Console) -> int:
    from sdfpack.objects import set_entries

    if args.workers < 1:
        raise InvalidInputError(f"--workers must be >= 1, got {args.workers}")
    options = ImportOptions(container=ContainerSpec.parse(args.container), scale=args.scale,
                            density=args.density, face_budget=args.face_budget,
                            decompose=not args.no_hulls,
                            decomposition=_decomposition(args.decomposer, args.max_hulls))
    entries, skipped = set_entries(args.source)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("importing", total=len(entries))
        summary = import_entries(entries, options, cache, args.workers,
                                 lambda name: bar.update(task, advance=1, description=name),
                                 skipped)
    try:
        index = cache.read_index()
    except InputFileError as exc:  # derived data: rebuilt from the entries
        index = cache.rebuild_index()
        console.print(f"warning: {exc}; rebuilt it from the {len(index)} cache entries",
                      markup=False)
    cache.write_index({**index, **summary.keys})
    console.print(f"imported {len(summary.objects)} objects ({summary.cache_hits} from cache, "
                  f"{summary.processed} processed) in {summary.seconds:.1f} s; "
                  f"skipped {len(summary.skipped)}")
    for obj in summary.objects.values():
        for warning in obj.warnings:
            console.print(f"  warning: {warning}", markup=False)
    for skip in summary.skipped:
        console.print(f"  {skip.message()}", markup=False)
    return 0 if summary.objects else 1


def _index(cache: ObjectCache) -> dict[str, str]:
    """The library's index; a damaged one is an error that says how to rebuild it."""
    try:
        return cache.read_index()
    except InputFileError as exc:
        raise InputFileError(exc.path, f"{exc.problem}; 'sdfpack objects import' rebuilds "
                                       "it") from None


def _list(cache: ObjectCache, console: Console) -> int:
    index = _index(cache)
    if not index:
        console.print(f"no imported objects in {cache.root} (run 'sdfpack objects import')")
        return 1
    table = Table("name", "size [cm]", "volume [cm^3]", "mass [g]", "hulls", "hull volume",
                  "rolls", "warnings")
    for name, key in index.items():
        meta = cache.load_meta(key)
        if meta is None:
            table.add_row(name, "-", "-", "-", "-", "-", "-",
                          "cache entry missing or damaged (import again)")
            continue
        size = " x ".join(f"{e * 100:.1f}" for e in meta["extents"])
        shape_meta = (meta.get("shape") or {}).get("metadata", {})
        ratio = shape_meta.get("hull_volume_ratio")
        table.add_row(name, size, f"{meta['volume'] * 1e6:.1f}", f"{meta['mass'] * 1e3:.0f}",
                      str(meta["hulls"]), f"x{ratio:.3f}" if ratio is not None else "-",
                      "yes" if shape_meta.get("rolls") else "no", "; ".join(meta["warnings"]))
    console.print(table)
    return 0


def _show(args: argparse.Namespace, cache: ObjectCache, console: Console) -> int:
    key = _index(cache).get(args.name)
    if key is None:
        raise InvalidInputError(f"object '{args.name}' is not in the library at {cache.root}; "
                                "see 'sdfpack objects list'")
    obj = cache.read_entry(key)  # a damaged entry: an error naming its file
    out = Path(args.out) if args.out else Path(f"{args.name}.png")
    atomic_write_bytes(out, render_png(obj))
    console.print(f"wrote {out}")
    return 0


def render_png(obj: ProcessedObject) -> bytes:
    """PNG bytes: visual mesh with the suction point, collision hulls, heightmaps at yaw 0."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4), dpi=100)
    ax = fig.add_subplot(1, 4, 1, projection="3d")
    v, f = obj.visual.vertices, obj.visual.faces
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=f, color=obj.color_rgb, linewidth=0)
    ax.scatter(*obj.suction_point, color="red", s=30)
    ax.set_title(f"{obj.name}\n{obj.mass * 1000:.0f} g", fontsize=8)
    ax = fig.add_subplot(1, 4, 2, projection="3d")
    for i, hull in enumerate(obj.hulls):
        hv = hull.vertices
        ax.plot_trisurf(hv[:, 0], hv[:, 1], hv[:, 2], triangles=hull.faces,
                        color=matplotlib.colormaps["tab20"](i % 20), linewidth=0, alpha=0.8)
    ax.set_title(f"{len(obj.hulls)} hulls", fontsize=8)
    for axis in fig.axes:
        axis.set_box_aspect(tuple(np.maximum(obj.mesh.extents, 1e-3)))
    for k, (label, pick) in enumerate((("top", "top"), ("bottom", "bottom"))):
        ax = fig.add_subplot(1, 4, 3 + k)
        if obj.shape is not None:
            o = obj.shape.orientations[0]
            image = np.asarray(getattr(o, pick), dtype=np.float64)
            ax.imshow(np.where(np.isfinite(image), image, np.nan).T, origin="lower", cmap="viridis")
        ax.set_title(f"{label} heightmap (yaw 0)", fontsize=8)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def _decomposition(method: str, max_hulls: int | None) -> DecompositionParams:
    """Decomposition settings of ``--decomposer`` and ``--max-hulls`` (a given cap is hard:
    no retry with more hulls)."""
    if max_hulls is None:
        return DecompositionParams(method=method)
    return DecompositionParams(method=method, max_hulls=max_hulls, retry_max_hulls=max_hulls)
