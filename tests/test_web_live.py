"""The viewer in real Chromium: a run being written appears step by step without a refresh
(another process writing it as ``pack`` does), a half-written step is never shown, 3D labels
do not pile up,
and a score map opens large with its colour scale and the chosen cell; placed objects take
their steps' colours (the video's).

Chromium is Debian's ``/usr/bin/chromium`` driven by Playwright, started with a fresh
profile folder for every page.
"""

from __future__ import annotations

import io
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from browser import CHROMIUM, CHROMIUM_ARGS

from tests.test_web import ROOT, _wait
from twin.palette import step_rgb
from web.app import ReplayApp
from web.images import CHOSEN_RGB, LARGE_SCALE
from web.labels import boxes, label_size, overlaps

STEPS_TEXT = re.compile(r"(\d+) steps — status")


@contextmanager
def fresh_page(url: str, width: int = 1280, height: int = 900) -> Iterator:
    """A Playwright page on ``url`` in Chromium with a new, empty profile folder."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no Chromium at {CHROMIUM}")
    with tempfile.TemporaryDirectory(prefix="chromium-profile-") as profile, \
            sync_api.sync_playwright() as p:
        try:
            context = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True,
                viewport={"width": width, "height": height})
        except sync_api.Error as exc:
            pytest.skip(f"Chromium cannot start here: {str(exc).splitlines()[0]}")
        try:
            page = context.pages[0] if context.pages else context.new_page()
            page.goto(url)
            page.wait_for_selector("canvas", timeout=30_000)
            yield page
        finally:
            context.close()


def _pack(out: Path, length: int) -> list[str]:
    return [sys.executable, "-m", "sdfpack.cli", "pack", "--mode", "geometric", "--order",
            "controllable", "--length", str(length), "--out", str(out)]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 15-object geometric run."""
    out = tmp_path_factory.mktemp("live") / "run"
    subprocess.run(_pack(out, 15), check=True, cwd=ROOT, capture_output=True, timeout=180)
    return out


def _shown_steps(page) -> int | None:
    """How many steps the page's timeline says the run has (None before it says)."""
    for text in page.locator("text=/\\d+ steps — status/").all_inner_texts():
        match = STEPS_TEXT.search(text)
        if match:
            return int(match.group(1))
    return None


def _page_waits_for(page, steps: int, timeout: float = 60.0) -> bool:
    return _wait(lambda: _shown_steps(page) == steps, timeout=timeout)


WRITER = """
import sys
from twin.runlog import RunWriter, read_run
source, target = read_run(sys.argv[1]), sys.argv[2]
meta = {k: v for k, v in source.run.items() if k not in ("format", "version", "status", "steps")}
writer = RunWriter(target, meta)
print("started", flush=True)
for i, step in enumerate(source.steps):
    if not sys.stdin.readline():
        break
    record = {k: v for k, v in step.items() if k != "index"}
    writer.write_step(record, source.step_arrays(i), {"steps": i + 1})
    print(i, flush=True)
writer.finish(source.metrics)
"""
"""Another process writing a run as ``pack`` does (``twin.runlog.RunWriter``: a step's
arrays, then its record, each atomically): one more step for each line it reads, the run
finished when its input ends."""
SHOWN_WITHIN = 60.0  # [s] software WebGL on a busy machine can stall that long


