"""kernels/resample.py (and the resampling decision of kernels/entry.py) against NumPy."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import kernel_refs as ref
from magslam_warp.errors import MagslamError
from magslam_warp.kernels.entry import launch_decide, launch_reloc_travel
from magslam_warp.kernels.resample import (RESAMPLERS, launch_commit, launch_prefix_sum, launch_sample,
                                           resampler_code)
from magslam_warp.kernels.tiles import padded


def i32(values, device="cpu"):
    return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=device)


def f32(values, device="cpu"):
    return wp.array(np.asarray(values, np.float32), dtype=wp.float32, device=device)


def prefix(w: np.ndarray, n_active, resampling=None, device="cpu") -> np.ndarray:
    runs = w.shape[0]
    cdf = wp.zeros(w.shape, dtype=wp.float32, device=device)
    launch_prefix_sum(f32(w, device), i32(n_active, device), i32(np.ones(runs) if resampling is None else resampling,
                                                                  device), cdf, device=device)
    return cdf.numpy()


def sample(w: np.ndarray, n_active, n_out, seeds, scheme, entry=0, device="cpu"):
    """Prefix sum + sampling; particles carry their own index in x so the output names the parent."""
    runs, slots = w.shape
    cdf = wp.zeros(w.shape, dtype=wp.float32, device=device)
    ones = i32(np.ones(runs), device)
    launch_prefix_sum(f32(w, device), i32(n_active, device), ones, cdf, device=device)
    particles = np.zeros((runs, slots, 3), np.float32)
    particles[..., 0] = np.arange(slots)
    particles[..., 1] = np.arange(runs)[:, None]
    parents = wp.full((runs, slots), -1, dtype=wp.int32, device=device)
    out = wp.zeros((runs, slots), dtype=wp.vec3, device=device)
    launch_sample(wp.array(particles, dtype=wp.vec3, device=device), cdf, i32(n_active, device), i32(n_out, device),
                  ones, i32(seeds, device), i32([entry], device), parents, out, scheme=RESAMPLERS[scheme],
                  device=device)
    return cdf.numpy(), parents.numpy(), out.numpy()


def reference_parents(cdf: np.ndarray, n: int, m: int, seed: int, entry: int, scheme: str) -> np.ndarray:
    """Parents for the same uniforms: positions in float32 as the kernel forms them, then the first
    particle whose cdf exceeds the position (np.searchsorted), the last one when none does."""
    total = np.float32(cdf[n - 1])
    j = np.arange(m)
    if scheme == "systematic":
        u = np.float32(ref.uniforms(seed, entry, ref.PURPOSE_RESAMPLE, 0, 1)[0])
        pos = (j.astype(np.float32) + u) / np.float32(m) * total
    else:
        u = ref.uniforms(seed, entry, ref.PURPOSE_RESAMPLE, j, 1)[:, 0].astype(np.float32)
        pos = ((j.astype(np.float32) + u) / np.float32(m) if scheme == "stratified" else u) * total
    return np.minimum(np.searchsorted(cdf[:n], pos.astype(np.float32), side="right"), n - 1)


def weights(rng, n, spread=4.0) -> np.ndarray:
    """exp(logw - max) as the weights kernel gives them: the largest exactly 1."""
    logw = rng.normal(0, spread, n)
    return np.exp(logw - logw.max()).astype(np.float32)


def test_prefix_sum_matches_cumsum_per_run(device):
    rng = np.random.default_rng(0)
    slots = padded(700)
    counts = (700, 64, 1)
    w = np.zeros((3, slots), np.float32)
    for r, n in enumerate(counts):
        w[r, :n] = weights(rng, n)
    cdf = prefix(w, counts, device=device)
    for r, n in enumerate(counts):
        want = np.cumsum(w[r, :n].astype(np.float64))
        np.testing.assert_allclose(cdf[r, :n], want, rtol=2e-6, atol=1e-6 * want[-1])
        assert np.all(np.diff(cdf[r, :n]) >= 0)
    # runs that do not resample are left alone
    assert np.all(prefix(w, counts, resampling=[0, 1, 0])[[0, 2]] == 0)


@pytest.mark.parametrize("spread", [0.0, 1.0, 6.0])
def test_prefix_sum_and_systematic_sampling_stay_accurate_at_100000_particles(spread):
    """One run of 100,000 particles, log-weights N(0, spread^2) (spread 6: weights over 20 orders
    of magnitude, total about 2): the float32 cdf is within 5e-6 of the total of the float64
    cumsum everywhere (measured at most 1.2e-6), and every particle gets floor or ceil of
    n_out * w / total offspring (the systematic property) to 0.01 of a child."""
    rng = np.random.default_rng(1)
    n = 100_000
    w = np.zeros((1, padded(n)), np.float32)
    w[0, :n] = weights(rng, n, spread=spread)
    cdf, parents, _ = sample(w, [n], [n], [5], "systematic")
    want = np.cumsum(w[0, :n].astype(np.float64))
    err = np.max(np.abs(cdf[0, :n] - want)) / want[-1]
    assert err < 5e-6
    counts = np.bincount(parents[0, :n], minlength=n)
    expected = n * w[0, :n].astype(np.float64) / want[-1]
    assert counts.sum() == n
    assert np.all(np.abs(counts - expected) < 1.01)
    if spread == 0.0:
        assert np.all(counts == 1)
    np.testing.assert_array_equal(parents[0, :n], reference_parents(cdf[0], n, n, 5, 0, "systematic"))


@pytest.mark.parametrize("scheme", sorted(RESAMPLERS))
def test_schemes_pick_the_reference_parents_for_the_same_uniforms(scheme, device):
    """Two runs drawing n_out from n_in (300 -> 64, the end of a relocalisation, and 64 -> 64)."""
    rng = np.random.default_rng(2)
    slots = padded(300)
    w = np.zeros((2, slots), np.float32)
    w[0, :300] = weights(rng, 300)
    w[1, :64] = weights(rng, 64)
    cdf, parents, out = sample(w, [300, 64], [64, 64], [11, 12], scheme, entry=9, device=device)
    for r, (n, seed) in enumerate(((300, 11), (64, 12))):
        want = reference_parents(cdf[r], n, 64, seed, 9, scheme)
        np.testing.assert_array_equal(parents[r, :64], want)
        np.testing.assert_array_equal(out[r, :64, 0], want)       # the copied particle is the parent
        assert np.all(out[r, :64, 1] == r)
        assert np.all(parents[r, 64:] == -1)                       # slots past n_out untouched


def test_systematic_counts_follow_the_low_variance_formula():
    """For the same offset u, particle i gets floor(m C_i / S + 1 - u) - floor(m C_{i-1} / S + 1 - u)
    children (C the cdf, S the total), computed here in float64."""
    rng = np.random.default_rng(3)
    n, m = 500, 300
    w = np.zeros((1, padded(n)), np.float32)
    w[0, :n] = weights(rng, n)
    cdf, parents, _ = sample(w, [n], [m], [21], "systematic", entry=4)
    u = ref.uniforms(21, 4, ref.PURPOSE_RESAMPLE, 0, 1)[0]
    c = np.concatenate([[0.0], np.cumsum(w[0, :n].astype(np.float64))])
    formula = np.diff(np.floor(m * c / c[-1] + 1 - u)).astype(int)
    formula[-1] += m - formula.sum()          # positions past the last cdf value go to the last particle
    np.testing.assert_array_equal(np.bincount(parents[0, :m], minlength=n), formula)


def test_resampling_is_unbiased_chi_square_and_mean_offspring():
    """400 runs (seeds) resample the same 50 weights into 64 slots. Multinomial: the pooled counts
    pass a two-sided chi-square test (49 dof, alpha = 1e-3). Stratified and systematic: the mean
    offspring count of every particle is within 4.5 standard errors of m * w / S (a trial's count
    varies by at most one child for systematic)."""
    rng = np.random.default_rng(4)
    runs, n, m = 400, 50, 64
    w1 = weights(rng, n, spread=1.0)
    w = np.zeros((runs, 64), np.float32)
    w[:, :n] = w1
    p = w1.astype(np.float64) / w1.astype(np.float64).sum()
    seeds = np.arange(runs) + 1000
    for scheme in ("multinomial", "stratified", "systematic"):
        _, parents, _ = sample(w, np.full(runs, n), np.full(runs, m), seeds, scheme, entry=2)
        per_run = np.stack([np.bincount(parents[r, :m], minlength=n) for r in range(runs)])
        assert np.all(per_run.sum(axis=1) == m)
        mean = per_run.mean(axis=0)
        if scheme == "multinomial":
            pooled = per_run.sum(axis=0)
            chi2 = float(np.sum((pooled - runs * m * p) ** 2 / (runs * m * p)))
            assert ref.chi2_lower(n - 1, 1e-3) < chi2 < ref.chi2_upper(n - 1, 1e-3), chi2
        else:
            se = np.maximum(per_run.std(axis=0), 0.05) / np.sqrt(runs)
            assert np.all(np.abs(mean - m * p) < 4.5 * se + 1e-9), scheme
        if scheme == "systematic":
            assert np.all(np.ptp(per_run, axis=0) <= 1)


def test_unknown_resampler_name_is_a_magslam_error():
    assert resampler_code("stratified") == RESAMPLERS["stratified"]
    with pytest.raises(MagslamError, match="unknown resampler 'residual'"):
        resampler_code("residual")


def test_commit_adopts_the_resampled_set_or_keeps_the_normalised_log_weights():
    rng = np.random.default_rng(5)
    runs, slots = 3, 64
    resampled = rng.normal(0, 1, (runs, slots, 3)).astype(np.float32)
    before = rng.normal(0, 1, (runs, slots, 3)).astype(np.float32)
    logw = rng.normal(0, 2, (runs, slots)).astype(np.float32)
    log_max = logw.max(axis=1)
    w_sum = np.exp(logw - log_max[:, None]).sum(axis=1).astype(np.float32)
    particles = wp.array(before, dtype=wp.vec3)
    carry = wp.array(np.full((runs, slots), 7.0, np.float32))
    n_active = i32([64, 64, 64])
    launch_commit(wp.array(resampled, dtype=wp.vec3), f32(logw), f32(log_max), f32(w_sum), i32([40, 64, 64]),
                  i32([1, 1, 0]), i32([1, 0, 0]), particles, carry, n_active, device="cpu")
    got, c = particles.numpy(), carry.numpy()
    np.testing.assert_array_equal(got[0, :40], resampled[0, :40])
    assert np.all(c[0] == 0)
    np.testing.assert_array_equal(got[1], before[1])
    np.testing.assert_allclose(c[1], logw[1] - (log_max[1] + np.log(w_sum[1])), rtol=1e-5, atol=1e-5)
    # carried log-weights are normalised: they sum to 1 in probability
    np.testing.assert_allclose(np.exp(c[1].astype(np.float64)).sum(), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(got[2], before[2])
    assert np.all(c[2] == 7.0)
    np.testing.assert_array_equal(n_active.numpy(), [40, 64, 64])


def decide(ess, n_active, reloc_left, spread=None, ratio=0.5, convergence=0.0, particle_count=32, active=None,
           reloc_ratio=None, convergence_left=2**30, travel=None, min_travel=0.0, min_turn=0.0):
    runs = len(ess)
    outs = [wp.zeros(runs, dtype=wp.int32) for _ in range(4)]   # n_out, mapping, resampling, relocalizing
    left = i32(reloc_left)
    flags = i32(np.ones(runs) if active is None else active)
    launch_decide(flags, flags, f32(ess),
                  f32(np.ones(runs) if spread is None else spread), i32(n_active), left, *outs,
                  particle_count=particle_count, resample_ess_ratio=ratio, convergence_spread=convergence,
                  convergence_left=convergence_left, reloc_resample_ess_ratio=reloc_ratio,
                  reloc_travel=None if travel is None else wp.array(np.asarray(travel, np.float32), dtype=wp.vec2),
                  min_travel=min_travel, min_turn=min_turn, device="cpu")
    return [o.numpy() for o in outs] + [left.numpy()]


def test_adaptive_resampling_triggers_below_the_ess_threshold():
    n_out, mapping, resampling, reloc, _ = decide([10.0, 15.9, 16.1, 32.0], [32] * 4, [0] * 4, ratio=0.5)
    np.testing.assert_array_equal(resampling, [1, 1, 0, 0])
    np.testing.assert_array_equal(n_out, [32] * 4)
    np.testing.assert_array_equal(mapping, [1] * 4)
    # ratio >= 1: every entry resamples (the paper); inactive runs do nothing
    _, mapping, resampling, _, _ = decide([32.0, 32.0], [32, 32], [0, 0], ratio=1.0, active=[1, 0])
    np.testing.assert_array_equal(resampling, [1, 0])
    np.testing.assert_array_equal(mapping, [1, 0])


def test_relocalisation_countdown_then_back_to_the_normal_count():
    """Relocalising runs never map; the last relocalisation entry (or a converged spread) resamples
    from the hijack count down to particle_count, whatever the ESS."""
    n_out, mapping, resampling, reloc, left = decide([1000.0] * 3, [1000] * 3, [3, 1, 5], spread=[2.0, 2.0, 0.1],
                                                     ratio=0.5, convergence=0.3, particle_count=32)
    np.testing.assert_array_equal(reloc, [1, 1, 1])
    np.testing.assert_array_equal(mapping, [0, 0, 0])
    np.testing.assert_array_equal(left, [2, 0, 0])
    np.testing.assert_array_equal(n_out, [1000, 32, 32])
    np.testing.assert_array_equal(resampling, [0, 1, 1])


def test_convergence_ends_relocalisation_only_after_the_travel_minimum():
    """A converged cloud (spread under the threshold) ends its relocalisation once the run has driven
    min_travel [m] or turned min_turn [rad] since the reappearance, whichever comes first (both
    inclusive), and not before; an unconverged one never ends early; the entry minimum still applies."""
    travel = [(1.99, 0.0), (2.0, 0.0), (5.0, 0.0), (0.0, 0.99), (0.0, 1.0), (9.0, 9.0)]
    spread = [0.1, 0.1, 0.5, 0.1, 0.1, 0.1]
    n_out, mapping, resampling, reloc, left = decide([1000.0] * 6, [1000] * 6, [50] * 6, spread=spread,
                                                     convergence=0.25, particle_count=32, travel=travel,
                                                     min_travel=2.0, min_turn=1.0)
    np.testing.assert_array_equal(left, [49, 0, 49, 49, 0, 0])
    np.testing.assert_array_equal(n_out, [1000, 32, 1000, 1000, 32, 32])
    np.testing.assert_array_equal(reloc, [1] * 6)
    np.testing.assert_array_equal(mapping, [0] * 6)
    # the turn alone counts only where it has a minimum of its own
    _, _, _, _, left = decide([1000.0] * 2, [1000] * 2, [50] * 2, spread=[0.1, 0.1], convergence=0.25,
                              travel=[(0.0, 7.0), (2.0, 0.0)], min_travel=2.0)
    np.testing.assert_array_equal(left, [49, 0])
    # the entry minimum: 50 left of 150 with at most 140 allowed passes, with at most 40 it waits
    _, _, _, _, left = decide([1000.0], [1000], [50], spread=[0.1], convergence=0.25, travel=[(9.0, 0.0)],
                              min_travel=2.0, convergence_left=40)
    np.testing.assert_array_equal(left, [49])
    # a travel minimum without the travel is refused rather than read out of bounds
    with pytest.raises(ValueError, match="reloc_travel"):
        decide([1000.0], [1000], [50], spread=[0.1], convergence=0.25, min_travel=2.0)


def test_reloc_travel_adds_up_the_odometry_since_the_reappearance():
    """Against NumPy: zero at the reset entry (the gap's motion is not the cloud's), then |v| dt and
    |w| dt of every later entry while the run relocalises; untouched while tracking or inactive."""
    rng = np.random.default_rng(3)
    steps, runs = 12, 3
    control = np.column_stack([rng.uniform(0.05, 0.2, steps), rng.normal(0, 1, steps),
                               rng.normal(0, 1, steps)]).astype(np.float32)
    schedule = np.array([np.arange(steps), np.arange(steps)[::-1], np.arange(steps)], np.int32)
    reset_at = [2, 4, 99]                       # run 2 is never reset: its travel keeps its start value
    left_after = {0: 5, 1: 100}                 # run 0 relocalises for 5 entries, run 1 throughout
    travel = wp.array(np.full((runs, 2), 7.0, np.float32), dtype=wp.vec2)
    want = np.full((runs, 2), 7.0)
    left = np.zeros(runs, np.int32)
    entry = i32([0])
    for e in range(steps):
        reset = np.array([int(e == h) for h in reset_at], np.int32)
        for r in range(runs):
            if reset[r]:
                left[r] = left_after[r]
        active = np.array([1, 1, int(e != 6)], np.int32)
        entry.assign(np.array([e], np.int32))
        launch_reloc_travel(entry, i32(active), i32(reset), i32(left), i32(schedule), wp.array(control),
                            travel, device="cpu")
        for r in range(runs):
            step = schedule[r, e]
            if not active[r]:
                continue
            if reset[r]:
                want[r] = 0.0
            elif left[r] > 0:
                want[r] += np.abs(control[step, 1:] * control[step, 0])
        left = np.maximum(left - 1, 0)          # the decision counts down after the travel is read
        np.testing.assert_allclose(travel.numpy(), want, rtol=1e-6, atol=1e-6)
    assert want[0, 0] > 0 and want[1, 0] > want[0, 0] and np.all(want[2] == 7.0)


def test_relocalisation_entries_use_their_own_ess_threshold():
    """Tracking runs (reloc_left 0) follow resample_ess_ratio, relocalising ones the reloc ratio; the
    last relocalisation entry resamples down to particle_count whatever the ESS."""
    ess = [100.0, 700.0, 100.0, 700.0, 999.0]
    n_out, mapping, resampling, reloc, left = decide(ess, [1000] * 5, [0, 0, 9, 9, 1], ratio=1.0, reloc_ratio=0.5)
    np.testing.assert_array_equal(reloc, [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(resampling, [1, 1, 1, 0, 1])
    np.testing.assert_array_equal(n_out, [1000, 1000, 1000, 1000, 32])
    # the other way round: selective resampling while tracking, every relocalisation entry resampled
    _, _, resampling, _, _ = decide(ess, [1000] * 5, [0, 0, 9, 9, 1], ratio=0.5, reloc_ratio=1.0)
    np.testing.assert_array_equal(resampling, [1, 0, 1, 1, 1])


def test_particle_arrays_are_padded_to_whole_tiles():
    assert [padded(n) for n in (0, 1, 64, 65, 3000, 100_000)] == [64, 64, 64, 128, 3008, 100_032]
