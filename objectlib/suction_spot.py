"""Height grid of a posed mesh and the search for a flat, reachable suction spot on its top.

Holds :func:`top_heights` (top surface above given xy points), the fine top/bottom height
grid of a posed mesh that :mod:`objectlib.pose` measures its candidates on, and the flat
spot search: the reachable flat top spot nearest the centre of mass (see :func:`flat_spot`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.meshgen import TriangleMesh
from planner.rasterize import ray_heights  # the planner's vectorised ray caster

FLAT_TOLERANCE = 0.002
"""Largest height spread [m] over the suction disc that still counts as flat."""

REACH_TOLERANCE = 0.005
"""How far [m] the surface may rise above the suction spot within the suction cup's radius
(the bellows give that much; a wall within the cup's reach blocks it)."""

REACH_MARGIN = 0.004
"""Room [m] the suction cup needs beyond its radius to come down into a cavity: the arm's
tracking error and the collision hulls, which bulge a few millimetres into a cavity."""


def top_heights(mesh: TriangleMesh, xy: np.ndarray) -> np.ndarray:
    """Highest surface z [m] above each ``xy`` point (``-inf`` where no triangle is hit)."""
    tri = mesh.vertices[mesh.faces]
    normal_z = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    tri = tri[normal_z > 0]  # outward-oriented: only upward faces can be the top
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    keep = np.abs(det) > 1e-14
    a, b, c, det = a[keep], b[keep], c[keep], det[keep]
    out = np.full(len(xy), -np.inf)
    step = max(1, 2_000_000 // max(1, len(a)))
    for start in range(0, len(xy), step):
        p = xy[start:start + step, None, :]
        dx, dy = p[..., 0] - a[:, 0], p[..., 1] - a[:, 1]
        u = (dx * (c[:, 1] - a[:, 1]) - dy * (c[:, 0] - a[:, 0])) / det
        v = (dy * (b[:, 0] - a[:, 0]) - dx * (b[:, 1] - a[:, 1])) / det
        inside = (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9)
        z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
        out[start:start + step] = np.where(inside, z, -np.inf).max(axis=1)
    return out


@dataclass(frozen=True)
class TopGrid:
    """Top and bottom heights of a posed mesh on a fine xy grid (``-inf``/``+inf`` off it)."""

    top: np.ndarray
    bottom: np.ndarray
    x: np.ndarray
    y: np.ndarray
    step: float

    def heights_of(self, mesh: TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
        """Top and bottom heights of another mesh (same frame) on this grid."""
        lo = np.array([self.x[0, 0], self.y[0, 0], 0.0]) - [self.step / 2, self.step / 2, 0.0]
        return ray_heights(mesh.vertices - lo, mesh.faces, self.top.shape, self.step)


def top_grid(mesh: TriangleMesh, radius: float) -> TopGrid:
    """The mesh's top and bottom heights on a grid of half the suction ``radius`` (at most
    80 cells along its larger horizontal side)."""
    lo, hi = mesh.bounds
    step = max(radius / 2.0, float((hi - lo)[:2].max()) / 80.0)
    size = (max(1, math.ceil((hi[0] - lo[0]) / step)), max(1, math.ceil((hi[1] - lo[1]) / step)))
    top, bottom = ray_heights(mesh.vertices - [lo[0], lo[1], 0.0], mesh.faces, size, step)
    x, y = np.meshgrid(lo[0] + (np.arange(size[0]) + 0.5) * step,
                       lo[1] + (np.arange(size[1]) + 0.5) * step, indexing="ij")
    return TopGrid(top, bottom, x, y, step)


def _disc(radius: float, step: float) -> np.ndarray:
    k = max(1, round(radius / step))
    ii, jj = np.mgrid[-k:k + 1, -k:k + 1]
    return ii**2 + jj**2 <= k * k + 0.5


def flat_spot(mesh: TriangleMesh, grid: TopGrid, radius: float, tool_radius: float
               ) -> tuple[np.ndarray, float] | None:
    """The reachable flat top spot nearest the centre of mass, as (point, xy distance).

    A spot is flat if the top surface varies by at most :data:`FLAT_TOLERANCE` over the
    suction disc of ``radius`` [m], and reachable if nothing within ``tool_radius`` [m] (the
    suction cup) plus :data:`REACH_MARGIN` rises more than :data:`REACH_TOLERANCE` above it,
    so the cup can come straight down onto it, also into an open bowl or mug wide enough.
    """
    from scipy import ndimage

    heights = grid.top
    covered = np.isfinite(heights)
    filled = np.where(covered, heights, -1e3)
    disc = _disc(radius, grid.step)
    spread = ndimage.maximum_filter(filled, footprint=disc, mode="constant", cval=-1e3) - \
        ndimage.minimum_filter(filled, footprint=disc, mode="constant", cval=-1e3)
    reach = _disc(max(tool_radius + REACH_MARGIN, radius), grid.step)
    above = ndimage.maximum_filter(filled, footprint=reach, mode="constant", cval=-1e3) - filled
    ok = covered & (spread <= FLAT_TOLERANCE) & (above <= REACH_TOLERANCE)
    if not ok.any():
        return None
    com = mesh.centroid
    dist = np.hypot(grid.x - com[0], grid.y - com[1])
    best = np.unravel_index(np.argmin(np.where(ok, dist, np.inf)), dist.shape)
    return np.array([grid.x[best], grid.y[best], heights[best]]), float(dist[best])
