"""kernels/loopsearch.py: the loop-closure search's trigger, window and acceptance test against NumPy, on every device."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

import scanmatch_refs as ref
from magslam_warp.kernels.gapsearch import gap_search_params, half_steps
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.loopsearch import AGE_REFRESH_SCANS, launch_age_refresh, launch_loop_search, loop_settle_kernel
from magslam_warp.kernels.scanmatch import scan_match_params
from test_kernels_gapsearch import ANGULAR, LINEAR, PRM, offsets
from test_kernels_scanmatch import CELL, SEGMENTS

ANGLES = np.linspace(-math.pi / 2, math.pi / 2, 61).astype(np.float32)


def transformed(segments, pose, turn, shift):
    """``segments`` rotated by ``turn`` about ``pose``'s position, then shifted by ``shift``."""
    c, s = math.cos(turn), math.sin(turn)
    out = []
    for seg in segments:
        pts = []
        for x, y in seg:
            dx, dy = x - pose[0], y - pose[1]
            pts.append((pose[0] + c * dx - s * dy + shift[0], pose[1] + s * dx + c * dy + shift[1]))
        out.append(tuple(pts))
    return out


THRESHOLD = PRM.kwargs()["occupied_threshold"]


def settled_map(log_odds, ages, settle):
    """The map the window is scored against: walls of age <= ``settle`` scans read as the threshold."""
    if ages is None or settle == 0:
        return log_odds
    return np.where((log_odds > THRESHOLD) & (ages <= settle), THRESHOLD, log_odds)


def reference_search(log_odds, origin, scan, center, window):
    """The window's best candidate in the kernel's order (yaw, then y, then x, each centre out; the
    first on a tie): (pose, score)."""
    nx, na = half_steps(window[0], LINEAR, window[0]), half_steps(window[1], ANGULAR, math.pi)
    best, best_pose = -1.0, None
    for a in offsets(na):
        for j in offsets(nx):
            for i in offsets(nx):
                cand = np.array([center[0] + i * LINEAR, center[1] + j * LINEAR, center[2] + a * ANGULAR])
                s = ref.terms(log_odds, origin, CELL, PRM, scan, ANGLES, cand)[0]
                if s > best:
                    best, best_pose = s, cand
    return best_pose, best


def reference_loop(log_odds, origin, scan, particles, scores, trigger, margin, window, ages=None, settle=0):
    """The module's rule in float64: (searches, misfit, moved, best pose) for one run, its maps one;
    ``ages`` (H, W): each wall's age in scans at the search (None: every wall old)."""
    used = ref.used_beams(scan, PRM).size
    best = int(np.argmax(scores))            # the first on a tie, as the kernel's strict >
    misfit = max(0.0, 1.0 - scores[best] / used)
    if misfit <= trigger:
        return False, misfit, False, None
    center = np.asarray(particles[best], np.float32).astype(np.float64)
    old = settled_map(log_odds, ages, settle)
    pose, best_old = reference_search(old, origin, scan, center, window)
    far = (np.abs(pose[:2] - center[:2]).max() > 1.5 * LINEAR) or abs(pose[2] - center[2]) > 1.5 * ANGULAR
    old_here = ref.terms(old, origin, CELL, PRM, scan, ANGLES, center)[0]
    best_all = ref.terms(log_odds, origin, CELL, PRM, scan, ANGLES, pose)[0]
    moves = (far and best_old > 0 and best_old >= margin * old_here and best_all >= margin * scores[best]
             and best_all >= (1 - trigger) * used)
    return True, misfit, bool(moves), pose


NOW = 1000
"""The runs' scan clock in the kernel tests (the loop search advances it by one before it searches)."""
LAST = {}
"""The last run_loop's map arrays (occupancy, since), to read after the call."""


