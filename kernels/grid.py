"""Grid geometry as one Warp struct, passed to every kernel that reads or writes a grid.

A grid is ``width`` x ``height`` square cells of edge ``cell_size`` [m], cell (0, 0) having its
corner at (``origin_x``, ``origin_y``) [m] in the SLAM frame; arrays over it are row-major, index
``iy * width + ix``. Host code builds it from :class:`magslam_warp.engine.grid.GridSpec` with
:func:`grid_geometry`; kernels take it as one argument instead of four loose scalars.
"""

from __future__ import annotations

import warp as wp


@wp.struct
class GridGeometry:
    """A regular grid: cells along x and y, corner of cell (0, 0) [m], cell edge [m]."""

    width: int
    height: int
    origin_x: float
    origin_y: float
    cell_size: float


def grid_geometry(width: int, height: int, origin_x: float, origin_y: float, cell_size: float) -> GridGeometry:
    """A :class:`GridGeometry` with the given fields (host side)."""
    g = GridGeometry()
    g.width = int(width)
    g.height = int(height)
    g.origin_x = float(origin_x)
    g.origin_y = float(origin_y)
    g.cell_size = float(cell_size)
    return g


@wp.func
def cell_index(g: GridGeometry, x: float, y: float) -> int:
    """Row-major index of the cell holding (x, y) [m], or -1 outside the grid."""
    ix = int(wp.floor((x - g.origin_x) / g.cell_size))
    iy = int(wp.floor((y - g.origin_y) / g.cell_size))
    if ix < 0 or iy < 0 or ix >= g.width or iy >= g.height:
        return -1
    return iy * g.width + ix
