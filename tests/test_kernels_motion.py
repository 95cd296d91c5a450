"""kernels/motion.py: the paper's uniform speed / turn-rate errors integrated as an exact arc."""

from __future__ import annotations

import numpy as np
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.motion import launch_motion
from magslam_warp.recording import integrate_arc

NOISE = dict(speed_error=0.03, speed_error_ratio=0.1, turn_rate_error=0.05, turn_rate_error_ratio=0.1)


def move(poses, control, *, seeds, entry=0, n_active=None, moving=None, relocalizing=None, compass=np.nan,
         compass_offset=None, reloc_noise_scale=1.5, compass_error=0.0, device="cpu", **noise):
    """One motion launch over poses (runs, n, 3) with one control row (dt, v, w) at schedule entry ``entry``."""
    runs, n = poses.shape[:2]
    noise = {**NOISE, **noise}

    def i32(values):
        return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=device)

    schedule = np.zeros((runs, entry + 1), np.int32)
    particles = wp.array(poses.astype(np.float32), dtype=wp.vec3, device=device)
    launch_motion(particles, i32(np.full(runs, n) if n_active is None else n_active),
                  i32(np.ones(runs) if moving is None else moving),
                  i32(np.zeros(runs) if relocalizing is None else relocalizing), i32(seeds), i32(schedule),
                  i32([entry]), wp.array(np.asarray([control], np.float32), dtype=wp.float32, device=device),
                  wp.array(np.asarray([compass], np.float32), dtype=wp.float32, device=device),
                  wp.array(np.full(runs, np.nan, np.float32) if compass_offset is None
                           else np.asarray(compass_offset, np.float32), dtype=wp.float32, device=device),
                  reloc_noise_scale=reloc_noise_scale, compass_error=compass_error, device=device, **noise)
    return particles.numpy().astype(np.float64)


def yaw_close(a, b, atol):
    return np.all(np.abs(ref.wrap_angle(np.asarray(a) - np.asarray(b))) < atol)


def test_motion_matches_the_numpy_reference_for_the_same_uniforms(device):
    rng = np.random.default_rng(0)
    poses = np.stack([rng.uniform(-5, 5, (2, 96)), rng.uniform(-5, 5, (2, 96)),
                      rng.uniform(-np.pi, np.pi, (2, 96))], -1)
    control = (0.2, 0.6, -0.4)
    got = move(poses, control, seeds=[3, 99], entry=7, device=device)
    for run, seed in enumerate((3, 99)):
        want = ref.motion(poses[run], control, seed, 7, **NOISE)
        np.testing.assert_allclose(got[run, :, :2], want[:, :2], atol=2e-5)
        assert yaw_close(got[run, :, 2], want[:, 2], 2e-5)


def test_zero_noise_is_the_exact_arc_of_integrate_arc():
    rng = np.random.default_rng(1)
    poses = np.stack([rng.uniform(-3, 3, 40), rng.uniform(-3, 3, 40), rng.uniform(-np.pi, np.pi, 40)], -1)[None]
    zero = dict(speed_error=0.0, speed_error_ratio=0.0, turn_rate_error=0.0, turn_rate_error_ratio=0.0)
    for control in ((0.1, 0.5, 0.0), (0.25, 1.2, 0.8), (0.2, -0.3, -1.5), (0.2, 0.7, 5e-7)):
        got = move(poses, control, seeds=[0], **zero)[0]
        want = np.array([integrate_arc(*p, control[1], control[2], control[0]) for p in poses[0]])
        np.testing.assert_allclose(got[:, :2], want[:, :2], atol=1e-5, err_msg=str(control))
        assert yaw_close(got[:, 2], want[:, 2], 1e-5), control
        assert np.all((got[:, 2] >= -np.pi) & (got[:, 2] < np.pi))


def sampled_controls(before, after, dt):
    """(speed, turn rate) that carry each pose of ``before`` to ``after`` along an arc."""
    w = ref.wrap_angle(after[:, 2] - before[:, 2]) / dt
    chord = np.hypot(after[:, 0] - before[:, 0], after[:, 1] - before[:, 1])
    half = w * dt / 2
    v = chord * w / (2 * np.sin(half))
    return v, w


