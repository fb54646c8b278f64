"""RGB images of the replay's GUI panels: TSDF slices, cost heat maps, object thumbnails.

Arrays in, ``uint8`` images out; no widgets here (``web.panels`` shows them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

INFEASIBLE_RGB = np.array([70, 70, 70], dtype=np.uint8)
CHOSEN_RGB = np.array([255, 40, 40], dtype=np.uint8)
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98],
                     [253, 231, 37]], dtype=np.float64)


def _colormap(t: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Maps ``t`` in [0, 1] through piecewise-linear colour anchors to uint8 RGB."""
    x = np.clip(t, 0.0, 1.0) * (len(anchors) - 1)
    lo = np.minimum(np.floor(x).astype(int), len(anchors) - 2)
    f = (x - lo)[..., None]
    return (anchors[lo] * (1 - f) + anchors[lo + 1] * f).astype(np.uint8)


def tsdf_slice_rgb(tsdf: np.ndarray, k: int, truncation: float, scale: int = 4) -> np.ndarray:
    """RGB image of TSDF slice ``k``: red occupied (< 0), white surface, blue free (> 0)."""
    anchors = np.array([[180, 20, 30], [255, 255, 255], [30, 80, 200]], dtype=np.float64)
    t = (tsdf[:, :, k] / max(truncation, 1e-6) + 1.0) / 2.0
    rgb = np.ascontiguousarray(_colormap(t, anchors)[:, ::-1].transpose(1, 0, 2))
    return np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)


def _outline(tile: np.ndarray, x0: int, y0: int, size: int, ring: int | None = None) -> None:
    """Draws a ring ``ring`` px wide (default one cell) around the ``size`` x ``size`` pixel
    cell at ``(x0, y0)``."""
    ring = size if ring is None else ring
    inner = tile[x0: x0 + size, y0: y0 + size].copy()
    tile[max(x0 - ring, 0): x0 + size + ring, max(y0 - ring, 0): y0 + size + ring] = CHOSEN_RGB
    tile[x0: x0 + size, y0: y0 + size] = inner


def heatmap_rgb(maps: Sequence[np.ndarray], grid: tuple[int, int], chosen: Sequence[tuple | None],
                vrange: tuple[float, float], scale: int = 4) -> np.ndarray:
    """Cost maps over footprint positions ``[X', Y']`` tiled left to right as one RGB image.

    Args:
        maps: one map per yaw; inf or NaN marks an infeasible position.
        grid: ``(nx, ny)`` container cells; each tile is padded to this size.
        chosen: per map, the ``(ix, iy)`` to outline, or None.
        vrange: values mapped to the low and high ends of the colour map.
        scale: pixels per cell.
    """
    nx, ny = grid
    lo, hi = vrange
    tiles = []
    for values, mark in zip(maps, chosen, strict=True):
        tile = np.zeros((nx, ny, 3), dtype=np.uint8) + 255
        finite = np.isfinite(values)
        t = (np.where(finite, values, lo) - lo) / (hi - lo if hi > lo else 1.0)
        rgb = np.where(finite[..., None], _colormap(t, _VIRIDIS), INFEASIBLE_RGB)
        tile[: values.shape[0], : values.shape[1]] = rgb
        tile = np.repeat(np.repeat(tile, scale, axis=0), scale, axis=1)
        if mark is not None:
            _outline(tile, mark[0] * scale, mark[1] * scale, scale)
        tiles.append(np.ascontiguousarray(tile[:, ::-1].transpose(1, 0, 2)))
        tiles.append(np.full((ny * scale, 2, 3), 255, dtype=np.uint8))
    return np.concatenate(tiles[:-1], axis=1) if tiles else np.full((8, 8, 3), 255, np.uint8)


