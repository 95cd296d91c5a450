"""Resampling: a per-run prefix sum of the weights and low-variance (systematic) sampling.

The weights come from :mod:`magslam_warp.kernels.weights` as ``exp(logw - max)``, so the largest
is exactly 1 and nothing under- or overflows. The inclusive prefix sum runs in float32 inside
tiles of ``TILE`` particles (``wp.tile_scan_inclusive``) with a carry between tiles; sampling
positions are scaled by the scan's own total ``cdf[n_in - 1]`` rather than by a separately
computed sum, so there is no normalisation mismatch and the last particle is always reachable.
This stays accurate in float32 up to 100,000 particles per run: the total is at most 1e5, whose
float32 spacing (0.008) is far below the weight 1 of the best particle, and weights below ~1e-7
of the total, which float32 cannot resolve, have negligible probability anyway.

Schemes (``RESAMPLERS``; all draw from ``n_in`` active particles into ``n_out`` slots, which
shrinks the hijack particle count back to the normal count at the end of relocalisation):

* ``systematic``: one uniform u per run, positions ``(j + u) / n_out * total``;
* ``stratified``: one uniform per slot, positions ``(j + u_j) / n_out * total``;
* ``multinomial``: independent positions ``u_j * total``.

Each position picks the first particle whose cdf exceeds it (binary search).
"""

from __future__ import annotations

import warp as wp

from magslam_warp.errors import MagslamError
from magslam_warp.kernels.rng import PURPOSE_RESAMPLE, stream
from magslam_warp.kernels.tiles import TILE, TILE_BLOCK, slot_dim

RESAMPLERS = {"systematic": 0, "stratified": 1, "multinomial": 2}
"""Resampling scheme names and their kernel codes."""


def resampler_code(name: str) -> int:
    """Kernel code of a resampling scheme; an unknown name is a :class:`MagslamError`."""
    try:
        return RESAMPLERS[name]
    except KeyError:
        raise MagslamError(f"unknown resampler {name!r}; choose one of {', '.join(RESAMPLERS)}") from None


@wp.kernel(enable_backward=False)
def prefix_sum_kernel(w: wp.array2d(dtype=wp.float32), n_active: wp.array(dtype=wp.int32),
                      resampling: wp.array(dtype=wp.int32), cdf: wp.array2d(dtype=wp.float32)):
    run = wp.tid()
    if resampling[run] == 0:
        return
    chunks = (n_active[run] + TILE - 1) // TILE
    carry = float(0.0)
    for c in range(chunks):
        t = wp.tile_load(w[run], shape=TILE, offset=c * TILE)
        s = wp.tile_scan_inclusive(t)
        wp.tile_store(cdf[run], s + wp.tile_full(shape=TILE, value=carry, dtype=wp.float32), offset=c * TILE)
        carry = carry + wp.tile_extract(s, TILE - 1)


@wp.func
def search_cdf(cdf: wp.array2d(dtype=wp.float32), run: int, n: int, pos: float) -> int:
    """Smallest index i < n with cdf[run, i] > pos (n - 1 when none)."""
    lo = int(0)
    hi = n - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[run, mid] > pos:
            hi = mid
        else:
            lo = mid + 1
    return lo


@wp.kernel(enable_backward=False)
def sample_kernel(particles: wp.array2d(dtype=wp.vec3), cdf: wp.array2d(dtype=wp.float32),
                  n_active: wp.array(dtype=wp.int32), n_out: wp.array(dtype=wp.int32),
                  resampling: wp.array(dtype=wp.int32), seeds: wp.array(dtype=wp.int32),
                  entry: wp.array(dtype=wp.int32), scheme: int,
                  parents: wp.array2d(dtype=wp.int32), out: wp.array2d(dtype=wp.vec3)):
    run, j = wp.tid()
    m = n_out[run]
    if resampling[run] == 0 or j >= m:
        return
    n = n_active[run]
    total = cdf[run, n - 1]
    e = entry[0]
    pos = float(0.0)
    if scheme == 0:
        state = stream(seeds[run], e, PURPOSE_RESAMPLE, 0)
        pos = (float(j) + wp.randf(state)) / float(m) * total
    elif scheme == 1:
        state = stream(seeds[run], e, PURPOSE_RESAMPLE, j)
        pos = (float(j) + wp.randf(state)) / float(m) * total
    else:
        state = stream(seeds[run], e, PURPOSE_RESAMPLE, j)
        pos = wp.randf(state) * total
    i = search_cdf(cdf, run, n, pos)
    parents[run, j] = i
    out[run, j] = particles[run, i]


@wp.kernel(enable_backward=False)
def commit_kernel(resampled: wp.array2d(dtype=wp.vec3), logw: wp.array2d(dtype=wp.float32),
                  log_max: wp.array(dtype=wp.float32), w_sum: wp.array(dtype=wp.float32),
                  n_out: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                  resampling: wp.array(dtype=wp.int32), particles: wp.array2d(dtype=wp.vec3),
                  carry: wp.array2d(dtype=wp.float32), n_active: wp.array(dtype=wp.int32)):
    run, p = wp.tid()
    if active[run] == 0:
        return
    m = n_out[run]
    if resampling[run] != 0:
        if p < m:
            particles[run, p] = resampled[run, p]
        carry[run, p] = 0.0
    elif p < m:
        carry[run, p] = logw[run, p] - (log_max[run] + wp.log(w_sum[run]))
    else:
        carry[run, p] = 0.0
    if p == 0:
        n_active[run] = m


def launch_prefix_sum(w, n_active, resampling, cdf, *, device) -> None:
    """Inclusive prefix sum of each resampling run's weights into ``cdf``, shape (runs, particles)."""
    wp.launch_tiled(prefix_sum_kernel, dim=[w.shape[0]], device=device, block_dim=TILE_BLOCK,
                    inputs=[w, n_active, resampling, cdf])


def launch_sample(particles, cdf, n_active, n_out, resampling, seeds, entry, parents, out, *, scheme: int,
                  slots: int | None = None, device) -> None:
    """Draw ``n_out`` particles from the ``n_active`` ones of each resampling run into ``out``.

    Args:
        scheme: A code of :data:`RESAMPLERS` (see :func:`resampler_code`).
        parents: Output parent index per slot, shape (runs, particles).
        slots: Launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`).
    """
    wp.launch(sample_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[particles, cdf, n_active, n_out, resampling, seeds, entry, int(scheme), parents, out])


def launch_commit(resampled, logw, log_max, w_sum, n_out, active, resampling, particles, carry, n_active, *,
                  slots: int | None = None, device) -> None:
    """Adopt the resampled set (carry 0) or keep the normalised log-weights as carry; set n_active.

    ``slots``: launch over the first ``slots`` particle slots only
    (:func:`~magslam_warp.kernels.tiles.slot_dim`): the carry past them keeps its 0.
    """
    wp.launch(commit_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[resampled, logw, log_max, w_sum, n_out, active, resampling, particles, carry, n_active])
