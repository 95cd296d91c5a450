"""Solvable hijack points: the rule on a synthetic recording that revisits part of its ground.

The robot drives a closed 20 m corridor from x = 1 to x = 9 (a dead end it never passed: x = 9
to 19 stays unseen except by the far beams), turns in place and drives back to x = 1. With a gap
of 20 steps the early points drop it 2 m ahead, onto ground it has not reached, where the
first scan's end points fall on walls it never saw; points on the way back drop it on ground it
has driven.
"""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording
from magslam_warp.sweep.plan import RecordingSource, SweepConfig, hijack_scorer, plan_recording
from magslam_warp.sweep.solvable import NEVER, SolvableRule, replay_map, spread_points
from test_sweep_fakes import FakeFilterConfig

HALF_WIDTH = 1.0
BEAMS = np.linspace(-np.pi / 2, np.pi / 2, 37)


def _cast(x, y, yaw, walls_x=(0.0, 20.0)):
    """Ranges from (x, y, yaw) in the box [0, 20] x [-1, 1] (exact, no noise)."""
    out = []
    for a in BEAMS:
        th = yaw + a
        c, s = np.cos(th), np.sin(th)
        best = 30.0
        if abs(s) > 1e-9:
            for wy in (-HALF_WIDTH, HALF_WIDTH):
                t = (wy - y) / s
                if t > 0:
                    best = min(best, t)
        if abs(c) > 1e-9:
            for wx in walls_x:
                t = (wx - x) / c
                if t > 0:
                    best = min(best, t)
        out.append(best)
    return out


def out_and_back(step_m=0.1, turn_at=9.0) -> Recording:
    xs = np.arange(1.0, turn_at, step_m)
    poses = [(x, 0.0, 0.0) for x in xs] + [(turn_at, 0.0, np.pi / 2), (turn_at, 0.0, -np.pi)]
    poses += [(x, 0.0, -np.pi) for x in xs[::-1]]
    poses = np.array(poses)
    ranges = np.array([_cast(*p) for p in poses], np.float32)
    n = len(poses)
    control = np.tile([0.1, 1.0, 0.0], (n, 1)).astype(np.float32)
    mag = np.stack([20 + 3 * np.sin(poses[:, 0] * 2.0), np.full(n, 5.0), np.zeros(n)], axis=1)
    return Recording(time=np.arange(n) * 0.1, ranges=ranges, beam_angles=BEAMS.astype(np.float32),
                     range_min=0.05, range_max=6.0, no_return=30.0, control=control, mag=mag,
                     pose=poses, pose_kind="ground_truth")


def cfg(**kw) -> SweepConfig:
    kw.setdefault("filter", FakeFilterConfig())
    return SweepConfig(**kw)


def src() -> RecordingSource:
    return RecordingSource("oab", "oab.txt", "text", "0" * 64)


def test_replay_marks_first_hits_and_free_cells():
    rec = out_and_back()
    rmap = replay_map(rec, 0.1, 8.0)
    # the wall beside the start is hit at step 0; the far dead end (x = 20) only by the beam straight ahead
    assert rmap.hit_before(np.array([[1.0, HALF_WIDTH + 0.02]]), 1)[0]
    assert not rmap.hit_before(np.array([[15.0, HALF_WIDTH + 0.02]]), rec.step_count)[0]
    row, col, _ = rmap.cells(np.array([[1.45, 0.45]]))
    assert rmap.first_free[row[0], col[0]] == 0          # the 45 deg beam crosses it at once
    assert rmap.endpoint_first_hit[rmap.scored].max() < NEVER


