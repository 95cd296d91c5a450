"""kernels/scanmatch.py: GMapping's beam terms and hill climb against the NumPy reference, on every device."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

import scanmatch_refs as ref
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.scanmatch import (launch_match_table, launch_scan_likelihood, launch_scan_match,
                                            scan_match_params)

ORIGIN = (-1.2, -0.8)
CELL = 0.05
W, H = 100, 70
RANGE_MAX = 8.0


# a 4.6 m x 3.1 m room with two pillars and an alcove wall (so no nearby pose looks alike), its
# walls off the cell edges; the map marks the cells the walls pass through
SEGMENTS = (ref.box(-1.0123, -0.6177, 3.6061, 2.4933) + ref.box(0.3021, 0.2044, 0.6113, 0.5079)
            + ref.box(2.0037, 1.5121, 2.2188, 2.0167) + [((1.6042, -0.6177), (1.6042, 0.4031))])


def room_map() -> np.ndarray:
    return ref.rasterize(SEGMENTS, W, H, ORIGIN, CELL)


def room_scan(pose, angles) -> np.ndarray:
    return ref.segment_scan(SEGMENTS, pose, angles, RANGE_MAX)


def run_kernel(kernel: str, device, log_odds_rows, poses, map_index, scans, angles, prm: ref.Params, *,
               n_active=None, matching=None, schedule=None, entry=0, shape=(W, H), origin=ORIGIN, maps_per_run=0,
               reloc_left=None, climb_relocalizing=True, table=False, relocalizing_scores=True):
    """Launch one kernel; poses (R, P, 3), map_index (R, P), scans (steps, beams), log-odds (M, H, W);
    ``shape`` (width, height) and ``origin`` of the grid."""
    poses = np.asarray(poses, np.float32)
    runs, particles = poses.shape[:2]
    n_active = np.full(runs, particles) if n_active is None else n_active
    matching = np.ones(runs) if matching is None else matching
    schedule = np.zeros((runs, 1)) if schedule is None else schedule
    i32 = lambda a: wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)  # noqa: E731
    occ = wp.array(np.asarray(log_odds_rows, np.float32).reshape(len(log_odds_rows), -1), dtype=wp.float32,
                   device=device)
    args = [wp.array(poses, dtype=wp.vec3, device=device), i32(n_active), i32(matching), i32(map_index), occ,
            wp.array(np.asarray(scans, np.float32), dtype=wp.float32, device=device),
            wp.array(np.asarray(angles, np.float32), dtype=wp.float32, device=device), i32(schedule), i32([entry])]
    out = wp.zeros((runs, particles), dtype=wp.vec3, device=device)
    score = wp.zeros((runs, particles), dtype=wp.float32, device=device)
    like = wp.zeros_like(score)
    matched = wp.zeros((runs, particles), dtype=wp.int32, device=device)
    grid = grid_geometry(shape[0], shape[1], origin[0], origin[1], CELL)
    params = scan_match_params(**prm.kwargs())
    if kernel == "match":
        tab = None
        if table:   # every run's table of the map its particle 0 uses (maps_per_run 0: global rows)
            tab = wp.zeros((runs, shape[0] * shape[1], 4), dtype=wp.uint16, device=device)
            launch_match_table(i32(np.ones(runs)), i32(map_index), occ, wp.array(
                np.tile(np.int32([[0, 0, shape[0] - 1, shape[1] - 1]]), (len(log_odds_rows), 1)), dtype=wp.int32,
                device=device), tab, grid=grid, params=params, maps_per_run=maps_per_run, device=device)
        launch_scan_match(*args, out, score, like, matched, grid=grid, params=params, device=device,
                          maps_per_run=maps_per_run, climb_relocalizing=climb_relocalizing,
                          reloc_left=None if reloc_left is None else i32(reloc_left), table=tab,
                          relocalizing_scores=relocalizing_scores)
    else:
        launch_scan_likelihood(*args, score, like, matched, grid=grid, params=params, device=device,
                               maps_per_run=maps_per_run)
    return out.numpy().astype(np.float64), score.numpy(), like.numpy(), matched.numpy()


def random_log_odds(rng) -> np.ndarray:
    """A room with clutter; log-odds random in sign and size, unknown (0) patches included."""
    occ = room_map() | (rng.random((H, W)) < 0.05)
    lo = np.where(occ, rng.uniform(0.2, 3.0, (H, W)), rng.uniform(-3.0, -0.1, (H, W)))
    lo[rng.random((H, W)) < 0.1] = 0.0
    return lo.astype(np.float32)


def test_terms_equal_the_reference_on_random_poses(device):
    """200 random poses over two random maps, a scan with dropouts, short, long and no-return readings,
    window half-sizes 1 and 2, beam skip 0 and 2, occupied thresholds 0 and 0.7, with and without
    the facing test: score and log-likelihood within 1e-4 relative
    (float32 sums of <= 90 terms), matched counts equal, on every pose whose end points are not
    within 1e-4 cells of a cell edge (at least 95 % of them)."""
    rng = np.random.default_rng(3)
    maps = np.stack([random_log_odds(rng), random_log_odds(rng)])
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False).astype(np.float32)
    scan = rng.uniform(0.05, 6.0, 90).astype(np.float32)
    scan[[3, 40]] = np.nan
    scan[[7, 8]] = RANGE_MAX          # no returns
    scan[11] = 4.0                    # exactly the usable range: not scored
    scan[12] = 0.02                   # under range_min
    poses = np.stack([rng.uniform(ORIGIN[0], ORIGIN[0] + W * CELL, 200),
                      rng.uniform(ORIGIN[1], ORIGIN[1] + H * CELL, 200),
                      rng.uniform(-math.pi, math.pi, 200)], -1).reshape(2, 100, 3)
    map_index = np.stack([np.zeros(100), np.arange(100) % 2])
    for k, skip, threshold, facing in ((1, 0, 0.0, True), (2, 2, 0.7, True), (1, 1, 0.0, False)):
        prm = ref.Params(occupied_threshold=threshold, usable_range=4.0, range_min=0.1, range_max=RANGE_MAX,
                         kernel_size=k, beam_skip=skip, facing_test=facing)
        _, score, like, matched = run_kernel("likelihood", device, maps, poses, map_index, scan[None], angles, prm)
        kept = 0
        for r in range(2):
            for p in range(100):
                s, l, c, fragile = ref.terms(maps[int(map_index[r, p])], ORIGIN, CELL, prm, scan, angles, poses[r, p])
                if fragile:
                    continue
                kept += 1
                assert matched[r, p] == c
                np.testing.assert_allclose(score[r, p], s, rtol=1e-4, atol=1e-4)
                np.testing.assert_allclose(like[r, p], l, rtol=1e-4, atol=1e-3)
        assert kept >= 190
        assert matched.max() > 0


@pytest.mark.parametrize("climb", [{}, {"iterations": 2, "max_rounds": 4, "linear_step": 0.1, "angular_step": 0.02}])
def test_hill_climb_equals_the_reference(device, climb):
    """With GMapping's steps and halvings, and with other ones and a round cap that binds: of 24
    particles scattered 0.2 m / 6 deg around the pose a room scan was cast from, the kernel's
    refined pose equals the reference climb's to 1e-4 m and 1e-4 rad (float32 poses), its score
    and log-likelihood within 1e-5 relative (float32 sums of 61 terms), for every particle whose
    climb made no comparison closer than 1e-6 of the score and put no end point within 1e-4 cells
    of a cell edge (float32 could decide those the other way); at least 20 of the 24 agree."""
    rng = np.random.default_rng(11)
    occ = room_map()
    lo = ref.log_odds_of(occ)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.1, 0.9, 0.4])
    scan = room_scan(truth, angles)
    start = truth + np.concatenate([rng.uniform(-0.2, 0.2, (24, 2)), rng.uniform(-0.1, 0.1, (24, 1))], 1)
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX, **climb)
    pose, score, like, matched = run_kernel("match", device, [lo], start.reshape(2, 12, 3),
                                            np.zeros((2, 12)), scan[None], angles, prm)
    pose, score, like, matched = pose.reshape(24, 3), score.ravel(), like.ravel(), matched.ravel()
    start32 = start.astype(np.float32).astype(np.float64)
    agree = 0
    for i in range(24):
        p, s, l, c, fragile = ref.climb(lo, ORIGIN, CELL, prm, scan, angles, start32[i])
        same = (np.abs(pose[i, :2] - p[:2]).max() < 1e-4 and abs(ref.angle_diff(pose[i, 2], p[2])) < 1e-4
                and abs(score[i] - s) <= 1e-5 * abs(s) and abs(like[i] - l) <= 1e-5 * abs(l) + 1e-4
                and matched[i] == c)
        assert same or fragile, (i, pose[i], p, score[i], s)
        agree += same
    assert agree >= 20


@pytest.mark.parametrize("truth", [(1.3, 1.0, 0.3), (0.0, 1.5, -2.0), (1.0, 1.2, 3.14)])
@pytest.mark.parametrize("sign", [(1, 1, 1), (-1, 1, -1), (1, -1, -1), (-1, -1, 1)])
def test_matcher_recovers_a_known_offset(device, truth, sign):
    """A 181-beam scan cast from a known pose onto the room's walls; the particle starts 0.15 m,
    0.10 m and 3 deg off it (four sign combinations): the climb returns within 0.03 m (0.6 cell)
    and 0.5 deg of the truth (the map's cells limit it: all four starts end on the same pose),
    with a higher score and log-likelihood than at the start, its yaw wrapped to [-pi, pi) (the
    third pose converges just beyond pi). (A hill climb is local: from (2.5, 0.5, 2.5) one of
    the four starts ends 0.13 m off, in another basin.)"""
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181).astype(np.float32)
    truth = np.array(truth)
    scan = room_scan(truth, angles)
    start = truth + np.array(sign) * np.array([0.15, 0.10, math.radians(3.0)])
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    pose, score, like, _ = run_kernel("match", device, [lo], start[None, None], [[0]], scan[None], angles, prm)
    _, score0, like0, _ = run_kernel("likelihood", device, [lo], start[None, None], [[0]], scan[None], angles, prm)
    assert np.hypot(*(pose[0, 0, :2] - truth[:2])) < 0.03
    assert abs(ref.angle_diff(pose[0, 0, 2], truth[2])) < math.radians(0.5)
    assert score[0, 0] > score0[0, 0] and like[0, 0] > like0[0, 0]
    assert -math.pi <= pose[0, 0, 2] < math.pi


def test_a_climb_scoring_no_more_than_minimum_score_keeps_the_start_pose(device):
    """GMapping's minimumScore: a particle whose refined score is not above it keeps its pose, and
    its outputs are the terms at that pose (what ``launch_scan_likelihood`` gives there)."""
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    start = np.stack([truth + [0.1, -0.05, 0.03], truth + [-0.08, 0.06, -0.02]])[None]
    free = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    refined, best, _, _ = run_kernel("match", device, [lo], start, [[0, 0]], scan[None], angles, free)
    strict = ref.Params(**{**free.kwargs(), "minimum_score": float(best.max()) + 1.0})
    pose, score, like, matched = run_kernel("match", device, [lo], start, [[0, 0]], scan[None], angles, strict)
    _, score0, like0, matched0 = run_kernel("likelihood", device, [lo], start, [[0, 0]], scan[None], angles, strict)
    np.testing.assert_array_equal(pose, start.astype(np.float32))
    assert np.abs(refined - start).max() > 0.01            # without the threshold they would have moved
    np.testing.assert_array_equal(score, score0)
    np.testing.assert_array_equal(like, like0)
    np.testing.assert_array_equal(matched, matched0)


def test_map_index_selects_each_particles_map(device):
    """Per-particle maps: three particles at one pose, each naming a different row (the room, the
    room shifted 0.25 m in x, an empty map); each result equals a launch with that map alone,
    and the three differ (the empty map leaves the pose and scores nothing). The same maps as
    slots of run-major storage (two runs, ``maps_per_run`` 3) give the same results per run."""
    occ = room_map()
    shifted = np.roll(occ, 5, axis=1)
    maps = [ref.log_odds_of(occ), ref.log_odds_of(shifted), np.zeros((H, W), np.float32)]
    angles = np.linspace(-math.pi / 2, math.pi / 2, 91).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    start = truth + np.array([0.05, -0.05, 0.02])
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    poses = np.broadcast_to(start, (1, 3, 3))
    # the maps stored in another order than the particles name them, so a row mix-up shows
    rows = [maps[2], maps[0], maps[1]]
    pose, score, like, matched = run_kernel("match", device, rows, poses, [[1, 2, 0]], scan[None], angles, prm)
    for p, m in enumerate([0, 1, 2]):
        alone = run_kernel("match", device, [maps[m]], start[None, None], [[0]], scan[None], angles, prm)
        np.testing.assert_array_equal(pose[0, p], alone[0][0, 0])
        assert score[0, p] == alone[1][0, 0] and like[0, p] == alone[2][0, 0] and matched[0, p] == alone[3][0, 0]
    assert pose[0, 1, 0] - pose[0, 0, 0] > 0.15            # the shifted room pulls the pose along +x
    np.testing.assert_allclose(pose[0, 2], start.astype(np.float32))
    assert score[0, 2] == 0 and matched[0, 2] == 0 and score[0, 0] > 0 and score[0, 1] > 0
    # run-major slots: run 0 owns rows 0-2 (empty, room, shifted), run 1 rows 3-5 (shifted, empty, room)
    slots = [maps[2], maps[0], maps[1], maps[1], maps[2], maps[0]]
    pose2, score2, _, _ = run_kernel("match", device, slots, np.broadcast_to(start, (2, 3, 3)),
                                     [[1, 2, 0], [2, 0, 1]], scan[None], angles, prm, maps_per_run=3)
    np.testing.assert_array_equal(pose2[0], pose[0])
    np.testing.assert_array_equal(pose2[1], pose[0])
    np.testing.assert_array_equal(score2[1], score[0])


def test_beams_at_or_beyond_the_usable_range_are_never_hits(device):
    """A room where every beam ends on a wall: readings at the usable range, at the sensor's
    no-return range, NaN or under range_min score nothing (count 0, score 0, log-likelihood 0:
    they are not even no-match beams) and the pose is kept; the same readings just under the
    usable range all match."""
    occ = room_map()
    lo = ref.log_odds_of(occ)
    angles = np.linspace(-math.pi, math.pi, 72, endpoint=False).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    walls = room_scan(truth, angles)
    usable = float(walls.max()) + 0.01
    bad = np.full(72, usable, np.float32)
    bad[::4] = RANGE_MAX
    bad[1::8] = np.nan
    bad[3::8] = 0.01
    prm = ref.Params(occupied_threshold=0.0, usable_range=usable, range_min=0.05, range_max=RANGE_MAX)
    # walls everywhere on the map, so any scored beam would find a hit
    solid = np.where(np.arange(W)[None, :] % 2 == 0, 2.0, -2.0).repeat(H, 0).astype(np.float32)
    for kernel in ("match", "likelihood"):
        pose, score, like, matched = run_kernel(kernel, device, [solid, lo], np.broadcast_to(truth, (1, 2, 3)),
                                                [[0, 1]], bad[None], angles, prm)
        assert np.all(matched == 0) and np.all(score == 0) and np.all(like == 0)
        if kernel == "match":
            np.testing.assert_allclose(pose[0], np.broadcast_to(truth.astype(np.float32), (2, 3)))
    prm_far = ref.Params(occupied_threshold=0.0, usable_range=usable + 0.1, range_min=0.005, range_max=RANGE_MAX + 1)
    _, _, _, matched = run_kernel("likelihood", device, [lo], truth[None, None], [[0]], walls[None], angles, prm_far)
    assert matched[0, 0] == 72


def test_only_cells_facing_the_beam_match(device):
    """A beam ending deep inside a thick wall finds no match (every window cell's back neighbours
    are occupied: GMapping's noHit -0.5 / lsigma); ending on the wall's face it matches, and so
    does a beam hitting a straight wall at 10 deg grazing incidence (its back neighbour along x
    is the wall itself, the one along y is free). Without the facing test the inside matches too."""
    occ = np.zeros((H, W), bool)
    occ[:, 40:60] = True              # a wall 1 m thick, facing -x
    occ[60:, :] = True                # a wall along x at the top, facing -y
    lo = ref.log_odds_of(occ)
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    graze = math.radians(10.0)
    # (pose [cells], beam angle, range [cells], matches)
    cases = [((20.5, 35.5), 0.0, 50 - 20.5, 0), ((20.5, 35.5), 0.0, 40.2 - 20.5, 1),
             ((5.5, 57.5), graze, (60.2 - 57.5) / math.sin(graze), 1)]
    for (gx, gy), angle, z, want in cases:
        pose = np.array([ORIGIN[0] + gx * CELL, ORIGIN[1] + gy * CELL, 0.0])
        angles, scan = np.array([angle], np.float32), np.array([z * CELL], np.float32)
        _, score, like, matched = run_kernel("likelihood", device, [lo], pose[None, None], [[0]], scan[None], angles,
                                             prm)
        s, l, c, _ = ref.terms(lo, ORIGIN, CELL, prm, scan, angles, pose)
        assert matched[0, 0] == want and c == want
        np.testing.assert_allclose([score[0, 0], like[0, 0]], [s, l], rtol=1e-5, atol=1e-6)
        if want == 0:
            np.testing.assert_allclose(like[0, 0], -0.5 / prm.likelihood_sigma, rtol=1e-6)
            # without the facing test (GMapping's code in effect) the wall's inside matches
            anyhit = ref.Params(**{**prm.kwargs(), "facing_test": False})
            _, _, _, matched = run_kernel("likelihood", device, [lo], pose[None, None], [[0]], scan[None], angles,
                                          anyhit)
            assert matched[0, 0] == 1 and ref.terms(lo, ORIGIN, CELL, anyhit, scan, angles, pose)[2] == 1


def test_inactive_particles_and_runs_not_matching_pass_through(device):
    """Slots beyond n_active and runs with matching 0 keep their pose and get zero outputs;
    the active particles are refined exactly as in a launch without the others (batch independence)."""
    occ = room_map()
    lo = ref.log_odds_of(occ)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.3, 1.0, 0.3])
    scan = room_scan(truth, angles)
    rng = np.random.default_rng(5)
    poses = truth + rng.normal(0, 0.05, (3, 4, 3))
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    pose, score, like, matched = run_kernel("match", device, [lo], poses, np.zeros((3, 4)), scan[None], angles, prm,
                                            n_active=[4, 2, 4], matching=[1, 1, 0])
    p32 = poses.astype(np.float32)
    np.testing.assert_array_equal(pose[1, 2:], p32[1, 2:])
    np.testing.assert_array_equal(pose[2], p32[2])
    assert np.all(score[1, 2:] == 0) and np.all(score[2] == 0) and np.all(matched[2] == 0) and np.all(like[2] == 0)
    alone = run_kernel("match", device, [lo], poses[1:2, :2], np.zeros((1, 2)), scan[None], angles, prm)
    np.testing.assert_array_equal(pose[1, :2], alone[0][0])
    np.testing.assert_array_equal(score[1, :2], alone[1][0])
    assert np.all(score[0] > 0)


def test_a_map_turned_with_the_robot_gives_the_same_terms(device):
    """Turning the world (map, robot) by 90 deg about the grid's corner: the grid becomes H x W with
    cell (ix, iy) at (H - 1 - iy, ix), every pose turns with it, and the terms at 100 random poses
    stay the same (score and log-likelihood within 1e-4 relative, counts equal) wherever float32
    cannot tell the two apart (no end point within 1e-4 cells of a cell edge, at least 95 of them)."""
    rng = np.random.default_rng(21)
    lo = random_log_odds(rng)
    turned = np.ascontiguousarray(lo.T[:, ::-1])          # (W, H): turned[ix, H - 1 - iy] = lo[iy, ix]
    ox, oy = ORIGIN
    turned_origin = (ox - H * CELL, oy)
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False).astype(np.float32)
    scan = rng.uniform(0.1, 3.0, 90).astype(np.float32)
    poses = np.stack([rng.uniform(ox, ox + W * CELL, 100), rng.uniform(oy, oy + H * CELL, 100),
                      rng.uniform(-math.pi, math.pi, 100)], -1)
    turned_poses = np.stack([ox - (poses[:, 1] - oy), oy + (poses[:, 0] - ox), poses[:, 2] + math.pi / 2], -1)
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    _, score, like, matched = run_kernel("likelihood", device, [lo], poses[None], np.zeros((1, 100)), scan[None],
                                         angles, prm)
    _, score_t, like_t, matched_t = run_kernel("likelihood", device, [turned], turned_poses[None],
                                               np.zeros((1, 100)), scan[None], angles, prm, shape=(H, W),
                                               origin=turned_origin)
    robust = [i for i in range(100) if not ref.terms(lo, ORIGIN, CELL, prm, scan, angles, poses[i])[3]
              and not ref.terms(turned, turned_origin, CELL, prm, scan, angles, turned_poses[i])[3]]
    assert len(robust) >= 95
    np.testing.assert_array_equal(matched[0, robust], matched_t[0, robust])
    np.testing.assert_allclose(score[0, robust], score_t[0, robust], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(like[0, robust], like_t[0, robust], rtol=1e-4, atol=1e-3)
    assert matched.sum() > 100


def test_each_run_scores_the_scan_its_schedule_names(device):
    """Two runs at one entry (2) of their schedules, naming different recording steps: each run's
    particles are scored on its own scan (equal to a launch with that scan alone)."""
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    here, there = np.array([1.3, 1.0, 0.3]), np.array([0.0, 1.5, -2.0])
    scans = np.stack([room_scan(here, angles), room_scan(there, angles), np.full(61, np.nan, np.float32)])
    poses = np.stack([np.broadcast_to(here, (2, 3)), np.broadcast_to(here, (2, 3))])
    schedule = [[2, 2, 0, 2], [2, 2, 1, 2]]
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX)
    _, score, like, matched = run_kernel("likelihood", device, [lo], poses, np.zeros((2, 2)), scans, angles, prm,
                                         schedule=schedule, entry=2)
    for run, step in ((0, 0), (1, 1)):
        _, s1, l1, m1 = run_kernel("likelihood", device, [lo], poses[:1], np.zeros((1, 2)), scans[step:step + 1],
                                   angles, prm)
        np.testing.assert_array_equal(score[run], s1[0])
        np.testing.assert_array_equal(like[run], l1[0])
        np.testing.assert_array_equal(matched[run], m1[0])
    assert matched[0, 0] > matched[1, 0]          # the scan cast from here fits here better


def test_a_relocalising_run_is_scored_at_its_poses_without_climbing(device):
    """reloc_scan_match=False: run 0 relocalises (reloc_left > 0) and keeps its poses with the terms
    at them, exactly the likelihood kernel's; run 1 does not and climbs as with the flag on."""
    rng = np.random.default_rng(5)
    maps = room_map()[None].astype(np.float32) * 2.0 - 1.0
    angles = np.linspace(-math.pi, math.pi, 60, endpoint=False).astype(np.float32)
    truth = np.array([1.3, 1.1, 0.3])
    scan = room_scan(truth, angles)[None]
    poses = np.tile(truth + [0.08, -0.06, 0.05], (2, 8, 1)) + rng.normal(0, 0.02, (2, 8, 3))
    map_index = np.zeros((2, 8))
    prm = ref.Params(occupied_threshold=0.0, usable_range=6.0, range_min=0.1, range_max=RANGE_MAX)
    climbed = run_kernel("match", device, maps, poses, map_index, scan, angles, prm)
    mixed = run_kernel("match", device, maps, poses, map_index, scan, angles, prm, reloc_left=[5, 0],
                       climb_relocalizing=False)
    at_pose = run_kernel("likelihood", device, maps, poses, map_index, scan, angles, prm)
    np.testing.assert_allclose(mixed[0][0], poses[0].astype(np.float32), atol=1e-6)   # not moved
    for k in (1, 2, 3):
        np.testing.assert_array_equal(mixed[k][0], at_pose[k][0])
        np.testing.assert_array_equal(mixed[k][1], climbed[k][1])
    np.testing.assert_array_equal(mixed[0][1], climbed[0][1])
    assert np.all(np.linalg.norm(climbed[0][0, :, :2] - truth[:2], axis=1)
                  < np.linalg.norm(poses[0, :, :2] - truth[:2], axis=1))          # the climb would have moved it
    same = run_kernel("match", device, maps, poses, map_index, scan, angles, prm, reloc_left=[5, 0])
    np.testing.assert_array_equal(same[0], climbed[0])                              # the flag on: both climb


def reference_table(log_odds, threshold, facing, box):
    """NumPy reference of the match table of one map: per cell and beam quadrant q (bit 0: the beam
    points to +x, bit 1: to +y) the 9-bit mask of the matching cells of its 3 x 3 window (bit
    3 (dy + 1) + dx + 1), cells farther than one cell from ``box`` (x0, y0, x1, y1) 0."""
    h, w = log_odds.shape
    occ = np.zeros((h + 4, w + 4), bool)
    occ[2:-2, 2:-2] = log_odds > threshold
    out = np.zeros((h, w, 4), np.uint16)
    ys, xs = np.mgrid[0:h, 0:w]
    near = (xs >= box[0] - 1) & (xs <= box[2] + 1) & (ys >= box[1] - 1) & (ys <= box[3] + 1)
    for q in range(4):
        sx, sy = (-1 if q & 1 else 1), (-1 if q & 2 else 1)
        match = occ.copy()
        if facing:
            match &= ~np.roll(occ, -sx, axis=1) | ~np.roll(occ, -sy, axis=0)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                bit = match[2 + dy:2 + dy + h, 2 + dx:2 + dx + w]
                out[..., q] |= (bit.astype(np.uint16) << (3 * (dy + 1) + dx + 1))
        out[..., q] &= near.astype(np.uint16) * 0x1FF
    return out


@pytest.mark.parametrize("threshold, facing", [(0.0, True), (0.7, True), (0.0, False)])
def test_the_match_table_equals_the_numpy_reference_and_rebuilds_only_flagged_runs(device, threshold, facing):
    """Two runs with two maps each: run 0 rebuilds from its map 1 with a small known box (the stale
    entries of a larger box are cleared), run 1 is not flagged and keeps its table untouched."""
    rng = np.random.default_rng(11)
    maps = np.stack([random_log_odds(rng) for _ in range(4)])
    box = np.array([[0, 0, W - 1, H - 1], [20, 10, 60, 40], [0, 0, W - 1, H - 1], [0, 0, W - 1, H - 1]], np.int32)
    prm = scan_match_params(occupied_threshold=threshold, usable_range=4.0, range_min=0.1, range_max=RANGE_MAX,
                            facing_test=facing)
    grid = grid_geometry(W, H, ORIGIN[0], ORIGIN[1], CELL)
    occ = wp.array(maps.reshape(4, -1), dtype=wp.float32, device=device)
    stale = np.full((2, W * H, 4), 0x1FF, np.uint16)
    table = wp.array(stale, dtype=wp.uint16, device=device)
    index = wp.array(np.array([[1, 1, 1], [0, 0, 0]], np.int32), dtype=wp.int32, device=device)
    launch_match_table(wp.array(np.int32([1, 0]), dtype=wp.int32, device=device), index, occ,
                       wp.array(box, dtype=wp.int32, device=device), table, grid=grid, params=prm, maps_per_run=2,
                       device=device)
    got = table.numpy()
    want = reference_table(maps[1], threshold, facing, box[1]).reshape(W * H, 4)
    np.testing.assert_array_equal(got[0], want)
    np.testing.assert_array_equal(got[1], stale[1])
    assert want.any() and not want.reshape(H, W, 4)[:8].any()      # something matches; far from the box nothing


@pytest.mark.parametrize("threshold, facing, skip", [(0.0, True, 0), (0.7, True, 1), (0.0, False, 0)])
def test_a_relocalising_run_scored_from_the_match_table_gets_the_same_terms_bit_for_bit(device, threshold, facing,
                                                                                       skip):
    """300 poses over random maps, some near or past the grid's edge (end points outside the grid fall
    back to the window search): poses, scores, log-likelihoods and matched counts equal those of
    the window search to the bit, for the relocalising run; the other run climbs as without a table."""
    rng = np.random.default_rng(4)
    maps = np.stack([random_log_odds(rng), random_log_odds(rng)])
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False).astype(np.float32)
    scan = rng.uniform(0.05, 6.0, 90).astype(np.float32)
    scan[[3, 40]] = np.nan
    scan[[7, 8]] = RANGE_MAX
    poses = np.stack([rng.uniform(ORIGIN[0] - 0.5, ORIGIN[0] + W * CELL + 0.5, 300),
                      rng.uniform(ORIGIN[1] - 0.5, ORIGIN[1] + H * CELL + 0.5, 300),
                      rng.uniform(-math.pi, math.pi, 300)], -1).reshape(2, 150, 3)
    map_index = np.stack([np.ones(150), np.arange(150) % 2])
    prm = ref.Params(occupied_threshold=threshold, usable_range=4.0, range_min=0.1, range_max=RANGE_MAX,
                     beam_skip=skip, facing_test=facing)
    plain = run_kernel("match", device, maps, poses, map_index, scan[None], angles, prm, reloc_left=[5, 0],
                       climb_relocalizing=False)
    tabled = run_kernel("match", device, maps, poses, map_index, scan[None], angles, prm, reloc_left=[5, 0],
                        climb_relocalizing=False, table=True)
    for a, b in zip(plain, tabled):
        np.testing.assert_array_equal(a, b)
    assert plain[3][0].max() > 0


@pytest.mark.parametrize("threshold, facing, skip", [(0.0, True, 0), (0.7, True, 1), (0.0, False, 0)])
def test_a_relocalising_run_scored_for_its_likelihood_only_keeps_every_output_but_the_score(device, threshold, facing,
                                                                                          skip):
    """``relocalizing_scores=False`` (the engine's: no launch reads a relocalising run's score): 300
    poses over random maps, a third of them far outside the grid (no beam matches: score 0) and
    headings in [-2 pi, 2 pi) (the minimum-score test, which the score's sign decides, picks the
    wrapped or the given heading): the output poses, log-likelihoods and matched counts of the
    relocalising run equal the full score's bit for bit, its score is positive exactly where the
    full score is, and the climbing run is untouched. With a minimum score above 0 the sign cannot
    decide the test, and the full scores are kept."""
    rng = np.random.default_rng(6)
    maps = np.stack([random_log_odds(rng), random_log_odds(rng)])
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False).astype(np.float32)
    scan = rng.uniform(0.05, 6.0, 90).astype(np.float32)
    scan[[3, 40]] = np.nan
    scan[[7, 8]] = RANGE_MAX
    far = rng.random(300) < 1 / 3
    poses = np.stack([np.where(far, ORIGIN[0] - 20.0, rng.uniform(ORIGIN[0] - 0.5, ORIGIN[0] + W * CELL + 0.5, 300)),
                      rng.uniform(ORIGIN[1] - 0.5, ORIGIN[1] + H * CELL + 0.5, 300),
                      rng.uniform(-2 * math.pi, 2 * math.pi, 300)], -1).reshape(2, 150, 3)
    map_index = np.stack([np.ones(150), np.arange(150) % 2])
    for minimum in (0.0, 0.5):
        prm = ref.Params(occupied_threshold=threshold, usable_range=4.0, range_min=0.1, range_max=RANGE_MAX,
                         beam_skip=skip, facing_test=facing, minimum_score=minimum)
        kw = dict(reloc_left=[5, 0], climb_relocalizing=False, table=True)
        full = run_kernel("match", device, maps, poses, map_index, scan[None], angles, prm, **kw)
        sign = run_kernel("match", device, maps, poses, map_index, scan[None], angles, prm, relocalizing_scores=False,
                          **kw)
        for i in (0, 2, 3):
            np.testing.assert_array_equal(sign[i], full[i])
        np.testing.assert_array_equal(sign[1][1], full[1][1])
        if minimum == 0.0:
            np.testing.assert_array_equal(sign[1][0] > 0, full[1][0] > 0)
            assert (full[1][0] == 0).any() and (full[1][0] > 1).any()
            wrapped = np.abs(full[0][0, :, 2] - poses[0, :, 2].astype(np.float32)) > 1.0
            assert wrapped.any() and (~wrapped & (np.abs(poses[0, :, 2]) > math.pi)).any()
        else:
            np.testing.assert_array_equal(sign[1], full[1])


