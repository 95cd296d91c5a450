"""kernels/motion_prior.py: the motion model's mean and covariance since the last scan, against NumPy
and against the motion kernel's own draws."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

import scanmatch_refs as ref
from magslam_warp.kernels.motion import MOTION_MODELS, launch_motion
from magslam_warp.kernels.motion_prior import launch_prior_accumulate, launch_prior_anchor

NOISE = dict(speed_error=0.05, speed_error_ratio=0.1, turn_rate_error=0.02, turn_rate_error_ratio=0.2,
             srr=0.1, srt=0.2, str_=0.1, stt=0.2)


def i32(a, device):
    return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)


def accumulate(device, model, controls, moving, reloc_left, search, reloc_noise_scale=3.0):
    """Run the accumulate kernel over T entries of R runs (run r reads step r * T + e);
    returns (delta, cov, on per entry)."""
    runs, entries = moving.shape
    control = wp.array(np.asarray(controls, np.float32).reshape(-1, 3), dtype=wp.float32, device=device)
    schedule = i32(np.arange(runs * entries).reshape(runs, entries), device)
    delta = wp.zeros(runs, dtype=wp.vec3, device=device)
    cov = wp.zeros(runs, dtype=wp.mat33, device=device)
    on = wp.zeros(runs, dtype=wp.int32, device=device)
    flags = []
    for e in range(entries):
        launch_prior_accumulate(i32([e], device), i32(moving[:, e], device), i32(reloc_left[:, e], device),
                                i32(search[:, e], device), schedule, control, delta, cov, on, model=model,
                                reloc_noise_scale=reloc_noise_scale, device=device, **NOISE)
        flags.append(on.numpy().copy())
    return delta.numpy().astype(np.float64), cov.numpy().astype(np.float64), np.stack(flags, 1)


def reference(model, controls, moving, reloc_left, reloc_noise_scale=3.0):
    runs, entries = moving.shape
    out = []
    for r in range(runs):
        delta, cov = np.zeros(3), np.zeros((3, 3))
        for e in range(entries):
            if not moving[r, e]:
                continue
            dt, v, w = (float(x) for x in np.float32(controls[r * entries + e]))
            scale = reloc_noise_scale if reloc_left[r, e] else 1.0
            inc = ref.arc(v, w, dt)
            if model == "velocity":
                ev = scale * (NOISE["speed_error"] + NOISE["speed_error_ratio"] * abs(v))
                ew = scale * (NOISE["turn_rate_error"] + NOISE["turn_rate_error_ratio"] * abs(w))
                noise = ref.velocity_noise(v, w, dt, ev, ew)
            else:
                noise = ref.odometry_noise(inc, *(scale * NOISE[k] for k in ("srr", "srt", "str_", "stt")))
            cov = ref.propagate(delta, cov, inc, noise)
            delta = ref.compose(delta, inc)
        out.append((delta, cov))
    return out


@pytest.mark.parametrize("model", ["odometry", "velocity"])
def test_accumulation_equals_the_reference(device, model):
    """Three runs over 12 entries of random controls (speeds up to 1 m/s, turn rates up to 1.5 rad/s,
    one entry straight): the composed odometry within 1e-5 m / rad and the covariance within 1e-4
    relative of the NumPy composition and first-order propagation (float32); an entry that does
    not move adds nothing; relocalising entries scale the noise; ``on`` is 0 at entry 0, while
    relocalising and at a gap search, else 1."""
    rng = np.random.default_rng(5)
    runs, entries = 3, 12
    controls = np.stack([rng.uniform(0.05, 0.3, runs * entries), rng.uniform(-1.0, 1.0, runs * entries),
                         rng.uniform(-1.5, 1.5, runs * entries)], -1)
    controls[4, 2] = 0.0
    moving = np.ones((runs, entries), np.int32)
    moving[1, 3] = moving[2, 7] = 0
    reloc_left = np.zeros((runs, entries), np.int32)
    reloc_left[2, :4] = 1
    search = np.zeros((runs, entries), np.int32)
    search[0, 9] = 1
    delta, cov, on = accumulate(device, MOTION_MODELS[model], controls, moving, reloc_left, search)
    for r, (d, c) in enumerate(reference(model, controls, moving, reloc_left)):
        np.testing.assert_allclose(delta[r, :2], d[:2], atol=1e-5)
        assert abs(ref.angle_diff(delta[r, 2], d[2])) < 1e-5
        np.testing.assert_allclose(cov[r], c, rtol=1e-4, atol=1e-4 * np.abs(c).max())
        assert np.all(np.linalg.eigvalsh(c) > 0)
    expected = np.ones((runs, entries), np.int32)
    expected[:, 0] = 0
    expected[reloc_left != 0] = 0
    expected[search != 0] = 0
    np.testing.assert_array_equal(on, expected)


@pytest.mark.parametrize("model", ["odometry", "velocity"])
def test_covariance_matches_the_motion_kernels_draws(model):
    """8000 particles moved by the motion kernel over 10 entries (0.8 m/s, turning 0.3 rad/s, 0.1 s
    each) from an anchor turned 0.7 rad: each axis's sample standard deviation of the final poses
    is within 6 % of the prior's (world frame), the sample mean within 4 standard errors of
    ``anchor ⊕ delta``, and the fraction with squared Mahalanobis distance <= 9 within 0.015 of
    the chi-square (3 dof) probability 0.9707 (first order: the noise is small)."""
    device = "cpu"
    n, entries = 8000, 10
    anchor = np.array([1.0, -2.0, 0.7])
    controls = np.tile([0.1, 0.8, 0.3], (entries, 1))
    moving = np.ones((1, entries), np.int32)
    zeros = np.zeros((1, entries), np.int32)
    delta, cov, _ = accumulate(device, MOTION_MODELS[model], controls, moving, zeros, zeros)
    particles = wp.array(np.tile(anchor.astype(np.float32), (1, n, 1)), dtype=wp.vec3, device=device)
    control = wp.array(controls.astype(np.float32), dtype=wp.float32, device=device)
    schedule = i32(np.arange(entries)[None], device)
    nan = wp.array(np.full(entries, np.nan, np.float32), dtype=wp.float32, device=device)
    for e in range(entries):
        launch_motion(particles, i32([n], device), i32([1], device), i32([0], device), i32([9], device), schedule,
                      i32([e], device), control, nan, wp.array(np.full(1, np.nan, np.float32), dtype=wp.float32,
                                                               device=device),
                      reloc_noise_scale=1.0, compass_error=0.0, model=MOTION_MODELS[model], device=device, **NOISE)
    poses = particles.numpy()[0].astype(np.float64)
    mean = ref.compose(anchor, delta[0])
    info = ref.prior_information(anchor, cov[0], 0.0, 0.0)
    world = np.linalg.inv(info)
    err = np.stack([poses[:, 0] - mean[0], poses[:, 1] - mean[1], ref.angle_diff(poses[:, 2], mean[2])], -1)
    np.testing.assert_allclose(err.std(0), np.sqrt(np.diag(world)), rtol=0.06)
    assert np.all(np.abs(err.mean(0)) < 4 * np.sqrt(np.diag(world) / n))
    d2 = np.einsum("ni,ij,nj->n", err, info, err)
    assert abs(np.mean(d2 <= 9.0) - 0.9707) < 0.015


def test_anchor_follows_processed_runs_only(device):
    """After a processed entry the active particles' poses become their anchors and the run's delta
    and covariance restart at 0; a run that did not process, and slots beyond ``n_active``, keep theirs."""
    rng = np.random.default_rng(2)
    poses = rng.normal(size=(2, 4, 3)).astype(np.float32)
    old = rng.normal(size=(2, 4, 3)).astype(np.float32)
    anchor = wp.array(old, dtype=wp.vec3, device=device)
    delta = wp.array(np.ones((2, 3), np.float32), dtype=wp.vec3, device=device)
    cov = wp.array(np.tile(np.eye(3, dtype=np.float32), (2, 1, 1)), dtype=wp.mat33, device=device)
    launch_prior_anchor(i32([1, 0], device), wp.array(poses, dtype=wp.vec3, device=device), i32([3, 4], device),
                        anchor, delta, cov, device=device)
    a = anchor.numpy()
    np.testing.assert_array_equal(a[0, :3], poses[0, :3])
    np.testing.assert_array_equal(a[0, 3], old[0, 3])
    np.testing.assert_array_equal(a[1], old[1])
    np.testing.assert_array_equal(delta.numpy(), [[0, 0, 0], [1, 1, 1]])
    np.testing.assert_array_equal(cov.numpy()[0], np.zeros((3, 3)))
    np.testing.assert_array_equal(cov.numpy()[1], np.eye(3))


def test_a_robot_that_stood_still_has_a_point_prior_until_floored():
    """No motion: delta and covariance stay 0 (GMapping draws no noise for no motion); the floor of
    one finest climb step per axis keeps the information finite (the matcher cannot resolve less)."""
    delta, cov, _ = accumulate("cpu", MOTION_MODELS["odometry"], np.tile([0.1, 0.0, 0.0], (4, 1)),
                               np.ones((1, 4), np.int32), np.zeros((1, 4), np.int32), np.zeros((1, 4), np.int32))
    assert np.all(delta == 0) and np.all(cov == 0)
    info = ref.prior_information(np.zeros(3), cov[0], 0.05 / 32, 0.05 / 32)
    assert np.all(np.isfinite(info)) and math.isclose(info[0, 0], (32 / 0.05) ** 2)
