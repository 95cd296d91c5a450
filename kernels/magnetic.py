"""Magnetic anomaly map: accumulate, fill, bilinear lookup and the Gaussian likelihood.

Each run keeps a grid (cell size ``mag_cell_size``) of the planar magnitude sqrt(Bx^2 + By^2)
[sensor units] as a sum and a count per cell; the sample of each mapped step is added at the
estimated pose. The paper fills missing cells "by approximation"; here an unknown cell takes
the inverse-distance-weighted mean (weight 1/d^2, d = centre distance [cells]) of the known cells
within ``fill_radius`` [cells]; a cell with no known cell in reach stays unknown (NaN). Because
one new sample only changes the cells within that radius, the engine refreshes just that window
after every accumulation (:func:`launch_mag_fill_local`), which keeps the filled map equal to a
full refill (:func:`launch_mag_fill`) at every step.

Lookup is bilinear between the four surrounding cell centres; unknown corners are dropped and the
remaining weights renormalised; with no known corner the value is unknown. The log-likelihood of
a reading b against map value m is ``-0.5 * ((b - m) / sigma)^2`` (the Gaussian up to its
constant, so a perfect match scores 0). A missing reading contributes 0 to every particle.

An unknown map value is *neutral* in the Bayesian sense: it scores the reading's marginal
likelihood under what the run knows about the field, i.e. the Gaussian of the same form with the
map value replaced by the mean ``mu`` and variance ``s^2`` of every sample the run has mapped
(running sums in ``mag_stats``): ``-0.5 * log(1 + s^2 / sigma^2) - 0.5 * (b - mu)^2 / (sigma^2 + s^2)``.
A score of 0 there would instead make unknown places (behind walls, the part of the corridor
the robot never drove) *more* likely than any mapped place that matches within a sigma, which
after a hijack pulls the particle cloud off the mapped path. With fewer than two samples the
unknown value scores 0.
"""

from __future__ import annotations

import warp as wp


@wp.func
def fill_value(mag_sum: wp.array3d(dtype=wp.float32), mag_count: wp.array3d(dtype=wp.int32),
               run: int, iy: int, ix: int, reach: int, radius_sq: float) -> float:
    """Mean of a known cell, or the inverse-distance-weighted fill of an unknown one (NaN if none)."""
    height = mag_sum.shape[1]
    width = mag_sum.shape[2]
    n = mag_count[run, iy, ix]
    if n > 0:
        return mag_sum[run, iy, ix] / float(n)
    num = float(0.0)
    den = float(0.0)
    for dy in range(-reach, reach + 1):
        y = iy + dy
        if y < 0 or y >= height:
            continue
        for dx in range(-reach, reach + 1):
            x = ix + dx
            if x < 0 or x >= width:
                continue
            d2 = float(dx * dx + dy * dy)
            if d2 > radius_sq:
                continue
            c = mag_count[run, y, x]
            if c > 0:
                w = 1.0 / d2
                num = num + w * (mag_sum[run, y, x] / float(c))
                den = den + w
    if den > 0.0:
        return num / den
    return wp.nan


