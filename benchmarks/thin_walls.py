"""Thin-wall correction: hull volume and surface fit with and without it.

For each named mesh of a folder (default: the YCB bowl and plate of ``../shared/objects``),
decomposes it with the default settings and with ``thin_wall_shift=0`` and prints the hulls'
volume against the mesh's, how far the hull surfaces lie from the mesh surface, and how far
the mesh surface lies outside the hulls (the part a correction could uncover).

Run from the repository root::

    .venv/bin/python -m benchmarks.thin_walls --folder ../shared/objects/ycb 024_bowl 029_plate
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh
from rich.console import Console
from rich.table import Table
from scipy.spatial import cKDTree

from objectlib.decompose import DecompositionParams, decompose
from objectlib.meshio import read_arrays, unit_scale
from objectlib.quality import outside_distance
from objectlib.repair import repair
from planner.meshgen import TriangleMesh

SURFACE_SAMPLES = 1_500_000  # mesh surface samples the hull-to-mesh distance is taken from
HULL_SAMPLES = 40  # surface samples per hull
MESH_SAMPLES = 5000  # mesh surface samples tested against the hulls


def _fit(mesh: TriangleMesh, hulls: tuple[TriangleMesh, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Hull-surface-to-mesh distances and mesh-surface-outside-hull distances [mm]."""
    surface = trimesh.Trimesh(mesh.vertices, mesh.faces)
    dense = cKDTree(surface.sample(SURFACE_SAMPLES, seed=3))
    on_hulls = np.concatenate([trimesh.Trimesh(h.vertices, h.faces).sample(HULL_SAMPLES, seed=1)
                               for h in hulls])
    to_mesh, _ = dense.query(on_hulls)
    return to_mesh * 1000.0, outside_distance(surface.sample(MESH_SAMPLES, seed=2), hulls) * 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", default=["024_bowl", "029_plate"])
    parser.add_argument("--folder", type=Path, default=Path("../shared/objects/ycb"))
    args = parser.parse_args()
    table = Table(title="hulls with and without the thin-wall correction")
    for col in ("object", "correction", "hulls", "volume x", "s", "hull->mesh p50/p95/max mm",
                "mesh outside p95/max mm"):
        table.add_column(col)
    for name in args.names:
        vertices, faces = read_arrays(args.folder / f"{name}.obj")
        scale, _ = unit_scale(vertices, "auto", None, name)
        mesh, _ = repair(vertices * scale, faces, name, True)
        for label, shift in (("off", 0.0), ("on", DecompositionParams().thin_wall_shift)):
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                hulls = decompose(mesh, DecompositionParams(thin_wall_shift=shift))
            took = time.perf_counter() - start
            to_mesh, outside = _fit(mesh, hulls)
            table.add_row(name, label, str(len(hulls)),
                          f"{sum(h.volume for h in hulls) / mesh.volume:.3f}", f"{took:.1f}",
                          "/".join(f"{v:.2f}" for v in np.percentile(to_mesh, [50, 95, 100])),
                          "/".join(f"{v:.2f}" for v in np.percentile(outside, [95, 100])))
    Console().print(table)


if __name__ == "__main__":
    main()
