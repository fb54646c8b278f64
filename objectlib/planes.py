"""Volume-driven convex decomposition by axis-aligned plane cuts (the ``planes`` method).

The solid is cut recursively into boxes. A piece is the solid inside one box (cell); its
convex hull is the hull of the surface triangles clipped to the cell plus the cell corners
that lie inside the solid, which is exactly the hull of the solid piece. Pieces tile the
solid, so the hulls leave no gaps; they can only add volume where a piece is not convex.

Greedy loop: the piece whose hull exceeds its own volume the most is cut next, by the
single cut or the pair of perpendicular cuts (a cross cut, four pieces) among a few
candidates that leaves the smallest total hull volume. Cross cuts are what opens rings and
tubes (a mug wall, a bowl rim), where no single cut makes any hull smaller. The loop stops
when the hulls' total volume is within ``tolerance`` of the solid's, ``max_pieces`` pieces
exist, or the deadline passes.

Piece volumes (for the priority only) come from vertical column segments of the solid: the
exact entry and exit heights of vertical rays on a fine xy grid (:data:`COLUMNS_PER_SIDE`
along the larger horizontal extent), clipped like the triangles. The same segments answer
"is this cell corner inside the solid".
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from planner.meshgen import TriangleMesh

COLUMNS_PER_SIDE = 200
"""Vertical rays along the larger horizontal extent for piece volumes and inside tests."""

SINGLE_CUTS = (0.25, 0.5, 0.75)
"""Positions of single cut candidates, as fractions of the piece's extent along each axis."""

CROSS_CUTS = (0.35, 0.5, 0.65)
"""Positions of each plane of a cross cut candidate (fractions of the piece's extent)."""

_MIN_EXCESS = 1e-3
"""Pieces whose hull exceeds their volume by less than this fraction of the solid are kept."""


