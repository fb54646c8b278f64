"""Feasible placements: lowest collision-free height, containment and stability.

For one object orientation and a container heightmap, every grid position ``(ix, iy)`` of
the object's footprint corner is evaluated at once (paper Sec. III-B, Alg. 1 and 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.heightmaps import validate_heightmap
from planner.hull import hull_margin
from planner.shapes import OrientedShape

_HEIGHT_EPS = 1e-6  # [m] slack on the containment test against float round-off
_N_DIRECTIONS = 64  # sampled directions of the support polygon bounds

__all__ = [
    "FeasibilityMap",
    "StabilityParams",
    "apply_placement",
    "bottom_layer_mask",
    "feasibility_map",
    "placement_heights",
    "positions_shape",
    "stability",
    "support_cells",
    "validate_heightmap",
]


@dataclass(frozen=True)
class StabilityParams:
    """Parameters of the support-polygon stability test.

    A footprint cell is a contact (a supporting cell) when the object's bottom there lies in
    the object's bottom layers (at most ``bottom_layer`` above its lowest point) and the gap
    between that bottom and the surface below is at most ``support_tolerance``. Both are
    compared in whole z voxels (``round(value / cell_z)``), so heights on the 2 mm grid
    compare exactly whatever float round-off their sums carry.

    Attributes:
        support_tolerance: largest gap between the object's bottom and the surface below of
            a contact in [m] (default 5 z voxels, as the public SDF-Pack code does).
        bottom_layer: only footprint cells whose bottom lies at most this far above the
            object's lowest point can be contacts, in [m] (default 5 z voxels: the public
            code's bottom layers). A ball, bowl or cup resting on its flank or rim with its
            base over a void is thus unsupported. None lets every footprint cell support.
        margin_cells: the centre of mass must lie at least this far inside the convex hull
            of the supporting cell centres, in [cells].
        required: when False every collision-free, contained placement counts as stable.
    """

    support_tolerance: float = 0.01
    bottom_layer: float | None = 0.01
    margin_cells: float = 0.5
    required: bool = True

    def __post_init__(self) -> None:
        for name in ("support_tolerance", "bottom_layer"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise InvalidInputError(f"{name} must be a non-negative length in m, got {value}")


@dataclass(frozen=True)
class FeasibilityMap:
    """Feasibility of every footprint position for one object orientation.

    Attributes:
        z: ``float64[X', Y']`` lowest collision-free height of the object's bottom in [m].
        contained: ``bool[X', Y']`` the object stays below the container top.
        stable: ``bool[X', Y']`` the centre of mass is over the support polygon.
        feasible: ``bool[X', Y']`` contained and stable.
        windows: ``float32[X', Y', W, D]`` view of the heightmap under each footprint.
        support: ``bool[X', Y', W, D]`` contacts: bottom-layer cells resting on what is
            below (see :class:`StabilityParams`).
    """

    z: np.ndarray
    contained: np.ndarray
    stable: np.ndarray
    feasible: np.ndarray
    windows: np.ndarray
    support: np.ndarray

    @property
    def any_feasible(self) -> bool:
        """Whether at least one position is feasible."""
        return bool(self.feasible.any())


def positions_shape(container: ContainerSpec, oriented: OrientedShape) -> tuple[int, int]:
    """Number of footprint corner positions ``(X', Y')``; zero when the footprint is too big."""
    w, d = oriented.footprint
    return (max(0, container.nx - w + 1), max(0, container.ny - d + 1))


def placement_heights(windows: np.ndarray, oriented: OrientedShape) -> np.ndarray:
    """Lowest collision-free bottom height per position (paper Eq. 3), in [m].

    Args:
        windows: ``[X', Y', W, D]`` heightmap windows under the footprint.
        oriented: the object orientation (its bottom heightmap is +inf off the footprint).
    """
    gaps = windows - oriented.bottom  # -inf where the object does not cover a cell
    return np.maximum(gaps.max(axis=(2, 3)), 0.0).astype(np.float64)


_SOFTMAX_SHARPNESS = 20.0  # [1/cells] of the log-sum-exp bound on the hull's support function
_MAX_EXPONENT = 600.0  # keeps every log-sum-exp weight above float64 underflow


@cache
def _directions() -> np.ndarray:
    angles = np.linspace(0.0, 2 * np.pi, _N_DIRECTIONS, endpoint=False)
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


def _centres(oriented: OrientedShape, cell: float) -> np.ndarray:
    """Footprint cell centres relative to the centre of mass, ``[W*D, 2]`` in [cells]."""
    w, d = oriented.footprint
    cx = (np.arange(w) + 0.5)[:, None] - oriented.com_xy[0] / cell
    cy = (np.arange(d) + 0.5)[None, :] - oriented.com_xy[1] / cell
    cx, cy = np.broadcast_arrays(cx, cy)
    return np.stack([cx.ravel(), cy.ravel()], axis=1)


def _row_extremes(support: np.ndarray, centres: np.ndarray) -> list[np.ndarray]:
    """Per position, the first and last supported cell of every footprint row [cells].

    The convex hull of a set of grid cells is the hull of these extremes.
    """
    n, w, d = support.shape
    has = support.any(axis=2)
    first = support.argmax(axis=2)
    last = d - 1 - support[:, :, ::-1].argmax(axis=2)
    grid = centres.reshape(w, d, 2)
    rows = np.arange(w)
    result = []
    for k in range(n):
        r = rows[has[k]]
        result.append(np.concatenate([grid[r, first[k, r]], grid[r, last[k, r]]]))
    return result


def stability(
    support: np.ndarray, candidates: np.ndarray, oriented: OrientedShape, cell: float, margin: float
) -> np.ndarray:
    """Support-polygon test (paper Alg. 2) for every position.

    A position is stable when the centre of mass projected on the floor lies at least
    ``margin`` cells inside the convex hull of the centres of the supporting cells. Most
    positions are decided at once from bounds on the hull's support function
    ``h(n) = max_p (p - com) . n`` on 64 directions: a log-sum-exp (one matrix product)
    bounds ``h`` from above and below, and between sampled directions ``h`` drops by at most
    ``R * 2 sin(pi / 128)`` for points within ``R`` of the COM. Positions the bounds leave
    open get the exact convex hull.

    Args:
        support: ``bool[X', Y', W, D]`` supporting cells per position.
        candidates: ``bool[X', Y']`` positions worth testing (the others come out False).
        oriented: the object orientation (for its centre of mass).
        cell: grid cell size in [m].
        margin: required distance of the COM inside the support polygon in [cells].
    """
    stable = np.zeros(candidates.shape, dtype=bool)
    idx = np.flatnonzero(candidates)
    if idx.size == 0:
        return stable
    centres = _centres(oriented, cell)  # [M, 2]
    projections = centres @ _directions().T  # [M, dirs]
    flat_support = support.reshape(-1, centres.shape[0])[idx]  # [N, M]
    count = flat_support.sum(axis=1)
    peak = projections.max(axis=0)
    spread = float((peak - projections.min(axis=0)).max())
    sharpness = min(_SOFTMAX_SHARPNESS, _MAX_EXPONENT / max(spread, 1e-9))
    weights = np.exp(sharpness * (projections - peak))  # [M, dirs], in (0, 1]
    sums = flat_support.astype(np.float64) @ weights  # [N, dirs], > 0 where supported
    with np.errstate(divide="ignore"):
        upper = peak + np.log(sums) / sharpness  # >= sampled h; -inf without support
    lower = upper - (np.log(np.maximum(count, 1)) / sharpness)[:, None]  # <= sampled h
    radius = np.where(flat_support, np.hypot(centres[:, 0], centres[:, 1]), 0.0).max(axis=1)
    slack = radius * 2 * np.sin(np.pi / (2 * _N_DIRECTIONS))
    threshold = margin - 1e-9
    accepted = (count > 0) & (lower.min(axis=1) - slack >= threshold)
    rejected = (count == 0) | (upper.min(axis=1) < threshold)
    undecided = np.flatnonzero(~accepted & ~rejected)
    if undecided.size:
        w, d = oriented.footprint
        extremes = _row_extremes(flat_support[undecided].reshape(-1, w, d), centres)
        accepted[undecided] = [hull_margin(points) >= threshold for points in extremes]
    stable.reshape(-1)[idx] = accepted
    return stable


def whole_voxels(length: float, cell_z: float) -> int:
    """A length in [m] as a whole number of z voxels."""
    return round(length / cell_z)


def bottom_layer_mask(oriented: OrientedShape, cell_z: float, layer: float | None) -> np.ndarray:
    """``bool[W, D]``: footprint cells whose bottom is within ``layer`` [m] of the lowest point.

    Compared in whole z voxels; ``layer=None`` gives the whole footprint.
    """
    mask = oriented.mask
    if layer is None:
        return mask
    offset = np.rint((oriented.bottom - oriented.bottom[mask].min()) / cell_z)  # inf off it
    return mask & (offset <= whole_voxels(layer, cell_z))


def support_cells(
    gap: np.ndarray, oriented: OrientedShape, cell_z: float, params: StabilityParams
) -> np.ndarray:
    """Contacts per position: bottom-layer cells whose gap to the surface below is small.

    Args:
        gap: ``[X', Y', W, D]`` gap between the object's bottom and the heightmap in [m]
            (``+inf`` off the footprint).
        oriented: the object orientation.
        cell_z: z voxel size in [m].
        params: the tolerances (compared in whole z voxels).
    """
    close = np.rint(gap / cell_z) <= whole_voxels(params.support_tolerance, cell_z)
    return close & bottom_layer_mask(oriented, cell_z, params.bottom_layer)


def feasibility_map(
    heightmap: np.ndarray,
    container: ContainerSpec,
    oriented: OrientedShape,
    params: StabilityParams | None = None,
) -> FeasibilityMap | None:
    """Evaluates every position of one object orientation (paper Alg. 1).

    Args:
        heightmap: validated container heightmap ``float32[nx, ny]`` in [m].
        container: the container.
        oriented: the object orientation.
        params: stability test parameters.

    Returns:
        The feasibility map, or None when the footprint does not fit the container floor.
    """
    params = params or StabilityParams()
    if 0 in positions_shape(container, oriented):
        return None
    windows = sliding_window_view(heightmap, oriented.footprint)  # [X', Y', W, D]
    z = placement_heights(windows, oriented)
    contained = z + oriented.height <= container.height + _HEIGHT_EPS
    gap = (z[:, :, None, None] + oriented.bottom) - windows  # +inf off the footprint
    support = support_cells(gap, oriented, container.cell_z, params)
    if params.required:
        stable = stability(support, contained, oriented, container.cell_xy, params.margin_cells)
    else:
        stable = contained.copy()
    return FeasibilityMap(
        z=z,
        contained=contained,
        stable=stable,
        feasible=contained & stable,
        windows=windows,
        support=support,
    )


def apply_placement(
    heightmap: np.ndarray, oriented: OrientedShape, ix: int, iy: int, z: float
) -> np.ndarray:
    """Returns the heightmap after placing the object exactly (a new array).

    Raises:
        InvalidInputError: the footprint leaves the container grid.
    """
    w, d = oriented.footprint
    nx, ny = heightmap.shape
    if ix < 0 or iy < 0 or ix + w > nx or iy + d > ny:
        raise InvalidInputError(
            f"placement at cell ({ix}, {iy}) with footprint {w}x{d} leaves the {nx}x{ny} grid"
        )
    result = np.array(heightmap, dtype=np.float32, copy=True)
    region = result[ix : ix + w, iy : iy + d]
    np.maximum(region, np.where(oriented.mask, z + oriented.top, 0.0), out=region)
    return result
