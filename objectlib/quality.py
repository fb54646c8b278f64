"""Quality measures of a convex decomposition against the mesh and its planner shape."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, rotation_z
from planner.rasterize import cell_heights
from planner.shapes import ObjectShape, OrientedShape

_PAD = 2
"""Extra cells [cells] around the shape's footprint where stray hull volume is looked for."""


def _check_hulls(hulls: Sequence[TriangleMesh]) -> list[TriangleMesh]:
    hulls = list(hulls)
    if not hulls or not all(isinstance(h, TriangleMesh) for h in hulls):
        raise InvalidInputError("hulls must be a non-empty sequence of TriangleMesh")
    return hulls


def hull_volume_ratio(mesh: TriangleMesh, hulls: Sequence[TriangleMesh]) -> float:
    """Sum of the hull volumes over the mesh volume [dimensionless].

    Overlaps between hulls are counted twice, so the ratio is an upper bound of the union's.

    Raises:
        InvalidInputError: no hulls, or the mesh encloses no volume.
    """
    hulls = _check_hulls(hulls)
    if not isinstance(mesh, TriangleMesh) or not mesh.volume > 0:
        raise InvalidInputError("mesh must be a TriangleMesh enclosing a positive volume")
    return float(sum(h.volume for h in hulls) / mesh.volume)


def outside_distance(points: np.ndarray, hulls: Sequence[TriangleMesh]) -> np.ndarray:
    """How far [m] each ``float[N, 3]`` point lies outside the union of the convex
    ``hulls`` (0 inside one; the largest plane distance, a lower bound of the Euclidean one
    near edges and corners)."""
    from scipy.spatial import ConvexHull

    points = np.asarray(points, dtype=np.float64)
    out = np.full(len(points), np.inf)
    for hull in _check_hulls(hulls):
        planes = ConvexHull(hull.vertices).equations
        gap = (points @ planes[:, :3].T + planes[:, 3]).max(axis=1)
        out = np.minimum(out, np.maximum(gap, 0.0))
    return out


def concatenate(meshes: Sequence[TriangleMesh]) -> TriangleMesh:
    """One mesh holding all triangles of ``meshes`` (no boolean union)."""
    meshes = _check_hulls(meshes)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return TriangleMesh(np.concatenate([m.vertices for m in meshes]),
                        np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]))


def _hull_heights(union: TriangleMesh, o: OrientedShape, cell: float, supersample: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Top and bottom [m] of ``union`` on ``o``'s grid padded by ``_PAD`` cells per side.

    The hulls are placed exactly as the shape's mesh was: rotated by ``o.yaw`` and moved
    by ``o.origin`` into the footprint grid's frame.
    """
    v = union.vertices @ rotation_z(o.yaw).T + np.asarray(o.origin)
    v = v + np.array([_PAD * cell, _PAD * cell, 0.0])
    w, d = o.footprint
    size = (w + 2 * _PAD, d + 2 * _PAD)
    v_xy = v[:, :2]
    if (v_xy.min() < 0) or (v_xy[:, 0].max() > size[0] * cell) or (
            v_xy[:, 1].max() > size[1] * cell):
        lo = np.floor(v_xy.min(axis=0) / cell)
        hi = np.ceil(v_xy.max(axis=0) / cell)
        raise InvalidInputError(
            f"hulls reach cells {lo.tolist()}..{hi.tolist()}, beyond the shape's footprint "
            f"{w} x {d} padded by {_PAD}: are they in the mesh's frame?"
        )
    return cell_heights(v, union.faces, size, cell, supersample)


def heightmap_agreement(hulls: Sequence[TriangleMesh], shape: ObjectShape,
                        container: ContainerSpec, transform: np.ndarray | None = None,
                        supersample: int = 4) -> float:
    """Fraction of footprint cells where the hulls' heightmaps match the shape's.

    For every yaw of ``shape`` the union of the hulls is rasterised on exactly that
    orientation's grid (same rotation and ``origin``, with the planner's ray casting:
    top = highest hit, bottom = lowest hit). A cell agrees if both cover it and both top
    and bottom differ by at most ``container.cell_z``. The result is the number of
    agreeing cells over the number of cells either covers, summed over all yaws.

    Args:
        hulls: convex hulls in the frame of the mesh ``shape`` was rasterised from (or in a
            frame that ``transform`` maps to it), in [m].
        shape: planner shape made by :func:`planner.rasterize.shape_from_mesh`.
        container: container the shape was rasterised for.
        transform: optional ``float[4, 4]`` rigid transform from the hulls' frame to the
            mesh's frame (translation in [m]).
        supersample: rays per cell along x and y, as used for ``shape`` (default 4).

    Returns:
        Agreement in [0, 1] [dimensionless].

    Raises:
        InvalidInputError: bad arguments, grids that do not match, or hulls outside the
            shape's footprint (different frames).
    """
    hulls = _check_hulls(hulls)
    if not isinstance(shape, ObjectShape) or not isinstance(container, ContainerSpec):
        raise InvalidInputError("heightmap_agreement needs an ObjectShape and a ContainerSpec")
    if abs(shape.cell_xy - container.cell_xy) > 1e-9 or abs(shape.cell_z - container.cell_z
                                                             ) > 1e-9:
        raise InvalidInputError(
            f"shape '{shape.name}' was rasterised at {shape.cell_xy} m / {shape.cell_z} m "
            f"cells, the container uses {container.cell_xy} m / {container.cell_z} m"
        )
    if not isinstance(supersample, int) or not 1 <= supersample <= 16:
        raise InvalidInputError(f"supersample must be an integer in [1, 16], got {supersample!r}")
    union = concatenate(hulls)
    if transform is not None:
        t = np.asarray(transform, dtype=np.float64)
        if t.shape != (4, 4) or not np.isfinite(t).all():
            raise InvalidInputError(f"transform must be a finite (4, 4) matrix, got {t.shape}")
        union = union.transformed(t[:3, :3], t[:3, 3])
    cell, tol = container.cell_xy, container.cell_z * (1.0 + 1e-6)
    agree = total = 0
    for o in shape.orientations:
        top_h, bottom_h = _hull_heights(union, o, cell, supersample)
        w, d = o.footprint
        top_m = np.zeros_like(top_h)
        bottom_m = np.full_like(bottom_h, np.inf)
        inner = (slice(_PAD, _PAD + w), slice(_PAD, _PAD + d))
        top_m[inner] = o.top
        bottom_m[inner] = o.bottom
        mask_h, mask_m = np.isfinite(bottom_h), np.isfinite(bottom_m)
        both = mask_h & mask_m
        with np.errstate(invalid="ignore"):  # inf - inf off the footprints (masked out)
            close = (np.abs(top_h - top_m) <= tol) & (np.abs(bottom_h - bottom_m) <= tol)
        agree += int((both & close).sum())
        total += int((mask_h | mask_m).sum())
    return agree / total if total else 0.0
