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

An unknown map value (no known corner) scores ``unknown_score``: the mean score of a *correct*
match under this model (E[-0.5 d^2] = -0.5 for d ~ N(0, 1)), so the magnetic term neither
favours nor penalises a place the map has not seen against a mapped place that agrees with the
reading. Measured alternatives: 0 (the best any mapped cell can get) favours the unmapped margins
(hallway-elevator: 5/6 seeds closed vs 10/10 with -0.5); the reading's marginal likelihood under
the mapped field's spread (about -1.5 a step, charged at every step as if the unknown field were
new at each one) lets any look-alike mapped place beat the true one where the robot drives into
unmapped ground (office-loop, injected hijacks 2 and 3: 0/10 and 0/10 closed vs 10/10 and 4/10
for laser alone; -0.5: 2/4 and 4/4).
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.tiles import slot_dim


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
                          mag_planar: wp.array(dtype=wp.float32), geometry: GridGeometry, maps_per_run: int,
                          mag_sum: wp.array3d(dtype=wp.float32),
                          mag_count: wp.array3d(dtype=wp.int32), touched: wp.array(dtype=wp.int32)):
    run = wp.tid()
    touched[run] = -1
    origin_x = geometry.origin_x
    origin_y = geometry.origin_y
    cell_size = geometry.cell_size
    if mapping[run] == 0:
        return
    b = mag_planar[schedule[run // maps_per_run, entry[0]]]
    if b != b:
        return
    pose = estimate[run]
    ix = int(wp.floor((pose[0] - origin_x) / cell_size))
    iy = int(wp.floor((pose[1] - origin_y) / cell_size))
    if ix < 0 or iy < 0 or ix >= mag_sum.shape[2] or iy >= mag_sum.shape[1]:
        return
    mag_sum[run, iy, ix] = mag_sum[run, iy, ix] + b
    mag_count[run, iy, ix] = mag_count[run, iy, ix] + 1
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
def mag_log_weight(b: float, m: float, sigma: float, unknown_score: float, temperature: float) -> float:
    """The magnetic log-weight of reading ``b`` against map value ``m`` (NaN: unknown, scored
    ``unknown_score``), Gaussian with ``sigma``, divided by ``temperature``."""
    if m != m:
        return unknown_score / temperature
    d = (b - m) / sigma
    return -0.5 * d * d / temperature


@wp.kernel(enable_backward=False)
def mag_likelihood_kernel(particles: wp.array2d(dtype=wp.vec3), n_active: wp.array(dtype=wp.int32),
                          scoring: wp.array(dtype=wp.int32), schedule: wp.array2d(dtype=wp.int32),
                          entry: wp.array(dtype=wp.int32), mag_planar: wp.array(dtype=wp.float32),
                          mag_fill: wp.array3d(dtype=wp.float32), map_index: wp.array2d(dtype=wp.int32),
                          maps_per_run: int, geometry: GridGeometry,
                          sigma: float, unknown_score: float, relocalizing: wp.array(dtype=wp.int32),
                          reloc_temperature_scale: float, logw: wp.array2d(dtype=wp.float32)):
    run, p = wp.tid()
    logw[run, p] = 0.0
    origin_x = geometry.origin_x
    origin_y = geometry.origin_y
    cell_size = geometry.cell_size
    if scoring[run] == 0 or p >= n_active[run]:
        return
    b = mag_planar[schedule[run, entry[0]]]
    if b != b:
        return
    t = float(1.0)
    if relocalizing[run] > 0:
        t = reloc_temperature_scale
    pose = particles[run, p]
    row = run * maps_per_run + map_index[run, p]
    m = lookup_bilinear(mag_fill, row, (pose[0] - origin_x) / cell_size, (pose[1] - origin_y) / cell_size)
    logw[run, p] = mag_log_weight(b, m, sigma, unknown_score, t)


@wp.kernel(enable_backward=False)
def mag_lookup_kernel(mag_fill: wp.array3d(dtype=wp.float32), points: wp.array2d(dtype=wp.vec2),
                      geometry: GridGeometry, out: wp.array2d(dtype=wp.float32)):
    run, i = wp.tid()
    origin_x = geometry.origin_x
    origin_y = geometry.origin_y
    cell_size = geometry.cell_size
    q = points[run, i]
    out[run, i] = lookup_bilinear(mag_fill, run, (q[0] - origin_x) / cell_size, (q[1] - origin_y) / cell_size)


def fill_reach(fill_radius_cells: float) -> int:
    """Half-width [cells] of the square window that holds the fill disc."""
    return int(fill_radius_cells)


def launch_mag_accumulate(estimate, mapping, schedule, entry, mag_planar, mag_sum, mag_count, touched, *,
                          geometry: GridGeometry, maps_per_run: int = 1, device) -> None:
    """Add this entry's planar magnitude to each mapping map at its pose; ``touched`` gets the cell.

    Maps are rows of ``mag_sum`` (maps, Hm, Wm), ``maps_per_run`` per run; ``estimate`` and
    ``mapping`` (maps,) give each map's pose and whether it is updated.
    """
    wp.launch(mag_accumulate_kernel, dim=estimate.shape[0], device=device,
              inputs=[estimate, mapping, schedule, entry, mag_planar, geometry, int(maps_per_run), mag_sum, mag_count,
                      touched])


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


def launch_mag_likelihood(particles, n_active, scoring, schedule, entry, mag_planar, mag_fill, logw, *,
                          geometry: GridGeometry, sigma: float, unknown_score: float = -0.5, map_index=None,
                          maps_per_run: int = 1, relocalizing=None, reloc_temperature_scale: float = 1.0,
                          slots: int | None = None, device) -> None:
    """Gaussian log-likelihood of the current reading at each particle; ``unknown_score`` where the map
    value is unknown; 0 without a reading and for slots that are not scored.

    Particle ``p`` of run ``r`` is looked up in map row ``r * maps_per_run + map_index[r, p]`` of
    ``mag_fill``; ``map_index`` None: every particle uses its run's only map. Where
    ``relocalizing[r]`` > 0 (runs,), both scores are divided by ``reloc_temperature_scale``, as the
    laser's are while relocalising (:mod:`magslam_warp.kernels.laser`); ``relocalizing`` None: no run.
    ``slots``: launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`).
    """
    if map_index is None:
        map_index = wp.zeros(particles.shape, dtype=wp.int32, device=device)
    if relocalizing is None:
        relocalizing = wp.zeros(particles.shape[0], dtype=wp.int32, device=device)
    wp.launch(mag_likelihood_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[particles, n_active, scoring, schedule, entry, mag_planar, mag_fill, map_index,
                      int(maps_per_run), geometry, float(sigma), float(unknown_score), relocalizing,
                      float(reloc_temperature_scale), logw])


def launch_mag_lookup(mag_fill, points, out, *, geometry: GridGeometry, device) -> None:
    """Bilinear lookup of points (x [m], y [m]), shape (runs, n), into ``out`` (NaN unknown)."""
    wp.launch(mag_lookup_kernel, dim=points.shape, device=device,
              inputs=[mag_fill, points, geometry, out])
