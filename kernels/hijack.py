"""Hijack reset (paper II.B): particles spread uniformly over the mapped area.

At a hijack the run's particles are replaced by ``hijack_count`` particles with x, y uniform in
the bounding box of the known cells (every cell the map update has touched so far, see
:mod:`magslam_warp.kernels.mapping`) and yaw uniform in [-pi, pi); the run then relocalises for
``reloc_iterations`` entries. When nothing has been mapped yet there is nothing to relocalise
against: the run restarts at the SLAM origin with ``particle_count`` particles, as at step 0.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.rng import PURPOSE_HIJACK, stream


@wp.kernel(enable_backward=False)
def hijack_reset_kernel(reset: wp.array(dtype=wp.int32), bbox: wp.array2d(dtype=wp.int32),
                        seeds: wp.array(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                        origin_x: float, origin_y: float, cell_size: float, hijack_count: int,
                        particle_count: int, reloc_iterations: int, particles: wp.array2d(dtype=wp.vec3),
                        carry: wp.array2d(dtype=wp.float32), n_active: wp.array(dtype=wp.int32),
                        reloc_left: wp.array(dtype=wp.int32)):
    run, p = wp.tid()
    if reset[run] == 0:
        return
    carry[run, p] = 0.0
    known = bbox[run, 0] <= bbox[run, 2] and bbox[run, 1] <= bbox[run, 3]
    if not known:
        if p < particle_count:
            particles[run, p] = wp.vec3(0.0, 0.0, 0.0)
        if p == 0:
            n_active[run] = particle_count
            reloc_left[run] = 0
        return
    if p < hijack_count:
        x0 = origin_x + float(bbox[run, 0]) * cell_size
        y0 = origin_y + float(bbox[run, 1]) * cell_size
        x1 = origin_x + float(bbox[run, 2] + 1) * cell_size
        y1 = origin_y + float(bbox[run, 3] + 1) * cell_size
        state = stream(seeds[run], entry[0], PURPOSE_HIJACK, p)
        x = x0 + (x1 - x0) * wp.randf(state)
        y = y0 + (y1 - y0) * wp.randf(state)
        yaw = -wp.pi + 2.0 * wp.pi * wp.randf(state)
        particles[run, p] = wp.vec3(x, y, wp.min(yaw, wp.pi - 1.0e-6))
    if p == 0:
        n_active[run] = hijack_count
        reloc_left[run] = reloc_iterations


def launch_hijack_reset(reset, bbox, seeds, entry, particles, carry, n_active, reloc_left, *, origin_x: float,
                        origin_y: float, cell_size: float, hijack_count: int, particle_count: int,
                        reloc_iterations: int, device) -> None:
    """Reset the particles of every run flagged in ``reset`` (runs,) uniformly over its known cells.

    Args:
        bbox: Known-cell box (min_ix, min_iy, max_ix, max_iy) per run, shape (runs, 4).
        particles: Poses, shape (runs, particles), at least ``hijack_count`` wide.
        carry: Carried log-weights, zeroed for reset runs.
        n_active: Set to ``hijack_count`` (``particle_count`` when nothing is mapped).
        reloc_left: Set to ``reloc_iterations`` (0 when nothing is mapped).
    """
    wp.launch(hijack_reset_kernel, dim=particles.shape, device=device,
              inputs=[reset, bbox, seeds, entry, float(origin_x), float(origin_y), float(cell_size),
                      int(hijack_count), int(particle_count), int(reloc_iterations), particles, carry, n_active,
                      reloc_left])
