"""Distance-field ray casts that the ray-casting benchmark times against the engine's exact
traversal (:func:`magslam_warp.kernels.raycast.cast_ray`, ``dda`` in ``bench_raycast.py``).

They are benchmark code, not the engine's: they need a distance field of a static map, which the
filter's per-step maps do not have. Every variant returns the exact traversal's range up to float32
rounding of its jump points (tested against the float64 NumPy traversal in
``tests/test_raycast_variants.py``).

:func:`cast_ray_marched` is the exact traversal accelerated by a distance field: a byte per cell
holding the chessboard (L-infinity) distance in cells to the nearest occupied cell, capped at 255,
0 on occupied cells. Where that distance is d >= 2 every cell within d - 1 of the current one is
free, so the ray jumps (d - 1) / max(|dx|, |dy|) cells along its direction at once without skipping
an occupied cell (``square`` = 0), or to where it leaves the square of those cells (``square`` =
1); next to obstacles it takes exact cell-by-cell steps. Cell indices are ``clamp(int(x), 0, n -
1)``: truncation differs from floor only on (-1, 0), which the clamp sends to 0 either way, and it
saves a floor per jump. ``tiled`` stores the field in 8 x 8 cell tiles (64 bytes, row-major inside
a tile), so a ray that moves in y stays in the same cache lines for several steps.

Direction-quadrant fields (``layer_cells`` > 0): a ray moving towards +x and +y only ever visits
cells with ix' >= ix and iy' >= iy, so only occupied cells in that quadrant can stop it. Four
fields, one per quadrant of direction, hold the chessboard distance to the nearest occupied cell
*of that quadrant* (the side of the largest free square anchored at the cell and growing the way
the ray moves); it is never smaller than the symmetric distance, so the same exit-of-the-square
jump goes at least as far, with the same arithmetic and the same exactness.

:func:`cast_ray_two_level` reads a 4 x 4 block field first; ``cast_rays_persistent_kernel`` casts
many rays per thread in one flat loop so a warp's lanes do not wait for its longest ray;
``cast_rays_interleaved_kernel`` steps four rays in turn per thread for a CPU core's out-of-order
window.
"""

from __future__ import annotations

import warp as wp


TILE_CELLS = 8
"""Edge of the square tiles of the tiled distance-field layout [cells]."""


@wp.func
def field_index(ix: int, iy: int, width: int, tiles_x: int, tiled: int) -> int:
    """Flat index of cell (ix, iy) in a row-major (tiled = 0) or 8 x 8 tiled (tiled = 1) field."""
    if tiled == 0:
        return iy * width + ix
    return (((iy >> 3) * tiles_x + (ix >> 3)) << 6) + ((iy & 7) << 3) + (ix & 7)


@wp.func
def quadrant_layer(dx: float, dy: float) -> int:
    """Layer of the direction-quadrant fields a ray with direction (dx, dy) reads: 0 (+x, +y),
    1 (-x, +y), 2 (+x, -y), 3 (-x, -y); a zero component counts as positive."""
    q = int(0)
    if dx < 0.0:
        q = q + 1
    if dy < 0.0:
        q = q + 2
    return q


