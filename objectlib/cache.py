"""Content-addressed cache of processed objects: ``ROOT/KEY/meta.json`` + ``arrays.npz``.

The key is the sha256 of the source mesh bytes, the object's own settings (manifest fields)
and the import settings, which include :data:`objectlib.records.PIPELINE_VERSION`. Files
are written atomically, ``meta.json`` last, so an entry without it is incomplete and ignored.
Every file read back is checked (:mod:`objectlib.cachefiles`; arrays never unpickled): a
damaged entry is a cache miss, rebuilt by the next import. ``index.json`` lists the imported
objects by name; a damaged one is an error naming it, and ``sdfpack objects import``
rebuilds it from the entries (:meth:`ObjectCache.rebuild_index`).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from objectlib.cachefiles import KEY, check_arrays, check_index, check_meta
from objectlib.records import ProcessedObject
from planner.errors import InputFileError, PlannerError
from planner.fileio import atomic_write, atomic_write_bytes
from planner.inputfiles import read_json, shown
from planner.meshgen import TriangleMesh
from planner.npzfile import NpzProblem, read_npz
from planner.shapes import ObjectShape, OrientedShape


def default_cache_dir() -> Path:
    """``$SDFPACK_CACHE`` or ``~/.cache/sdfpack/objects``."""
    env = os.environ.get("SDFPACK_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "sdfpack" / "objects"


def cache_key(parts: dict[str, Any]) -> str:
    """sha256 (hex) of a JSON-ready dict, key order independent."""
    text = json.dumps(parts, sort_keys=True, default=_jsonable, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


class ObjectCache:
    """Processed objects on disk, addressed by :func:`cache_key`."""

    def __init__(self, root: Path | str | None = None) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()

    def _dir(self, key: str) -> Path:
        return self.root / key[:2] / key

    def read_entry(self, key: str) -> ProcessedObject:
        """The cached object, every file of it checked (:mod:`objectlib.cachefiles`).

        Raises:
            InputFileError: a missing, damaged or malformed ``meta.json`` or ``arrays.npz``
                (``PATH: problem``), or ``key`` is not a cache key.
        """
        if KEY.match(key) is None:
            raise InputFileError(self.root, f"{shown(key)} is not a cache key (64 hex digits)")
        folder = self._dir(key)
        meta_path, arrays_path = folder / "meta.json", folder / "arrays.npz"
        meta = read_json(meta_path)
        check_meta(meta_path, meta)
        try:
            arrays = read_npz(arrays_path).arrays
        except NpzProblem as exc:
            raise InputFileError(arrays_path, str(exc)) from None
        check_arrays(arrays_path, meta, arrays)
        try:
            return _from_record(meta, arrays)
        except (PlannerError, ValueError, TypeError, KeyError, IndexError) as exc:
            raise InputFileError(folder, f"does not make an object: {exc}") from None

    def load(self, key: str) -> ProcessedObject | None:
        """The cached object, or ``None`` if missing, damaged or malformed (a miss: the
        import processes the object again and rewrites the entry)."""
        try:
            return self.read_entry(key)
        except InputFileError:
            return None

    def load_meta(self, key: str) -> dict | None:
        """Only the JSON part of an entry, checked (cheap; for listings); None if missing,
        damaged or malformed."""
        if KEY.match(key) is None:
            return None
        path = self._dir(key) / "meta.json"
        try:
            meta = read_json(path)
            check_meta(path, meta)
        except InputFileError:
            return None
        return meta

    def store(self, key: str, obj: ProcessedObject) -> None:
        """Writes an entry atomically (arrays first, then ``meta.json``)."""
        meta, arrays = _to_record(obj)
        folder = self._dir(key)
        atomic_write(folder / "arrays.npz", lambda handle: np.savez(handle, **arrays))
        atomic_write_bytes(folder / "meta.json",
                           json.dumps(meta, indent=1, default=_jsonable).encode())

    def write_index(self, entries: dict[str, str]) -> None:
        """Records the library's objects (name -> key of the latest import of that name)."""
        atomic_write_bytes(self.root / "index.json", json.dumps(entries, indent=1).encode())

    def read_index(self) -> dict[str, str]:
        """Name -> key of every imported object (empty if there is no ``index.json``).

        Raises:
            InputFileError: a damaged or malformed ``index.json`` (see :meth:`rebuild_index`).
        """
        path = self.root / "index.json"
        if not path.exists():
            return {}
        return check_index(path, read_json(path))

    def rebuild_index(self) -> dict[str, str]:
        """Name -> key of every readable entry's ``meta.json`` (the newest entry of a name),
        for an ``index.json`` that was damaged."""
        found: dict[str, tuple[float, str]] = {}
        for meta_path in self.root.glob("*/*/meta.json"):
            key = meta_path.parent.name
            meta = self.load_meta(key) if meta_path.parent.parent.name == key[:2] else None
            if meta is None:
                continue
            stamp = meta_path.stat().st_mtime
            if meta["name"] not in found or stamp > found[meta["name"]][0]:
                found[meta["name"]] = (stamp, key)
        return {name: key for name, (_, key) in sorted(found.items())}