@pytest.mark.parametrize("threshold, facing, climb", [(0.0, True, {}), (0.7, False, {}),
                                                     (0.0, True, {"linear_step": 0.1, "angular_step": 0.02})])
def test_the_climb_reusing_the_centre_window_equals_the_climb_searching_every_move_bit_for_bit(device, threshold,
                                                                                              facing, climb):
    """window_reuse (moves ending in the unmoved end point's cell read its window mask once) gives
    the same refined poses, scores, log-likelihoods and counts as searching the window for every
    move, on 200 particles near the truth over random clutter and a clean room."""
    rng = np.random.default_rng(9)
    maps = np.stack([random_log_odds(rng), room_map().astype(np.float32) * 2.0 - 1.0])
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False).astype(np.float32)
    truth = np.array([1.3, 1.1, 0.3])
    scan = room_scan(truth, angles)[None]
    poses = np.tile(truth, (2, 100, 1)) + rng.normal(0, [0.06, 0.06, 0.04], (2, 100, 3))
    map_index = np.stack([np.zeros(100), np.ones(100)])
    base = dict(occupied_threshold=threshold, usable_range=6.0, range_min=0.1, range_max=RANGE_MAX,
                facing_test=facing, **climb)
    searched = run_kernel("match", device, maps, poses, map_index, scan, angles,
                          ref.Params(**base, window_reuse=False))
    reused = run_kernel("match", device, maps, poses, map_index, scan, angles, ref.Params(**base))
    for a, b in zip(searched, reused):
        np.testing.assert_array_equal(a, b)
    assert np.abs(reused[0] - poses).max() > 0.01          # the particles did climb


