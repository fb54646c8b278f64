"""Headless Chromium pages for the browser tests (Debian's /usr/bin/chromium via Playwright)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


@contextmanager
def chromium() -> Iterator:
    """A Playwright ``Browser`` of one Chromium (pages from :func:`load_page`); skips
    without Chromium."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no Chromium at {CHROMIUM}")
    with sync_api.sync_playwright() as p:
        try:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        except sync_api.Error as exc:
            pytest.skip(f"Chromium cannot start here: {str(exc).splitlines()[0]}")
        try:
            yield browser
        finally:
            browser.close()


@contextmanager
def open_page(url: str, width: int = 1100, height: int = 700) -> Iterator:
    """A Playwright page on ``url`` with its 3D canvas present; skips without Chromium."""
    with chromium() as browser:
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(url)
        page.wait_for_selector("canvas", timeout=30_000)
        yield page


def load_page(browser, url: str, width: int = 900, height: int = 600,
              wait: bool = True):
    """A page on ``url`` in a new context of ``browser`` (its own cookies and storage:
    another browser as far as the server can tell), with its 3D canvas present unless not
    ``wait``; close it with ``page.context.close()``."""
    page = browser.new_context(viewport={"width": width, "height": height}).new_page()
    page.goto(url, wait_until="commit")
    if wait:
        page.wait_for_selector("canvas", timeout=60_000)
    return page


@contextmanager
def open_pages(url: str, count: int, width: int = 900, height: int = 600) -> Iterator[list]:
    """``count`` pages on ``url`` at once (:func:`load_page`: one browser context each) in
    one Chromium, all connecting together, each with its 3D canvas present."""
    with chromium() as browser:
        pages = [load_page(browser, url, width, height, wait=False) for _ in range(count)]
        for page in pages:
            page.wait_for_selector("canvas", timeout=60_000)
        yield pages