def test_browser_follows_a_run_another_process_is_writing(run_dir: Path,
                                                          tmp_path: Path) -> None:
    out = tmp_path / "live"
    shutil.copytree(run_dir, out)  # an earlier run in the folder, which the writer replaces
    earlier = json.loads((out / "run.json").read_text())
    (out / "run.json").write_text(json.dumps({**earlier, "steps": earlier["steps"][:3]}))
    viewer = ReplayApp(out, port=0, shadows=False, watch_interval=0.2)
    writer = None
    try:
        viewer.start()
        with fresh_page(viewer.url, width=900, height=600) as page:
            assert _page_waits_for(page, 3, timeout=SHOWN_WITHIN)
            writer = subprocess.Popen([sys.executable, "-c", WRITER, str(run_dir), str(out)],
                                      cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      text=True)
            assert writer.stdout.readline().strip() == "started"
            assert _page_waits_for(page, 0, timeout=SHOWN_WITHIN)  # the new run, empty
            for k in range(3):  # each step shows up on its own, no refresh pressed
                writer.stdin.write("\n")
                writer.stdin.flush()
                assert writer.stdout.readline().strip() == str(k)
                assert _page_waits_for(page, k + 1, timeout=SHOWN_WITHIN), k
                assert "running" in viewer.timeline.status.content
            writer.stdin.close()
            assert writer.wait(timeout=60) == 0
            assert _wait(lambda: "finished" in viewer.timeline.status.content, timeout=10)
            slider = page.locator("[role=slider]").first
            assert _wait(lambda: slider.get_attribute("aria-valuenow") == "2",
                         timeout=SHOWN_WITHIN)  # it follows the newest step
    finally:
        if writer is not None and writer.poll() is None:
            writer.kill()
        viewer.stop()


def test_browser_never_shows_a_half_written_step(run_dir: Path, tmp_path: Path) -> None:
    live = tmp_path / "live"
    shutil.copytree(run_dir, live)
    full = json.loads((live / "run.json").read_text())
    step_files = {i: (live / "steps" / f"{i:04d}.npz").read_bytes() for i in range(2, 5)}
    for i in step_files:
        (live / "steps" / f"{i:04d}.npz").unlink()

    def write(steps: int, text: str | None = None) -> None:
        text = text if text is not None else json.dumps(
            {**full, "status": "running", "steps": full["steps"][:steps]})
        (live / "run.json").write_text(text)  # not atomic: as a careless writer would

    write(2)
    viewer = ReplayApp(live, port=0, shadows=False, watch_interval=0.1)
    try:
        viewer.start()
        with fresh_page(viewer.url, width=900, height=600) as page:
            assert _page_waits_for(page, 2)
            half = step_files[2][: len(step_files[2]) // 2]
            (live / "steps" / "0002.npz").write_bytes(half)  # still being written...
            write(3)  # ...but already listed
            time.sleep(1.0)  # many looks at the run directory
            assert _shown_steps(page) == 2 and len(viewer.run.steps) == 2
            assert viewer._pending
            (live / "steps" / "0002.npz").write_bytes(step_files[2])  # now whole
            assert _page_waits_for(page, 3)
            text = json.dumps({**full, "status": "running", "steps": full["steps"][:5]})
            for i in (3, 4):
                (live / "steps" / f"{i:04d}.npz").write_bytes(step_files[i])
            write(5, text[: len(text) // 2])  # run.json half-written
            time.sleep(1.0)
            assert _shown_steps(page) == 3
            assert "failed" not in viewer.timeline.status.content
            write(5, text)
            assert _page_waits_for(page, 5)
            assert viewer.scene.visible_placed == [
                i for i in range(5) if full["steps"][i].get("placement")]
    finally:
        viewer.stop()


# ----------------------------------------------------------------------------- labels


def _canvas_shot(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.locator("canvas").first.screenshot(
        timeout=SHOWN_WITHIN * 1000)))
                      .convert("RGB"), dtype=np.int16)


def _still_shot(page, agree: int = 2, timeout: float = SHOWN_WITHIN) -> np.ndarray:
    """A canvas screenshot once ``agree`` in a row, 0.2 s apart, are equal (the change has
    been drawn)."""
    last, same = _canvas_shot(page), 1
    end = time.monotonic() + timeout
    while time.monotonic() < end and same < agree:
        time.sleep(0.2)
        shot = _canvas_shot(page)
        same = same + 1 if np.array_equal(shot, last) else 1
        last = shot
    return last


GLYPH_CONTRAST = 40  # a label's glyphs are this much darker than the canvas under them


def _text_box(mask: np.ndarray) -> np.ndarray | None:
    """Box (x0, y0, x1, y1) of the largest cluster of ``mask`` pixels (the glyphs of one
    label, joined), or None; stray pixels elsewhere do not count."""
    from scipy import ndimage

    clusters, count = ndimage.label(ndimage.binary_dilation(mask, iterations=3))
    if count == 0:
        return None
    sizes = ndimage.sum(mask, clusters, index=range(1, count + 1))
    ys, xs = np.nonzero((clusters == 1 + int(np.argmax(sizes))) & mask)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)