@dataclass(frozen=True)
class SolidColumns:
    """Vertical solid segments of a closed mesh on an xy grid (:meth:`of`).

    Attributes:
        origin: xy of column (0, 0) [m]. pitch: column spacing [m]. shape: columns (nx, ny).
        segments: ``float64[S, 4]`` (x, y, z_in, z_out) [m] of every solid stretch.
        table: ``float64[nx * ny, K, 2]`` the same stretches per column (NaN padded).
    """

    origin: np.ndarray
    pitch: float
    shape: tuple[int, int]
    segments: np.ndarray
    table: np.ndarray

    @classmethod
    def of(cls, mesh: TriangleMesh) -> SolidColumns:
        """The columns of a closed mesh (:data:`COLUMNS_PER_SIDE` along its larger
        horizontal extent)."""
        return _columns(mesh)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each ``float[N, 3]`` point lies in the solid (nearest column)."""
        ij = np.rint((points[:, :2] - self.origin) / self.pitch).astype(np.int64)
        ok = (ij >= 0).all(axis=1) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] < self.shape[1])
        out = np.zeros(len(points), dtype=bool)
        spans = self.table[ij[ok, 0] * self.shape[1] + ij[ok, 1]]
        z = points[ok, 2][:, None]
        with np.errstate(invalid="ignore"):
            out[ok] = ((z >= spans[:, :, 0]) & (z <= spans[:, :, 1])).any(axis=1)
        return out


def _columns(mesh: TriangleMesh) -> SolidColumns:
    """Casts vertical rays through the mesh and pairs the hits of each ray into segments."""
    lo, hi = mesh.bounds
    pitch = float((hi - lo)[:2].max()) / COLUMNS_PER_SIDE
    nx, ny = (max(1, math.ceil(float(e) / pitch)) for e in (hi - lo)[:2])
    origin = lo[:2] + pitch * np.array([0.5 + 1.3e-4, 0.5 + 2.9e-4])  # off the vertex grid
    tri = mesh.vertices[mesh.faces]
    e1, e2 = tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    keep = np.abs(det) > 1e-20
    tri, e1, e2, det = tri[keep], e1[keep], e2[keep], det[keep]
    first = np.ceil((tri[:, :, :2].min(axis=1) - origin) / pitch).astype(np.int64)
    last = np.floor((tri[:, :, :2].max(axis=1) - origin) / pitch).astype(np.int64)
    first = np.maximum(first, 0)
    last = np.minimum(last, [nx - 1, ny - 1])
    span = np.maximum(last - first + 1, 0)
    count = span[:, 0] * span[:, 1]
    item = np.repeat(np.arange(len(tri)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    width = np.maximum(span[item, 1], 1)
    i, j = first[item, 0] + local // width, first[item, 1] + local % width
    p = origin + np.stack([i, j], axis=1) * pitch - tri[item, 0, :2]
    d = det[item]
    u = (p[:, 0] * e2[item, 1] - p[:, 1] * e2[item, 0]) / d
    v = (e1[item, 0] * p[:, 1] - e1[item, 1] * p[:, 0]) / d
    hit = (u >= 0) & (v >= 0) & (u + v <= 1)
    t = tri[item[hit]]
    z = t[:, 0, 2] + u[hit] * (t[:, 1, 2] - t[:, 0, 2]) + v[hit] * (t[:, 2, 2] - t[:, 0, 2])
    column = (i * ny + j)[hit]
    order = np.lexsort((z, column))
    column, z = column[order], z[order]
    start = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])
    rank = np.arange(len(column)) - np.repeat(start, np.diff(np.r_[start, len(column)]))
    even = np.bincount(column, minlength=nx * ny)[column] % 2 == 0  # odd: grazing ray, skip
    entry = np.flatnonzero((rank % 2 == 0) & even)
    c = column[entry]
    segments = np.stack([origin[0] + (c // ny) * pitch, origin[1] + (c % ny) * pitch,
                         z[entry], z[entry + 1]], axis=1)
    slot = rank[entry] // 2
    table = np.full((nx * ny, int(slot.max()) + 1 if len(slot) else 1, 2), np.nan)
    table[c, slot] = segments[:, 2:]
    return SolidColumns(origin, pitch, (nx, ny), segments, table)


def _clip_triangles(tris: np.ndarray, axis: int, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Splits ``float[N, 3, 3]`` triangles by the plane ``x[axis] = d`` into (below, above)."""
    s = tris[:, :, axis] - d
    up = s > 0
    count = up.sum(axis=1)
    below, above = [tris[count == 0]], [tris[count == 3]]
    for k in (1, 2):  # k vertices above: one vertex alone on its side
        sel = count == k
        if not sel.any():
            continue
        t, ss = tris[sel], s[sel]
        alone = np.argmax(up[sel] if k == 1 else ~up[sel], axis=1)
        rows = np.arange(len(t))
        a, b, c = (t[rows, (alone + m) % 3] for m in range(3))
        sa, sb, sc = (ss[rows, (alone + m) % 3] for m in range(3))
        ab = a + (b - a) * (sa / (sa - sb))[:, None]
        ac = a + (c - a) * (sa / (sa - sc))[:, None]
        tip = np.stack([a, ab, ac], axis=1)
        quad = [np.stack([ab, b, c], axis=1), np.stack([ab, c, ac], axis=1)]
        (above if k == 1 else below).append(tip)
        (below if k == 1 else above).extend(quad)
    return np.concatenate(below), np.concatenate(above)


def _clip_segments(seg: np.ndarray, axis: int, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Splits column segments by the plane ``x[axis] = d`` into (below, above)."""
    if axis < 2:
        low = seg[:, axis] <= d
        return seg[low], seg[~low]
    below, above = seg.copy(), seg.copy()
    below[:, 3] = np.minimum(seg[:, 3], d)
    above[:, 2] = np.maximum(seg[:, 2], d)
    return below[below[:, 3] > below[:, 2]], above[above[:, 3] > above[:, 2]]


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners ``float64[8, 3]`` of the box ``[lo, hi]``."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])])


def _hull_volume(points: np.ndarray) -> float:
    """Convex hull volume [m^3] of the points (0 if they are flat or too few)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        return 0.0
    try:
        return float(ConvexHull(points).volume)
    except (QhullError, ValueError):
        return 0.0


@dataclass(frozen=True, eq=False)
class _Piece:
    """The solid inside one box cell: clipped surface, column segments, cell and hull."""

    tris: np.ndarray
    segments: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    points: np.ndarray
    hull_volume: float


def _hull_points(tris: np.ndarray, lo: np.ndarray, hi: np.ndarray, columns: SolidColumns
                 ) -> np.ndarray:
    """Points whose hull is the hull of the solid in the cell: clipped surface + corners."""
    corners = _corners(lo, hi)
    return np.concatenate([tris.reshape(-1, 3), corners[columns.inside(corners)]])


def _piece(tris: np.ndarray, segments: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           columns: SolidColumns) -> _Piece:
    points = _hull_points(tris, lo, hi, columns)
    return _Piece(tris, segments, lo, hi, points, _hull_volume(points))


def _cells(tris: np.ndarray, lo: np.ndarray, hi: np.ndarray, cuts: list[tuple[int, float]]
           ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]]:
    """Clipped triangles, cell box and side path (0 below, 1 above per cut) of each part."""
    parts = [(tris, lo, hi, ())]
    for axis, d in cuts:
        nxt = []
        for t, a, b, path in parts:
            below, above = _clip_triangles(t, axis, d)
            top, bottom = b.copy(), a.copy()
            top[axis] = bottom[axis] = d
            nxt += [(below, a, top, (*path, 0)), (above, bottom, b, (*path, 1))]
        parts = nxt
    return parts