def prior_arrays(device, runs, particles, anchor, delta, cov, on=1):
    """The kernel's ``prior`` tuple: every particle anchored at ``anchor`` with one delta and covariance."""
    return (wp.array(np.full(runs, on, np.int32), dtype=wp.int32, device=device),
            wp.array(np.broadcast_to(np.asarray(anchor, np.float32), (runs, particles, 3)).copy(), dtype=wp.vec3,
                     device=device),
            wp.array(np.broadcast_to(np.asarray(delta, np.float32), (runs, 3)).copy(), dtype=wp.vec3, device=device),
            wp.array(np.broadcast_to(np.asarray(cov, np.float32), (runs, 3, 3)).copy(), dtype=wp.mat33,
                     device=device))


def run_bounded(device, log_odds, poses, scan, angles, prm, prior):
    """launch_scan_match on one map with a prior; returns (poses, score, log-likelihood, prior distance)."""
    poses = np.asarray(poses, np.float32)
    runs, particles = poses.shape[:2]
    i32 = lambda a: wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)  # noqa: E731
    out = wp.zeros((runs, particles), dtype=wp.vec3, device=device)
    score = wp.zeros((runs, particles), dtype=wp.float32, device=device)
    like = wp.zeros_like(score)
    d2 = wp.zeros_like(score)
    launch_scan_match(wp.array(poses, dtype=wp.vec3, device=device), i32(np.full(runs, particles)), i32(np.ones(runs)),
                      i32(np.zeros((runs, particles))),
                      wp.array(np.asarray(log_odds, np.float32).reshape(1, -1), dtype=wp.float32, device=device),
                      wp.array(np.asarray(scan, np.float32)[None], dtype=wp.float32, device=device),
                      wp.array(np.asarray(angles, np.float32), dtype=wp.float32, device=device),
                      i32(np.zeros((runs, 1))), i32([0]), out, score, like,
                      wp.zeros((runs, particles), dtype=wp.int32, device=device),
                      grid=grid_geometry(W, H, ORIGIN[0], ORIGIN[1], CELL), params=scan_match_params(**prm.kwargs()),
                      device=device, prior=prior, prior_distance=d2)
    return out.numpy().astype(np.float64), score.numpy(), like.numpy(), d2.numpy()


