"""Ground-truth occupancy of a simulated world, for map-quality evaluation."""

from __future__ import annotations

import numpy as np

from magslam_warp.errors import MagslamError
from magslam_warp.sim.worlds import World

MAP_MARGIN = 1.0
"""Free border [m] around the world's bounds in :func:`world_map`."""


def rasterize(world: World, cell_size: float) -> tuple[np.ndarray, tuple[float, float]]:
    """Occupancy of ``world`` on a grid of ``cell_size`` [m] cells.

    Returns:
        ``(occupancy, origin_xy)``: bool array of shape (H, W), ``occupancy[iy, ix]`` true where the
        cell x in [ox + ix c, ox + (ix + 1) c), y in [oy + iy c, ...) holds a wall (every cell a
        wall segment passes through) or lies inside a solid box (furniture); origin_xy = (ox, oy)
        [m] is the corner of cell (0, 0), a ``MAP_MARGIN`` outside the world's bounds.
    """
    if not (np.isfinite(cell_size) and cell_size > 0):
        raise MagslamError(f"world_map: cell_size must be > 0, got {cell_size!r}")
    xmin, ymin, xmax, ymax = world.bounds
    ox, oy = xmin - MAP_MARGIN, ymin - MAP_MARGIN
    width = int(np.ceil((xmax - xmin + 2 * MAP_MARGIN) / cell_size))
    height = int(np.ceil((ymax - ymin + 2 * MAP_MARGIN) / cell_size))
    if width * height > 200_000_000:
        raise MagslamError(f"world_map: a {width} x {height} grid is too large; use a larger cell_size")
    occ = np.zeros((height, width), bool)
    seg = world.segments
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    for (x0, y0, x1, y1), length in zip(seg, lengths):
        t = np.linspace(0.0, 1.0, max(int(np.ceil(length / (cell_size / 4))), 1) + 1)
        ix = np.floor((x0 + t * (x1 - x0) - ox) / cell_size).astype(int)
        iy = np.floor((y0 + t * (y1 - y0) - oy) / cell_size).astype(int)
        occ[np.clip(iy, 0, height - 1), np.clip(ix, 0, width - 1)] = True
    cx = ox + (np.arange(width) + 0.5) * cell_size
    cy = oy + (np.arange(height) + 0.5) * cell_size
    for bx0, by0, bx1, by1 in world.boxes:
        cols = (cx >= bx0) & (cx <= bx1)
        rows = (cy >= by0) & (cy <= by1)
        occ[np.ix_(rows, cols)] = True
    return occ, (float(ox), float(oy))
