"""The replay viewer: one viser server showing a run directory step by step.

``ReplayApp`` owns the server, the selected step / z-slice / term, the play thread and the
watch thread; ``web.scene`` draws, ``web.panels`` holds the widgets, ``web.scoremap`` the
enlarged score map and ``web.labels`` keeps the 3D labels apart on each browser's screen;
``web.view`` serves it from the command line.

A run still being written (another process's ``pack``) appears step by step: the watch
thread polls ``run.json`` and takes the steps whose step file reads back whole, so a step
whose record or arrays are still being written is never shown (the run writer writes the
arrays first, then the record, each atomically; a half-written ``run.json`` is skipped until
it is complete).

A run directory damaged while it is viewed keeps the viewer serving what it last read whole,
with a notice under the status line: the directory deleted, ``run.json`` missing or still
unreadable after :data:`UNREADABLE_AFTER` seconds, the run cut short, a step file missing
or damaged (its arrays stay on screen if they were read before). The notice goes once the
directory is whole again, and the run is followed from there.

Each browser's state (the view its camera last reported, which the 3D labels are laid out
for) is kept only while it is connected.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np
import viser

from twin.runlog import RunData, RunDirError, read_run
from web.labels import Camera, place_labels
from web.live import Stamp, complete_steps, file_stamp, run_stamp, watch
from web.panels import (
    TOTAL,
    BufferPanel,
    MetricsPanel,
    ScoresPanel,
    TimelinePanel,
    TsdfPanel,
    metric_curves,
    run_terms,
)
from web.robot import RobotView, frame_robot_camera, has_trajectory
from web.scene import COMPARE_GAP, RunScene, frame_camera
from web.scoremap import ScoreMapWindow

LABEL_INTERVAL = 0.25  # [s] between two label layouts while a browser's camera moves
UNREADABLE_AFTER = 2.0
"""[s] a ``run.json`` stays unreadable before it is reported (a writer that does not write
atomically leaves it half-written for a moment)."""


class ReplayApp:
    """A viser server replaying one run directory."""

    def __init__(self, run_dir: str | Path, host: str = "127.0.0.1", port: int = 0,
                 play_interval: float = 0.6, shadows: bool = True,
                 compare: str | Path | None = None, watch_interval: float | None = 0.5) -> None:
        """Reads the run (raising RunDirError on a bad one); ``start`` opens the server.

        Args:
            run_dir: the run directory.
            host: address to bind (loopback unless asked otherwise).
            port: TCP port; 0 picks a free one (see ``port`` after ``start``).
            play_interval: seconds between steps while playing.
            shadows: cast shadows (off is much faster with software WebGL).
            compare: a second run directory drawn beside the first (offset in +x), following
                the same step index; the panels show the first run.
            watch_interval: seconds between looks at ``run.json`` for new steps (None: only
                the refresh button re-reads the run).
        """
        self.run_dir = Path(run_dir)
        self.host, self._requested_port = host, port
        self.watch_interval = watch_interval
        self._checked = 0  # steps whose step files were found whole
        self._pending = False  # run.json lists a step whose file is not whole yet
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._stamps: dict[int, Stamp] = {}  # step files as they were when found whole
        self._damaged: dict[int, str] = {}  # listed steps whose files do not read: why
        self._unreadable_since: float | None = None  # time.monotonic(): run.json unreadable
        self.run = self._complete(read_run(self.run_dir))
        self.compare_dir = Path(compare) if compare is not None else None
        self.compare = read_run(self.compare_dir) if self.compare_dir is not None else None
        self.compare_scene: RunScene | None = None
        self.play_interval, self.shadows = play_interval, shadows
        self.selected_step, self.selected_z, self.term = 0, 0, TOTAL
        self.near_surface, self.slice_plane, self.playing = False, True, False
        self._rendered = False
        self.server: viser.ViserServer | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._player: threading.Thread | None = None
        self._watcher: threading.Thread | None = None
        self.camera: Camera | None = None  # the view the labels were last laid out for
        self._laid_out = 0.0  # time.monotonic() of the last label layout
        self._label_timer: threading.Timer | None = None
        self.score_window: ScoreMapWindow | None = None
        self._clients_lock = threading.Lock()
        self._views: dict[int, Camera | None] = {}  # client id -> the view it last reported

    def start(self) -> ReplayApp:
        """Starts the server, draws the scene and shows the last step."""
        server = viser.ViserServer(host=self.host, port=self._requested_port,
                                   label="sdfpack replay", verbose=False)
        self.server = server
        c = self.run.run["container"]
        # the controls sit beside the 3D view, docked right, not over it: nothing drawn
        # (labels, the bin's far corner) hides under the panel
        server.gui.configure_theme(control_width="medium")
        server.gui.main_panel.dock_right()
        server.scene.set_up_direction("+z")
        server.scene.configure_default_lights(cast_shadow=self.shadows)
        self.nz = max(1, round(float(c["height"]) / float(c["cell_z"])))
        self.scene = RunScene(server.scene, self.run)
        if self.compare is not None:
            self.compare_scene = RunScene(server.scene, self.compare, prefix="/compare",
                                          offset=(float(c["width"]) * COMPARE_GAP, 0.0, 0.0))
        frame_camera(server, self.scene.size, 1 if self.compare is None else 2)
        gui = server.gui
        self.timeline = TimelinePanel(gui, len(self.run.steps), self.select_step,
                                      self._set_playing, self.refresh)
        self.tsdf_panel = TsdfPanel(gui, self.nz, self.select_z, self.set_near_surface,
                                    self.set_slice_plane)
        buffer_size = int(self.run.run.get("config", {}).get("buffer_size", 1))
        slots = max([buffer_size, *(len(s.get("buffer", [])) for s in self.run.steps)])
        self.scores = ScoresPanel(gui, slots, run_terms(self.run), self.set_term,
                                  self.open_score_map)
        slots = int(self.run.run.get("config", {}).get("buffer_size", 5))
        self.buffer_panel = BufferPanel(gui, self.run.run.get("objects", {}), slots)
        self.metrics_panel = MetricsPanel(gui)
        self.robot: RobotView | None = None
        if has_trajectory(self.run):
            self.robot = RobotView(server.scene, gui, self.run, on_change=self._robot_frame)
            frame_robot_camera(server, self.scene.size)
        self.selected_z = min(self.nz - 1, round(0.02 / float(c["cell_z"])))
        self.tsdf_panel.slider.value = self.selected_z
        self._show_run_info()
        placed = [i for i, s in enumerate(self.run.steps) if s.get("placement")]
        self.select_step(placed[-1] if placed else max(len(self.run.steps) - 1, 0))
        server.on_client_connect(self._connected)
        server.on_client_disconnect(self._disconnected)
        self._player = threading.Thread(target=self._play_loop, daemon=True)
        self._player.start()
        if self.watch_interval is not None:
            self._watcher = threading.Thread(target=self._watch_loop, daemon=True)
            self._watcher.start()
        return self

    def stop(self) -> None:
        """Stops the play and watch threads and the server."""
        self._stop.set()
        if self._label_timer is not None:
            self._label_timer.cancel()
        for thread in (self._player, self._watcher):
            if thread is not None:
                thread.join(timeout=2.0)
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> ReplayApp:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """The bound TCP port (after ``start``)."""
        assert self.server is not None, "call start() first"
        return self.server.get_port()

    @property
    def url(self) -> str:
        """Address of the viewer page."""
        return f"http://{self.host}:{self.port}"

    @property
    def clients(self) -> list[int]:
        """Ids of the browsers connected now whose state the viewer keeps."""
        with self._clients_lock:
            return sorted(self._views)

    @property
    def watching(self) -> bool:
        """Whether the watch thread is following the run directory."""
        return self._watcher is not None and self._watcher.is_alive()

    def select_step(self, index: int) -> None:
        """Shows step ``index`` (clamped) in every view."""
        with self._lock:
            n = len(self.run.steps)
            index = int(np.clip(index, 0, max(n - 1, 0)))
            if self.timeline.slider.value != index and n > 1:
                self.timeline.slider.value = index  # runs the slider callback: renders
            if self.selected_step != index or not self._rendered:
                self._render_step(index)
                self.selected_step = index  # set once shown, so readers see a drawn step
                self._rendered = True

    def select_z(self, k: int) -> None:
        """Shows TSDF layer ``k`` (clamped) of the selected step."""
        with self._lock:
            self.selected_z = int(np.clip(k, 0, self.nz - 1))
            if self.tsdf_panel.slider.value != self.selected_z:
                self.tsdf_panel.slider.value = self.selected_z
            self._redraw()

    def set_term(self, term: str) -> None:
        """Shows cost term ``term`` (or ``"total"``) in the score heat maps."""
        with self._lock:
            self.term = term
            if self.scores.term.value != term:
                self.scores.term.value = term
            self._redraw(tsdf=False)

    def set_near_surface(self, on: bool) -> None:
        """Shows or hides the near-surface voxels (|tsdf| < 1 cell) of the selected step."""
        with self._lock:
            self.near_surface = on
            self._redraw()

    def set_slice_plane(self, on: bool) -> None:
        """Shows or hides the TSDF slice plane in the 3D scene."""
        with self._lock:
            self.slice_plane = on
            self._redraw()

    def _redraw(self, tsdf: bool = True) -> None:
        """Redraws the TSDF views or the score maps of the selected step."""
        assert self.server is not None
        try:
            arrays = self._arrays(self.selected_step)
        except RunDirError:  # a damaged step (its notice is shown): its records only
            arrays = {}
        with self.server.atomic():
            if tsdf:
                self._render_tsdf(arrays)
            else:
                step = self.run.steps[self.selected_step] if self.run.steps else {}
                self.scores.update(step, arrays, self.term, self.run.run["container"])
                self._update_score_window(step, arrays)

    def _complete(self, run: RunData) -> RunData:
        """``run`` with only its whole steps (:func:`web.live.complete_steps`)."""
        before = self._checked
        if len(run.steps) < before:  # the run was started again, or cut short
            self._cache.clear()
            self._stamps.clear()
            self._damaged.clear()
            if hasattr(self, "timeline"):  # said until the run changes again
                self.timeline.set_notice("cut", f"**run cut short or started again:** "
                                         f"run.json lists {len(run.steps)} steps, it listed "
                                         f"{before}")
            before = 0
        run, self._checked, self._pending = complete_steps(run, self._checked)
        for i in range(before, self._checked):
            self._stamps[i] = file_stamp(run.step_file(i))
        return run

    def refresh(self, quiet: bool = False) -> bool:
        """Re-reads the run directory (a run still being written) and adds the new steps
        whose step files are whole; returns whether anything changed.

        Args:
            quiet: an unreadable ``run.json`` (half-written by a writer that does not write
                atomically) is skipped without a message (the watch thread tries again).
        """
        with self._lock:
            try:
                read = read_run(self.run_dir)
            except (RunDirError, OSError, ValueError) as exc:
                now = time.monotonic()
                if self._unreadable_since is None:
                    self._unreadable_since = now
                if not quiet:
                    self.timeline.set_notice("run", f"**refresh failed:** {exc}")
                else:
                    self._pending = True  # look again at the next watch
                    if now - self._unreadable_since >= UNREADABLE_AFTER:
                        self.timeline.set_notice(
                            "run", f"**cannot read the run** (showing what was read last): "
                                   f"{exc}")
                return False
            self._unreadable_since = None
            self.timeline.set_notice("run", None)
            run = self._complete(read)
            if quiet and run.run == self.run.run and run.metrics == self.run.metrics:
                return False
            if len(run.steps) >= len(self.run.steps):
                self.timeline.set_notice("cut", None)
            at_end = self.selected_step >= len(self.run.steps) - 1
            self.run = run
            self.scene.sync(run)
            if self.robot is not None:
                self.robot.sync(run)
            if self.compare_scene is not None and self.compare_dir is not None:
                self.compare = read_run(self.compare_dir)
                self.compare_scene.sync(self.compare)
            self.timeline.set_steps(len(run.steps))
            self._show_run_info()
            self._rendered = False
            self.select_step(len(run.steps) - 1 if at_end else self.selected_step)
            return True

    def _watch_loop(self) -> None:
        """Looks at the run directory when ``run.json`` or a listed step file changes, goes
        or comes back (or a listed step file was not whole yet); never raises."""
        def changed() -> None:
            try:
                self._look()
            except Exception as exc:  # keep watching whatever one look met
                with contextlib.suppress(Exception):  # a server stopping: nobody to tell
                    self.timeline.set_notice("run", f"**refresh failed:** {exc}")

        def stamp() -> object:
            try:
                return run_stamp(self.run)
            except Exception:  # a record one cannot count steps of: look at it again
                return None

        watch(stamp, self.watch_interval or 0.5, self._stop, lambda: self._pending, changed)

    def _look(self) -> None:
        """One look of the watch thread: tells a deleted run directory or ``run.json``
        apart, looks at the step files that changed, then refreshes."""
        with self._lock:
            run_file = self.run_dir / "run.json"
            if not self.run_dir.is_dir():
                self.timeline.set_notice(
                    "run", f"**run directory deleted:** `{self.run_dir}` — showing the steps "
                           f"read before until it is back")
                return
            if not run_file.is_file():
                self.timeline.set_notice(
                    "run", f"**run.json is missing:** `{run_file}` — showing the steps read "
                           f"before")
                return
            self._check_step_files()
            self.refresh(quiet=True)
            self._show_damage()

    def _check_step_files(self) -> None:
        """Reads again the listed step files that changed since they were found whole: a
        damaged one is reported (its arrays stay in the cache if they were read), a whole
        one with new contents replaces what was read before."""
        steps = len(self.run.steps)
        for i in [i for i in self._damaged if i >= steps]:
            del self._damaged[i]
        for i in range(steps):
            stamp = file_stamp(self.run.step_file(i))
            if stamp == self._stamps.get(i):
                continue
            self._stamps[i] = stamp
            try:
                self.run.step_arrays(i)
            except RunDirError as exc:
                self._damaged[i] = str(exc)
                continue
            self._cache.pop(i, None)
            self._damaged.pop(i, None)
            if i == self.selected_step:
                self._rendered = False  # new contents, or whole again: draw the step again
                self.select_step(i)

    def _show_damage(self) -> None:
        """The notice of the listed steps whose files do not read (the selected one first)."""
        if not self._damaged:
            self.timeline.set_notice("steps", None)
            return
        first = self.selected_step if self.selected_step in self._damaged \
            else min(self._damaged)
        more = len(self._damaged) - 1
        self.timeline.set_notice(
            "steps", f"**step {first} is damaged:** {self._damaged[first]}"
                     + (f" (and {more} more step{'s' * (more > 1)})" if more else ""))

    def open_score_map(self) -> None:
        """Opens the selected step's score map large (or redraws the open window)."""
        assert self.server is not None
        with self._lock:
            if self.score_window is None:
                self.score_window = ScoreMapWindow(self.server.gui,
                                                   lambda: self._redraw(tsdf=False),
                                                   self.close_score_map)
            self._redraw(tsdf=False)

    def close_score_map(self) -> None:
        """Closes the enlarged score map."""
        with self._lock:
            if self.score_window is not None:
                self.score_window.remove()
                self.score_window = None

    def _update_score_window(self, step: dict, arrays: dict[str, np.ndarray]) -> None:
        if self.score_window is not None:
            self.score_window.show(step, arrays, self.term, self.run.run["container"])

    async def _connected(self, client: viser.ClientHandle) -> None:
        """A browser connected: lay the labels out for its camera whenever it moves.

        Async, as is ``_disconnected``: both run on viser's event loop in the order they
        happen, so a browser that leaves at once is not registered after it left."""
        with self._clients_lock:
            self._views[client.client_id] = None
        client.camera.on_update(self._camera_moved)

    async def _disconnected(self, client: viser.ClientHandle) -> None:
        """A browser left: forget its state (its camera callbacks go with its handle)."""
        with self._clients_lock:
            self._views.pop(client.client_id, None)

    def _camera_moved(self, camera: viser.CameraHandle) -> None:
        """A browser's camera moved: lays the labels out for it, at most every
        :data:`LABEL_INTERVAL` seconds (a timer takes the last move)."""
        view = Camera.of(camera)
        with self._clients_lock:
            client = camera.client.client_id
            if client not in self._views:
                return  # a move that arrives after its browser left
            self._views[client] = view
        with self._lock:
            if self.camera is not None and view.close_to(self.camera):
                return
            self.camera = view
            wait = self._laid_out + LABEL_INTERVAL - time.monotonic()
            if wait > 0:
                if self._label_timer is None or not self._label_timer.is_alive():
                    self._label_timer = threading.Timer(wait, self._labels_due)
                    self._label_timer.daemon = True
                    self._label_timer.start()
                return
            self._labels_due()

    def _labels_due(self) -> None:
        with self._lock:
            self._laid_out = time.monotonic()
            if self.server is not None:
                with self.server.atomic():
                    self.layout_labels()

    def layout_labels(self) -> None:
        """Moves the labels of every shown run apart on the last reported screen."""
        if self.camera is not None:
            scenes = [self.scene] + ([self.compare_scene] if self.compare_scene else [])
            place_labels(scenes, self.camera)

    def _arrays(self, index: int) -> dict[str, np.ndarray]:
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        if not 0 <= index < len(self.run.steps):
            return {}
        arrays = self.run.step_arrays(index)
        self._damaged.pop(index, None)
        self._cache[index] = arrays
        while len(self._cache) > 4:
            self._cache.popitem(last=False)
        return arrays

    def _show_run_info(self) -> None:
        runs = [self.run] + ([self.compare] if self.compare is not None else [])
        self.timeline.show_runs(runs)
        self.metrics_panel.update(metric_curves(self.run), self.run.metrics)

    def _render_step(self, index: int) -> None:
        try:
            arrays = self._arrays(index)
        except RunDirError as exc:  # the step's records are drawn; its arrays are not there
            self._damaged[index] = str(exc)
            self._stamps[index] = file_stamp(self.run.step_file(index))  # looked at again
            arrays = {}                                                  # once it changes
        self._show_damage()
        step = self.run.steps[index] if self.run.steps else {}
        assert self.server is not None
        with self.server.atomic():
            self.scene.show_step(index, self.scene.settled_poses(index, arrays))
            self.scene.show_cloud(arrays.get("cloud"))
            if self.compare_scene is not None:
                self.compare_scene.show_step(min(index, len(self.compare_scene.run.steps) - 1))
            self._render_tsdf(arrays)
            self.scores.update(step, arrays, self.term, self.run.run["container"])
            self._update_score_window(step, arrays)
            self.buffer_panel.update(step)
            if self.robot is not None:
                self.robot.show_step(index)
            self.layout_labels()

    def _robot_frame(self) -> None:
        """The robot's frame slider moved: poses the arm at that trajectory frame."""
        assert self.server is not None
        with self._lock, self.server.atomic():
            if self.robot is not None:
                self.robot.show_frame(self.robot.frame)

    def _render_tsdf(self, arrays: dict[str, np.ndarray]) -> None:
        tsdf = arrays.get("tsdf")
        k = min(self.selected_z, tsdf.shape[2] - 1) if tsdf is not None else self.selected_z
        trunc = float(self.run.run.get("config", {}).get("truncation", 5.0))
        rgb = self.tsdf_panel.update(tsdf, k, float(self.run.run["container"]["cell_z"]), trunc)
        self.scene.show_tsdf(tsdf, k, rgb if self.slice_plane else None, self.near_surface)

    def _set_playing(self, playing: bool) -> None:
        self.playing = playing
        self.timeline.set_notice("play", None)
        if playing and self.selected_step >= len(self.run.steps) - 1:
            self.select_step(0)

    def _play_loop(self) -> None:
        while not self._stop.wait(self.play_interval):
            if not self.playing:
                continue
            try:
                if self.selected_step >= len(self.run.steps) - 1:
                    self.playing = False
                    self.timeline.set_playing(False)
                    continue
                self.select_step(self.selected_step + 1)
            except Exception as exc:  # keep the thread; stop playing and say why
                self.playing = False
                with contextlib.suppress(Exception):  # a server stopping: nobody to tell
                    self.timeline.set_playing(False)
                    self.timeline.set_notice("play", f"**playing stopped:** {exc}")
