"""Wall-clock seconds per category of work (plan, IK, render, physics) for the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


class Stopwatch:
    """Accumulates wall-clock seconds per category (``ik``, ``render``, ...)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def wrap(self, category: str, function: Callable[..., Any]) -> Callable[..., Any]:
        """Returns ``function`` timed into ``category``."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds[category] = self.seconds.get(category, 0.0) + \
                    time.perf_counter() - start

        return timed

    def take(self) -> dict[str, float]:
        """The totals so far, then starts over."""
        totals, self.seconds = self.seconds, {}
        return totals
