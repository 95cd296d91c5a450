"""Sweep evaluation: rigid alignment, relocalization logic, map consistency, per-hijack metrics."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.evaluation import metrics as ev
from magslam_warp.recording import path_distance


def test_rigid_fit_recovers_a_known_transform():
    rng = np.random.default_rng(4)
    src = rng.uniform(-10, 10, (200, 2))
    true = ev.Rigid2D(2.4, -3.0, 7.5)
    got = ev.rigid_fit(src, true.apply_xy(src))
    assert got.theta == pytest.approx(2.4, abs=1e-12)
    assert (got.tx, got.ty) == pytest.approx((-3.0, 7.5), abs=1e-9)
    noisy = ev.rigid_fit(src, true.apply_xy(src) + rng.normal(0, 0.05, src.shape))
    assert noisy.theta == pytest.approx(2.4, abs=2e-3)           # ~0.05 / (10 * sqrt(200)) rad
    assert (noisy.tx, noisy.ty) == pytest.approx((-3.0, 7.5), abs=0.02)


def test_rigid_fit_on_a_straight_line_and_a_standing_robot():
    line = np.stack([np.linspace(0, 5, 20), np.zeros(20)], axis=1)
    true = ev.Rigid2D(-1.0, 1.0, 2.0)
    got = ev.rigid_fit(line, true.apply_xy(line))
    assert got.theta == pytest.approx(-1.0, abs=1e-12)
    still = np.zeros((5, 2))
    got = ev.rigid_fit(still, true.apply_xy(still), np.full(5, 0.2), np.full(5, 0.2 - 1.0))
    assert got.theta == pytest.approx(-1.0) and (got.tx, got.ty) == pytest.approx((1.0, 2.0))
    assert ev.rigid_fit(np.zeros((0, 2)), np.zeros((0, 2))) == ev.Rigid2D()


def test_apply_poses_wraps_yaw():
    out = ev.Rigid2D(np.pi / 2, 0, 0).apply_poses(np.array([[1.0, 0.0, 3.0]]))
    np.testing.assert_allclose(out[0, :2], [0, 1], atol=1e-12)
    assert out[0, 2] == pytest.approx(3.0 + np.pi / 2 - 2 * np.pi)


def reloc(pos, yaw=None, *, hold=3, budget=10, it=None):
    pos = np.asarray(pos, float)
    yaw = np.zeros_like(pos) if yaw is None else np.asarray(yaw, float)
    it = np.arange(pos.size) if it is None else np.asarray(it)
    return ev.relocalization_iteration(it, pos, yaw, position_threshold_m=0.5, yaw_threshold_deg=15,
                                       hold_steps=hold, budget=budget)


def test_relocalization_first_holding_iteration():
    assert reloc([3, 2, 0.4, 0.6, 0.1, 0.1, 0.1, 0.1]) == 4     # 2 starts a hold that breaks at 3
    assert reloc([3, 3, 3, 3, 3, 3]) is None                    # never
    assert reloc([1, 0.5, 0.5, 0.5, 9]) == 1                    # thresholds are inclusive
    assert reloc([1, 0.5000001, 0.5, 0.5, 0.5]) == 2
    assert reloc([0.1, 0.1, 0.1], yaw=[20, 15, 15], hold=2) == 1  # yaw counts too
    assert reloc([0.1, 0.1, 0.1], yaw=[20, 15.01, 15], hold=2) == 2


def test_relocalization_short_tail_and_budget():
    assert reloc([3, 3, 0.1, 0.1], hold=5) == 2                 # fewer than H left: all of them
    assert reloc([3, 3, 0.1, 0.9], hold=5) is None
    assert reloc([3, 3, 3, 0.1, 0.1, 0.1], hold=3, budget=2) is None   # hold starts too late
    assert reloc([3, 3, 0.1, 0.1, 0.1], hold=3, budget=2) == 2
    assert reloc([0.1, 0.1], it=[10, 11], hold=3, budget=12) == 10     # curves with gaps: true numbers
    assert reloc([], hold=3) is None


def box_map(shift=(0, 0), size=(60, 80)):
    """An L-shaped wall outline (log-odds 3) in a map of 0.1 m cells."""
    occ = np.zeros(size, np.float32)
    r0, c0 = 10 + shift[0], 10 + shift[1]
    occ[r0, c0:c0 + 40] = 3
    occ[r0:r0 + 30, c0] = 3
    occ[r0 + 30, c0:c0 + 15] = 3
    return occ


GRID = ev.Grid(0.0, 0.0, 0.1, 80, 60)


def test_map_consistency_identical_rotated_and_displaced_duplicate():
    ref = box_map() > 0
    assert ev.map_consistency(box_map(), GRID, ev.Rigid2D(), ref, GRID) == 1.0
    # the estimate in another frame, with the alignment that maps it back: still consistent
    t = ev.Rigid2D(0.7, 1.0, -2.0)
    rows, cols = np.nonzero(ref)
    pts = t.apply_xy(GRID.centers(rows, cols))
    occ, grid = ev.endpoint_map(pts, 0.1)
    inv = ev.rigid_fit(pts, GRID.centers(rows, cols))
    score = ev.map_consistency(np.where(occ, 3.0, 0.0), grid, inv, ref, GRID)
    assert score > 0.97
    # part of the map mapped a second time, 1.5 m off (Fig. 7a): the duplicate is inconsistent
    dup = box_map() + box_map(shift=(15, 0)) * (np.arange(80)[None, :] < 25)
    score = ev.map_consistency(dup, GRID, ev.Rigid2D(), ref, GRID)
    n_all = int((dup > 0).sum())
    n_dup = int(((box_map(shift=(15, 0)) > 0) & (np.arange(80)[None, :] < 25) & ~(box_map() > 0)).sum())
    assert score < 0.8
    # within 2 cells of the reference counts as consistent; the duplicate is 15 cells away
    assert score == pytest.approx(1 - n_dup / n_all, abs=0.05)
    assert ev.map_consistency(np.zeros((5, 5)), GRID, ev.Rigid2D(), ref, GRID) is None


def test_dilate_radius():
    m = np.zeros((9, 9), bool)
    m[4, 4] = True
    d = ev.dilate(m, 2)
    assert d.sum() == 13 and d[4, 6] and d[2, 4] and not d[2, 2]


def test_path_distance_skips_hijack_jumps_and_nans():
    xy = np.array([[0, 0], [3, 4], [3, 5], [100, 100], [100, 101], [np.nan, np.nan], [100, 103]], float)
    jumps = np.array([0, 0, 0, 1, 0, 0, 0], bool)
    np.testing.assert_allclose(path_distance(xy, jumps), [0, 5, 6, 6, 7, 7, 7])


def test_evaluate_hijacks_perfect_and_displaced_runs():
    T, h = 200, 120
    truth_slam = np.stack([np.arange(T) * 0.1, np.zeros(T), np.zeros(T)], axis=1)
    world = ev.Rigid2D(0.5, 4.0, -2.0)
    ref = world.apply_poses(truth_slam)
    est = truth_slam.copy()
    est[h:h + 10, 1] += 3.0                       # relocalizes after 10 iterations
    th = ev.Thresholds(0.5, 15.0, 20, 40)
    align, (out,), ate = ev.evaluate_hijacks(est, np.arange(T), [h], ref, th)
    assert align.theta == pytest.approx(0.5) and (align.tx, align.ty) == pytest.approx((4.0, -2.0))
    m = out.metrics
    assert m["loop_closed"] and m["iterations_to_relocalize"] == 10
    assert m["final_position_error_m"] == pytest.approx(0, abs=1e-9) and m["post_hijack_iterations"] == 80
    assert ate == pytest.approx(np.sqrt(10 * 9 / T))
    np.testing.assert_array_equal(out.curve["iteration"], np.arange(80))
    np.testing.assert_allclose(out.curve["position_error_m"][:10], 3.0)
    lost = truth_slam.copy()
    lost[h:, 1] += 3.0
    _, (out,), _ = ev.evaluate_hijacks(lost, np.arange(T), [h], ref, th)
    assert not out.metrics["loop_closed"] and out.metrics["iterations_to_relocalize"] is None
    assert out.metrics["post_hijack_median_error_m"] == pytest.approx(3.0)


def test_evaluate_hijacks_several_hijacks_and_missing_reference():
    T = 300
    est = np.stack([np.arange(T) * 0.1, np.zeros(T), np.zeros(T)], axis=1)
    ref = est.copy()
    ref[150:160] = np.nan                         # reference missing: left out of the curve
    est[200:, 2] += np.radians(30)                # yaw wrong after the second hijack
    th = ev.Thresholds(0.5, 15.0, 20, 40)
    _, (a, b), _ = ev.evaluate_hijacks(est, np.arange(T), [100, 200], ref, th)
    assert a.metrics["post_hijack_iterations"] == 100 and a.curve["iteration"].size == 90
    assert 50 not in a.curve["iteration"] and a.metrics["iterations_to_relocalize"] == 0
    assert not b.metrics["loop_closed"] and b.metrics["final_yaw_error_deg"] == pytest.approx(30)
    align, evals, ate = ev.evaluate_hijacks(est, np.arange(T), [100], None, th)
    assert align is None and ate is None and evals[0].metrics["loop_closed"] is None


# --- memoised reference maps -------------------------------------------------------------------
def plain_reference_map(recording, steps, poses, cell_size, radius):
    """The old executor computation, written out step by step and beam by beam (plain NumPy)."""
    pts = []
    for s, p in zip(steps, poses):
        if not np.all(np.isfinite(p)):
            continue
        for b, a in zip(recording.ranges[s].astype(float), recording.beam_angles.astype(float)):
            if np.isfinite(b) and recording.range_min <= b < recording.range_max:
                pts.append((p[0] + b * np.cos(p[2] + a), p[1] + b * np.sin(p[2] + a)))
    pts = np.array(pts)
    lo = np.floor(pts.min(axis=0) / cell_size) - 4
    hi = np.floor(pts.max(axis=0) / cell_size) + 5
    grid = ev.Grid(float(lo[0] * cell_size), float(lo[1] * cell_size), cell_size,
                   int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    occ = np.zeros((grid.height, grid.width), bool)
    for x, y in pts:
        occ[int(np.floor((y - grid.origin_y) / cell_size)), int(np.floor((x - grid.origin_x) / cell_size))] = True
    near = np.zeros_like(occ)
    for r, c in zip(*np.nonzero(occ)):
        for dr in range(-radius, radius + 1):
            for dc in range(-radius, radius + 1):
                if dr * dr + dc * dc <= radius * radius and 0 <= r + dr < occ.shape[0] and 0 <= c + dc < occ.shape[1]:
                    near[r + dr, c + dc] = True
    return occ, near, grid


def scan_recording(steps=40, seed=3):
    from test_sweep_fakes import hallway

    rec = hallway(steps)
    rng = np.random.default_rng(seed)
    rec.ranges[:] = rng.uniform(0.0, 9.0, rec.ranges.shape).astype(np.float32)   # some < min, some >= max
    rec.ranges[rng.random(rec.ranges.shape) < 0.05] = np.nan
    return rec


def test_reference_map_equals_the_plain_computation():
    rec = scan_recording()
    steps = np.concatenate([np.arange(0, 15), np.arange(25, 40)])
    poses = rec.pose[steps].astype(float)
    poses[3] = np.nan                                         # unknown reference pose: skipped
    got = ev.reference_map(rec, steps, poses, 0.1)
    occ, near, grid = plain_reference_map(rec, steps, poses, 0.1, ev.CONSISTENCY_RADIUS_CELLS)
    assert got.grid == grid
    np.testing.assert_array_equal(got.occupied, occ)
    np.testing.assert_array_equal(got.near, near)
    assert 300 < occ.sum() < near.sum()                      # the test map is not trivial
    # the score from the memoised map equals map_consistency on the plain map
    est = np.where(near, 3.0, 0.0) * (np.arange(grid.width)[None, :] % 3 > 0)
    est[:5] = 3.0                                             # some cells off the reference walls
    t = ev.Rigid2D(0.01, 0.02, -0.03)
    want = ev.map_consistency(est, grid, t, occ, grid)
    assert ev.consistency_with_near(est, grid, t, got.near, got.grid) == want
    assert 0.3 < want < 1.0


def test_reference_map_memo_is_keyed_by_content_and_recording(monkeypatch):
    rec, other = scan_recording(), scan_recording(seed=4)
    steps = np.arange(30)
    poses = rec.pose[steps].astype(float)
    before = ev.reference_map_stats()
    a = ev.reference_map(rec, steps, poses, 0.1)
    assert ev.reference_map(rec, steps.copy(), poses.copy(), 0.1) is a          # same bytes: a hit
    moved = poses.copy()
    moved[7, 0] += 1e-12                                                         # one pose, one ulp-ish
    assert ev.reference_map(rec, steps, moved, 0.1) is not a
    assert ev.reference_map(rec, steps, poses, 0.2).grid.cell_size == 0.2
    assert ev.reference_map(rec, steps, poses, 0.1, radius_cells=1).radius_cells == 1
    b = ev.reference_map(other, steps, poses, 0.1)                              # other scans
    import copy
    assert ev.reference_map(copy.deepcopy(rec), steps, poses, 0.1) is a        # same scans, reloaded
    assert b is not a and not (b.occupied.shape == a.occupied.shape and np.array_equal(b.occupied, a.occupied))
    after = ev.reference_map_stats()
    assert (after["hits"] - before["hits"], after["misses"] - before["misses"]) == (2, 5)
    with pytest.raises(ValueError):
        a.near[0, 0] = True                                                      # shared: read-only
    monkeypatch.setattr(ev, "REFERENCE_MAP_CACHE_ENTRIES", 2)
    for k in range(4):
        ev.reference_map(rec, steps[:10 + k], poses[:10 + k], 0.1)
    assert len(ev._reference_maps) == 2
    assert ev.reference_map(rec, steps[:13], poses[:13], 0.1) is ev.reference_map(rec, steps[:13], poses[:13], 0.1)


def test_run_task_records_equal_the_unmemoised_computation(monkeypatch):
    """Records with memoised reference maps equal those of the old per-run computation."""
    from magslam_warp.sweep import tasks as ex
    from magslam_warp.sweep.plan import RecordingSource, SweepConfig, plan_recording
    from test_sweep_fakes import FAKE_ENGINE, FakeFilterConfig, hallway

    def fresh(recording, steps, poses, cell_size, radius_cells=ev.CONSISTENCY_RADIUS_CELLS):
        occ, grid = ev.endpoint_map(ev.laser_endpoints(recording, steps, poses), float(cell_size))
        return ev.ReferenceMap(occ, ev.dilate(occ, radius_cells), grid, radius_cells)

    cfg = SweepConfig(seeds=(0, 1), hijacks=2, hijack_gap=20, hijack_rule="even", hold_steps=10, batch_runs=3, filter=FakeFilterConfig())
    out = {}
    for memo in (False, True):
        with monkeypatch.context() as m:
            if not memo:
                m.setattr(ev, "reference_map", fresh)
            recs = []
            for name, rec in (("hall", hallway(150)), ("nopose", hallway(150, with_pose=False)),
                              ("marked", hallway(150, hijack_at=(90,)))):
                src = RecordingSource(name, f"{name}.txt", "text", "0" * 64)
                plan = plan_recording(src, rec, cfg if name != "marked" else SweepConfig(**{**cfg.__dict__, "hijacks": "marked"}))
                for task in ex.make_tasks(plan, cfg, set()):
                    recs += [{k: v for k, v in r.items() if k != "elapsed_s"}
                             for r in ex.run_task(task, rec, engine=FAKE_ENGINE).records]
            out[memo] = recs
    assert len(out[True]) == 2 * 2 * 2 * 2 + 2 * 2
    assert all(r["map_consistency"] is not None for r in out[True] if r["reference"] != "none")
    assert out[True] == out[False]


def test_relocalized_on_map_compares_with_the_parent_run_not_the_reference():
    from magslam_warp.evaluation.metrics import Thresholds, relocalized_on_map

    steps = np.arange(100)
    parent = np.column_stack([np.arange(100) * 0.1, np.zeros(100), np.zeros(100)])
    fork_steps = np.concatenate([steps[:40], steps[60:]])             # gap of 20 steps after entry 40
    fork = parent[fork_steps].copy()
    fork[40:45, 0] += 3.0                                              # off for 5 iterations, then on the parent
    th = Thresholds(position_m=0.5, yaw_deg=15.0, hold_steps=10, budget=20)
    assert relocalized_on_map(fork, fork_steps, 40, fork_steps.size, parent, steps, th) == (True, 5)
    fork[40:, 1] += 0.8                                                # 0.8 m beside the parent's estimate
    assert relocalized_on_map(fork, fork_steps, 40, fork_steps.size, parent, steps, th) == (False, None)