def run_loop(device, log_odds, origin, scan, particles, scores, *, trigger, margin, window, matching=1, reloc=0,
             gap=0, ages=None, settle=0, forget=False):
    """One run (plus a second, not matching, as a witness) through launch_loop_search; ``ages``
    (H, W) in scans at the search, or None: no ages kept."""
    height, width = log_odds.shape
    parts = np.stack([particles, particles]).astype(np.float32)
    runs, count = parts.shape[:2]
    i32 = lambda a: wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)  # noqa: E731
    f32 = lambda a: wp.array(np.asarray(a, np.float32), dtype=wp.float32, device=device)  # noqa: E731
    z = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
    gp = gap_search_params(linear_step=LINEAR, angular_step=ANGULAR, max_shift=window[0], max_distance=window[0],
                           max_turn=window[1])
    poses = wp.array(parts, dtype=wp.vec3, device=device)
    search, misfit, found, closures = z(runs, wp.int32), f32(np.full(runs, -1.0)), z(runs, wp.vec3), z(runs, wp.int32)
    clock = i32([NOW - 1, 7])
    if ages is None:
        since = z((1, 1), wp.uint16)
    else:
        stamp = ((NOW - np.asarray(ages, np.int64)) % 65536).astype(np.uint16).reshape(1, -1)
        since = wp.array(np.concatenate([stamp, stamp]), dtype=wp.uint16, device=device)
    occupancy = f32(np.stack([log_odds, log_odds]).reshape(runs, -1))
    LAST.update(occupancy=occupancy, since=since)
    launch_loop_search(i32([matching, 0]), i32([reloc, 0]), i32([gap, 0]), i32([count, count]),
                       f32(np.stack([scores, scores])), poses, i32(np.zeros((runs, count))), occupancy,
                       wp.array(np.array([window], np.float32), dtype=wp.vec2, device=device), i32(np.zeros((runs, 1))),
                       i32([0]), f32(scan[None]), f32(ANGLES), search, z(runs, wp.vec3), z(runs, wp.int32),
                       z(runs, wp.vec2), misfit, z((runs, gp.yaw_slots, gp.row_slots), wp.float32),
                       z((runs, gp.yaw_slots, gp.row_slots), wp.vec3), found, closures, clock, since,
                       z((runs, height * width), wp.float32), i32(np.arange(runs)), z((1, 1), wp.uint8),
                       i32(np.tile([[0, 0, width - 1, height - 1]], (runs, 1))),
                       grid=grid_geometry(width, height, origin[0], origin[1], CELL),
                       params=scan_match_params(**PRM.kwargs()), search_params=gp, trigger=trigger, margin=margin,
                       settle=settle, forget=forget, maps_per_run=1, device=device)
    assert clock.numpy().tolist() == [NOW if matching else NOW - 1, 7]
    return (search.numpy(), misfit.numpy().astype(np.float64), closures.numpy(), found.numpy().astype(np.float64),
            poses.numpy().astype(np.float64), parts.astype(np.float64))


def drifted_room():
    """The room mapped long ago (its walls) plus its pillars written again from a drifted pose:
    (log-odds, origin, truth, drifted pose, scan from the truth)."""
    width, height, origin = 120, 90, (-1.7, -1.3)
    truth = np.array([1.3, 1.0, 0.3])
    drift_turn, drift_shift = 0.12, (0.32, -0.23)
    recent = transformed(SEGMENTS[4:], truth, drift_turn, drift_shift)   # the pillars and alcove, drifted
    occupied = ref.rasterize(SEGMENTS + recent, width, height, origin, CELL)
    drifted = np.array([truth[0] + drift_shift[0], truth[1] + drift_shift[1], truth[2] + drift_turn])
    return ref.log_odds_of(occupied), origin, truth, drifted, ref.segment_scan(SEGMENTS, truth, ANGLES, 8.0)


def cloud_at(center, rng, n=5, best=2):
    cloud = center + np.concatenate([rng.normal(0, 0.03, (n, 2)), rng.normal(0, 0.02, (n, 1))], 1)
    cloud[best] = center
    return cloud


def scores_at(log_odds, origin, scan, cloud):
    return np.array([ref.terms(log_odds, origin, CELL, PRM, scan, ANGLES, q)[0] for q in cloud])


