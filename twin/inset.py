"""Video inset: what the planner saw and how it scored the step's object.

For every step of a run, two small images side by side: the container heightmap the planner
planned on (``heightmap_before``), and the cost map of the executed object at its executed
yaw (infeasible positions grey, the executed footprint corner marked white). Both come from
the step files of the run directory; x runs to the right and y up, as seen from above.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from twin.runlog import RunData

_ANCHORS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98],
                     [253, 231, 37]], dtype=float)  # viridis at 0, 1/4, 1/2, 3/4, 1
_INFEASIBLE = (90, 90, 90)


def colour_map(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """``uint8[..., 3]`` viridis-like colours of ``values`` scaled from ``low`` to ``high``;
    non-finite values come out grey."""
    finite = np.isfinite(values)
    t = np.clip((np.where(finite, values, low) - low) / max(high - low, 1e-12), 0.0, 1.0)
    position = t * (len(_ANCHORS) - 1)
    i = np.minimum(position.astype(int), len(_ANCHORS) - 2)
    frac = (position - i)[..., None]
    rgb = _ANCHORS[i] * (1 - frac) + _ANCHORS[i + 1] * frac
    rgb[~finite] = _INFEASIBLE
    return rgb.astype(np.uint8)


def _top_view(grid: np.ndarray) -> np.ndarray:
    """A ``[nx, ny, ...]`` grid as an image seen from above: x right, y up."""
    return np.ascontiguousarray(np.swapaxes(grid, 0, 1)[::-1])


def step_inset(arrays: dict[str, np.ndarray], placement: dict | None, height: float,
               size: int) -> np.ndarray | None:
    """The inset of one step, ``uint8[size, 2 * size + gap, 3]``, or None without a heightmap.

    Args:
        arrays: the step file's arrays.
        placement: the step's executed placement record (or None).
        height: container height [m], the top of the heightmap colour scale.
        size: side of each square in [px].
    """
    if "heightmap_before" not in arrays:
        return None
    panels = [colour_map(arrays["heightmap_before"], 0.0, height)]
    mark = None
    if placement is not None:
        key = f"cost_b{placement['buffer_index']}_r{placement['yaw_index']}"
        if key in arrays:
            cost = np.where(np.isfinite(arrays[key]), arrays[key], np.nan)
            finite = cost[np.isfinite(cost)]
            low, high = (float(finite.min()), float(finite.max())) if finite.size else (0, 1)
            grid = np.full(arrays["heightmap_before"].shape, np.nan)
            grid[:cost.shape[0], :cost.shape[1]] = cost
            panels.append(colour_map(grid, low, high))
            mark = (int(placement["ix"]), int(placement["iy"]))
    gap = max(2, size // 20)
    inset = Image.new("RGB", (len(panels) * size + (len(panels) - 1) * gap, size), (20, 20, 20))
    for k, panel in enumerate(panels):
        image = Image.fromarray(_top_view(panel)).resize((size, size), Image.NEAREST)
        if k == 1 and mark is not None:
            nx, ny = arrays["heightmap_before"].shape
            cx, cy = (mark[0] + 0.5) * size / nx, (ny - mark[1] - 0.5) * size / ny
            r = max(2.0, size / nx)
            ImageDraw.Draw(image).ellipse([cx - r, cy - r, cx + r, cy + r], outline="white",
                                          width=max(1, size // 60))
        inset.paste(image, (k * (size + gap), 0))
    return np.asarray(inset)


def run_insets(run: RunData, size: int) -> list[np.ndarray | None]:
    """One inset per step of ``run`` (see :func:`step_inset`)."""
    height = float(run.run["container"]["height"])
    insets = []
    for i, step in enumerate(run.steps):
        insets.append(step_inset(run.step_arrays(i), step.get("placement"), height, size))
    return insets


def paste_inset(frame: np.ndarray, inset: np.ndarray | None) -> np.ndarray:
    """``frame`` with ``inset`` in its bottom-right corner (a copy; unchanged without one)."""
    if inset is None:
        return frame
    out = np.array(frame, copy=True)
    h, w = inset.shape[:2]
    margin = max(4, frame.shape[0] // 60)
    if h + margin > frame.shape[0] or w + margin > frame.shape[1]:
        return frame
    out[-h - margin:-margin, -w - margin:-margin] = inset
    return out
