"""Physics and robot cases of ``sdfpack bench``: the paper's protocol in the MuJoCo twin.

Each case packs one sequence as geometric mode does, but every placement is executed in the
twin: the object gets a random mass (density uniform in :data:`DENSITY_RANGE`, drawn from the
case's seed), is dropped at its planned pose (or placed by the arm in robot mode), settles,
and the next decision plans on a fresh scan: the camera's rendered depth (``--scan render``)
or the settled meshes' exact heightmap (``--scan exact``). The K = 5 end rule is the planner's
(:func:`planner.episode.run_episode`).

A worker keeps one :class:`twin.pool.PoolCell` for all its cases (bodies per object name,
grown when a case needs more), its objects' collision hulls and their planner shapes, so only
its first case builds a cell.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from objectlib.cache import ObjectCache
from objectlib.pipeline import import_entries
from objectlib.records import ImportOptions
from planner.container import ContainerSpec
from planner.episode import StepRecord, run_episode
from planner.errors import InvalidInputError
from planner.heuristics import method_yaws
from planner.metrics import PackingMetrics, compute_metrics
from planner.packer import PackerConfig
from planner.shapes import ObjectShape
from sdfpack.bench_args import GENETIC_GENERATIONS, GENETIC_POPULATION
from sdfpack.bench_build import source_build
from sdfpack.bench_records import CaseRecord, TwinMetrics
from sdfpack.objects import set_entries
from sdfpack.twin_setup import shape_like

DENSITY_RANGE = (100.0, 1000.0)
"""[kg/m^3] the random densities of the paper's protocol ("mass randomly around (0, 1) per
cm^3", i.e. up to 1 g/cm^3; from 0.1 g/cm^3 so no object is a feather)."""
DRIFT_LIMIT = 0.01  # [m] a realised placement drifts at most this far ...
TILT_LIMIT_DEG = 5.0  # ... and tilts at most this much
SCANS = ("render", "exact")
TWIN_MODES = ("physics", "robot")


@dataclass(frozen=True)
class TwinOptions:
    """How the twin executes a case (sent once to every worker).

    Attributes:
        mode: ``physics`` (spawn and settle) or ``robot`` (pick and place with the arm).
        scan: ``render`` (the depth camera) or ``exact`` (the settled meshes).
        rehearse: rehearse candidates before executing (:mod:`twin.rehearsal`).
        density_range: [kg/m^3] bounds of the random densities.
    """

    mode: str = "physics"
    scan: str = "render"
    rehearse: bool = True
    density_range: tuple[float, float] = DENSITY_RANGE


def case_densities(seed: int, case: int, sequence: Sequence[str],
                   bounds: tuple[float, float] = DENSITY_RANGE) -> dict[tuple[str, int], float]:
    """The density [kg/m^3] of every arrival of a case, keyed by (name, copy): the n-th
    arrival of a name is its copy n. Depends only on the seed, the case and the sequence."""
    rng = np.random.default_rng([seed, case, 7])
    counts = Counter(sequence)
    lo, hi = bounds
    return {(name, copy): float(rng.uniform(lo, hi))
            for name in sorted(counts) for copy in range(counts[name])}


