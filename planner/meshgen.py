"""Pure-numpy triangle meshes and the prism generators for closed, outward-oriented solids.

Holds :class:`TriangleMesh` (the validated mesh record and its volume, centroid, bounds and
transforms), :func:`rotation_z` and the prism generators :func:`extrude`, :func:`box` and
:func:`regular_polygon`. Solids of revolution (revolve, cylinder, spheroid) are in
:mod:`planner.revolution`, the polygon helpers (area, triangulation) in :mod:`planner.polygons`.

Every generator returns a watertight mesh that sits upright with its lowest point at z = 0
and is centred at x = y = 0 (axis of revolution, or centre of the bounding box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.errors import InvalidInputError
from planner.polygons import clean_polygon, triangulate_polygon

_EPS = 1e-12


@dataclass(frozen=True, eq=False, repr=False)
class TriangleMesh:
    """A triangle mesh with read-only arrays.

    Attributes:
        vertices: ``float64[N, 3]`` vertex positions in [m].
        faces: ``int64[M, 3]`` vertex indices, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        try:
            vertices = np.array(self.vertices, dtype=np.float64, copy=True)
            faces = np.array(self.faces, copy=True)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"mesh arrays are not numeric: {exc}") from None
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise InvalidInputError(f"mesh vertices must have shape (N, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise InvalidInputError(f"mesh faces must have shape (M, 3), got {faces.shape}")
        if len(vertices) == 0 or len(faces) == 0:
            raise InvalidInputError(
                f"mesh is empty ({len(vertices)} vertices, {len(faces)} faces)"
            )
        if not np.isfinite(vertices).all():
            bad = int(np.flatnonzero(~np.isfinite(vertices).all(axis=1))[0])
            raise InvalidInputError(f"mesh vertex {bad} is not finite: {vertices[bad].tolist()}")
        if faces.dtype.kind not in "iu":
            raise InvalidInputError(f"mesh faces must be integers, got dtype {faces.dtype}")
        faces = faces.astype(np.int64)
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise InvalidInputError(
                f"mesh face indices must lie in [0, {len(vertices) - 1}], "
                f"got range [{faces.min()}, {faces.max()}]"
            )
        vertices.setflags(write=False)
        faces.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)

    def __repr__(self) -> str:
        return f"TriangleMesh({len(self.vertices)} vertices, {len(self.faces)} faces)"

    @cached_property
    def _tetra(self) -> tuple[np.ndarray, np.ndarray]:
        """Signed volumes [m^3] and centroids [m] of the tetrahedra (origin, face)."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        signed = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        return signed, (a + b + c) / 4.0

    @property
    def volume(self) -> float:
        """Enclosed volume in [m^3] (absolute value of the signed tetrahedron sum)."""
        return abs(float(self._tetra[0].sum()))

    @property
    def centroid(self) -> np.ndarray:
        """Volumetric centre of mass ``float64[3]`` in [m] (uniform density).

        Falls back to the mean vertex for meshes that enclose no volume.
        """
        signed, centres = self._tetra
        total = signed.sum()
        if abs(total) <= _EPS * max(1.0, float(np.abs(signed).sum())):
            return self.vertices.mean(axis=0)
        return (signed[:, None] * centres).sum(axis=0) / total

    @property
    def bounds(self) -> np.ndarray:
        """``float64[2, 3]``: minimum and maximum corner of the bounding box in [m]."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def extents(self) -> np.ndarray:
        """``float64[3]``: size of the axis-aligned bounding box in [m]."""
        lo, hi = self.bounds
        return hi - lo

    def is_watertight(self) -> bool:
        """True if every edge is shared by exactly two faces with opposite directions."""
        f = self.faces
        if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
            return False
        n = np.int64(len(self.vertices))
        tails = f.reshape(-1)
        heads = np.roll(f, -1, axis=1).reshape(-1)
        directed = tails * n + heads
        if len(np.unique(directed)) != len(directed):
            return False  # an edge used twice in one direction: inconsistent or non-manifold
        return bool(np.isin(heads * n + tails, directed).all())

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> TriangleMesh:
        """Returns the mesh with vertices ``rotation @ v + translation``.

        Args:
            rotation: ``float[3, 3]`` rotation (or any invertible linear map).
            translation: ``float[3]`` translation in [m].
        """
        rot = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        if rot.shape != (3, 3) or t.shape != (3,):
            raise InvalidInputError(
                f"transform needs a (3, 3) rotation and a (3,) translation, "
                f"got {rot.shape} and {t.shape}"
            )
        det = float(np.linalg.det(rot)) if np.isfinite(rot).all() else float("nan")
        if not math.isfinite(det) or abs(det) < _EPS:
            raise InvalidInputError(f"transform matrix is singular or not finite: {rot.tolist()}")
        faces = self.faces if det > 0 else self.faces[:, ::-1]
        return TriangleMesh(self.vertices @ rot.T + t, faces)

    def translated(self, translation: np.ndarray) -> TriangleMesh:
        """Returns the mesh moved by ``translation`` (``float[3]`` in [m])."""
        return self.transformed(np.eye(3), translation)


