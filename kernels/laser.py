"""Laser weight of each particle: ray casting fused with the beam score, one thread per particle.

Two models, chosen by ``laser_model``:

* ``count`` (the paper): a beam matches when ``|expected - measured| < tolerance``; measured
  ranges are capped at the cast maximum range R, and a no-return reading (>= the sensor's
  ``range_max``) counts as R, so it matches exactly when the cast also reaches R. The log-weight
  is ``matches / temperature`` (a softened count: the weight ratio of two particles is
  ``exp(delta_matches / temperature)``).
* ``beam`` (Thrun, Burgard & Fox, Probabilistic Robotics, 6.3): a mixture of a Gaussian around
  the expected range, an exponential for short readings, a point mass at R and a uniform; the
  log-weight is ``sum(log p) / temperature``.

While a run relocalises (``relocalizing`` > 0) the temperature is multiplied by
``reloc_temperature_scale``: right after a hijack the particles are far apart and the count is
a rugged function of the pose (a 1 deg yaw error moves an 8 m beam by 0.14 m, about the
tolerance), so at the mapping temperature one scan would collapse the cloud onto whichever
particle happened to fall closest to *some* place that looks alike, before the following scans
and the magnetic term could tell the alike places apart. For the same reason the count model
matches within ``reloc_tolerance`` instead of ``tolerance`` while relocalising: the wider basin
lets particles that are near, but not on, the true pose score well and be resampled into it.

Dropouts (NaN) are skipped. Only every ``beam_stride``-th beam is scored. Expected ranges come
from :func:`magslam_warp.kernels.raycast.cast_ray` (unknown cells are free). With the count model a
cast stops one cell past ``measured + tolerance``: whatever it would hit further on is no match
either (the expected range only grows along the ray), so the count is the full cast's, bit for
bit, and the rays of particles that see through where the scan saw a wall (most of a relocalising
cloud) are not walked to the end of the range.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.raycast import cast_ray
from magslam_warp.kernels.tiles import slot_dim

LASER_MODELS = {"count": 0, "beam": 1}
"""Laser model names and their kernel codes."""


@wp.kernel(enable_backward=False)
def laser_score_kernel(
    particles: wp.array2d(dtype=wp.vec3),
    n_active: wp.array(dtype=wp.int32),
    scoring: wp.array(dtype=wp.int32),
    grid: wp.array2d(dtype=wp.uint8),
    map_index: wp.array2d(dtype=wp.int32),
    maps_per_run: int,
    geometry: GridGeometry,
    ranges: wp.array2d(dtype=wp.float32),
    beam_angles: wp.array(dtype=wp.float32),
    schedule: wp.array2d(dtype=wp.int32),
    entry: wp.array(dtype=wp.int32),
    relocalizing: wp.array(dtype=wp.int32),
    reloc_temperature_scale: float,
    reloc_tolerance: float,
    beam_stride: int,
    max_range: float,
    range_max: float,
    model: int,
    tolerance: float,
    temperature: float,
    sigma_hit: float,
    lambda_short: float,
    z_hit: float,
    z_short: float,
    z_max: float,
    z_rand: float,
    logw: wp.array2d(dtype=wp.float32),
):
    run, p = wp.tid()
    width = geometry.width
    height = geometry.height
    origin_x = geometry.origin_x
    origin_y = geometry.origin_y
    cell_size = geometry.cell_size
    if scoring[run] == 0 or p >= n_active[run]:
        logw[run, p] = 0.0
        return
    step = schedule[run, entry[0]]
    pose = particles[run, p]
    inv = 1.0 / cell_size
    gx = (pose[0] - origin_x) * inv
    gy = (pose[1] - origin_y) * inv
    max_cells = max_range * inv
    cells = grid[run * maps_per_run + map_index[run, p]]      # the particle's map: a row of the map array
    beams = beam_angles.shape[0]
    tol = tolerance
    t = temperature
    if relocalizing[run] > 0:
        tol = reloc_tolerance
        t = temperature * reloc_temperature_scale
    score = float(0.0)
    norm = 1.0 / (sigma_hit * wp.sqrt(2.0 * wp.pi))
    for b in range(0, beams, beam_stride):
        z = ranges[step, b]
        if z != z:
            continue
        if z >= range_max or z > max_range:
            z = max_range
        a = pose[2] + beam_angles[b]
        reach = max_cells
        if model == 0:
            # the count asks only whether the cast lands within tol of z: a cast that passes
            # z + tol (one cell of margin) without a hit cannot match, and casting on to the
            # wall only makes it longer (the expected range grows with it), so the cast stops there
            stop = (z + tol) * inv + 1.0
            if stop < max_cells and wp.min(stop * cell_size, max_range) - z >= tol:
                reach = stop
        expected = cast_ray(cells, width, height, gx, gy, wp.cos(a), wp.sin(a), reach) * cell_size
        expected = wp.min(expected, max_range)
        if model == 0:
            if wp.abs(expected - z) < tol:
                score = score + 1.0
        else:
            d = (z - expected) / sigma_hit
            prob = z_hit * norm * wp.exp(-0.5 * d * d) + z_rand / max_range
            if z < expected:
                prob = prob + z_short * lambda_short * wp.exp(-lambda_short * z) / (1.0 - wp.exp(-lambda_short * expected) + 1.0e-12)
            if z >= max_range:
                prob = prob + z_max
            score = score + wp.log(prob)
    logw[run, p] = score / t


def launch_laser_score(particles, n_active, scoring, grid, map_index, ranges, beam_angles, schedule, entry, relocalizing,
                       logw, *, reloc_temperature_scale: float, reloc_tolerance: float,
                       geometry: GridGeometry, beam_stride: int, max_range: float,
                       range_max: float, model: int, tolerance: float, temperature: float, sigma_hit: float, lambda_short: float, z_hit: float, z_short: float,
                       z_max: float, z_rand: float, maps_per_run: int = 1, slots: int | None = None,
                       device) -> None:
    """Score every active particle of every scoring run against the scan of the current entry.

    Args:
        particles: Poses (x [m], y [m], yaw [rad]), shape (runs, particles).
        n_active: Active particle count per run, shape (runs,).
        scoring: 1 where the run uses the laser at this entry, shape (runs,).
        grid: Byte occupancy grids of all maps (1 = occupied), shape
            (runs * maps_per_run, height * width): map ``m`` of run ``r`` is row ``r * maps_per_run + m``.
        map_index: The map each particle is scored against, shape (runs, particles) (all 0 with one
            map per run).
        geometry: Their grid (:class:`~magslam_warp.kernels.grid.GridGeometry`).
        ranges: Measured ranges [m], shape (steps, beams).
        beam_angles: Beam angles in the body frame [rad], shape (beams,).
        schedule: Recording step per (run, entry).
        entry: Current schedule entry, shape (1,), on the device.
        relocalizing: > 0 where the run relocalises: temperature x ``reloc_temperature_scale`` and
            the count model's tolerance becomes ``reloc_tolerance`` [m].
        logw: Output laser log-weights, shape (runs, particles); 0 for inactive slots.
        max_range: Cast maximum range R [m]; range_max: the sensor's no-return threshold [m].
        model: A code of :data:`LASER_MODELS`.
        maps_per_run: Maps per run (1: the paper's shared map; the particle count: one per particle).
        slots: Launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`).
    """
    wp.launch(laser_score_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[particles, n_active, scoring, grid, map_index, int(maps_per_run), geometry, ranges, beam_angles, schedule, entry, relocalizing,
                      float(reloc_temperature_scale), float(reloc_tolerance), int(beam_stride),
                      float(max_range), float(range_max), int(model), float(tolerance), float(temperature),
                      float(sigma_hit), float(lambda_short), float(z_hit), float(z_short), float(z_max),
                      float(z_rand), logw])
