"""The occupancy grid holds wherever the estimate can go, even where odometry drifts far off."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.engine import FilterConfig, grids_for
from magslam_warp.engine.grid import cast_range, grid_bounds
from magslam_warp.errors import MagslamError
from magslam_warp.io._common import motion_from_poses
from magslam_warp.recording import Recording


def rectangle_loops(loops: int, width: float = 30.0, height: float = 20.0, step: float = 0.5) -> np.ndarray:
    """Poses (x, y, yaw) driving a width x height rectangle ``loops`` times from the origin, heading +x."""
    pts = []
    corners = [(0, 0), (width, 0), (width, height), (0, height), (0, 0)]
    for _ in range(loops):
        for (x0, y0), (x1, y1) in zip(corners[:-1], corners[1:]):
            n = int(round(np.hypot(x1 - x0, y1 - y0) / step))
            yaw = np.arctan2(y1 - y0, x1 - x0)
            for k in range(n):
                pts.append((x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n, yaw))
    return np.array(pts)


def recording_from_odometry(odom: np.ndarray, dt: float = 1.0) -> Recording:
    time = dt * np.arange(odom.shape[0])
    control = np.column_stack([np.r_[0.0, np.diff(time)], motion_from_poses(time, odom)])
    return Recording(time=time, ranges=np.full((odom.shape[0], 3), 2.0), beam_angles=[-0.5, 0.0, 0.5],
                     range_min=0.0, range_max=30.0, no_return=30.0, control=control)


def drifting_odometry(truth: np.ndarray, heading_drift_per_m: float, scale: float) -> np.ndarray:
    """What a wheel odometry with a heading bias and a scale error reports for ``truth``."""
    d = np.diff(truth[:, :2], axis=0)
    dist = np.hypot(d[:, 0], d[:, 1]) * scale
    dyaw = np.diff(np.unwrap(truth[:, 2])) + heading_drift_per_m * dist
    yaw = np.r_[truth[0, 2], truth[0, 2] + np.cumsum(dyaw)]
    mid = yaw[:-1] + 0.5 * dyaw
    xy = np.vstack([truth[:1, :2], truth[:1, :2] + np.cumsum(dist[:, None] * np.column_stack([np.cos(mid),
                                                                                               np.sin(mid)]), 0)])
    return np.column_stack([xy, yaw])


def inside(grid, xy: np.ndarray, margin: float) -> np.ndarray:
    x, y = xy[:, 0], xy[:, 1]
    return ((x - margin >= grid.origin_x) & (x + margin <= grid.origin_x + grid.width * grid.cell_size)
            & (y - margin >= grid.origin_y) & (y + margin <= grid.origin_y + grid.height * grid.cell_size))


def corridor(length: float = 120.0, step: float = 0.5) -> np.ndarray:
    """Poses along a straight corridor, heading +x."""
    x = np.arange(0, length, step)
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


@pytest.mark.parametrize("shape, drift_deg_per_m, scale", [("loops", 0.3, 1.0), ("loops", -0.5, 0.95),
                                                           ("loops", 0.1, 1.03), ("corridor", 0.5, 1.0),
                                                           ("corridor", -0.4, 0.97)])
def test_true_path_stays_inside_the_grid_however_odometry_drifts(shape, drift_deg_per_m, scale):
    # 600 m around a 30 x 20 m building, or 120 m down a corridor
    truth = rectangle_loops(6) if shape == "loops" else corridor()
    odom = drifting_odometry(truth, np.radians(drift_deg_per_m), scale)
    rec = recording_from_odometry(odom)
    config = FilterConfig(cell_size=0.2, mag_cell_size=0.2)
    grid, mag_grid = grids_for(rec, config)
    reach = cast_range(rec, config)
    assert np.all(inside(grid, truth[:, :2], reach))             # every true pose, with the laser's reach around it
    assert (mag_grid.origin_x, mag_grid.origin_y) == (grid.origin_x, grid.origin_y)
    # what the odometry's bounding box plus a fixed margin (the old grid) would have lost
    dr = rec.dead_reckoning()
    lo, hi = dr[:, :2].min(0) - reach - config.grid_margin, dr[:, :2].max(0) + reach + config.grid_margin
    outside_box = np.any((truth[:, :2] < lo) | (truth[:, :2] > hi), axis=1)
    if shape == "corridor":      # the odometry curls the corridor into an arc; the true far end lies outside
        assert outside_box.any()


def test_bounds_are_capped_by_the_path_length_and_reach_odometry_plus_drift_otherwise():
    straight = np.column_stack([np.linspace(0, 10, 21), np.zeros(21), np.zeros(21)])
    rec = recording_from_odometry(straight)
    config = FilterConfig()
    reach = cast_range(rec, config)
    lo, hi = grid_bounds(rec, config)
    # 10 m driven: no pose can be more than 10 * (1 + ratio) m from the start, in any direction
    half = 10 * (1 + config.grid_drift_ratio) + reach
    np.testing.assert_allclose(lo, [-half, -half])
    np.testing.assert_allclose(hi, [half, half])
    long = recording_from_odometry(rectangle_loops(4))        # 400 m around a 30 x 20 m block
    lo, hi = grid_bounds(long, config)
    half = np.hypot(30, 20) + config.grid_drift_ratio * 400.0 + reach
    np.testing.assert_allclose(hi, [half, half], rtol=0.02)


def test_grid_over_the_cell_budget_is_an_error_naming_the_bound():
    rec = recording_from_odometry(rectangle_loops(4))
    with pytest.raises(MagslamError, match=r"over grid_max_cells = 1000; raise cell_size or grid_max_cells, or lower "
                                           r"grid_drift_ratio"):
        grids_for(rec, FilterConfig(grid_max_cells=1000))
