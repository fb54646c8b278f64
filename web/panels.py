"""GUI panels of the replay viewer: timeline, TSDF slice, candidate scores, buffer, metrics.

Each panel builds its widgets once inside a folder and exposes ``update`` methods; what a
widget does is injected as a callback (the app owns the state), as mjviser does. The images
they show are drawn by ``web.images``; ``metric_curves`` and ``run_terms`` read what the
panels plot from a run's records.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import viser
import viser.uplot

from twin.palette import step_rgb
from twin.runlog import RunData
from web.images import heatmap_rgb, thumbnail_rgb, tsdf_slice_rgb

TOTAL = "total"


class TimelinePanel:
    """Step slider, play/pause, refresh and the run's status line, with any notices (a run
    directory deleted, a damaged file) on lines of their own below it."""

    def __init__(self, gui: viser.GuiApi, steps: int, on_step: Callable[[int], None],
                 on_play: Callable[[bool], None], on_refresh: Callable[[], None]) -> None:
        """Builds the timeline folder; the callbacks receive the new step / play state."""
        with gui.add_folder("Timeline"):
            self.status = gui.add_markdown("")
            self.slider = gui.add_slider("Step", min=0, max=max(steps - 1, 1), step=1,
                                         initial_value=0, disabled=steps < 2)
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.refresh = gui.add_button("Refresh run", icon=viser.Icon.REFRESH)
        self._playing = False
        self._info = ""
        self.notices: dict[str, str] = {}  # what is wrong, by source ("run", "steps", ...)
        self.slider.on_update(lambda _: on_step(int(self.slider.value)))

        def toggle(_: object) -> None:
            self.set_playing(not self._playing)
            on_play(self._playing)

        self.play.on_click(toggle)
        self.refresh.on_click(lambda _: on_refresh())

    def set_playing(self, playing: bool) -> None:
        """Shows the play or the pause button."""
        self._playing = playing
        self.play.label = "Pause" if playing else "Play"
        self.play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def show_runs(self, runs: Sequence[RunData]) -> None:
        """Status line: name, method, order, steps and status of each shown run."""
        lines = []
        for run in runs:
            cfg = run.run.get("config", {})
            lines.append(f"**{run.path.name}** — {cfg.get('method', '?')}, "
                         f"{cfg.get('order', '?')} — {len(run.steps)} steps — status "
                         f"**{run.run.get('status', '?')}**")
        self._info = "  \n".join(lines)
        self._show()

    def set_notice(self, source: str, text: str | None) -> None:
        """Shows ``text`` under the status line as the notice of ``source`` (replacing its
        last one); None takes the notice of ``source`` away."""
        if text is None:
            self.notices.pop(source, None)
        else:
            self.notices[source] = text
        self._show()

    def _show(self) -> None:
        lines = [self._info, *(f"⚠ {t}" for t in self.notices.values())]
        content = "  \n".join(line for line in lines if line)
        if self.status.content != content:  # unchanged: nothing sent to the browsers
            self.status.content = content

    def set_steps(self, steps: int) -> None:
        """Resizes the slider after a refresh."""
        self.slider.max = max(steps - 1, 1)
        self.slider.disabled = steps < 2


class TsdfPanel:
    """z-slice slider, the slice image and the near-surface toggle."""

    def __init__(self, gui: viser.GuiApi, nz: int, on_z: Callable[[int], None],
                 on_near: Callable[[bool], None], on_plane: Callable[[bool], None]) -> None:
        """Builds the TSDF folder for ``nz`` voxel layers."""
        with gui.add_folder("TSDF"):
            self.slider = gui.add_slider("z slice", min=0, max=max(nz - 1, 1), step=1,
                                         initial_value=0)
            self.height = gui.add_markdown("")
            self.image = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="TSDF slice",
                                       format="png")
            self.near = gui.add_checkbox("Near-surface voxels", False)
            self.plane = gui.add_checkbox("Slice plane in 3D", True)
        self.slider.on_update(lambda _: on_z(int(self.slider.value)))
        self.near.on_update(lambda _: on_near(bool(self.near.value)))
        self.plane.on_update(lambda _: on_plane(bool(self.plane.value)))

    def update(self, tsdf: np.ndarray | None, k: int, cell_z: float,
               truncation: float) -> np.ndarray | None:
        """Shows layer ``k`` of ``tsdf`` (None: the run stores none); returns its image."""
        self.height.content = f"layer {k}: z = {(k + 0.5) * cell_z * 100:.1f} cm"
        rgb = None
        if tsdf is None:
            self.height.content += " — this run stores no TSDF"
        else:
            rgb = tsdf_slice_rgb(tsdf, k, truncation)
            self.image.image = rgb
        self.image.visible = rgb is not None
        return rgb


class ScoresPanel:
    """Heat maps of one term over (x, y) per yaw, one image per buffered object."""

    def __init__(self, gui: viser.GuiApi, slots: int, terms: Sequence[str],
                 on_term: Callable[[str], None],
                 on_enlarge: Callable[[], None] | None = None) -> None:
        """Builds the scores folder with ``slots`` image rows, a term dropdown and a button
        that opens a map large (``on_enlarge``)."""
        with gui.add_folder("Candidate scores"):
            self.term = gui.add_dropdown("Term", [TOTAL, *terms], initial_value=TOTAL)
            self.enlarge = gui.add_button("Open large", icon=viser.Icon.MAXIMIZE)
            self.legend = gui.add_markdown("")
            self.images = [gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="",
                                         format="png", visible=False) for _ in range(slots)]
        self.term.on_update(lambda _: on_term(str(self.term.value)))
        self.enlarge.on_click(lambda _: on_enlarge() if on_enlarge is not None else None)

    def update(self, step: dict, arrays: dict[str, np.ndarray], term: str,
               container: dict) -> None:
        """Shows term ``term`` of every map of ``step`` (one image per buffered object)."""
        p = step.get("placement") or {}
        groups: dict[int, list[dict]] = {}
        for m in step.get("maps", []):
            groups.setdefault(int(m["key"].split("_")[0][1:]), []).append(m)
        prefix = "cost" if term == TOTAL else f"term_{term}"
        values = {m["key"]: _term_map(arrays, prefix, m["key"])
                  for ms in groups.values() for m in ms}
        finite = [v[np.isfinite(v)] for v in values.values() if v is not None]
        finite = [f for f in finite if f.size]
        vrange = (min(f.min() for f in finite), max(f.max() for f in finite)) if finite else (0, 1)
        c = container
        grid = (round(c["width"] / c["cell_xy"]), round(c["depth"] / c["cell_xy"]))
        for slot, image in enumerate(self.images):
            maps = [m for m in groups.get(slot, []) if values[m["key"]] is not None]
            if not maps:
                image.visible = False
                continue
            marks = [(p["ix"], p["iy"]) if p.get("buffer_index") == slot
                     and m["key"].endswith(f"_r{p['yaw_index']}") else None for m in maps]
            image.image = heatmap_rgb([values[m["key"]] for m in maps], grid, marks, vrange)
            chosen = " (chosen)" if p.get("buffer_index") == slot else ""
            poses = ", ".join(pose_text(m).removeprefix("yaw ") for m in maps)
            image.label = f"b{slot} {maps[0]['object']}{chosen} — yaw {poses}"
            image.visible = True
        self.legend.content = (
            f"**{term}**: {vrange[0]:.3g} (purple) … {vrange[1]:.3g} (yellow); "
            "grey = infeasible, red = chosen")


def pose_text(record: dict) -> str:
    """``"yaw 90°"``, or ``"yaw 90° lying"`` for a map of another resting pose (its record
    names the ``rest`` quaternion)."""
    return f"yaw {np.degrees(record['yaw']):.0f}°" + (" lying" if record.get("rest") else "")


def term_map(arrays: dict[str, np.ndarray], term: str, key: str) -> np.ndarray | None:
    """Map ``key`` of cost term ``term`` (or ``"total"``), infeasible positions inf."""
    return _term_map(arrays, "cost" if term == TOTAL else f"term_{term}", key)


def _term_map(arrays: dict[str, np.ndarray], prefix: str, key: str) -> np.ndarray | None:
    """One term's map with the positions infeasible in the total cost set to inf."""
    cost = arrays.get(f"cost_{key}")
    values = arrays.get(f"{prefix}_{key}")
    if cost is None or values is None:
        return None
    return np.where(np.isfinite(cost), values, np.inf)


