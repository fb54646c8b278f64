"""The import pipeline: source entry -> :class:`ProcessedObject`, cached, in parallel.

Per object: read, unit check, repair, resting pose and suction point, visual mesh, collision
hulls (GSO ``collision/`` parts or :func:`objectlib.decompose.decompose`), mass, planner
shape (rasterised from the hulls, see :mod:`objectlib.hullshape`). Any failure skips that
object with its reason; the others still import. Nothing is written for a failed object.
"""

from __future__ import annotations

import hashlib
import time
import warnings as pywarnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from objectlib.cache import ObjectCache, cache_key
from objectlib.hullshape import object_shape
from objectlib.layouts import discover
from objectlib.meshio import array_hash, file_hash, read_arrays, unit_scale
from objectlib.pose import choose_pose
from objectlib.records import (
    DEFAULT_DENSITY,
    ImportOptions,
    ImportSummary,
    ProcessedObject,
    SkippedObject,
    SourceEntry,
)
from objectlib.repair import repair
from objectlib.simplify import simplify
from planner.meshgen import TriangleMesh

Progress = Callable[[str], None]
"""Called with an object name each time one finishes."""


def builtin_entries() -> list[SourceEntry]:
    """The built-in generated objects as source entries (their catalogue pose is kept)."""
    from planner.catalog import builtin_catalog

    return [SourceEntry(name=e.name, path=None, source="builtin", scale=1.0, density=e.density,
                        upright="as_is", color_rgb=e.color_rgb, mesh=e.mesh,
                        metadata={"category": e.category, "note": e.note})
            for e in builtin_catalog()]


def source_hash(entry: SourceEntry) -> str:
    """sha256 of the entry's mesh bytes (file or built-in arrays) and collision parts."""
    if entry.mesh is not None:
        return array_hash(entry.mesh.vertices, entry.mesh.faces)
    digest = file_hash(entry.path) if entry.path is not None and entry.path.is_file() else "-"
    for part in entry.collision:
        digest += file_hash(part)
    return hashlib.sha256(digest.encode()).hexdigest() if entry.collision else digest


def entry_key(entry: SourceEntry, options: ImportOptions, digest: str) -> str:
    """Cache key of one entry under ``options``."""
    return cache_key({
        "name": entry.name, "source": digest, "options": options.key(),
        "entry": {"scale": entry.scale, "mass": entry.mass, "density": entry.density,
                  "upright": entry.upright, "color": entry.color_rgb,
                  "metadata": entry.metadata},
    })


def _color(name: str) -> tuple[float, float, float]:
    h = hashlib.sha256(name.encode()).digest()
    return tuple(0.3 + 0.6 * b / 255 for b in h[:3])  # type: ignore[return-value]


def _hulls(entry: SourceEntry, mesh: TriangleMesh, transform: np.ndarray, scale: float,
           options: ImportOptions, notes: list[str]) -> tuple[TriangleMesh, ...]:
    from objectlib.decompose import DecompositionError, decompose
    from objectlib.hulls import convex_hull

    if entry.collision:
        hulls = []
        for part in entry.collision:
            v, _ = read_arrays(part)
            hull = convex_hull(v * scale @ transform[:3, :3].T + transform[:3, 3])
            if hull is not None:
                hulls.append(hull)
        if hulls:
            return tuple(hulls)
        notes.append(f"collision parts of '{entry.name}' are degenerate; decomposing the mesh")
    if not options.decompose:
        return ()
    with pywarnings.catch_warnings(record=True) as caught:
        pywarnings.simplefilter("always")
        try:
            hulls = decompose(mesh, options.decomposition_params())
        except DecompositionError as exc:
            whole = convex_hull(mesh.vertices)
            notes.append(f"convex decomposition failed ({exc}); using the convex hull")
            hulls = (whole,) if whole is not None else ()
    notes.extend(f"'{entry.name}': {w.message}" for w in caught)
    return tuple(hulls)


def _density_and_mass(entry: SourceEntry, options: ImportOptions, volume: float
                      ) -> tuple[float, float]:
    """Density [kg/m^3] and mass [kg]: global option, else manifest mass, else density."""
    if options.density is not None:
        return float(options.density), volume * float(options.density)
    if entry.mass is not None:
        return entry.mass / volume, entry.mass
    density = entry.density if entry.density is not None else DEFAULT_DENSITY
    return density, volume * density


