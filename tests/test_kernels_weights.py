"""kernels/weights.py and the mode flags of kernels/entry.py: log-sum-exp normalisation, ESS, modes."""

from __future__ import annotations

import numpy as np
import warp as wp

from magslam_warp.kernels.entry import launch_begin_entry
from magslam_warp.modes import MODE_BITS as MODES
from magslam_warp.kernels.weights import launch_combine, launch_normalize, launch_tempered


def f32(values, device="cpu"):
    return wp.array(np.asarray(values, np.float32), dtype=wp.float32, device=device)


def i32(values, device="cpu"):
    return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=device)


def normalize(logw: np.ndarray, n_active, active=None, device="cpu"):
    runs, slots = logw.shape
    w = wp.zeros((runs, slots), dtype=wp.float32, device=device)
    log_max, w_sum, ess = (wp.zeros(runs, dtype=wp.float32, device=device) for _ in range(3))
    launch_normalize(f32(logw, device), i32(n_active, device), i32(np.ones(runs) if active is None else active, device),
                     w, log_max, w_sum, ess, device=device)
    return w.numpy().astype(np.float64), log_max.numpy(), w_sum.numpy(), ess.numpy()


def test_normalisation_and_ess_match_log_sum_exp_in_numpy(device):
    """Three runs over 256 slots (four tiles) with 256, 200 and 37 active particles and log-weights
    offset by +800, 0 and -1200 (exp would overflow or underflow without the max shift)."""
    rng = np.random.default_rng(0)
    slots, counts, offsets = 256, (256, 200, 37), (800.0, 0.0, -1200.0)
    logw = np.full((3, slots), -np.inf)
    for r, (n, off) in enumerate(zip(counts, offsets)):
        logw[r, :n] = off + rng.normal(0, 3, n)
    w, log_max, w_sum, ess = normalize(logw, counts, device=device)
    for r, n in enumerate(counts):
        l32 = logw[r, :n].astype(np.float32).astype(np.float64)
        m = l32.max()
        want = np.exp(l32 - m)
        assert log_max[r] == np.float32(m)
        np.testing.assert_allclose(w[r, :n], want, rtol=1e-5, atol=1e-30)
        assert w[r, :n].max() == 1.0 and np.all(w[r, n:] == 0)
        np.testing.assert_allclose(w_sum[r], want.sum(), rtol=1e-5)
        np.testing.assert_allclose(ess[r], want.sum() ** 2 / (want**2).sum(), rtol=1e-5)
        # log-sum-exp: log_max + log(w_sum) is the log normaliser of the run
        lse = m + np.log(np.sum(np.exp(l32 - m)))
        np.testing.assert_allclose(log_max[r] + np.log(w_sum[r]), lse, rtol=1e-6, atol=1e-4)
        assert 1.0 <= ess[r] <= n


def test_ess_limits_equal_weights_give_n_and_one_dominant_weight_gives_one():
    logw = np.full((3, 128), -np.inf)
    logw[0, :100] = 4.2
    logw[1, :100] = -1e4
    logw[1, 17] = 0.0
    # no finite weight at all: uniform weights over the active slots
    w, _, w_sum, ess = normalize(logw, [100, 100, 50])
    np.testing.assert_allclose(ess, [100.0, 1.0, 50.0], rtol=1e-6)
    np.testing.assert_array_equal(w[2, :50], 1.0)
    assert np.all(w[2, 50:] == 0) and w_sum[2] == 50


def test_inactive_runs_keep_their_outputs():
    logw = np.zeros((2, 64))
    w, log_max, w_sum, ess = normalize(logw, [64, 64], active=[1, 0])
    assert ess[0] == 64 and ess[1] == 0 and np.all(w[1] == 0)


def flags(modes, device="cpu"):
    runs = len(modes)
    outs = [wp.zeros(runs, dtype=wp.int32, device=device) for _ in range(5)]
    launch_begin_entry(i32([0], device), i32(np.full(runs, 10), device), i32(np.zeros(runs), device),
                       i32(np.zeros((runs, 10)), device), i32([MODES[m] for m in modes], device), *outs, device=device)
    return [o.numpy() for o in outs]   # active, reset, moving, laser_on, mag_on