def test_a_scan_that_fits_poorly_finds_the_old_map_and_the_cloud_moves_there(device):
    """The robot is back in a room it mapped long ago, but its pose has drifted
    (beyond the climb: 0.39 m, 6.9 deg); at its climbed pose the scan fits only the pillars it wrote again from the
    drifted poses (misfit > 0.3). The window's best pose is the reference's argmax (to float32),
    within a grid step of the truth; it scores clearly more than the climbed pose, so every
    particle of the run moves by the rigid correction (distances to the centre and yaw offsets kept);
    the witness run (not matching) is untouched and its misfit not written."""
    lo, origin, truth, drifted, scan = drifted_room()
    rng = np.random.default_rng(3)
    cloud = cloud_at(drifted, rng)
    scores = scores_at(lo, origin, scan, cloud)
    window = (0.6, 0.2)
    want = reference_loop(lo, origin, scan, cloud, scores, 0.3, 1.25, window)
    assert want[0] and want[2], "the scenario must search and move"
    search, misfit, closures, found, parts, before = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3,
                                                              margin=1.25, window=window)
    np.testing.assert_array_equal(search, [2, 0])
    np.testing.assert_array_equal(closures, [1, 0])
    assert misfit[0] == pytest.approx(want[1], abs=1e-5) and misfit[1] == -1.0
    np.testing.assert_allclose(found[0, :2], want[3][:2], atol=1e-4)
    assert abs(ref.angle_diff(found[0, 2], want[3][2])) < 1e-4
    assert np.abs(found[0, :2] - truth[:2]).max() <= LINEAR + 1e-6
    assert abs(ref.angle_diff(found[0, 2], truth[2])) <= ANGULAR + 1e-6
    b = int(np.argmax(scores))
    turn = found[0, 2] - before[0, b, 2]
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    np.testing.assert_allclose(parts[0, b], found[0], atol=1e-5)
    np.testing.assert_allclose(parts[0, :, :2] - parts[0, b, :2], (before[0, :, :2] - before[0, b, :2]) @ rot.T,
                               atol=1e-5)
    np.testing.assert_allclose(ref.angle_diff(parts[0, :, 2] - before[0, :, 2], turn), 0.0, atol=1e-5)
    np.testing.assert_array_equal(parts[1], before[1])


def test_the_margin_decides_and_the_trigger_gates(device):
    """Just above the reference's score ratio (window best / climbed best) the same scene is refused
    (searched, nothing moves), just below it is taken; a scan that fits (misfit under the trigger),
    a relocalising run and a run at an odometry gap's own search do not search at all."""
    lo, origin, truth, drifted, scan = drifted_room()
    cloud = cloud_at(drifted, np.random.default_rng(4))
    scores = scores_at(lo, origin, scan, cloud)
    window = (0.6, 0.2)
    _, _, _, pose = reference_loop(lo, origin, scan, cloud, scores, 0.3, 1.0, window)
    best = ref.terms(lo, origin, CELL, PRM, scan, ANGLES, pose)[0]
    ratio = best / scores.max()
    assert ratio > 1.3
    for margin, moves in ((ratio * 1.02, False), (ratio * 0.98, True)):
        search, _, closures, _, parts, before = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3,
                                                         margin=margin, window=window)
        assert search[0] == 1 + int(moves) and closures[0] == int(moves)
        assert np.array_equal(parts[0], before[0]) != moves
    misfit = 1.0 - scores.max() / ref.used_beams(scan, PRM).size
    for kw in (dict(trigger=misfit + 0.01), dict(trigger=0.3, reloc=3), dict(trigger=0.3, gap=1),
               dict(trigger=0.3, matching=0)):
        search, _, closures, _, parts, before = run_loop(device, lo, origin, scan, cloud, scores, margin=1.0,
                                                         window=window, **kw)
        assert search[0] == 0 and closures[0] == 0
        np.testing.assert_array_equal(parts, before)


