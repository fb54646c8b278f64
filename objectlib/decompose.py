"""Convex decomposition of closed meshes into collision hulls.

Pipeline of :func:`decompose`:

1. A mesh whose convex hull is within ``params.volume_tolerance`` of its own volume is that
   one hull (boxes, cans, balls and most fruit of a scanned set).
2. Otherwise the mesh is cut into convex pieces, by default with the volume-driven plane
   splitter of :mod:`objectlib.planes` (``method="planes"``) down to half the tolerance,
   or with CoACD in a child process (``method="coacd"``, :mod:`objectlib.coacd`).
3. The pieces' hulls are merged, cheapest added volume first, while their total stays
   within the tolerance, and further (with a :class:`DecompositionWarning`) while there are
   more than ``params.max_hulls``.
4. Adaptive hull budget (``planes`` only): if the hulls then still exceed the mesh volume
   by more than ``params.retry_tolerance``, steps 2-3 run again with the cap
   ``params.retry_max_hulls``, merging back to :data:`RETRY_MARGIN` under
   ``retry_tolerance``, and the better result is kept. Objects within
   ``retry_tolerance`` at ``max_hulls`` keep exactly the hulls they get without the retry,
   so the extra simulation cost is spent only on the thin-walled ones (YCB cups, mug,
   clamps, lego brick, skillet lid).
5. Thin-wall correction (``planes`` only): hulls still more than ``retry_tolerance`` over
   the mesh volume after the retry are pressed back towards the wall they cover
   (:mod:`objectlib.thinwall`, at most ``params.thin_wall_shift`` per point).

Why ``planes`` is the default: on the 58 shared YCB scans CoACD (even with a reduced tree
search) took 3-70 s per non-convex object, 916 s of CPU for the set, and at a 32-hull cap 15
objects stayed more than 15 % above their mesh volume. CoACD minimises a collision-aware
concavity (a distance), not volume: the cups came out at 1.6-1.9x their volume at 32 hulls,
the mug at 1.2x even uncapped (86 hulls). The plane splitter works on volume directly, takes
1-31 s per non-convex object and is deterministic; 48 of the 58 reach 15 % within 96 hulls,
56 with the adaptive budget (the other 10 retry with up to 256 hulls; eight of them then
get 126-256 hulls at 1.13x, 065_h_cups 1.14x at the cap). The YCB bowl and plate
(0.9-1.0 mm scanned walls) stay over even then: the hull of a curved patch of a thin wall is
thicker than the wall by about half the patch's sagitta, so the excess falls only as
1/hulls (the plane splitter reaches 1.30x / 1.28x at 384 hulls, compact Voronoi surface
patches holding both sides of the wall 1.16x / 1.21x only at 1000). Pressing their 256
hulls back onto the wall (step 5) brings them to 1.12x, with the hull surfaces closer to the
mesh than before. See benchmarks/RESULTS.md, "Object import".
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from objectlib.coacd import MCTS_ITERATIONS, MCTS_MAX_DEPTH, MCTS_NODES, run_coacd
from objectlib.errors import DecompositionError
from objectlib.hulls import convex_hull, merge_hulls, reduced_hull
from objectlib.planes import split_pieces
from objectlib.thinwall import press_thin_walls
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh

__all__ = ["METHODS", "DecompositionError", "DecompositionParams", "DecompositionWarning",
           "decompose"]

METHODS: tuple[str, ...] = ("planes", "coacd")
"""Decomposition methods: volume-driven plane splitting, or CoACD."""

ALGORITHM_VERSION = 4
"""Bumped whenever the pipeline around the splitters changes results (part of :meth:`key`)."""

SPLIT_SHARE = 0.5
"""The plane splitter cuts down to this share of the volume tolerance; merging spends the
rest on fewer hulls."""

SPLIT_PIECES = 3
"""The plane splitter may make up to this many times ``max_hulls`` pieces before merging."""

RETRY_MARGIN = 0.02
"""The retry merges its pieces back while their total stays within ``retry_tolerance``
minus this [fraction], not within ``volume_tolerance``: it only has to reach the target
(on the YCB mug, skillet lid, lego brick and a cups 30 % fewer hulls than merging back to
10 %)."""

MIN_PART_FRACTION = 1e-5
"""Hulls with a volume below this fraction of the mesh volume are dropped as degenerate."""


class DecompositionWarning(UserWarning):
    """The hulls miss the volume tolerance, or the hull cap forced extra merges."""


@dataclass(frozen=True)
class DecompositionParams:
    """Settings of one convex decomposition.

    Attributes:
        method: ``planes`` (volume-driven plane splitting) or ``coacd``.
        volume_tolerance: largest excess of the hulls' total volume over the mesh volume
            [fraction], in [0, 1]; also decides which meshes are one hull.
        max_hulls: most hulls returned without the retry, in [1, 1024]. The default 96 bounds the
            simulation cost (one object with 256 hulls steps about twice as slowly); thin
            shells (YCB cups, mug, clamps: 2-5 mm walls) need 170-256 hulls to reach the
            tolerance and get them from the retry (``retry_max_hulls``), most objects far
            fewer.
        threshold: CoACD concavity threshold [fraction of the bounding box diagonal], in
            [0.01, 1] (``coacd`` only).
        preprocess_resolution: CoACD manifold-preprocessing voxel resolution [cells per
            axis], in [20, 200] (``coacd`` only, non-manifold input only).
        resolution: CoACD sampling resolution of its Hausdorff metric [samples], in
            [1000, 100000] (``coacd`` only).
        max_hull_vertices: largest number of vertices per hull, in [4, 1024]; larger hulls
            are cut to a farthest-point subset of their vertices, scaled to keep the hull
            volume (64 moved heightmap edges by > 2 mm on many YCB objects).
        timeout: wall-clock budget of one decomposition [s], in (0, 3600]: CoACD's child
            process is killed after it; the plane splitter stops cutting and merges.
        seed: random seed of CoACD's tree search (>= 0).
        retry_tolerance: ``planes`` only: hulls exceeding the mesh volume by more than this
            [fraction] at ``max_hulls`` are made again with up to ``retry_max_hulls``, in
            [0, 1].
        retry_max_hulls: hull cap of that retry, in [1, 1024]; at most ``max_hulls``
            disables it.
        thin_wall_shift: ``planes`` only: hulls still more than ``retry_tolerance`` over
            the mesh volume after the retry are pressed onto the walls they cover, moving no
            point by more than this [m], in [0, 0.01]; 0 disables the correction.
    """

    method: str = "planes"
    volume_tolerance: float = 0.10
    max_hulls: int = 96
    threshold: float = 0.05
    preprocess_resolution: int = 50
    resolution: int = 2000
    max_hull_vertices: int = 256
    timeout: float = 120.0
    seed: int = 0
    retry_tolerance: float = 0.15
    retry_max_hulls: int = 256
    thin_wall_shift: float = 0.001

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InvalidInputError(
                f"decomposition method must be one of {', '.join(METHODS)}, got {self.method!r}"
            )
        _check_number(self, "volume_tolerance", 0.0, 1.0, integer=False)
        _check_number(self, "max_hulls", 1, 1024, integer=True)
        _check_number(self, "threshold", 0.01, 1.0, integer=False)
        _check_number(self, "preprocess_resolution", 20, 200, integer=True)
        _check_number(self, "resolution", 1000, 100_000, integer=True)
        _check_number(self, "max_hull_vertices", 4, 1024, integer=True)
        _check_number(self, "timeout", 0.0, 3600.0, integer=False, open_lo=True)
        _check_number(self, "seed", 0, 2**31 - 1, integer=True)
        _check_number(self, "retry_tolerance", 0.0, 1.0, integer=False)
        _check_number(self, "retry_max_hulls", 1, 1024, integer=True)
        _check_number(self, "thin_wall_shift", 0.0, 0.01, integer=False)

    def key(self) -> dict:
        """Settings that determine the result, as a JSON-ready dict for cache hashing.

        ``timeout`` is left out: it decides whether a result exists, not what it is.
        """
        key = asdict(self)
        key.pop("timeout")
        key["volume_tolerance"] = float(key["volume_tolerance"])
        key["threshold"] = float(key["threshold"])
        key["retry_tolerance"] = float(key["retry_tolerance"])
        key["thin_wall_shift"] = float(key["thin_wall_shift"])
        retry = self.method == "planes" and self.retry_max_hulls > self.max_hulls
        press = self.method == "planes" and self.thin_wall_shift > 0
        if not retry:  # these settings change nothing
            key.pop("retry_max_hulls")
        if not (retry or press):
            key.pop("retry_tolerance")
        if not press:
            key.pop("thin_wall_shift")
        key["algorithm"] = ALGORITHM_VERSION
        if self.method == "coacd":
            key["mcts"] = [MCTS_NODES, MCTS_ITERATIONS, MCTS_MAX_DEPTH]
        return key


def _check_number(params: DecompositionParams, name: str, lo: float, hi: float,
                  integer: bool, open_lo: bool = False) -> None:
    """Raises a one-line :class:`InvalidInputError` if ``params.<name>`` is out of range."""
    value = getattr(params, name)
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds):
        kind = "an integer" if integer else "a number"
        raise InvalidInputError(f"decomposition {name} must be {kind}, got {value!r}")
    if not math.isfinite(value) or value > hi or value < lo or (open_lo and value == lo):
        left = "(" if open_lo else "["
        raise InvalidInputError(
            f"decomposition {name} must be in {left}{lo:g}, {hi:g}], got {value!r}"
        )


def _pieces(mesh: TriangleMesh, params: DecompositionParams, deadline: float,
            max_hulls: int) -> list[np.ndarray]:
    """Point sets of the convex pieces of ``params.method``, before merging."""
    if params.method == "planes":
        return split_pieces(mesh, SPLIT_SHARE * params.volume_tolerance,
                            SPLIT_PIECES * max_hulls, deadline)
    parts = run_coacd(mesh, params.threshold, params.preprocess_resolution,
                      params.resolution, params.seed, params.timeout)
    for part in parts:
        if part.ndim != 2 or part.shape[1:] != (3,) or not np.isfinite(part).all():
            raise DecompositionError(f"CoACD returned a malformed part of shape {part.shape}")
    return parts


def _final_hulls(parts: list[np.ndarray], mesh: TriangleMesh, whole: TriangleMesh,
                 params: DecompositionParams, max_hulls: int, tolerance: float
                 ) -> list[TriangleMesh]:
    """Hulls merged within ``tolerance`` and ``max_hulls``, vertex-reduced, degenerate ones
    dropped, with a sanity check."""
    volume = mesh.volume
    budget = (1.0 + tolerance) * volume
    merged = merge_hulls(parts, max_hulls, budget)
    hulls = [h for p in merged if (h := reduced_hull(p, params.max_hull_vertices)) is not None
             and h.volume > MIN_PART_FRACTION * volume]
    if not hulls:
        raise DecompositionError(f"{params.method} returned no part with a positive volume")
    total = sum(h.volume for h in hulls)
    if not math.isfinite(total) or total > 10.0 * whole.volume:
        raise DecompositionError(
            f"{params.method} returned implausible parts: total hull volume {total:.3g} m^3 "
            f"vs the mesh's convex hull {whole.volume:.3g} m^3"
        )
    return hulls


def _hulls(mesh: TriangleMesh, whole: TriangleMesh, params: DecompositionParams,
           deadline: float, max_hulls: int, tolerance: float) -> list[TriangleMesh]:
    """Pieces of ``params.method`` merged down to at most ``max_hulls`` hulls."""
    return _final_hulls(_pieces(mesh, params, deadline, max_hulls), mesh, whole, params,
                        max_hulls, tolerance)


def decompose(mesh: TriangleMesh, params: DecompositionParams = DecompositionParams()
              ) -> tuple[TriangleMesh, ...]:
    """Splits a closed mesh into convex hulls in the mesh's own frame (see the module doc).

    Args:
        mesh: closed, outward-oriented triangle mesh in [m].
        params: decomposition settings.

    Returns:
        Convex hulls (watertight, outward-oriented), largest first, at most
        ``params.max_hulls`` (``params.retry_max_hulls`` after a retry).

    Warns:
        DecompositionWarning: the hulls exceed the volume tolerance at the hull cap, or the
            plane splitter ran out of time.

    Raises:
        InvalidInputError: ``mesh`` or ``params`` has the wrong type, or the mesh encloses
            no volume.
        DecompositionError: CoACD crashed, timed out or returned no usable part.
    """
    if not isinstance(mesh, TriangleMesh):
        raise InvalidInputError(f"decompose needs a TriangleMesh, got {type(mesh).__name__}")
    if not isinstance(params, DecompositionParams):
        raise InvalidInputError(
            f"decompose needs DecompositionParams, got {type(params).__name__}"
        )
    volume = mesh.volume
    whole = convex_hull(mesh.vertices)
    if whole is None or not volume > 0:
        raise InvalidInputError(f"mesh encloses no volume ({volume:.3g} m^3); is it closed?")
    if whole.volume <= (1.0 + params.volume_tolerance) * volume:
        return (whole,)
    deadline = time.monotonic() + params.timeout
    cap, tolerance = params.max_hulls, params.volume_tolerance
    hulls = _hulls(mesh, whole, params, deadline, cap, tolerance)
    total = sum(h.volume for h in hulls)
    if (params.method == "planes" and params.retry_max_hulls > cap
            and total > (1.0 + params.retry_tolerance) * volume
            and time.monotonic() < deadline):
        loose = max(tolerance, params.retry_tolerance - RETRY_MARGIN)
        try:
            retry = _hulls(mesh, whole, params, deadline, params.retry_max_hulls, loose)
        except DecompositionError:  # the first result stands
            retry = hulls
        if sum(h.volume for h in retry) < total:
            hulls, total = retry, sum(h.volume for h in retry)
            cap, tolerance = params.retry_max_hulls, loose
    if (params.method == "planes" and params.thin_wall_shift > 0
            and total > (1.0 + params.retry_tolerance) * volume):
        hulls = press_thin_walls(mesh, hulls, params.volume_tolerance, params.thin_wall_shift)
        total = sum(h.volume for h in hulls)
    if time.monotonic() > deadline:
        warnings.warn(f"decomposition stopped cutting at the {params.timeout:g} s timeout",
                      DecompositionWarning, stacklevel=2)
    if total > (1.0 + tolerance) * volume * (1.0 + 1e-9):
        warnings.warn(
            f"{len(hulls)} hulls ({params.method}) exceed the mesh volume by "
            f"{100.0 * (total / volume - 1.0):.0f} % (tolerance "
            f"{100.0 * tolerance:.0f} %, cap {cap} hulls)",
            DecompositionWarning, stacklevel=2,
        )
    hulls.sort(key=lambda h: h.volume, reverse=True)
    return tuple(hulls)
