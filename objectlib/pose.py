"""Upright resting pose and suction point of an object.

The pose is one of trimesh's stable poses (a facet of the convex hull the centre of mass
projects into), scored by what a packing robot needs::

    score = probability x suction x opening x compactness x steadiness (x FILE_POSE_BONUS)

* probability: trimesh's quasi-static probability of landing on that facet.
* suction: ``exp(-d / (size / 4))`` for a reachable flat suction spot at xy distance ``d``
  from the centre of mass, :data:`NO_SPOT_FACTOR` without one (see
  :func:`objectlib.suction_spot.flat_spot`): a
  robot that cannot pick the object cannot pack it, so any pickable pose wins (an espresso
  cup whose floor is as narrow as the suction cup rests upside down, on its flat bottom).
* opening: ``exp(-trapped / TRAPPED_SCALE)`` with ``trapped`` the cavity volume under the
  object that its own convex hull closes off from below (between the hull's and the
  object's bottom surfaces), as a fraction of the bounding box: a bowl, mug or cup upside
  down traps its whole inside, so it keeps its opening up.
* compactness: ``(V_min / V) ** COMPACT_POWER`` with ``V`` the volume under the top surface
  (the space the object takes from a top-down packer) and ``V_min`` the smallest over the
  candidate poses: a can stands (lying, the space beside its round side is lost), an open
  vessel is not laid on its side.
* steadiness: ``min(1, rise / STEADY_RISE)`` (at least 0.01), with ``rise`` how much the
  centre of mass must climb to tilt the object by :data:`TILT_ANGLE` in its easiest
  direction (:func:`tilt_rise`): a pose that rolls away at a nudge is a poor place to put it.
  A pose whose centre of mass does not rise when tilted (``rise <= 0``: at best a neutral
  rest, as of a ball or a lying can, whose faceted hull may give a hair below 0) scores
  :data:`UNSTABLE_FACTOR`: any pose that rises wins over it (a YCB peach has a flat spot only
  on a side it rolls off).

The file's own orientation gets :data:`FILE_POSE_BONUS` when it is a stable pose (authored
poses are kept unless another is clearly better). Poses that do not fit the container are
skipped; a new pose is turned about z so its footprint rectangle is axis-aligned. An object
whose chosen pose rises less than :data:`ROLL_RISE` rolls (a ball, most fruit, a can on its
side): the packer is told through :attr:`Pose.rolls`.

This module holds the scoring, the steadiness test (:func:`tilt_rise`) and
:func:`choose_pose`; the candidate poses come from :mod:`objectlib.stable_poses`, the top
height grid and the flat suction spot search from :mod:`objectlib.suction_spot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from objectlib.stable_poses import normalized, upright_rotations
from objectlib.suction_spot import TopGrid, flat_spot, top_grid, top_heights
from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh

NO_SPOT_FACTOR = 1e-6
"""Score factor of a pose without a reachable flat suction spot (see the module docstring)."""

FILE_POSE_BONUS = 2.0
"""Score factor of the file's own orientation when it is stable."""

TRAPPED_SCALE = 0.05
"""Trapped cavity fraction of the bounding box that divides a pose's score by e (YCB: a
soup can standing on its recessed bottom traps 0.03, the small cup upside down 0.39, the bowl
upside down 0.49)."""

COMPACT_POWER = 4.0
"""Exponent of the compactness factor (a pose with 20 % more volume under its top scores
about half)."""

TILT_ANGLE = math.radians(10.0)
"""Tilt [rad] of the steadiness test (see :func:`tilt_rise`)."""

UNSTABLE_FACTOR = 1e-9
"""Steadiness of a pose that does not rest (see the module docstring)."""

STEADY_RISE = 0.002
"""Rise [m] of the centre of mass under :data:`TILT_ANGLE` from which a pose counts as fully
steady (YCB: the soup can standing rises 4.1 mm, boxes lying flat 5-13 mm, balls < 0.5 mm)."""

ROLL_RISE = 0.0005
"""An object whose chosen pose rises less than this [m] under :data:`TILT_ANGLE` rolls."""

_TILT_DIRECTIONS = 16


@dataclass(frozen=True)
class Pose:
    """A chosen resting pose.

    Attributes:
        transform: ``float64[4, 4]`` input frame -> object frame (upright, xy centred, z >= 0).
        mesh: the mesh in the object frame.
        suction_point: ``float64[3]`` suction contact in the object frame [m].
        approach: ``float64[3]`` unit approach direction (down into the object).
        tilt_rise: rise [m] of the centre of mass when tilted by :data:`TILT_ANGLE` in
            the easiest direction (see :func:`tilt_rise`).
        warnings: notes (no flat suction spot, the object rolls).
    """

    transform: np.ndarray
    mesh: TriangleMesh
    suction_point: np.ndarray
    approach: np.ndarray
    tilt_rise: float
    warnings: tuple[str, ...] = ()

    @property
    def rolls(self) -> bool:
        """True if the pose rises less than :data:`ROLL_RISE` when tilted (round objects)."""
        return self.tilt_rise < ROLL_RISE


@dataclass(frozen=True)
class _Candidate:
    """One stable pose, measured."""

    transform: np.ndarray
    mesh: TriangleMesh
    probability: float
    from_file: bool
    spot: tuple[np.ndarray, float] | None
    volume_under_top: float
    trapped: float
    tilt_rise: float