def rotation_z(yaw: float) -> np.ndarray:
    """Rotation matrix ``float64[3, 3]`` about z by ``yaw`` in [rad]."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def positive_length(value: float, what: str) -> float:
    """``value`` as a float; a one-line error naming ``what`` unless it is a positive,
    finite number of metres."""
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InvalidInputError(f"{what} must be a positive number of metres, got {value!r}")
    return float(value)


# ----------------------------------------------------------------------------- generators


def extrude(polygon_xy: np.ndarray, height: float, center: bool = True) -> TriangleMesh:
    """Prism from a simple (possibly non-convex) polygon, from z = 0 to z = ``height``.

    Args:
        polygon_xy: ``float[n, 2]`` simple polygon in [m], either orientation.
        height: prism height in [m].
        center: move the polygon's bounding box centre to x = y = 0.
    """
    h = positive_length(height, "extrusion height")
    p = clean_polygon(polygon_xy)
    if center:
        p = p - (p.min(axis=0) + p.max(axis=0)) / 2.0
    n = len(p)
    caps = triangulate_polygon(p)
    vertices = np.concatenate([np.c_[p, np.zeros(n)], np.c_[p, np.full(n, h)]])
    i = np.arange(n)
    j = (i + 1) % n
    sides = np.concatenate([np.c_[i, j, j + n], np.c_[i, j + n, i + n]])
    faces = np.concatenate([caps[:, ::-1], caps + n, sides])
    return TriangleMesh(vertices, faces)


def box(width: float, depth: float, height: float, chamfer: float = 0.0) -> TriangleMesh:
    """Axis-aligned box, optionally with its four vertical edges chamfered.

    Args:
        width: size along x in [m].
        depth: size along y in [m].
        height: size along z in [m].
        chamfer: leg length of the 45-degree chamfer on the vertical edges in [m] (0: none).
    """
    w, d = positive_length(width, "box width") / 2.0, positive_length(depth, "box depth") / 2.0
    if not math.isfinite(chamfer) or chamfer < 0 or chamfer >= min(w, d):
        raise InvalidInputError(
            f"box chamfer must be in [0, {min(w, d):.4f}) m for this box, got {chamfer!r}"
        )
    if chamfer == 0:
        corners = [(-w, -d), (w, -d), (w, d), (-w, d)]
    else:
        c = chamfer
        corners = [(-w + c, -d), (w - c, -d), (w, -d + c), (w, d - c),
                   (w - c, d), (-w + c, d), (-w, d - c), (-w, -d + c)]
    return extrude(np.asarray(corners), height, center=False)


def regular_polygon(radius: float, sides: int, phase: float = 0.0) -> np.ndarray:
    """Vertices ``float64[sides, 2]`` of a regular polygon with circumradius in [m]."""
    if sides < 3:
        raise InvalidInputError(f"a regular polygon needs at least 3 sides, got {sides}")
    angles = phase + 2.0 * math.pi * np.arange(sides) / sides
    return positive_length(radius, "polygon radius") * np.c_[np.cos(angles), np.sin(angles)]
