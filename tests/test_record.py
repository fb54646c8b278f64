"""``sdfpack record``: headless MP4 / GIF of robot and physics runs, decoded and checked frame by
frame; the last frame shows every packed object (checked against MuJoCo's segmentation
rendering); still frames and contact sheets; the palette and the camera framing."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from unittest import mock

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
from twin.captions import end_lines, title_lines
from twin.cell import CameraSpec, Cell
from twin.framing import fit_view, project
from twin.inset import colour_map, paste_inset, run_insets
from twin.lowpoly import VISUAL_GROUP
from twin.palette import BASE, body_rgb, step_rgb
from twin.render import FrameRenderer, object_geoms
from twin.replay import (
    build_replay_model,
    frame_indices,
    load_trajectory,
    rest_captions,
    step_captions,
)
from twin.runlog import RunDirError, read_run
from twin.stills import sheet_steps
from twin.timeline import END_SECONDS, TITLE_SECONDS, video_timeline
from twin.video import VideoError, VideoOptions

ROOT = Path(__file__).resolve().parents[1]
SEQUENCE = {"seed": 0, "objects": ["shoe_box", "soda_can", "tea_box"],
            "sequences": [["shoe_box", "soda_can", "tea_box"]]}
PHYSICS = ["shoe_box", "soda_can", "tea_box", "pudding_box"]  # convex: no CoACD time


def _pack(tmp: Path, env: dict, *args: str) -> None:
    result = subprocess.run([sys.executable, "-m", "sdfpack.cli", "pack", *args], cwd=ROOT,
                            env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    """A robot run of three convex built-ins (no CoACD time), a physics run of four and a
    short geometric run."""
    tmp = tmp_path_factory.mktemp("record")
    cache = tmp / "cache"
    env = {**os.environ, "SDFPACK_CACHE": str(cache), "MUJOCO_GL": "egl"}
    (tmp / "seq.json").write_text(json.dumps(SEQUENCE))
    (tmp / "physics.json").write_text(json.dumps({"seed": 0, "objects": PHYSICS,
                                                  "sequences": [PHYSICS]}))
    _pack(tmp, env, "--mode", "robot", "--sequence", f"{tmp / 'seq.json'}:0",
          "--out", str(tmp / "robot"))
    _pack(tmp, env, "--mode", "physics", "--sequence", f"{tmp / 'physics.json'}:0",
          "--out", str(tmp / "physics"))
    _pack(tmp, env, "--mode", "geometric", "--length", "5", "--out", str(tmp / "geometric"))
    previous = os.environ.get("SDFPACK_CACHE")
    os.environ["SDFPACK_CACHE"] = str(cache)  # record() reads objects through the same cache
    yield tmp
    if previous is None:
        os.environ.pop("SDFPACK_CACHE", None)
    else:
        os.environ["SDFPACK_CACHE"] = previous


def _expected_frames(run_dir: Path, fps: float, speed: float, cards: bool = True) -> int:
    """Frames of a robot run's video: its motion at ``speed``, and the two cards."""
    times, _ = load_trajectory(read_run(run_dir))
    motion = int(np.floor((times[-1] - times[0]) * fps / speed)) + 1
    return motion + (round(TITLE_SECONDS * fps) + round(END_SECONDS * fps) if cards else 0)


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
    title, end = round(TITLE_SECONDS * 10), round(END_SECONDS * 10)
    change = np.abs(frames[title].astype(float) - frames[-end - 1].astype(float)).mean()
    assert change > 1.0  # the motion between the cards changes the picture
    assert not list(runs.glob(".demo.*")), "temporary file left behind"


def test_gif_is_deterministic(runs: Path) -> None:
    options = VideoOptions(camera="overview", fps=5, width=160, height=120, speed=16)
    first, second = runs / "a.gif", runs / "b.gif"
    count = record(runs / "robot", first, options)
    record(runs / "robot", second, options)
    assert first.read_bytes() == second.read_bytes()
    frames = iio.imread(first)
    assert _gif_seconds(first) == pytest.approx(count / 5, abs=0.05)  # held frames merged
    assert len(frames) < count
    assert abs(count - _expected_frames(runs / "robot", 5, 16)) <= 1
    assert frames.shape[1:3] == (120, 160)


