"""The step API: propose placements for the buffered objects, commit one.

The packer never needs a simulator: a geometric benchmark, the MuJoCo twin and a real cell
all call ``propose(heightmap, buffer)`` with their latest scan and ``commit(placement)``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, PlannerError, UnknownNameError
from planner.feasibility import (
    StabilityParams,
    apply_placement,
    feasibility_map,
    validate_heightmap,
)
from planner.heuristics import (
    HEURISTICS,
    NEEDS_TSDF,
    TURNING,
    ScoringContext,
    SdfWeights,
    get_heuristic,
)
from planner.placement import Placement, make_placement, top_positions
from planner.rests import UPRIGHT, Quaternion
from planner.shapes import ObjectShape

ORDERS: tuple[str, ...] = ("fixed", "decreasing", "controllable")
"""Buffer settings of the paper: fixed order, bounding-box-volume-decreasing, controllable."""


@dataclass(frozen=True)
class PackerConfig:
    """Configuration of a :class:`Packer`.

    Attributes:
        method: placement heuristic, one of :data:`planner.heuristics.HEURISTICS`.
        order: buffer setting, one of :data:`ORDERS`.
        buffer_size: K, the number of upcoming objects visible (1 is used in fixed order)
            and the number of failed placements that ends an episode.
        weights: SDF-Min weights (delta also weighs the baselines' size term).
        stability: support-polygon test parameters.
        truncation: TSDF truncation in [cells].
        top_k: number of ranked candidates returned.
        keep_maps: return the cost maps of every evaluated orientation (for viewers).
        seed: seed of the random generator (Random heuristic).
        device: torch device for the TSDF (None: CUDA when available, else CPU).
        yaws: the yaws [rad] to plan at among each shape's (compared modulo 2 pi); None:
            all of them. Shapes loaded for several methods hold the union of their yaws
            (:func:`planner.heuristics.yaws_for`); each method plans at its own.
    """

    method: str = "sdf"
    order: str = "fixed"
    buffer_size: int = 5
    weights: SdfWeights = field(default_factory=SdfWeights)
    stability: StabilityParams = field(default_factory=StabilityParams)
    truncation: float = 5.0
    top_k: int = 10
    keep_maps: bool = True
    seed: int = 0
    device: str | None = None
    yaws: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.method not in HEURISTICS:
            raise UnknownNameError("method", self.method, HEURISTICS)
        if self.order not in ORDERS:
            raise UnknownNameError("order", self.order, ORDERS)
        for name in ("buffer_size", "top_k"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InvalidInputError(f"{name} must be a positive integer, got {value!r}")
        if not self.truncation > 0:
            raise InvalidInputError(f"truncation must be positive, got {self.truncation}")
        if self.yaws is not None:
            if not self.yaws or not all(math.isfinite(float(y)) for y in self.yaws):
                raise InvalidInputError(f"yaws must be finite radians, got {self.yaws!r}")
            object.__setattr__(self, "yaws", tuple(float(y) for y in self.yaws))

    def plans_at(self, yaw: float) -> bool:
        """Whether the packer plans at ``yaw`` [rad] (one of :attr:`yaws` modulo 2 pi)."""
        if self.yaws is None:
            return True
        return any(abs(math.remainder(yaw - y, 2 * math.pi)) < 1e-6 for y in self.yaws)

    @property
    def capacity(self) -> int:
        """Number of objects the buffer holds: 1 in fixed order, else ``buffer_size``."""
        return 1 if self.order == "fixed" else self.buffer_size


@dataclass(frozen=True)
class ScoreMap:
    """Costs over footprint positions for one buffered object at one yaw.

    Attributes:
        buffer_index: index of the object in the buffer.
        object_name: the object's name.
        yaw_index: index of the orientation.
        yaw: rotation about z in [rad].
        cost: ``float32[X', Y']`` objective, ``+inf`` where infeasible.
        z: ``float32[X', Y']`` placement height in [m].
        terms: named parts of the objective, ``float32[X', Y']`` (NaN where infeasible).
        rest: the resting pose applied before the yaw (:mod:`planner.rests`).
    """

    buffer_index: int
    object_name: str
    yaw_index: int
    yaw: float
    cost: np.ndarray
    z: np.ndarray
    terms: dict[str, np.ndarray]
    rest: Quaternion = UPRIGHT


@dataclass(frozen=True)
class Proposal:
    """What :meth:`Packer.propose` returns.

    Attributes:
        chosen: the placement to execute, or None when no buffered object fits.
        candidates: ranked alternatives, best first (``chosen`` is the first).
        score_maps: cost maps of every evaluated orientation (empty unless ``keep_maps``).
        heightmap: the validated container heightmap the proposal was made on.
        timings: seconds spent on ``tsdf``, ``score`` and ``total``.
    """

    chosen: Placement | None
    candidates: tuple[Placement, ...]
    score_maps: tuple[ScoreMap, ...]
    heightmap: np.ndarray
    timings: dict[str, float]

    def map_arrays(self) -> dict[str, np.ndarray]:
        """The score maps as named arrays for a step file: ``cost_bB_rR``, ``z_bB_rR`` and
        ``term_NAME_bB_rR`` per buffered object B and yaw index R."""
        arrays: dict[str, np.ndarray] = {}
        for m in self.score_maps:
            key = f"b{m.buffer_index}_r{m.yaw_index}"
            arrays[f"cost_{key}"] = m.cost
            arrays[f"z_{key}"] = m.z
            for name, values in m.terms.items():
                arrays[f"term_{name}_{key}"] = values
        return arrays

    def map_records(self) -> list[dict]:
        """JSON records of the score maps (key, object, yaw, terms) that :meth:`map_arrays`
        names."""
        return [{"key": f"b{m.buffer_index}_r{m.yaw_index}", "object": m.object_name,
                 "yaw": m.yaw, "terms": sorted(m.terms),
                 **({} if m.rest == UPRIGHT else {"rest": list(m.rest)})}
                for m in self.score_maps]


class Packer:
    """Plans placements with one heuristic and buffer setting on one container."""

    def __init__(self, container: ContainerSpec, config: PackerConfig | None = None) -> None:
        """Creates a packer.

        Args:
            container: the container to pack.
            config: method, order and parameters (defaults: SDF-Min, fixed order).
        """
        self.container = container
        self.config = config or PackerConfig()
        self._heuristic = get_heuristic(self.config.method)
        self._turning = TURNING.get(self.config.method)
        self._rng = np.random.default_rng(self.config.seed)
        self._tsdf = None
        if self.config.method in NEEDS_TSDF:
            from planner.tsdf import ContainerTSDF

            self._tsdf = ContainerTSDF(container, self.config.truncation, self.config.device)
        self._last: tuple[Proposal, tuple[ObjectShape, ...]] | None = None

    @property
    def tsdf(self):
        """The container TSDF kept up to date by ``propose`` (None for non-SDF methods)."""
        return self._tsdf

    def _evaluation_order(self, buffer: Sequence[ObjectShape]) -> list[int]:
        order = self.config.order
        if order == "fixed":
            return [0]
        if order == "decreasing":
            return sorted(range(len(buffer)), key=lambda i: -buffer[i].bbox_volume)
        return list(range(len(buffer)))

    def propose(self, heightmap: np.ndarray, buffer: Sequence[ObjectShape]) -> Proposal:
        """Ranks placements of the buffered objects on the current container heightmap.

        Args:
            heightmap: latest container heightmap ``[nx, ny]`` in [m] (a scan or a prediction).
            buffer: the upcoming objects, first is next in the sequence. In fixed order only
                the first is considered.

        Returns:
            The chosen placement (or None), ranked candidates, cost maps and timings.

        Raises:
            InvalidInputError: bad heightmap, empty buffer, or an object the container can't hold.
        """
        start = time.perf_counter()
        if len(buffer) == 0:
            raise InvalidInputError("propose needs at least one object in the buffer")
        heightmap = validate_heightmap(heightmap, self.container)
        for shape in buffer:
            shape.check_fits(self.container)
        prefix = None
        if self._tsdf is not None:
            self._tsdf.update(heightmap)
            prefix = self._tsdf.prefix_sums()
        tsdf_done = time.perf_counter()

        cfg = self.config
        maps: list[ScoreMap] = []
        ranked: list[tuple[float, int, int, int, int, float]] = []
        for buffer_index in self._evaluation_order(buffer):
            shape = buffer[buffer_index]
            found = self._score_object(shape, buffer_index, heightmap, prefix, maps, ranked)
            if found and cfg.order == "decreasing":
                break
        ranked.sort(key=lambda item: item[0])
        candidates = tuple(
            make_placement(buffer[bi], self.container, bi, yi, ix, iy, z, cost)
            for cost, bi, yi, ix, iy, z in ranked[: cfg.top_k]
        )
        end = time.perf_counter()
        proposal = Proposal(
            chosen=candidates[0] if candidates else None,
            candidates=candidates,
            score_maps=tuple(maps),
            heightmap=heightmap,
            timings={"tsdf": tsdf_done - start, "score": end - tsdf_done, "total": end - start},
        )
        self._last = (proposal, tuple(buffer))
        return proposal

    def _score_object(
        self,
        shape: ObjectShape,
        buffer_index: int,
        heightmap: np.ndarray,
        prefix: np.ndarray | None,
        maps: list[ScoreMap],
        ranked: list,
    ) -> bool:
        cfg = self.config
        found = False
        turning = self._turning
        planned = False
        scored: set[int] = set()  # first copies (ObjectShape.first_copy) scored so far
        for yaw_index, oriented in enumerate(shape.orientations):  # the upright ones first
            if not oriented.upright and (turning is None or (turning.only_if_stuck and found)):
                break
            if not cfg.plans_at(oriented.yaw):
                continue
            planned = planned or oriented.upright
            if shape.first_copy[yaw_index] in scored:
                continue
            scored.add(shape.first_copy[yaw_index])
            fmap = feasibility_map(heightmap, self.container, oriented, cfg.stability)
            if fmap is None:
                continue
            ctx = ScoringContext(
                container=self.container,
                heightmap=heightmap,
                tsdf_prefix=prefix,
                rng=self._rng,
                size_balance=cfg.order == "controllable",
                buffer_index=buffer_index,
                yaw_index=yaw_index,
                weights=cfg.weights,
                turn_cost=0.0 if oriented.upright or turning is None else turning.cost,
            )
            costs = self._heuristic(shape, oriented, fmap, ctx)
            for ix, iy, cost in top_positions(costs.cost, cfg.top_k):
                ranked.append((cost, buffer_index, yaw_index, ix, iy, float(fmap.z[ix, iy])))
                found = True
            if cfg.keep_maps:
                maps.append(
                    ScoreMap(
                        buffer_index=buffer_index,
                        object_name=shape.name,
                        yaw_index=yaw_index,
                        yaw=float(oriented.yaw),
                        cost=costs.cost.astype(np.float32),
                        z=fmap.z.astype(np.float32),
                        terms={k: v.astype(np.float32) for k, v in costs.terms.items()},
                        rest=oriented.rest,
                    )
                )
        if not planned:
            raise InvalidInputError(
                f"object '{shape.name}' has no upright orientation at the planner's yaws "
                f"{[round(y, 4) for y in cfg.yaws or ()]}"
            )
        return found

    def commit(self, placement: Placement) -> np.ndarray:
        """Accepts a placement from the last proposal and returns the predicted heightmap.

        The next ``propose`` may be given this prediction (geometric mode) or a fresh scan
        (robot); either way the TSDF is updated locally around what changed.

        Raises:
            PlannerError: nothing was proposed yet, or the placement names another buffer.
        """
        if self._last is None:
            raise PlannerError("commit called before propose")
        proposal, buffer = self._last
        if (
            not 0 <= placement.buffer_index < len(buffer)
            or buffer[placement.buffer_index].name != placement.object_name
        ):
            raise PlannerError(
                f"placement of '{placement.object_name}' does not belong to the last proposal"
            )
        orientations = buffer[placement.buffer_index].orientations
        if not 0 <= placement.yaw_index < len(orientations):
            raise PlannerError(
                f"placement of '{placement.object_name}' has yaw index {placement.yaw_index}; "
                f"the object has {len(orientations)} orientations"
            )
        oriented = orientations[placement.yaw_index]
        return apply_placement(
            proposal.heightmap, oriented, placement.ix, placement.iy, placement.z
        )