def _drawn_boxes(page, labels: list, leaders) -> list[np.ndarray]:
    """Pixel box of each label's text as Chromium draws it, shown alone: viser writes labels
    in black on a white box, so the glyphs are the pixels the label makes darker than the
    same canvas without it (thin glyphs at 0.7 scale are grey, not black; the text is what
    is compared, not the white box, whose padding the layout does not claim)."""
    for label in labels:
        label.visible = False
    leaders.visible = False
    from scipy import ndimage

    # the darkest of the empty canvas near each pixel: the scene may be drawn a pixel or two
    # off between two shots (a busy page redraws at another pixel ratio), its lines with it
    empty = ndimage.minimum_filter(_still_shot(page, agree=3).max(axis=2), size=5)
    found = []
    def text(shot: np.ndarray) -> np.ndarray | None:
        if shot.shape[:2] != empty.shape:
            return None
        box = _text_box(empty - shot.max(axis=2) > GLYPH_CONTRAST)
        if box is None:
            return None
        width, height = box[2] - box[0], box[3] - box[1]
        # a line of text: not a stray pixel, and not the whole canvas redrawn at another
        # pixel ratio (a busy page does that now and then)
        return box if 15 <= width <= shot.shape[1] / 2 and 5 <= height <= 80 else None

    for label in labels:
        label.visible = True  # wait for its text (the glyphs may come a frame late)
        assert _wait(lambda: text(_canvas_shot(page)) is not None, timeout=SHOWN_WITHIN), \
            label.text
        box = text(_still_shot(page))
        label.visible = False
        assert box is not None, label.text  # the label is drawn
        found.append(box)
    for label in labels:
        label.visible = True
    return found


def _piled(found: list[np.ndarray]) -> list[tuple[int, int]]:
    return [(i, j) for i in range(len(found)) for j in range(i + 1, len(found))
            if overlaps(found[i], found[j])]


@pytest.fixture(scope="module")
def shown(run_dir: Path) -> Iterator[tuple[ReplayApp, object]]:
    """A viewer of the finished run and a Chromium page on it (shared: each costs seconds)."""
    viewer = ReplayApp(run_dir, port=0, shadows=False, watch_interval=None)
    try:
        viewer.start()
        with fresh_page(viewer.url, width=900, height=900) as page:
            yield viewer, page
    finally:
        viewer.stop()


def test_browser_labels_do_not_pile_up(shown: tuple[ReplayApp, object]) -> None:
    viewer, page = shown
    try:
        assert _wait(lambda: viewer.camera is not None, timeout=SHOWN_WITHIN)
        camera = viewer.camera

        def raw_overlaps(step: int) -> int:  # labels left at their anchors
            items = viewer.scene.label_anchors(step)
            uv, _ = camera.project(np.array([a for _, a, _ in items]).reshape(-1, 3))
            found = boxes(uv, np.array([label_size(t, s) for t, _, s in items]).reshape(-1, 2))
            return len(_piled(list(found)))

        step = max(range(len(viewer.run.steps)), key=raw_overlaps)
        assert raw_overlaps(step) >= 1  # a step whose labels would pile up
        viewer.select_step(step)
        _still_shot(page, agree=4)  # the step is drawn
        viewer.layout_labels = lambda: None  # keep this layout while measuring
        labels = [label for label, _, _ in viewer.scene.labels()]
        assert len(labels) >= 3
        moved = [label for label in labels if np.linalg.norm(
            np.asarray(label.position) - viewer.scene._anchors[id(label)]) > 1e-4]
        assert moved and viewer.scene._leaders.visible  # moved ones point back
        laid_out = _drawn_boxes(page, labels, viewer.scene._leaders)
        assert not _piled(laid_out), laid_out
        # the measurement can fail: the same labels at their anchors pile up
        viewer.scene.place_labels([(label, viewer.scene._anchors[id(label)])
                                   for label in labels])
        assert _piled(_drawn_boxes(page, labels, viewer.scene._leaders))
    finally:
        viewer.__dict__.pop("layout_labels", None)