@pytest.mark.parametrize("axes", [0, 1])
def test_bounded_climb_equals_the_reference(device, axes):
    """The motion bound at k = 2 (on the whole pose, and on the heading alone) with a laser 0.2 m
    ahead of the robot centre: 24 particles scattered
    0.2 m / 6 deg around the scan's pose, their motion prediction 0.1 m and 3 deg off it with a
    covariance of about 3 cm and 2 deg: the kernel's pose equals the bounded reference
    climb's (1e-4 m, 1e-4 rad), its score within 1e-5 relative and its reported squared distance
    within 1e-3 relative, for every particle whose climb made no comparison float32 could decide
    the other way; at least 20 agree, and the bound changed the result of at least 5 (so it binds)."""
    rng = np.random.default_rng(11)
    lo = ref.log_odds_of(room_map())
    angles = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)
    truth = np.array([1.1, 0.9, 0.4])
    scan = room_scan(truth, angles)
    start = truth + np.concatenate([rng.uniform(-0.2, 0.2, (24, 2)), rng.uniform(-0.1, 0.1, (24, 1))], 1)
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX, motion_bound=2.0,
                     bound_axes=axes, laser_offset=0.2)
    anchor = np.array([0.6, 0.7, 0.3], np.float32).astype(np.float64)
    delta = np.array([0.25, 0.05, 0.15], np.float32).astype(np.float64)
    cov = np.array([[0.0012, 0.0003, 0.0], [0.0003, 0.001, 0.0002], [0.0, 0.0002, 0.0012]], np.float32).astype(np.float64)
    if axes == 1:     # a heading sigma of 1 deg, so that the heading bound binds as often
        cov = (cov * 0.25).astype(np.float32).astype(np.float64)
    pose, score, _, d2 = run_bounded(device, lo, start.reshape(2, 12, 3), scan, angles, prm,
                                     prior_arrays(device, 2, 12, anchor, delta, cov))
    pose, score, d2 = pose.reshape(24, 3), score.ravel(), d2.ravel()
    start32 = start.astype(np.float32).astype(np.float64)
    mean, info = ref.motion_prior(prm, anchor, delta, cov)
    free = ref.Params(**{**prm.kwargs(), "motion_bound": 0.0})
    agree = changed = 0
    for i in range(24):
        p, s, _, _, fragile = ref.climb(lo, ORIGIN, CELL, prm, scan, angles, start32[i], prior=(mean, info))
        unbounded = ref.climb(lo, ORIGIN, CELL, free, scan, angles, start32[i])[0]
        same = (np.abs(pose[i, :2] - p[:2]).max() < 1e-4 and abs(ref.angle_diff(pose[i, 2], p[2])) < 1e-4
                and abs(score[i] - s) <= 1e-5 * abs(s))
        assert same or fragile, (i, pose[i], p, score[i], s)
        if same:
            want = ref.prior_distance2(p, prm.laser_offset, mean, info)
            assert abs(d2[i] - want) <= 1e-3 * want + 1e-4
            assert want <= max(prm.motion_bound ** 2, ref.prior_distance2(start32[i], prm.laser_offset, mean, info)) \
                * (1 + 1e-3)
        agree += same
        changed += np.abs(unbounded - p).max() > 1e-3
    assert agree >= 20
    assert changed >= 5