def _gif_seconds(path: Path) -> float:
    """Play time of a GIF (Pillow merges equal consecutive frames, adding their times)."""
    from PIL import Image, ImageSequence

    with Image.open(path) as gif:
        return sum(frame.info.get("duration", 0) for frame in ImageSequence.Iterator(gif)) / 1e3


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
        green = (frame[..., 1] > 100) & (frame[..., 0] < 60) & (frame[..., 2] < 60)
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
    (("--hold", "-1"), "--hold must be between 0 and 30"),
    (("--hold", "long"), "--hold 'long' is not a number"),
    (("--still", "x.png", "--step", "99"), "--step 99: run .* has steps 0 to 2"),
    (("--still", "x.png", "--step", "one"), "--step 'one' is not a whole number"),
    (("--still", "x.jpg"), "--still 'x.jpg' must end in .png"),
    (("--sheet", "x.png", "--every", "0"), "--every must be at least 1"),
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
    assert video_options(_record_args("run", "--hold", "1.5")).hold == 1.5
    assert video_options(_record_args("run", "--no-cards")).cards is False
    assert video_options(_record_args("run")) == VideoOptions()
    assert not VideoOptions().shadows and not VideoOptions().antialias
    assert VideoOptions().hold is None and VideoOptions().cards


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
    renderer._last = None  # render again, not the held frame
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
    renderer._last = None
    assert np.array_equal(renderer.render(qpos[0], "step 0"), culled)
    renderer.close()


