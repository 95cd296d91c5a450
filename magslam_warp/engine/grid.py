"""Grid geometry: GridSpec and the extent of the maps derived from a recording.

The SLAM frame starts at the origin, and the grid must hold every pose the estimate can reach,
or the filter loses its map (outside the grid nothing is mapped and nothing can be matched).
Where the estimate goes is not where odometry goes: real odometry drifts in heading, which
swings the rest of the path around (on the CARMEN logs of ``../shared/datasets/carmen`` the
reference path leaves the dead-reckoned path's bounding box by up to 29 m, and lies up to 85 %
of the distance travelled away from it). A drift in heading does not, however, move a pose much
further from the start: a rotation about any earlier pose keeps the distances along the path.
So the grid is a square centred on the start, of half-width

    H = min(L * (1 + r), D + max(grid_margin, r * L)) + R

with ``L`` the distance travelled (odometry), ``D`` the largest distance from the start of the
dead-reckoned paths (each segment restarted at the origin, as a segment mapped on its own
looks, and without restarts, the layout when relocalisation succeeds), ``r`` =
``grid_drift_ratio`` (how much further from the start than odometry says, per metre driven,
the robot may really be: odometry's scale error plus what a heading drift adds) and ``R`` the
ray-cast range (the map reaches that far around every pose). ``L * (1 + r)`` is the hard bound:
no pose lies further from the start than the path is long. On the four CARMEN logs the
reference path's farthest point from the start exceeds odometry's by at most 2.3 % of the
distance travelled (seattle; csail 0.7 %, fhw and freiburg-079 lie nearer than odometry), but
an odometry that under-reads distance (freiburg-079's is about 7 % short) or curls a straight
corridor into an arc (a bias of k rad/m shortens the chord of a path of length L by about
k^2 L^3 / 24) brings the far end nearer than it is, so the default r = 0.1 covers a 7 % scale
error plus some curl. It is a bound for odometry that behaves like that, not a guarantee: a
stronger curl over a long straight run exceeds it (the complete answer is a grid that grows
when the estimate nears its edge, which the engine does not do yet). The cost is memory: a
square of side 2H instead of odometry's bounding box plus a margin (for the CARMEN logs 4.6-7.6x
the cells, 2.1-4.0 million at 0.1 m; BENCHMARKS.md). The grid depends only on the recording and
the configuration, never on the runs of a batch. Anything outside it is ignored by the map
update and is free space for the ray cast.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.odometry_sign import motion_recording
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


def grid_bounds(recording: Recording, config: FilterConfig, device=None) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners [m] of the square the grid covers, centred on the start (see the module docstring).

    A bounding box of odometry widened by the same drift would be smaller on a long thin
    corridor, but it is no bound: odometry that curls a straight corridor into an arc leaves the
    far end outside it (tests/test_engine_grid.py), while the distance from the start is what a
    heading drift changes least. The odometry is the one the filter composes
    (:func:`~magslam_warp.engine.odometry_sign.motion_recording`; its signs as the filter on
    ``device`` decides them, None: the CPU).
    """
    recording = motion_recording(recording, config, device)
    odometry = recording if config.exact_odometry or recording.odometry is None else \
        dataclasses.replace(recording, odometry=None)      # the odometry the motion model composes
    paths = np.concatenate([odometry.dead_reckoning(restart_at_hijack=True),
                            odometry.dead_reckoning(restart_at_hijack=False), np.zeros((1, 3))])[:, :2]
    farthest = float(np.hypot(paths[:, 0], paths[:, 1]).max())
    travelled = float(np.sum(np.abs(recording.control[:, 0].astype(np.float64) * recording.control[:, 1])))
    drift = max(config.grid_margin, config.grid_drift_ratio * travelled)
    reach = cast_range(recording, config)
    half = min(travelled * (1 + config.grid_drift_ratio), farthest + drift) + reach
    return np.array([-half, -half]), np.array([half, half])


def grids_for(recording: Recording, config: FilterConfig, device=None) -> tuple[GridSpec, GridSpec]:
    """Occupancy and magnetic grids for a recording (see the module docstring) and a filter on
    ``device`` (None: the CPU; :func:`grid_bounds`).

    Raises:
        MagslamError: When the occupancy grid would exceed ``config.grid_max_cells``.
    """
    lo, hi = grid_bounds(recording, config, device)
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
            f"the map would need {width} x {height} cells at {config.cell_size} m (odometry's reach plus "
            f"grid_drift_ratio = {config.grid_drift_ratio:g} of the distance travelled), over grid_max_cells = "
            f"{config.grid_max_cells}; raise cell_size or grid_max_cells, or lower grid_drift_ratio")
    return (GridSpec(ox, oy, config.cell_size, width, height), GridSpec(ox, oy, mag_cell, mag_w, mag_h))
