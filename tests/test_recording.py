"""Recording: validation on construction (shapes, time, finiteness) and the derived views."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from io_fixtures import make_recording
from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording, integrate_arc, wrap_angle


def fields(steps=4, beams=3, **over):
    base = dict(time=np.arange(steps, dtype=float) * 0.1, ranges=np.ones((steps, beams)),
                beam_angles=np.linspace(-1, 1, beams), range_min=0.0, range_max=10.0, no_return=10.0,
                control=np.tile([0.1, 0.3, 0.0], (steps, 1)))
    base.update(over)
    return base


def test_defaults_fill_absent_sensors_with_nan():
    rec = Recording(**fields())
    assert rec.ranges.dtype == np.float32 and rec.time.dtype == np.float64 and rec.control.dtype == np.float32
    assert np.isnan(rec.mag).all() and rec.mag.shape == (4, 3) and np.isnan(rec.compass).all()
    assert rec.hijack.dtype == bool and not rec.hijack.any()
    assert not rec.has_mag and not rec.has_compass and rec.pose is None
    assert rec.segments() == [(0, 4)]


@pytest.mark.parametrize("over, message", [
    ({"ranges": np.ones(4)}, r"Recording: ranges has shape \(4,\), expected \(\*, \*\)"),
    ({"ranges": np.ones((0, 3))}, r"Recording: no laser scans"),
    ({"ranges": np.ones((4, 1)), "beam_angles": [0.0]}, r"Recording: a scan needs at least 2 beams, got 1"),
    ({"time": np.arange(5.0)}, r"Recording: time has shape \(5,\), expected \(4\)"),
    ({"beam_angles": [0.0, 1.0]}, r"Recording: beam_angles has shape \(2,\), expected \(3\)"),
    ({"control": np.ones((4, 2))}, r"Recording: control has shape \(4, 2\), expected \(4, 3\)"),
    ({"mag": np.ones((4, 2))}, r"Recording: mag has shape \(4, 2\), expected \(4, 3\)"),
    ({"compass": np.ones(3)}, r"Recording: compass has shape \(3,\), expected \(4\)"),
    ({"hijack": np.zeros((4, 1), bool)}, r"Recording: hijack has shape \(4, 1\), expected \(4\)"),
    ({"pose": np.ones((4, 2)), "pose_kind": "reference"}, r"Recording: pose has shape \(4, 2\), expected \(4, 3\)"),
    ({"time": [0.0, 0.2, 0.1, 0.3]}, r"Recording: time goes backwards at step 2"),
    ({"time": [0.0, np.nan, 0.2, 0.3]}, r"Recording: time holds non-finite values"),
    ({"control": [[0.1, 0.3, 0], [0.1, np.nan, 0], [0.1, 0, 0], [0.1, 0, 0]]},
     r"Recording: control \(dt, speed, turn rate\) is not finite at step 1"),
    ({"control": [[0.1, 0.3, 0], [0.1, 0, 0], [0.1, 0, np.inf], [0.1, 0, 0]]},
     r"Recording: control \(dt, speed, turn rate\) is not finite at step 2"),
    ({"control": [[0.1, 0.3, 0], [0.1, 0, 0], [0.1, 0, 0], [-0.1, 0, 0]]}, r"Recording: negative dt at step 3"),
    ({"beam_angles": [0.0, 0.0, 1.0]}, r"Recording: beam_angles must be finite and increasing"),
    ({"beam_angles": [0.0, np.nan, 1.0]}, r"Recording: beam_angles must be finite and increasing"),
    ({"range_min": 10.0}, r"Recording: need 0 <= range_min < range_max, got 10.0, 10.0"),
    ({"range_min": -1.0}, r"Recording: need 0 <= range_min < range_max"),
    ({"range_max": np.nan}, r"Recording: need 0 <= range_min < range_max"),
    ({"no_return": 9.0}, r"Recording: no_return \(9.0\) must be >= range_max \(10.0\)"),
    ({"ranges": np.full((4, 3), np.inf)}, r"Recording: ranges must be >= 0 \(NaN marks a dropout, inf is not allowed\)"),
    ({"ranges": -np.ones((4, 3))}, r"Recording: ranges must be >= 0"),
    ({"pose": np.full((4, 3), np.inf), "pose_kind": "ground_truth"}, r"Recording: pose holds infinite values"),
    ({"pose": np.zeros((4, 3)), "pose_kind": "truth"}, r"Recording: pose_kind must be one of \('ground_truth', "
                                                       r"'reference'\), got 'truth'"),
    ({"pose": np.zeros((4, 3))}, r"Recording: pose_kind must be one of"),
    ({"pose_kind": "reference"}, r"Recording: pose_kind given without poses"),
])
def test_bad_fields_are_refused_with_a_clear_error(over, message):
    with pytest.raises(MagslamError, match=message):
        Recording(**fields(**over))


def test_nan_is_allowed_where_it_means_absent():
    ranges = np.ones((4, 3))
    ranges[1, 1] = np.nan  # a dropout
    pose = np.zeros((4, 3))
    pose[2] = np.nan
    mag = np.full((4, 3), np.nan)
    mag[0] = (1, 2, 3)
    rec = Recording(**fields(ranges=ranges, pose=pose, pose_kind="reference", mag=mag, compass=[0, np.nan, 1, 2]))
    assert rec.no_return_mask()[1].tolist() == [False, True, False]
    assert rec.has_mag and rec.has_compass
    np.testing.assert_allclose(rec.mag_planar[0], np.hypot(1, 2))
    assert np.isnan(rec.mag_planar[1:]).all()


def test_time_may_repeat_but_not_go_back():
    assert Recording(**fields(time=[0.0, 0.1, 0.1, 0.2])).step_count == 4


def test_no_return_mask_counts_readings_at_or_above_range_max():
    ranges = np.array([[1.0, 10.0, 12.0], [np.nan, 9.99, 0.0], [1, 1, 1], [1, 1, 1]])
    rec = Recording(**fields(ranges=ranges, no_return=12.0))
    assert rec.no_return_mask()[:2].tolist() == [[False, True, True], [True, False, False]]


def test_segments_and_hijack_steps():
    rec = Recording(**fields(steps=6, hijack=[True, False, True, False, False, True]))
    assert rec.hijack_steps.tolist() == [0, 2, 5]
    assert rec.segments() == [(0, 2), (2, 5), (5, 6)]


def test_dead_reckoning_follows_a_circle_and_restarts_at_hijacks():
    steps = 40
    w, v, dt = 0.5, 0.4, 0.1
    rec = Recording(**fields(steps=steps, control=np.tile([dt, v, w], (steps, 1))))
    poses = rec.dead_reckoning()
    t = dt * np.arange(1, steps + 1)
    r = v / w
    # counter-clockwise circle of radius v / w around (0, r) from the origin, heading +x
    np.testing.assert_allclose(poses[:, 0], r * np.sin(w * t), atol=1e-5)
    np.testing.assert_allclose(poses[:, 1], r * (1 - np.cos(w * t)), atol=1e-5)
    np.testing.assert_allclose(wrap_angle(poses[:, 2] - w * t), 0, atol=1e-5)
    hijacked = dataclasses.replace(rec, hijack=np.arange(steps) == 10)
    again = hijacked.dead_reckoning()
    np.testing.assert_allclose(again[10:], poses[:steps - 10], atol=1e-5)
    np.testing.assert_allclose(hijacked.dead_reckoning(restart_at_hijack=False), poses)


def test_integrate_arc_straight_line_limit():
    x, y, yaw = integrate_arc(1.0, 2.0, np.pi / 2, 0.5, 0.0, 2.0)
    assert (x, y) == pytest.approx((1.0, 3.0)) and yaw == pytest.approx(np.pi / 2)
    curved = integrate_arc(1.0, 2.0, np.pi / 2, 0.5, 1e-5, 2.0)
    assert curved[:2] == pytest.approx((x, y), abs=1e-4)


def test_path_length_from_poses_skips_hijack_jumps_and_nan():
    pose = np.array([[0, 0, 0], [3, 4, 0], [100, 100, 0], [100, 101, 0], [np.nan] * 3], float)
    rec = Recording(**fields(steps=5, pose=pose, pose_kind="ground_truth", hijack=[0, 0, 1, 0, 0]))
    assert rec.path_length() == pytest.approx(5.0 + 1.0)
    no_pose = Recording(**fields(steps=5, control=np.tile([0.5, -0.4, 0.1], (5, 1))))
    # control row i is the move into step i: the path from step 0 counts rows 1..4
    assert no_pose.path_length() == pytest.approx(4 * 0.5 * 0.4)
    np.testing.assert_allclose(no_pose.distance_along(), [0, 0.2, 0.4, 0.6, 0.8])


def test_slice_select_and_equals():
    rec = make_recording(steps=12, hijack_at=(5,))
    part = rec.slice(5, 9)
    assert part.step_count == 4 and part.hijack.tolist() == [True, False, False, False]
    np.testing.assert_array_equal(part.ranges, rec.ranges[5:9])
    assert rec.select(np.arange(12)).equals(rec)
    sel = rec.select([1, 3], hijack_at=np.array([False, True]))
    assert sel.hijack.tolist() == [False, True] and sel.time.tolist() == [rec.time[1], rec.time[3]]
    with pytest.raises(MagslamError, match=r"Recording: bad slice 4:2 of 12 steps"):
        rec.slice(4, 2)
    other = dataclasses.replace(rec, range_max=rec.range_max + 0.5)
    assert not rec.equals(other)
    changed = make_recording(steps=12, hijack_at=(5,))
    changed.mag[0, 0] += 1
    assert not rec.equals(changed) and rec.equals(make_recording(steps=12, hijack_at=(5,)))


def test_select_may_put_time_backwards_and_is_refused():
    rec = make_recording(steps=12)
    with pytest.raises(MagslamError, match=r"time goes backwards at step 1"):
        rec.select([3, 1])  # select() rebuilds a validated Recording
