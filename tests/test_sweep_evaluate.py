"""Sweep evaluation: rigid alignment, relocalization logic, map consistency, per-hijack metrics."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.sweep import evaluate as ev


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
    np.testing.assert_allclose(ev.path_distance(xy, jumps), [0, 5, 6, 6, 7, 7, 7])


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
