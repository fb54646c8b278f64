"""Thin-wall correction: hulls of thin curved walls pressed back to the wall's volume.

A convex piece of a curved wall of thickness ``t`` spans the chord of its concave side, so
its hull is thicker than the wall by up to the piece's sagitta ``s`` and adds about
``2 s / 3 t`` to its volume. On the 1 mm scanned walls of the YCB bowl and plate that is
40 % at 256 hulls and falls only as 1/hulls (about 1000 hulls would reach 15 %).

The correction keeps the piece's convex side (the outer face of a bowl piece: the hull's
extreme plane there touches the solid) and presses the hull towards that plane, along its
thinnest direction, until its volume is the wall's volume inside it plus the tolerance:
the concave face then lies within about ``s / 2`` of the true wall on either side, instead
of up to ``s`` outside it, and no point moves by more than ``max_shift``. It runs only on
objects the hull budget could not bring within tolerance (:func:`objectlib.decompose
.decompose`).
"""

from __future__ import annotations

import numpy as np

from objectlib.planes import SolidColumns
from planner.meshgen import TriangleMesh

PROBES_PER_AXIS = 7
"""Probe lines (parallel to the thin direction) per in-plane axis across the hull."""

LINE_SAMPLES = 41
"""Samples along each probe line, across the hull's width."""




def _halfspaces(hull: TriangleMesh) -> np.ndarray:
    """``float[F, 4]`` unit outward normals and offsets (``n . x + b <= 0`` inside)."""
    from scipy.spatial import ConvexHull

    return ConvexHull(hull.vertices).equations


def solid_volume(columns: SolidColumns, hull: TriangleMesh,
                 planes: np.ndarray | None = None) -> float:
    """Volume [m^3] of the solid inside the convex ``hull``, from the vertical column
    segments (exact in z, sampled on the columns' xy grid); ``planes``: the hull's
    half-spaces when the caller has them."""
    if planes is None:
        planes = _halfspaces(hull)
    lo, hi = hull.vertices.min(axis=0), hull.vertices.max(axis=0)
    first = np.maximum(np.ceil((lo[:2] - columns.origin) / columns.pitch), 0).astype(int)
    last = np.minimum(np.floor((hi[:2] - columns.origin) / columns.pitch),
                      np.array(columns.shape) - 1).astype(int)
    if np.any(last < first):
        return 0.0
    i, j = np.meshgrid(np.arange(first[0], last[0] + 1), np.arange(first[1], last[1] + 1),
                       indexing="ij")
    i, j = i.ravel(), j.ravel()
    xy = columns.origin + np.stack([i, j], axis=1) * columns.pitch
    a = xy @ planes[:, :2].T + planes[:, 3]  # [C, F]: n_z z + a <= 0
    nz = planes[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = -a / nz
    top = np.where(nz > 1e-9, bound, np.inf).min(axis=1)
    bottom = np.where(nz < -1e-9, bound, -np.inf).max(axis=1)
    beside = ((np.abs(nz) <= 1e-9) & (a > 1e-12)).any(axis=1)
    top[beside] = -np.inf
    spans = columns.table[i * columns.shape[1] + j]  # [C, K, 2], NaN padded
    with np.errstate(invalid="ignore"):
        overlap = np.minimum(spans[:, :, 1], top[:, None]) - np.maximum(spans[:, :, 0],
                                                                        bottom[:, None])
    return float(np.nansum(np.clip(overlap, 0.0, None))) * columns.pitch**2


def _thinnest(hull: TriangleMesh, planes: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The facet normal along which the hull is thinnest, and the hull's extent along it."""
    proj = hull.vertices @ planes[:, :3].T  # [V, F]
    width = proj.max(axis=0) - proj.min(axis=0)
    k = int(np.argmin(width))
    return planes[k, :3], float(proj[:, k].min()), float(proj[:, k].max())


def _side_gaps(columns: SolidColumns, hull: TriangleMesh, planes: np.ndarray,
               normal: np.ndarray) -> tuple[float, float]:
    """Mean empty stretch [m] between the solid and the hull's upper (along ``normal``) and
    lower boundary, over probe lines parallel to ``normal`` that meet the solid."""
    centre = hull.centroid
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    steps = np.linspace(-0.45, 0.45, PROBES_PER_AXIS)
    spans = np.ptp(hull.vertices @ u), np.ptp(hull.vertices @ v)
    starts = np.array([centre + a * spans[0] * u + b * spans[1] * v
                       for a in steps for b in steps])
    rate = planes[:, :3] @ normal  # d(n_f . x)/d tau along the line
    level = starts @ planes[:, :3].T + planes[:, 3]  # [L, F]
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = -level / rate
    enter = np.where(rate < -1e-9, bound, -np.inf).max(axis=1)
    leave = np.where(rate > 1e-9, bound, np.inf).min(axis=1)
    ok = leave > enter
    if not ok.any():
        return 0.0, 0.0
    tau = enter[ok, None] + (leave - enter)[ok, None] * np.linspace(0.0, 1.0, LINE_SAMPLES)
    points = starts[ok, None, :] + tau[:, :, None] * normal
    solid = columns.inside(points.reshape(-1, 3)).reshape(tau.shape)
    hit = solid.any(axis=1)
    if not hit.any():
        return 0.0, 0.0
    last = LINE_SAMPLES - 1 - np.argmax(solid[hit, ::-1], axis=1)
    first = np.argmax(solid[hit], axis=1)
    step = (leave - enter)[ok][hit] / (LINE_SAMPLES - 1)
    return (float(np.mean((LINE_SAMPLES - 1 - last) * step)),
            float(np.mean(first * step)))


def press(hull: TriangleMesh, columns: SolidColumns, tolerance: float, max_shift: float
          ) -> TriangleMesh:
    """``hull`` pressed towards its solid side until it holds at most ``1 + tolerance``
    times the solid inside it (see the module doc); unchanged when it already does, when
    neither or both extreme planes touch the solid (not a curved wall piece), or when the
    solid inside it is not measurable."""
    planes = _halfspaces(hull)
    normal, low, high = _thinnest(hull, planes)
    width = high - low
    solid = solid_volume(columns, hull, planes)
    if not (width > 0 and solid > 0) or hull.volume <= (1.0 + tolerance) * solid:
        return hull
    gap_high, gap_low = _side_gaps(columns, hull, planes, normal)
    if not gap_high + gap_low > 0.0:
        return hull
    pivot = low + width * gap_low / (gap_low + gap_high)
    reach = max(high - pivot, pivot - low)  # the side that moves most
    keep = max((1.0 + tolerance) * solid / hull.volume, 1.0 - max_shift / reach)
    if keep >= 1.0:
        return hull
    offset = (pivot - hull.vertices @ normal) * (1.0 - keep)
    return TriangleMesh(hull.vertices + offset[:, None] * normal, hull.faces)


def press_thin_walls(mesh: TriangleMesh, hulls: list[TriangleMesh], tolerance: float,
                     max_shift: float) -> list[TriangleMesh]:
    """Every hull of ``mesh`` pressed by :func:`press` (same order)."""
    columns = SolidColumns.of(mesh)
    return [press(h, columns, tolerance, max_shift) for h in hulls]
