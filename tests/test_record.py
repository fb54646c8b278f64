"""``sdfpack record``: headless MP4 / GIF of a robot run, decoded and checked frame by frame."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import mujoco
import numpy as np
import pytest
from rich.console import Console

from planner.errors import InvalidInputError
from sdfpack.record import (
    add_record_arguments,
    parse_size,
    record,
    run_objects,
    run_record,
    video_options,
)
from twin import render
from twin.cell import CameraSpec, Cell
from twin.inset import colour_map, paste_inset, run_insets
from twin.lowpoly import VISUAL_GROUP
from twin.render import FrameRenderer
from twin.replay import build_replay_model, frame_indices, load_trajectory
from twin.runlog import RunDirError, read_run
from twin.video import VideoError, VideoOptions

ROOT = Path(__file__).resolve().parents[1]
SEQUENCE = {"seed": 0, "objects": ["shoe_box", "soda_can", "tea_box"],
            "sequences": [["shoe_box", "soda_can", "tea_box"]]}


def _pack(tmp: Path, env: dict, *args: str) -> None:
    result = subprocess.run([sys.executable, "-m", "sdfpack.cli", "pack", *args], cwd=ROOT,
                            env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    """A robot run of three convex built-ins (no CoACD time) and a short geometric run."""
    tmp = tmp_path_factory.mktemp("record")
    cache = tmp / "cache"
    env = {**os.environ, "SDFPACK_CACHE": str(cache), "MUJOCO_GL": "egl"}
    (tmp / "seq.json").write_text(json.dumps(SEQUENCE))
    _pack(tmp, env, "--mode", "robot", "--sequence", f"{tmp / 'seq.json'}:0",
          "--out", str(tmp / "robot"))
    _pack(tmp, env, "--mode", "geometric", "--length", "5", "--out", str(tmp / "geometric"))
    previous = os.environ.get("SDFPACK_CACHE")
    os.environ["SDFPACK_CACHE"] = str(cache)  # record() reads objects through the same cache
    yield tmp
    if previous is None:
        os.environ.pop("SDFPACK_CACHE", None)
    else:
        os.environ["SDFPACK_CACHE"] = previous


def _expected_frames(run_dir: Path, fps: float, speed: float) -> int:
    times, _ = load_trajectory(read_run(run_dir))
    return int(np.floor((times[-1] - times[0]) * fps / speed)) + 1


def _record_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_record_arguments(parser)
    return parser.parse_args(list(argv))


def test_mp4_frames_size_motion_and_content(runs: Path) -> None:
    out = runs / "demo.mp4"
    args = _record_args(str(runs / "robot"), "-o", str(out), "--size", "320x240",
                        "--fps", "10", "--speed", "8")
    assert run_record(args, Console(quiet=True)) == 0
    frames = iio.imread(out)
    expected = _expected_frames(runs / "robot", 10, 8)
    assert abs(len(frames) - expected) <= 1
    assert frames.shape[1:] == (240, 320, 3)
    assert frames[0].std() > 5
    assert len(np.unique(frames[len(frames) // 2].reshape(-1, 3) // 8, axis=0)) > 50
    change = np.abs(frames[0].astype(float) - frames[-1].astype(float)).mean()
    assert change > 1.0
    assert not list(runs.glob(".demo.tmp*")), "temporary file left behind"


def test_gif_is_deterministic(runs: Path) -> None:
    options = VideoOptions(camera="overview", fps=5, width=160, height=120, speed=16)
    first, second = runs / "a.gif", runs / "b.gif"
    count = record(runs / "robot", first, options)
    record(runs / "robot", second, options)
    assert first.read_bytes() == second.read_bytes()
    frames = iio.imread(first)
    assert len(frames) == count
    assert abs(count - _expected_frames(runs / "robot", 5, 16)) <= 1
    assert frames.shape[1:3] == (120, 160)


def test_views_show_the_container(runs: Path) -> None:
    run = read_run(runs / "robot")
    _, qpos = load_trajectory(run)
    cell, model = build_replay_model(run, run_objects(run), qpos.shape[1], (320, 240))
    container = model.body("container").id
    for geom in range(model.ngeom):
        if model.geom_bodyid[geom] == container:
            model.geom_rgba[geom] = (1.0, 0.0, 1.0, 1.0)
    for camera in ("overview", "top", "robot", "all"):
        renderer = FrameRenderer(cell, model, VideoOptions(camera=camera, width=320, height=240))
        frame = renderer.render(qpos[0], "").astype(int)
        renderer.close()
        magenta = (frame[..., 0] > 120) & (frame[..., 2] > 120) & (frame[..., 1] < 60)
        assert magenta.mean() > 0.02, camera


def test_robot_view_follows_the_tool(runs: Path) -> None:
    """The ``robot`` camera follows the tool: the tool stays in the picture while the arm
    moves, and the picture changes with it."""
    cell, model, qpos = _replay(runs)
    tool = model.body("panda/tool/suction_tool").id
    for geom in range(model.ngeom):
        if model.geom_bodyid[geom] == tool:
            model.geom_rgba[geom] = (0.0, 1.0, 0.0, 1.0)
    renderer = FrameRenderer(cell, model, VideoOptions(camera="robot", width=320, height=240))
    frames = [renderer.render(qpos[i], "").astype(int) for i in (0, len(qpos) // 3,
                                                                 2 * len(qpos) // 3)]
    renderer.close()
    for frame in frames:
        green = (frame[..., 1] > 150) & (frame[..., 0] < 80) & (frame[..., 2] < 80)
        assert green.mean() > 0.002
    assert np.abs(frames[0] - frames[1]).mean() > 1.0


def test_frame_indices_follow_speed() -> None:
    times = np.arange(0.0, 10.0, 0.05)
    indices = frame_indices(times, fps=10, speed=2)
    assert len(indices) == int(np.floor(times[-1] * 5)) + 1
    assert np.allclose(times[indices], np.arange(len(indices)) * 0.2, atol=0.026)
    assert np.all(np.diff(indices) > 0)


def test_missing_and_truncated_run(runs: Path, tmp_path: Path) -> None:
    options = VideoOptions(width=160, height=120)
    with pytest.raises(RunDirError, match=r"run\.json is missing"):
        record(tmp_path / "nowhere", tmp_path / "x.mp4", options)
    broken = tmp_path / "broken"
    shutil.copytree(runs / "robot", broken)
    text = (broken / "run.json").read_text()
    (broken / "run.json").write_text(text[: len(text) // 2])
    with pytest.raises(RunDirError, match="unreadable"):
        record(broken, tmp_path / "x.mp4", options)
    assert not (tmp_path / "x.mp4").exists()


def test_geometric_run_has_no_trajectory(runs: Path, tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match="run has no trajectory: record needs a physics"):
        record(runs / "geometric", tmp_path / "x.mp4", VideoOptions(width=160, height=120))


def test_replay_rebuilds_the_cameras_the_run_recorded(runs: Path, tmp_path: Path) -> None:
    run = read_run(runs / "robot")
    _, qpos = load_trajectory(run)
    objects = run_objects(run)
    cell, model = build_replay_model(run, objects, qpos.shape[1], (320, 240))
    assert cell.camera == CameraSpec.from_record(run.run["camera"]) == CameraSpec()
    old = tmp_path / "old"
    shutil.copytree(runs / "robot", old)
    recorded = json.loads((old / "run.json").read_text())
    del recorded["camera"]  # as runs before the camera options: their D435
    (old / "run.json").write_text(json.dumps(recorded))
    cell, model = build_replay_model(read_run(old), objects, qpos.shape[1], (320, 240))
    assert cell.camera == CameraSpec.d435()
    assert model.cam(Cell.CAMERA).fovy[0] == pytest.approx(58.0)
    recorded["camera"] = {"width": "wide"}
    (old / "run.json").write_text(json.dumps(recorded))
    with pytest.raises(RunDirError, match="bad camera record"):
        build_replay_model(read_run(old), objects, qpos.shape[1], (320, 240))


def test_other_cell_layout(runs: Path, tmp_path: Path) -> None:
    moved = tmp_path / "moved"
    shutil.copytree(runs / "robot", moved)
    run = json.loads((moved / "run.json").read_text())
    first = next(iter(run["bodies"]))
    run["bodies"][first]["qposadr"] += 1
    (moved / "run.json").write_text(json.dumps(run))
    with pytest.raises(RunDirError, match="another cell layout"):
        record(moved, tmp_path / "x.mp4", VideoOptions(width=160, height=120))


@pytest.mark.parametrize("argv, message", [
    (("--size", "abc"), "is not WIDTHxHEIGHT"),
    (("--size", "321x240"), "even"),
    (("--fps", "0"), "--fps"),
    (("--fps", "ten"), "not a number"),
    (("--speed", "-1"), "--speed"),
    (("--camera", "drone"), "Available: overview, top, robot, all"),
    (("-o", "demo.avi"), "must end in .mp4 or .gif"),
])
def test_bad_options(runs: Path, argv: tuple[str, ...], message: str) -> None:
    args = _record_args(str(runs / "robot"), "--size", "160x120", *argv)
    with pytest.raises(InvalidInputError, match=message):
        run_record(args, Console(quiet=True))


def test_renderer_failure_suggests_osmesa(runs: Path, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    def no_context(*args, **kwargs):
        raise RuntimeError("eglInitialize failed")

    monkeypatch.setattr(render.mujoco, "Renderer", no_context)
    with pytest.raises(VideoError, match="try MUJOCO_GL=osmesa"):
        record(runs / "robot", tmp_path / "x.mp4", VideoOptions(width=160, height=120))
    assert not list(tmp_path.iterdir())


def test_parse_size() -> None:
    assert parse_size("1280x720") == (1280, 720)
    with pytest.raises(InvalidInputError):
        parse_size("1280")


def test_shadows_and_antialias_flags() -> None:
    assert video_options(_record_args("run", "--shadows")).shadows is True
    assert video_options(_record_args("run", "--antialias")).antialias is True
    assert video_options(_record_args("run")) == VideoOptions()
    assert not VideoOptions().shadows and not VideoOptions().antialias


def _replay(runs: Path) -> tuple:
    run = read_run(runs / "robot")
    _, qpos = load_trajectory(run)
    cell, model = build_replay_model(run, run_objects(run), qpos.shape[1], (320, 240))
    return cell, model, qpos


def test_antialias_sets_multisampling_and_smooths_edges(runs: Path) -> None:
    cell, model, qpos = _replay(runs)
    frames = {}
    for antialias in (False, True):
        renderer = FrameRenderer(cell, model, VideoOptions(width=320, height=240,
                                                           antialias=antialias))
        assert model.vis.quality.offsamples == (render.MULTISAMPLES if antialias else 0)
        frames[antialias] = renderer.render(qpos[-1], "").astype(int)
        renderer.close()
    colours = {k: len(np.unique(f.reshape(-1, 3), axis=0)) for k, f in frames.items()}
    assert colours[True] > 1.2 * colours[False], colours  # blended edge pixels
    diff = np.abs(frames[True] - frames[False]).max(axis=-1)
    assert diff.mean() < 5.0 and (diff > 0).mean() < 0.5  # the same picture


def test_shadow_map_covers_the_cell(runs: Path) -> None:
    cell, model, _ = _replay(runs)
    assert model.stat.extent > 5.0  # the parking spots stretch the model
    FrameRenderer(cell, model, VideoOptions(width=320, height=240)).close()
    assert model.stat.extent * model.vis.map.shadowclip == pytest.approx(render.SHADOW_HALF_WIDTH)
    assert model.vis.quality.shadowsize == render.SHADOW_SIZE
    assert model.stat.extent * model.vis.map.zfar == pytest.approx(render.DEPTH_RANGE)


def test_skybox_only_where_a_view_sees_the_sky(runs: Path) -> None:
    cell, model, qpos = _replay(runs)
    sky = mujoco.mjtRndFlag.mjRND_SKYBOX
    for camera in ("overview", "top", "robot", "all"):
        renderer = FrameRenderer(cell, model, VideoOptions(camera=camera, width=320,
                                                           height=240))
        assert bool(renderer._renderer.scene.flags[sky]) == (camera in ("top", "all")), camera
        renderer.close()
    renderer = FrameRenderer(cell, model, VideoOptions(width=320, height=240))
    without = renderer.render(qpos[-1], "")
    renderer._renderer.scene.flags[sky] = True
    assert np.array_equal(renderer.render(qpos[-1], ""), without)  # no sky to miss
    renderer.close()


def test_parked_bodies_are_not_drawn_and_not_missed(runs: Path) -> None:
    cell, model, qpos = _replay(runs)
    renderer = FrameRenderer(cell, model, VideoOptions(width=320, height=240))
    culled = renderer.render(qpos[0], "step 0")
    groups = model.geom_group[renderer._objects]
    assert (groups == render.HIDDEN_GROUP).any() and (groups == VISUAL_GROUP).any()
    renderer._objects = renderer._objects[:0]  # now draw every body
    model.geom_group[model.geom_group == render.HIDDEN_GROUP] = VISUAL_GROUP
    assert np.array_equal(renderer.render(qpos[0], "step 0"), culled)
    renderer.close()


def test_inset_shows_the_heightmap_and_the_cost_map_of_each_step(runs: Path,
                                                                  tmp_path: Path) -> None:
    run = read_run(runs / "robot")
    insets = run_insets(run, 60)
    assert len(insets) == len(run.steps) and all(i is not None for i in insets)
    for inset, step in zip(insets, run.steps, strict=True):
        assert inset.shape[0] == 60 and inset.shape[1] > 120  # two panels side by side
        cost = inset[:, -60:].reshape(-1, 3)
        assert (cost == (90, 90, 90)).all(axis=1).any()  # infeasible positions in grey
        assert (cost == (255, 255, 255)).all(axis=1).any(), step["placement"]  # the choice
    plain, framed = tmp_path / "plain.gif", tmp_path / "inset.gif"
    options = dict(camera="overview", fps=4, width=320, height=240, speed=16)
    record(runs / "robot", plain, VideoOptions(**options))
    record(runs / "robot", framed, VideoOptions(**options, inset=True))
    a, b = iio.imread(plain).astype(int), iio.imread(framed).astype(int)
    corner = (slice(None), slice(-70, None), slice(-140, None))
    assert np.abs(a[corner] - b[corner]).mean() > 10  # the inset is drawn there
    assert np.abs(a[:, :100, :100] - b[:, :100, :100]).mean() < 1  # and only there


def test_colour_map_spans_dark_to_bright_and_greys_the_infinite() -> None:
    rgb = colour_map(np.array([0.0, 0.5, 1.0, np.inf]), 0.0, 1.0)
    assert rgb[0].sum() < rgb[1].sum() < rgb[2].sum()
    assert tuple(rgb[3]) == (90, 90, 90)
    assert paste_inset(np.zeros((10, 10, 3), np.uint8), np.ones((40, 40, 3), np.uint8)).max() == 0


def test_a_broken_egl_falls_back_to_osmesa_or_says_neither_works(runs: Path,
                                                                  tmp_path: Path) -> None:
    out = tmp_path / "fallback.gif"
    env = {**os.environ, "MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "99"}  # EGL cannot start
    result = subprocess.run([sys.executable, "-m", "sdfpack.cli", "record", str(runs / "robot"),
                             "-o", str(out), "--size", "160x120", "--fps", "2", "--speed", "30"],
                            env=env, capture_output=True, text=True, timeout=300)
    assert "trying MUJOCO_GL=osmesa" in result.stdout
    if result.returncode == 0:  # a machine with libOSMesa renders with it
        assert len(iio.imread(out)) > 1
    else:
        assert result.returncode == 2, result.stderr
        assert "neither MUJOCO_GL=egl nor MUJOCO_GL=osmesa" in result.stderr
        assert "Traceback" not in result.stderr and not out.exists()
