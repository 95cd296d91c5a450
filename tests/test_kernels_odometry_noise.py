"""kernels/odometry_noise.py: the heading noise learned from the matches, against NumPy; and the
learned scale as the motion kernel draws it."""

from __future__ import annotations

import numpy as np
import warp as wp

import scanmatch_refs as ref
from magslam_warp.kernels.motion import MOTION_MODELS, launch_motion
from magslam_warp.kernels.odometry_noise import launch_odometry_noise_update

NOISE = dict(speed_error=0.05, speed_error_ratio=0.1, turn_rate_error=0.02, turn_rate_error_ratio=0.2,
             srr=0.1, srt=0.2, str_=0.1, stt=0.2)


def i32(a, device):
    return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)


def f32(a, device):
    return wp.array(np.asarray(a, np.float32), dtype=wp.float32, device=device)


def vec3(a, device):
    return wp.array(np.asarray(a, np.float32), dtype=wp.vec3, device=device)


def reference_update(flags, n_active, logw, particles, anchor, delta, cov, scale, error, count, prior_count):
    """The update in NumPy (float64): per run, where every flag allows, the highest-weight particle's
    heading error against anchor ⊕ delta over the prior's variance (GMapping's coefficients)."""
    scale, error, count = scale.astype(np.float64), error.astype(np.float64), count.copy()
    process, laser_on, prior_on, search, loop, reloc_left = flags
    for r in range(len(scale)):
        n = n_active[r]
        if not (process[r] and laser_on[r] and prior_on[r] and search[r] == 0 and loop[r] != 2 and reloc_left[r] == 0
                and n > 0):
            continue
        b = int(np.argmax(logw[r, :n]))
        variance = cov[r, 2, 2]
        if not variance > 0:
            continue
        mean = ref.compose(anchor[r, b].astype(np.float64), delta[r].astype(np.float64))
        e = ref.angle_diff(particles[r, b, 2], mean[2])
        error[r] += e * e / variance
        count[r] += 1
        scale[r] = np.sqrt((prior_count + error[r]) / (prior_count + count[r]))
    return scale, error, count


def test_update_equals_the_reference(device):
    """Eleven runs, three updates each: runs whose flags forbid (no processed scan, laser off, bound
    off, a gap search, relocalising, no particle, a zero variance, a loop closure's move) keep scale, sum and count
    bit for bit; the rest match the NumPy update (the highest weight picks the particle, not slot 0)
    within 1e-5 relative, and the scale leaves 1."""
    rng = np.random.default_rng(11)
    runs, slots, prior_count = 11, 6, 10.0
    process = np.array([1, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1])
    laser_on = np.array([1, 1, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    prior_on = np.array([1, 1, 1, 0, 1, 1, 1, 1, 1, 1, 1])
    search = np.array([0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0])
    loop = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 2, 1])      # 2: a closure moved the cloud; 1: searched only
    reloc_left = np.array([0, 0, 0, 0, 0, 3, 0, 0, 0, 0, 0])
    n_active = np.array([6, 6, 6, 6, 6, 6, 0, 4, 6, 6, 6])
    flags = (process, laser_on, prior_on, search, loop, reloc_left)
    scale = np.ones(runs, np.float32)
    error = np.zeros(runs, np.float32)
    count = np.zeros(runs, np.int32)
    s_w, e_w, c_w = f32(scale, device), f32(error, device), i32(count, device)
    for _ in range(3):
        logw = rng.normal(size=(runs, slots)).astype(np.float32)
        logw[7, 0] = 50.0 if _ == 0 else logw[7, 0]
        logw[7, 5] = 99.0                                  # beyond n_active: never picked
        anchor = rng.normal(size=(runs, slots, 3)).astype(np.float32)
        delta = np.column_stack([rng.uniform(0.3, 1.0, runs), rng.normal(0, 0.05, runs),
                                 rng.normal(0, 0.3, runs)]).astype(np.float32)
        cov = np.zeros((runs, 3, 3), np.float32)
        cov[:, 2, 2] = rng.uniform(0.002, 0.05, runs)
        cov[:, 0, 0] = cov[:, 1, 1] = 0.01
        cov[8, 2, 2] = 0.0                                 # a robot that did not turn or move
        mean = np.stack([ref.compose(anchor[r, p].astype(np.float64), delta[r].astype(np.float64))
                         for r in range(runs) for p in range(slots)]).reshape(runs, slots, 3)
        particles = (mean + rng.normal(0, 0.05, size=(runs, slots, 3))).astype(np.float32)
        particles[..., 2] = ref.angle_diff(particles[..., 2], 0.0)
        launch_odometry_noise_update(i32(process, device), i32(laser_on, device), i32(prior_on, device),
                                     i32(search, device), i32(loop, device), i32(reloc_left, device),
                                     i32(n_active, device), wp.array(logw, dtype=wp.float32, device=device),
                                     vec3(particles, device), vec3(anchor, device), vec3(delta, device),
                                     wp.array(cov, dtype=wp.mat33, device=device), s_w, e_w, c_w,
                                     prior_count=prior_count, device=device)
        scale, error, count = reference_update(flags, n_active, logw, particles, anchor, delta, cov, scale, error,
                                               count, prior_count)
        scale, error = scale.astype(np.float32), error.astype(np.float32)
        np.testing.assert_allclose(s_w.numpy(), scale, rtol=1e-5)
        np.testing.assert_allclose(e_w.numpy(), error, rtol=1e-5)
        np.testing.assert_array_equal(c_w.numpy(), count)
    learned = np.array([0, 7, 10])
    frozen = np.array([1, 2, 3, 4, 5, 6, 8, 9])
    np.testing.assert_array_equal(c_w.numpy()[learned], 3)
    assert np.all(np.abs(s_w.numpy()[learned] - 1.0) > 0.01)
    np.testing.assert_array_equal(s_w.numpy()[frozen], 1.0)
    np.testing.assert_array_equal(e_w.numpy()[frozen], 0.0)
    np.testing.assert_array_equal(c_w.numpy()[frozen], 0)