def _replay_reference(rec: Recording, cell: float, cast_range: float):
    """(first_hit before the 3 x 3 spread, first_free, scored) of a replay, one step at a time."""
    from magslam_warp.sweep.solvable import FREE_REACH_M

    pose = rec.pose.astype(np.float64)
    have = np.all(np.isfinite(pose), axis=1)
    reach = min(cast_range, rec.range_max) + 2 * cell
    lo, hi = pose[have, :2].min(axis=0) - reach, pose[have, :2].max(axis=0) + reach
    origin = np.floor(lo / cell) * cell
    w = int(np.ceil((hi[0] - origin[0]) / cell)) + 1
    h = int(np.ceil((hi[1] - origin[1]) / cell)) + 1
    hit = np.full((h, w), NEVER, np.int64)
    free = np.full((h, w), NEVER, np.int64)
    scored = np.zeros(rec.ranges.shape, bool)
    ds = np.arange(cell, FREE_REACH_M + 1e-9, cell)

    def mark(grid, x, y, step):
        col, row = np.floor((x - origin[0]) / cell).astype(np.int64), np.floor((y - origin[1]) / cell).astype(np.int64)
        for r_, c_ in zip(row, col):
            if 0 <= r_ < h and 0 <= c_ < w:
                grid[r_, c_] = min(grid[r_, c_], step)

    for t in range(rec.step_count):
        for k, angle in enumerate(rec.beam_angles.astype(np.float64)):
            r = float(rec.ranges[t, k])
            if not (have[t] and np.isfinite(r) and rec.range_min <= r < rec.range_max):
                continue
            scored[t, k] = r < cast_range
            c, s = np.cos(pose[t, 2] + angle), np.sin(pose[t, 2] + angle)
            mark(hit, np.array([pose[t, 0] + r * c]), np.array([pose[t, 1] + r * s]), t)
            back = r - ds
            back = back[(back > 0) & (back >= r - FREE_REACH_M)]
            mark(free, pose[t, 0] + back * c, pose[t, 1] + back * s, t)
    return hit, free, scored


@pytest.mark.parametrize("chunk", [1, 7, 16, 256])
def test_replay_equals_a_step_by_step_replay_for_any_chunk(chunk):
    """The chunked replay (valid beams only, cells crossed by an earlier chunk dropped) gives the
    maps of one step at a time, on a recording with missing poses and invalid returns."""
    from magslam_warp.sweep.solvable import _min_filter

    rec = out_and_back(step_m=0.25)
    ranges = rec.ranges.copy()
    ranges[3, ::4] = np.nan                               # invalid returns
    ranges[5, ::3] = 0.01                                 # below range_min
    ranges[9, 1::2] = 7.0                                 # at or over range_max: no return
    pose = rec.pose.copy()
    pose[11] = np.nan                                     # a step without its pose
    rec = Recording(time=rec.time, ranges=ranges, beam_angles=rec.beam_angles, range_min=rec.range_min,
                    range_max=rec.range_max, no_return=rec.no_return, control=rec.control, mag=rec.mag,
                    pose=pose, pose_kind="ground_truth")
    hit, free, scored = _replay_reference(rec, 0.1, 4.5)
    rmap = replay_map(rec, 0.1, 4.5, chunk=chunk)
    np.testing.assert_array_equal(rmap.first_free, free)
    np.testing.assert_array_equal(rmap.first_hit, _min_filter(hit, 1))
    np.testing.assert_array_equal(rmap.scored, scored)
    assert (free < NEVER).sum() > 500 and np.unique(free[free < NEVER]).size > 20   # many cells, many steps


def test_first_at_keeps_the_earliest_step_of_each_cell_against_a_loop():
    from magslam_warp.sweep.solvable import _first_at

    rng = np.random.default_rng(5)
    out = np.full((7, 9), NEVER, np.int64)
    out[3, 4] = 2                                         # an earlier chunk's step stays
    idx = rng.integers(0, 63, 400)
    steps = rng.integers(0, 50, 400)
    expected = out.copy().reshape(-1)
    for i, st in zip(idx, steps):
        expected[i] = min(expected[i], st)
    _first_at(out.shape, idx, steps, out)
    np.testing.assert_array_equal(out.reshape(-1), expected)
    assert out[3, 4] == 2


def test_a_point_on_unmapped_ground_is_never_chosen():
    rec = out_and_back()
    gap = 20
    config = cfg(hijacks=4, hijack_gap=gap, solvable=SolvableRule(min_mapped_fraction=0.8, window=10))
    scorer = hijack_scorer(rec, rec.step_count, gap, config)
    eligible = scorer.eligible()
    assert eligible.size > 0
    outbound = 80                                       # steps before the turn
    for h in eligible:
        s = scorer.score(int(h))
        assert s.solvable and s.pose_free and s.mapped_fraction >= 0.8 and s.window_fraction >= 0.8
    # no outbound point is chosen: the robot reappears 2 m ahead, on a centre line no beam has
    # crossed yet (the beam straight ahead is a no-return, which clears nothing), and right after
    # the start its scan falls on walls not seen yet
    early = [scorer.score(h) for h in range(1, outbound - gap)]
    assert all(not s.solvable and not s.pose_free for s in early)
    assert scorer.score(1).mapped_fraction < 0.5
    plan = plan_recording(src(), rec, config)
    assert len(plan.points) == 4
    for p in plan.points:
        assert p.entry in set(eligible.tolist()) and p.score["solvable"]
        assert p.step - p.entry == gap


