"""Expected laser range by exact grid traversal (Amanatides & Woo 1987) on an occupancy grid.

The cast runs on a byte copy of the occupancy grid (1 = occupied, i.e. log-odds above the
configured threshold; 0 = free or unknown): unknown cells are treated as free, so a ray through
unmapped space reaches the maximum range, which is what the laser reports there too when the
space is open and what makes a no-return beam match in an unmapped direction. The ray is first
clipped to the grid box (slab test), then visits every cell it crosses in order and stops at the
first occupied one (early exit) or at the maximum range. The returned range is the distance from
the ray origin to the boundary where the ray enters the occupied cell (0 when it starts inside
one). Grid coordinates are in cells: x = (world_x - origin_x) / cell_size.

The distance-field variants that the benchmarks time against this cast (marched, two-level,
persistent, interleaved) live in ``benchmarks/raycast_variants.py``; the engine uses only
:func:`cast_ray`.
"""

from __future__ import annotations

import warp as wp


@wp.func
def cast_ray(grid: wp.array(dtype=wp.uint8), width: int, height: int,
             gx: float, gy: float, dx: float, dy: float, max_cells: float) -> float:
    """Distance [cells] along the unit direction (dx, dy) from (gx, gy) to the first occupied cell.

    Args:
        grid: One map's byte grid (a row of the engine's (maps, cells) array, never an offset into
            all maps together: that index would pass int32); cell (ix, iy) is ``grid[iy*width + ix]``.
        width: Cells along x.
        height: Cells along y.
        gx: Ray origin x [cells].
        gy: Ray origin y [cells].
        dx: Unit direction x.
        dy: Unit direction y.
        max_cells: Maximum range [cells]; returned when nothing is hit.
    """
    t_min = float(0.0)
    t_max = max_cells
    fw = float(width)
    fh = float(height)
    inv_dx = float(1.0e30)
    inv_dy = float(1.0e30)
    if dx != 0.0:
        inv_dx = 1.0 / dx
        t0 = (0.0 - gx) * inv_dx
        t1 = (fw - gx) * inv_dx
        t_min = wp.max(t_min, wp.min(t0, t1))
        t_max = wp.min(t_max, wp.max(t0, t1))
    elif gx < 0.0 or gx >= fw:
        return max_cells
    if dy != 0.0:
        inv_dy = 1.0 / dy
        t0 = (0.0 - gy) * inv_dy
        t1 = (fh - gy) * inv_dy
        t_min = wp.max(t_min, wp.min(t0, t1))
        t_max = wp.min(t_max, wp.max(t0, t1))
    elif gy < 0.0 or gy >= fh:
        return max_cells
    if t_min >= t_max:
        return max_cells
    px = gx + t_min * dx
    py = gy + t_min * dy
    ix = wp.clamp(int(wp.floor(px)), 0, width - 1)
    iy = wp.clamp(int(wp.floor(py)), 0, height - 1)
    sx = int(1)
    sy = int(1)
    step_y = int(width)
    t_next_x = float(1.0e30)
    t_next_y = float(1.0e30)
    delta_x = wp.abs(inv_dx)
    delta_y = wp.abs(inv_dy)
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
        step_y = -width
    idx = iy * width + ix
    t = t_min
    while t < t_max:
        if grid[idx] != wp.uint8(0):
            return t
        if t_next_x < t_next_y:
            t = t_next_x
            t_next_x = t_next_x + delta_x
            ix = ix + sx
            idx = idx + sx
            if ix < 0 or ix >= width:
                return max_cells
        else:
            t = t_next_y
            t_next_y = t_next_y + delta_y
            iy = iy + sy
            idx = idx + step_y
            if iy < 0 or iy >= height:
                return max_cells
    return max_cells


@wp.kernel(enable_backward=False)
def cast_rays_kernel(grid: wp.array(dtype=wp.uint8), width: int, height: int,
                     origin_x: float, origin_y: float, cell_size: float,
                     queries: wp.array(dtype=wp.vec3), max_range: float,
                     ranges: wp.array(dtype=wp.float32)):
    i = wp.tid()
    q = queries[i]
    inv = 1.0 / cell_size
    t = cast_ray(grid, width, height, (q[0] - origin_x) * inv, (q[1] - origin_y) * inv,
                 wp.cos(q[2]), wp.sin(q[2]), max_range * inv)
    ranges[i] = t * cell_size


def launch_cast_rays(grid, queries, ranges, *, width: int, height: int, origin_x: float, origin_y: float,
                     cell_size: float, max_range: float, device, block_dim: int = 256) -> None:
    """Cast one ray per query on a single byte grid with :func:`cast_ray` (benchmarks and tests).

    Args:
        grid: Flat byte grid, shape (height * width,), 1 = occupied.
        queries: Ray origins and directions (x [m], y [m], angle [rad]), shape (n,).
        ranges: Output expected ranges [m], shape (n,).
        max_range: Maximum range [m].
    """
    wp.launch(cast_rays_kernel, dim=queries.shape[0], device=device, block_dim=block_dim,
              inputs=[grid, int(width), int(height), float(origin_x), float(origin_y), float(cell_size),
                      queries, float(max_range), ranges])