def test_a_held_frame_is_rendered_once(runs: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cell, model, qpos = _replay(runs)
    renderer = FrameRenderer(cell, model, VideoOptions(width=160, height=120))
    calls = []
    original = renderer._renderer.render
    monkeypatch.setattr(renderer._renderer, "render", lambda: calls.append(1) or original())
    first = renderer.render(qpos[5], "step 0")
    assert renderer.render(qpos[5].copy(), "step 0") is first and len(calls) == 1
    renderer.render(qpos[5], "step 1")  # another caption: drawn again
    renderer.render(qpos[6], "step 1")  # another pose
    assert len(calls) == 3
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
    options = dict(camera="overview", fps=4, width=320, height=240, speed=16, cards=False)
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


# ------------------------------------------------------------- what the video shows


def _erode(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` without the pixels within ``radius`` of its edge (H.264 blurs colour there)."""
    out = mask.copy()
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            out &= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return out


def _last_frame(video: Path) -> np.ndarray:
    frame = None
    for frame in iio.imiter(video):  # noqa: B007 - the last one is wanted
        pass
    assert frame is not None
    return frame


def _visibility(run_dir: Path, frame: np.ndarray, tolerance: int = 40) -> dict[str, tuple]:
    """For each packed object of the run, in ``frame`` (the run's last pose, default camera):
    (fraction of its pixels not hidden by other objects that show its colour, those pixels).

    Which object owns a pixel comes from MuJoCo's segmentation rendering of the packed
    objects alone, so only other objects hide one; "its colour" is what the same renderer
    draws there with nothing but the objects in the scene (same light), within
    ``tolerance`` levels in every channel. Pixels within 2 px of an object's outline are
    left out (encoding blurs colour edges).
    """
    run = read_run(run_dir)
    _, qpos = load_trajectory(run)
    height, width = frame.shape[:2]
    options = VideoOptions(width=width, height=height)
    cell, model = build_replay_model(run, run_objects(run), qpos.shape[1], (width, height))
    colours = body_rgb(run.run)
    placed = [s["execution"]["body"] for s in run.steps
              if s.get("success") and (s.get("execution") or {}).get("body")]
    geoms = {b: np.flatnonzero((model.geom_bodyid == model.body(b).id)
                               & (model.geom_group == VISUAL_GROUP)) for b in placed}
    renderer = FrameRenderer(cell, model, options, colours)
    owner = renderer.segment(qpos[-1], shown=np.concatenate(list(geoms.values())))
    renderer.close()
    groups = model.geom_group.copy()
    model.geom_group[np.setdiff1d(np.arange(model.ngeom), object_geoms(model))] = \
        render.HIDDEN_GROUP
    with mock.patch.object(render, "near_walls", lambda *args: []):  # no wall outlines
        alone = FrameRenderer(cell, model, options, colours)
        reference = alone.render(qpos[-1], "").astype(int)
        alone.close()
    model.geom_group[:] = groups
    seen = {}
    for body, mine in geoms.items():
        mask = _erode(np.isin(owner, mine), 2)
        if mask.sum() < 20:
            continue  # (nearly) hidden under other objects
        same = np.abs(frame[mask].astype(int) - reference[mask]).max(axis=1) <= tolerance
        seen[body] = (float(same.mean()), int(mask.sum()), reference[mask].mean(axis=0))
    return seen


def _assert_distinct_colours(seen: dict[str, tuple]) -> None:
    """The objects' colours as drawn are far apart: each object's mean colour is at least
    40 levels (RGB distance) from every other's."""
    means = {body: mean for body, (_, _, mean) in seen.items()}
    for body, mean in means.items():
        others = [np.linalg.norm(mean - m) for b, m in means.items() if b != body]
        assert not others or min(others) > 40, (body, means)


def test_last_frame_of_the_video_shows_every_packed_object(
        runs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "demo.mp4"
    record(runs / "robot", out, VideoOptions(width=640, height=360, fps=10, speed=16))
    seen = _visibility(runs / "robot", _last_frame(out))
    run = read_run(runs / "robot")
    assert len(seen) == sum(bool(s.get("success")) for s in run.steps) == 3
    assert all(fraction >= 0.9 for fraction, _, _ in seen.values()), seen
    _assert_distinct_colours(seen)
    # the check can fail: with the container's near walls drawn, as the video drew them
    # before, the objects along those walls are partly hidden
    monkeypatch.setattr(render, "near_walls", lambda *args: [])
    _, qpos = load_trajectory(run)
    cell, model = build_replay_model(run, run_objects(run), qpos.shape[1], (640, 360))
    walled = FrameRenderer(cell, model, VideoOptions(width=640, height=360), body_rgb(run.run))
    frame = walled.render(qpos[-1], "")
    walled.close()
    hidden = _visibility(runs / "robot", frame)
    assert min(fraction for fraction, _, _ in hidden.values()) < 0.9, hidden


@pytest.mark.skipif(not os.environ.get("SDFPACK_DEMO_RUN"),
                    reason="set SDFPACK_DEMO_RUN to a run directory with its demo.mp4 "
                           "(make demo writes runs/demo)")
def test_demo_last_frame_shows_every_packed_object() -> None:
    run_dir = Path(os.environ["SDFPACK_DEMO_RUN"])
    seen = _visibility(run_dir, _last_frame(run_dir / "demo.mp4"))
    assert seen and all(fraction >= 0.9 for fraction, _, _ in seen.values()), seen
    _assert_distinct_colours(seen)


def _rim(run_dir: Path) -> float:
    run = read_run(run_dir).run
    return float(np.asarray(run["T_world_container"])[2, 3]) + float(run["container"]["height"])


def test_rest_frames_caption_the_volume_with_the_object(runs: Path) -> None:
    """While a physics step's object comes down the caption counts the volume packed before
    it; once it rests, the volume with it (the end card's figure after the last step)."""
    run = read_run(runs / "physics")
    times, qpos = load_trajectory(run)
    steps, during = step_captions(run, times)
    after = rest_captions(run)
    timeline = video_timeline(run, times, qpos, steps, VideoOptions(fps=30), _rim(runs / "physics"))
    objects = run.run["objects"]
    volume = 0.0
    for k, step in enumerate(run.steps):
        mine = np.flatnonzero((timeline.step == k) & (timeline.card == 0))
        resting = timeline.rest[mine]
        assert not resting[0] and resting[-1]  # descends first, rests last
        assert np.all(np.diff(resting.astype(int)) >= 0)  # one switch, to rest
        assert f"packed {volume * 1e6:,.0f} cm3" in during[k]
        if step["success"]:
            volume += objects[step["placement"]["object_name"]]["volume"]
        assert f"packed {volume * 1e6:,.0f} cm3" in after[k]
    assert after[-1] == during[-1] and volume > 0


def test_physics_video_shows_each_step_descend_settle_and_rest(runs: Path) -> None:
    run = read_run(runs / "physics")
    times, qpos = load_trajectory(run)
    assert times[-1] - times[0] < 2.0  # the run itself records only the settling
    steps, _ = step_captions(run, times)
    rim = _rim(runs / "physics")
    for hold in (None, 2.0):
        timeline = video_timeline(run, times, qpos, steps, VideoOptions(fps=30, hold=hold), rim)
        for k, step in enumerate(run.steps):
            mine = np.flatnonzero((timeline.step == k) & (timeline.card == 0))
            assert abs(len(mine) / 30 - (hold or 1.0)) <= 0.15, (k, len(mine))
            adr = run.run["bodies"][step["execution"]["body"]]["qposadr"]
            z = timeline.rows[timeline.row[mine], adr + 2]
            chunk = np.flatnonzero(steps == k)
            assert z[0] > rim > qpos[chunk[0], adr + 2]  # it comes in from above the rim
            descent = z[:round(0.4 * 30 * (hold or 1.0))]
            assert np.all(np.diff(descent) < 0)  # and comes down, to where it was spawned
            assert z[len(descent)] == pytest.approx(qpos[chunk[0], adr + 2])
            assert z[-1] == qpos[chunk[-1], adr + 2]  # it rests where it settled
    out = runs / "physics.mp4"
    count = record(runs / "physics", out, VideoOptions(width=160, height=90, fps=10))
    frames = iio.imread(out)
    assert len(frames) == count and count / 10 >= 4.0  # 4 objects: at least 4 s
    title = round(TITLE_SECONDS * 10)
    first_step = frames[title:title + 10].astype(int)
    assert np.abs(first_step[0] - first_step[3]).mean() > 0.3  # the first object moves


def test_title_and_end_cards(runs: Path, tmp_path: Path) -> None:
    run = read_run(runs / "robot")
    title, end = title_lines(run), end_lines(run)
    assert title[0] == "SDF-Pack (SDF-Min)"
    assert title[1].startswith(f"{run.run['config']['order']} order · buffer")
    assert "3-object sequence" in title[2] and "32 x 32 x 30 cm" in title[3]
    assert f"{run.metrics['packed_volume'] * 1e6:,.0f} cm3" in end[1]
    assert f"{run.metrics['compactness']:.3f}" in end[2] and "3 packed" in end[3]
    assert f"{run.metrics['drift_median'] * 1e3:.1f} mm median" in end[4]
    options = dict(fps=4, width=640, height=360, speed=16)
    with_cards, plain = tmp_path / "cards.mp4", tmp_path / "plain.mp4"
    count = record(runs / "robot", with_cards, VideoOptions(**options))
    assert count == record(runs / "robot", plain, VideoOptions(**options, cards=False)) + \
        round(TITLE_SECONDS * 4) + round(END_SECONDS * 4)
    a, b = iio.imread(with_cards).astype(int), iio.imread(plain).astype(int)
    centre = (slice(140, 220), slice(240, 400))
    assert a[0][centre].mean() < b[0][centre].mean() - 20  # the title panel, mid-frame
    _, qpos = load_trajectory(run)
    cell, model = build_replay_model(run, run_objects(run), qpos.shape[1], (640, 360))
    renderer = FrameRenderer(cell, model, VideoOptions(width=640, height=360))
    x0, y0, x1, y1 = renderer.container_box()
    renderer.close()
    box = (slice(max(y0, 60), y1), slice(x0, x1))  # below the final caption of the plain one
    assert np.abs(a[-1][box] - b[-1][box]).mean() < 3  # the end card leaves the packing be
    assert np.abs(a[-1] - b[-1]).mean() > 5  # and is drawn beside it


def test_still_frame_and_contact_sheet(runs: Path, tmp_path: Path) -> None:
    still, sheet = tmp_path / "still.png", tmp_path / "sheet.png"
    args = _record_args(str(runs / "robot"), "--still", str(still), "--step", "1",
                        "--sheet", str(sheet), "--size", "320x180")
    assert run_record(args, Console(quiet=True)) == 0
    assert not (runs / "robot" / "demo.mp4").exists()  # images only: no video
    image = iio.imread(still)
    assert image.shape == (180, 320, 3)
    other = tmp_path / "step0.png"
    assert run_record(_record_args(str(runs / "robot"), "--still", str(other), "--step", "0",
                                   "--size", "320x180"), Console(quiet=True)) == 0
    assert np.abs(image.astype(int) - iio.imread(other).astype(int)).mean() > 1.0
    grid = iio.imread(sheet)
    assert grid.shape[1] > 3 * 160 and grid.shape[0] > 90  # three 160x90 tiles in a row
    tiles = [grid[-92:-2, x:x + 160].astype(int) for x in (2, 164, 326)]
    assert np.abs(tiles[0] - tiles[2]).mean() > 1.0  # the states differ
    assert sheet_steps(30, None) == list(range(2, 30, 3))
    assert sheet_steps(5, 2) == [1, 3, 4] and sheet_steps(1, None) == [0]


def test_palette_colours_are_distinct_and_follow_the_steps(runs: Path) -> None:
    colours = np.array([step_rgb(k) for k in range(40)], dtype=float)
    distance = np.linalg.norm(colours[:, None] - colours[None], axis=2)
    np.fill_diagonal(distance, np.inf)
    assert distance[:len(BASE), :len(BASE)].min() > 45 and distance.min() > 35
    run = read_run(runs / "robot").run
    colours = body_rgb(run)
    assert set(colours) == set(run["bodies"])
    for k, step in enumerate(run["steps"]):
        assert colours[step["execution"]["body"]] == step_rgb(k)
    assert len(set(colours.values())) == len(colours)


def test_overview_frames_the_container_with_its_near_walls_cut_away(runs: Path) -> None:
    cell, model, qpos = _replay(runs)
    renderer = FrameRenderer(cell, model, VideoOptions(width=320, height=180))
    view = renderer.views[0]
    ids = renderer.segment(qpos[-1])
    renderer.close()
    walls = {name: model.geom(name).id for name in Cell.WALL_GEOMS}
    container = [g for g in range(model.ngeom) if model.geom(g).name.startswith("container")]
    ys, xs = np.nonzero(np.isin(ids, container))
    assert ys.min() > 2 and ys.max() < 177 and xs.min() > 2 and xs.max() < 317  # all inside
    assert ys.max() - ys.min() > 0.5 * 180  # and at least half the frame high
    staging = np.isin(ids, [model.geom("staging_table").id])
    assert staging.mean() > 0.02
    shown = {name for name, g in walls.items() if (ids == g).any()}
    assert shown == {"container_wall_x0", "container_wall_y0"}  # the far ones
    corners = np.array([[x, y, z] for x in (0, cell.container.width)
                        for y in (0, cell.container.depth) for z in (0, cell.container.height)])
    uv = project(view, corners @ cell.T_world_container[:3, :3].T
                 + cell.T_world_container[:3, 3], 320, 180)
    floor = np.nonzero(ids == model.geom("container_floor").id)
    assert abs(uv[:, 0].min() - floor[1].min()) < 12  # the projection agrees with MuJoCo
    points = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    fitted = fit_view("x", points, 120.0, -40.0, 30.0, 16 / 9)
    uv = project(fitted, points, 320, 180)
    assert uv.min() > 0 and uv[:, 0].max() < 320 and uv[:, 1].max() < 180
    assert uv[:, 1].min() < 12 or uv[:, 0].min() < 12  # tight: touches the margin


def test_the_video_arm_renders_like_the_full_arm() -> None:
    """The replay keeps :data:`twin.replay.ROBOT_KEEP` of the arm's display triangles (they
    cost most of a software-GL frame); close up, the arm looks the same."""
    from twin.cell import build_cell
    from twin.lowpoly import decimate_visual_meshes
    from twin.replay import ROBOT_KEEP, ROBOT_MIN_FACES, ROBOT_PREFIX

    cell = build_cell()
    full = cell.spec.copy().compile()
    result = decimate_visual_meshes(cell.spec, full, ROBOT_PREFIX, ROBOT_KEEP, ROBOT_MIN_FACES)
    low = cell.spec.compile()
    assert result.faces_after < 0.15 * result.faces_before
    images = []
    for model in (full, low):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        camera = mujoco.MjvCamera()
        camera.lookat[:] = (0.2, 0.0, 0.45)
        camera.distance, camera.azimuth, camera.elevation = 1.4, 150.0, -25.0
        with mujoco.Renderer(model, 240, 320) as renderer:
            renderer.update_scene(data, camera=camera)
            images.append(renderer.render().astype(int))
    diff = np.abs(images[0] - images[1]).max(axis=-1)
    assert images[0].std() > 10 and diff.mean() < 1.5 and (diff > 60).mean() < 0.005
