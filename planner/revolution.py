"""Pure-numpy solids of revolution about z: revolve, cylinder and spheroid.

:func:`revolve` turns an (r, z) profile about the z axis; :func:`cylinder` and
:func:`spheroid` build their profiles and revolve them. Like the generators in
:mod:`planner.meshgen`, each returns a watertight, outward-oriented
:class:`~planner.meshgen.TriangleMesh` that sits upright with its lowest point at z = 0 and
its axis at x = y = 0.
"""

from __future__ import annotations

import math

import numpy as np

from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, positive_length
from planner.polygons import counter_clockwise


def _clean_profile(profile_rz: np.ndarray) -> np.ndarray:
    """Validates a revolve profile and returns it counter-clockwise in the (r, z) plane."""
    p = np.asarray(profile_rz, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise InvalidInputError(f"revolve profile must have shape (n >= 3, 2), got {p.shape}")
    if not np.isfinite(p).all():
        raise InvalidInputError("revolve profile contains NaN or inf")
    if abs(p[0, 0]) > 1e-9 or abs(p[-1, 0]) > 1e-9:
        raise InvalidInputError(
            f"revolve profile must start and end on the axis (r = 0), got r = {p[0, 0]:g} "
            f"and r = {p[-1, 0]:g}"
        )
    if np.any(p[1:-1, 0] <= 1e-9):
        raise InvalidInputError("revolve profile interior points must have r > 0")
    p = p.copy()
    p[[0, -1], 0] = 0.0
    if np.any(np.linalg.norm(np.diff(p, axis=0), axis=1) < 1e-9):
        raise InvalidInputError("revolve profile has repeated consecutive points")
    return counter_clockwise(p, "revolve profile",
                             zero_area="revolve profile encloses zero area")


def revolve(profile_rz: np.ndarray, segments: int = 48) -> TriangleMesh:
    """Surface of revolution about z from an open (r, z) polyline between two axis points.

    For an open-top container (cup, bowl) the profile runs out along the bottom, up the outer
    wall, over the rim, down the inner wall and back to the axis at the inner bottom.

    Args:
        profile_rz: ``float[n, 2]`` (radius, height) points in [m]; first and last have r = 0.
        segments: number of angular segments (>= 3).
    """
    if not isinstance(segments, int) or segments < 3:
        raise InvalidInputError(f"revolve needs an integer segments >= 3, got {segments!r}")
    p = _clean_profile(profile_rz)
    p[:, 1] -= p[:, 1].min()
    rings = p[1:-1]
    n_rings, s = len(rings), segments
    angles = 2.0 * math.pi * np.arange(s) / s
    ring_xyz = np.stack(
        [np.outer(rings[:, 0], np.cos(angles)), np.outer(rings[:, 0], np.sin(angles)),
         np.repeat(rings[:, 1:2], s, axis=1)], axis=-1,
    ).reshape(-1, 3)
    bottom_pole, top_pole = n_rings * s, n_rings * s + 1
    vertices = np.concatenate([ring_xyz, [[0.0, 0.0, p[0, 1]], [0.0, 0.0, p[-1, 1]]]])
    k = np.arange(s)
    k1 = (k + 1) % s
    faces = [np.c_[np.full(s, bottom_pole), k1, k]]
    for r in range(n_rings - 1):
        a, b = r * s + k, r * s + k1
        c, d = b + s, a + s
        faces += [np.c_[a, b, c], np.c_[a, c, d]]
    last = (n_rings - 1) * s
    faces.append(np.c_[last + k, last + k1, np.full(s, top_pole)])
    return TriangleMesh(vertices, np.concatenate(faces))


def cylinder(radius: float, height: float, segments: int = 48, bevel: float = 0.0) -> TriangleMesh:
    """Upright cylinder, optionally with 45-degree bevelled top and bottom edges.

    Args:
        radius: radius in [m].
        height: height in [m].
        segments: number of angular segments.
        bevel: bevel leg length in [m] (0: sharp edges).
    """
    r, h = positive_length(radius, "cylinder radius"), positive_length(height, "cylinder height")
    if not math.isfinite(bevel) or bevel < 0 or bevel >= min(r, h / 2):
        raise InvalidInputError(f"cylinder bevel must be in [0, {min(r, h / 2):.4f}) m")
    if bevel == 0:
        profile = [(0, 0), (r, 0), (r, h), (0, h)]
    else:
        b = bevel
        profile = [(0, 0), (r - b, 0), (r, b), (r, h - b), (r - b, h), (0, h)]
    return revolve(np.asarray(profile, dtype=np.float64), segments)


def spheroid(radius: float, height: float, segments: int = 40, rings: int = 20,
             flat_base: float = 0.0) -> TriangleMesh:
    """Spheroid (sphere if ``height == 2 * radius``) resting on its lowest point.

    Args:
        radius: equatorial radius in [m].
        height: polar size in [m].
        segments: number of angular segments.
        rings: number of latitude steps from pole to pole (>= 2).
        flat_base: radius of a flat contact disc cut at the bottom in [m] (0: none).
    """
    a = positive_length(radius, "spheroid radius")
    c = positive_length(height, "spheroid height") / 2.0
    if rings < 2:
        raise InvalidInputError(f"spheroid needs rings >= 2, got {rings}")
    if not math.isfinite(flat_base) or flat_base < 0 or flat_base >= 0.9 * a:
        raise InvalidInputError(f"spheroid flat_base must be in [0, {0.9 * a:.4f}) m")
    phi = np.linspace(0.0, math.pi, rings + 1)
    profile = np.c_[a * np.sin(phi), c * (1.0 - np.cos(phi))]
    if flat_base > 0:
        phi0 = math.asin(flat_base / a)
        keep = phi > phi0 + 1e-9
        z0 = c * (1.0 - math.cos(phi0))
        profile = np.concatenate([[[0.0, z0], [flat_base, z0]], profile[keep]])
    return revolve(profile, segments)
