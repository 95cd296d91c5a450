"""Host-side replay of a run's map building, for showing the map as it grows.

The engine keeps only the final maps of a run. To show the occupancy and magnetic maps at every
step (the Foxglove file), the map update is replayed here in NumPy from the run's estimated
trajectory: at every schedule entry that was not processed during relocalization, the scan is
inserted at the estimated pose, exactly as the paper does it after resampling ("the global map
is updated according to the mean location among the new distribution").

Occupancy update (log-odds, clamped): every beam with a valid return ``range_min <= r <
range_max`` lowers the cells it crosses before the hit by ``logodds_free`` and raises the cell of
the hit by ``logodds_occupied``; a no-return beam (``r >= range_max``) only clears cells up to
``free_clear_limit`` m and stops before the first cell already occupied (log-odds above
``occupied_threshold`` before this scan), as the engine's kernel does, so a random no-return does
not clear a mapped wall; NaN beams (dropouts) change nothing. Each cell is updated at most once
per scan (a hit wins over a free crossing). The crossed cells are found by sampling each ray
every ``cell_size / 3``, which visits the same cells as exact grid traversal except where a ray
just clips a cell corner. This is a visualisation of the map, not the engine's own map: the
engine's final map (``RunResult.occupancy``) stays the reference for every metric.

Magnetic map: the planar magnitude sqrt(Bx^2 + By^2) of each step is added to the cell of the
estimated position on the magnetic grid; a cell's value is the mean of its samples (NaN where
no sample fell). The engine's approximation fill of missing cells is not replayed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.engine.config import FilterConfig


_ENGINE = FilterConfig()


@dataclass(frozen=True)
class ReplayConfig:
    """Parameters of the replayed map update: the engine's, with FilterConfig's defaults.

    There is one map-update semantics: these are the map fields of
    :class:`~magslam_warp.engine.config.FilterConfig` (see there for their meaning and units),
    and :meth:`from_filter_config` copies them from the configuration a run used.

    Attributes:
        logodds_occupied: ``FilterConfig.log_odds_occupied``: log-odds added at a beam's hit cell.
        logodds_free: ``FilterConfig.log_odds_free``: log-odds added to a cell a beam crosses.
        logodds_min: ``FilterConfig.log_odds_min``: lower clamp.
        logodds_max: ``FilterConfig.log_odds_max``: upper clamp.
        free_clear_limit: ``FilterConfig.free_clear_limit``: no-return beams clear cells up to
            this distance [m].
        occupied_threshold: ``FilterConfig.occupied_threshold``: a no-return beam stops clearing
            before the first cell whose log-odds exceed this.
        beam_stride: ``FilterConfig.map_beam_stride``: insert every n-th beam.
    """

    logodds_occupied: float = _ENGINE.log_odds_occupied
    logodds_free: float = _ENGINE.log_odds_free
    logodds_min: float = _ENGINE.log_odds_min
    logodds_max: float = _ENGINE.log_odds_max
    free_clear_limit: float = _ENGINE.free_clear_limit
    occupied_threshold: float = _ENGINE.occupied_threshold
    beam_stride: int = _ENGINE.map_beam_stride

    @classmethod
    def from_filter_config(cls, config: FilterConfig) -> "ReplayConfig":
        """The map-update fields of the engine's FilterConfig."""
        return cls(float(config.log_odds_occupied), float(config.log_odds_free), float(config.log_odds_min),
                   float(config.log_odds_max), float(config.free_clear_limit), float(config.occupied_threshold),
                   int(config.map_beam_stride))