def test_modes_select_the_scored_terms_and_combine_adds_them(device):
    """laser: log p(L|x); laser+mag: log p(L|x) + log p(B|x); mag: log p(B|x); plus the carry;
    -inf for slots past the active count. Scoring kernels write 0 for a term that is not scored."""
    modes = ["laser", "laser+mag", "mag"]
    active, reset, moving, laser_on, mag_on = flags(modes, device)
    np.testing.assert_array_equal(laser_on, [1, 1, 0])
    np.testing.assert_array_equal(mag_on, [0, 1, 1])
    assert np.all(active == 1) and np.all(reset == 0) and np.all(moving == 1)
    rng = np.random.default_rng(2)
    laser = rng.normal(0, 5, (3, 64)) * laser_on[:, None]
    mag = rng.normal(0, 2, (3, 64)) * mag_on[:, None]
    carry = rng.normal(0, 1, (3, 64))
    out = wp.zeros((3, 64), dtype=wp.float32, device=device)
    launch_combine(f32(laser, device), f32(mag, device), f32(carry, device), i32([64, 40, 64], device),
                   i32(active, device), out, device=device)
    got = out.numpy()
    want = (laser + mag + carry).astype(np.float32)
    want[1, 40:] = -np.inf
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    # the laser-only run's normalised weights depend on the laser term (and carry) alone
    w, *_ = normalize(got, [64, 40, 64], device=device)
    l0 = laser[0] + carry[0]
    np.testing.assert_allclose(w[0], np.exp(l0 - l0.max()), rtol=1e-5)


def test_begin_entry_flags_for_schedules_forks_and_hijacks():
    """Run 0 ends at entry 3, run 1 is a fork starting at entry 2, run 2 has a hijack before entry 2."""
    hijack = np.zeros((3, 6), np.int32)
    hijack[2, 2] = 1
    hijack[2, 0] = 1             # a hijack flag on entry 0 never resets
    seen = []
    for e in range(5):
        outs = [wp.zeros(3, dtype=wp.int32) for _ in range(5)]
        launch_begin_entry(i32([e]), i32([3, 6, 6]), i32([0, 2, 0]), i32(hijack), i32([1, 3, 2]), *outs, device="cpu")
        seen.append([o.numpy().tolist() for o in outs[:3]])
    active = np.array([s[0] for s in seen])
    reset = np.array([s[1] for s in seen])
    moving = np.array([s[2] for s in seen])
    np.testing.assert_array_equal(active, [[1, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1], [0, 1, 1]])
    np.testing.assert_array_equal(reset[:, 2], [0, 0, 1, 0, 0])
    np.testing.assert_array_equal(moving, active * (1 - reset))


def test_tempered_weight_with_and_without_the_motion_density(device):
    """``loglik / temperature`` (x the relocalising scale where relocalising) on scored active slots,
    0 elsewhere; with ``prior_distance`` minus half of it (the motion model's log-density at the
    matched pose), against NumPy in float32."""
    rng = np.random.default_rng(4)
    loglik = rng.uniform(-500, 0, (3, 5)).astype(np.float32)
    d2 = rng.uniform(0, 9, (3, 5)).astype(np.float32)
    scoring, n_active, reloc = [1, 1, 0], [5, 3, 5], [0, 2, 0]
    t = np.array([90.0, 90.0 * 4.0, 90.0], np.float32)[:, None]
    on = (np.array(scoring)[:, None] == 1) & (np.arange(5)[None, :] < np.array(n_active)[:, None])
    for prior, want in ((None, loglik / t), (d2, loglik / t - np.float32(0.5) * d2)):
        logw = wp.zeros((3, 5), dtype=wp.float32, device=device)
        launch_tempered(f32(loglik, device), i32(scoring, device), i32(n_active, device), i32(reloc, device), logw,
                        temperature=90.0, reloc_temperature_scale=4.0,
                        prior_distance=None if prior is None else f32(prior, device), device=device)
        np.testing.assert_allclose(logw.numpy(), np.where(on, want, 0.0), rtol=1e-6, atol=1e-6)
