"""Localization on a saved map: the maps loaded into a batch's state, mapping off for the whole run.

:class:`FixedMaps` holds an occupancy map (log-odds, as the filter keeps it) and/or a magnetic
map (mean planar magnitude per cell) in one map frame, and where the particles start. An
:class:`~magslam_warp.engine.engine.Engine` given ``fixed_maps`` uses the maps' grids instead of
the recording's, writes the maps into every run's slot before the first entry, never runs the map
update, and starts every run either at a known pose or with the hijack reset (uniform over the
mapped free cells, ``hijack_particle_count`` particles, ``reloc_iterations`` of relocalization:
the paper's II.B, here the global localization of a robot that does not know where it is).

With only a magnetic map the occupancy grid covers the magnetic map's extent and the cells under
a known magnetic cell are marked free (the robot drove there), so the uniform reset covers the
mapped area. With only an occupancy map the magnetic map is empty (the magnetic term scores
``mag_unknown_score`` everywhere, so ``laser+mag`` is ``laser``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.grid import GridSpec
from magslam_warp.errors import MagslamError
from magslam_warp.kernels.magnetic import launch_mag_fill

@dataclass
class FixedMaps:
    """Maps a localization run uses unchanged.

    Attributes:
        grid: Occupancy grid geometry (map frame).
        occupancy: Log-odds per cell, (grid.height, grid.width) float32, 0 unknown.
        mag_grid: Magnetic grid geometry: same origin as ``grid``, cell a whole multiple of it.
        mag_mean: Mean planar magnitude per cell [sensor units], (mag_grid.height, mag_grid.width)
            float32, NaN unknown.
        start: Start pose (x [m], y [m], yaw [rad]) in the map frame for every run, or None for
            the uniform reset over the mapped free cells.
    """

    grid: GridSpec
    occupancy: np.ndarray
    mag_grid: GridSpec
    mag_mean: np.ndarray
    start: tuple[float, float, float] | None = None


def occupancy_logodds(occupancy: np.ndarray, config: FilterConfig) -> np.ndarray:
    """Log-odds of a ROS occupancy array (-1 unknown, 0..100 percent): occupied (> 50) at
    ``log_odds_max``, free (< 50) at ``log_odds_min``, unknown and 50 at 0."""
    occ = np.asarray(occupancy)
    out = np.zeros(occ.shape, np.float32)
    out[(occ >= 0) & (occ < 50)] = config.log_odds_min
    out[occ > 50] = config.log_odds_max
    return out


def fixed_maps(config: FilterConfig, *, occupancy: np.ndarray | None = None, resolution: float | None = None,
               origin: tuple[float, float] | None = None, mag_mean: np.ndarray | None = None,
               mag_origin: tuple[float, float] | None = None, mag_cell_size: float | None = None,
               start=None) -> FixedMaps:
    """Build :class:`FixedMaps` from a ROS occupancy array and/or a magnetic mean array.

    The occupancy grid is the occupancy map's own (its resolution must equal
    ``config.cell_size``); the magnetic map is resampled (nearest cell centre) onto a grid of
    ``config.mag_cell_size`` cells sharing the occupancy grid's origin. Without an occupancy map,
    the grid covers the magnetic map at ``config.cell_size``.

    Raises:
        MagslamError: neither map, a resolution that is not the configured cell size, or a grid
            over ``config.grid_max_cells``.
    """
    if occupancy is None and mag_mean is None:
        raise MagslamError("localize: give an occupancy map, a magnetic map or both")
    cell = float(config.cell_size)
    mag_cell = float(config.mag_cell_size)
    if occupancy is not None:
        if resolution is None or origin is None:
            raise MagslamError("localize: an occupancy map needs its resolution and origin")
        if abs(float(resolution) - cell) > 1e-6 * cell:
            raise MagslamError(f"localize: the occupancy map's resolution {resolution} m is not the filter's "
                               f"cell_size {cell} m (set cell_size to it)")
        occ = np.asarray(occupancy)
        ox, oy = float(origin[0]), float(origin[1])
        # the magnetic grid shares the corner; the occupancy grid is padded to whole magnetic cells
        ratio = mag_cell / cell
        mag_w = int(math.ceil(occ.shape[1] / ratio - 1e-9))
        mag_h = int(math.ceil(occ.shape[0] / ratio - 1e-9))
    else:
        mm = np.asarray(mag_mean)
        ox = float(mag_origin[0])
        oy = float(mag_origin[1])
        mag_w = int(math.ceil(mm.shape[1] * float(mag_cell_size) / mag_cell - 1e-9))
        mag_h = int(math.ceil(mm.shape[0] * float(mag_cell_size) / mag_cell - 1e-9))
    width = int(math.ceil(mag_w * mag_cell / cell - 1e-9))
    height = int(math.ceil(mag_h * mag_cell / cell - 1e-9))
    if width * height > config.grid_max_cells:
        raise MagslamError(f"localize: the map needs {width} x {height} cells, over grid_max_cells = "
                           f"{config.grid_max_cells}")
    grid = GridSpec(ox, oy, cell, width, height)
    mag_grid = GridSpec(ox, oy, mag_cell, mag_w, mag_h)
    logodds = np.zeros((height, width), np.float32)
    if occupancy is not None:
        lo = occupancy_logodds(occupancy, config)
        logodds[:lo.shape[0], :lo.shape[1]] = lo
    mag = np.full((mag_h, mag_w), np.nan, np.float32)
    if mag_mean is not None:
        src = np.asarray(mag_mean, np.float32)
        sx, sy, sc = float(mag_origin[0]), float(mag_origin[1]), float(mag_cell_size)
        cx = ox + (np.arange(mag_w) + 0.5) * mag_cell
        cy = oy + (np.arange(mag_h) + 0.5) * mag_cell
        col = np.floor((cx - sx) / sc).astype(np.int64)
        row = np.floor((cy - sy) / sc).astype(np.int64)
        okc = (col >= 0) & (col < src.shape[1])
        okr = (row >= 0) & (row < src.shape[0])
        sub = src[np.clip(row, 0, src.shape[0] - 1)][:, np.clip(col, 0, src.shape[1] - 1)]
        mag = np.where(okr[:, None] & okc[None, :], sub, np.nan).astype(np.float32)
        if occupancy is None:
            # the robot drove where the magnetic map has samples: those cells are free
            known = np.isfinite(mag)
            fine = np.repeat(np.repeat(known, int(round(mag_cell / cell)), axis=0), int(round(mag_cell / cell)), axis=1)
            logodds[:fine.shape[0], :fine.shape[1]][fine[:height, :width]] = config.log_odds_min
    if start is not None:
        start = tuple(float(v) for v in start)
        if len(start) != 3 or not all(math.isfinite(v) for v in start):
            raise MagslamError(f"localize: the start pose must be three finite numbers x, y, yaw, got {start}")
    return FixedMaps(grid, logodds, mag_grid, mag, start)


def load_into_state(state, maps: FixedMaps, run_count: int, config: FilterConfig, device) -> None:
    """Write the maps into every run's slot of ``state`` (occupancy, cast bytes, known box, magnetic
    sums, counts and the filled map) and the start pose, if any, into the particles."""
    occ = np.ascontiguousarray(maps.occupancy, np.float32)
    tiled = np.tile(occ.reshape(1, -1), (run_count, 1))       # a map a row
    state.occupancy.assign(wp.array(tiled, dtype=wp.float32, device=device))
    cast = (tiled > config.occupied_threshold).astype(np.uint8)
    state.cast.assign(wp.array(cast, dtype=wp.uint8, device=device))
    known = np.argwhere(occ != 0)
    if known.size:
        (iy0, ix0), (iy1, ix1) = known.min(axis=0), known.max(axis=0)
        bbox = np.tile(np.array([[ix0, iy0, ix1, iy1]], np.int32), (run_count, 1))
        state.bbox.assign(wp.array(bbox, dtype=wp.int32, device=device))
    mag = np.ascontiguousarray(maps.mag_mean, np.float32)
    have = np.isfinite(mag)
    sums = np.tile(np.where(have, mag, 0.0)[None], (run_count, 1, 1)).astype(np.float32)
    counts = np.tile(have.astype(np.int32)[None], (run_count, 1, 1))
    state.mag_sum.assign(wp.array(sums, dtype=wp.float32, device=device))
    state.mag_count.assign(wp.array(counts, dtype=wp.int32, device=device))
    launch_mag_fill(state.mag_sum, state.mag_count, state.mag_fill,
                    fill_radius_cells=config.mag_fill_radius / maps.mag_grid.cell_size, device=device)
    if maps.start is not None:
        p = np.tile(np.array(maps.start, np.float32)[None, None, :], (run_count, state.particles.shape[1], 1))
        state.particles.assign(wp.array(p, dtype=wp.vec3, device=device))
