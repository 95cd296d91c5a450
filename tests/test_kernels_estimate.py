"""kernels/estimate.py: weighted mean pose, circular mean of the yaw, weighted RMS spread."""

from __future__ import annotations

import numpy as np
import warp as wp

from magslam_warp.kernels.estimate import launch_estimate


def estimate(particles: np.ndarray, w: np.ndarray, n_active, active=None, device="cpu"):
    runs = particles.shape[0]
    est = wp.zeros(runs, dtype=wp.vec3, device=device)
    spread = wp.zeros(runs, dtype=wp.float32, device=device)
    launch_estimate(wp.array(particles.astype(np.float32), dtype=wp.vec3, device=device),
                    wp.array(w.astype(np.float32), dtype=wp.float32, device=device),
                    wp.array(np.asarray(n_active, np.int32), dtype=wp.int32, device=device),
                    wp.array(np.asarray(np.ones(runs) if active is None else active, np.int32), dtype=wp.int32,
                             device=device), est, spread, device=device)
    return est.numpy().astype(np.float64), spread.numpy().astype(np.float64)


def reference(p: np.ndarray, w: np.ndarray):
    p = p.astype(np.float32).astype(np.float64)
    w = w.astype(np.float32).astype(np.float64)
    x, y = np.average(p[:, 0], weights=w), np.average(p[:, 1], weights=w)
    yaw = np.arctan2(np.sum(w * np.sin(p[:, 2])), np.sum(w * np.cos(p[:, 2])))
    spread = np.sqrt(np.average((p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2, weights=w))
    return np.array([x, y, yaw]), spread


def test_weighted_mean_yaw_and_spread_match_numpy(device):
    """Three runs over 320 slots (five tiles) with 320, 130 and 7 active particles."""
    rng = np.random.default_rng(0)
    counts = (320, 130, 7)
    p = np.zeros((3, 320, 3))
    w = np.zeros((3, 320))
    for r, n in enumerate(counts):
        p[r, :n] = np.stack([rng.normal(2 * r, 0.4, n), rng.normal(-r, 0.2, n), rng.normal(0.5 * r, 0.3, n)], -1)
        w[r, :n] = rng.uniform(0, 1, n)
    est, spread = estimate(p, w, counts, device=device)
    for r, n in enumerate(counts):
        want, want_spread = reference(p[r, :n], w[r, :n])
        np.testing.assert_allclose(est[r], want, atol=2e-5)
        np.testing.assert_allclose(spread[r], want_spread, rtol=1e-4)


def test_yaw_mean_is_circular_across_the_pi_seam():
    """Yaws around +-pi: the arithmetic mean would be ~0, the circular mean is ~pi; a weighted pair
    at 170 deg (weight 3) and -170 deg (weight 1) averages to 175 deg."""
    rng = np.random.default_rng(1)
    yaw = np.pi + rng.normal(0, 0.1, 64)
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    assert yaw.min() < -2.9 and yaw.max() > 2.9
    p = np.stack([np.zeros(64), np.zeros(64), yaw], -1)[None]
    est, _ = estimate(p, np.ones((1, 64)), [64])
    assert abs(((est[0, 2] - np.pi) + np.pi) % (2 * np.pi) - np.pi) < 0.05
    pair = np.zeros((1, 64, 3))
    pair[0, 0, 2], pair[0, 1, 2] = np.radians(170), np.radians(-170)
    w = np.zeros((1, 64))
    w[0, :2] = [3.0, 1.0]
    est, _ = estimate(pair, w, [2])
    want = np.arctan2(3 * np.sin(np.radians(170)) + np.sin(np.radians(-170)),
                      3 * np.cos(np.radians(170)) + np.cos(np.radians(-170)))
    np.testing.assert_allclose(est[0, 2], want, atol=1e-5)
    assert np.degrees(want) > 174


def test_far_from_the_origin_the_mean_keeps_centimetres():
    """Particles 1 km from the origin spread over 1 m: the mean is right to 1 mm (float32 resolves
    61 micrometres at 1000 m, but an unshifted sum over many particles would lose more)."""
    rng = np.random.default_rng(2)
    n = 512
    p = np.stack([1000.0 + rng.uniform(-0.5, 0.5, n), -800.0 + rng.uniform(-0.5, 0.5, n), np.zeros(n)], -1)[None]
    w = rng.uniform(0.1, 1, (1, n))
    est, spread = estimate(p, w, [n])
    want, want_spread = reference(p[0], w[0])
    np.testing.assert_allclose(est[0, :2], want[:2], atol=1e-3)
    np.testing.assert_allclose(spread[0], want_spread, rtol=1e-2)


def test_a_single_dominant_particle_gives_its_pose_and_zero_spread():
    p = np.random.default_rng(3).normal(0, 1, (1, 64, 3))
    w = np.zeros((1, 64))
    w[0, 9] = 1.0
    est, spread = estimate(p, w, [64])
    np.testing.assert_allclose(est[0], p[0, 9].astype(np.float32), atol=1e-5)
    assert spread[0] < 1e-3
    # an inactive run is left alone
    est, spread = estimate(np.ones((2, 64, 3)), np.ones((2, 64)), [64, 64], active=[0, 1])
    assert np.all(est[0] == 0) and spread[0] == 0 and spread[1] < 1e-3