# a corridor along x with a door frame every 0.8 m on both walls: it looks alike along its axis
CORRIDOR = ([((-1.1, 0.2), (3.7, 0.2)), ((-1.1, 1.6), (3.7, 1.6))]
            + [((x, 0.2), (x, 0.45)) for x in np.arange(-0.9, 3.6, 0.8)]
            + [((x + 0.4, 1.6), (x + 0.4, 1.35)) for x in np.arange(-0.9, 3.6, 0.8)])


SHIFT = 0.3


def test_the_bound_keeps_a_climb_in_an_aliased_corridor_within_the_motion_support(device):
    """The map holds the corridor 0.3 m further along its axis than the scan saw it (a look-alike: an
    earlier copy of it, as freiburg-079's doubled corridor): from the motion model's prediction,
    the unbounded climb walks along the axis onto the copy (more than 0.25 m), while the climb
    bounded at 3 sigma (sigma 5 cm, 1 deg) ends within the support, Mahalanobis distance <= 3,
    still scoring at least its start (it climbs where allowed). Bound 0, or the prior off for the
    run, gives the unbounded result bit for bit."""
    shifted = [((a[0] + SHIFT, a[1]), (b[0] + SHIFT, b[1])) for a, b in CORRIDOR]
    lo = ref.log_odds_of(ref.rasterize(shifted, W, H, ORIGIN, CELL))
    angles = np.linspace(-math.pi, math.pi, 180, endpoint=False).astype(np.float32)
    truth = np.array([1.0, 0.9, 0.05])
    scan = ref.segment_scan(CORRIDOR, truth, angles, RANGE_MAX)
    cov = np.diag([0.05 ** 2, 0.05 ** 2, math.radians(1.0) ** 2])
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX, motion_bound=3.0)
    start = truth[None, None]
    on = prior_arrays(device, 1, 1, truth, np.zeros(3), cov)
    off = prior_arrays(device, 1, 1, truth, np.zeros(3), cov, on=0)
    free = ref.Params(**{**prm.kwargs(), "motion_bound": 0.0})
    walked, _, _, _ = run_bounded(device, lo, start, scan, angles, free, on)
    kept, score, _, d2 = run_bounded(device, lo, start, scan, angles, prm, on)
    unflagged = run_bounded(device, lo, start, scan, angles, prm, off)
    _, score0, _, _ = run_kernel("likelihood", device, [lo], start, [[0]], scan[None], angles, prm)
    assert walked[0, 0, 0] - truth[0] > 0.25
    mean, info = ref.motion_prior(prm, truth, np.zeros(3), cov)
    assert ref.prior_distance2(kept[0, 0], 0.0, mean, info) <= 9.0 * (1 + 1e-4)
    assert abs(d2[0, 0] - ref.prior_distance2(kept[0, 0], 0.0, mean, info)) < 1e-2
    assert score[0, 0] >= score0[0, 0]
    np.testing.assert_array_equal(unflagged[0], walked)
    np.testing.assert_array_equal(unflagged[3], 0.0)