@wp.func
def lookup_bilinear(mag_fill: wp.array3d(dtype=wp.float32), run: int, u: float, v: float) -> float:
    """Bilinear value at continuous cell coordinates (u, v) [cells, cell centres at i + 0.5]."""
    height = mag_fill.shape[1]
    width = mag_fill.shape[2]
    fu = u - 0.5
    fv = v - 0.5
    i0 = int(wp.floor(fu))
    j0 = int(wp.floor(fv))
    au = fu - float(i0)
    av = fv - float(j0)
    num = float(0.0)
    den = float(0.0)
    for k in range(4):
        i = i0 + (k % 2)
        j = j0 + (k // 2)
        wu = au
        if k % 2 == 0:
            wu = 1.0 - au
        wv = av
        if k // 2 == 0:
            wv = 1.0 - av
        w = wu * wv
        if i >= 0 and i < width and j >= 0 and j < height and w > 0.0:
            m = mag_fill[run, j, i]
            if m == m:
                num = num + w * m
                den = den + w
    if den > 0.0:
        return num / den
    return wp.nan


@wp.kernel(enable_backward=False)
def mag_accumulate_kernel(estimate: wp.array(dtype=wp.vec3), mapping: wp.array(dtype=wp.int32),
                          schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                          mag_planar: wp.array(dtype=wp.float32), origin_x: float, origin_y: float,
                          cell_size: float, mag_sum: wp.array3d(dtype=wp.float32),
                          mag_count: wp.array3d(dtype=wp.int32), mag_stats: wp.array2d(dtype=wp.float32),
                          touched: wp.array(dtype=wp.int32)):
    run = wp.tid()
    touched[run] = -1
    if mapping[run] == 0:
        return
    b = mag_planar[schedule[run, entry[0]]]
    if b != b:
        return
    pose = estimate[run]
    ix = int(wp.floor((pose[0] - origin_x) / cell_size))
    iy = int(wp.floor((pose[1] - origin_y) / cell_size))
    if ix < 0 or iy < 0 or ix >= mag_sum.shape[2] or iy >= mag_sum.shape[1]:
        return
    mag_sum[run, iy, ix] = mag_sum[run, iy, ix] + b
    mag_count[run, iy, ix] = mag_count[run, iy, ix] + 1
    mag_stats[run, 0] = mag_stats[run, 0] + 1.0
    mag_stats[run, 1] = mag_stats[run, 1] + b
    mag_stats[run, 2] = mag_stats[run, 2] + b * b
    touched[run] = iy * mag_sum.shape[2] + ix


@wp.kernel(enable_backward=False)
def mag_fill_local_kernel(mag_sum: wp.array3d(dtype=wp.float32), mag_count: wp.array3d(dtype=wp.int32),
                          touched: wp.array(dtype=wp.int32), reach: int, radius_sq: float,
                          mag_fill: wp.array3d(dtype=wp.float32)):
    run, k = wp.tid()
    cell = touched[run]
    if cell < 0:
        return
    width = mag_sum.shape[2]
    side = 2 * reach + 1
    dx = k % side - reach
    dy = k // side - reach
    if float(dx * dx + dy * dy) > radius_sq:
        return
    ix = cell % width + dx
    iy = cell // width + dy
    if ix < 0 or iy < 0 or ix >= width or iy >= mag_sum.shape[1]:
        return
    mag_fill[run, iy, ix] = fill_value(mag_sum, mag_count, run, iy, ix, reach, radius_sq)


@wp.kernel(enable_backward=False)
def mag_fill_kernel(mag_sum: wp.array3d(dtype=wp.float32), mag_count: wp.array3d(dtype=wp.int32),
                    reach: int, radius_sq: float, mag_fill: wp.array3d(dtype=wp.float32)):
    run, iy, ix = wp.tid()
    mag_fill[run, iy, ix] = fill_value(mag_sum, mag_count, run, iy, ix, reach, radius_sq)


@wp.func
def unknown_loglik(mag_stats: wp.array2d(dtype=wp.float32), run: int, b: float, sigma: float) -> float:
    """Marginal log-likelihood of reading b where the map is unknown (0 with < 2 mapped samples)."""
    n = mag_stats[run, 0]
    if n < 2.0:
        return 0.0
    mu = mag_stats[run, 1] / n
    var = wp.max(mag_stats[run, 2] / n - mu * mu, 0.0)
    s2 = sigma * sigma
    d = b - mu
    return -0.5 * wp.log(1.0 + var / s2) - 0.5 * d * d / (s2 + var)


@wp.kernel(enable_backward=False)
def mag_likelihood_kernel(particles: wp.array2d(dtype=wp.vec3), n_active: wp.array(dtype=wp.int32),
                          scoring: wp.array(dtype=wp.int32), schedule: wp.array2d(dtype=wp.int32),
                          entry: wp.array(dtype=wp.int32), mag_planar: wp.array(dtype=wp.float32),
                          mag_fill: wp.array3d(dtype=wp.float32), mag_stats: wp.array2d(dtype=wp.float32),
                          origin_x: float, origin_y: float, cell_size: float, sigma: float,
                          logw: wp.array2d(dtype=wp.float32)):
    run, p = wp.tid()
    logw[run, p] = 0.0
    if scoring[run] == 0 or p >= n_active[run]:
        return
    b = mag_planar[schedule[run, entry[0]]]
    if b != b:
        return
    pose = particles[run, p]
    m = lookup_bilinear(mag_fill, run, (pose[0] - origin_x) / cell_size, (pose[1] - origin_y) / cell_size)
    if m != m:
        logw[run, p] = unknown_loglik(mag_stats, run, b, sigma)
        return
    d = (b - m) / sigma
    logw[run, p] = -0.5 * d * d


@wp.kernel(enable_backward=False)
def mag_lookup_kernel(mag_fill: wp.array3d(dtype=wp.float32), points: wp.array2d(dtype=wp.vec2),
                      origin_x: float, origin_y: float, cell_size: float, out: wp.array2d(dtype=wp.float32)):
    run, i = wp.tid()
    q = points[run, i]
    out[run, i] = lookup_bilinear(mag_fill, run, (q[0] - origin_x) / cell_size, (q[1] - origin_y) / cell_size)


def fill_reach(fill_radius_cells: float) -> int:
    """Half-width [cells] of the square window that holds the fill disc."""
    return int(fill_radius_cells)


def launch_mag_accumulate(estimate, mapping, schedule, entry, mag_planar, mag_sum, mag_count, mag_stats, touched, *,
                          origin_x: float, origin_y: float, cell_size: float, device) -> None:
    """Add this entry's planar magnitude at each mapping run's estimated pose; ``touched`` gets the cell.

    ``mag_stats`` (runs, 3) accumulates (count, sum, sum of squares) of the mapped samples.
    """
    wp.launch(mag_accumulate_kernel, dim=estimate.shape[0], device=device,
              inputs=[estimate, mapping, schedule, entry, mag_planar, float(origin_x), float(origin_y),
                      float(cell_size), mag_sum, mag_count, mag_stats, touched])


def launch_mag_fill_local(mag_sum, mag_count, touched, mag_fill, *, fill_radius_cells: float, device) -> None:
    """Refresh the filled map within the fill radius of each run's ``touched`` cell."""
    reach = fill_reach(fill_radius_cells)
    side = 2 * reach + 1
    wp.launch(mag_fill_local_kernel, dim=(mag_sum.shape[0], side * side), device=device,
              inputs=[mag_sum, mag_count, touched, reach, float(fill_radius_cells) ** 2, mag_fill])


def launch_mag_fill(mag_sum, mag_count, mag_fill, *, fill_radius_cells: float, device) -> None:
    """Recompute the whole filled map (runs, Hm, Wm) from sums and counts."""
    wp.launch(mag_fill_kernel, dim=mag_sum.shape, device=device,
              inputs=[mag_sum, mag_count, fill_reach(fill_radius_cells), float(fill_radius_cells) ** 2, mag_fill])


def launch_mag_likelihood(particles, n_active, scoring, schedule, entry, mag_planar, mag_fill, mag_stats, logw, *,
                          origin_x: float, origin_y: float, cell_size: float, sigma: float, device) -> None:
    """Gaussian log-likelihood of the current reading at each particle; the marginal where unknown."""
    wp.launch(mag_likelihood_kernel, dim=particles.shape, device=device,
              inputs=[particles, n_active, scoring, schedule, entry, mag_planar, mag_fill, mag_stats,
                      float(origin_x), float(origin_y), float(cell_size), float(sigma), logw])


def launch_mag_lookup(mag_fill, points, out, *, origin_x: float, origin_y: float, cell_size: float, device) -> None:
    """Bilinear lookup of points (x [m], y [m]), shape (runs, n), into ``out`` (NaN unknown)."""
    wp.launch(mag_lookup_kernel, dim=points.shape, device=device,
              inputs=[mag_fill, points, float(origin_x), float(origin_y), float(cell_size), out])
