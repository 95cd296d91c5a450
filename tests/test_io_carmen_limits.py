"""The odometry-gap bounds' velocity limits and stops: what the ODOM stream itself shows.

A flagged step's search window is its unobserved time at the robot's velocity limits (PARAM
``robot_max_t_vel`` / ``robot_max_r_vel``, else 0.5 m/s and 0.8 rad/s). A limit the log's own
odometry exceeds is wrong: the reader raises it to the fastest rate the stream sustains. And a
base that reports its velocities tells a stop (0 at both ends of a silence) from a lost motion.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from magslam_warp.io.carmen import read_carmen
from magslam_warp.io.carmen_repairs import RATE_WINDOW, STALE_FACTOR, frozen_silences, odometry_rate_limits
from magslam_warp.recording import wrap_angle
from test_io_carmen import flaser, odom, write

PERIOD = 0.05       # s between ODOM messages
STEP = 0.25         # s between scans
SILENCE = 1.6       # s without ODOM messages inside the step into scan GAP_AT
GAP_AT = 10


def reference_rate_limits(times, poses, period):
    """A plain reading of odometry_rate_limits: every window of RATE_WINDOW ordinary intervals, its
    path over its duration; for each message, the best window without it; the worst of those."""
    times, poses = np.asarray(times, float), np.asarray(poses, float)
    out = []
    for axis in (0, 1):
        windows = []
        for s in range(times.size - RATE_WINDOW):
            seg = range(s, s + RATE_WINDOW)
            dts = [times[i + 1] - times[i] for i in seg]
            if not all(0 < d <= STALE_FACTOR * period for d in dts):
                continue
            if axis == 0:
                path = sum(np.hypot(*(poses[i + 1, :2] - poses[i, :2])) for i in seg)
            else:
                path = sum(abs(wrap_angle(poses[i + 1, 2] - poses[i, 2])) for i in seg)
            windows.append((s, path / sum(dts)))
        if not windows:
            out.append(0.0)
            continue
        best = []
        for m in range(times.size):
            rest = [r for s, r in windows if not s <= m <= s + RATE_WINDOW]
            best.append(max(rest) if rest else -np.inf)
        worst = min(best)
        out.append(float(worst) if np.isfinite(worst) else 0.0)
    return tuple(out)


def test_odometry_rate_limits_against_a_plain_reading_and_robust_to_one_glitched_message():
    """Random jittered stamps (a few silences and tied stamps among them) and a drive whose speed
    varies: equal to the brute-force reading. A drive at 0.9 m/s and 0.6 rad/s with jittered stamps
    gives those rates within a tenth; one message that jumps 5 m and back (or an odometry reset
    that stays) leaves them; stamps alone give nothing."""
    rng = np.random.default_rng(4)
    for trial in range(6):
        n = 60
        dt = np.full(n - 1, 0.1) + rng.uniform(-0.03, 0.03, n - 1)
        dt[rng.integers(0, n - 1, 2)] = 0.5 if trial % 2 else 0.0     # a silence or a tie
        t = np.concatenate([[0.0], np.cumsum(dt)])
        poses = np.column_stack([np.cumsum(rng.uniform(0, 0.1, n)), rng.normal(0, 0.01, n),
                                 np.cumsum(rng.normal(0, 0.05, n))])
        np.testing.assert_allclose(odometry_rate_limits(t, poses, 0.1), reference_rate_limits(t, poses, 0.1),
                                   rtol=1e-12)
    t = np.arange(200) * 0.1 + np.concatenate([[0.0], rng.uniform(-0.04, 0.04, 199)])
    clean = np.column_stack([0.9 * np.arange(200) * 0.1, np.zeros(200), wrap_angle(0.6 * np.arange(200) * 0.1)])
    speed, turn = odometry_rate_limits(t, clean, 0.1)
    assert speed == pytest.approx(0.9, rel=0.1) and turn == pytest.approx(0.6, rel=0.1)
    glitch = clean.copy()
    glitch[100] += (5.0, 0.0, 2.0)
    assert odometry_rate_limits(t, glitch, 0.1) == pytest.approx((speed, turn), rel=0.05)
    reset = clean.copy()
    reset[100:, 0] += 5.0
    assert odometry_rate_limits(t, reset, 0.1)[0] == pytest.approx(speed, rel=0.05)
    assert odometry_rate_limits(t, np.zeros((200, 3)), 0.1) == (0.0, 0.0)
    assert odometry_rate_limits(t[:RATE_WINDOW], clean[:RATE_WINDOW], 0.1) == (0.0, 0.0)   # no whole window
    assert odometry_rate_limits(t, clean, 0.0) == (0.0, 0.0)


def drive_log(tmp_path, *, speed: float, stop: bool = False, velocities: bool = False, params: tuple = (),
              steps: int = 24, name: str = "run.log"):
    """A robot driving +x at ``speed`` (ODOM every PERIOD, a scan every STEP carrying the newest
    ODOM pose). The step into scan GAP_AT holds SILENCE seconds without ODOM (after STEP / 2 of
    it) across which the odometry reports no move: the counter lost 1.6 s of driving, or
    (``stop``) the robot stood still for exactly the silence. ``velocities``: ODOM messages carry
    tv (``speed``, 0 at a stop's two ends), else 0 as CARMEN's converters write."""
    t, x, rows = 0.0, 0.0, []

    def message(tv):
        rows.append((round(t, 6), round(x, 6), tv if velocities else 0.0))

    message(speed)
    scans = [0.0]
    for i in range(1, steps):
        moves = int(round(STEP / PERIOD))
        for k in range(moves):
            if i == GAP_AT and k == moves // 2:
                if stop:
                    rows[-1] = (*rows[-1][:2], 0.0)           # came to a stop at the last message
                t += SILENCE                                  # no message; the counter reports nothing
                message(0.0 if stop else speed)
                continue
            t += PERIOD
            x += speed * PERIOD
            message(speed)
        scans.append(round(t + 1e-3, 6))
    lines = ["# CARMEN Logfile", "PARAM robot_front_laser_max 8.0 host 0", *params]
    events = sorted([(r[0], 0, k) for k, r in enumerate(rows)] + [(s, 1, k) for k, s in enumerate(scans)])
    newest = rows[0]
    for when, kind, k in events:
        if kind == 0:
            newest = rows[k]
            lines.append(odom(when, newest[1], 0.0, 0.0, newest[2], 0.0))
        else:
            pose = (newest[1], 0.0, 0.0)
            lines.append(flaser(when, [round(3.0 + 0.1 * np.sin(j + k), 3) for j in range(31)], pose, pose))
    return write(tmp_path, lines, name=name)


def test_a_log_without_limits_whose_odometry_drives_faster_gets_its_own_speed_as_the_limit(tmp_path):
    """No PARAM limits, the odometry drives at 0.9 m/s (above the 0.5 m/s default) and loses 1.6 s:
    the window is 1.6 s at 0.9 m/s, not at 0.5 (a flag whose window is too small to recover the
    loss), the turn rate stays the default (it does not turn), and the warning and ``info`` say so."""
    with pytest.warns(UserWarning, match=r"moves faster than the robot's velocity limits: speed limit 0\.9 m/s"):
        rec = read_carmen(drive_log(tmp_path, speed=0.9))
    bound = rec.unobserved_motion
    assert np.flatnonzero(bound.any(axis=1)).tolist() == [GAP_AT]
    np.testing.assert_allclose(bound[GAP_AT], (0.9 * SILENCE, 0.8 * SILENCE), rtol=1e-4)
    assert "odometry's own, above 0.5 (default)" in rec.metadata["odometry_gaps"]
    assert "0.8 rad/s, default" in rec.metadata["odometry_gaps"]
    assert "moves faster" in rec.metadata["repairs"]


def test_a_param_limit_the_odometry_exceeds_is_raised_and_one_it_keeps_within_stays(tmp_path):
    """PARAM robot_max_t_vel 0.6 and an odometry at 0.9 m/s: 0.9 (named as above the PARAM); the
    same at 0.4 m/s keeps the PARAM's 0.6 and reads without the warning."""
    params = ("PARAM robot_max_t_vel 0.6 host 0", "PARAM robot_max_r_vel 1.0 host 0")
    with pytest.warns(UserWarning, match="above 0.6 \\(PARAM robot_max_t_vel\\)"):
        rec = read_carmen(drive_log(tmp_path, speed=0.9, params=params))
    np.testing.assert_allclose(rec.unobserved_motion[GAP_AT], (0.9 * SILENCE, 1.0 * SILENCE), rtol=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        slow = read_carmen(drive_log(tmp_path, speed=0.4, params=params, name="slow.log"))
    np.testing.assert_allclose(slow.unobserved_motion[GAP_AT], (0.6 * SILENCE, 1.0 * SILENCE), rtol=1e-6)
    assert "0.6 m/s, PARAM robot_max_t_vel" in slow.metadata["odometry_gaps"]


def test_a_silence_between_two_zero_velocity_messages_is_a_stop_where_the_log_reports_velocities(tmp_path):
    """The robot stood still for the silence: its ODOM messages at both ends report tv = rv = 0
    while it reported 0.4 m/s elsewhere: a stop, nothing flagged (info counts it). Without velocities (tv = rv = 0
    throughout, as in the shared logs) the same poses are flagged as before; with velocities and a
    silence whose ends report 0.4 m/s (the counter lost the drive) the step is flagged."""
    stop = read_carmen(drive_log(tmp_path, speed=0.4, stop=True, velocities=True))
    assert not stop.unobserved_motion.any()
    assert stop.metadata["odometry_gaps"] == ("0 stale scan(s) and 1 silence(s) inside a step lie between ODOM "
                                              "messages that report the robot standing (tv, rv): stops, not gaps")
    blind = read_carmen(drive_log(tmp_path, speed=0.4, stop=True, velocities=False, name="blind.log"))
    assert np.flatnonzero(blind.unobserved_motion.any(axis=1)).tolist() == [GAP_AT]
    lost = read_carmen(drive_log(tmp_path, speed=0.4, stop=False, velocities=True, name="lost.log"))
    assert np.flatnonzero(lost.unobserved_motion.any(axis=1)).tolist() == [GAP_AT]
    np.testing.assert_array_equal(lost.unobserved_motion, blind.unobserved_motion)


def test_frozen_silences_a_stop_by_the_reported_velocities():
    """frozen_silences with velocities: a silence is a stop only where both ends' velocities over
    its length come to no more than the latency's motion at the limits (0.1 m, 0.1 rad here);
    one end moving (0.2 m/s over 0.8 s: 0.16 m), or turning, keeps the flag."""
    t = np.round(np.concatenate([np.arange(0.0, 5.01, 0.1), np.arange(5.8, 10.01, 0.1)]), 6)
    x = 0.2 * np.minimum(t, 5.0) + 0.2 * np.maximum(t - 5.8, 0.0)        # frozen across 5.0-5.8 s
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    scans = np.array([0.0, 2.0, 6.0, 10.0])
    k = int(np.flatnonzero(np.diff(t) > 0.5)[0])
    vel = np.column_stack([np.full(t.size, 0.2), np.zeros(t.size)])
    assert frozen_silences(scans, t, poses, 0.1, 0.5, 0.5)[1] == [(2, pytest.approx(0.8))]
    assert frozen_silences(scans, t, poses, 0.1, 0.5, 0.5, vel)[1] == [(2, pytest.approx(0.8))]
    vel[[k, k + 1], 0] = 0.0
    assert frozen_silences(scans, t, poses, 0.1, 0.5, 0.5, vel)[1] == []
    vel[[k, k + 1], 0] = (0.1, 0.12)                                       # 0.12 x 0.8 s <= 0.1 m: still a stop
    assert frozen_silences(scans, t, poses, 0.1, 0.5, 0.5, vel)[1] == []
    vel[k + 1, 0] = 0.2
    assert frozen_silences(scans, t, poses, 0.1, 0.5, 0.5, vel)[1] == [(2, pytest.approx(0.8))]
    vel[k + 1] = (0.0, 0.3)                                                # turning at an end: 0.24 rad
    assert frozen_silences(scans, t, poses, 0.1, 0.5, 0.5, vel)[1] == [(2, pytest.approx(0.8))]


def test_a_stale_scan_between_two_messages_of_a_standing_robot_is_no_gap(tmp_path):
    """The ODOM stream pauses over scans 8-11 (1.9-2.9 s) while the robot stands, its messages at
    both ends reporting tv = 0 (0.4 m/s elsewhere): stops, so no step gets a bound, and info counts
    them; the same poses without velocities flag the stale scans and the steps after them, as before."""
    def log(velocities, name, moved=0.0):
        lines = ["# CARMEN Logfile", "PARAM robot_front_laser_max 8.0 host 0"]
        t = np.round(np.concatenate([np.arange(0.0, 1.91, PERIOD), np.arange(2.9, 5.01, PERIOD)]), 6)
        x = 0.4 * np.minimum(t, 1.9) + 0.4 * np.maximum(t - 2.9, 0.0) + moved * (t >= 2.9)
        tv = np.where((t == 1.9) | (t == 2.9), 0.0, 0.4) if velocities else np.zeros_like(t)
        scans = np.round(np.arange(0.0, 5.0, STEP) + 1e-3, 6)
        events = sorted([(w, 0, k) for k, w in enumerate(t)] + [(w, 1, k) for k, w in enumerate(scans)])
        newest = 0
        for when, kind, k in events:
            if kind == 0:
                newest = k
                lines.append(odom(when, round(x[k], 6), 0.0, 0.0, tv[k], 0.0))
            else:
                pose = (round(x[newest], 6), 0.0, 0.0)
                lines.append(flaser(when, [round(3.0 + 0.1 * np.sin(j + k), 3) for j in range(31)], pose, pose))
        return read_carmen(write(tmp_path, lines, name=name))

    standing = log(True, "standing.log")
    assert not standing.unobserved_motion.any()
    assert standing.metadata["odometry_gaps"].startswith("4 stale scan(s) and 0 silence(s) inside a step lie between")
    blind = log(False, "blind.log")
    assert np.flatnonzero(blind.unobserved_motion.any(axis=1)).tolist() == [8, 9, 10, 11, 12]
    # both ends report tv = 0 but the poses moved 0.4 m across the silence (stop, unlogged drive,
    # stop): the velocities contradict the poses, so it is no stop; flagged as without velocities
    drove = log(True, "drove.log", moved=0.4)
    assert np.flatnonzero(drove.unobserved_motion.any(axis=1)).tolist() == [8, 9, 10, 11, 12]
    np.testing.assert_array_equal(drove.unobserved_motion, log(False, "drove-blind.log", moved=0.4).unobserved_motion)