@wp.func
def cast_ray_marched(field: wp.array(dtype=wp.uint8), width: int, height: int, tiles_x: int, tiled: int,
                     square: int, layer_cells: int, gx: float, gy: float, dx: float, dy: float,
                     max_cells: float) -> float:
    """Distance [cells] along the unit direction (dx, dy) from (gx, gy) to the first occupied cell.

    Same result as :func:`cast_ray` (up to float32 rounding) on the grid whose occupied cells are
    the zeros of ``field``.

    Args:
        field: Chessboard distance to the nearest occupied cell [cells], capped at 255 (0 =
            occupied), row-major or tiled (see :func:`field_index`).
        width: Cells along x.
        height: Cells along y.
        tiles_x: Tiles along x (``ceil(width / 8)``), used when ``tiled`` is 1.
        tiled: 1 for the 8 x 8 tiled layout, 0 for row-major.
        square: 1: jump to where the ray leaves the square of cells within d - 1 of this one (a
            little farther than 0: jump (d - 1) / max(|dx|, |dy|)).
        layer_cells: 0: ``field`` is one symmetric field. > 0: four direction-quadrant fields of
            ``layer_cells`` entries each (see :func:`quadrant_layer`); the ray reads its quadrant's.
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
    # a jump of j cells of chessboard length covers j / max(|dx|, |dy|) along the ray
    jump_scale = 1.0 / wp.max(wp.abs(dx), wp.abs(dy))
    # cell boundary the ray crosses next, relative to the cell index: +1 moving up, 0 moving down
    sx = int(1)
    sy = int(1)
    ox = float(1.0)
    oy = float(1.0)
    if dx < 0.0:
        sx = -1
        ox = 0.0
    if dy < 0.0:
        sy = -1
        oy = 0.0
    base = layer_cells * quadrant_layer(dx, dy)
    t = t_min
    ix = wp.clamp(int(gx + t * dx), 0, width - 1)
    iy = wp.clamp(int(gy + t * dy), 0, height - 1)
    while True:
        d = int(field[base + field_index(ix, iy, width, tiles_x, tiled)])
        if d == 0:
            return t
        if d >= 2:
            if square == 0:
                t = t + float(d - 1) * jump_scale
            else:
                # leave the free square of the cells within d - 1 of this one
                fd = float(d)
                t_x = (float(ix) + ox * fd + (1.0 - ox) * (1.0 - fd) - gx) * inv_dx
                t_y = (float(iy) + oy * fd + (1.0 - oy) * (1.0 - fd) - gy) * inv_dy
                if dx == 0.0:
                    t_x = 1.0e30
                if dy == 0.0:
                    t_y = 1.0e30
                t = wp.max(t, wp.min(t_x, t_y))
            if t >= t_max:
                return max_cells
            ix = wp.clamp(int(gx + t * dx), 0, width - 1)
            iy = wp.clamp(int(gy + t * dy), 0, height - 1)
        else:
            # exact step to the next cell; crossing times measured from the origin (no drift)
            t_x = (float(ix) + ox - gx) * inv_dx
            t_y = (float(iy) + oy - gy) * inv_dy
            if dx == 0.0:
                t_x = 1.0e30
            if dy == 0.0:
                t_y = 1.0e30
            if t_x < t_y:
                t = wp.max(t, t_x)
                ix = ix + sx
                if ix < 0 or ix >= width:
                    return max_cells
            else:
                t = wp.max(t, t_y)
                iy = iy + sy
                if iy < 0 or iy >= height:
                    return max_cells
            if t >= t_max:
                return max_cells
    return max_cells


BLOCK_SHIFT = wp.constant(2)
"""Coarse blocks of the two-level field are 2**BLOCK_SHIFT = 4 cells on a side."""


@wp.func
def cast_ray_two_level(coarse: wp.array(dtype=wp.uint8), fine: wp.array(dtype=wp.uint8), width: int, height: int,
                       coarse_width: int, gx: float, gy: float, dx: float, dy: float, max_cells: float) -> float:
    """:func:`cast_ray_marched` (free-square jumps) with a coarse field first.

    ``coarse`` holds, per 4 x 4 block, the chessboard distance in blocks to the nearest block
    with an occupied cell (0: the block holds one); ``fine`` is the per-cell field, row-major.
    Far from obstacles the ray jumps out of the free square of blocks (the coarse field is 16
    times smaller, so it stays in L1/L2); only within a block of an obstacle does it read the
    fine field.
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
    sx = int(1)
    sy = int(1)
    ox = float(1.0)
    oy = float(1.0)
    if dx < 0.0:
        sx = -1
        ox = 0.0
    if dy < 0.0:
        sy = -1
        oy = 0.0
    block = float(1 << BLOCK_SHIFT)
    t = t_min
    ix = wp.clamp(int(gx + t * dx), 0, width - 1)
    iy = wp.clamp(int(gy + t * dy), 0, height - 1)
    while True:
        bx = ix >> BLOCK_SHIFT
        by = iy >> BLOCK_SHIFT
        db = int(coarse[by * coarse_width + bx])
        if db >= 2:
            fd = float(db)
            t_x = ((float(bx) + ox * fd + (1.0 - ox) * (1.0 - fd)) * block - gx) * inv_dx
            t_y = ((float(by) + oy * fd + (1.0 - oy) * (1.0 - fd)) * block - gy) * inv_dy
            if dx == 0.0:
                t_x = 1.0e30
            if dy == 0.0:
                t_y = 1.0e30
            t = wp.max(t, wp.min(t_x, t_y))
            if t >= t_max:
                return max_cells
            ix = wp.clamp(int(gx + t * dx), 0, width - 1)
            iy = wp.clamp(int(gy + t * dy), 0, height - 1)
            continue
        d = int(fine[iy * width + ix])
        if d == 0:
            return t
        if d >= 2:
            fd = float(d)
            t_x = (float(ix) + ox * fd + (1.0 - ox) * (1.0 - fd) - gx) * inv_dx
            t_y = (float(iy) + oy * fd + (1.0 - oy) * (1.0 - fd) - gy) * inv_dy
            if dx == 0.0:
                t_x = 1.0e30
            if dy == 0.0:
                t_y = 1.0e30
            t = wp.max(t, wp.min(t_x, t_y))
            if t >= t_max:
                return max_cells
            ix = wp.clamp(int(gx + t * dx), 0, width - 1)
            iy = wp.clamp(int(gy + t * dy), 0, height - 1)
        else:
            t_x = (float(ix) + ox - gx) * inv_dx
            t_y = (float(iy) + oy - gy) * inv_dy
            if dx == 0.0:
                t_x = 1.0e30
            if dy == 0.0:
                t_y = 1.0e30
            if t_x < t_y:
                t = wp.max(t, t_x)
                ix = ix + sx
                if ix < 0 or ix >= width:
                    return max_cells
            else:
                t = wp.max(t, t_y)
                iy = iy + sy
                if iy < 0 or iy >= height:
                    return max_cells
            if t >= t_max:
                return max_cells
    return max_cells