def test_a_look_alike_without_a_clear_margin_is_refused(device):
    """Two copies of the room 7.1 m apart (a whole number of grid steps); the run stands in copy A,
    whose map lacks one pillar (not mapped yet), so its scan fits A poorly (misfit 0.16, over the
    trigger 0.15); copy B, complete and inside the window, explains the scan better (fit 0.99, over
    the acceptance bound) but by less than a quarter (ratio 1.17): with margin 1.25 nothing moves,
    while with margin 1.1 the cloud would jump 7.1 m onto the look-alike (what the margin is for)."""
    width, height, origin = 250, 80, (-1.2, -0.8)
    copy_b = transformed(SEGMENTS, (0.0, 0.0), 0.0, (7.1, 0.0))
    copy_a = SEGMENTS[:8] + SEGMENTS[12:]                  # the second pillar not mapped
    lo = ref.log_odds_of(ref.rasterize(copy_a + copy_b, width, height, origin, CELL))
    truth = np.array([1.3, 1.0, 0.3])
    scan = ref.segment_scan(SEGMENTS, truth, ANGLES, 8.0)
    cloud = cloud_at(truth, np.random.default_rng(5))
    scores = scores_at(lo, origin, scan, cloud)
    used = ref.used_beams(scan, PRM).size
    twin = ref.terms(lo, origin, CELL, PRM, scan, ANGLES, cloud[np.argmax(scores)] + [7.1, 0.0, 0.0])[0]
    assert 1 - scores.max() / used > 0.15 and twin / used > 0.85 and 1.1 < twin / scores.max() < 1.25
    window = (7.2, 0.05)
    for margin, moves in ((1.25, False), (1.1, True)):
        search, _, closures, found, parts, before = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.15,
                                                             margin=margin, window=window)
        assert search[0] == 1 + int(moves) and closures[0] == int(moves)
        if moves:
            assert np.abs(found[0, :2] - truth[:2] - [7.1, 0.0]).max() <= LINEAR + 1e-6
        else:
            np.testing.assert_array_equal(parts, before)


def ages_of(young_segments, old_segments, width, height, origin, young=3, old=500):
    """Wall ages (H, W) in scans: cells only ``young_segments`` cover are ``young``, the rest ``old``
    (a wall written long ago keeps its age when the last scans hit it again)."""
    recent = ref.rasterize(young_segments, width, height, origin, CELL) > 0
    settled = ref.rasterize(old_segments, width, height, origin, CELL) > 0
    return np.where(recent & ~settled, young, old)


def test_a_true_closure_is_still_taken_when_the_drifted_pillars_are_young(device):
    """The drifted room, with the pillars written again from the drifted poses 3 scans old and the
    room's walls 500: the window, scored against the walls older than 40 scans (the room as it was
    mapped), finds the true pose as the reference does, and the cloud moves there."""
    lo, origin, truth, drifted, scan = drifted_room()
    recent = transformed(SEGMENTS[4:], truth, 0.12, (0.32, -0.23))
    ages = ages_of(recent, SEGMENTS, lo.shape[1], lo.shape[0], origin)
    cloud = cloud_at(drifted, np.random.default_rng(3))
    scores = scores_at(lo, origin, scan, cloud)
    window = (0.6, 0.2)
    want = reference_loop(lo, origin, scan, cloud, scores, 0.3, 1.25, window, ages=ages, settle=40)
    assert want[0] and want[2], "the scenario must search and move"
    search, _, closures, found, _, _ = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3, margin=1.25,
                                                window=window, ages=ages, settle=40)
    assert search[0] == 2 and closures.tolist() == [1, 0]
    np.testing.assert_allclose(found[0, :2], want[3][:2], atol=1e-4)
    assert np.abs(found[0, :2] - truth[:2]).max() <= LINEAR + 1e-6
    assert abs(ref.angle_diff(found[0, 2], truth[2])) <= ANGULAR + 1e-6


COPY_TURN, COPY_SHIFT = 0.15, (0.2, 0.1)


def turned_copy_scene():
    """Right after a right closure: the robot stands at the true pose; the map holds two of the
    room's walls, mapped long ago (the scan sees more: it fits poorly), and a copy of the whole room
    turned by 0.15 rad about the robot and shifted by (0.2, 0.1) m, written by the last scans from
    drifted poses. At the pose moved by that much the scan fits the copy: (log-odds, origin, truth,
    scan, ages)."""
    width, height, origin = 120, 90, (-1.7, -1.3)
    truth = np.array([1.3, 1.0, 0.3])
    old = SEGMENTS[:2]
    copy = transformed(SEGMENTS, truth, COPY_TURN, COPY_SHIFT)
    lo = ref.log_odds_of(ref.rasterize(old + copy, width, height, origin, CELL))
    return lo, origin, truth, ref.segment_scan(SEGMENTS, truth, ANGLES, 8.0), ages_of(copy, old, width, height, origin)


