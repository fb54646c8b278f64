"""One score map opened large: a floating window with the map, its colour scale and the
chosen cell.

The candidate-scores folder shows every buffered object's maps small; its "Open large"
button opens this window (a viser panel floated over the canvas), which follows the selected
step and term. Its dropdown picks the map (buffer slot and yaw; the executed one first).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from web.images import colour_bar_rgb, score_map_rgb
from web.panels import pose_text, term_map

WINDOW_SIZE = (600, 820)  # [CSS px] width and height of the floating window


def map_choices(step: dict) -> list[tuple[str, dict]]:
    """(label, map record) of every score map of ``step``, the executed one first."""
    p = step.get("placement") or {}
    out = []
    for m in step.get("maps", []):
        slot = int(m["key"].split("_")[0][1:])
        chosen = p.get("buffer_index") == slot and m["key"].endswith(f"_r{p.get('yaw_index')}")
        label = f"b{slot} {m['object']} {pose_text(m)}" + (" (chosen)" if chosen else "")
        out.append((label, {**m, "slot": slot, "chosen": chosen}))
    out.sort(key=lambda item: not item[1]["chosen"])
    return out


class ScoreMapWindow:
    """The floating window; :meth:`update` redraws it for a step and term."""

    def __init__(self, gui: viser.GuiApi, on_choice: Callable[[], None],
                 on_close: Callable[[], None]) -> None:
        """Opens the window; ``on_choice`` runs when another map is picked, ``on_close``
        when its close button is clicked."""
        blank = np.full((8, 8, 3), 255, np.uint8)
        self.panel = gui.add_panel()
        with self.panel.add_tab("Score map", viser.Icon.ZOOM_IN):
            self.choice = gui.add_dropdown("Map", ("-",), initial_value="-")
            self.title = gui.add_markdown("")
            self.image = gui.add_image(blank, label="score map (x right, y up)", format="png")
            self.bar = gui.add_image(blank, label="colour scale", format="png")
            self.close = gui.add_button("Close", icon=viser.Icon.X)
        self.panel.float(x=20, y=20, width=WINDOW_SIZE[0], height=WINDOW_SIZE[1])
        self._syncing = False
        self.choice.on_update(lambda _: None if self._syncing else on_choice())
        self.close.on_click(lambda _: on_close())
        self.shown: dict | None = None  # what is drawn: map key, chosen cell, value range

    def remove(self) -> None:
        """Closes the window."""
        self.panel.remove()

    def show(self, step: dict, arrays: dict[str, np.ndarray], term: str,
             container: dict) -> None:
        """Shows term ``term`` of the picked map of ``step`` (its step file's ``arrays``)
        in a container of record ``container``."""
        grid = (round(container["width"] / container["cell_xy"]),
                round(container["depth"] / container["cell_xy"]))
        self.update(step, lambda key: term_map(arrays, term, key), term, grid)

    def update(self, step: dict, values_of: Callable[[str], np.ndarray | None], term: str,
               grid: tuple[int, int]) -> None:
        """Shows the picked map of ``step`` (the executed one if the pick is not there).

        Args:
            step: the step record.
            values_of: the map of a key for the selected term (inf where infeasible).
            term: the term's name.
            grid: ``(nx, ny)`` container cells.
        """
        choices = [(label, m) for label, m in map_choices(step) if values_of(m["key"])
                   is not None]
        labels = [label for label, _ in choices] or ["-"]
        picked = self.choice.value if self.choice.value in labels else labels[0]
        self._syncing = True
        try:
            if tuple(self.choice.options) != tuple(labels):
                self.choice.options = labels
            self.choice.value = picked
        finally:
            self._syncing = False
        if not choices:
            self.title.content = "this step has no score maps"
            self.image.visible = self.bar.visible = False
            self.shown = None
            return
        record = dict(choices)[picked]
        values = values_of(record["key"])
        finite = values[np.isfinite(values)]
        vrange = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        p = step.get("placement") or {}
        cell = (int(p["ix"]), int(p["iy"])) if record["chosen"] else None
        image, box = score_map_rgb(values, grid, cell, vrange)
        self.image.image = image
        self.bar.image = colour_bar_rgb(vrange)
        self.image.visible = self.bar.visible = True
        text = f"**{term}** of {picked}: {vrange[0]:.4g} (purple) … {vrange[1]:.4g} (yellow)"
        if cell is not None:
            text += f"  \nchosen cell ({cell[0]}, {cell[1]}): {values[cell]:.4g}"
        self.title.content = text
        self.shown = {"key": record["key"], "cell": cell, "vrange": vrange, "box": box,
                      "size": (image.shape[1], image.shape[0])}