def remap_case(device, lo, start, scan, angles, prm, anchor, cov):
    """The kernel's climb with the remap, beside the NumPy reference's, per particle of ``start`` (N, 3)."""
    n = len(start)
    pose, score, like, _ = run_bounded(device, lo, start.reshape(1, n, 3), scan, angles, prm,
                                       prior_arrays(device, 1, n, anchor, np.zeros(3), cov))
    start32 = start.astype(np.float32).astype(np.float64)
    return pose.reshape(n, 3), score.ravel(), like.ravel(), [
        ref.remapped_climb(lo, ORIGIN, CELL, prm, scan, angles, start32[i], anchor, cov) for i in range(n)]


@pytest.mark.parametrize("world", ["room", "corridor"])
def test_the_degeneracy_remap_equals_the_reference(device, world):
    """With ``degeneracy`` on, 16 particles scattered 0.15 m / 3 deg around the scan's pose (in the
    room of the other tests, where every direction is seen, and in a corridor whose walls are
    mapped only behind the robot): the kernel's pose equals the reference's climb followed by the
    Gaussian product along the scan's weakest direction (1e-4 m, 1e-4 rad), its score and
    log-likelihood the climbed pose's (1e-5 relative), for every particle whose climb made
    no comparison float32 could decide the other way; at least 12 agree, and in the corridor the
    remap moved at least 8 of them by more than a centimetre (so it acts)."""
    rng = np.random.default_rng(5)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 91).astype(np.float32)
    if world == "room":
        lo = ref.log_odds_of(room_map())
        truth = np.array([1.1, 0.9, 0.4])
        scan = room_scan(truth, angles)
    else:
        lo = ref.log_odds_of(ref.rasterize(BARE_BEHIND, W, H, ORIGIN, CELL))
        truth = np.array([0.6, 0.9, 0.0])
        scan = ref.segment_scan(BARE, truth, angles, RANGE_MAX)
    start = truth + np.concatenate([rng.uniform(-0.15, 0.15, (16, 2)), rng.uniform(-0.05, 0.05, (16, 1))], 1)
    prm = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX, motion_bound=3.0,
                     bound_axes=1, degeneracy=True)
    anchor = np.array([0.3, 0.8, 0.2], np.float32).astype(np.float64)
    cov = np.diag([0.05 ** 2, 0.02 ** 2, math.radians(5.0) ** 2]).astype(np.float32).astype(np.float64)
    pose, score, like, want = remap_case(device, lo, start, scan, angles, prm, anchor, cov)
    plain = ref.Params(**{**prm.kwargs(), "degeneracy": False})
    agree = moved = 0
    for i, (p, s, lk, _, fragile) in enumerate(want):
        same = (np.abs(pose[i, :2] - p[:2]).max() < 1e-4 and abs(ref.angle_diff(pose[i, 2], p[2])) < 1e-4
                and abs(score[i] - s) <= 1e-5 * max(abs(s), 1.0) and abs(like[i] - lk) <= 1e-5 * max(abs(lk), 1.0))
        assert same or fragile, (i, pose[i], p, score[i], s)
        agree += same
        climbed = ref.climb(lo, ORIGIN, CELL, plain, scan, angles, start[i].astype(np.float32).astype(np.float64),
                            prior=ref.motion_prior(plain, anchor, np.zeros(3), cov))[0]
        moved += np.abs(climbed[:2] - p[:2]).max() > 0.01
    assert agree >= 12
    if world == "corridor":
        assert moved >= 8