def test_sampled_speed_and_turn_rate_are_uniform_within_the_configured_ranges():
    """8192 particles from one pose: the speed and turn rate recovered from each end pose are
    U(v -+ e_v) and U(w -+ e_w): extremes within 1.5 % of the range ends, mean within 4 standard
    errors, variance within 6 %, KS at alpha = 1e-3; the mean end point matches the analytic arc
    averaged over the two uniform errors (quadrature) within 4 standard errors."""
    n, dt, v0, w0 = 8192, 0.2, 0.5, 0.3
    start = np.tile([1.0, -2.0, 0.4], (1, n, 1))
    for reloc, scale in ((0, 1.0), (1, 1.5)):
        end = move(start, (dt, v0, w0), seeds=[21], entry=3, relocalizing=[reloc], reloc_noise_scale=1.5)[0]
        v, w = sampled_controls(start[0], end, dt)
        for sample, centre, half in ((v, v0, scale * (0.03 + 0.1 * v0)), (w, w0, scale * (0.05 + 0.1 * w0))):
            width = 2 * half
            assert centre - half - 1e-3 <= sample.min() < centre - half + 0.015 * width
            assert centre + half - 0.015 * width < sample.max() <= centre + half + 1e-3
            assert abs(sample.mean() - centre) < 4 * half / np.sqrt(3 * n)
            assert abs(sample.var() / (half**2 / 3) - 1) < 0.06
            assert ref.ks_uniform(sample, centre - half, centre + half) < ref.ks_critical(n, 1e-3)
        # analytic mean end point: the arc averaged over v and w (v enters linearly, so E[v] = v0)
        half_w = scale * (0.05 + 0.1 * w0)
        grid_w = np.linspace(w0 - half_w, w0 + half_w, 4001)
        arcs = ref.arc(np.tile(start[0, :1], (grid_w.size, 1)), v0, grid_w, dt)
        mean_xy = np.trapezoid(arcs[:, :2], grid_w, axis=0) / (2 * half_w)
        se = end[:, :2].std(axis=0) / np.sqrt(n)
        assert np.all(np.abs(end[:, :2].mean(axis=0) - mean_xy) < 4 * se + 1e-6)


def test_compass_clamps_yaw_to_the_allowed_band_around_the_heading(device):
    """Heading 3.0 rad read by the compass, SLAM frame offset 0.2: target 2.8, band +-0.1 rad;
    particles on both sides of the +-pi seam are clamped onto the band edges, those inside are kept."""
    rng = np.random.default_rng(4)
    n = 64
    yaw = rng.uniform(-np.pi, np.pi, n)
    yaw[:4] = [2.8, 2.85, -3.1, 3.1]
    poses = np.stack([np.zeros(n), np.zeros(n), yaw], -1)[None]
    control = (0.1, 0.0, 0.0)
    zero = dict(speed_error=0.0, speed_error_ratio=0.0, turn_rate_error=0.0, turn_rate_error_ratio=0.0)
    got = move(poses, control, seeds=[1], compass=3.0, compass_offset=[0.2], compass_error=0.1, device=device,
               **zero)[0]
    want = ref.motion(poses[0], control, 1, 0, compass=2.8, compass_error=0.1, **zero)
    assert yaw_close(got[:, 2], want[:, 2], 2e-5)
    assert np.all(np.abs(ref.wrap_angle(got[:, 2] - 2.8)) <= 0.1 + 2e-5)
    np.testing.assert_allclose(got[:2, 2], [2.8, 2.85], atol=1e-6)   # inside the band: unchanged
    np.testing.assert_allclose(got[2:4, 2], [2.9, 2.9], atol=1e-5)   # across the seam: upper edge
    # no compass reading (NaN) or no offset for the run: no clamp
    free = move(poses, control, seeds=[1], compass=np.nan, compass_offset=[0.2], compass_error=0.1, **zero)[0]
    assert yaw_close(free[:, 2], yaw, 1e-6)
    free = move(poses, control, seeds=[1], compass=3.0, compass_offset=[np.nan], compass_error=0.1, **zero)[0]
    assert yaw_close(free[:, 2], yaw, 1e-6)


def test_only_active_particles_of_moving_runs_move():
    poses = np.zeros((3, 64, 3))
    got = move(poses, (0.2, 1.0, 0.0), seeds=[1, 2, 3], n_active=[64, 10, 64], moving=[1, 1, 0])
    assert np.all(got[0, :, 0] > 0.1)
    assert np.all(got[1, :10, 0] > 0.1) and np.all(got[1, 10:] == 0)
    assert np.all(got[2] == 0)
    # a run's draws depend on its own seed only, not on its position in the batch
    alone = move(poses[1:2], (0.2, 1.0, 0.0), seeds=[2], n_active=[10])
    assert np.array_equal(alone[0], got[1])


def test_shift_along_heading_moves_poses_to_the_laser_and_back(device):
    from magslam_warp.kernels.motion import launch_shift_along_heading
    poses = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, np.pi / 2], [-1.0, 3.0, -2.5]], np.float32)
    arr = wp.array(poses, dtype=wp.vec3, device=device)
    out = wp.zeros(3, dtype=wp.vec3, device=device)
    launch_shift_along_heading(arr, out, distance=0.25, device=device)
    want = poses.copy()
    want[:, 0] += 0.25 * np.cos(poses[:, 2])
    want[:, 1] += 0.25 * np.sin(poses[:, 2])
    np.testing.assert_allclose(out.numpy(), want, atol=1e-6)
    launch_shift_along_heading(out, out, distance=-0.25, device=device)
    np.testing.assert_allclose(out.numpy(), poses, atol=1e-6)
