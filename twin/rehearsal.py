"""Rehearsal: try a placement in the simulated scene before committing to it.

The planner's stability test works on heightmaps (support polygon of cells within a
tolerance); contact physics is stricter: a ball on a ridge rolls, a cup on two boxes of
different heights tips. Before the twin executes a placement it drops the object at the
candidate pose in a copy of the current scene (``PhysicsExecutor.rehearse``), lets it settle
briefly and keeps the best-ranked candidate of the same object that comes to rest where it
was planned. The planner's ranking is kept; rehearsal only vetoes. In a real cell the same
check runs on the twin's reconstruction of the scene; here it sees the simulated truth.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.packer import Proposal
from planner.placement import Placement, make_placement
from planner.shapes import ObjectShape


@dataclass(frozen=True)
class RehearsalParams:
    """Which rehearsed placements count as good, and how much to rehearse.

    Attributes:
        enabled: rehearse before executing (False: execute the planner's choice as it is).
        max_candidates: candidates of the chosen object to try, in the planner's rank order.
        separation: a candidate whose origin lies within this many cells (in x and y, any
            yaw) of one that rehearsed badly is skipped: neighbours of a bad spot are mostly
            bad too.
        max_drift: a good rehearsal moves the object at most this far in [m].
        max_tilt_deg: and tilts it at most this much in [deg].
        max_time: settling time of one rehearsal in [s].
        veto: when even the best rehearsal missed by more than this many tolerances, the
            object is not placed at all (set aside, a failed placement) rather than placed
            where it will fall. 1.6 tolerances is just under what the realisation benchmark
            calls a miss (1 cm = 2 drift tolerances, 5 deg = 1.67 tilt tolerances): the twin
            does not execute a placement its own rehearsal predicts to miss.
    """

    enabled: bool = True
    max_candidates: int = 12
    separation: float = 1.5
    max_drift: float = 0.005
    max_tilt_deg: float = 3.0
    max_time: float = 1.0
    veto: float = 1.6

    def __post_init__(self) -> None:
        if not isinstance(self.max_candidates, int) or self.max_candidates < 1:
            raise InvalidInputError(
                f"max_candidates must be a positive integer, got {self.max_candidates!r}")
        for name in ("max_drift", "max_tilt_deg", "max_time", "veto"):
            value = getattr(self, name)
            if not value > 0:  # NaN fails too
                raise InvalidInputError(f"rehearsal {name} must be positive, got {value}")


class Outcome(Protocol):
    """What the twin needs of a rehearsal result (``twin.physics.Realisation`` has it)."""

    position_drift: float
    tilt: float
    in_container: bool
    stable: bool


def error(outcome: Outcome, params: RehearsalParams) -> float:
    """How far a rehearsal missed, in units of the tolerances (<= 1: good); inf when the
    object left the container or the simulation went unstable."""
    if not (outcome.stable and outcome.in_container):
        return math.inf
    return max(outcome.position_drift / params.max_drift,
               math.degrees(outcome.tilt) / params.max_tilt_deg)


def candidate_pool(shape: ObjectShape, container: ContainerSpec, placement: Placement,
                   proposal: Proposal, size: int = 400) -> list[Placement]:
    """The chosen placement, then every other feasible placement of the same object by cost.

    Beyond the proposal's ranked candidates the pool comes from its score maps (all yaws of
    the object, ``size`` cheapest positions in all), so rehearsal can move to another region
    of the container when the best-ranked spot is physically unstable.
    """
    pool = [placement] + [c for c in proposal.candidates
                          if c.buffer_index == placement.buffer_index and c != placement]
    maps = [m for m in proposal.score_maps if m.buffer_index == placement.buffer_index]
    if not maps:
        return pool
    costs = np.concatenate([m.cost.ravel() for m in maps])
    order = np.argsort(costs, kind="stable")[:size]
    order = order[np.isfinite(costs[order])]
    offsets = np.cumsum([0] + [m.cost.size for m in maps])
    seen = {(c.yaw_index, c.ix, c.iy) for c in pool}
    for flat in order:
        k = int(np.searchsorted(offsets, flat, side="right") - 1)
        m = maps[k]
        ix, iy = np.unravel_index(int(flat - offsets[k]), m.cost.shape)
        if (m.yaw_index, ix, iy) in seen:
            continue
        pool.append(make_placement(shape, container, placement.buffer_index, m.yaw_index,
                                   int(ix), int(iy), float(m.z[ix, iy]), float(m.cost[ix, iy])))
    return pool


def choose_candidate(candidates: list[Placement], rehearse: Callable[[Placement], Outcome],
                     params: RehearsalParams, cell_size: float,
                     prepare: Callable[[Placement], Placement | None] | None = None
                     ) -> tuple[Placement | None, dict]:
    """The first candidate (in rank order) that can be executed and rehearses well.

    ``prepare`` turns a candidate into the pose the twin would execute (nudged into the free
    space, :mod:`twin.nudge`), or None when it cannot (no room, the arm does not reach it).
    When no candidate rehearses well: the prepared one that missed least, unless it missed
    by more than ``params.veto`` tolerances: then None (do not place the object). When no
    candidate can be prepared: None with ``reachable: False`` in the record (without
    ``prepare``, the first candidate: executing it reports the failure).

    Returns:
        The pose to execute (or None) and a JSON-ready record: ``rehearsals`` (how many were
        simulated), ``rehearsal_error`` of the best one (tolerance units),
        ``rehearsal_passed`` and ``candidate_rank`` (its index in ``candidates``).
    """
    best: tuple[float, int, Placement] | None = None
    failed: list[Placement] = []
    for rank, candidate in enumerate(candidates):
        if len(failed) >= params.max_candidates:
            break
        if any(_near(candidate, f, params.separation, cell_size) for f in failed):
            continue
        pose = candidate if prepare is None else prepare(candidate)
        if pose is None:
            continue
        miss = error(rehearse(pose), params)
        if best is None or miss < best[0]:
            best = (miss, rank, pose)
        if miss <= 1.0:
            break
        failed.append(candidate)
    if best is None:  # nothing executable: with a preparation, do not even pick it
        record = {"rehearsals": 0, "rehearsal_passed": False}
        if prepare is not None:
            return None, {**record, "reachable": False}
        return candidates[0], {**record, "candidate_rank": 0}
    miss, rank, chosen = best
    record = {"rehearsals": len(failed) + (miss <= 1.0),
              "rehearsal_error": miss if math.isfinite(miss) else None,
              "rehearsal_passed": miss <= 1.0, "candidate_rank": rank}
    return (chosen if miss <= params.veto else None), record


def _near(a: Placement, b: Placement, cells: float, cell_size: float) -> bool:
    """Object origins at most ``cells`` cells apart in x and y, whatever the yaw (the yaws
    of a round object are the same placement)."""
    return bool(np.all(np.abs(np.subtract(a.position[:2], b.position[:2]))
                       <= cells * cell_size + 1e-9))
