"""Log-weights, their max / log-sum-exp normalisation and the effective sample size.

Per particle ``log w = log p(L|x) + log p(B|x) + carry``: the mode decides which terms are
scored (``laser``: laser only, ``laser+mag``: both, ``mag``: magnetic only; a term that is not
scored is 0), and ``carry`` holds the normalised log-weights kept from the previous entry when
adaptive resampling skipped a resample (0 otherwise). Normalisation works per run in tiles:
``w = exp(log w - max)`` (so the largest weight is exactly 1), ``sum w``, and the effective sample
size ``ESS = (sum w)^2 / sum w^2``. Inactive slots get ``log w = -inf`` and ``w = 0``.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.tiles import TILE, TILE_BLOCK, slot_dim


@wp.func
def best_weight(logw: wp.array2d(dtype=wp.float32), run: int, n: int) -> int:
    """Index of the largest of run ``run``'s first ``n`` log-weights: the first of equal ones, 0
    where none exceeds -inf (NaN is never the largest)."""
    b = int(0)
    m = float(-wp.inf)
    for p in range(n):
        v = logw[run, p]
        if v > m:
            m = v
            b = p
    return b


@wp.kernel(enable_backward=False)
def combine_kernel(logw_laser: wp.array2d(dtype=wp.float32), logw_mag: wp.array2d(dtype=wp.float32),
                   carry: wp.array2d(dtype=wp.float32), n_active: wp.array(dtype=wp.int32),
                   active: wp.array(dtype=wp.int32), logw: wp.array2d(dtype=wp.float32)):
    run, p = wp.tid()
    if active[run] == 0 or p >= n_active[run]:
        logw[run, p] = -wp.inf
    else:
        logw[run, p] = logw_laser[run, p] + logw_mag[run, p] + carry[run, p]


@wp.kernel(enable_backward=False)
def normalize_kernel(logw: wp.array2d(dtype=wp.float32), n_active: wp.array(dtype=wp.int32),
                     active: wp.array(dtype=wp.int32), w: wp.array2d(dtype=wp.float32),
                     log_max: wp.array(dtype=wp.float32), w_sum: wp.array(dtype=wp.float32),
                     ess: wp.array(dtype=wp.float32)):
    run = wp.tid()
    if active[run] == 0:
        return
    chunks = (n_active[run] + TILE - 1) // TILE
    m = float(-wp.inf)
    for c in range(chunks):
        t = wp.tile_load(logw[run], shape=TILE, offset=c * TILE)
        m = wp.max(m, wp.tile_extract(wp.tile_max(t), 0))
    if not (m > -wp.inf and m < wp.inf):
        m = 0.0
    s = float(0.0)
    s2 = float(0.0)
    for c in range(chunks):
        t = wp.tile_load(logw[run], shape=TILE, offset=c * TILE)
        e = wp.tile_map(wp.exp, t - wp.tile_ones(shape=TILE, dtype=wp.float32) * m)
        wp.tile_store(w[run], e, offset=c * TILE)
        s = s + wp.tile_extract(wp.tile_sum(e), 0)
        s2 = s2 + wp.tile_extract(wp.tile_sum(wp.tile_map(wp.mul, e, e)), 0)
    if not (s > 0.0):
        # no finite weight at all: fall back to uniform weights over the active slots
        n = n_active[run]
        for p in range(n):
            w[run, p] = 1.0
        s = float(n)
        s2 = float(n)
    log_max[run] = m
    w_sum[run] = s
    ess[run] = s * s / s2


@wp.kernel(enable_backward=False)
def tempered_kernel(loglik: wp.array2d(dtype=wp.float32), scoring: wp.array(dtype=wp.int32),
                    n_active: wp.array(dtype=wp.int32), relocalizing: wp.array(dtype=wp.int32),
                    temperature: float, reloc_temperature_scale: float, prior_distance: wp.array2d(dtype=wp.float32),
                    prior_weight: float, logw: wp.array2d(dtype=wp.float32)):
    run, p = wp.tid()
    if scoring[run] == 0 or p >= n_active[run]:
        logw[run, p] = 0.0
        return
    t = temperature
    if relocalizing[run] > 0:
        t = temperature * reloc_temperature_scale
    w = loglik[run, p] / t
    if prior_weight != 0.0:
        w = w - prior_weight * prior_distance[run, p]
    logw[run, p] = w


def launch_tempered(loglik, scoring, n_active, relocalizing, logw, *, temperature: float,
                    reloc_temperature_scale: float, prior_distance=None, slots: int | None = None,
                    device) -> None:
    """``logw = loglik / temperature`` (x ``reloc_temperature_scale`` while relocalising) for scored
    slots, 0 elsewhere; shapes (runs, particles).

    With ``prior_distance`` (squared Mahalanobis distances of the matched poses to their motion
    predictions, (runs, particles)), minus half of it: the motion model's log-density at the
    matched pose, the factor ``p(x* | x', u)`` of the improved proposal's weight
    ``eta ~ p(z | m, x*) p(x* | x', u)`` (Grisetti et al. 2007; its normaliser is the same for
    every particle of a run and cancels). ``slots``: launch over the first ``slots`` particle
    slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`).
    """
    weight = 0.0 if prior_distance is None else 0.5
    if prior_distance is None:
        prior_distance = loglik
    wp.launch(tempered_kernel, dim=slot_dim(logw.shape, slots), device=device,
              inputs=[loglik, scoring, n_active, relocalizing, float(temperature), float(reloc_temperature_scale),
                      prior_distance, float(weight), logw])


def launch_combine(logw_laser, logw_mag, carry, n_active, active, logw, *, slots: int | None = None,
                   device) -> None:
    """``logw = laser + mag + carry`` for active slots, ``-inf`` elsewhere; shapes (runs, particles);
    ``slots``: launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`)."""
    wp.launch(combine_kernel, dim=slot_dim(logw.shape, slots), device=device,
              inputs=[logw_laser, logw_mag, carry, n_active, active, logw])


def launch_normalize(logw, n_active, active, w, log_max, w_sum, ess, *, device) -> None:
    """Per run: ``w = exp(logw - max)``, ``log_max``, ``w_sum`` = sum w and the ESS (runs,)."""
    wp.launch_tiled(normalize_kernel, dim=[logw.shape[0]], device=device, block_dim=TILE_BLOCK,
                    inputs=[logw, n_active, active, w, log_max, w_sum, ess])