WAITING_RGB = (150, 150, 150)
"""Thumbnail colour of a buffered object the step did not choose (it has no step yet)."""


def buffer_slot_rgb(step: dict, slot: int) -> tuple[int, int, int]:
    """Thumbnail colour of buffer slot ``slot`` at ``step``: the chosen object in the colour
    this step gives it in the scene and the video (:func:`twin.palette.step_rgb`), the
    others grey."""
    chosen = (step.get("placement") or {}).get("buffer_index")
    return step_rgb(int(step.get("index", 0))) if chosen == slot else WAITING_RGB


class BufferPanel:
    """The buffered objects of the selected step with thumbnails, and the one chosen."""

    def __init__(self, gui: viser.GuiApi, objects: dict, slots: int) -> None:
        """Builds the buffer folder with one thumbnail per buffer slot."""
        self._objects = objects
        self._thumbs: dict[tuple[str, tuple[int, int, int]], np.ndarray] = {}
        blank = np.full((64, 64, 3), 255, dtype=np.uint8)
        with gui.add_folder("Buffer"):
            self.table = gui.add_markdown("")
            self.images = [gui.add_image(blank, label=f"slot {i}", format="png")
                           for i in range(max(1, slots))]

    def _thumbnail(self, name: str, rgb: tuple[int, int, int]) -> np.ndarray:
        if (name, rgb) not in self._thumbs:
            self._thumbs[name, rgb] = thumbnail_rgb(name, self._objects.get(name, {}), rgb=rgb)
        return self._thumbs[name, rgb]

    def update(self, step: dict) -> None:
        """Shows the buffer of ``step``."""
        p = step.get("placement") or {}
        buffer = step.get("buffer", [])
        rows = ["| # | object | |", "|---|---|---|"]
        for i, name in enumerate(buffer):
            mark = f"**chosen**, cost {p['cost']:.2f}" if p.get("buffer_index") == i else ""
            rows.append(f"| {i} | {name} | {mark} |")
        if not p:
            rows.append("| | *no feasible placement* | |")
        failed = step.get("failed_objects") or []
        if failed:
            rows.append(f"\nfailed: {', '.join(failed)}")
        self.table.content = "\n".join(rows)
        for i, image in enumerate(self.images):
            image.visible = i < len(buffer)
            if i < len(buffer):
                image.image = self._thumbnail(buffer[i], buffer_slot_rgb(step, i))
                chosen = " (chosen)" if p.get("buffer_index") == i else ""
                image.label = f"{i}: {buffer[i]}{chosen}"


