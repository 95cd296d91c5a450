"""kernels/gapsearch.py: the odometry gap's correlative search against a NumPy reference, on every device."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

import scanmatch_refs as ref
from magslam_warp.kernels.gapsearch import gap_search_params, half_steps, launch_gap_search
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.scanmatch import scan_match_params
from test_kernels_scanmatch import CELL, H, ORIGIN, RANGE_MAX, W, room_map, room_scan

PRM = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
LINEAR, ANGULAR = 0.1, 0.05


def offsets(n: int) -> np.ndarray:
    """The kernel's centre-out order: 0, -1, 1, -2, 2, ... (2 n + 1 values)."""
    j = np.arange(2 * n + 1)
    return np.where(j % 2 == 1, -((j + 1) // 2), (j + 1) // 2)


def reference_search(log_odds, scan, angles, center, bound):
    """Every candidate in the kernel's order (yaw, then y, then x, each centre out): (best pose,
    best score, second-best score among candidates not next to the best)."""
    na = half_steps(bound[1], ANGULAR, math.pi)
    nx = half_steps(bound[0], LINEAR, 2.0)
    best, best_pose, scores = -1.0, None, []
    for a in offsets(na):
        for j in offsets(nx):
            for i in offsets(nx):
                cand = np.array([center[0] + i * LINEAR, center[1] + j * LINEAR, center[2] + a * ANGULAR])
                s = ref.terms(log_odds, ORIGIN, CELL, PRM, scan, angles, cand)[0]
                scores.append((s, cand))
                if s > best:
                    best, best_pose = s, cand
    far = [s for s, c in scores if np.abs(c[:2] - best_pose[:2]).max() > 1.5 * LINEAR
           or abs(c[2] - best_pose[2]) > 1.5 * ANGULAR]
    return best_pose, best, max(far)


def run_search(device, maps, particles, carry, map_index, search, scan, angles, bound, maps_per_run=1,
               bounded=True, known_box=None, scratch=None):
    """One launch_gap_search; ``scratch`` (a dict) receives the grid's per-thread scores and poses."""
    particles = np.asarray(particles, np.float32)
    runs, count = particles.shape[:2]
    i32 = lambda a: wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)  # noqa: E731
    gp = gap_search_params(linear_step=LINEAR, angular_step=ANGULAR, max_shift=2.0, max_distance=bound[0],
                           max_turn=bound[1], bounded=bounded)
    z = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
    parts = wp.array(particles, dtype=wp.vec3, device=device)
    found = z(runs, wp.vec3)
    grid_score, grid_pose = z((runs, gp.yaw_slots, gp.row_slots), wp.float32), z((runs, gp.yaw_slots, gp.row_slots),
                                                                                 wp.vec3)
    launch_gap_search(i32(search), i32(np.full(runs, count)), wp.array(np.asarray(carry, np.float32), device=device),
                      parts, i32(map_index),
                      wp.array(np.asarray(maps, np.float32).reshape(len(maps), -1), dtype=wp.float32, device=device),
                      wp.array(np.array([[0.0, 0.0], bound], np.float32), dtype=wp.vec2, device=device),
                      i32(np.ones((runs, 1))), i32([0]),
                      wp.array(np.stack([scan, scan]), dtype=wp.float32, device=device),
                      wp.array(angles, dtype=wp.float32, device=device), z(runs, wp.vec3), z(runs, wp.int32),
                      grid_score, grid_pose, found, grid=grid_geometry(W, H, ORIGIN[0], ORIGIN[1], CELL),
                      params=scan_match_params(**PRM.kwargs()), search_params=gp, maps_per_run=maps_per_run,
                      device=device, known_box=None if known_box is None else i32(known_box))
    if scratch is not None:
        scratch.update(score=grid_score.numpy(), pose=grid_pose.numpy())
    return parts.numpy().astype(np.float64), found.numpy().astype(np.float64)


def test_search_finds_the_reference_best_and_moves_the_cloud_rigidly(device):
    """A room scan cast from a known pose; the run's particles sit 57 deg and (0.3, -0.2) m off it
    (beyond any climb), the window is 0.4 m and 1.1 rad: the kernel's best pose is the reference's
    argmax over the same candidates (to float32, and the runner-up away from it scores clearly
    less, so float32 sums cannot swap them), within half a grid step of the truth; the centre is
    the particle with the largest carry; every particle moves by the same rigid correction (their
    distances to the centre and yaw offsets unchanged). A run that does not search is left as it is."""
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    rng = np.random.default_rng(5)
    center = truth + np.array([0.3, -0.2, -1.0])
    cloud = center + np.concatenate([rng.normal(0, 0.03, (5, 2)), rng.normal(0, 0.02, (5, 1))], 1)
    carry = np.array([[-2.0, -1.0, -0.1, -3.0, -0.5]] * 2)          # particle 2 is the centre
    cloud[2] = center
    bound = (0.4, 1.1)
    parts, found = run_search(device, [lo], np.stack([cloud, cloud]), carry, np.zeros((2, 5)), [1, 0], scan, angles,
                              bound)
    c32 = cloud[2].astype(np.float32).astype(np.float64)
    want, best, runner_up = reference_search(lo, scan, angles, c32, bound)
    assert best - runner_up > 1e-3 * best
    np.testing.assert_allclose(found[0, :2], want[:2], atol=1e-4)
    assert abs(ref.angle_diff(found[0, 2], want[2])) < 1e-4
    assert np.abs(found[0, :2] - truth[:2]).max() <= LINEAR / 2 + 1e-6
    assert abs(ref.angle_diff(found[0, 2], truth[2])) <= ANGULAR / 2 + 1e-6
    turn = found[0, 2] - c32[2]
    np.testing.assert_allclose(parts[0, 2], found[0], atol=1e-5)
    rel_before = cloud[:, :2] - cloud[2, :2]
    rel_after = parts[0, :, :2] - parts[0, 2, :2]
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    np.testing.assert_allclose(rel_after, rel_before @ rot.T, atol=1e-5)
    np.testing.assert_allclose(ref.angle_diff(parts[0, :, 2] - cloud[:, 2], turn), 0.0, atol=1e-5)
    np.testing.assert_array_equal(parts[1], cloud.astype(np.float32))


def test_the_window_follows_the_bound_and_the_centres_map(device):
    """With a window too small to reach the truth (0.1 m, 0.1 rad) the best pose stays inside it;
    with a zero turn bound only x and y move; a particle naming an empty map as the centre's
    finds nothing better than the odometry (ties go to the centre: zero offset)."""
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    start = truth + np.array([0.3, -0.2, -1.0])
    for bound in ((0.1, 0.1), (0.25, 0.0)):
        _, found = run_search(device, [lo], np.broadcast_to(start, (1, 1, 3)), [[0.0]], [[0]], [1], scan, angles, bound)
        assert np.abs(found[0, :2] - start[:2]).max() <= LINEAR * half_steps(bound[0], LINEAR, 2.0) + 1e-5
        assert abs(ref.angle_diff(found[0, 2], start[2])) <= ANGULAR * half_steps(bound[1], ANGULAR, math.pi) + 1e-5
        if bound[1] == 0.0:
            assert abs(ref.angle_diff(found[0, 2], start[2])) < 1e-6
    empty = np.zeros((H, W), np.float32)
    parts, found = run_search(device, [lo, empty], np.broadcast_to(start, (1, 2, 3)), [[0.0, 1.0]], [[0, 1]], [1],
                              scan, angles, (0.5, 0.5), maps_per_run=2)
    np.testing.assert_allclose(found[0], start.astype(np.float32), atol=1e-6)
    np.testing.assert_allclose(parts[0], np.broadcast_to(start.astype(np.float32), (2, 3)), atol=1e-6)


def known_box_of(log_odds: np.ndarray) -> list[int]:
    """The known-cell box of a map (min_ix, min_iy, max_ix, max_iy): its non-zero cells; empty: (2^30, 2^30, -1, -1)."""
    iy, ix = np.nonzero(log_odds)
    if ix.size == 0:
        return [2**30, 2**30, -1, -1]
    return [int(ix.min()), int(iy.min()), int(ix.max()), int(iy.max())]


def test_the_bounded_search_moves_every_cloud_as_the_full_search_does_bit_for_bit(device):
    """Dropping the candidates that cannot be the best (their score so far plus their beams still to
    score below the centre's or the thread's best) and not scanning a map never written give the
    full search's window best: on 12 seeded scenes (room scans from random poses, centres 0.1-0.4 m
    and up to 0.5 rad off, the centre's map written or empty, two runs of different maps) the found
    poses and the moved clouds are bit for bit the same, and so are each run's best grid score and
    the thread holding it. The bound does drop work: some threads of the bounded search hold NO_SCORE
    where the full search holds a score (otherwise this test would not exercise it)."""
    lo = ref.log_odds_of(room_map())
    empty = np.zeros((H, W), np.float32)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    rng = np.random.default_rng(11)
    dropped = 0
    for scene in range(12):
        truth = np.array([rng.uniform(0.3, 2.5), rng.uniform(0.0, 1.7), rng.uniform(-math.pi, math.pi)])
        scan = room_scan(truth, angles)
        off = np.concatenate([rng.uniform(-0.4, 0.4, 2), rng.uniform(-0.5, 0.5, 1)])
        cloud = truth + off + np.concatenate([rng.normal(0, 0.03, (4, 2)), rng.normal(0, 0.02, (4, 1))], 1)
        maps = [lo, empty] if scene % 4 == 3 else [lo, lo * 0.5]
        bound = (float(rng.uniform(0.1, 0.4)), float(rng.uniform(0.0, 0.5)))
        carry = rng.normal(0, 1, (2, 4))
        args = (device, maps, np.stack([cloud, cloud[::-1]]), carry, [[0, 0, 1, 1], [1, 1, 0, 0]], [1, 1], scan, angles,
                bound)
        boxes = [known_box_of(m) for m in maps]
        full, bounded = {}, {}
        want = run_search(*args, maps_per_run=0, bounded=False, scratch=full)
        got = run_search(*args, maps_per_run=0, bounded=True, known_box=boxes, scratch=bounded)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        for r in range(2):
            best = np.unravel_index(np.argmax(full["score"][r]), full["score"][r].shape)
            assert np.argmax(bounded["score"][r]) == np.argmax(full["score"][r])
            assert bounded["score"][r][best] == full["score"][r][best]
            np.testing.assert_array_equal(bounded["pose"][r][best], full["pose"][r][best])
        dropped += int(((bounded["score"] == -1.0) & (full["score"] >= 0.0)).sum())
    assert dropped > 0


def test_a_map_never_written_scores_zero_everywhere_without_a_scan(device):
    """A centre whose map has an empty known box: the bounded search writes score 0 and each thread's
    first candidate for every slot of the window (what the full search finds, every beam missing)
    and NO_SCORE outside it; the found pose is the centre."""
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    empty = np.zeros((H, W), np.float32)
    start = truth + np.array([0.3, -0.2, -1.0])
    full, bounded = {}, {}
    args = (device, [empty], np.broadcast_to(start, (1, 1, 3)), [[0.0]], [[0]], [1], scan, angles, (0.3, 0.2))
    want = run_search(*args, bounded=False, scratch=full)
    got = run_search(*args, bounded=True, known_box=[known_box_of(empty)], scratch=bounded)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(bounded["score"], full["score"])
    np.testing.assert_array_equal(bounded["pose"], full["pose"])
    assert set(np.unique(full["score"])) <= {0.0, -1.0} and (full["score"] == 0.0).any()