def _cut_cost(piece: _Piece, cuts: list[tuple[int, float]], columns: SolidColumns) -> float:
    """Total hull volume [m^3] of the parts the cuts would make."""
    return sum(_hull_volume(_hull_points(tris, lo, hi, columns))
               for tris, lo, hi, _ in _cells(piece.tris, piece.lo, piece.hi, cuts))


def _cut(piece: _Piece, cuts: list[tuple[int, float]], columns: SolidColumns) -> list[_Piece]:
    """The non-empty parts the cuts make, with their column segments."""
    out = []
    for tris, lo, hi, path in _cells(piece.tris, piece.lo, piece.hi, cuts):
        segments = piece.segments
        for (axis, d), side in zip(cuts, path, strict=True):
            segments = _clip_segments(segments, axis, d)[side]
        if len(tris) or len(segments):
            out.append(_piece(tris, segments, lo, hi, columns))
    return out


def _best_cuts(piece: _Piece, columns: SolidColumns) -> list[tuple[int, float]]:
    """The single or cross cut among the candidates with the smallest total hull volume."""
    v = piece.tris.reshape(-1, 3) if len(piece.tris) else piece.points
    lo, hi = v.min(axis=0), v.max(axis=0)

    def at(axis: int, f: float) -> tuple[int, float]:
        return axis, float(lo[axis] + f * (hi[axis] - lo[axis]))

    candidates = [[at(a, f)] for a in range(3) for f in SINGLE_CUTS]
    candidates += [[at(a, f), at(b, g)] for a, b in ((0, 1), (0, 2), (1, 2))
                   for f in CROSS_CUTS for g in CROSS_CUTS]
    return min(candidates, key=lambda cuts: _cut_cost(piece, cuts, columns))


def split_pieces(mesh: TriangleMesh, tolerance: float, max_pieces: int, deadline: float
                 ) -> list[np.ndarray]:
    """Cuts a closed mesh into pieces until their hulls are within ``tolerance`` in volume.

    Args:
        mesh: closed, outward-oriented mesh [m].
        tolerance: stop once the hulls' total volume is at most ``(1 + tolerance)`` times
            the mesh volume [dimensionless].
        max_pieces: stop before exceeding this many pieces.
        deadline: ``time.monotonic()`` value after which no further cut is made.

    Returns:
        The hull point set (``float64[N, 3]``) of every piece.
    """
    columns = _columns(mesh)
    volume = mesh.volume
    area = columns.pitch**2
    lo, hi = mesh.bounds
    root = _piece(mesh.vertices[mesh.faces], columns.segments, lo - 1e-9, hi + 1e-9, columns)
    pieces: dict[int, _Piece] = {0: root}
    queue: list[tuple[float, int]] = []

    def push(key: int) -> None:
        p = pieces[key]
        own = float((p.segments[:, 3] - p.segments[:, 2]).sum()) * area
        heapq.heappush(queue, (own - p.hull_volume, key))

    push(0)
    total, serial = root.hull_volume, 1
    while (queue and total > (1.0 + tolerance) * volume and len(pieces) + 3 <= max_pieces
           and time.monotonic() < deadline):
        negative_excess, key = heapq.heappop(queue)
        if -negative_excess < _MIN_EXCESS * volume:
            break
        piece = pieces.pop(key)
        total -= piece.hull_volume
        for part in _cut(piece, _best_cuts(piece, columns), columns):
            pieces[serial] = part
            total += part.hull_volume
            push(serial)
            serial += 1
    return [p.points for p in pieces.values() if p.hull_volume > 0.0]
