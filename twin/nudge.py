"""Sub-cell nudge: centre a planned placement in the free space the depth frame shows.

The planner places objects on a 1 cm grid with conservative footprints, so a placement next
to a wall or a taller neighbour may leave anything from 0 to 1 cm of gap. A robot placing
with millimetre errors scrapes the neighbour when the gap is ~0. Rather than inflating every
footprint (which costs a whole cell whenever an object is within the inflation of a whole
number of cells), the twin measures the gaps between the object's footprint (a 0.5 mm
raster of its hulls) and the depth frame's own points and shifts the placement by up to
half a cell so that it keeps a target gap to every wall and to every scene point above the
object's underside. Only points the camera saw count: what hides in a shadow is left to the
planner's conservative heightmap and to rehearsal. Pure numpy and scipy: it works on a real
camera's frames as on the simulated ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import distance_transform_edt

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh, rotation_z
from planner.placement import Placement
from planner.rasterize import cell_heights


@dataclass(frozen=True)
class NudgeParams:
    """How far and what for a placement is nudged.

    Attributes:
        enabled: nudge at all (False: execute the planner's grid poses as they are).
        cell: raster cell [m] of the object footprints gaps are measured against (coarser
            for objects over ``max_cells`` cells across).
        max_cells: raster cells along an object's longer side at most.
        step: spacing [m] of the shifts tried along x and y.
        max_shift: largest shift along x or y [m].
        target_gap: gap [m] to walls and scene points worth shifting for; beyond it the
            smallest shift wins.
        min_gap: a pose whose best gap is below this [m] has no room (negative: overlaps).
        support_band: scene points at most this far above the object's underside [m] are
            what it rests on, not obstacles.
        level_step: the object's underside is split into height levels this thick [m]; a
            level keeps clear of the scene points above it (a bowl's rim may overhang a low
            box).
        scan_margin: the planner's scan heightmap ignores edges reaching less than this [m]
            into a cell (``planner.scan.heightmap_from_depth``'s ``cell_margin``): a settled
            object a few millimetres off the grid then does not claim a whole extra row of
            cells, and the nudge, which sees every point, keeps the gap to it. At most
            ``max_shift``; 0 when the nudge is off.
    """

    enabled: bool = True
    cell: float = 0.0005
    max_cells: int = 320
    step: float = 0.001
    max_shift: float = 0.005
    target_gap: float = 0.002
    min_gap: float = 0.0
    support_band: float = 0.002
    level_step: float = 0.01
    scan_margin: float = 0.0025

    def __post_init__(self) -> None:
        for name in ("cell", "step", "max_shift", "target_gap", "support_band", "level_step",
                     "scan_margin"):
            value = getattr(self, name)
            positive = name in ("cell", "step", "level_step")
            if not (math.isfinite(value) and value >= 0) or (positive and value == 0):
                kind = "a positive" if positive else "a non-negative"
                raise InvalidInputError(f"nudge {name} must be {kind} number of metres, got "
                                        f"{value!r}")
        if not isinstance(self.max_cells, int) or self.max_cells < 8:
            raise InvalidInputError(f"nudge max_cells must be an integer >= 8, got "
                                    f"{self.max_cells!r}")
        if self.scan_margin > self.max_shift:
            raise InvalidInputError(f"nudge scan_margin {self.scan_margin} must not exceed "
                                    f"max_shift {self.max_shift}: the nudge could not clear "
                                    f"what the scan leaves out")
        if not math.isfinite(self.min_gap) or self.min_gap > self.target_gap:
            raise InvalidInputError(f"nudge min_gap {self.min_gap} must not exceed "
                                    f"target_gap {self.target_gap}")

    @property
    def cell_margin(self) -> float:
        """The scan heightmap's cell margin [m]: ``scan_margin`` when nudging, else 0."""
        return self.scan_margin if self.enabled else 0.0

    @property
    def reach(self) -> float:
        """How far [m] from a footprint scene points can matter."""
        return self.max_shift + self.target_gap


@dataclass(frozen=True)
class Footprint:
    """An object's footprint at one yaw, ready for gap queries.

    Attributes:
        underside: ``float[nx, ny]`` height [m] of the object's underside above its lowest
            point per raster cell, ``+inf`` where the object is not.
        lo: smallest x and y [m] of the object relative to its origin (turned frame): the
            raster's corner.
        hi: largest x and y [m].
        cell: raster cell [m].
        pad: cells of margin around the raster in ``fields``.
        levels: ``int[L]`` underside levels present (in ``level_step`` units), ascending.
        fields: ``float32[L, nx + 2 pad, ny + 2 pad]`` distance [m] from each padded cell's
            centre to the nearest cell centre of the footprint up to that level.
    """

    underside: np.ndarray
    lo: tuple[float, float]
    hi: tuple[float, float]
    cell: float
    pad: int
    levels: np.ndarray
    fields: np.ndarray


@dataclass(frozen=True)
class Nudge:
    """Outcome of :func:`nudge`: the shift and the gaps it buys.

    Attributes:
        shift: xy shift of the placement [m].
        gap: gap to walls and scene points after the shift (lower bound) [m].
        gap_before: the same without a shift [m].
        lift: the shifted object rests this much higher [m] (scene within the support band).
    """

    shift: tuple[float, float]
    gap: float
    gap_before: float
    lift: float

    def to_dict(self) -> dict:
        """JSON-ready record."""
        return {"shift": list(self.shift), "gap": self.gap, "gap_before": self.gap_before,
                "lift": self.lift}


def footprint(hulls: tuple[TriangleMesh, ...], turn: float | np.ndarray,
              params: NudgeParams) -> Footprint:
    """Footprint of the union of ``hulls`` (object frame) turned by ``turn``: a yaw [rad]
    about z, or a ``float[3, 3]`` rotation (a resting pose turned about z,
    :attr:`planner.placement.Placement.rotation`)."""
    if not hulls:
        raise InvalidInputError("an object without hulls has no footprint")
    rot = np.asarray(turn, dtype=np.float64) if np.ndim(turn) == 2 else rotation_z(float(turn))
    vertices = [np.asarray(h.vertices, dtype=np.float64) @ rot.T for h in hulls]
    faces, offset = [], 0
    for h, v in zip(hulls, vertices, strict=True):
        faces.append(np.asarray(h.faces) + offset)
        offset += len(v)
    v = np.concatenate(vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    cell = max(params.cell, float((hi - lo)[:2].max()) / params.max_cells)
    size = tuple(max(1, math.ceil((hi[k] - lo[k]) / cell - 1e-9)) for k in (0, 1))
    _, bottom = cell_heights(v - lo, np.concatenate(faces), size, cell, supersample=1)
    pad = math.ceil((params.reach + 2 * cell) / cell) + 1
    covered = np.isfinite(bottom)
    rank = np.where(covered, np.floor(bottom / params.level_step), np.inf)
    levels = np.unique(rank[covered]).astype(np.int64)
    fields = np.empty((len(levels), size[0] + 2 * pad, size[1] + 2 * pad), dtype=np.float32)
    for k, level in enumerate(levels):
        region = np.zeros(fields.shape[1:], dtype=bool)
        region[pad:pad + size[0], pad:pad + size[1]] = rank <= level
        fields[k] = distance_transform_edt(~region) * cell
    return Footprint(underside=bottom,
                     lo=(float(lo[0]), float(lo[1])), hi=(float(hi[0]), float(hi[1])),
                     cell=cell, pad=pad, levels=levels, fields=fields)


def nudge(points: np.ndarray, container: ContainerSpec, print_: Footprint,
          origin_xy: tuple[float, float], bottom_z: float, params: NudgeParams) -> Nudge:
    """The shift (on a ``step`` lattice, at most ``max_shift`` along x and y) that gives the
    placement the largest gap up to ``target_gap``; among equal gaps the smallest shift.

    A scene point blocks the parts of the object whose underside lies below it (minus the
    support band); walls block everything. Gaps are lower bounds: the footprint raster and
    the point's own raster cell each cost half a cell diagonal.

    Args:
        points: ``float[N, 3]`` scene points in the container frame [m] (a depth frame's).
        container: the container (its walls).
        print_: the object's footprint at the placement's yaw.
        origin_xy: planned object origin in the container frame [m].
        bottom_z: planned height of the object's lowest point [m].
        params: nudge settings.
    """
    cell, pad = print_.cell, print_.pad
    reach = round(params.max_shift / params.step)
    lattice = np.arange(-reach, reach + 1) * params.step
    sx, sy = (a.ravel() for a in np.meshgrid(lattice, lattice, indexing="ij"))
    ox, oy = float(origin_xy[0]), float(origin_xy[1])
    walls = np.minimum.reduce([ox + print_.lo[0] + sx, container.width - (ox + print_.hi[0] + sx),
                               oy + print_.lo[1] + sy, container.depth - (oy + print_.hi[1] + sy)])
    corner = np.array([ox + print_.lo[0], oy + print_.lo[1]])
    nx, ny = print_.underside.shape
    margin = params.reach + 2 * cell
    near = ((points[:, 0] > corner[0] - margin) & (points[:, 1] > corner[1] - margin)
            & (points[:, 0] < corner[0] + nx * cell + margin)
            & (points[:, 1] < corner[1] + ny * cell + margin))
    scene = points[near]
    # the highest underside level each point blocks; the field of all levels up to it
    blocks = np.ceil((scene[:, 2] - bottom_z - params.support_band) / params.level_step) - 1
    which = np.searchsorted(print_.levels, blocks, side="right") - 1
    obstacle = which >= 0
    gaps = walls.copy()
    if obstacle.any():
        q, k = scene[obstacle], which[obstacle]
        fx = np.floor((q[None, :, 0] - corner[0] - sx[:, None]) / cell).astype(np.int64) + pad
        fy = np.floor((q[None, :, 1] - corner[1] - sy[:, None]) / cell).astype(np.int64) + pad
        shape = print_.fields.shape
        inside = (fx >= 0) & (fy >= 0) & (fx < shape[1]) & (fy < shape[2])
        kk = np.broadcast_to(k[None, :], fx.shape)
        seen = np.where(inside, print_.fields[kk, np.clip(fx, 0, shape[1] - 1),
                                              np.clip(fy, 0, shape[2] - 1)], np.inf)
        gaps = np.minimum(gaps, seen.min(axis=1) - math.sqrt(2.0) * cell)
    zero = int(np.flatnonzero((np.abs(sx) < 1e-12) & (np.abs(sy) < 1e-12))[0])
    worth = np.minimum(gaps, params.target_gap)
    best = int(np.lexsort((-gaps, np.hypot(sx, sy), -worth))[0])
    if worth[best] <= worth[zero] + 1e-12:
        best = zero
    lift = _lift(scene[~obstacle], print_, corner + [sx[best], sy[best]], bottom_z,
                 params.support_band)
    return Nudge(shift=(float(sx[best]), float(sy[best])), gap=float(gaps[best]),
                 gap_before=float(gaps[zero]), lift=lift)


def _lift(support: np.ndarray, print_: Footprint, corner: np.ndarray, bottom_z: float,
          band: float) -> float:
    """How much higher than ``bottom_z`` [m] the object rests on the ``support`` points
    under it (at most ``band``)."""
    fx = np.floor((support[:, 0] - corner[0]) / print_.cell).astype(np.int64)
    fy = np.floor((support[:, 1] - corner[1]) / print_.cell).astype(np.int64)
    nx, ny = print_.underside.shape
    under = (fx >= 0) & (fy >= 0) & (fx < nx) & (fy < ny)
    if not under.any():
        return 0.0
    rest = support[under, 2] - print_.underside[fx[under], fy[under]] - bottom_z
    return float(np.clip(rest.max(), 0.0, band))


class Nudger:
    """Nudges placements among the points of the latest depth frame.

    Footprints are computed once per object name and yaw.
    """

    def __init__(self, container: ContainerSpec, params: NudgeParams | None = None) -> None:
        """A nudger for ``container``."""
        self.params = params or NudgeParams()
        self.container = container
        self._points: np.ndarray | None = None
        self._prints: dict[tuple[str, float], Footprint] = {}

    def observe(self, points: np.ndarray) -> None:
        """The scene points [m] (a depth frame's, container frame) later nudges read."""
        self._points = points

    def points(self) -> np.ndarray:
        """Scene points of the latest frame inside the container [m]."""
        if self._points is None:
            raise InvalidInputError("no depth frame observed yet")
        return self._points

    def apply(self, name: str, hulls: tuple[TriangleMesh, ...],
              placement: Placement) -> tuple[Placement, Nudge]:
        """``placement`` shifted by :func:`nudge`, and the nudge (check ``gap`` against
        ``params.min_gap``)."""
        key = (name, round(placement.yaw, 9), placement.rest)
        if key not in self._prints:
            self._prints[key] = footprint(hulls, placement.rotation, self.params)
        x, y, z = placement.position
        found = nudge(self.points(), self.container, self._prints[key], (x, y), placement.z,
                      self.params)
        dx, dy = found.shift
        moved = replace(placement, position=(x + dx, y + dy, z + found.lift),
                        z=placement.z + found.lift)
        return moved, found