def test_the_return_pass_has_magnetic_coverage_and_the_rule_can_require_it():
    rec = out_and_back()
    strict = cfg(hijacks=2, hijack_gap=20, solvable=SolvableRule(window=10, min_mag_coverage=0.8))
    plan = plan_recording(src(), rec, strict)
    assert plan.points and all(p.score["mag_coverage"] >= 0.8 for p in plan.points)
    assert all(p.step > 81 for p in plan.points)         # only the way back revisits driven ground


def test_a_point_too_near_the_end_to_be_judged_is_never_chosen():
    rec = out_and_back()                                  # 162 steps
    for hold in (10, 50, 70):
        config = cfg(hijacks=3, hijack_gap=20, hold_steps=hold, solvable=SolvableRule(window=10))
        scorer = hijack_scorer(rec, rec.step_count, 20, config)
        eligible = scorer.eligible()
        assert eligible.size and eligible.max() + 20 + hold <= rec.step_count
        assert not scorer.score(rec.step_count - 20 - hold + 1).solvable
        assert all(p.step + hold <= rec.step_count for p in plan_recording(src(), rec, config).points)


def test_no_solvable_point_says_so_and_named_points_are_scored():
    rec = out_and_back().slice(0, 70)                    # outbound only: nothing is ever revisited
    plan = plan_recording(src(), rec, cfg(hijacks=3, hijack_gap=20,
                                          solvable=SolvableRule(min_mapped_fraction=0.99, window=10)))
    assert not plan.points and not plan.families and "no solvable hijack point" in plan.note
    named = plan_recording(src(), rec, cfg(hijack_at=(30, 50), hijack_gap=20))
    assert [p.step for p in named.points] == [30, 50] and [p.entry for p in named.points] == [10, 30]
    assert all("mapped_fraction" in p.score for p in named.points)
    with pytest.raises(MagslamError, match="--hijack-at steps must lie in 21..69"):
        plan_recording(src(), rec, cfg(hijack_at=(10,), hijack_gap=20))
    nopose = Recording(time=rec.time, ranges=rec.ranges, beam_angles=rec.beam_angles, range_min=0.05,
                       range_max=6.0, no_return=30.0, control=rec.control)
    assert "no reference poses" in plan_recording(src(), nopose, cfg(hijacks=2, hijack_gap=20)).note


def test_plain_corridor_walls_are_ambiguous_along_the_corridor():
    # on the way back at x = 7.1 m, the end wall at x = 0 is beyond the 6 m range: the scan sees two
    # featureless walls, so the same scan 1 m (the nearest free cell past the 1 m exclusion) along
    # the corridor matches the map exactly as well; nearer the end wall it no longer does
    rec = out_and_back()
    scorer = hijack_scorer(rec, rec.step_count, 20, cfg(hijack_gap=20, solvable=SolvableRule(window=10)))
    ratio, period = scorer.ambiguity(80)
    assert ratio == pytest.approx(1.0) and 1.0 <= period < 1.5
    assert scorer.score(80).ambiguous
    ratio_near_end, _ = scorer.ambiguity(120)                 # x = 3.1 m: the end wall is in view
    assert ratio_near_end < ratio


@pytest.mark.parametrize("bad", [{"min_mapped_fraction": 0}, {"window": 0}, {"ambiguous_ratio": 1.5},
                                 {"min_mag_coverage": -0.1}])
def test_rule_thresholds_are_checked(bad):
    with pytest.raises(MagslamError):
        SolvableRule(**bad)


def test_spread_points_takes_evenly_by_rank():
    assert spread_points(np.arange(100, 200), 4) == [112, 137, 162, 187]
    assert spread_points(np.array([5, 6]), 3) == [5, 6]