class TwinWorker:
    """What one worker keeps across twin cases: the objects' hulls, their planner shapes
    and the cell.

    Args:
        objects: the object set spec (``builtin`` or folders).
        container: the container.
        options: how cases are executed.
    """

    def __init__(self, objects: str, container: ContainerSpec, options: TwinOptions) -> None:
        from twin.nudge import NudgeParams
        from twin.pool import PoolCell
        from twin.rehearsal import RehearsalParams

        self.spec = objects
        self.container = container
        self.options = options
        self._entries = {e.name: e for e in set_entries(objects)[0]}
        self._hulled: dict = {}
        self._shapes: dict[str, ObjectShape] = {}
        executor_options = {"container": container,
                            "rehearsal": RehearsalParams(enabled=options.rehearse),
                            "nudge": NudgeParams(), "exact_scan": options.scan == "exact"}
        self.pool = PoolCell(self._hulled, options.mode, executor_options)

    def _hulls(self, names: set[str]) -> None:
        missing = sorted(names - set(self._hulled))
        if not missing:
            return
        entries = [self._entries[n] for n in missing if n in self._entries]
        summary = import_entries(entries, ImportOptions(container=self.container,
                                                        decompose=True), ObjectCache())
        self._hulled.update(summary.objects)
        self.pool.objects.update(summary.objects)
        lacking = sorted(names - set(self._hulled))
        if lacking:
            why = "; ".join(s.message() for s in summary.skipped[:2])
            raise InvalidInputError(f"objects without collision hulls: {', '.join(lacking[:5])}"
                                    + (f" ({why})" if why else ""))

    def _shape(self, name: str, base: ObjectShape) -> ObjectShape:
        """The planner shape rasterised from the hulls the simulation collides with."""
        shape = self._shapes.get(name)
        if shape is None:
            shape = shape_like(self._hulled[name], self.container, base)
            self._shapes[name] = shape
        return shape

    def run(self, names: Sequence[str], base_shapes: dict[str, ObjectShape],
            config: PackerConfig, seed: int, case: int, universe: set[str] | None = None
            ) -> tuple[TwinMetrics, PackingMetrics, tuple[float, ...]]:
        """Packs one case in the twin (``names`` in arrival order).

        Returns:
            The twin's figures of the case, its packing metrics (the objects in the container
            at the end only; compactness from their settled meshes) and the planning time of
            every decision [s]. ``universe``: every object later cases may use (the
            cell gets bodies for them all at once, see :class:`twin.pool.PoolCell`).
        """
        started = time.perf_counter()
        self._hulls(set(names) | (universe or set()))
        builds = self.pool.builds
        executor = self.pool.executor_for(names)
        build_time = time.perf_counter() - started if self.pool.builds != builds else 0.0
        self.pool.begin_case(case_densities(seed, case, names, self.options.density_range))
        sequence = [self._shape(n, base_shapes[n]) for n in names]
        volumes = {n: base_shapes[n].volume for n in names}
        executor.stopwatch.take()
        steps: list[dict] = []
        totals: Counter[str] = Counter()
        step_volumes: list[float] = []

        def inside_volume() -> float:
            return float(sum(volumes[executor.objects[i].name] for i in executor._placed
                             if executor._inside(i)))

        def on_step(record: StepRecord, heightmap: np.ndarray) -> None:
            totals["plan"] += record.plan_time
            if record.outcome is not None:
                info = record.outcome.info
                for key, value in info.get("timings", {}).items():
                    totals[key] += value
                executed = info.get("executed") or {}  # the pose rehearsal or reach chose
                steps.append({**info, "lying": "rest" in executed})
            step_volumes.append(inside_volume())

        episode_start = time.perf_counter()
        result = run_episode(sequence, self.container, config, executor=executor,
                             on_step=on_step)
        episode_time = time.perf_counter() - episode_start
        from twin.truth import settled_heightmap

        inside = [i for i in executor._placed if executor._inside(i)]
        settled = settled_heightmap(executor)
        plan_times = [s.plan_time for s in result.steps]
        metrics = compute_metrics(self.container, settled,
                                  [volumes[executor.objects[i].name] for i in inside],
                                  len(result.failed) + len(executor._placed) - len(inside),
                                  plan_times)
        twin = _twin_metrics(steps, totals, step_volumes, len(result.steps), episode_time,
                             len(executor._placed) - len(inside), build_time)
        return twin, metrics, tuple(float(t) for t in plan_times)

    def close(self) -> None:
        """Frees the cell."""
        self.pool.close()


def is_realised(drift: float, tilt: float) -> bool:
    """Whether a placement that drifted ``drift`` [m] and tilted ``tilt`` [rad] came to rest
    as planned (within :data:`DRIFT_LIMIT` and :data:`TILT_LIMIT_DEG`)."""
    return drift <= DRIFT_LIMIT and math.degrees(tilt) <= TILT_LIMIT_DEG


