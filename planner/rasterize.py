"""Mesh -> :class:`ObjectShape`: top and bottom heightmaps per yaw on the container grid.

For each yaw the mesh is rotated about z and centred in the smallest block of whole cells
that holds its bounding box. Vertical rays at ``supersample x supersample`` sub-cell centres
give, per cell, the highest (top) and lowest (bottom) surface hit. Two extra passes keep
thin features from vanishing between rays: a cell whose open interior a triangle's
projection overlaps but that no ray hit gets the triangle's height range over that cell,
and a cell containing each vertex is widened to the vertex height. So every point of the
mesh projects into a covered (closed) cell and every vertex lies between its cell's bottom
and top.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, rotation_z
from planner.rests import UPRIGHT, Quaternion, quaternion_matrix
from planner.shapes import DEFAULT_YAWS, ObjectShape, OrientedShape

_MAX_PAIRS = 2_000_000
"""Largest number of (triangle, ray) pairs tested at once (bounds memory)."""


def _check_mesh(mesh: TriangleMesh, name: str) -> None:
    """Raises :class:`InvalidInputError` naming the object if the mesh is unusable."""
    if not isinstance(mesh, TriangleMesh):
        raise InvalidInputError(f"object '{name}': expected a TriangleMesh, got {type(mesh)}")
    vertices, faces = getattr(mesh, "vertices", None), getattr(mesh, "faces", None)
    if vertices is None or faces is None or len(vertices) == 0 or len(faces) == 0:
        raise InvalidInputError(f"object '{name}': mesh is empty")
    if not np.isfinite(vertices).all():
        raise InvalidInputError(f"object '{name}': mesh vertices contain NaN or inf")
    volume = mesh.volume
    scale = float(np.prod(np.maximum(mesh.extents, 1e-9)))
    if not (math.isfinite(volume) and volume > 1e-9 * scale and volume > 1e-15):
        raise InvalidInputError(
            f"object '{name}': mesh encloses no volume ({volume:.3g} m^3); is it closed?"
        )


def box_pairs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Enumerates the grid points in each item's inclusive index box.

    Args:
        lo: ``int[T, 2]`` lowest (i, j) per item.
        hi: ``int[T, 2]`` highest (i, j) per item (empty if below ``lo``).

    Returns:
        Item index, i and j per pair, each ``int64[P]``.
    """
    ni = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    nj = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    counts = ni * nj
    item = np.repeat(np.arange(len(lo)), counts)
    start = np.cumsum(counts) - counts
    local = np.arange(int(counts.sum())) - np.repeat(start, counts)
    nj_rep = np.maximum(nj[item], 1)
    return item, lo[item, 0] + local // nj_rep, lo[item, 1] + local % nj_rep