def process_entry(entry: SourceEntry, options: ImportOptions, digest: str = ""
                  ) -> ProcessedObject:
    """Runs the whole pipeline on one entry.

    Raises:
        planner.errors.InvalidInputError: the object cannot be used (message says why).
    """
    what = f"'{entry.name}'"
    if entry.mesh is not None:
        vertices, faces = entry.mesh.vertices, entry.mesh.faces
    else:
        vertices, faces = read_arrays(entry.path)
    scale, note = unit_scale(vertices, options.scale, entry.scale, what)
    notes = [note] if note else []
    mesh, repaired = repair(vertices * scale, faces, what, options.voxel_close)
    notes.extend(repaired)
    pose = choose_pose(mesh, options.container, entry.upright, options.suction_radius,
                       options.tool_radius, what)
    notes.extend(pose.warnings)
    visual, note = simplify(pose.mesh, options.face_budget)
    notes.extend([note] if note else [])
    hulls = _hulls(entry, pose.mesh, pose.transform, scale, options, notes)
    volume = pose.mesh.volume
    density, mass = _density_and_mass(entry, options, volume)
    if not 1.0 <= density <= 25_000.0:
        notes.append(f"{what}: implausible density {density:.4g} kg/m^3 (mass / volume)")
    color = entry.color_rgb or _color(entry.name)
    meta = {**entry.metadata, "color_rgb": color, "density": density, "mass": mass,
            "source": entry.source, "rolls": pose.rolls,
            "tilt_rise_mm": round(pose.tilt_rise * 1000.0, 3)}
    if hulls:
        meta["hulls"] = len(hulls)
        meta["hull_volume_ratio"] = round(sum(h.volume for h in hulls) / volume, 4)
    if entry.path is not None:
        meta["source_file"] = str(entry.path)
    shape = object_shape(entry.name, pose.mesh, hulls, options.container, options.yaws, meta)
    return ProcessedObject(
        name=entry.name, source=entry.source, source_hash=digest, scale=scale,
        transform=pose.transform, mesh=pose.mesh, visual=visual, hulls=hulls, volume=volume,
        density=density, mass=mass, com=pose.mesh.centroid, suction_point=pose.suction_point,
        approach=pose.approach, color_rgb=color, shape=shape, warnings=tuple(notes),
    )


def _run(entry: SourceEntry, options: ImportOptions, root: str, key: str, digest: str
         ) -> tuple[str, str | None]:
    """Worker job: processes and stores one entry; returns (name, reason if skipped)."""
    try:
        ObjectCache(Path(root)).store(key, process_entry(entry, options, digest))
        return entry.name, None
    except Exception as exc:  # any failure skips only this object
        return entry.name, str(exc) or type(exc).__name__


def _init_worker() -> None:
    from planner.threads import limit_threads

    limit_threads(1)


def _pool(jobs: list[tuple[SourceEntry, str, str]], options: ImportOptions, root: str,
          workers: int, results: list[tuple[str, str | None]], progress: Progress | None
          ) -> list[tuple[SourceEntry, str, str]]:
    """Runs jobs in spawned processes, appending to ``results``; returns the crashed jobs."""
    crashed = []
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)),
                             mp_context=get_context("spawn"), initializer=_init_worker) as pool:
        futures = {pool.submit(_run, e, options, root, k, d): (e, k, d) for e, k, d in jobs}
        for future in as_completed(futures):
            try:
                results.append(future.result())
            except BrokenProcessPool:
                crashed.append(futures[future])
                continue
            if progress:
                progress(futures[future][0].name)
    return crashed


def import_entries(entries: Sequence[SourceEntry], options: ImportOptions,
                   cache: ObjectCache, workers: int = 1, progress: Progress | None = None,
                   skipped: Sequence[SkippedObject] = ()) -> ImportSummary:
    """Imports entries through the cache; misses run in ``workers`` spawned processes.

    Args:
        entries: objects to import (unique names).
        options: processing settings.
        cache: where processed objects are stored and looked up.
        workers: processes for cache misses (1 runs in this process).
        progress: called with each finished object's name.
        skipped: objects already rejected (for example by manifest checks), reported too.
    """
    start = time.perf_counter()
    done: dict[str, ProcessedObject] = {}
    failed = list(skipped)
    keys: dict[str, str] = {}
    misses: list[tuple[SourceEntry, str, str]] = []
    for entry in entries:
        digest = source_hash(entry)
        key = keys[entry.name] = entry_key(entry, options, digest)
        obj = cache.load(key)
        if obj is not None:
            done[entry.name] = obj
            if progress:
                progress(entry.name)
        else:
            misses.append((entry, key, digest))
    results: list[tuple[str, str | None]] = []
    if workers <= 1 or len(misses) <= 1:
        for entry, key, digest in misses:
            results.append(_run(entry, options, str(cache.root), key, digest))
            if progress:
                progress(entry.name)
    else:
        crashed = _pool(misses, options, str(cache.root), workers, results, progress)
        for job in crashed:  # a native crash breaks the whole pool: retry each alone
            if _pool([job], options, str(cache.root), 1, results, progress):
                results.append((job[0].name, "worker process crashed while processing it"))
    by_name = {e.name: e for e, _, _ in misses}
    for name, reason in results:
        obj = cache.load(keys[name]) if reason is None else None
        if obj is None:
            failed.append(SkippedObject(name, by_name[name].source,
                                        reason or "processed object could not be read back"))
        else:
            done[name] = obj
    ordered = {e.name: done[e.name] for e in entries if e.name in done}
    return ImportSummary(objects=ordered, skipped=tuple(failed),
                         cache_hits=len(entries) - len(misses), processed=len(misses),
                         seconds=time.perf_counter() - start,
                         keys={n: keys[n] for n in ordered})


def import_folder(folder: Path | str, options: ImportOptions, cache: ObjectCache,
                  workers: int = 1, progress: Progress | None = None) -> ImportSummary:
    """Discovers a folder's objects (any supported layout) and imports them."""
    entries, skipped = discover(Path(folder))
    return import_entries(entries, options, cache, workers, progress, skipped)
