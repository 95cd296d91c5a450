"""Pose estimate of each run: the weighted mean of its particles and their spread.

``x, y`` are weighted means (computed relative to the first particle so float32 keeps
centimetres far from the origin), the yaw is the circular mean ``atan2(sum w sin, sum w cos)``,
and the spread is the weighted RMS distance [m] of the particle positions from the mean. The
estimate uses the weights of the current entry before resampling (the same mean the paper takes
after resampling, with less resampling noise).
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.tiles import TILE, TILE_BLOCK


@wp.func
def mean_terms(p: wp.vec3, w: float, ref: wp.vec3) -> wp.vec4:
    return wp.vec4(w * (p[0] - ref[0]), w * (p[1] - ref[1]), w * wp.cos(p[2]), w * wp.sin(p[2]))


@wp.func
def spread_term(p: wp.vec3, w: float, mean: wp.vec3) -> float:
    dx = p[0] - mean[0]
    dy = p[1] - mean[1]
    return w * (dx * dx + dy * dy)


@wp.kernel(enable_backward=False)
def estimate_kernel(particles: wp.array2d(dtype=wp.vec3), w: wp.array2d(dtype=wp.float32),
                    n_active: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                    estimate: wp.array(dtype=wp.vec3), spread: wp.array(dtype=wp.float32)):
    run = wp.tid()
    if active[run] == 0:
        return
    chunks = (n_active[run] + TILE - 1) // TILE
    ref = particles[run, 0]
    ref_tile = wp.tile_full(shape=TILE, value=ref, dtype=wp.vec3)
    acc = wp.vec4(0.0, 0.0, 0.0, 0.0)
    total = float(0.0)
    for c in range(chunks):
        tp = wp.tile_load(particles[run], shape=TILE, offset=c * TILE)
        tw = wp.tile_load(w[run], shape=TILE, offset=c * TILE)
        acc = acc + wp.tile_extract(wp.tile_sum(wp.tile_map(mean_terms, tp, tw, ref_tile)), 0)
        total = total + wp.tile_extract(wp.tile_sum(tw), 0)
    mean = wp.vec3(ref[0] + acc[0] / total, ref[1] + acc[1] / total, wp.atan2(acc[3], acc[2]))
    mean_tile = wp.tile_full(shape=TILE, value=mean, dtype=wp.vec3)
    sq = float(0.0)
    for c in range(chunks):
        tp = wp.tile_load(particles[run], shape=TILE, offset=c * TILE)
        tw = wp.tile_load(w[run], shape=TILE, offset=c * TILE)
        sq = sq + wp.tile_extract(wp.tile_sum(wp.tile_map(spread_term, tp, tw, mean_tile)), 0)
    estimate[run] = mean
    spread[run] = wp.sqrt(wp.max(sq / total, 0.0))


def launch_estimate(particles, w, n_active, active, estimate, spread, *, device) -> None:
    """Weighted mean pose (runs,) of vec3 and weighted RMS spread [m] (runs,) of each active run.

    Args:
        particles: Poses, shape (runs, particles); w: weights (any positive scale), same shape,
            0 past the active count.
    """
    wp.launch_tiled(estimate_kernel, dim=[particles.shape[0]], device=device, block_dim=TILE_BLOCK,
                    inputs=[particles, w, n_active, active, estimate, spread])