class MetricsPanel:
    """Packed volume and compactness over steps (uPlot) and the summary table."""

    def __init__(self, gui: viser.GuiApi) -> None:
        """Builds the metrics folder."""
        empty = (np.zeros(1), np.zeros(1))
        with gui.add_folder("Metrics"):
            self.volume = gui.add_uplot(empty, self._series("packed volume [L]", "#1f77b4"),
                                        title="Packed volume", aspect=2.0,
                                        scales=self._scales())
            self.compact = gui.add_uplot(empty, self._series("compactness", "#d62728"),
                                         title="Compactness", aspect=2.0,
                                         scales=self._scales())
            self.drift = gui.add_uplot(empty, self._series("drift [mm]", "#2ca02c"),
                                       title="Placement drift (physics, robot)", aspect=2.0,
                                       scales=self._scales())
            self.summary = gui.add_markdown("")

    @staticmethod
    def _scales() -> dict[str, viser.uplot.Scale]:
        return {"x": viser.uplot.Scale(time=False, auto=True)}

    @staticmethod
    def _series(label: str, stroke: str) -> tuple[viser.uplot.Series, ...]:
        return (viser.uplot.Series(label="step"),
                viser.uplot.Series(label=label, stroke=stroke, width=2))

    def update(self, curves: dict[str, np.ndarray], metrics: dict) -> None:
        """Shows the per-step curves and the run's metrics table."""
        x = curves["step"].astype(np.float64)
        if len(x) < 2:  # uPlot takes many seconds over a single point (no x range): two
            x = np.array([0.0, 1.0])
            curves = {k: np.repeat(curves[k][:1], 2) if len(curves[k]) else np.zeros(2)
                      for k in ("volume", "compactness", "drift")}
        self.volume.data = (x, curves["volume"] * 1000.0)
        self.compact.data = (x, curves["compactness"])
        self.drift.data = (x, curves["drift"] * 1000.0)
        rows = ["| metric | value |", "|---|---|"]
        rows += [f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
                 for k, v in metrics.items()]
        self.summary.content = "\n".join(rows)


def metric_curves(run: RunData) -> dict[str, np.ndarray]:
    """Packed volume [m^3], compactness and placement drift [m] per step, from the records."""
    c = run.run["container"]
    floor = float(c["width"]) * float(c["depth"])
    volume, top, vols, comps, drifts = 0.0, 0.0, [], [], []
    for step in run.steps:
        drifts.append(float((step.get("execution") or {}).get("position_drift", 0.0)))
        p = step.get("placement")
        if p and step.get("success", True):
            info = run.run["objects"].get(p["object_name"], {})
            volume += float(info.get("volume", 0.0))
            top = max(top, float(p["z"]) + float(info.get("extents", (0, 0, 0))[2]))
        vols.append(volume)
        comps.append(volume / (top * floor) if top > 0 else 0.0)
    return {"step": np.arange(len(vols)), "volume": np.array(vols),
            "compactness": np.array(comps), "drift": np.array(drifts)}


def run_terms(run: RunData) -> list[str]:
    """Names of the cost terms stored in a run's score maps."""
    return sorted({t for s in run.steps for m in s.get("maps", []) for t in m.get("terms", [])})
