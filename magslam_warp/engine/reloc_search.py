"""The global search at a hijack's reappearance, on the host side: parameters, arrays, one call.

:class:`GlobalSearch` allocates the search's arrays once and, at an entry where runs reset after a
hijack, runs :mod:`magslam_warp.kernels.globalsearch`'s steps on them (distance field, level 1
bounds, frontier, level 2 exact scores, candidates), climbs the candidates with the scan matcher
where the filter has the scan-matched proposal, and seeds the relocalising cloud from them
(``FilterConfig.reloc_global_search`` and the ``reloc_search_*`` fields say how much and why).
The engine calls it outside its captured step, at the entries its runs' hijack flags name (known
before the run starts, like the match table's), after the uniform reset and before the entry's
first snapshot and weighting.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.grid import GridSpec
from magslam_warp.kernels.globalsearch import (global_search_params, launch_box_bounds, launch_candidate_maps,
                                               launch_distance_field, launch_refine_frontier,
                                               launch_seed_cloud, launch_select_candidates,
                                               launch_select_frontier, position_slots)
from magslam_warp.kernels.motion import launch_shift_along_heading
from magslam_warp.kernels.scanmatch import ScanMatchParams, launch_scan_match

FRONTIER_PER_CANDIDATE = 4
"""Level 1 keeps this many boxes per candidate for level 2 (the branch and bound's frontier)."""


def frontier_size(config: FilterConfig) -> int:
    """Boxes level 2 scores exactly per run."""
    return FRONTIER_PER_CANDIDATE * int(config.reloc_search_candidates)


def search_bytes_per_run(grid: GridSpec, config: FilterConfig) -> int:
    """Device memory [bytes] of the search per run (0 when it is off)."""
    if not config.reloc_global_search:
        return 0
    columns, rows = position_slots(grid.width, grid.height, _stride(grid, config))
    k, f = int(config.reloc_search_candidates), frontier_size(config)
    return (grid.width * grid.height          # distance field (uint8)
            + columns * rows * 8              # bound and its yaw per position
            + f * (4 + 4 + 12 + 4 + 4)        # frontier index, bound, pose, score, order
            + k * (12 + 12 + 4 + 4 + 4 + 4 + 4)   # candidates, laser poses, score, climb outputs, map index
            + 16)


def _stride(grid: GridSpec, config: FilterConfig) -> int:
    return max(1, int(round(config.reloc_search_step / grid.cell_size)))


class GlobalSearch:
    """The search's arrays for a batch, and :meth:`run` at a reset entry.

    Args:
        config: The filter's configuration (the ``reloc_search_*`` fields, and the relocalising
            laser and magnetic terms the candidates are scored with).
        grid, mag_grid: The occupancy and magnetic grids.
        run_count: Runs in the batch.
        scan_match: Whether the filter has the scan-matched proposal (the likelihood field is the
            laser term and the candidates are climbed) or scores the count model (ray cast).
        match_params: The scan matcher's parameters.
        cast_range: The count model's cast range R [m].
        beams: Beams per scan.
        range_min, range_max: The sensor's range limits [m].
        laser_offset: The laser's distance ahead of the robot centre [m].
        device: Warp device.
    """

    def __init__(self, config: FilterConfig, grid: GridSpec, mag_grid: GridSpec, run_count: int, *, scan_match: bool,
                 match_params: ScanMatchParams, cast_range: float, beams: int, range_min: float, range_max: float,
                 laser_offset: float, device):
        c = config
        self.config, self.device, self.scan_match = config, device, scan_match
        self.match_params = match_params
        self.laser_offset = float(laser_offset)
        self.geometry, self.mag_geometry = grid.geometry(), mag_grid.geometry()
        if scan_match:
            model, radius = 0, (c.match_kernel_size + 0.5) * grid.cell_size
            temperature = c.match_gain * c.particle_count * c.reloc_temperature_scale
            stride, usable = 1, float(match_params.usable_range)
        else:
            model, radius = 1, c.reloc_laser_tolerance
            temperature = c.laser_temperature * c.reloc_temperature_scale
            stride, usable = c.beam_stride, range_max
        self.params = global_search_params(
            cell_size=grid.cell_size, step=c.reloc_search_step, yaw_step=c.reloc_search_yaw_step,
            yaw_half_width=c.compass_error, max_range=min(c.max_range, usable), range_min=range_min,
            range_max=range_max, beams=beams, beam_stride=stride, model=model, match_radius=radius,
            likelihood_sigma=c.match_likelihood_sigma, laser_temperature=temperature, cast_range=cast_range,
            free_threshold=c.hijack_free_threshold, mag_sigma=c.mag_sigma, mag_unknown_score=c.mag_unknown_score,
            mag_temperature=c.reloc_mag_temperature_scale, laser_offset=laser_offset)
        self.columns, rows = position_slots(grid.width, grid.height, self.params.stride)
        self.box_size = self.params.stride * grid.cell_size
        k, f, r = int(c.reloc_search_candidates), frontier_size(c), run_count
        d = device
        self.field = wp.zeros((r, grid.width * grid.height), dtype=wp.uint8, device=d)
        self.bound = wp.zeros((r, self.columns * rows), dtype=wp.float32, device=d)
        self.bound_yaw = wp.zeros((r, self.columns * rows), dtype=wp.float32, device=d)
        self.frontier_index = wp.zeros((r, f), dtype=wp.int32, device=d)
        self.frontier_bound = wp.zeros((r, f), dtype=wp.float32, device=d)
        self.frontier_count = wp.zeros(r, dtype=wp.int32, device=d)
        self.frontier_pose = wp.zeros((r, f), dtype=wp.vec3, device=d)
        self.frontier_score = wp.zeros((r, f), dtype=wp.float32, device=d)
        self.frontier_order = wp.zeros((r, f), dtype=wp.int32, device=d)
        self.candidate_pose = wp.zeros((r, k), dtype=wp.vec3, device=d)
        self.candidate_laser = wp.zeros((r, k), dtype=wp.vec3, device=d)
        self.candidate_score = wp.zeros((r, k), dtype=wp.float32, device=d)
        self.candidate_count = wp.zeros(r, dtype=wp.int32, device=d)
        self.candidate_map = wp.zeros((r, k), dtype=wp.int32, device=d)
        self.climbing = wp.zeros(r, dtype=wp.int32, device=d)
        self.climb_score = wp.zeros((r, k), dtype=wp.float32, device=d)
        self.climb_loglik = wp.zeros((r, k), dtype=wp.float32, device=d)
        self.climb_matched = wp.zeros((r, k), dtype=wp.int32, device=d)

    def run(self, search, state, static, data, *, maps_per_run: int) -> None:
        """Search every run flagged in ``search`` (runs,) int32 and seed its relocalising cloud.

        Args:
            search: 1 where the run resets after a hijack at this entry.
            state, static, data: The engine's :class:`~magslam_warp.engine.state.FilterState`,
                :class:`~magslam_warp.engine.state.RunArrays` and
                :class:`~magslam_warp.engine.state.RecordingArrays`.
            maps_per_run: Maps per run.
        """
        s, st, rd, c, d, prm, g = state, static, data, self.config, self.device, self.params, self.geometry
        m = int(maps_per_run)
        occupancy = s.occupancy
        launch_distance_field(search, s.map_slot, occupancy, s.bbox, self.field, grid=g,
                              threshold=c.occupied_threshold, radius=prm.field_radius, maps_per_run=m, device=d)
        launch_box_bounds(search, s.laser_on, s.mag_on, s.map_slot, occupancy, s.bbox, self.field, s.mag_fill,
                          rd.ranges, rd.beam_angles, st.schedule, s.entry, rd.mag_planar, rd.compass,
                          st.compass_offset, self.bound, self.bound_yaw, grid=g, mag_grid=self.mag_geometry,
                          params=prm, columns=self.columns, maps_per_run=m, device=d)
        launch_select_frontier(search, self.bound, self.frontier_index, self.frontier_bound, self.frontier_count,
                               device=d)
        launch_refine_frontier(search, s.mag_on, s.map_slot, occupancy, s.cast, s.mag_fill, rd.ranges, rd.beam_angles,
                               st.schedule, s.entry, rd.mag_planar, self.frontier_index, self.frontier_count,
                               self.bound_yaw, self.frontier_pose, self.frontier_score, grid=g,
                               mag_grid=self.mag_geometry, params=prm, match_params=self.match_params,
                               columns=self.columns, maps_per_run=m, device=d)
        launch_select_candidates(search, self.frontier_count, self.frontier_pose, self.frontier_score,
                                 self.frontier_order, self.candidate_pose, self.candidate_score, self.candidate_count,
                                 box_size=self.box_size, yaw_step=prm.yaw_step, device=d)
        jitter_xy, jitter_yaw = self.box_size / 6.0, prm.yaw_step / 6.0
        if self.scan_match:
            # GMapping's climb from each candidate (laser poses, unbounded: no motion prior after a kidnap)
            launch_candidate_maps(search, s.laser_on, s.map_slot, self.candidate_map, self.climbing, device=d)
            launch_shift_along_heading(self.candidate_pose, self.candidate_laser, distance=self.laser_offset, device=d)
            launch_scan_match(self.candidate_laser, self.candidate_count, self.climbing, self.candidate_map,
                              occupancy, rd.ranges, rd.beam_angles, st.schedule, s.entry, self.candidate_laser,
                              self.climb_score, self.climb_loglik, self.climb_matched, grid=g,
                              params=self.match_params, device=d, maps_per_run=m)
            launch_shift_along_heading(self.candidate_laser, self.candidate_pose, distance=-self.laser_offset, device=d)
        launch_seed_cloud(search, self.candidate_pose, self.candidate_count, s.n_active, st.seeds, s.entry,
                          s.particles, uniform_fraction=c.reloc_search_uniform, jitter_xy=jitter_xy,
                          jitter_yaw=jitter_yaw, device=d)

    def candidates(self) -> list[np.ndarray]:
        """Per run the last search's candidates (robot poses, best first), (count, 3) float64 each."""
        n = self.candidate_count.numpy()
        poses = self.candidate_pose.numpy().astype(np.float64)
        return [poses[r, :int(n[r])].copy() for r in range(n.shape[0])]

    def candidate_scores(self) -> list[np.ndarray]:
        """Per run the last search's candidates' exact log-weights (before any climb), best first."""
        n = self.candidate_count.numpy()
        scores = self.candidate_score.numpy().astype(np.float64)
        return [scores[r, :int(n[r])].copy() for r in range(n.shape[0])]