class OccupancyReplay:
    """A log-odds grid that scans are inserted into, one at a time.

    Args:
        grid: Geometry (``origin_x``, ``origin_y`` [m], ``cell_size`` [m], ``width``, ``height``).
        beam_angles: Beam angles in the body frame [rad], shape (beams,).
        range_min: Smallest valid range [m].
        range_max: Readings at or above it are no-returns [m].
        config: Update parameters.
    """

    def __init__(self, grid, beam_angles: np.ndarray, range_min: float, range_max: float,
                 config: ReplayConfig = ReplayConfig()) -> None:
        self.grid = grid
        self.width, self.height = int(grid.width), int(grid.height)
        self.cell_size = float(grid.cell_size)
        self.origin = np.array([float(grid.origin_x), float(grid.origin_y)])
        self.beams = np.arange(0, len(beam_angles), max(int(config.beam_stride), 1))
        self.beam_angles = np.asarray(beam_angles, dtype=np.float64)[self.beams]
        self.range_min, self.range_max = float(range_min), float(range_max)
        self.config = config
        self.logodds = np.zeros((self.height, self.width), np.float32)
        self._step = self.cell_size / 3.0
        self._mask = np.zeros(self.width * self.height, bool)
        self._percent = np.full((self.height, self.width), -1, np.int8)
        self._touched: list[np.ndarray] = []

    def insert(self, pose, ranges: np.ndarray) -> None:
        """Insert one scan taken at ``pose`` (x [m], y [m], yaw [rad])."""
        x, y, yaw = (float(v) for v in pose)
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(yaw)):
            return
        r = np.asarray(ranges, dtype=np.float64)[self.beams]
        finite = np.isfinite(r)
        hit = finite & (r >= self.range_min) & (r < self.range_max)
        miss = finite & (r >= self.range_max)
        free_len = np.where(hit, r, np.where(miss, min(self.config.free_clear_limit, self.range_max), 0.0))
        angle = yaw + self.beam_angles
        c, s = np.cos(angle), np.sin(angle)
        # free samples every step along each beam, strictly before the end of its free length
        count = np.ceil(free_len / self._step).astype(np.int64)
        beam = np.repeat(np.arange(r.size), count)
        first = np.cumsum(count) - count
        sample = np.arange(beam.size)
        # np.repeat(v, count) is v[beam], gathered faster
        d = (sample - np.repeat(first, count)) * self._step
        cells, inside = self._index(x + d * np.repeat(c, count), y + d * np.repeat(s, count))
        flat = self.logodds.reshape(-1)
        cfg = self.config
        # a no-return beam stops clearing at its first sample in a cell occupied before this scan
        candidate = np.flatnonzero(np.repeat(miss, count) & inside)
        blocked = candidate[flat[cells[candidate]] > cfg.occupied_threshold]
        if blocked.size:
            stop = np.full(r.size, beam.size)
            np.minimum.at(stop, beam[blocked], blocked)
            free_cells = cells[inside & (sample < np.repeat(stop, count))]
        else:                              # no beam stops: every inside sample clears
            free_cells = cells[inside]
        hit_cells = self._cells(x + r[hit] * c[hit], y + r[hit] * s[hit])
        # a hit wins over a free crossing; duplicates in a fancy assignment write one value,
        # so each cell changes at most once per scan
        self._mask[hit_cells] = True
        free_cells = free_cells[~self._mask[free_cells]]
        self._mask[hit_cells] = False
        flat[free_cells] = np.clip(flat[free_cells] + cfg.logodds_free, cfg.logodds_min, cfg.logodds_max)
        flat[hit_cells] = np.clip(flat[hit_cells] + cfg.logodds_occupied, cfg.logodds_min, cfg.logodds_max)
        self._touched.append(free_cells)
        self._touched.append(hit_cells)

    def percent(self) -> np.ndarray:
        """Occupancy probability in percent (int8 0-100, -1 where log-odds is 0), (height, width).

        Kept up to date incrementally: only the cells changed since the last call are recomputed.
        """
        if self._touched:
            cells = np.concatenate(self._touched)
            self._touched.clear()
            l = self.logodds.reshape(-1)[cells].astype(np.float64)
            value = np.rint(100.0 - 100.0 / (1.0 + np.exp(np.clip(l, -700, 700)))).astype(np.int8)
            value[l == 0] = -1
            self._percent.reshape(-1)[cells] = value
        return self._percent

    def _cells(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        cells, ok = self._index(px, py)
        return cells[ok]

    def _index(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index of every point (0 outside the grid) and whether it lies inside."""
        col = np.floor((px - self.origin[0]) / self.cell_size).astype(np.int64)
        row = np.floor((py - self.origin[1]) / self.cell_size).astype(np.int64)
        ok = (col >= 0) & (col < self.width) & (row >= 0) & (row < self.height)
        row *= self.width
        row += col
        row[~ok] = 0
        return row, ok


def map_before(recording, result, entry: int, config: ReplayConfig) -> np.ndarray:
    """A run's occupancy map (log-odds) as it stood when schedule entry ``entry`` began (replayed).

    Args:
        recording: The recording the run consumed.
        result: Its ``RunResult`` (``grid``, ``steps``, ``trajectory``, ``relocalizing``).
        entry: Schedule entry (the first hijack's, for the paper's Fig. 6 background).
        config: The map update (:meth:`ReplayConfig.from_filter_config` of the run's configuration).
    """
    replay = OccupancyReplay(result.grid, recording.beam_angles, recording.range_min, recording.range_max, config)
    steps = np.asarray(result.steps)
    for i in range(min(entry, len(steps))):
        if not result.relocalizing[i]:
            replay.insert(result.trajectory[i], recording.ranges[steps[i]])
    return replay.logodds


class MagneticReplay:
    """Mean planar magnetic magnitude per cell of the magnetic grid, growing sample by sample."""

    def __init__(self, grid) -> None:
        self.grid = grid
        self.width, self.height = int(grid.width), int(grid.height)
        self.cell_size = float(grid.cell_size)
        self.origin = np.array([float(grid.origin_x), float(grid.origin_y)])
        self._sum = np.zeros((self.height, self.width))
        self._count = np.zeros((self.height, self.width), np.int64)

    def insert(self, pose, magnitude: float) -> None:
        """Add one sample [sensor units] at the position of ``pose``; NaN samples are ignored."""
        if not np.isfinite(magnitude) or not np.all(np.isfinite(np.asarray(pose[:2], float))):
            return
        col = int(np.floor((float(pose[0]) - self.origin[0]) / self.cell_size))
        row = int(np.floor((float(pose[1]) - self.origin[1]) / self.cell_size))
        if 0 <= col < self.width and 0 <= row < self.height:
            self._sum[row, col] += float(magnitude)
            self._count[row, col] += 1

    @property
    def mean(self) -> np.ndarray:
        """Mean magnitude per cell, NaN where no sample, shape (height, width)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self._count > 0, self._sum / np.maximum(self._count, 1), np.nan)
