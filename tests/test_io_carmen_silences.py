"""ODOM silences inside a step: where the odometry resumed without the robot's motion, the step is a gap.

:func:`~magslam_warp.io.carmen_repairs.odometry_staleness` sees a silence only where it covers a
scan's time; at half seattle's scan rate its 3.2 s silence (4 deg reported of an 81-deg turn) lies
between two scans. These tests drive a robot through such a silence in a CARMEN log and check what
the reader flags and that the engine's gap search then recovers the turn.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from magslam_warp.engine import RunSpec, run_batch
from magslam_warp.io.carmen import read_carmen
from magslam_warp.io.carmen_repairs import STALE_FACTOR, frozen_silences, unobserved_motion
from magslam_warp.recording import integrate_arc, wrap_angle
from test_engine_gaps import CONFIG, TURN
from test_engine_support import laser, room_world
from test_io_carmen import flaser, odom, write

PERIOD = 0.05       # s between ODOM messages
SPEED = 0.4         # m/s, straight ahead
STEP = 0.25         # s between scans
SILENCE = 1.6       # s without ODOM messages inside the step into scan GAP_AT
GAP_AT = 10


def drive(steps: int, silence_at: int, *, turn: float, counted: bool) -> tuple[np.ndarray, np.ndarray, list]:
    """A robot driving +x from (0, -1, 0) at SPEED, ODOM every PERIOD, a scan every STEP, except that
    the step into scan ``silence_at`` holds SILENCE seconds without ODOM messages (after STEP / 2 of
    driving) in which the robot turns in place by ``turn``; then it drives STEP / 2 on. ``counted``:
    the odometry's pose after the silence carries the turn (a counter that went on counting), else
    it resumes from its pose before it (the turn lost).

    Returns:
        (scan times, true poses at the scans, [(time, odometry pose)] of the ODOM messages).
    """
    true, odo, t = np.array([0.0, -1.0, 0.0]), np.array([0.0, -1.0, 0.0]), 0.0
    messages = [(0.0, odo.copy())]
    times, poses = [0.0], [true.copy()]

    def advance(seconds):
        nonlocal true, odo, t
        for _ in range(int(round(seconds / PERIOD))):
            true = np.array(integrate_arc(*true, SPEED, 0.0, PERIOD))
            odo = np.array(integrate_arc(*odo, SPEED, 0.0, PERIOD))
            t = round(t + PERIOD, 6)
            messages.append((t, odo.copy()))

    for i in range(1, steps):
        if i == silence_at:
            advance(STEP / 2)
            true[2] = wrap_angle(true[2] + turn)
            if counted:
                odo[2] = wrap_angle(odo[2] + turn)
            t = round(t + SILENCE, 6)
            messages.append((t, odo.copy()))
            advance(STEP / 2 - PERIOD)
        else:
            advance(STEP)
        times.append(t + 1e-3)
        poses.append(true.copy())
    return np.array(times), np.array(poses), messages


def silence_log(tmp_path, *, turn: float = TURN, counted: bool = False, steps: int = 24, beams: int = 91):
    """The CARMEN log of :func:`drive`: each FLASER line carries the odometry's pose of the newest
    ODOM message (a raw log: laser pose = odometry pose); the ranges are the true pose's, 8 m range.
    Returns (path, true poses)."""
    times, poses, messages = drive(steps, GAP_AT, turn=turn, counted=counted)
    rng = np.random.default_rng(2)
    angles = np.linspace(-np.pi / 2, np.pi / 2, beams)
    segs = room_world()
    lines = ["# CARMEN Logfile", "PARAM robot_front_laser_max 8.0 host 0"]
    events = sorted([(m[0], 0, k) for k, m in enumerate(messages)] + [(s, 1, k) for k, s in enumerate(times)])
    newest = messages[0][1]
    for when, kind, k in events:
        if kind == 0:
            newest = messages[k][1]
            lines.append(odom(when, *np.round(newest, 6), 0, 0))
        else:
            r = np.round(laser(segs, poses[k], angles, 8.0) + rng.normal(0, 0.01, beams), 3)
            pose = tuple(np.round(newest, 6))
            lines.append(flaser(when, r.tolist(), pose, pose))
    return write(tmp_path, lines), poses


def test_a_silence_after_which_the_odometry_lost_the_turn_flags_that_step_only(tmp_path):
    """The robot drove on both sides of the silence but the odometry reports no move across it: the
    step into scan GAP_AT may be off by the silence at the velocity limits (the defaults 0.5 m/s and
    0.8 rad/s), no other step; no scan is stale (both ends fresh), and info says so."""
    path, _ = silence_log(tmp_path)
    rec = read_carmen(path)
    want = np.zeros((rec.step_count, 2), np.float32)
    want[GAP_AT] = (0.5 * SILENCE, 0.8 * SILENCE)
    np.testing.assert_allclose(rec.unobserved_motion, want, atol=1e-5)
    note = rec.metadata["odometry_gaps"]
    assert note.startswith("1 ODOM silence(s) inside a step (first into scan 10)") and "1.6 s" in note
    assert "older than" not in note                            # no stale scan


def test_a_silence_the_counter_counted_through_is_no_gap(tmp_path):
    """The same silence, but the odometry's pose after it carries the turn (and the drive at both
    ends): nothing is lost, so nothing is flagged, and the recording reads as without the rule."""
    rec = read_carmen(silence_log(tmp_path, counted=True)[0])
    assert not rec.unobserved_motion.any() and "odometry_gaps" not in rec.metadata


def test_frozen_silences_against_a_plain_reading_of_the_rule():
    """ODOM every 0.1 s at 0.2 m/s, scans at 0, 2, 3.5, 6, 8, 10 s; the latency the motion model
    covers is STALE_FACTOR x 0.1 s, 0.1 m at 0.5 m/s. Silences (intervals over 0.2 s): 1.0-1.4 s
    frozen, 0.08 m lost (within the latency's 0.1 m: not flagged); 3.0-4.0 s frozen over scan 3.5
    (staleness's, not this rule's); 5.0-5.8 s frozen inside step 3, 0.16 m lost (flagged);
    7.0-7.25 s counted through; 8.5-9.5 s frozen but the robot stands still after it (no motion
    on that side: nothing lost)."""
    t = np.round(np.arange(0.0, 10.01, 0.1), 6)
    silences = ((1.0, 1.4), (3.0, 4.0), (5.0, 5.8), (7.0, 7.25), (8.5, 9.5))
    keep = np.ones(t.size, bool)
    for a, b in silences:
        keep &= ~((t > a + 1e-9) & (t < b - 1e-9))
    t = t[keep]
    x = 0.2 * t
    for a, b in silences[:3]:                                 # frozen: the lost distance never comes back
        x = np.where(t >= b, x - 0.2 * (b - a), x)
    x = np.where(t >= 8.5, x[np.searchsorted(t, 8.5)], x)     # stands still from 8.5 s
    zero = np.zeros_like(x)
    scans = np.array([0.0, 2.0, 3.5, 6.0, 8.0, 10.0])
    seconds, found = frozen_silences(scans, t, np.column_stack([x, zero, zero]), 0.1, 0.5, 0.8)
    assert found == [(3, pytest.approx(0.8))]
    np.testing.assert_allclose(seconds, [0, 0, 0, 0.8, 0, 0])
    # twice as fast (0.4 m/s on both sides): the first silence loses 0.16 m too
    assert [s for s, _ in frozen_silences(scans, t, np.column_stack([2 * x, zero, zero]), 0.1, 0.5, 0.8)[1]] == [1, 3]
    # a turn lost is the same on the heading (0.2 rad/s; latency 0.2 s at 0.5 rad/s: 0.1 rad)
    assert [s for s, _ in frozen_silences(scans, t, np.column_stack([zero, zero, x]), 0.1, 0.5, 0.5)[1]] == [3]
    # no period, or a single message: nothing
    assert frozen_silences(scans, t, np.column_stack([x, zero, zero]), 0.0, 0.5, 0.8)[1] == []
    assert frozen_silences(scans, t[:1], np.zeros((1, 3)), 0.1, 0.5, 0.8)[1] == []
    # unobserved_motion adds the frozen seconds to the steps' stale time, at the limits
    got = unobserved_motion(np.zeros(6), 0.1, 0.5, 0.8, seconds)
    np.testing.assert_allclose(got, np.column_stack([0.5 * seconds, 0.8 * seconds]), rtol=1e-6)
    assert STALE_FACTOR == 2.0


@pytest.mark.parametrize("map_design", ["particle"])
def test_the_engine_recovers_a_turn_lost_inside_a_step(tmp_path, map_design):
    """End to end: the log read by the reader, the particle design's scan-matched filter. The
    silence flagged, the gap search turns the cloud by the lost TURN: every entry from the silence
    on is within 3 deg of the true heading. Without the flag (the recording's unobserved motion
    zeroed, as the reader gave it before) the filter keeps the odometry's heading, about TURN off."""
    path, truth = silence_log(tmp_path)
    rec = read_carmen(path)
    config = CONFIG.replace(map_design=map_design)
    true_heading = truth[:, 2] - truth[0, 2]

    def heading_error(recording):
        result, = run_batch(recording, config, [RunSpec(seed=0, mode="laser")], device="cpu")
        est = result.trajectory[:, 2] - result.trajectory[0, 2]
        return np.abs(wrap_angle(est - true_heading))

    blind = type(rec)(**{**rec.__dict__, "unobserved_motion": np.zeros_like(rec.unobserved_motion)})
    assert heading_error(blind)[-1] > TURN - 0.2
    assert heading_error(rec)[GAP_AT:].max() < np.radians(3.0)


def tied_stamp_log(tmp_path, sign: int):
    """A robot driving at 0.5 m/s along +x (``sign`` 1) or -x (-1, heading pi), ODOM every 0.05 s
    with stamps of 0.1 s resolution (each two messages share a stamp), a 0.5 s silence from 2.0 s
    inside the step into scan 3 after which the counter reports 0.09 m of the 0.25 m driven."""
    k = np.arange(80)
    t = k * 0.05
    t = t[~((t > 2.0 + 1e-9) & (t < 2.5 - 1e-9))]
    x = 0.5 * t - np.where(t >= 2.5 - 1e-9, 0.25 - 0.09, 0.0)
    stamps = np.round(np.floor(t / 0.1 + 1e-9) * 0.1, 6)
    heading = 0.0 if sign > 0 else round(np.pi, 6)
    messages = [(s, round(sign * v, 6)) for s, v in zip(stamps, x)]
    scans = (0.001, 1.001, 1.901, 2.901, 3.901)
    lines = ["# CARMEN Logfile", "PARAM robot_front_laser_max 8.0 host 0"]
    events = sorted([(s, 0, i) for i, (s, _) in enumerate(messages)] + [(s, 1, i) for i, s in enumerate(scans)])
    newest = messages[0][1]
    for when, kind, i in events:
        if kind == 0:
            newest = messages[i][1]
            lines.append(odom(when, newest, 0.0, heading, 0, 0))
        else:
            lines.append(flaser(when, [2.0] * 31, (newest, 0.0, heading), (newest, 0.0, heading)))
    return write(tmp_path, lines, name=f"tied{sign}.log")


def test_odom_messages_sharing_a_stamp_keep_their_file_order_so_a_mirrored_drive_flags_the_same(tmp_path):
    """ODOM messages with equal stamps are taken in file order (the stream's own order), not by
    their pose values: ordered by x, a drive along -x would go back and forth between each two
    messages of a stamp, doubling the rates the rule compares against, and flag otherwise than
    the same drive along +x. Both directions flag the 0.5 s silence of the step into scan 3."""
    got = [read_carmen(tied_stamp_log(tmp_path, sign)).unobserved_motion for sign in (1, -1)]
    want = np.zeros((5, 2), np.float32)
    want[3] = (0.5 * 0.5, 0.8 * 0.5)
    np.testing.assert_allclose(got[0], want, atol=1e-5)
    np.testing.assert_allclose(got[1], want, atol=1e-5)


def test_velocity_limits_too_large_for_float32_give_the_largest_bound_not_a_refused_recording(tmp_path):
    """A log whose PARAM limits are finite but huge (1e300 m/s): the stale scans' bound at those
    limits passes float32, and the reader gave the Recording inf, which it refused ("unobserved_motion
    must be finite", naming no line, after an overflow warning). The bound is the float32 maximum
    instead (no bound: the gap search caps its window at gap_max_shift and a full turn)."""
    path, _ = silence_log(tmp_path, counted=True)
    lines = [ln for ln in path.read_text().splitlines()           # no ODOM from 1 to 2 s: scans 4-7 stale
             if not (ln.startswith("ODOM") and 1.0 < float(ln.split()[7]) < 2.0)]
    lines[2:2] = ["PARAM robot_max_t_vel 1e300 host 0", "PARAM robot_max_r_vel 1e300 host 0"]
    path.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = read_carmen(path)
    stale = rec.unobserved_motion.any(axis=1)
    assert stale.sum() >= 4 and np.all(rec.unobserved_motion[stale] == np.finfo(np.float32).max)
    assert np.all(rec.unobserved_motion[~stale] == 0)
    got = unobserved_motion(np.array([0.0, 3.0, 0.0]), 0.1, 1e300, 0.5)
    np.testing.assert_array_equal(got, np.array([[0, 0], [np.finfo(np.float32).max, 1.5],
                                                 [np.finfo(np.float32).max, 1.5]], np.float32))