def thumbnail_rgb(name: str, info: dict, size: int = 64,
                  rgb: tuple[int, int, int] | None = None) -> np.ndarray:
    """Top view of an object: its top heightmap shaded in ``rgb`` (default: the object's
    own colour), ``uint8[size, size, 3]``."""
    from planner.container import ContainerSpec
    from planner.meshgen import TriangleMesh
    from planner.rasterize import shape_from_mesh
    from web.meshes import object_mesh, object_rgb

    vertices, faces = object_mesh(name, info)
    extent = float(np.max(np.ptp(vertices, axis=0)))
    cell = max(extent, 0.01) / 24
    grid = ContainerSpec(width=cell * 32, depth=cell * 32, height=cell * 32 * 5,
                         cell_xy=cell, cell_z=cell / 5)
    try:
        top = shape_from_mesh(TriangleMesh(vertices, faces), name, grid, yaws=(0.0,))
        o = top.orientations[0]
        shade = np.where(o.mask, 0.45 + 0.55 * o.top / max(o.height, 1e-9), np.nan)
    except Exception:  # a mesh the rasteriser refuses: show its colour only
        shade = np.ones((8, 8))
    tile = np.full((32, 32), np.nan)
    w, d = min(shade.shape[0], 32), min(shade.shape[1], 32)
    x0, y0 = (32 - w) // 2, (32 - d) // 2
    tile[x0:x0 + w, y0:y0 + d] = shade[:w, :d]
    colour = np.asarray(object_rgb(info) if rgb is None else rgb, dtype=float)
    image = np.where(np.isnan(tile)[..., None], 255.0, tile[..., None] * colour[None, None])
    image = np.rot90(image)  # x to the right, y up, as seen from above
    return np.kron(image, np.ones((size // 32, size // 32, 1))).astype(np.uint8)



LARGE_SCALE = 16  # pixels per cell of an enlarged score map
_MARGIN = (34, 22)  # [px] left and bottom margins of an enlarged map (axis ticks)


def score_map_rgb(values: np.ndarray, grid: tuple[int, int], chosen: tuple[int, int] | None,
                  vrange: tuple[float, float], scale: int = LARGE_SCALE
                  ) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """One cost map enlarged, with cell ticks every 5 cells along x (bottom) and y (left).

    Args:
        values: the map ``[X', Y']`` over footprint positions (inf / NaN: infeasible).
        grid: ``(nx, ny)`` container cells; the map is padded to this size.
        chosen: ``(ix, iy)`` of the executed placement, ringed in red, or None.
        vrange: values at the two ends of the colour map.
        scale: pixels per cell.

    Returns:
        The image and the pixel box (x0, y0, x1, y1) of the map in it (x right, y up: the
        row of ``iy = 0`` is at the bottom).
    """
    from PIL import Image, ImageDraw

    nx, ny = grid
    ring = max(2, scale // 5)
    tile = heatmap_rgb([values], grid, [None], vrange, scale=scale)
    if chosen is not None:  # a thin ring: a cell-wide one would hide the neighbours
        t = np.ascontiguousarray(tile[::-1].transpose(1, 0, 2))  # back to [x, y] order
        _outline(t, chosen[0] * scale, chosen[1] * scale, scale, ring)
        tile = np.ascontiguousarray(t.transpose(1, 0, 2)[::-1])
    left, bottom = _MARGIN
    image = Image.new("RGB", (left + nx * scale + 8, ny * scale + bottom + 8), (255, 255, 255))
    image.paste(Image.fromarray(tile), (left, 8))
    draw = ImageDraw.Draw(image)
    for i in range(0, nx + 1, 5):
        x = left + i * scale
        draw.line([(x, 8 + ny * scale), (x, 12 + ny * scale)], fill=(60, 60, 60))
        draw.text((x - 4, 14 + ny * scale), str(i), fill=(40, 40, 40))
    for j in range(0, ny + 1, 5):
        y = 8 + (ny - j) * scale
        draw.line([(left - 4, y), (left, y)], fill=(60, 60, 60))
        draw.text((left - 8 - 7 * len(str(j)), y - 6), str(j), fill=(40, 40, 40))
    return np.asarray(image), (left, 8, left + nx * scale, 8 + ny * scale)


def colour_bar_rgb(vrange: tuple[float, float], width: int = 360, height: int = 56) -> np.ndarray:
    """The colour scale of the score maps: the gradient from ``vrange[0]`` to ``vrange[1]``
    with three value ticks, and swatches for infeasible and chosen."""
    from PIL import Image, ImageDraw

    lo, hi = vrange
    bar = _colormap(np.linspace(0.0, 1.0, width - 20)[None, :].repeat(14, axis=0), _VIRIDIS)
    image = Image.new("RGB", (width, height), (255, 255, 255))
    image.paste(Image.fromarray(bar), (10, 4))
    draw = ImageDraw.Draw(image)
    for t in (0.0, 0.5, 1.0):
        x = 10 + round(t * (width - 21))
        draw.line([(x, 18), (x, 22)], fill=(40, 40, 40))
        text = f"{lo + t * (hi - lo):.3g}"
        draw.text((min(max(x - 3 * len(text), 0), width - 6 * len(text)), 23), text,
                  fill=(30, 30, 30))
    for k, (rgb, name) in enumerate(((INFEASIBLE_RGB, "infeasible"), (CHOSEN_RGB, "chosen"))):
        x = 10 + k * 110
        draw.rectangle([x, 40, x + 10, 50], fill=tuple(int(c) for c in rgb))
        draw.text((x + 14, 39), name, fill=(30, 30, 30))
    return np.asarray(image)
