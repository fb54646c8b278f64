"""A packing episode: buffer management, planning and execution, step by step.

The loop is the same for every mode; what executes a placement is injected. The planner's
own :class:`GeometricExecutor` applies the planned pose exactly; the MuJoCo twin plugs in a
robot or physics executor that returns the settled scan.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.feasibility import apply_placement
from planner.metrics import PackingMetrics, compute_metrics
from planner.packer import Packer, PackerConfig, Proposal
from planner.placement import Placement
from planner.shapes import ObjectShape


@dataclass(frozen=True)
class ExecutionOutcome:
    """Result of executing one placement.

    Attributes:
        heightmap: container heightmap after the placement (scan or prediction) in [m].
        success: the object ended up in the container.
        info: executor-specific details (drift, timings, ...), JSON-ready.
    """

    heightmap: np.ndarray
    success: bool
    info: dict = field(default_factory=dict)


class Executor(Protocol):
    """Something that carries out placements: exact geometry, physics or a robot."""

    def reset(self, container: ContainerSpec) -> np.ndarray:
        """Prepares an empty container and returns its first heightmap."""
        ...

    def execute(
        self, shape: ObjectShape, placement: Placement, proposal: Proposal
    ) -> ExecutionOutcome:
        """Places ``shape`` as planned and returns the new heightmap."""
        ...


class GeometricExecutor:
    """Applies every planned pose exactly (the benchmark's geometric mode)."""

    def reset(self, container: ContainerSpec) -> np.ndarray:
        """Returns the empty container's heightmap."""
        return container.empty_heightmap()

    def execute(
        self, shape: ObjectShape, placement: Placement, proposal: Proposal
    ) -> ExecutionOutcome:
        """Raises the heightmap by the object's top surface at the planned pose."""
        oriented = shape.orientations[placement.yaw_index]
        heightmap = apply_placement(
            proposal.heightmap, oriented, placement.ix, placement.iy, placement.z
        )
        return ExecutionOutcome(heightmap=heightmap, success=True)


@dataclass(frozen=True)
class EpisodeState:
    """Where an episode stands between two steps: enough to continue it later.

    Attributes:
        steps: decisions made so far.
        consumed: objects taken from the sequence so far (buffered, packed or failed).
        buffer: names of the objects waiting in the buffer, in order.
        packed: names of the packed objects, in order.
        failed: names of the objects counted as failed, in order.
        lost: those of ``failed`` the executor lost after the planner had placed them
            (dropped, knocked over, set aside): they do not end the episode.
        plan_times: planning time of every decision so far in [s].
        heightmap: the container heightmap after the last step in [m].
    """

    steps: int
    consumed: int
    buffer: tuple[str, ...]
    packed: tuple[str, ...]
    failed: tuple[str, ...]
    plan_times: tuple[float, ...]
    heightmap: np.ndarray = field(repr=False, compare=False)
    lost: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """JSON-ready record (without the heightmap, which is stored as an array)."""
        return {"steps": self.steps, "consumed": self.consumed, "buffer": list(self.buffer),
                "packed": list(self.packed), "failed": list(self.failed),
                "lost": list(self.lost), "plan_times": list(self.plan_times)}

    @classmethod
    def from_dict(cls, record: dict, heightmap: np.ndarray) -> EpisodeState:
        """The state from :meth:`to_dict`'s record and the heightmap.

        Raises:
            InvalidInputError: a field is missing or of the wrong type.
        """
        try:
            return cls(steps=int(record["steps"]), consumed=int(record["consumed"]),
                       buffer=tuple(str(n) for n in record["buffer"]),
                       packed=tuple(str(n) for n in record["packed"]),
                       failed=tuple(str(n) for n in record["failed"]),
                       plan_times=tuple(float(t) for t in record["plan_times"]),
                       heightmap=np.asarray(heightmap, dtype=np.float32),
                       lost=tuple(str(n) for n in record.get("lost", ())))
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"episode state record is incomplete: {exc}") from None


@dataclass(frozen=True)
class StepRecord:
    """One decision of an episode.

    Attributes:
        step: decision number from 0.
        buffer: names of the buffered objects at decision time.
        placement: the chosen placement (None when nothing fitted).
        success: the placement was executed and the object stayed in the container.
        failed_objects: names of objects counted as failed at this step.
        plan_time: planning time of the decision in [s].
        proposal: the planner's full proposal (cost maps, candidates).
        outcome: the executor's outcome (None when nothing was executed).
        state: where the episode stands after this step.
    """

    step: int
    buffer: tuple[str, ...]
    placement: Placement | None
    success: bool
    failed_objects: tuple[str, ...]
    plan_time: float
    proposal: Proposal
    outcome: ExecutionOutcome | None
    state: EpisodeState


