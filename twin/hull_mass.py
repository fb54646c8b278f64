"""Mass properties of convex hulls sharing one uniform density.

The volume, centroid and inertia of each hull come from a fan of tetrahedra over its convex
hull (:mod:`scipy.spatial`); hulls too small or too degenerate to enclose
:data:`MIN_HULL_VOLUME` are left out. :func:`twin.bodies.add_object_body` sets a body's
explicit mass and inertia from these, so the compiled mass equals the requested mass and the
centre of mass can be moved to a measured or assumed point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh

MIN_HULL_VOLUME = 1e-9
"""Hulls enclosing less than this volume in [m^3] (1 mm^3) are dropped: they add nothing to
contact and their convex hull is numerically degenerate."""


@dataclass(frozen=True)
class MassProperties:
    """Mass properties of a body made of uniform-density convex hulls.

    Attributes:
        mass: total mass in [kg].
        com: centre of mass ``float64[3]`` in the body frame [m].
        inertia: inertia tensor ``float64[3, 3]`` about ``com`` in body axes [kg m^2].
        volume: summed hull volume in [m^3].
        kept: indices of the hulls that were used (others were below ``MIN_HULL_VOLUME``).
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    volume: float
    kept: tuple[int, ...]


def _hull_moments(points: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume [m^3], centroid [m] and second moment ``sum(V r r^T)`` [m^5] about ``ref``.

    Args:
        points: ``float64[N, 3]`` points whose convex hull is the solid [m].
        ref: ``float64[3]`` reference point of the second moment [m].
    """
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return 0.0, points.mean(axis=0), np.zeros((3, 3))
    inside = points[hull.vertices].mean(axis=0)
    tri = points[hull.simplices]  # (F, 3, 3)
    q = np.concatenate([np.broadcast_to(inside, (len(tri), 1, 3)), tri], axis=1) - ref
    vol = np.abs(np.einsum("ij,ij->i", q[:, 1] - q[:, 0],
                           np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 0]))) / 6.0
    total = float(vol.sum())
    if total <= 0.0:
        return 0.0, points.mean(axis=0), np.zeros((3, 3))
    s = q.sum(axis=1)  # (F, 3)
    second = (np.einsum("f,fki,fkj->ij", vol, q, q) + np.einsum("f,fi,fj->ij", vol, s, s)) / 20.0
    centroid = ref + (vol[:, None] * s / 4.0).sum(axis=0) / total
    return total, centroid, second


def hull_mass_properties(hulls: Sequence[TriangleMesh], mass: float,
                         com: np.ndarray | None = None) -> MassProperties:
    """Mass, centre of mass and inertia of convex hulls sharing one uniform density.

    Overlapping hulls count twice (decompositions overlap by a hair, so this is negligible).

    Args:
        hulls: convex pieces in the body frame [m]; each is taken as the convex hull of its
            vertices.
        mass: total mass in [kg].
        com: centre of mass in the body frame [m]; None uses the volumetric centroid. The
            inertia is that of the uniform hulls about this point (parallel-axis shifted), so it
            stays physically consistent.

    Returns:
        The mass properties; hulls below ``MIN_HULL_VOLUME`` are left out.

    Raises:
        InvalidInputError: if no hull encloses at least ``MIN_HULL_VOLUME``.
    """
    pieces = [np.asarray(h.vertices, dtype=np.float64) for h in hulls]
    zero = np.zeros(3)
    moments = [_hull_moments(p, zero) for p in pieces]
    kept = tuple(i for i, (v, _, _) in enumerate(moments) if v >= MIN_HULL_VOLUME)
    if not kept:
        biggest = max((v for v, _, _ in moments), default=0.0)
        raise InvalidInputError(
            f"no hull encloses at least {MIN_HULL_VOLUME:g} m^3 (largest {biggest:.3g} m^3)"
        )
    volume = sum(moments[i][0] for i in kept)
    centroid = sum(moments[i][0] * moments[i][1] for i in kept) / volume
    ref = centroid if com is None else np.asarray(com, dtype=np.float64)
    # second moment about the origin, shifted to ref: S_ref = S_0 - V (c r^T + r c^T) + V r r^T
    second = np.zeros((3, 3))
    for i in kept:
        v, c, s0 = moments[i]
        second += s0 - v * (np.outer(c, ref) + np.outer(ref, c)) + v * np.outer(ref, ref)
    second *= mass / volume
    inertia = np.trace(second) * np.eye(3) - second
    return MassProperties(mass=float(mass), com=np.array(ref), inertia=inertia,
                          volume=float(volume), kept=kept)
