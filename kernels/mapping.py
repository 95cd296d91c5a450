"""Occupancy map update from the estimated pose (paper II.A.5): log-odds along every beam.

Each beam of the entry's scan is traversed from the estimated pose with the same exact grid
traversal as the ray cast. For a return in [range_min, range_max) the cell that holds the end
point is *occupied* and every cell before it *free* (the paper's update). A no-return reading
(range >= range_max) only clears cells whose entry distance is below ``free_clear_limit``, and
its clearing ray stops before the first cell that is currently occupied (log-odds above
``threshold``, the ray cast's occupied threshold, as the map stood before this scan): a
no-return says nothing was seen, not that a wall already mapped is gone. Without the stop the
simulator's random no-return dropouts (0.5 % of the beams) cleared fans of cells up to 4 m
straight through mapped walls, which then counted as known free space outside the corridors
(white fans in the final maps, hijack particles drawn there). Dropouts (NaN) and readings
under range_min are skipped, as is everything outside the grid. A cell is updated at most once
per scan: the first pass marks cells (``atomic_or`` of a free and an occupied bit; occupied beats
free), the second pass claims each mark (``atomic_and`` clears the cell's bits and returns what
they were: one thread sees them set) and applies ``clamp(l + l_occ or l_free, l_min, l_max)``
exactly once, so the result does not depend on thread order. The marks are 2 bits a cell, 16
cells to an int32 word (:data:`MARK_CELLS_PER_WORD`, :func:`mark_words` a map): a scratch array that
is all 0 between scans, 0.25 bytes a cell instead of the 4 of an int32 a cell. The occupied-cell stop is applied
in the first pass only, which reads the log-odds while nobody writes them; the second pass
walks each beam's full length and claims whatever marks lie on it, a superset of the cells its
first pass marked, so every mark is still claimed exactly once. The byte grid used by the ray
cast is refreshed in the same pass (1 where the log-odds exceed ``threshold``), and the per-run
bounding box of the known (ever updated) cells grows with ``atomic_min``/``atomic_max``.
Where the loop search keeps wall ages, a cell whose log-odds cross the occupied threshold upwards
in the second pass takes its run's scan clock (``since``, uint16 modulo 2^16;
:mod:`magslam_warp.kernels.loopsearch`): the scan at which it became a wall. A wall hit again keeps
its stamp; one freed below the threshold and hit again is young again.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.grid import GridGeometry

MARK_FREE = wp.constant(1)
MARK_OCCUPIED = wp.constant(2)
MARK_CELLS_PER_WORD = 16
"""Cells whose 2-bit marks share one int32 word of the mark array."""


def mark_words(cells: int) -> int:
    """Int32 words of the marks of ``cells`` cells (one map: a row of the mark array)."""
    return -(-int(cells) // MARK_CELLS_PER_WORD)



@wp.kernel(enable_backward=False)
def scan_update_kernel(
    estimate: wp.array(dtype=wp.vec3),
    mapping: wp.array(dtype=wp.int32),
    schedule: wp.array2d(dtype=wp.int32),
    entry: wp.array(dtype=wp.int32),
    ranges: wp.array2d(dtype=wp.float32),
    beam_angles: wp.array(dtype=wp.float32),
    beam_stride: int,
    geometry: GridGeometry,
    range_min: float,
    range_max: float,
    free_clear_limit: float,
    usable_range: float,
    maps_per_run: int,
    log_odds_occupied: float,
    log_odds_free: float,
    log_odds_min: float,
    log_odds_max: float,
    threshold: float,
    phase: int,
    mark: wp.array2d(dtype=wp.int32),
    occupancy: wp.array2d(dtype=wp.float32),
    cast: wp.array2d(dtype=wp.uint8),
    bbox: wp.array2d(dtype=wp.int32),
    since: wp.array2d(dtype=wp.uint16),
    clock: wp.array(dtype=wp.int32),
):
    row, k = wp.tid()
    width = geometry.width
    height = geometry.height
    origin_x = geometry.origin_x
    origin_y = geometry.origin_y
    cell_size = geometry.cell_size
    if mapping[row] == 0:
        return
    b = k * beam_stride
    if b >= beam_angles.shape[0]:
        return
    z = ranges[schedule[row // maps_per_run, entry[0]], b]
    if z != z or z < range_min:
        return
    hit = int(1)
    no_return = int(0)
    d_end = z
    if z >= range_max:
        hit = 0
        no_return = 1
        d_end = free_clear_limit
    elif usable_range > 0.0 and z >= usable_range:
        hit = 0
        d_end = usable_range
    inv = 1.0 / cell_size
    d_end = d_end * inv
    pose = estimate[row]
    gx = (pose[0] - origin_x) * inv
    gy = (pose[1] - origin_y) * inv
    a = pose[2] + beam_angles[b]
    dx = wp.cos(a)
    dy = wp.sin(a)
    fw = float(width)
    fh = float(height)
    t_min = float(0.0)
    t_max = float(1.0e30)
    inv_dx = float(1.0e30)
    inv_dy = float(1.0e30)
    if dx != 0.0:
        inv_dx = 1.0 / dx
        t0 = (0.0 - gx) * inv_dx
        t1 = (fw - gx) * inv_dx
        t_min = wp.max(t_min, wp.min(t0, t1))
        t_max = wp.min(t_max, wp.max(t0, t1))
    elif gx < 0.0 or gx >= fw:
        return
    if dy != 0.0:
        inv_dy = 1.0 / dy
        t0 = (0.0 - gy) * inv_dy
        t1 = (fh - gy) * inv_dy
        t_min = wp.max(t_min, wp.min(t0, t1))
        t_max = wp.min(t_max, wp.max(t0, t1))
    elif gy < 0.0 or gy >= fh:
        return
    if t_min >= t_max or t_min > d_end:
        return
    px = gx + t_min * dx
    py = gy + t_min * dy
    ix = wp.clamp(int(wp.floor(px)), 0, width - 1)
    iy = wp.clamp(int(wp.floor(py)), 0, height - 1)
    sx = int(1)
    sy = int(1)
    t_next_x = float(1.0e30)
    t_next_y = float(1.0e30)
    if dx > 0.0:
        t_next_x = t_min + (float(ix + 1) - px) * inv_dx
    elif dx < 0.0:
        t_next_x = t_min + (float(ix) - px) * inv_dx
        sx = -1
    if dy > 0.0:
        t_next_y = t_min + (float(iy + 1) - py) * inv_dy
    elif dy < 0.0:
        t_next_y = t_min + (float(iy) - py) * inv_dy
        sy = -1
    delta_x = wp.abs(inv_dx)
    delta_y = wp.abs(inv_dy)
    ages = since.shape[0] == occupancy.shape[0] and since.shape[1] == occupancy.shape[1]
    casts = cast.shape[0] == occupancy.shape[0] and cast.shape[1] == occupancy.shape[1]
    t = t_min
    while t < t_max and t < d_end:
        t_next = wp.min(t_next_x, t_next_y)
        value = MARK_FREE
        last = int(0)
        if hit == 1 and t_next >= d_end:
            value = MARK_OCCUPIED
            last = 1
        idx = iy * width + ix
        word = idx >> 4
        shift = (idx & 15) * 2
        if phase == 0:
            if no_return == 1 and occupancy[row, idx] > threshold:
                return
            wp.atomic_or(mark, row, word, value << shift)
        else:
            old = (wp.atomic_and(mark, row, word, ~(3 << shift)) >> shift) & 3
            if old != 0:
                delta = log_odds_free
                if (old & MARK_OCCUPIED) != 0:
                    delta = log_odds_occupied
                before = occupancy[row, idx]
                l = wp.clamp(before + delta, log_odds_min, log_odds_max)
                occupancy[row, idx] = l
                if ages and l > threshold and before <= threshold:
                    since[row, idx] = wp.uint16(clock[row // maps_per_run] & 65535)
                if casts:
                    if l > threshold:
                        cast[row, idx] = wp.uint8(1)
                    else:
                        cast[row, idx] = wp.uint8(0)
                wp.atomic_min(bbox, row, 0, ix)
                wp.atomic_min(bbox, row, 1, iy)
                wp.atomic_max(bbox, row, 2, ix)
                wp.atomic_max(bbox, row, 3, iy)
        if last == 1:
            return
        if t_next_x < t_next_y:
            t = t_next_x
            t_next_x = t_next_x + delta_x
            ix = ix + sx
            if ix < 0 or ix >= width:
                return
        else:
            t = t_next_y
            t_next_y = t_next_y + delta_y
            iy = iy + sy
            if iy < 0 or iy >= height:
                return


def launch_scan_update(estimate, mapping, schedule, entry, ranges, beam_angles, mark, occupancy, cast, bbox, *,
                       beam_stride: int, geometry: GridGeometry, range_min: float, range_max: float, free_clear_limit: float,
                       log_odds_occupied: float, log_odds_free: float, log_odds_min: float,
                       log_odds_max: float, threshold: float, usable_range: float = 0.0, maps_per_run: int = 1,
                       since=None, clock=None, device) -> None:
    """Update every mapping map with its run's scan of the current entry, seen from the map's pose.

    A map is one row of ``maps_per_run`` per run (1: the paper's map per run, written from the
    estimate; the particle count: one map per particle, written from that particle's pose).

    Args:
        estimate: Pose each map is written from (x [m], y [m], yaw [rad]), shape (maps,), maps =
            runs * maps_per_run.
        mapping: 1 where the map is updated at this entry, shape (maps,).
        mark: Scratch marks, int32 (maps, :func:`mark_words` of height * width), all 0 between calls.
        occupancy: Log-odds, (maps, height * width) (a map a row: no index over all maps
            together, so a batch may hold more than 2^31 cells), updated in place.
        cast: Byte grid for the ray cast, (maps, height * width), refreshed where occupancy changes;
            one of another shape ((1, 1): nothing ray-casts, e.g. with the scan-matched proposal) is not written.
        bbox: Known-cell box (min_ix, min_iy, max_ix, max_iy) per map, shape (maps, 4).
        usable_range: Returns at or beyond this [m] clear cells up to it and mark no wall
            (GMapping's ``maxUrange``); 0: no limit. Unlike a no-return, such a beam was
            reflected further on, so its clearing does not stop at mapped walls.
        maps_per_run: Maps per run (the run of map row ``i`` is ``i // maps_per_run``).
        beam_stride: Map every ``beam_stride``-th beam.
        geometry: The occupancy grid (:class:`~magslam_warp.kernels.grid.GridGeometry`).
        free_clear_limit: Range [m] up to which a no-return reading clears cells; the clearing
            stops before the first cell whose log-odds exceed ``threshold``.
        threshold: Occupied threshold of the log-odds (ray-cast grid and no-return stop).
        since, clock: Where given (``since`` of ``occupancy``'s shape, uint16; ``clock`` (runs,)
            int32): a cell whose log-odds cross ``threshold`` upwards takes its run's clock (modulo
            2^16), the scan count at which it became a wall (the loop search's age test,
            :mod:`magslam_warp.kernels.loopsearch`); None (or a (1, 1) ``since``): not kept.
    """
    if since is None or clock is None:
        since = wp.zeros((1, 1), dtype=wp.uint16, device=device)
        clock = wp.zeros(1, dtype=wp.int32, device=device)
    beams = -(-beam_angles.shape[0] // int(beam_stride))
    args = [estimate, mapping, schedule, entry, ranges, beam_angles, int(beam_stride), geometry,
            float(range_min), float(range_max),
            float(free_clear_limit), float(usable_range), int(maps_per_run), float(log_odds_occupied), float(log_odds_free), float(log_odds_min),
            float(log_odds_max), float(threshold)]
    for phase in (0, 1):
        wp.launch(scan_update_kernel, dim=(estimate.shape[0], beams), device=device,
                  inputs=args + [phase, mark, occupancy, cast, bbox, since, clock])