def _trapped(mesh: TriangleMesh, grid: TopGrid) -> float:
    """Cavity volume under the mesh closed off by its convex hull, over the bounding box."""
    from objectlib.hulls import convex_hull

    hull = convex_hull(mesh.vertices)
    if hull is None:
        return 0.0
    _, hull_bottom = grid.heights_of(hull)
    both = np.isfinite(grid.bottom) & np.isfinite(hull_bottom)
    gap = np.clip(grid.bottom[both] - hull_bottom[both], 0.0, None)
    return float(gap.sum()) * grid.step**2 / float(np.prod(np.maximum(mesh.extents, 1e-9)))


def tilt_rise(mesh: TriangleMesh, angle: float = TILT_ANGLE) -> float:
    """Smallest rise [m] of the centre of mass when the resting mesh is tilted by ``angle``.

    The mesh is turned by ``angle`` [rad] about horizontal axes in :data:`_TILT_DIRECTIONS`
    directions and set back on the floor (its lowest hull point at the floor again); the
    rise is how much higher its centre of mass then is. A box lying flat rises several
    millimetres (it falls back), a ball or a can on its side does not rise at all (it rolls).
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        points = mesh.vertices[ConvexHull(mesh.vertices).vertices] - mesh.centroid
    except (QhullError, ValueError):
        return 0.0
    rest = -float(points[:, 2].min())
    c, s = math.cos(angle), math.sin(angle)
    rises = []
    for phi in np.linspace(0.0, 2.0 * math.pi, _TILT_DIRECTIONS, endpoint=False):
        ax, ay = math.cos(phi), math.sin(phi)
        # z row of the rotation by `angle` about the horizontal axis (ax, ay, 0)
        z_row = np.array([-ay * s, ax * s, c])
        rises.append(-float((points @ z_row).min()) - rest)
    return min(rises)


def _fits(mesh: TriangleMesh, container: ContainerSpec) -> bool:
    ext = mesh.extents
    cells = sorted(math.ceil(e / container.cell_xy - 1e-6) for e in ext[:2])
    room = sorted((container.nx, container.ny))
    return ext[2] <= container.height + 1e-9 and cells[0] <= room[0] and cells[1] <= room[1]


def _measure(mesh: TriangleMesh, rotation: np.ndarray, probability: float, from_file: bool,
             radius: float, tool_radius: float) -> _Candidate:
    posed, transform = normalized(mesh, rotation)
    grid = top_grid(posed, radius)
    under_top = float(np.where(np.isfinite(grid.top), grid.top, 0.0).sum()) * grid.step**2
    return _Candidate(transform, posed, probability, from_file,
                      flat_spot(posed, grid, radius, tool_radius), under_top,
                      _trapped(posed, grid), tilt_rise(posed))


def _score(c: _Candidate, least_under_top: float) -> float:
    size = max(float(c.mesh.extents[:2].min()), 1e-6)
    suction = math.exp(-c.spot[1] / (0.25 * size)) if c.spot else NO_SPOT_FACTOR
    opening = math.exp(-c.trapped / TRAPPED_SCALE)
    compact = (least_under_top / max(c.volume_under_top, 1e-12)) ** COMPACT_POWER
    steady = min(1.0, max(0.01, c.tilt_rise / STEADY_RISE)) if c.tilt_rise > 0 \
        else UNSTABLE_FACTOR
    bonus = FILE_POSE_BONUS if c.from_file else 1.0
    return c.probability * suction * opening * compact * steady * bonus


def choose_pose(mesh: TriangleMesh, container: ContainerSpec, upright: object,
                radius: float, tool_radius: float, what: str) -> Pose:
    """Picks the resting pose and suction point (see the module docstring).

    Args:
        mesh: closed mesh in the input (file, scaled to m) frame.
        container: the container the object must fit.
        upright: ``'as_is'``, a ``float[3, 3]`` rotation, or ``None`` to choose a stable pose.
        radius: suction disc radius [m].
        tool_radius: suction cup radius [m] that must find room above the spot.
        what: object label for messages.

    Raises:
        InvalidInputError: the object fits the container in no stable pose.
    """
    measured = [_measure(mesh, rotation, prob, from_file, radius, tool_radius)
                for rotation, prob, from_file in upright_rotations(mesh, upright)]
    fitting = [c for c in measured if upright is not None or _fits(c.mesh, container)]
    if not fitting:
        e = min((c.mesh.extents for c in measured), key=lambda x: float(np.prod(x)))
        raise InvalidInputError(
            f"{what}: does not fit the {container.width:g} x {container.depth:g} x "
            f"{container.height:g} m container in any stable pose "
            f"(most compact: {e[0]:.3f} x {e[1]:.3f} x {e[2]:.3f} m)"
        )
    least = min(c.volume_under_top for c in fitting)
    best = max(fitting, key=lambda c: _score(c, least))
    notes = []
    if best.spot is None:
        com = best.mesh.centroid
        top = top_heights(best.mesh, com[None, :2])[0]
        point = np.array([com[0], com[1], top if np.isfinite(top) else best.mesh.extents[2]])
        notes.append(f"{what}: no reachable flat {radius * 1000:.0f} mm suction spot on top; "
                     "suction point is the top above the centre of mass")
    else:
        point = best.spot[0]
    pose = Pose(best.transform, best.mesh, point, np.array([0.0, 0.0, -1.0]), best.tilt_rise)
    if pose.rolls:
        notes.append(f"{what}: rolls (its centre of mass rises only "
                     f"{best.tilt_rise * 1000:.2f} mm when tilted by "
                     f"{math.degrees(TILT_ANGLE):.0f} deg)")
    return replace(pose, warnings=tuple(notes))