def _to_record(obj: ProcessedObject) -> tuple[dict, dict[str, np.ndarray]]:
    arrays: dict[str, np.ndarray] = {
        "transform": obj.transform, "com": obj.com, "suction_point": obj.suction_point,
        "approach": obj.approach, "mesh_v": obj.mesh.vertices, "mesh_f": obj.mesh.faces,
        "visual_v": obj.visual.vertices, "visual_f": obj.visual.faces,
    }
    for i, hull in enumerate(obj.hulls):
        arrays[f"hull{i}_v"], arrays[f"hull{i}_f"] = hull.vertices, hull.faces
    meta: dict[str, Any] = {
        "name": obj.name, "source": obj.source, "source_hash": obj.source_hash,
        "scale": obj.scale, "volume": obj.volume, "density": obj.density, "mass": obj.mass,
        "color_rgb": list(obj.color_rgb), "warnings": list(obj.warnings),
        "hulls": len(obj.hulls), "extents": obj.mesh.extents.tolist(), "shape": None,
    }
    s = obj.shape
    if s is not None:
        meta["shape"] = {
            "name": s.name, "volume": s.volume, "extents": list(s.extents),
            "cell_xy": s.cell_xy, "cell_z": s.cell_z, "metadata": s.metadata,
            "orientations": [{"yaw": o.yaw, "height": o.height, "com_xy": list(o.com_xy),
                              "origin": list(o.origin), "voxel_count": o.voxel_count}
                             for o in s.orientations],
        }
        for i, o in enumerate(s.orientations):
            arrays[f"o{i}_top"], arrays[f"o{i}_bottom"] = o.top, o.bottom
    return meta, arrays


def _from_record(meta: dict, arrays: dict[str, np.ndarray]) -> ProcessedObject:
    shape = None
    sm = meta["shape"]
    if sm is not None:
        orientations = tuple(
            OrientedShape(yaw=float(o["yaw"]), top=arrays[f"o{i}_top"],
                          bottom=arrays[f"o{i}_bottom"], height=float(o["height"]),
                          com_xy=(float(o["com_xy"][0]), float(o["com_xy"][1])),
                          origin=tuple(float(x) for x in o["origin"]),  # type: ignore[arg-type]
                          voxel_count=int(o["voxel_count"]))
            for i, o in enumerate(sm["orientations"]))
        metadata = dict(sm["metadata"])
        if "color_rgb" in metadata:
            metadata["color_rgb"] = tuple(metadata["color_rgb"])
        shape = ObjectShape(name=sm["name"], volume=float(sm["volume"]),
                            extents=tuple(float(x) for x in sm["extents"]),  # type: ignore
                            orientations=orientations, cell_xy=float(sm["cell_xy"]),
                            cell_z=float(sm["cell_z"]), metadata=metadata)
    hulls = tuple(TriangleMesh(arrays[f"hull{i}_v"], arrays[f"hull{i}_f"])
                  for i in range(int(meta["hulls"])))
    return ProcessedObject(
        name=meta["name"], source=meta["source"], source_hash=meta["source_hash"],
        scale=float(meta["scale"]), transform=arrays["transform"],
        mesh=TriangleMesh(arrays["mesh_v"], arrays["mesh_f"]),
        visual=TriangleMesh(arrays["visual_v"], arrays["visual_f"]), hulls=hulls,
        volume=float(meta["volume"]), density=float(meta["density"]),
        mass=float(meta["mass"]), com=arrays["com"], suction_point=arrays["suction_point"],
        approach=arrays["approach"], color_rgb=tuple(meta["color_rgb"]),  # type: ignore
        shape=shape, warnings=tuple(meta["warnings"]),
    )
