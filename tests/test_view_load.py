"""The viewer under load and damage, in real Chromium (issue 19).

Browsers connected at once all show the run and follow the step any of them moves; once
they close, the server holds no client, and neither viser nor the viewer keeps a client
handle or a thread of theirs. A run directory cut short, damaged and then deleted while it
is viewed keeps the viewer serving its last good steps, with a notice on the page; a second
browser still loads it, and the run is followed again once the directory is back.

Software WebGL makes each open page cost most of a core: five at once take minutes on a
busy 2-core machine (``-m slow``); the damage test has two at once.
"""

from __future__ import annotations

import gc
import json
import re
import shutil
import subprocess
import threading
import time
import weakref
from pathlib import Path

import pytest
from browser import chromium, load_page, open_pages

from tests.test_web import ROOT, _wait
from tests.test_web_live import SHOWN_WITHIN, _pack, _shown_steps
from web.app import UNREADABLE_AFTER, ReplayApp

STEPS = 6  # the cheapest run that has placements on both sides of a cut


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished geometric run of :data:`STEPS` objects (``sdfpack pack``)."""
    out = tmp_path_factory.mktemp("load") / "run"
    subprocess.run(_pack(out, STEPS), check=True, cwd=ROOT, capture_output=True, timeout=180)
    return out


def _own_threads() -> set[threading.Thread]:
    """This process's threads but the worker threads of thread pools (viser's callback
    pool: at most 32, kept for reuse; how many live depends on the load so far, not on who
    is connected)."""
    return {t for t in threading.enumerate() if not t.name.startswith("ThreadPoolExecutor")}


def _says(page, pattern: str) -> bool:
    """Whether the text of ``page`` matches the regular expression ``pattern``."""
    return re.search(pattern, page.locator("body").inner_text()) is not None


def _slider_at(page, step: int) -> bool:
    return page.locator("[role=slider]").first.get_attribute("aria-valuenow") == str(step)


def _released(viewer: ReplayApp, handles: list[weakref.ref], clients: int,
              threads: set[threading.Thread]) -> None:
    """Asserts the server is down to ``clients`` browsers, the viewer keeps the state of
    those only, the handles of the ones that left are gone, and no thread was left."""
    assert _wait(lambda: len(viewer.server.get_clients()) == clients, SHOWN_WITHIN)
    assert _wait(lambda: len(viewer.clients) == clients, SHOWN_WITHIN)
    assert sorted(viewer.server.get_clients()) == viewer.clients
    assert _wait(lambda: gc.collect() >= 0 and all(h() is None for h in handles)), \
        [h() for h in handles]
    assert _wait(lambda: _own_threads() <= threads), _own_threads() - threads


@pytest.mark.slow  # five software-WebGL pages at once: minutes on a busy 2-core machine
def test_five_browsers_at_once_leave_nothing_behind(run_dir: Path) -> None:
    count = 5
    viewer = ReplayApp(run_dir, port=0, shadows=False, watch_interval=0.2)
    try:
        viewer.start()
        before = _own_threads()
        with open_pages(viewer.url, count) as pages:
            assert _wait(lambda: len(viewer.server.get_clients()) == count, SHOWN_WITHIN)
            assert _wait(lambda: len(viewer.clients) == count, SHOWN_WITHIN)
            last = viewer.selected_step
            for page in pages:  # each shows the run, at its last step
                assert _wait(lambda: _shown_steps(page) == STEPS, SHOWN_WITHIN)  # noqa: B023
                assert _wait(lambda: _slider_at(page, last), SHOWN_WITHIN)  # noqa: B023
            pages[-1].locator("[role=slider]").first.focus()  # one browser moves the step
            pages[-1].keyboard.press("Home")
            assert _wait(lambda: viewer.selected_step == 0, SHOWN_WITHIN)
            for page in pages:  # ...and every other one follows
                assert _wait(lambda: _slider_at(page, 0), SHOWN_WITHIN)  # noqa: B023
            handles = [weakref.ref(c) for c in viewer.server.get_clients().values()]
            assert len(handles) == count
        _released(viewer, handles, 0, before)
        assert viewer.watching
    finally:
        viewer.stop()


def test_browsers_told_of_a_run_directory_cut_short_then_deleted(run_dir: Path,
                                                                 tmp_path: Path) -> None:
    live = tmp_path / "live"
    shutil.copytree(run_dir, live)
    full = json.loads((live / "run.json").read_text())
    viewer = ReplayApp(live, port=0, shadows=False, watch_interval=0.1)
    try:
        viewer.start()
        before = _own_threads()
        with chromium() as browser:
            page = load_page(browser, viewer.url)
            assert _wait(lambda: _shown_steps(page) == STEPS, SHOWN_WITHIN)
            with_one = before | _own_threads()
            shown = viewer.selected_step
            placed = viewer.scene.visible_placed
            # a step file cut short: said, the step shown stays
            step1 = live / "steps" / "0001.npz"
            whole = step1.read_bytes()
            step1.write_bytes(whole[: len(whole) // 2])
            assert _wait(lambda: _says(page, r"step 1 is damaged: .*0001\.npz"), SHOWN_WITHIN)
            assert viewer.selected_step == shown and viewer.scene.visible_placed == placed
            step1.write_bytes(whole)  # whole again: the notice goes
            assert _wait(lambda: not _says(page, "is damaged"), SHOWN_WITHIN)

            # run.json rewritten with fewer steps: cut, said until the run changes again
            (live / "run.json").write_text(json.dumps({**full, "steps": full["steps"][:3]}))
            assert _wait(lambda: _shown_steps(page) == 3, SHOWN_WITHIN)
            assert _says(page, "run cut short or started again: run.json lists 3 steps")
            # the slider's new end reaches the page a moment before the step is selected
            assert _wait(lambda: viewer.selected_step == 2, SHOWN_WITHIN)
            time.sleep(0.5)  # several looks at the run directory
            assert _says(page, "run cut short")
            # run.json damaged: said once it stays so (not while a writer may be writing it)
            (live / "run.json").write_text('{"format": "sdfpack-run", "steps": [')
            started = time.monotonic()
            assert _wait(lambda: _says(page, "cannot read the run"), SHOWN_WITHIN)
            assert time.monotonic() - started >= UNREADABLE_AFTER - 0.2
            assert _shown_steps(page) == 3

            # the directory deleted: said with its path, the last steps stay on screen
            shutil.rmtree(live)
            assert _wait(lambda: _says(page, f"run directory deleted: {re.escape(str(live))}"),
                         SHOWN_WITHIN)
            assert _shown_steps(page) == 3 and viewer.scene.visible_placed
            # a second browser still gets the page, the run and the notice
            other = load_page(browser, viewer.url)
            assert _wait(lambda: _shown_steps(other) == 3, SHOWN_WITHIN)
            assert _says(other, "run directory deleted")
            assert _wait(lambda: len(viewer.clients) == 2, SHOWN_WITHIN)
            other.locator("[role=slider]").first.focus()  # to a step never read: its records
            other.keyboard.press("Home")                  # and a notice, in both browsers
            assert _wait(lambda: viewer.selected_step == 0, SHOWN_WITHIN)
            for shows in (other, page):
                assert _wait(lambda: _slider_at(shows, 0), SHOWN_WITHIN)  # noqa: B023
                assert _wait(lambda: _says(shows, "step 0 is damaged"), SHOWN_WITHIN)  # noqa: B023
            left = [weakref.ref(c) for c in viewer.server.get_clients().values()
                    if c.client_id != min(viewer.clients)]
            other.context.close()  # the second browser leaves
            _released(viewer, left, 1, with_one)
            assert viewer.watching

            # the directory back (the copy keeps the files' times), grown: followed again
            shutil.copytree(run_dir, live)
            assert _wait(lambda: _shown_steps(page) == STEPS, SHOWN_WITHIN)
            assert _wait(lambda: not _says(page, "deleted|damaged|cannot read|cut short"),
                         SHOWN_WITHIN)
            handles = [weakref.ref(c) for c in viewer.server.get_clients().values()]
        _released(viewer, handles, 0, before)
        assert viewer.watching
    finally:
        viewer.stop()
