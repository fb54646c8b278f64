"""The replay viewer (web): run directory errors, step selection and a real Chromium session.

The browser test drives viser's own page in headless Chromium (Playwright, system
``/usr/bin/chromium``): it moves the step and z-slice sliders with the keyboard, checks the
server-side selection and that the rendered page changed. Screenshots stay in the test's
artefact folder; with ``SDFPACK_UPDATE_SCREENSHOTS=1`` two of them replace the README's
``docs/screenshots/``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from browser import open_page
from rich.console import Console

from twin.runlog import RunDirError, read_run
from web.app import ReplayApp
from web.images import CHOSEN_RGB, INFEASIBLE_RGB, heatmap_rgb
from web.view import add_view_arguments, run_view

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small geometric run written by ``sdfpack pack``."""
    out = tmp_path_factory.mktemp("web") / "run"
    subprocess.run([sys.executable, "-m", "sdfpack.cli", "pack", "--mode", "geometric",
                    "--order", "controllable", "--length", "15", "--out", str(out)],
                   check=True, cwd=ROOT, capture_output=True, timeout=120)
    return out


@pytest.fixture
def app(run_dir: Path) -> Iterator[ReplayApp]:
    """A started viewer on a free loopback port, always stopped."""
    viewer = ReplayApp(run_dir, port=0, shadows=False)  # shadows: slow in software GL
    try:
        viewer.start()
        yield viewer
    finally:
        viewer.stop()


