"""Grid geometry: GridSpec and the extent of the maps derived from a recording.

The SLAM frame starts at the origin, and after a hijack the filter relocalises onto the map
built so far, so every pose the filter can reach lies near the dead-reckoned path. The extent is
the bounding box of the union of two dead-reckoned paths: with each segment restarted at the
origin (what a segment mapped on its own looks like) and without restarts (the robot's true
layout when relocalisation succeeds), expanded by the ray-cast maximum range (the map reaches
that far around every pose) plus ``grid_margin`` for odometry drift. The grid depends only on the
recording and the configuration, never on the runs of a batch. Anything outside it is ignored by
the map update and is free space for the ray cast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magslam_warp.engine.config import FilterConfig
from magslam_warp.errors import MagslamError
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.recording import Recording


@dataclass(frozen=True)
class GridSpec:
    """A regular grid in the SLAM frame.

    Attributes:
        origin_x: x of the corner of cell (0, 0) [m].
        origin_y: y of the corner of cell (0, 0) [m].
        cell_size: Cell edge [m].
        width: Cells along x.
        height: Cells along y.
    """

    origin_x: float
    origin_y: float
    cell_size: float
    width: int
    height: int

    @property
    def cells(self) -> int:
        return self.width * self.height

    def geometry(self):
        """The grid as the kernels' :class:`magslam_warp.kernels.grid.GridGeometry` struct."""
        return grid_geometry(self.width, self.height, self.origin_x, self.origin_y, self.cell_size)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """(ix, iy) of the cell holding point (x, y) [m]."""
        return (int(math.floor((x - self.origin_x) / self.cell_size)),
                int(math.floor((y - self.origin_y) / self.cell_size)))


def cast_range(recording: Recording, config: FilterConfig) -> float:
    """The ray-cast maximum range R [m]: the configured one capped by the sensor's range_max."""
    return float(min(config.max_range, recording.range_max))


def grids_for(recording: Recording, config: FilterConfig) -> tuple[GridSpec, GridSpec]:
    """Occupancy and magnetic grids for a recording (see the module docstring).

    Raises:
        MagslamError: When the occupancy grid would exceed ``config.grid_max_cells``.
    """
    paths = np.concatenate([recording.dead_reckoning(restart_at_hijack=True),
                            recording.dead_reckoning(restart_at_hijack=False), np.zeros((1, 3))])
    reach = cast_range(recording, config) + config.grid_margin
    lo = paths[:, :2].min(axis=0) - reach
    hi = paths[:, :2].max(axis=0) + reach
    mag_cell = config.mag_cell_size
    # snap the origin to the magnetic cell so both grids share corners
    ox = math.floor(lo[0] / mag_cell) * mag_cell
    oy = math.floor(lo[1] / mag_cell) * mag_cell
    mag_w = int(math.ceil((hi[0] - ox) / mag_cell))
    mag_h = int(math.ceil((hi[1] - oy) / mag_cell))
    width = int(math.ceil(mag_w * mag_cell / config.cell_size - 1e-9))
    height = int(math.ceil(mag_h * mag_cell / config.cell_size - 1e-9))
    if width * height > config.grid_max_cells:
        raise MagslamError(
            f"the map would need {width} x {height} cells at "
            f"{config.cell_size} m, over grid_max_cells = {config.grid_max_cells}; raise cell_size or grid_max_cells")
    return (GridSpec(ox, oy, config.cell_size, width, height), GridSpec(ox, oy, mag_cell, mag_w, mag_h))