@pytest.mark.parametrize("settle, moves", [(0, True), (2, True), (3, False), (40, False)])
def test_a_turned_copy_written_by_the_last_scans_is_refused(device, settle, moves):
    """The turned copy (3 scans old) explains the scan far better than the true pose's old walls
    (ratio > 1.25): scored against every wall (``settle`` 0, or walls of age 3 counted as settled
    with ``settle`` 2) the cloud moves onto the copy, as the reference says; with
    the copy's walls left out (``settle`` >= 3) the old walls alone prefer the true pose, the
    window's best is the centre's neighbour and nothing moves."""
    lo, origin, truth, scan, ages = turned_copy_scene()
    cloud = cloud_at(truth, np.random.default_rng(6))
    scores = scores_at(lo, origin, scan, cloud)
    used = ref.used_beams(scan, PRM).size
    assert 1 - scores.max() / used > 0.3
    window = (0.3, 0.2)
    want = reference_loop(lo, origin, scan, cloud, scores, 0.3, 1.25, window, ages=ages, settle=settle)
    assert want[0] and want[2] == moves
    search, _, closures, found, parts, before = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3,
                                                         margin=1.25, window=window, ages=ages, settle=settle)
    assert search[0] == 1 + int(moves) and closures[0] == int(moves)
    np.testing.assert_allclose(found[0, :2], want[3][:2], atol=1e-4)
    assert abs(ref.angle_diff(found[0, 2], want[3][2])) < 1e-4
    if moves:
        assert np.abs(found[0, :2] - truth[:2] - COPY_SHIFT).max() <= LINEAR + 1e-6
        assert abs(ref.angle_diff(found[0, 2], truth[2] + COPY_TURN)) <= ANGULAR + 1e-6
    else:
        np.testing.assert_array_equal(parts, before)


def test_ages_wrap_modulo_the_uint16_clock(device):
    """The clock past 2^16 (65540): the copy's walls, written 3 scans before, carry the stamp 1; their
    age is the clock minus the stamp modulo 2^16 (3: young, the copy refused with ``settle`` 40 and
    taken with ``settle`` 2), not the raw difference (65539: old)."""
    global NOW
    lo, origin, truth, scan, ages = turned_copy_scene()
    cloud = cloud_at(truth, np.random.default_rng(6))
    scores = scores_at(lo, origin, scan, cloud)
    saved = NOW
    try:
        NOW = 65536 + 4
        for settle, taken in ((40, 0), (2, 1)):
            _, _, closures, _, _, _ = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3, margin=1.25,
                                               window=(0.3, 0.2), ages=ages, settle=settle)
            assert closures[0] == taken
    finally:
        NOW = saved


def test_a_closure_takes_the_young_walls_out_of_the_runs_maps(device):
    """The true closure of the drifted room with ``forget``: the drifted pillars (3 scans old) are
    taken out of the run's map (log-odds to the threshold's min with 0, as the reference says) and
    the room's walls (500 scans old) stay; the witness run's map is untouched; without ``forget``
    the map is left as it was. A search that moves nothing forgets nothing."""
    lo, origin, truth, drifted, scan = drifted_room()
    recent = transformed(SEGMENTS[4:], truth, 0.12, (0.32, -0.23))
    ages = ages_of(recent, SEGMENTS, lo.shape[1], lo.shape[0], origin)
    cloud = cloud_at(drifted, np.random.default_rng(3))
    scores = scores_at(lo, origin, scan, cloud)
    young = (lo > THRESHOLD) & (ages <= 40)
    assert young.sum() > 30
    want = np.where(young, min(0.0, THRESHOLD), lo).astype(np.float32)
    for forget in (False, True):
        _, _, closures, _, _, _ = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3, margin=1.25,
                                           window=(0.6, 0.2), ages=ages, settle=40, forget=forget)
        assert closures[0] == 1
        occ = LAST["occupancy"].numpy().reshape(2, *lo.shape)
        np.testing.assert_array_equal(occ[1], lo.astype(np.float32))
        np.testing.assert_array_equal(occ[0], want if forget else lo.astype(np.float32))
    _, _, closures, _, _, _ = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3, margin=10.0,
                                       window=(0.6, 0.2), ages=ages, settle=40, forget=True)
    assert closures[0] == 0
    np.testing.assert_array_equal(LAST["occupancy"].numpy().reshape(2, *lo.shape)[0], lo.astype(np.float32))