# a bare corridor along x (walls at y = 0.2 and 1.6 from x = -1.1 to 3.7), and the map of it a robot
# driving +x has built: the walls behind it and only a few sparse cells of them ahead, as grazing
# beams mark a far wall
BARE = [((-1.1, 0.2), (3.7, 0.2)), ((-1.1, 1.6), (3.7, 1.6)), ((-1.1, 0.2), (-1.1, 1.6))]
BARE_BEHIND = ([((-1.1, 0.2), (1.0, 0.2)), ((-1.1, 1.6), (1.0, 1.6)), ((-1.1, 0.2), (-1.1, 1.6))]
               + [((x, 0.2), (x + 0.05, 0.2)) for x in (1.5, 2.3, 3.2)]
               + [((x, 1.6), (x + 0.05, 1.6)) for x in (1.7, 2.6)])


def test_in_a_bare_corridor_the_remap_keeps_the_draw_along_the_axis(device):
    """The degenerate case: in a bare corridor whose map is dense behind the robot and sparse ahead,
    GMapping's climb (bounded on the heading, as the engine runs it) walks the draw back along the
    axis, toward where more beams find a wall (more than 5 cm for most draws); with the remap the
    along-axis position stays the draw's (the scan has no information along x: within 1 mm), while
    across the corridor the climb still pulls every draw onto the walls (draws spread over 8 cm
    in y end within 1 cm of each other, where the map's cell centres put the walls)."""
    rng = np.random.default_rng(8)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181).astype(np.float32)
    lo = ref.log_odds_of(ref.rasterize(BARE_BEHIND, W, H, ORIGIN, CELL))
    truth = np.array([0.6, 0.9, 0.0])
    scan = ref.segment_scan(BARE, truth, angles, RANGE_MAX)
    start = truth + np.concatenate([rng.uniform(-0.1, 0.1, (8, 1)), rng.uniform(-0.06, 0.06, (8, 1)),
                                    rng.uniform(-0.02, 0.02, (8, 1))], 1)
    cov = np.diag([0.05 ** 2, 0.015 ** 2, math.radians(5.0) ** 2])
    on = ref.Params(occupied_threshold=0.0, usable_range=7.0, range_min=0.05, range_max=RANGE_MAX, motion_bound=3.0,
                    bound_axes=1, degeneracy=True)
    off = ref.Params(**{**on.kwargs(), "degeneracy": False})
    n = len(start)
    prior = prior_arrays(device, 1, n, truth, np.zeros(3), cov)
    plain = run_bounded(device, lo, start.reshape(1, n, 3), scan, angles, off, prior)[0].reshape(n, 3)
    kept = run_bounded(device, lo, start.reshape(1, n, 3), scan, angles, on, prior)[0].reshape(n, 3)
    start32 = start.astype(np.float32).astype(np.float64)
    assert np.sum(start32[:, 0] - plain[:, 0] > 0.05) >= n // 2
    np.testing.assert_allclose(kept[:, 0], start32[:, 0], atol=1e-3)
    assert np.ptp(start32[:, 1]) > 0.08
    assert np.ptp(kept[:, 1]) < 0.01