@dataclass(frozen=True)
class EpisodeResult:
    """Everything an episode produced."""

    container: ContainerSpec
    config: PackerConfig
    steps: tuple[StepRecord, ...]
    packed: tuple[str, ...]
    failed: tuple[str, ...]
    heightmap: np.ndarray
    metrics: PackingMetrics


def run_episode(
    sequence: Sequence[ObjectShape],
    container: ContainerSpec,
    config: PackerConfig | None = None,
    executor: Executor | None = None,
    max_objects: int | None = None,
    on_step: Callable[[StepRecord, np.ndarray], None] | None = None,
    packer: Packer | None = None,
    start: EpisodeState | None = None,
) -> EpisodeResult:
    """Packs a sequence of objects until it is exhausted or K objects found no placement.

    Fixed order sees one object at a time and skips an object that does not fit (a failed
    placement). With a buffer (decreasing or controllable order) an object that does not fit
    stays buffered; when no buffered object fits, they all count as failed and the episode
    ends, as in the public SDF-Pack code. An object lost during execution is a failed
    placement too, but as in the paper ("stop ... if in total K objects cannot find a
    feasible placement") only objects the planner could not place end the episode.

    Args:
        sequence: the arriving objects, in order.
        container: the container.
        config: planner configuration (method, order, buffer size K).
        executor: carries placements out (default: exact geometry).
        max_objects: stop after this many objects were packed.
        on_step: called after every decision with its record and the new heightmap.
        packer: a packer to plan with (for callers that inspect its TSDF); its config wins.
        start: continue from this state (``--resume``) instead of starting afresh; the
            executor must already hold the matching scene (it is not reset). The result
            holds the records of the new steps only, its metrics cover the whole episode.

    Raises:
        InvalidInputError: ``start`` names objects the sequence does not hold.
    """
    if packer is None:
        packer = Packer(container, config or PackerConfig())
    config = packer.config
    executor = executor or GeometricExecutor()
    if start is None:
        start = EpisodeState(0, 0, (), (), (), (), executor.reset(container))
    by_name = {s.name: s for s in sequence}
    unknown = sorted({*start.buffer, *start.packed} - set(by_name))
    if unknown or start.consumed > len(sequence):
        raise InvalidInputError(
            f"episode state does not fit the sequence (unknown objects: {unknown[:5]}, "
            f"{start.consumed} of {len(sequence)} consumed)")
    heightmap = start.heightmap
    queue = deque(sequence[start.consumed:])
    buffer: list[ObjectShape] = [by_name[n] for n in start.buffer]
    steps: list[StepRecord] = []
    packed: list[ObjectShape] = [by_name[n] for n in start.packed]
    failed: list[str] = list(start.failed)
    lost_in_execution: list[str] = list(start.lost)
    times: list[float] = list(start.plan_times)
    limit = config.buffer_size

    while (len(failed) - len(lost_in_execution) < limit
           and (max_objects is None or len(packed) < max_objects)):
        while len(buffer) < config.capacity and queue:
            buffer.append(queue.popleft())
        if not buffer:
            break
        proposal = packer.propose(heightmap, buffer)
        times.append(proposal.timings["total"])
        names = tuple(s.name for s in buffer)
        placement = proposal.chosen
        outcome = None
        if placement is None:
            if config.order == "fixed":
                lost = [buffer.pop(0)]
            else:
                lost, buffer = buffer, []
            failed.extend(s.name for s in lost)
            success = False
        else:
            shape = buffer.pop(placement.buffer_index)
            packer.commit(placement)
            outcome = executor.execute(shape, placement, proposal)
            heightmap = outcome.heightmap
            success = outcome.success
            lost = [] if success else [shape]
            if success:
                packed.append(shape)
            else:
                failed.append(shape.name)
                lost_in_execution.append(shape.name)
        state = EpisodeState(
            steps=start.steps + len(steps) + 1, consumed=len(sequence) - len(queue),
            buffer=tuple(s.name for s in buffer), packed=tuple(s.name for s in packed),
            failed=tuple(failed), plan_times=tuple(times), heightmap=heightmap,
            lost=tuple(lost_in_execution))
        record = StepRecord(
            step=start.steps + len(steps),
            buffer=names,
            placement=placement,
            success=success,
            failed_objects=tuple(s.name for s in lost),
            plan_time=proposal.timings["total"],
            proposal=proposal,
            outcome=outcome,
            state=state,
        )
        steps.append(record)
        if on_step is not None:
            on_step(record, heightmap)
        if placement is None and config.order != "fixed":
            break

    metrics = compute_metrics(container, heightmap, [s.volume for s in packed], len(failed), times)
    return EpisodeResult(
        container=container,
        config=config,
        steps=tuple(steps),
        packed=tuple(s.name for s in packed),
        failed=tuple(failed),
        heightmap=heightmap,
        metrics=metrics,
    )