def test_the_old_walls_must_prefer_the_pose_too(device):
    """The room mapped exactly, two of its walls 500 scans old and the rest (pillars, alcove, the other
    walls) written 3 scans before; the run stands 0.3 m off along y. The window's best against the old
    walls is the true pose, which the whole map prefers 2.1 times and the old walls only 1.4 times:
    with a margin between the two ratios the move is refused (the old walls do not prefer it clearly
    enough; a test on the whole map alone would take it), with a margin under both it is taken."""
    width, height, origin = 120, 90, (-1.7, -1.3)
    truth = np.array([1.3, 1.0, 0.3])
    lo = ref.log_odds_of(ref.rasterize(SEGMENTS, width, height, origin, CELL))
    scan = ref.segment_scan(SEGMENTS, truth, ANGLES, 8.0)
    ages = ages_of(SEGMENTS[2:], SEGMENTS[:2], width, height, origin)
    cloud = cloud_at(truth + [0.0, 0.3, 0.0], np.random.default_rng(7))
    scores = scores_at(lo, origin, scan, cloud)
    window = (0.4, 0.1)
    center = cloud[int(np.argmax(scores))].astype(np.float32).astype(np.float64)
    old = settled_map(lo, ages, 40)
    pose, best_old = reference_search(old, origin, scan, center, window)
    r_old = best_old / ref.terms(old, origin, CELL, PRM, scan, ANGLES, center)[0]
    r_all = ref.terms(lo, origin, CELL, PRM, scan, ANGLES, pose)[0] / scores.max()
    assert 1.2 < r_old < r_all / 1.2
    for margin, moves in ((math.sqrt(r_old * r_all), False), (r_old / 1.1, True)):
        want = reference_loop(lo, origin, scan, cloud, scores, 0.3, margin, window, ages=ages, settle=40)
        assert want[0] and want[2] == moves
        search, _, closures, found, parts, before = run_loop(device, lo, origin, scan, cloud, scores, trigger=0.3,
                                                             margin=margin, window=window, ages=ages, settle=40)
        assert search[0] == 1 + int(moves) and closures[0] == int(moves)
        if moves:
            assert np.abs(found[0, :2] - truth[:2]).max() <= LINEAR + 1e-6
        else:
            np.testing.assert_array_equal(parts, before)


def refresh(device, occupancy, since, bbox, clock, settle, maps_per_run=2):
    """launch_age_refresh on NumPy arrays: the stamps after it."""
    maps = occupancy.shape[0]
    out = wp.array(since, dtype=wp.uint16, device=device)
    launch_age_refresh(wp.array(occupancy, dtype=wp.float32, device=device), out,
                       wp.array(bbox, dtype=wp.int32, device=device), wp.array(clock, dtype=wp.int32, device=device),
                       settle=settle, threshold=THRESHOLD, maps_per_run=maps_per_run, width=occupancy.shape[1] // 4,
                       height=4, device=device)
    assert maps == out.shape[0]
    return out.numpy()