def test_scale_converges_to_the_true_noise():
    """Matches whose heading errors are Gaussian with 0.25 of the model's sigma (3000 scans, prior
    worth 10): the learned scale is within 4 % of the posterior's expectation
    sqrt((10 + 3000 * 0.25^2) / 3010) (the estimate's relative standard error is about 1.3 %, so 3
    of them); errors at the model's own sigma keep it within 4 % of 1."""
    device = "cpu"
    rng = np.random.default_rng(3)
    for truth in (0.25, 1.0):
        one = i32([1], device)
        zero = i32([0], device)
        scale, error, count = f32([1.0], device), f32([0.0], device), i32([0], device)
        logw = wp.array(np.zeros((1, 1), np.float32), dtype=wp.float32, device=device)
        anchor = vec3(np.zeros((1, 1, 3)), device)
        delta = vec3([[0.5, 0.0, 0.0]], device)
        base = 0.2 * 0.5                          # srt * |d|: the model's heading sigma at scale 1
        cov = wp.array(np.diag([1e-4, 1e-4, base ** 2]).astype(np.float32)[None], dtype=wp.mat33, device=device)
        for _ in range(3000):
            pose = vec3([[[0.5, 0.0, rng.normal(0.0, truth * base)]]], device)
            launch_odometry_noise_update(one, one, one, zero, zero, zero, one, logw, pose, anchor, delta, cov,
                                         scale, error, count,
                                         prior_count=10.0, device=device)
        expected = np.sqrt((10.0 + 3000 * truth ** 2) / 3010.0)
        assert abs(float(scale.numpy()[0]) / expected - 1.0) < 0.04


def draw(device, heading_scale, reloc, n=6000):
    """``n`` particles moved once by the odometry model (0.1 s at 1 m/s, turning 2 rad/s) from the origin;
    returns the headings' standard deviation per run."""
    runs = len(heading_scale)
    particles = wp.zeros((runs, n), dtype=wp.vec3, device=device)
    control = wp.array(np.array([[0.1, 1.0, 2.0]], np.float32), dtype=wp.float32, device=device)
    nan = wp.array(np.full(1, np.nan, np.float32), dtype=wp.float32, device=device)
    launch_motion(particles, i32([n] * runs, device), i32([1] * runs, device), i32(reloc, device),
                  i32([4] * runs, device), i32(np.zeros((runs, 1)), device), i32([0], device), control, nan,
                  wp.array(np.full(runs, np.nan, np.float32), dtype=wp.float32, device=device),
                  reloc_noise_scale=2.0, compass_error=0.0, model=MOTION_MODELS["odometry"],
                  heading_scale=f32(heading_scale, device), device=device, **NOISE)
    return particles.numpy()[..., 2].astype(np.float64).std(1)


def test_the_motion_kernel_applies_the_scale(device):
    """The motion kernel draws the heading with ``scale * (stt |dyaw| + srt |d|)``: with scales 1,
    0.25 and 0 the headings' spread is 1, 0.25 and 0 times the model's (within 5 %; each run draws
    the same numbers), the same x spread; a relocalising run ignores its scale (GMapping's noise
    times ``reloc_noise_scale``)."""
    inc = ref.arc(1.0, 2.0, 0.1)
    sigma = NOISE["stt"] * abs(inc[2]) + NOISE["srt"] * np.hypot(inc[0], inc[1])
    spread = draw(device, [1.0, 0.25, 0.0, 0.25], [0, 0, 0, 1])
    np.testing.assert_allclose(spread[:2], [sigma, 0.25 * sigma], rtol=0.05)
    assert spread[2] < 1e-6
    np.testing.assert_allclose(spread[3], 2.0 * sigma, rtol=0.05)