@wp.kernel(enable_backward=False)
def cast_rays_marched_kernel(field: wp.array(dtype=wp.uint8), width: int, height: int, tiles_x: int, tiled: int,
                             square: int, layer_cells: int,
                             origin_x: float, origin_y: float, cell_size: float,
                             queries: wp.array(dtype=wp.vec3), max_range: float,
                             ranges: wp.array(dtype=wp.float32)):
    i = wp.tid()
    q = queries[i]
    inv = 1.0 / cell_size
    t = cast_ray_marched(field, width, height, tiles_x, tiled, square, layer_cells, (q[0] - origin_x) * inv,
                         (q[1] - origin_y) * inv,
                         wp.cos(q[2]), wp.sin(q[2]), max_range * inv)
    ranges[i] = t * cell_size


def launch_cast_rays_marched(field, queries, ranges, *, width: int, height: int, tiled: bool, origin_x: float,
                             origin_y: float, cell_size: float, max_range: float, device, square: bool = True,
                             quadrants: bool = False, block_dim: int = 256) -> None:
    """Cast one ray per query through a distance field (see :func:`cast_ray_marched`).

    Args:
        field: Chessboard distance field, 0 = occupied, shape (height * width,) row-major, or
            (ceil(height / 8) * ceil(width / 8) * 64,) tiled.
        queries: Ray origins and directions (x [m], y [m], angle [rad]), shape (n,).
        ranges: Output expected ranges [m], shape (n,).
        tiled: Whether ``field`` is in the 8 x 8 tiled layout.
        square: Jump to the exit of the free square (True) or by the guaranteed d - 1 cells.
        quadrants: ``field`` holds the four direction-quadrant fields one after the other
            (``bench_raycast.quadrant_fields``), each of the shape above.
        max_range: Maximum range [m].
        block_dim: Threads per block on CUDA.
    """
    tiles_x = -(-int(width) // TILE_CELLS)
    layer_cells = int(field.shape[0]) // 4 if quadrants else 0
    wp.launch(cast_rays_marched_kernel, dim=queries.shape[0], device=device, block_dim=block_dim,
              inputs=[field, int(width), int(height), int(tiles_x), int(bool(tiled)), int(bool(square)), layer_cells,
                      float(origin_x),
                      float(origin_y), float(cell_size), queries, float(max_range), ranges])


@wp.kernel(enable_backward=False)
def cast_rays_two_level_kernel(coarse: wp.array(dtype=wp.uint8), fine: wp.array(dtype=wp.uint8), width: int,
                               height: int, coarse_width: int, origin_x: float, origin_y: float, cell_size: float,
                               queries: wp.array(dtype=wp.vec3), max_range: float,
                               ranges: wp.array(dtype=wp.float32)):
    i = wp.tid()
    q = queries[i]
    inv = 1.0 / cell_size
    t = cast_ray_two_level(coarse, fine, width, height, coarse_width, (q[0] - origin_x) * inv,
                           (q[1] - origin_y) * inv, wp.cos(q[2]), wp.sin(q[2]), max_range * inv)
    ranges[i] = t * cell_size


def launch_cast_rays_two_level(coarse, fine, queries, ranges, *, width: int, height: int, origin_x: float,
                               origin_y: float, cell_size: float, max_range: float, device,
                               block_dim: int = 256) -> None:
    """Cast one ray per query through a two-level distance field (see :func:`cast_ray_two_level`).

    Args:
        coarse: Block field, shape (ceil(height / 4) * ceil(width / 4),), row-major.
        fine: Cell field, shape (height * width,), row-major.
        queries: Ray origins and directions (x [m], y [m], angle [rad]), shape (n,).
        ranges: Output expected ranges [m], shape (n,).
        max_range: Maximum range [m].
    """
    coarse_width = -(-int(width) // 4)
    wp.launch(cast_rays_two_level_kernel, dim=queries.shape[0], device=device, block_dim=block_dim,
              inputs=[coarse, fine, int(width), int(height), int(coarse_width), float(origin_x), float(origin_y),
                      float(cell_size), queries, float(max_range), ranges])


@wp.kernel(enable_backward=False)
def cast_rays_persistent_kernel(field: wp.array(dtype=wp.uint8), width: int, height: int, layer_cells: int,
                                origin_x: float, origin_y: float, cell_size: float, queries: wp.array(dtype=wp.vec3),
                                max_range: float, stride: int, ranges: wp.array(dtype=wp.float32)):
    # Each thread casts queries tid, tid + stride, ... in ONE flat loop of traversal steps: a thread
    # whose ray ends starts its next ray in the same iteration, so the lanes of a warp do not idle
    # until the warp's longest ray is done (as they do with one ray per thread), and there is no
    # inner loop whose exit would make the finished lanes wait. Same arithmetic as
    # cast_ray_marched with square = 1 (row-major field), so the same results bit for bit.
    tid = wp.tid()
    n = queries.shape[0]
    inv = 1.0 / cell_size
    max_cells = max_range * inv
    fw = float(width)
    fh = float(height)
    i = tid - stride            # a finished dummy ray: the first iteration starts ray tid
    gx = float(0.0)
    gy = float(0.0)
    dx = float(0.0)
    dy = float(0.0)
    inv_dx = float(1.0e30)
    inv_dy = float(1.0e30)
    ox = float(1.0)
    oy = float(1.0)
    sx = int(1)
    sy = int(1)
    t = float(1.0)
    t_max = float(0.0)
    ix = int(0)
    iy = int(0)
    base = int(0)
    while i < n:
        finished = int(0)
        result = max_cells
        if t >= t_max:
            finished = 1
        else:
            d = int(field[base + iy * width + ix])
            if d == 0:
                finished = 1
                result = t
            elif d >= 2:
                fd = float(d)
                t_x = (float(ix) + ox * fd + (1.0 - ox) * (1.0 - fd) - gx) * inv_dx
                t_y = (float(iy) + oy * fd + (1.0 - oy) * (1.0 - fd) - gy) * inv_dy
                if dx == 0.0:
                    t_x = 1.0e30
                if dy == 0.0:
                    t_y = 1.0e30
                t = wp.max(t, wp.min(t_x, t_y))
                if t >= t_max:
                    finished = 1
                else:
                    ix = wp.clamp(int(gx + t * dx), 0, width - 1)
                    iy = wp.clamp(int(gy + t * dy), 0, height - 1)
            else:
                t_x = (float(ix) + ox - gx) * inv_dx
                t_y = (float(iy) + oy - gy) * inv_dy
                if dx == 0.0:
                    t_x = 1.0e30
                if dy == 0.0:
                    t_y = 1.0e30
                if t_x < t_y:
                    t = wp.max(t, t_x)
                    ix = ix + sx
                    if ix < 0 or ix >= width:
                        finished = 1
                else:
                    t = wp.max(t, t_y)
                    iy = iy + sy
                    if iy < 0 or iy >= height:
                        finished = 1
                if t >= t_max:
                    finished = 1
        if finished == 1:
            if i >= 0:
                ranges[i] = result * cell_size
            i = i + stride
            if i < n:
                q = queries[i]
                gx = (q[0] - origin_x) * inv
                gy = (q[1] - origin_y) * inv
                dx = wp.cos(q[2])
                dy = wp.sin(q[2])
                t = 0.0
                t_max = max_cells
                inv_dx = 1.0e30
                inv_dy = 1.0e30
                if dx != 0.0:
                    inv_dx = 1.0 / dx
                    t0 = (0.0 - gx) * inv_dx
                    t1 = (fw - gx) * inv_dx
                    t = wp.max(t, wp.min(t0, t1))
                    t_max = wp.min(t_max, wp.max(t0, t1))
                elif gx < 0.0 or gx >= fw:
                    t_max = -1.0
                if dy != 0.0:
                    inv_dy = 1.0 / dy
                    t0 = (0.0 - gy) * inv_dy
                    t1 = (fh - gy) * inv_dy
                    t = wp.max(t, wp.min(t0, t1))
                    t_max = wp.min(t_max, wp.max(t0, t1))
                elif gy < 0.0 or gy >= fh:
                    t_max = -1.0
                sx = 1
                sy = 1
                ox = 1.0
                oy = 1.0
                if dx < 0.0:
                    sx = -1
                    ox = 0.0
                if dy < 0.0:
                    sy = -1
                    oy = 0.0
                base = layer_cells * quadrant_layer(dx, dy)
                ix = wp.clamp(int(gx + t * dx), 0, width - 1)
                iy = wp.clamp(int(gy + t * dy), 0, height - 1)


def launch_cast_rays_persistent(field, queries, ranges, *, width: int, height: int, origin_x: float,
                                origin_y: float, cell_size: float, max_range: float, device,
                                threads: int | None = None, quadrants: bool = False, block_dim: int = 128) -> None:
    """Cast the queries through a row-major distance field, many rays per thread (see the kernel).

    Args:
        field: Chessboard distance field, 0 = occupied, shape (height * width,) row-major.
        queries: Ray origins and directions (x [m], y [m], angle [rad]), shape (n,).
        ranges: Output expected ranges [m], shape (n,).
        max_range: Maximum range [m].
        threads: Threads launched (each casts every ``threads``-th query); default: enough to
            fill a CUDA device (2048 per multiprocessor), one per query on the CPU.
        quadrants: ``field`` holds the four direction-quadrant fields one after the other.
        block_dim: Threads per block on CUDA.
    """
    d = wp.get_device(device)
    n = int(queries.shape[0])
    if threads is None:
        threads = d.sm_count * 2048 if d.is_cuda else n
    threads = max(1, min(int(threads), n))
    layer_cells = int(field.shape[0]) // 4 if quadrants else 0
    wp.launch(cast_rays_persistent_kernel, dim=threads, device=device, block_dim=block_dim,
              inputs=[field, int(width), int(height), layer_cells, float(origin_x), float(origin_y), float(cell_size),
                      queries,
                      float(max_range), int(threads), ranges])


@wp.struct
class Ray:
    """State of one ray of :func:`ray_step` (grid coordinates [cells]; ``result`` once ``done``)."""

    gx: float
    gy: float
    dx: float
    dy: float
    inv_dx: float
    inv_dy: float
    ox: float
    oy: float
    sx: int
    sy: int
    t: float
    t_max: float
    ix: int
    iy: int
    done: int
    result: float


@wp.func
def ray_start(q: wp.vec3, origin_x: float, origin_y: float, inv: float, max_cells: float, width: int,
              height: int) -> Ray:
    """A ray from query (x [m], y [m], angle [rad]), clipped to the grid (see :func:`cast_ray_marched`)."""
    r = Ray()
    r.gx = (q[0] - origin_x) * inv
    r.gy = (q[1] - origin_y) * inv
    r.dx = wp.cos(q[2])
    r.dy = wp.sin(q[2])
    fw = float(width)
    fh = float(height)
    r.t = 0.0
    r.t_max = max_cells
    r.inv_dx = 1.0e30
    r.inv_dy = 1.0e30
    if r.dx != 0.0:
        r.inv_dx = 1.0 / r.dx
        t0 = (0.0 - r.gx) * r.inv_dx
        t1 = (fw - r.gx) * r.inv_dx
        r.t = wp.max(r.t, wp.min(t0, t1))
        r.t_max = wp.min(r.t_max, wp.max(t0, t1))
    elif r.gx < 0.0 or r.gx >= fw:
        r.t_max = -1.0
    if r.dy != 0.0:
        r.inv_dy = 1.0 / r.dy
        t0 = (0.0 - r.gy) * r.inv_dy
        t1 = (fh - r.gy) * r.inv_dy
        r.t = wp.max(r.t, wp.min(t0, t1))
        r.t_max = wp.min(r.t_max, wp.max(t0, t1))
    elif r.gy < 0.0 or r.gy >= fh:
        r.t_max = -1.0
    r.sx = 1
    r.sy = 1
    r.ox = 1.0
    r.oy = 1.0
    if r.dx < 0.0:
        r.sx = -1
        r.ox = 0.0
    if r.dy < 0.0:
        r.sy = -1
        r.oy = 0.0
    r.ix = wp.clamp(int(r.gx + r.t * r.dx), 0, width - 1)
    r.iy = wp.clamp(int(r.gy + r.t * r.dy), 0, height - 1)
    r.done = 0
    r.result = max_cells
    return r


@wp.func
def ray_step(r: Ray, field: wp.array(dtype=wp.uint8), width: int, height: int, max_cells: float) -> Ray:
    """One iteration of the free-square march on a row-major field (the arithmetic of
    :func:`cast_ray_marched` with square = 1, so the same results bit for bit)."""
    if r.t >= r.t_max:
        r.done = 1
        r.result = max_cells
        return r
    d = int(field[r.iy * width + r.ix])
    if d == 0:
        r.done = 1
        r.result = r.t
    elif d >= 2:
        fd = float(d)
        t_x = (float(r.ix) + r.ox * fd + (1.0 - r.ox) * (1.0 - fd) - r.gx) * r.inv_dx
        t_y = (float(r.iy) + r.oy * fd + (1.0 - r.oy) * (1.0 - fd) - r.gy) * r.inv_dy
        if r.dx == 0.0:
            t_x = 1.0e30
        if r.dy == 0.0:
            t_y = 1.0e30
        r.t = wp.max(r.t, wp.min(t_x, t_y))
        if r.t >= r.t_max:
            r.done = 1
            r.result = max_cells
        else:
            r.ix = wp.clamp(int(r.gx + r.t * r.dx), 0, width - 1)
            r.iy = wp.clamp(int(r.gy + r.t * r.dy), 0, height - 1)
    else:
        t_x = (float(r.ix) + r.ox - r.gx) * r.inv_dx
        t_y = (float(r.iy) + r.oy - r.gy) * r.inv_dy
        if r.dx == 0.0:
            t_x = 1.0e30
        if r.dy == 0.0:
            t_y = 1.0e30
        if t_x < t_y:
            r.t = wp.max(r.t, t_x)
            r.ix = r.ix + r.sx
            if r.ix < 0 or r.ix >= width:
                r.done = 1
                r.result = max_cells
        else:
            r.t = wp.max(r.t, t_y)
            r.iy = r.iy + r.sy
            if r.iy < 0 or r.iy >= height:
                r.done = 1
                r.result = max_cells
        if r.done == 0 and r.t >= r.t_max:
            r.done = 1
            r.result = max_cells
    return r


@wp.kernel(enable_backward=False)
def cast_rays_interleaved_kernel(field: wp.array(dtype=wp.uint8), width: int, height: int, origin_x: float,
                                 origin_y: float, cell_size: float, queries: wp.array(dtype=wp.vec3),
                                 max_range: float, ranges: wp.array(dtype=wp.float32)):
    # four independent rays per thread, stepped in turn: their dependent load chains overlap in an
    # out-of-order CPU core (one ray per thread leaves the core waiting on each jump's load)
    i = wp.tid()
    n = queries.shape[0]
    inv = 1.0 / cell_size
    mc = max_range * inv
    a = 4 * i
    r0 = ray_start(queries[wp.min(a, n - 1)], origin_x, origin_y, inv, mc, width, height)
    r1 = ray_start(queries[wp.min(a + 1, n - 1)], origin_x, origin_y, inv, mc, width, height)
    r2 = ray_start(queries[wp.min(a + 2, n - 1)], origin_x, origin_y, inv, mc, width, height)
    r3 = ray_start(queries[wp.min(a + 3, n - 1)], origin_x, origin_y, inv, mc, width, height)
    while r0.done == 0 or r1.done == 0 or r2.done == 0 or r3.done == 0:
        if r0.done == 0:
            r0 = ray_step(r0, field, width, height, mc)
        if r1.done == 0:
            r1 = ray_step(r1, field, width, height, mc)
        if r2.done == 0:
            r2 = ray_step(r2, field, width, height, mc)
        if r3.done == 0:
            r3 = ray_step(r3, field, width, height, mc)
    ranges[a] = r0.result * cell_size
    if a + 1 < n:
        ranges[a + 1] = r1.result * cell_size
    if a + 2 < n:
        ranges[a + 2] = r2.result * cell_size
    if a + 3 < n:
        ranges[a + 3] = r3.result * cell_size


def launch_cast_rays_interleaved(field, queries, ranges, *, width: int, height: int, origin_x: float,
                                 origin_y: float, cell_size: float, max_range: float, device,
                                 block_dim: int = 128) -> None:
    """Cast the queries through a row-major distance field, four interleaved rays per thread.

    Args:
        field: Chessboard distance field, 0 = occupied, shape (height * width,) row-major.
        queries: Ray origins and directions (x [m], y [m], angle [rad]), shape (n,).
        ranges: Output expected ranges [m], shape (n,); the same values as ``march-exit``.
        max_range: Maximum range [m].
        block_dim: Threads per block on CUDA.
    """
    n = int(queries.shape[0])
    if n == 0:
        return
    wp.launch(cast_rays_interleaved_kernel, dim=max(1, -(-n // 4)), device=device, block_dim=block_dim,
              inputs=[field, int(width), int(height), float(origin_x), float(origin_y), float(cell_size), queries,
                      float(max_range), ranges])