def pair_chunks(counts: np.ndarray) -> list[slice]:
    """Splits items into consecutive slices of at most about ``_MAX_PAIRS`` pairs."""
    bounds, total, start = [], 0, 0
    for k, c in enumerate(counts.tolist()):
        if total + c > _MAX_PAIRS and k > start:
            bounds.append(slice(start, k))
            start, total = k, 0
        total += c
    bounds.append(slice(start, len(counts)))
    return bounds


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
           px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """z of ``(b - a) x (p - a)`` for broadcasting coordinate arrays."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def ray_heights(v: np.ndarray, faces: np.ndarray, shape: tuple[int, int], step: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Highest and lowest hit of vertical rays at ``((i + 0.5) * step, (j + 0.5) * step)``.

    Returns:
        ``float64`` top (``-inf`` where missed) and bottom (``+inf``), both of ``shape``.
    """
    nrx, nry = shape
    top = np.full(nrx * nry, -np.inf)
    bottom = np.full(nrx * nry, np.inf)
    tri = v[faces]
    area2 = _cross(tri[:, 0, 0], tri[:, 0, 1], tri[:, 1, 0], tri[:, 1, 1],
                   tri[:, 2, 0], tri[:, 2, 1])
    proper = np.abs(area2) > 1e-14 * step * step  # vertical triangles are never hit
    tri, area2 = tri[proper], area2[proper]
    lo = np.ceil(tri[:, :, :2].min(axis=1) / step - 0.5 - 1e-9).astype(np.int64)
    hi = np.floor(tri[:, :, :2].max(axis=1) / step - 0.5 + 1e-9).astype(np.int64)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, [nrx - 1, nry - 1])
    counts = np.maximum(hi - lo + 1, 0).prod(axis=1)
    for part in pair_chunks(counts):
        item, i, j = box_pairs(lo[part], hi[part])
        t, a2 = tri[part][item], area2[part][item]
        px, py = (i + 0.5) * step, (j + 0.5) * step
        w0 = _cross(t[:, 1, 0], t[:, 1, 1], t[:, 2, 0], t[:, 2, 1], px, py) / a2
        w1 = _cross(t[:, 2, 0], t[:, 2, 1], t[:, 0, 0], t[:, 0, 1], px, py) / a2
        w2 = 1.0 - w0 - w1
        hit = (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
        z = (w0 * t[:, 0, 2] + w1 * t[:, 1, 2] + w2 * t[:, 2, 2])[hit]
        idx = (i * nry + j)[hit]
        np.maximum.at(top, idx, z)
        np.minimum.at(bottom, idx, z)
    return top.reshape(shape), bottom.reshape(shape)


def _mark_vertices(top: np.ndarray, bottom: np.ndarray, v: np.ndarray, cell: float) -> None:
    """Widens the height range of a cell containing each vertex to include the vertex.

    A vertex on a cell boundary belongs to every cell sharing that boundary; covered ones
    are preferred, so boundary vertices add no spurious cells. A vertex with no covered
    cell around it (a thin feature) covers the cell it falls in. Updates arrays in place.
    """
    tol = 1e-9
    limits = np.array(top.shape) - 1
    low = np.clip(np.floor((v[:, :2] - tol) / cell).astype(np.int64), 0, limits)
    high = np.clip(np.floor((v[:, :2] + tol) / cell).astype(np.int64), 0, limits)
    candidates = [(low[:, 0], low[:, 1]), (low[:, 0], high[:, 1]),
                  (high[:, 0], low[:, 1]), (high[:, 0], high[:, 1])]
    covered = np.isfinite(bottom)
    has_cover = np.zeros(len(v), dtype=bool)
    for i, j in candidates:
        has_cover |= covered[i, j]
    for i, j in candidates:
        sel = covered[i, j]
        np.maximum.at(top, (i[sel], j[sel]), v[sel, 2])
        np.minimum.at(bottom, (i[sel], j[sel]), v[sel, 2])
    alone = ~has_cover
    inside = np.clip(np.floor(v[alone, :2] / cell).astype(np.int64), 0, limits)
    np.maximum.at(top, (inside[:, 0], inside[:, 1]), v[alone, 2])
    np.minimum.at(bottom, (inside[:, 0], inside[:, 1]), v[alone, 2])


def _cover_uncovered(top: np.ndarray, bottom: np.ndarray, v: np.ndarray, faces: np.ndarray,
                     cell: float) -> None:
    """Marks still-uncovered cells whose open interior a triangle's projection overlaps.

    The height range given to such a cell is the triangle's plane over the cell, clipped to
    the triangle's own z range (the full z range for vertical triangles): a safe bound.
    Updates ``top`` and ``bottom`` in place.
    """
    tri = v[faces]
    lo = np.floor(tri[:, :, :2].min(axis=1) / cell).astype(np.int64)
    hi = np.floor(tri[:, :, :2].max(axis=1) / cell).astype(np.int64)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, np.array(top.shape) - 1)
    item, i, j = box_pairs(lo, hi)
    keep = ~np.isfinite(bottom[i, j])
    item, i, j = item[keep], i[keep], j[keep]
    if len(item) == 0:
        return
    t = tri[item]
    half, tol = cell / 2.0, 1e-9
    cx, cy = (i + 0.5) * cell, (j + 0.5) * cell
    overlap = np.ones(len(item), dtype=bool)
    for axis, centre in ((0, cx), (1, cy)):  # the square's own axes
        overlap &= (t[:, :, axis].max(axis=1) > centre - half + tol)
        overlap &= (t[:, :, axis].min(axis=1) < centre + half - tol)
    for k in range(3):  # the triangle's edge normals
        a, b, c = t[:, k], t[:, (k + 1) % 3], t[:, (k + 2) % 3]
        ex, ey = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        e_c = _cross(a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1])
        e_mid = _cross(a[:, 0], a[:, 1], b[:, 0], b[:, 1], cx, cy)
        reach = half * (np.abs(ex) + np.abs(ey))
        margin = tol * np.hypot(ex, ey)
        overlap &= (np.maximum(e_c, 0.0) > e_mid - reach + margin)
        overlap &= (np.minimum(e_c, 0.0) < e_mid + reach - margin)
    t, i, j, cx, cy = t[overlap], i[overlap], j[overlap], cx[overlap], cy[overlap]
    z_lo, z_hi = t[:, :, 2].min(axis=1), t[:, :, 2].max(axis=1)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    flat = np.abs(det) > 1e-14 * cell * cell
    safe = np.where(flat, det, 1.0)
    gx = (e1[:, 2] * e2[:, 1] - e2[:, 2] * e1[:, 1]) / safe
    gy = (e1[:, 0] * e2[:, 2] - e2[:, 0] * e1[:, 2]) / safe
    z_mid = t[:, 0, 2] + gx * (cx - t[:, 0, 0]) + gy * (cy - t[:, 0, 1])
    spread = half * (np.abs(gx) + np.abs(gy))
    up = np.where(flat, np.minimum(z_mid + spread, z_hi), z_hi)
    down = np.where(flat, np.maximum(z_mid - spread, z_lo), z_lo)
    np.maximum.at(top, (i, j), up)
    np.minimum.at(bottom, (i, j), down)