def _twin_metrics(steps: list[dict], totals: Counter[str], step_volumes: list[float],
                  decisions: int, episode_time: float, left: int,
                  build_time: float) -> TwinMetrics:
    executed = [s for s in steps if "position_drift" in s]
    drifts = tuple(float(s["position_drift"]) for s in executed)
    tilts = tuple(float(s["tilt"]) for s in executed)
    lying = tuple(bool(s.get("lying", False)) for s in executed)
    realised = sum(is_realised(d, t) for d, t in zip(drifts, tilts, strict=True))
    set_aside = sum(bool(s.get("set_aside")) for s in steps)
    errors = [str(s.get("error", "")) for s in steps]
    failed_picks = sum(e.startswith("pick failed") for e in errors)
    unreachable = sum(e.startswith(("no candidate reachable", "dropped in transit"))
                      for e in errors)
    lost = sum(not s.get("in_container", False) for s in executed)
    scan = totals.get("render", 0.0) + totals.get("scan", 0.0)
    known = {"plan", "render", "scan", "settle", "rehearse"}
    return TwinMetrics(
        placements=len(executed), realised=int(realised),
        realised_share=realised / len(executed) if executed else math.nan,
        lost=int(lost), set_aside=int(set_aside), left_at_end=int(left),
        drift_median=float(np.median(drifts)) if drifts else math.nan,
        drift_p95=float(np.percentile(drifts, 95)) if drifts else math.nan,
        drift_max=max(drifts, default=math.nan),
        tilt_p95=float(np.percentile(tilts, 95)) if tilts else math.nan,
        failed_picks=int(failed_picks), unreachable=int(unreachable),
        wall_hits=sum(int(s.get("arm_wall_contacts", 0) > 0) for s in executed),
        time_plan=float(totals.get("plan", 0.0)), time_scan=float(scan),
        time_settle=float(totals.get("settle", 0.0)),
        time_rehearse=float(totals.get("rehearse", 0.0)),
        time_other=float(sum(v for k, v in totals.items() if k not in known)),
        time_per_decision=episode_time / decisions if decisions else math.nan,
        episode_time=float(episode_time), cell_build_time=float(build_time),
        drifts=drifts, tilts=tilts, step_volumes=tuple(step_volumes), lying=lying,
    )


def run_twin_case(worker: TwinWorker, method: str, order: str, buffer: int, case: int,
                  names: Sequence[str], base_shapes: dict[str, ObjectShape],
                  seed: int, case_seed: int, universe: set[str] | None = None) -> CaseRecord:
    """One physics or robot case as a record.

    Genetic-DBL searches its packing order geometrically (as in geometric mode), then the
    twin executes the best order with DBLF in fixed order; its planning time includes the
    search.
    """
    start = time.perf_counter()
    search_time = 0.0
    if method == "genetic_dblf":
        from planner.genetic import run_genetic_episode

        search_start = time.perf_counter()
        searched = run_genetic_episode(
            [base_shapes[n] for n in names], worker.container,
            PackerConfig(method="dblf", buffer_size=buffer, seed=case_seed,
                         yaws=method_yaws("dblf")), seed=case_seed,
            generations=GENETIC_GENERATIONS, population=GENETIC_POPULATION)
        search_time = time.perf_counter() - search_start
        names = genetic_order(names, searched.steps)
        config = PackerConfig(method="dblf", order="fixed", buffer_size=buffer, seed=case_seed,
                              yaws=method_yaws("dblf"))
    else:
        config = PackerConfig(method=method, order=order, buffer_size=buffer, seed=case_seed,
                              yaws=method_yaws(method))
    twin, metrics, plan_times = worker.run(names, base_shapes, config, seed, case, universe)
    if search_time:
        metrics = replace(metrics, time_per_object=(sum(plan_times) + search_time)
                          / max(metrics.count, 1))
    return CaseRecord(method=method, order=order, buffer=buffer, case=case, objects=len(names),
                      metrics=metrics, wall_time=time.perf_counter() - start,
                      plan_times=plan_times, mode=worker.options.mode, twin=twin,
                      build=source_build())


def genetic_order(names: Sequence[str], steps: Sequence[StepRecord]) -> list[str]:
    """The order a fixed-order episode took the objects in, then the ones it never reached."""
    taken = [s.buffer[0] for s in steps if s.buffer]
    rest = Counter(names) - Counter(taken)
    tail = []
    for name in names:
        if rest[name] > 0:
            tail.append(name)
            rest[name] -= 1
    return taken + tail
