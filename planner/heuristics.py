"""Placement objectives: SDF-Min (the paper's) and every baseline.

Each heuristic turns the feasibility map of one object orientation into a cost map over
footprint positions (lower is better; infeasible positions are ``+inf``) plus its separate
terms, so a viewer can show why a candidate won. Units follow the public SDF-Pack code:
heights in z voxels, TSDF in xy cells, areas in xy cells squared.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from planner.container import ContainerSpec
from planner.errors import UnknownNameError
from planner.feasibility import FeasibilityMap
from planner.shapes import DEFAULT_YAWS, FULL_TURN_YAWS, ObjectShape, OrientedShape


@dataclass(frozen=True)
class SdfWeights:
    """Weights of the SDF-minimisation heuristic (paper Eq. 1 and 2)."""

    alpha: float = 2.5
    beta: float = 10.0
    gamma: float = 1.0
    delta: float = 80.0


@dataclass(frozen=True)
class ScoringContext:
    """What a heuristic may read besides the object and its feasibility map.

    Attributes:
        container: the container.
        heightmap: container heightmap ``float32[nx, ny]`` in [m].
        tsdf_prefix: ``float64[nx, ny, nz+1]`` prefix sums of the TSDF along z (SDF only).
        rng: random generator (Random only).
        size_balance: add the controllable-order size-balancing term (Eq. 2).
        buffer_index: position of the object in the buffer (First-Fit ordering).
        yaw_index: index of the orientation among the object's yaws (First-Fit ordering).
        weights: SDF weights; ``delta`` also weighs the size term of the baselines.
        turn_cost: added to every position's cost (term ``"turn"``) when the orientation
            lays the object in another resting pose (:attr:`Turning.cost`).
    """

    container: ContainerSpec
    heightmap: np.ndarray
    tsdf_prefix: np.ndarray | None
    rng: np.random.Generator
    size_balance: bool = False
    buffer_index: int = 0
    yaw_index: int = 0
    weights: SdfWeights = field(default_factory=SdfWeights)
    turn_cost: float = 0.0


@dataclass(frozen=True)
class CostMap:
    """Costs of every position of one object orientation.

    Attributes:
        cost: ``float64[X', Y']`` objective to minimise, ``+inf`` where infeasible.
        terms: named ``float64[X', Y']`` parts of the objective (NaN where infeasible).
    """

    cost: np.ndarray
    terms: dict[str, np.ndarray]


HeuristicFn = Callable[[ObjectShape, OrientedShape, FeasibilityMap, ScoringContext], CostMap]


def _finish(fmap: FeasibilityMap, terms: dict[str, np.ndarray]) -> CostMap:
    cost = np.zeros(fmap.z.shape)
    for values in terms.values():
        cost = cost + values
    cost = np.where(fmap.feasible, cost, np.inf)
    return CostMap(
        cost=cost, terms={k: np.where(fmap.feasible, v, np.nan) for k, v in terms.items()}
    )


def size_ratio(shape: ObjectShape, oriented: OrientedShape, container: ContainerSpec) -> float:
    """Size-balancing ratio ``1 - cbrt(V / (X*Y*Z))`` in voxels (paper Eq. 2)."""
    return 1.0 - float(np.cbrt(oriented.voxel_count / np.prod(container.voxel_shape)))


def _bottom_left(fmap: FeasibilityMap, container: ContainerSpec) -> np.ndarray:
    """Tie-break towards the (0, 0) corner, below one z voxel over the whole grid."""
    ix, iy = np.indices(fmap.z.shape)
    return (ix + iy) * (0.5 / (container.nx + container.ny))


def _z_cells(fmap: FeasibilityMap, container: ContainerSpec) -> np.ndarray:
    return fmap.z / container.cell_z


def tsdf_column_sums(
    oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> np.ndarray:
    """Sum of the TSDF over the voxels the object would fill, per feasible position [cells]."""
    assert ctx.tsdf_prefix is not None, "SDF scoring needs the TSDF prefix sums"
    prefix = ctx.tsdf_prefix
    _, ny, nk = prefix.shape
    cz = ctx.container.cell_z
    sums = np.full(fmap.z.shape, np.nan)
    fx, fy = np.nonzero(fmap.feasible)
    if fx.size == 0:
        return sums
    ci, cj = np.nonzero(oriented.mask)
    z = fmap.z[fx, fy][:, None]
    k_lo = np.rint((z + oriented.bottom[ci, cj]) / cz).astype(np.int64)
    k_hi = np.maximum(np.rint((z + oriented.top[ci, cj]) / cz).astype(np.int64), k_lo + 1)
    np.clip(k_lo, 0, nk - 1, out=k_lo)
    np.clip(k_hi, 0, nk - 1, out=k_hi)
    column = ((fx[:, None] + ci) * ny + (fy[:, None] + cj)) * nk
    flat = prefix.reshape(-1)
    sums[fx, fy] = (flat[column + k_hi] - flat[column + k_lo]).sum(axis=1)
    return sums


def sdf_min(
    shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> CostMap:
    """SDF-minimisation (paper Eq. 1, plus Eq. 2's size term in controllable order).

    A term whose weight is zero is left out (and the TSDF is then not read)."""
    weights, container = ctx.weights, ctx.container
    w, d = oriented.footprint
    box_voxels = w * d * max(1, round(oriented.height / container.cell_z))
    terms = {}
    if weights.alpha != 0.0:
        terms["tsdf"] = (weights.alpha / oriented.voxel_count
                         * tsdf_column_sums(oriented, fmap, ctx))
    if weights.beta != 0.0:
        terms["regularity"] = np.full(
            fmap.z.shape, weights.beta * (1.0 - np.cbrt(oriented.voxel_count / box_voxels))
        )
    terms["height"] = weights.gamma * _z_cells(fmap, container)
    if ctx.size_balance and weights.delta != 0.0:
        terms["size_balance"] = np.full(
            fmap.z.shape, weights.delta * size_ratio(shape, oriented, container)
        )
    if ctx.turn_cost != 0.0:
        terms["turn"] = np.full(fmap.z.shape, ctx.turn_cost)
    return _finish(fmap, terms)


def _position(fmap: FeasibilityMap) -> np.ndarray:
    """``i + j`` of every footprint corner position, in [cells]."""
    ix, iy = np.indices(fmap.z.shape)
    return (ix + iy).astype(np.float64)


def dblf(
    shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> CostMap:
    """Deepest-bottom-left-fill as the public SDF-Pack code scores it: ``z + i + j``.

    ``z`` in whole z voxels plus the footprint corner's ``i + j`` in cells, so one cell
    towards the (0, 0) corner weighs as much as one z voxel (2 mm) of depth.
    """
    terms = {
        "height": np.rint(_z_cells(fmap, ctx.container)),
        "bottom_left": _position(fmap),
    }
    if ctx.size_balance:
        terms["size_balance"] = np.full(
            fmap.z.shape, ctx.weights.delta * size_ratio(shape, oriented, ctx.container)
        )
    return _finish(fmap, terms)


def heightmap_min(
    shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> CostMap:
    """Heightmap minimisation as the public SDF-Pack code scores it.

    The sum over the object's bounding-box footprint of ``max(scene, z + object top)`` in
    z voxels (the object's top is 0 where it does not cover a cell, so those cells count
    ``max(scene, z)``), plus the footprint corner's ``i + j`` in cells.
    """
    raised = fmap.z[:, :, None, None] + oriented.top  # top is 0 off the footprint
    surface = np.maximum(fmap.windows, raised).sum(axis=(2, 3)) / ctx.container.cell_z
    terms = {"surface": surface, "bottom_left": _position(fmap)}
    if ctx.size_balance:
        terms["size_balance"] = np.full(
            fmap.z.shape, ctx.weights.delta * size_ratio(shape, oriented, ctx.container)
        )
    return _finish(fmap, terms)


def _side_edges(oriented: OrientedShape) -> tuple[np.ndarray, ...]:
    """Footprint boundary faces as (cell i, cell j, neighbour i+1, neighbour j+1).

    Neighbour indices address a window padded by one cell on every side.
    """
    mask = oriented.mask
    padded = np.pad(mask, 1)
    rows = []
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        neighbour = padded[1 + di : padded.shape[0] - 1 + di, 1 + dj : padded.shape[1] - 1 + dj]
        ci, cj = np.nonzero(mask & ~neighbour)
        rows.append((ci, cj, ci + 1 + di, cj + 1 + dj))
    return tuple(np.concatenate(parts) for parts in zip(*rows, strict=True))


def touching_area(oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext) -> np.ndarray:
    """Contact area with the support below and with walls and neighbours beside [cells^2]."""
    container = ctx.container
    bottom_area = fmap.support.sum(axis=(2, 3)).astype(np.float64)
    ci, cj, ni, nj = _side_edges(oriented)
    padded = np.pad(ctx.heightmap, 1, constant_values=np.inf)  # walls are infinitely high
    ix, iy = np.indices(fmap.z.shape)
    neighbours = padded[ix[..., None] + ni, iy[..., None] + nj]  # [X', Y', E]
    z = fmap.z[..., None]
    lo = z + oriented.bottom[ci, cj]
    hi = z + oriented.top[ci, cj]
    side = np.clip(np.minimum(hi, neighbours) - lo, 0.0, None).sum(axis=2)
    return bottom_area + side / container.cell_xy


def max_touching_area(
    shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> CostMap:
    """Maximum touching area (Wang and Chen 2010), as a cost: minus the area."""
    terms = {
        "touching_area": -touching_area(oriented, fmap, ctx),
        "bottom_left": _bottom_left(fmap, ctx.container),
    }
    if ctx.size_balance:  # subtracted from the maximised area = added to the cost
        terms["size_balance"] = np.full(
            fmap.z.shape, ctx.weights.delta * size_ratio(shape, oriented, ctx.container)
        )
    return _finish(fmap, terms)


_YAW_SLOTS = 1024  # scan-order slots per position: more yaws than any object has


def first_fit(
    shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> CostMap:
    """First feasible position in scan order (buffer object, x, y, yaw)."""
    container = ctx.container
    ix, iy = np.indices(fmap.z.shape)
    scan = ((ctx.buffer_index * container.nx + ix) * container.ny + iy) * _YAW_SLOTS + ctx.yaw_index
    return _finish(fmap, {"scan_order": scan.astype(np.float64)})


def random_fit(
    shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap, ctx: ScoringContext
) -> CostMap:
    """A uniformly random feasible placement."""
    return _finish(fmap, {"random": ctx.rng.random(fmap.z.shape)})


SDF_ABLATIONS: dict[str, dict[str, float]] = {
    "sdf_no_tsdf": {"alpha": 0.0},
    "sdf_no_tsdf_reg": {"alpha": 0.0, "beta": 0.0},
    "sdf_no_balance": {"delta": 0.0},
}
"""The paper's ablation rows: SDF-Min with the named weights set to zero (without
the TSDF term; without the TSDF and regularity terms; without size balancing)."""


def sdf_ablation(name: str) -> HeuristicFn:
    """SDF-Min with the weights of ablation ``name`` (a key of :data:`SDF_ABLATIONS`) zeroed.

    A zeroed term is left out of the cost; without the TSDF term no TSDF is built."""
    zeroed = SDF_ABLATIONS[name]

    def ablated(shape: ObjectShape, oriented: OrientedShape, fmap: FeasibilityMap,
                ctx: ScoringContext) -> CostMap:
        return sdf_min(shape, oriented, fmap, replace(ctx, weights=replace(ctx.weights, **zeroed)))

    ablated.__name__ = name
    ablated.__doc__ = f"SDF-Min with {', '.join(zeroed)} = 0 (ablation row)."
    return ablated


HEURISTICS: dict[str, HeuristicFn] = {
    "sdf": sdf_min,
    "hm": heightmap_min,
    "mta": max_touching_area,
    "dblf": dblf,
    "first_fit": first_fit,
    "random": random_fit,
    **{name: sdf_ablation(name) for name in SDF_ABLATIONS},
    "sdf_poses": sdf_min,
    "sdf_poses_free": sdf_min,
    "sdf_poses_fallback": sdf_min,
    "sdf_yaws8": sdf_min,
    "sdf_turns": sdf_min,
}
"""Placement heuristics by name. Genetic-DBL (an order search) lives in planner.genetic."""

@dataclass(frozen=True)
class Turning:
    """How a method uses an object's resting poses besides the upright one
    (:mod:`planner.rests`).

    Attributes:
        only_if_stuck: try the other poses only for an object with no feasible upright
            placement; otherwise every pose is scored alike.
        cost: added to the cost of a placement in another pose, in the cost's own units (one
            is a z voxel of the height term at ``gamma`` = 1): it must beat the best upright
            placement by this much. SDF-Min's TSDF term is lowest for an object lying flat,
            which spends floor the objects after it need.
    """

    only_if_stuck: bool = False
    cost: float = 0.0


TURN_COST = 10.0
"""``sdf_poses``'s :attr:`Turning.cost` (chosen on the first 16 YCB sequences, 3 to 40
tried; benchmarks/RESULTS.md has the ablation without it)."""

TURNING: dict[str, Turning] = {
    "sdf_poses": Turning(cost=TURN_COST),
    "sdf_poses_free": Turning(),
    "sdf_poses_fallback": Turning(only_if_stuck=True),
    "sdf_turns": Turning(cost=TURN_COST),
}
"""The methods that may also lay an object down, and how; the others plan upright only.
``sdf_poses_free`` and ``sdf_poses_fallback`` are ``sdf_poses``'s ablation rows (no turn
cost; other poses only when stuck). ``sdf_turns``, the project's own method, is
``sdf_poses`` at :data:`FULL_TURN_YAWS` (``sdf_yaws8`` is SDF-Min there)."""

TURNING_METHODS = frozenset(TURNING)
"""Methods whose shapes need the resting poses besides the upright one."""

METHOD_YAWS: dict[str, tuple[float, ...]] = {
    "sdf_yaws8": FULL_TURN_YAWS,
    "sdf_turns": FULL_TURN_YAWS,
}
"""The methods that plan at other yaws than :data:`planner.shapes.DEFAULT_YAWS`."""


def method_yaws(method: str) -> tuple[float, ...]:
    """The yaws [rad] method ``method`` plans at."""
    return METHOD_YAWS.get(method, DEFAULT_YAWS)


def yaws_for(methods: Iterable[str]) -> tuple[float, ...]:
    """The yaws [rad] shapes need for every method of ``methods`` (each plans only at its
    own, :func:`method_yaws`)."""
    wanted = {y for m in methods for y in method_yaws(m)}
    return tuple(sorted(wanted)) or DEFAULT_YAWS


NEEDS_TSDF = frozenset({"sdf", "sdf_no_balance", "sdf_yaws8", *TURNING})
"""Methods whose score reads the TSDF (every turning method is SDF-Min)."""


def turns_objects(methods: Iterable[str]) -> bool:
    """Whether any of ``methods`` is a turning method (its shapes need the resting poses)."""
    return not TURNING_METHODS.isdisjoint(methods)


METHOD_LABELS: dict[str, str] = {
    "random": "Random", "first_fit": "First-Fit", "dblf": "DBLF", "mta": "MTA", "hm": "HM",
    "sdf": "SDF-Min", "genetic_dblf": "Genetic-DBL", "sdf_no_tsdf": "SDF-Min w/o TSDF",
    "sdf_no_tsdf_reg": "SDF-Min w/o TSDF & regularity",
    "sdf_no_balance": "SDF-Min w/o size balancing", "sdf_poses": "SDF-Min + resting poses",
    "sdf_poses_free": "SDF-Min + resting poses, no turn cost",
    "sdf_poses_fallback": "SDF-Min + resting poses if stuck",
    "sdf_yaws8": "SDF-Min at 8 yaws",
    "sdf_turns": "SDF-Turns (8 yaws, resting poses)",
}
"""Display names of the methods, in the order reports list them (the paper's tables)."""


def get_heuristic(name: str) -> HeuristicFn:
    """Looks a heuristic up by name.

    Raises:
        UnknownNameError: the name is not in :data:`HEURISTICS`.
    """
    try:
        return HEURISTICS[name]
    except KeyError:
        raise UnknownNameError("method", name, HEURISTICS) from None