def cell_heights(vertices: np.ndarray, faces: np.ndarray, size: tuple[int, int], cell: float,
                 supersample: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Conservative top and bottom heights of a mesh over a ``size`` grid of ``cell`` [m].

    Vertical rays at ``supersample`` x ``supersample`` sub-cell centres give each cell its
    highest and lowest hit; cells a thin part crosses without a ray hit, and cells holding a
    vertex, are covered too. Uncovered cells: top ``-inf``, bottom ``+inf``.

    Args:
        vertices: ``[N, 3]`` in the grid frame (cell (0, 0) starts at x = y = 0) [m].
        faces: ``[M, 3]`` triangle indices.
        size: cells along x and y.
        cell: cell size [m].
        supersample: rays per cell along x and y.
    """
    rays = (size[0] * supersample, size[1] * supersample)
    ray_top, ray_bottom = ray_heights(vertices, faces, rays, cell / supersample)
    blocks = (size[0], supersample, size[1], supersample)
    top = ray_top.reshape(blocks).max(axis=(1, 3))
    bottom = ray_bottom.reshape(blocks).min(axis=(1, 3))
    _cover_uncovered(top, bottom, vertices, faces, cell)
    _mark_vertices(top, bottom, vertices, cell)
    return top, bottom


def _orient(mesh: TriangleMesh, yaw: float, container: ContainerSpec, supersample: int,
            clearance: float = 0.0, rest: Quaternion = UPRIGHT) -> OrientedShape:
    """Rasterises the mesh turned into resting pose ``rest`` and then by ``yaw`` [rad]
    about z, ``clearance`` [m] of slack."""
    cell, rot = container.cell_xy, rotation_z(yaw) @ quaternion_matrix(rest)
    v = mesh.vertices @ rot.T
    lo, ext = v.min(axis=0), v.max(axis=0) - v.min(axis=0)
    size = tuple(max(1, math.ceil((e + clearance) / cell - 1e-6)) for e in ext[:2])
    shift = np.array([(size[0] * cell - ext[0]) / 2.0 - lo[0],
                      (size[1] * cell - ext[1]) / 2.0 - lo[1], -lo[2]])
    v = v + shift
    top, bottom = cell_heights(v, mesh.faces, size, cell, supersample)
    covered = np.isfinite(bottom)
    height = float(ext[2])
    top = np.where(covered, np.clip(top, 0.0, height), 0.0).astype(np.float32)
    bottom = np.where(covered, np.clip(bottom, 0.0, height), np.inf).astype(np.float32)
    com = rot @ mesh.centroid + shift
    cz = container.cell_z
    layers = np.round(top[covered] / cz) - np.round(bottom[covered] / cz)
    return OrientedShape(
        yaw=float(yaw), top=top, bottom=bottom, height=height,
        com_xy=(float(com[0]), float(com[1])),
        origin=(float(shift[0]), float(shift[1]), float(shift[2]) + 0.0),  # no -0.0
        voxel_count=int(np.maximum(layers, 1).sum()),
        rest=tuple(float(q) for q in rest),
    )


def _orientations(mesh: TriangleMesh, yaws: list[float], container: ContainerSpec,
                  supersample: int, clearance: float,
                  rests: Sequence[Quaternion]) -> tuple[OrientedShape, ...]:
    """Every yaw of the upright pose, then every yaw of the other poses that fit."""
    if not rests or tuple(rests[0]) != UPRIGHT:
        raise InvalidInputError(f"resting poses must start with the upright one, got {rests!r}")
    upright = [_orient(mesh, y, container, supersample, clearance) for y in yaws]
    others = [_orient(mesh, y, container, supersample, clearance, tuple(rest))
              for rest in rests[1:] for y in yaws]
    fits = [o for o in others if o.height <= container.height + 1e-9
            and o.footprint[0] <= container.nx and o.footprint[1] <= container.ny]
    return (*upright, *fits)


def shape_from_mesh(mesh: TriangleMesh, name: str, container: ContainerSpec,
                    yaws: Sequence[float] = DEFAULT_YAWS, supersample: int = 4,
                    metadata: dict | None = None, *, clearance: float = 0.0,
                    rests: Sequence[Quaternion] = (UPRIGHT,)) -> ObjectShape:
    """Rasterises a closed mesh into the planner's object representation.

    A placement of orientation ``o`` at grid cell ``(ix, iy)`` with its bottom at height
    ``z`` [m] corresponds to the object pose: rotation ``o.yaw`` about z, position
    ``(ix * cell_xy + o.origin[0], iy * cell_xy + o.origin[1], z + o.origin[2])`` [m].

    Args:
        mesh: closed triangle mesh in the object's own frame, z up, in [m].
        name: object name (used in error messages and the result).
        container: container whose grid resolution is used; the object must fit it.
        yaws: in-plane rotations in [rad].
        supersample: rays per cell along x and y (>= 1).
        metadata: free-form information copied into the result.
        clearance: extra footprint slack in [m]: the object keeps at least half of it from
            the edges of its footprint block, so planned neighbours and walls never touch it
            exactly (what a robot placing with millimetre errors needs).
        rests: resting poses (:func:`planner.rests.resting_poses`), the upright one first;
            the object gets every yaw in each pose that fits the container (the pose's
            rotation comes before the yaw in the object pose).

    Raises:
        InvalidInputError: empty mesh, NaN vertices, no enclosed volume, bad arguments.
        ObjectTooLargeError: no orientation fits the empty container.
    """
    if not isinstance(name, str) or not name:
        raise InvalidInputError(f"object name must be a non-empty string, got {name!r}")
    _check_mesh(mesh, name)
    if not isinstance(supersample, int) or not 1 <= supersample <= 16:
        raise InvalidInputError(
            f"object '{name}': supersample must be an integer in [1, 16], got {supersample!r}"
        )
    if not 0.0 <= clearance < 0.05:
        raise InvalidInputError(
            f"object '{name}': clearance must be in [0, 0.05) m, got {clearance}")
    yaw_list = [float(y) for y in yaws]
    if not yaw_list or not all(math.isfinite(y) for y in yaw_list):
        raise InvalidInputError(f"object '{name}': yaws must be finite radians, got {yaws!r}")
    extents = mesh.extents
    shape = ObjectShape(
        name=name,
        volume=mesh.volume,
        extents=(float(extents[0]), float(extents[1]), float(extents[2])),
        orientations=_orientations(mesh, yaw_list, container, supersample, clearance, rests),
        cell_xy=container.cell_xy,
        cell_z=container.cell_z,
        metadata=dict(metadata or {}),
    )
    shape.check_fits(container)
    return shape
