"""Folders of simple meshes for tests that import an object set (fast to rasterise and to
decompose, independent of the built-in catalogue)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import trimesh


def box_folder(folder: Path, boxes: Mapping[str, tuple[float, float, float]]) -> Path:
    """Writes one ``NAME.obj`` box of the given extents [m] per entry into ``folder``."""
    for name, size in boxes.items():
        trimesh.creation.box(extents=size).export(folder / f"{name}.obj")
    return folder
