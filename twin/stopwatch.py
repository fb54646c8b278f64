"""Wall-clock seconds per category of work (plan, IK, render, physics) for the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class Stopwatch:
    """Accumulates wall-clock seconds per category (``ik``, ``render``, ...)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextmanager
    def measure(self, category: str) -> Iterator[None]:
        """Adds the time spent in the ``with`` block to ``category``."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[category] = self.seconds.get(category, 0.0) + \
                time.perf_counter() - start

    def add(self, totals: dict[str, float]) -> None:
        """Adds ``totals`` (e.g. taken earlier by :meth:`take`) to the running totals."""
        for category, seconds in totals.items():
            self.seconds[category] = self.seconds.get(category, 0.0) + seconds

    def take(self) -> dict[str, float]:
        """The totals so far, then starts over."""
        totals, self.seconds = self.seconds, {}
        return totals
