"""Where the suction cup holds an object in the resting pose it is presented in.

An object arrives on the staging table upright, or, when the plan lays it down
(:mod:`planner.rests`), in that resting pose: the feeder presents it turned, and the arm
picks it from above as always. The cup then holds the object at the top of its hulls
straight above the centre of mass of the turned object (so the load hangs below the cup);
upright, at the object library's suction point. :func:`grip_for` works out that point and
what the arm's paths need of the held object (how far it hangs below the cup and reaches
sideways).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from planner.rests import UPRIGHT, Quaternion, quaternion_matrix

_FLAT = 1e-9
"""Facets whose normal's z part is below this are vertical (they bound no height)."""


@dataclass(frozen=True)
class Grip:
    """Where the cup holds an object presented in one resting pose.

    Attributes:
        rest: the resting pose (unit quaternion w, x, y, z) the object is presented in.
        suction_point: ``float64[3]`` the cup's contact in the object's own (upright) frame [m].
        offset: ``float64[3]`` that contact relative to the object's origin with the object
            turned into ``rest`` (before any yaw) [m].
        lowest: height [m] of the turned object's lowest point relative to its origin.
        middle_xy: ``float64[2]`` the middle of the turned object's footprint relative to its
            origin (zero upright: the upright frame is centred in x and y) [m].
        hang: how far [m] the turned object reaches below the contact.
        radius: how far [m] the turned object reaches sideways from the contact.
    """

    rest: Quaternion
    suction_point: np.ndarray
    offset: np.ndarray
    lowest: float
    middle_xy: np.ndarray
    hang: float
    radius: float


def top_above(pieces: Sequence[np.ndarray], xy: np.ndarray) -> float | None:
    """Height [m] of the highest point of the convex ``pieces`` (vertex arrays) straight
    above ``xy``, or None when the vertical line through ``xy`` misses them all."""
    best = None
    for points in pieces:
        try:
            equations = ConvexHull(points).equations  # a x + b y + c z + d <= 0 inside
        except (QhullError, ValueError):  # a flat or degenerate piece bounds no volume
            continue
        level = -(equations[:, 3] + equations[:, :2] @ xy)  # c z <= level
        c = equations[:, 2]
        if np.any((np.abs(c) < _FLAT) & (level < -1e-12)):
            continue  # outside a vertical facet
        up, down = c > _FLAT, c < -_FLAT
        if not up.any():
            continue
        top = float(np.min(level[up] / c[up]))
        bottom = float(np.max(level[down] / c[down])) if down.any() else -np.inf
        if top >= bottom - 1e-9 and (best is None or top > best):
            best = top
    return best


def grip_for(pieces: Sequence[np.ndarray], com: np.ndarray, suction_point: np.ndarray,
             rest: Quaternion = UPRIGHT) -> Grip:
    """Where the cup holds an object presented in ``rest``.

    Args:
        pieces: vertex arrays of the object's convex collision hulls, object frame [m].
        com: centre of mass, object frame [m].
        suction_point: the object library's suction point for the upright pose [m].
        rest: the pose the object is presented in.
    """
    points = np.concatenate([np.asarray(p, dtype=float) for p in pieces])
    if rest == UPRIGHT:
        contact = np.asarray(suction_point, dtype=float)
        offset = contact
        lowest = float(points[:, 2].min())
        hang = float(contact[2])  # the upright frame's z starts at the object's bottom
        middle = np.zeros(2)
        turned = points
    else:
        rotation = quaternion_matrix(rest)
        turned = points @ rotation.T
        centre = rotation @ np.asarray(com, dtype=float)
        top = top_above([np.asarray(p) @ rotation.T for p in pieces], centre[:2])
        if top is None:  # nothing above the centre of mass: the highest point nearest it
            near = np.argsort(np.hypot(*(turned[:, :2] - centre[:2]).T))[:8]
            offset = turned[near[np.argmax(turned[near, 2])]].copy()
        else:
            offset = np.array([centre[0], centre[1], top])
        top = float(offset[2])
        contact = rotation.T @ offset
        lowest = float(turned[:, 2].min())
        middle = (turned[:, :2].min(axis=0) + turned[:, :2].max(axis=0)) / 2
        hang = float(top - lowest)
    reach = turned[:, :2] - offset[:2]
    return Grip(rest=rest, suction_point=contact, offset=offset, lowest=lowest,
                middle_xy=middle, hang=hang,
                radius=float(np.hypot(reach[:, 0], reach[:, 1]).max()))