def test_the_age_refresh_restamps_only_old_walls_inside_the_box(device):
    """Against NumPy: a wall (log-odds above the threshold) inside its map's box whose age (clock -
    stamp modulo 2^16) exceeds ``settle`` takes the stamp ``clock - settle - 1`` (modulo 2^16: old,
    by one scan); young walls, free or unknown cells and cells outside the box keep theirs. Each
    map reads its own run's clock (two runs of two maps)."""
    rng = np.random.default_rng(4)
    width, settle = 7, 10
    occupancy = np.where(rng.random((4, 4 * width)) < 0.5, 2.0, rng.choice([-1.0, 0.0], (4, 4 * width)))
    occupancy = occupancy.astype(np.float32)
    since = rng.integers(0, 65536, (4, 4 * width)).astype(np.uint16)
    clock = np.array([5, 70000], np.int32)                   # run 0: early (nothing can be old by much)
    since[2:, :6] = (clock[1] - np.arange(6)) % 65536            # run 1: six young walls ...
    occupancy[2:, :6] = 2.0
    since[2:, 6] = (clock[1] - settle - 1) % 65536               # ... and one just old
    bbox = np.array([[0, 0, 6, 3], [1, 1, 5, 2], [0, 0, 6, 3], [2, 0, 6, 2]], np.int32)
    got = refresh(device, occupancy, since, bbox, clock, settle)
    want = since.copy()
    for row in range(4):
        now = int(clock[row // 2])
        for c in range(4 * width):
            x, y = c % width, c // width
            inside = bbox[row, 0] <= x <= bbox[row, 2] and bbox[row, 1] <= y <= bbox[row, 3]
            age = (now - int(since[row, c])) % 65536
            if inside and occupancy[row, c] > THRESHOLD and age > settle:
                want[row, c] = (now - settle - 1) % 65536
    assert (want != since).sum() > 10                            # the test restamps something
    np.testing.assert_array_equal(got, want)
    placeholder = wp.zeros((1, 1), dtype=wp.uint16, device=device)
    launch_age_refresh(wp.array(occupancy, dtype=wp.float32, device=device), placeholder,
                       wp.array(bbox, dtype=wp.int32, device=device), wp.array(clock, dtype=wp.int32, device=device),
                       settle=settle, threshold=THRESHOLD, maps_per_run=2, width=width, height=4, device=device)
    assert placeholder.numpy().tolist() == [[0]]                 # no ages kept: nothing written


def judged_young(device, occupancy, since, clock, settle):
    """Cells loop_settle_kernel takes out of the map (young walls) of run 0's map row 0."""
    settled = wp.zeros((1, occupancy.shape[1]), dtype=wp.float32, device=device)
    wp.launch(loop_settle_kernel, dim=(1, 4), device=device,
              inputs=[wp.array([1], dtype=wp.int32, device=device), wp.array([0], dtype=wp.int32, device=device),
                      wp.array(occupancy, dtype=wp.float32, device=device),
                      wp.array(since, dtype=wp.uint16, device=device),
                      wp.array([clock], dtype=wp.int32, device=device), settle, THRESHOLD, occupancy.shape[1] // 4,
                      settled])
    return settled.numpy()[0] != occupancy[0]


@pytest.mark.parametrize("settle", [40, 30000])
def test_walls_older_than_the_uint16_clock_stay_old(device, settle):
    """A log longer than 2^16 scans: walls become walls at known scans of the clock (stamped as the
    map update stamps them, modulo 2^16), the clock advances one scan an entry (its fastest) with
    the engine's refresh every AGE_REFRESH_SCANS entries; at the end the age test must call young
    exactly the walls at most ``settle`` scans old. Among them a wall 65536 + 5 scans old, which
    the bare modulo reads as 5 scans old: without the refresh (asserted) it is taken for young."""
    width = 8
    end = 3 * 65536 + 1000
    born = [3, 200, end - 65536 - 5, end - 65536 + settle + 1, 65536 + 17, end - 2 * AGE_REFRESH_SCANS,
            end - settle - 1, end - settle, end - 3, end]
    occupancy = np.zeros((1, 4 * width), np.float32)
    for refreshed in (True, False):
        since = np.zeros((1, 4 * width), np.uint16)
        occ = occupancy.copy()
        bbox = np.array([[0, 0, width - 1, 3]], np.int32)
        todo = sorted(enumerate(born), key=lambda item: item[1])
        marks = list(range(AGE_REFRESH_SCANS, end + 1, AGE_REFRESH_SCANS)) + [end]
        for t in marks:
            while todo and todo[0][1] <= t:                      # walls born by scan t, stamped then
                cell, b = todo.pop(0)
                occ[0, cell] = 2.0
                since[0, cell] = b % 65536
            if refreshed and t % AGE_REFRESH_SCANS == 0:
                since = refresh(device, occ, since, bbox, np.array([t], np.int32), settle, maps_per_run=1)
        young = judged_young(device, occ, since, end, settle)
        truth = np.zeros(4 * width, bool)
        truth[:len(born)] = [end - b <= settle for b in born]
        if refreshed:
            np.testing.assert_array_equal(young, truth)
        else:
            assert young[2] and not truth[2]                     # 65541 scans old, read as 5