# ------------------------------------------------------------------------- score map


def test_browser_opens_a_score_map_large(shown: tuple[ReplayApp, object]) -> None:
    from PIL import Image

    viewer, page = shown
    try:
        step = max(i for i, s in enumerate(viewer.run.steps) if s.get("placement"))
        viewer.select_step(step)
        placement = viewer.run.steps[step]["placement"]
        page.get_by_role("button", name="Open large").click(timeout=SHOWN_WITHIN * 1000)
        assert _wait(lambda: viewer.score_window is not None
                     and viewer.score_window.shown is not None, timeout=SHOWN_WITHIN)
        drawn = viewer.score_window.shown
        assert drawn["cell"] == (placement["ix"], placement["iy"])

        def images() -> list[dict]:
            return page.evaluate("""() => [...document.images].map(i => {
                const r = i.getBoundingClientRect();
                return {w: i.naturalWidth, h: i.naturalHeight, x: r.x, y: r.y,
                        width: r.width, height: r.height};})""")

        def large() -> dict | None:
            return next((i for i in images() if i["w"] == drawn["size"][0]
                         and i["h"] == drawn["size"][1] and i["width"] > 0), None)

        assert _wait(lambda: large() is not None, timeout=SHOWN_WITHIN)
        time.sleep(0.5)
        big = large()
        others = max(i["width"] for i in images()
                     if (i["w"], i["h"]) != (big["w"], big["h"]) and i["w"] != 360)
        assert big["width"] >= 400 and big["width"] > 1.3 * others  # opened large
        assert any(i["w"] == 360 and i["width"] > 200 for i in images())  # colour scale
        assert page.get_by_text(
            f"chosen cell ({placement['ix']}, {placement['iy']})").count() >= 1
        clip = {"x": big["x"], "y": big["y"], "width": big["width"],
                "height": big["height"]}
        pixels = np.asarray(Image.open(io.BytesIO(page.screenshot(clip=clip)))
                            .convert("RGB"), dtype=np.int16)
        red = np.abs(pixels - CHOSEN_RGB.astype(np.int16)).max(axis=2) < 40
        assert red.sum() > 20
        ys, xs = np.nonzero(red)
        scale = drawn["size"][0] / big["width"]
        x0, _, _, y1 = drawn["box"]
        cell = LARGE_SCALE
        expected = (x0 + (placement["ix"] + 0.5) * cell, y1 - (placement["iy"] + 0.5) * cell)
        centre = (xs.mean() * scale, ys.mean() * scale)
        assert abs(centre[0] - expected[0]) < cell and abs(centre[1] - expected[1]) < cell
        page.get_by_role("button", name="Close").click()
        assert _wait(lambda: viewer.score_window is None, timeout=SHOWN_WITHIN)
        assert _wait(lambda: large() is None, timeout=SHOWN_WITHIN)
    finally:
        viewer.close_score_map()


def test_placed_objects_take_their_steps_colours(shown: tuple[ReplayApp, object]) -> None:
    viewer, _ = shown
    last = len(viewer.run.steps) - 1
    viewer.select_step(last)
    colours = viewer.scene.instance_colours(last)
    placed = [i for i, s in enumerate(viewer.run.steps) if s.get("placement")]
    assert sorted(colours) == placed
    assert all(colours[i] == step_rgb(i) for i in placed)
