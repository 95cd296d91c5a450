"""Hijack reset (paper II.B): particles spread uniformly over the mapped free space.

At a hijack the run's particles are replaced by ``hijack_count`` particles with x, y uniform over
the *free* known cells (log-odds below ``free_threshold``) and yaw uniform in [-pi, pi); the run
then relocalises for ``reloc_iterations`` entries. Free cells are drawn by rejection: a point
uniform in the bounding box of the known cells (every cell the map update has touched so far,
see :mod:`magslam_warp.kernels.mapping`) is redrawn, up to ``tries`` times, until it falls in a
free cell (the last draw is kept when none does). The corridor's free space is a fraction of
that box (walls, the space seen past open doors, the box corners), so this multiplies the
particle density where the robot can actually be, without changing the uniform prior over it.

With a compass (``yaw_half_width`` > 0 and a finite ``compass_offset`` and reading) the yaw is
instead uniform within ``yaw_half_width`` of the compass yaw ``wrap(compass - compass_offset)``
(the compass array is in the counter-clockwise yaw sense, see :mod:`magslam_warp.engine.engine`).

When nothing has been mapped yet there is nothing to relocalise against: the run restarts at
the SLAM origin with ``particle_count`` particles, as at step 0.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.rng import PURPOSE_HIJACK, stream


@wp.func
def compass_heading(compass: wp.array(dtype=wp.float32), compass_offset: wp.array(dtype=wp.float32),
                    schedule: wp.array2d(dtype=wp.int32), entry: int, run: int, yaw_half_width: float) -> wp.vec2:
    """(1, compass yaw ``compass - compass_offset``, not wrapped) where the run has a compass reading,
    an offset and a band (``yaw_half_width`` > 0) at ``entry``, else (0, 0): the rule by which a
    relocalising draw (this reset, the global search's yaw boxes) keeps to the compass band."""
    heading = compass[schedule[run, entry]]
    offset = compass_offset[run]
    if yaw_half_width > 0.0 and heading == heading and offset == offset:
        return wp.vec2(1.0, heading - offset)
    return wp.vec2(0.0, 0.0)


@wp.kernel(enable_backward=False)
def hijack_reset_kernel(reset: wp.array(dtype=wp.int32), map_slot: wp.array(dtype=wp.int32), maps_per_run: int,
                        bbox: wp.array2d(dtype=wp.int32),
                        seeds: wp.array(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                        occupancy: wp.array2d(dtype=wp.float32), geometry: GridGeometry,
                        schedule: wp.array2d(dtype=wp.int32), compass: wp.array(dtype=wp.float32),
                        compass_offset: wp.array(dtype=wp.float32), yaw_half_width: float,
                        free_threshold: float, tries: int,
                        hijack_count: int, particle_count: int, reloc_iterations: int,
                        particles: wp.array2d(dtype=wp.vec3), carry: wp.array2d(dtype=wp.float32),
                        n_active: wp.array(dtype=wp.int32), reloc_left: wp.array(dtype=wp.int32),
                        map_index: wp.array2d(dtype=wp.int32)):
    run, p = wp.tid()
    if reset[run] == 0:
        return
    width = geometry.width
    height = geometry.height
    origin_x = geometry.origin_x
    origin_y = geometry.origin_y
    cell_size = geometry.cell_size
    carry[run, p] = 0.0
    slot = map_slot[run]
    row = run * maps_per_run + slot
    map_index[run, p] = slot
    known = bbox[row, 0] <= bbox[row, 2] and bbox[row, 1] <= bbox[row, 3]
    if not known:
        if p < particle_count:
            particles[run, p] = wp.vec3(0.0, 0.0, 0.0)
        if p == 0:
            n_active[run] = particle_count
            reloc_left[run] = 0
        return
    if p < hijack_count:
        x0 = origin_x + float(bbox[row, 0]) * cell_size
        y0 = origin_y + float(bbox[row, 1]) * cell_size
        x1 = origin_x + float(bbox[row, 2] + 1) * cell_size
        y1 = origin_y + float(bbox[row, 3] + 1) * cell_size
        state = stream(seeds[run], entry[0], PURPOSE_HIJACK, p)
        x = float(0.0)
        y = float(0.0)
        for t in range(tries):
            x = x0 + (x1 - x0) * wp.randf(state)
            y = y0 + (y1 - y0) * wp.randf(state)
            ix = wp.clamp(int(wp.floor((x - origin_x) / cell_size)), 0, width - 1)
            iy = wp.clamp(int(wp.floor((y - origin_y) / cell_size)), 0, height - 1)
            if occupancy[row, iy * width + ix] < free_threshold:
                break
        u = wp.randf(state)
        yaw = -wp.pi + 2.0 * wp.pi * u
        band = compass_heading(compass, compass_offset, schedule, entry[0], run, yaw_half_width)
        if band[0] > 0.0:
            yaw = wrap_angle(band[1] + yaw_half_width * (2.0 * u - 1.0))
        particles[run, p] = wp.vec3(x, y, wp.min(yaw, wp.pi - 1.0e-6))
    if p == 0:
        n_active[run] = hijack_count
        reloc_left[run] = reloc_iterations


def launch_hijack_reset(reset, bbox, seeds, entry, occupancy, schedule, compass, compass_offset, particles, carry,
                        n_active, reloc_left, *, geometry: GridGeometry, free_threshold: float, tries: int, yaw_half_width: float,
                        hijack_count: int, particle_count: int, reloc_iterations: int, map_slot=None,
                        map_index=None, maps_per_run: int = 1, device) -> None:
    """Reset the particles of every run flagged in ``reset`` (runs,) uniformly over its free known cells.

    With several maps per run (one per particle), the reset draws over map ``map_slot[run]`` (the
    best particle's) and every particle of the run takes that map (``map_index`` set to it): the
    relocalising particles all match against the one map the run trusts most.

    Args:
        bbox: Known-cell box (min_ix, min_iy, max_ix, max_iy) per map, shape (runs * maps_per_run, 4).
        occupancy: Log-odds grids of all maps, a map a row, shape (runs * maps_per_run, height * width).
        map_slot: Map of each run to reset over, shape (runs,) int32 (None: map 0).
        map_index: Map of each particle, shape (runs, particles), set for reset runs (None: scratch).
        geometry: Their grid (:class:`~magslam_warp.kernels.grid.GridGeometry`).
        schedule: Recording step per (run, entry); compass: compass yaw [rad] per step (NaN absent);
            compass_offset: compass yaw of the SLAM frame's yaw 0 per run (NaN: no compass).
        particles: Poses, shape (runs, particles), at least ``hijack_count`` wide.
        carry: Carried log-weights, zeroed for reset runs.
        n_active: Set to ``hijack_count`` (``particle_count`` when nothing is mapped).
        reloc_left: Set to ``reloc_iterations`` (0 when nothing is mapped).
        free_threshold: A cell is free when its log-odds are below this; tries: rejection draws.
        yaw_half_width: Yaw half-width around the compass [rad]; 0: yaw uniform in [-pi, pi).
    """
    if map_slot is None:
        map_slot = wp.zeros(particles.shape[0], dtype=wp.int32, device=device)
    if map_index is None:
        map_index = wp.zeros(particles.shape, dtype=wp.int32, device=device)
    wp.launch(hijack_reset_kernel, dim=particles.shape, device=device,
              inputs=[reset, map_slot, int(maps_per_run), bbox, seeds, entry, occupancy, geometry, schedule, compass,
                      compass_offset, float(yaw_half_width), float(free_threshold), int(tries), int(hijack_count), int(particle_count),
                      int(reloc_iterations), particles, carry, n_active, reloc_left, map_index])
