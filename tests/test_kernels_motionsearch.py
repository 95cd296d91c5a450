"""kernels/motionsearch.py: the learned motion window search against NumPy references, on every device."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

import scanmatch_refs as ref
from magslam_warp.kernels.gapsearch import gap_search_params, half_steps
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.motionsearch import MAX_TURN, launch_motion_noise, launch_motion_search
from magslam_warp.kernels.scanmatch import scan_match_params
from test_kernels_scanmatch import CELL, H, ORIGIN, RANGE_MAX, W, room_map, room_scan

PRM = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
LINEAR, ANGULAR = 0.1, 0.05
K, TRIGGER, MARGIN, MAX_SHIFT = 3.0, 0.3, 1.25, 2.0


def i32(a, device):
    return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)


def reference_window(cov, noise, delta, prm=PRM):
    """The window half-widths (shift [m], turn [rad]) the module docstring states: k sigma of the
    larger of the propagated covariance and the learned model for the move ``delta``."""
    floor_lin, floor_ang = prm.linear_step ** 2, prm.angular_step ** 2
    d2, r2 = delta[0] ** 2 + delta[1] ** 2, ref.wrap_angle(delta[2]) ** 2
    block = np.asarray(cov, float)[:2, :2] + np.eye(2) * floor_lin
    lin = max(np.linalg.eigvalsh(block).max(), noise[0] * r2 + noise[1] * d2 + floor_lin)
    ang = max(cov[2][2], noise[2] * r2 + noise[3] * d2) + floor_ang
    return min(K * math.sqrt(lin), MAX_SHIFT), min(K * math.sqrt(ang), MAX_TURN)


def run_motion_search(device, lo, particles, anchor, delta, cov, noise, prior_on, scan, angles, matching=None):
    """One launch_motion_search over runs that share map ``lo``; returns the moved particles and the state."""
    particles = np.asarray(particles, np.float32)
    runs, count = particles.shape[:2]
    scores = np.array([[ref.terms(lo, ORIGIN, CELL, PRM, scan, angles, q.astype(np.float64))[0] for q in row]
                       for row in particles], np.float32)
    z = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
    gp = gap_search_params(linear_step=LINEAR, angular_step=ANGULAR, max_shift=MAX_SHIFT, max_distance=MAX_SHIFT,
                           max_turn=MAX_TURN)
    parts = wp.array(particles, dtype=wp.vec3, device=device)
    out = {name: z(runs, dtype) for name, dtype in (("search", wp.int32), ("center", wp.vec3), ("climbed", wp.vec3),
                                                     ("row", wp.int32), ("near", wp.vec3), ("window", wp.vec2),
                                                     ("found", wp.vec3), ("moved", wp.int32), ("moves", wp.int32))}
    maps = wp.array(np.stack([lo] * runs).reshape(runs, -1).astype(np.float32), dtype=wp.float32, device=device)
    launch_motion_search(i32(np.ones(runs) if matching is None else matching, device), i32(prior_on, device),
                         i32(np.zeros(runs), device), i32(np.full(runs, count), device),
                         wp.array(scores, dtype=wp.float32, device=device), parts, i32(np.zeros((runs, count)), device),
                         maps, i32(np.zeros((runs, 1)), device), i32([0], device),
                         wp.array(np.stack([scan]), dtype=wp.float32, device=device),
                         wp.array(angles, dtype=wp.float32, device=device),
                         wp.array(np.asarray(anchor, np.float32), dtype=wp.vec3, device=device),
                         wp.array(np.asarray(delta, np.float32), dtype=wp.vec3, device=device),
                         wp.array(np.asarray(cov, np.float32), dtype=wp.mat33, device=device),
                         wp.array(np.asarray(noise, np.float32), dtype=wp.vec4, device=device),
                         out["search"], out["center"], out["climbed"], out["row"], out["near"], out["window"],
                         z((runs, gp.yaw_slots, gp.row_slots), wp.float32),
                         z((runs, gp.yaw_slots, gp.row_slots), wp.vec3),
                         out["found"], out["moved"], out["moves"],
                         i32(np.tile([[0, 0, W - 1, H - 1]], (runs, 1)), device),
                         grid=grid_geometry(W, H, ORIGIN[0], ORIGIN[1], CELL), params=scan_match_params(**PRM.kwargs()),
                         search_params=gp, k=K, trigger=TRIGGER, margin=MARGIN, max_shift=MAX_SHIFT, maps_per_run=1,
                         device=device)
    return parts.numpy().astype(np.float64), {k: v.numpy() for k, v in out.items()}, scores


def test_a_misfit_scan_moves_the_cloud_onto_the_truth_inside_the_learned_window(device):
    """A room scan from a known pose; every particle of each run climbed to a pose 0.45 m and 12 deg
    off it (beyond any climb's basin: the scan misfits), its prediction (anchor ⊕ delta) 0.3 m off.
    Run 0: the covariance (0.1 m, 0.08 rad) and a learned model wider than it (translation 0.3 m/m,
    heading 0.25 rad/rad): the window is the reference's k sigma of the wider, centred on the
    prediction, its best pose within half a grid step of the truth, and every particle moves by the
    rigid correction that takes the best-scoring particle there (flag 2, one move). Run 1: the same
    with the prior off (entry 0, a gap, relocalising): nothing searched, nothing moved. Run 2: the
    particles sit on the truth (the scan fits): no search. Run 3: a third of those sigmas with a
    learned model narrower than them stops short of the truth: whatever it finds lies inside the
    window."""
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    rng = np.random.default_rng(3)
    climbed = truth + np.array([0.45, -0.1, 0.2])
    cloud = climbed + np.concatenate([rng.normal(0, 0.04, (4, 2)), rng.normal(0, 0.02, (4, 1))], 1)
    cloud[1] = climbed
    anchor = np.tile(truth + np.array([-1.0, 0.1, 0.05]), (4, 4, 1))
    # the prediction anchor ⊕ delta: 0.3 m and 0.1 rad off the truth
    prediction = truth + np.array([0.3, 0.05, 0.1])
    a = anchor[0, 0]
    c, s = math.cos(a[2]), math.sin(a[2])
    d = prediction[:2] - a[:2]
    delta = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], ref.wrap_angle(prediction[2] - a[2])])
    cov = np.diag([0.1 ** 2, 0.05 ** 2, 0.08 ** 2]).astype(float)
    cov[0, 1] = cov[1, 0] = 0.002
    wide, narrow = [0.01, 0.09, 0.0625, 0.01], [0.0, 0.0001, 0.0, 0.0001]
    noise = np.array([wide, wide, wide, narrow])
    particles = np.stack([cloud, cloud, np.tile(truth, (4, 1)), cloud])
    covs = np.stack([cov, cov, cov, cov / 9.0])
    parts, out, scores = run_motion_search(device, lo, particles, anchor, np.tile(delta, (4, 1)), covs,
                                           noise, [1, 0, 1, 1], scan, angles)
    used = len(ref.used_beams(scan, PRM))
    assert 1 - scores[0].max() / used > TRIGGER and 1 - scores[2].max() / used <= TRIGGER
    np.testing.assert_array_equal(out["search"], [2, 0, 0, out["search"][3]])
    np.testing.assert_array_equal(out["moved"][:3], [1, 0, 0])
    np.testing.assert_array_equal(out["moves"][:3], [1, 0, 0])
    want = reference_window(cov, noise[0], delta)
    assert want[0] > reference_window(cov, narrow, delta)[0] and want[1] > reference_window(cov, narrow, delta)[1]
    np.testing.assert_allclose(out["window"][0], want, rtol=1e-5)
    np.testing.assert_allclose(out["center"][0, :2], prediction[:2], atol=1e-5)
    assert abs(ref.angle_diff(out["center"][0, 2], prediction[2])) < 1e-5
    found = out["found"][0].astype(np.float64)
    assert np.abs(found[:2] - truth[:2]).max() <= LINEAR / 2 + 1e-5
    assert abs(ref.angle_diff(found[2], truth[2])) <= ANGULAR / 2 + 1e-5
    c32 = cloud.astype(np.float32).astype(np.float64)
    b = int(np.argmax(scores[0]))                  # the best-scoring climbed particle lands on the best pose
    np.testing.assert_allclose(out["climbed"][0], c32[b], atol=1e-6)
    turn = ref.angle_diff(found[2], c32[b, 2])
    np.testing.assert_allclose(parts[0, b, :2], found[:2], atol=1e-5)
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    np.testing.assert_allclose(parts[0, :, :2] - parts[0, b, :2], (c32[:, :2] - c32[b, :2]) @ rot.T, atol=1e-5)
    np.testing.assert_allclose(ref.angle_diff(parts[0, :, 2], c32[:, 2] + turn), 0.0, atol=1e-5)
    np.testing.assert_array_equal(parts[1], c32)
    np.testing.assert_array_equal(parts[2], particles[2].astype(np.float32))
    small = reference_window(covs[3], noise[3], delta)
    assert small[0] < np.abs(prediction[:2] - truth[:2]).max() or small[1] < abs(prediction[2] - truth[2])
    np.testing.assert_allclose(out["window"][3], small, rtol=1e-5)
    f3 = out["found"][3].astype(np.float64)
    reach = LINEAR * half_steps(small[0], LINEAR, MAX_SHIFT) + 1e-5
    assert np.abs(f3[:2] - prediction[:2]).max() <= reach
    assert abs(ref.angle_diff(f3[2], prediction[2])) <= ANGULAR * half_steps(small[1], ANGULAR, MAX_TURN) + 1e-5


SRR, SRT, STR, STT = 0.1, 0.2, 0.1, 0.2


def solve_pair(S, t):
    """The kernel's non-negative least squares of the 2 x 2 normal equations."""
    if np.linalg.det(S) > 0:
        a, b = np.linalg.solve(S, t)
        if a >= 0 and b >= 0:
            return np.array([a, b])
    a_only, b_only = max(t[0], 0) / max(S[0, 0], 1e-30), max(t[1], 0) / max(S[1, 1], 1e-30)
    return np.array([a_only, 0.0]) if t[0] * a_only >= t[1] * b_only else np.array([0.0, b_only])


def reference_noise(steps, prior_count, prm=PRM, ridge=1e-6):
    """The learned variance model after ``steps`` (each: flag, best pose, anchor, delta of one run):
    least squares of the squared errors (translation: x and y pooled; heading) on (rotation^2,
    translation^2), with ``prior_count`` observations at the run's own moves of GMapping's variances
    and a vanishing ridge to them."""
    X, E_t, E_h = [], [], []
    coef = np.zeros(4)
    for on, pose, anchor, delta in steps:
        if not on:
            continue
        mean = ref.compose(anchor, delta)
        mean = mean + np.array([prm.laser_offset * math.cos(mean[2]), prm.laser_offset * math.sin(mean[2]), 0.0])
        c, s = math.cos(anchor[2]), math.sin(anchor[2])
        e = pose[:2] - mean[:2]
        local = np.array([c * e[0] + s * e[1], -s * e[0] + c * e[1]])
        X.append([ref.wrap_angle(delta[2]) ** 2, delta[0] ** 2 + delta[1] ** 2])
        E_t.append(0.5 * local @ local)
        E_h.append(ref.wrap_angle(pose[2] - mean[2]) ** 2)
        x = np.array(X)
        S = x.T @ x
        rho = prior_count / len(X)
        lin0, ang0 = np.array([STR ** 2, SRR ** 2]), np.array([STT ** 2, SRT ** 2])
        Sp = (1 + rho) * S + ridge * np.eye(2)
        coef = np.concatenate([solve_pair(Sp, x.T @ np.array(E_t) + rho * S @ lin0 + ridge * lin0),
                               solve_pair(Sp, x.T @ np.array(E_h) + rho * S @ ang0 + ridge * ang0)])
    return coef, len(X)


def test_the_learned_model_follows_the_reference_and_skips_what_is_no_odometry_error(device):
    """Five runs, four updates each (the best-scoring particle's pose against its prediction): the
    learned variance coefficients match the NumPy least squares with its prior; a run not matching,
    with the prior off (entry 0, a gap, relocalising) or relocalising learns nothing at that entry;
    a run whose errors are three times GMapping's sigmas learns coefficients above GMapping's, one
    whose particles sit on their predictions learns coefficients below them."""
    rng = np.random.default_rng(11)
    runs, count, prior_count = 5, 4, 2.0
    z = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
    noise, moments, seen = z(runs, wp.vec4), z((runs, 7), wp.float32), z(runs, wp.int32)
    history = [[] for _ in range(runs)]
    for update in range(4):
        anchor = np.concatenate([rng.uniform(-2, 2, (runs, count, 2)), rng.uniform(-3, 3, (runs, count, 1))], 2)
        delta = np.concatenate([rng.uniform(-1, 1, (runs, 2)), rng.uniform(-0.8, 0.8, (runs, 1))], 1)
        scores = rng.uniform(10, 50, (runs, count))
        poses = np.zeros((runs, count, 3))
        for r in range(runs):
            d, a = math.hypot(*delta[r, :2]), abs(delta[r, 2])
            sig = 3.0 * np.array([SRR * d + STR * a, SRR * d + STR * a, STT * a + SRT * d])
            for p in range(count):
                poses[r, p] = ref.compose(anchor[r, p], delta[r]) + rng.normal(0, sig)
        poses[4] = [ref.compose(anchor[4, p], delta[4]) for p in range(count)]       # on its prediction
        matching = np.array([1, 0, 1, 1, 1])
        prior_on = np.array([1, 1, 0, 1, 1])
        reloc = np.array([0, 0, 0, update % 2, 0])
        launch_motion_noise(i32(matching, device), i32(prior_on, device), i32(reloc, device),
                            i32(np.full(runs, count), device), wp.array(scores.astype(np.float32), device=device),
                            wp.array(poses.astype(np.float32), dtype=wp.vec3, device=device),
                            wp.array(anchor.astype(np.float32), dtype=wp.vec3, device=device),
                            wp.array(delta.astype(np.float32), dtype=wp.vec3, device=device), moments, noise, seen,
                            params=scan_match_params(**PRM.kwargs()), prior_count=prior_count, srr=SRR, srt=SRT,
                            str_=STR, stt=STT, device=device)
        f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
        for r in range(runs):
            b = int(np.argmax(scores[r]))
            on = matching[r] == 1 and prior_on[r] == 1 and reloc[r] == 0
            history[r].append((on, f32(poses[r, b]), f32(anchor[r, b]), f32(delta[r])))
    for r in range(runs):
        coef, n = reference_noise(history[r], prior_count)
        np.testing.assert_allclose(noise.numpy()[r], coef, rtol=2e-3, atol=1e-7)
        assert seen.numpy()[r] == n
    np.testing.assert_array_equal(seen.numpy(), [4, 0, 0, 2, 4])
    np.testing.assert_array_equal(noise.numpy()[1], [0.0, 0.0, 0.0, 0.0])
    gmapping = np.array([STR ** 2, SRR ** 2, STT ** 2, SRT ** 2])
    assert noise.numpy()[0].sum() > gmapping.sum() and noise.numpy()[4].sum() < gmapping.sum()