def _view(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    parser = argparse.ArgumentParser()
    add_view_arguments(parser)
    code = run_view(parser.parse_args([str(path), "--port", "0"]), Console(file=io.StringIO()))
    return code, capsys.readouterr().err


def test_missing_run_dir_is_one_line_error(tmp_path: Path, capsys) -> None:
    code, err = _view(tmp_path / "nope", capsys)
    assert code == 2
    assert err.count("\n") == 1 and "run.json is missing" in err


def test_truncated_and_old_runs_are_errors(run_dir: Path, tmp_path: Path, capsys) -> None:
    cut = tmp_path / "cut"
    shutil.copytree(run_dir, cut)
    text = (cut / "run.json").read_text()
    (cut / "run.json").write_text(text[: len(text) // 2])
    code, err = _view(cut, capsys)
    assert code == 2 and "unreadable" in err and err.count("\n") == 1
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    (old / "run.json").write_text(json.dumps({**json.loads(text), "version": 0}))
    code, err = _view(old, capsys)
    assert code == 2 and "format version 0" in err
    with pytest.raises(RunDirError, match="container"):
        (old / "run.json").write_text(json.dumps({**json.loads(text), "container": None}))
        ReplayApp(old)


def test_binds_loopback_by_default(app: ReplayApp) -> None:
    parser = argparse.ArgumentParser()
    add_view_arguments(parser)
    assert parser.parse_args(["x"]).host == "127.0.0.1"
    assert app.host == "127.0.0.1" and app.server is not None
    assert app.server.get_host() == "127.0.0.1" and app.port > 0


def test_select_step_toggles_placed_objects(app: ReplayApp) -> None:
    placed = [i for i, s in enumerate(app.run.steps) if s.get("placement")]
    assert len(app.scene.placed) == len(app.run.steps)
    names = {app.run.steps[i]["placement"]["object_name"] for i in placed}
    assert set(app.scene.placed_nodes) == names  # one batched mesh (one upload) per type
    assert app.robot is None  # a geometric run draws no robot
    app.select_step(0)
    assert app.selected_step == 0 and app.scene.visible_placed == placed[:1]
    app.select_step(5)
    assert app.scene.visible_placed == [i for i in placed if i <= 5]
    assert app.timeline.slider.value == 5
    ghosts = app.scene.ghost_candidates(5)
    chosen = app.run.steps[5]["placement"]
    assert ghosts and all(g["rank"] > 1 for g in ghosts)
    assert all((g["object_name"], g["yaw_index"], g["ix"], g["iy"]) != (
        chosen["object_name"], chosen["yaw_index"], chosen["ix"], chosen["iy"]) for g in ghosts)
    app.select_step(10_000)
    assert app.selected_step == len(app.run.steps) - 1
    assert app.scene.visible_placed == placed
    app.select_z(40)
    assert app.selected_z == 40 and app.tsdf_panel.slider.value == 40
    app.set_term("height")
    assert app.scores.legend.content.startswith("**height**")


def test_running_run_refreshes(run_dir: Path, tmp_path: Path) -> None:
    live = tmp_path / "live"
    shutil.copytree(run_dir, live)
    full = (live / "run.json").read_text()
    run = json.loads(full)

    def write(steps: int) -> None:
        (live / "run.json").write_text(json.dumps({**run, "status": "running",
                                                   "steps": run["steps"][:steps]}))

    write(0)
    viewer = ReplayApp(live, port=0)
    try:
        viewer.start()  # a run with no step yet shows the empty container
        assert viewer.scene.placed == [] and viewer.selected_step == 0
        assert "running" in viewer.timeline.status.content
        write(4)
        viewer.refresh()
        assert len(viewer.scene.placed) == 4 and viewer.selected_step == 3
        viewer.select_step(1)
        (live / "run.json").write_text(full)
        viewer.refresh()
        assert len(viewer.scene.placed) == len(run["steps"])
        assert viewer.selected_step == 1  # not at the end: the selection stays
        assert viewer.timeline.slider.max == len(run["steps"]) - 1
        assert "finished" in viewer.timeline.status.content
        (live / "run.json").write_text("{")
        viewer.refresh()  # a broken file mid-run: message, no crash
        assert "refresh failed" in viewer.timeline.status.content
    finally:
        viewer.stop()


def test_play_and_compare(run_dir: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    shutil.copytree(run_dir, other)
    run = json.loads((other / "run.json").read_text())
    (other / "run.json").write_text(json.dumps({**run, "steps": run["steps"][:3]}))
    viewer = ReplayApp(run_dir, port=0, play_interval=0.5, compare=other)
    try:
        viewer.start()
        assert viewer.compare_scene is not None
        viewer.select_step(1)
        assert viewer.compare_scene.visible_placed == [
            i for i in range(2) if run["steps"][i].get("placement")]
        viewer.select_step(len(run["steps"]) - 1)  # past the compared run's end: its last step
        assert viewer.compare_scene.visible_placed == [
            i for i in range(3) if run["steps"][i].get("placement")]
        viewer.timeline.play.value = True  # what a click does: the callback starts playing
        assert viewer.playing and viewer.selected_step == 0  # at the end: rewinds first
        assert viewer.timeline.play.label == "Pause"
        viewer.play_interval = 0.02
        assert _wait(lambda: not viewer.playing, timeout=10.0)
        assert viewer.selected_step == len(run["steps"]) - 1
    finally:
        viewer.stop()


def test_heatmap_marks_infeasible_and_chosen() -> None:
    values = np.array([[1.0, np.inf], [np.nan, 2.0]], dtype=np.float32)
    image = heatmap_rgb([values], (3, 3), [(2, 2)], (1.0, 2.0), scale=4)
    assert image.shape == (12, 12, 3)

    def pixel(x: int, y: int) -> np.ndarray:  # centre of cell (x, y); rows are y descending
        return image[(2 - y) * 4 + 2, x * 4 + 2]

    assert (pixel(0, 1) == INFEASIBLE_RGB).all() and (pixel(1, 0) == INFEASIBLE_RGB).all()
    assert not (pixel(0, 0) == INFEASIBLE_RGB).all() and not (pixel(0, 0) == CHOSEN_RGB).all()
    assert (pixel(1, 1) == CHOSEN_RGB).all()  # the ring around the chosen cell (2, 2)
    assert (pixel(2, 2) == 255).all()  # the chosen cell itself keeps its colour (padding)

# ----------------------------------------------------------------------------- browser


def _wait(predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def _changed_fraction(a: bytes, b: bytes) -> float:
    from PIL import Image

    x = np.asarray(Image.open(io.BytesIO(a)).convert("RGB"), dtype=np.int16)
    y = np.asarray(Image.open(io.BytesIO(b)).convert("RGB"), dtype=np.int16)
    return float(np.mean(np.abs(x - y).max(axis=2) > 16))


def test_browser_sliders_drive_the_server(app: ReplayApp, tmp_path: Path) -> None:
    artefacts = tmp_path / "screens"
    artefacts.mkdir()
    with open_page(app.url) as page:
        sliders = page.locator("[role=slider]")
        sliders.nth(1).wait_for(timeout=30_000)
        last = app.selected_step
        assert _wait(lambda: sliders.nth(0).get_attribute("aria-valuenow") == str(last))
        close = page.locator(".mantine-Notification-closeButton")
        if close.count():
            close.first.click(timeout=60_000)  # a busy machine's software WebGL is slow
        time.sleep(2.0)  # meshes and images arrive, the first frames render
        final = page.screenshot(path=str(artefacts / "final.png"))

        sliders.nth(0).focus()
        page.keyboard.press("Home")
        for _ in range(3):
            page.keyboard.press("ArrowRight")
        assert _wait(lambda: app.selected_step == 3), app.selected_step
        assert app.scene.visible_placed == [
            i for i, s in enumerate(app.run.steps[:4]) if s.get("placement")]
        time.sleep(1.0)
        step3 = page.screenshot(path=str(artefacts / "step3.png"))
        assert _changed_fraction(final, step3) > 0.005

        z0 = app.selected_z
        sliders.nth(1).focus()
        for _ in range(15):
            page.keyboard.press("ArrowRight")
        assert _wait(lambda: app.selected_z == z0 + 15), app.selected_z
        time.sleep(1.0)
        zshot = page.screenshot(path=str(artefacts / "step3_z.png"))
        assert _changed_fraction(step3, zshot) > 0.001

        app.select_step(1)  # server -> client
        assert _wait(lambda: sliders.nth(0).get_attribute("aria-valuenow") == "1")
    if os.environ.get("SDFPACK_UPDATE_SCREENSHOTS") == "1":
        shots = ROOT / "docs" / "screenshots"
        shots.mkdir(parents=True, exist_ok=True)
        shutil.copy(artefacts / "final.png", shots / "replay_final.png")
        shutil.copy(artefacts / "step3_z.png", shots / "replay_step_tsdf.png")


def test_buffer_thumbnails_and_drift_curve(run_dir: Path) -> None:
    from twin.palette import step_rgb
    from web.images import thumbnail_rgb
    from web.panels import WAITING_RGB, buffer_slot_rgb, metric_curves

    run = read_run(run_dir)
    step = run.steps[0]
    name = step["buffer"][0]
    thumb = thumbnail_rgb(name, run.run["objects"][name])
    assert thumb.shape == (64, 64, 3) and thumb.dtype == np.uint8
    assert (thumb < 250).any() and (thumb == 255).any()  # the object on a white ground
    chosen = step["placement"]["buffer_index"]
    colour = buffer_slot_rgb(step, chosen)
    assert colour == step_rgb(step["index"])  # the colour scene and video give it
    assert all(buffer_slot_rgb(step, i) == WAITING_RGB
               for i in range(len(step["buffer"])) if i != chosen)
    tinted = thumbnail_rgb(name, run.run["objects"][name], rgb=colour).reshape(-1, 3)
    body = tinted[(tinted != 255).any(axis=1)].astype(float)
    ratios = body / np.asarray(colour, dtype=float)  # one shade per pixel, all channels
    assert np.allclose(ratios, ratios[:, :1], atol=0.02)
    curves = metric_curves(run)
    assert curves["drift"].shape == curves["volume"].shape  # zeros in geometric runs
    assert not curves["drift"].any()
