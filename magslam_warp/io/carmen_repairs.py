"""Policies for the defects of real CARMEN logs: pure functions, one per decision.

:func:`scan_geometry` reads a field of view and a resolution of unknown units against the beam
count; :func:`find_no_return` finds a sensor's no-return value as a spike at the readings'
maximum; :func:`repair_stamps` moves stamps that go backwards or stall; and
:func:`clock_period_from_motion` derives a clock's period from the robot's velocity limits
where the stamps have no resolution; :func:`odometry_rate_limits` measures the fastest rates the
odometry itself shows (the gap bounds' limits are never below them); :func:`odometry_staleness`,
:func:`frozen_silences` and :func:`unobserved_motion` find the steps whose odometry may have
missed motion, and :func:`stopped` / :func:`stale_stops` the silences in which, by the velocities
the ODOM messages report, the robot stood. :mod:`magslam_warp.io.carmen` applies them and reports each
repair; docs/FORMATS.md gives the policies with the numbers of the public logs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.errors import MagslamError
from magslam_warp.io._common import FLOAT32_MAX, linspace_angles
from magslam_warp.recording import wrap_angle

CLOCK_QUANTILE = 95.0
"""The derived clock's period lets the robot reach its velocity limit in this percentile of its moves."""


def carmen_guess_angles(count: int) -> np.ndarray:
    """CARMEN's beam angles [rad] for an old-style FLASER with ``count`` readings."""
    fov = {181: np.pi, 180: np.pi / 180 * 179, 361: np.pi, 360: np.pi / 180 * 179.5,
           401: np.pi / 180 * 100, 400: np.pi / 100 * 99.75}.get(count, np.pi)
    inc = {181: np.pi / 180, 180: np.pi / 180, 361: np.pi / 360, 360: np.pi / 360,
           401: np.pi / 720, 400: np.pi / 720}.get(count, fov / (count - 1))
    return (-np.pi / 2 + inc * np.arange(count)).astype(np.float32)


@dataclass(frozen=True)
class ScanGeometry:
    """Beam angles from a field of view and a resolution, and how their units were read.

    Attributes:
        angles: Beam angles [rad], float32.
        fov: Field of view [rad] (NaN when not given).
        increment: Angle between beams [rad].
        fov_unit: ``"deg"``, ``"rad"`` or None (not given).
        res_unit: Likewise for the resolution.
        mismatch: True when both were given and (beams - 1) x resolution is not the field of
            view within one beam.
    """

    angles: np.ndarray
    fov: float
    increment: float
    fov_unit: str | None
    res_unit: str | None
    mismatch: bool


def scan_geometry(beams: int, fov: float | None, resolution: float | None) -> ScanGeometry:
    """Beam angles for ``beams`` readings from a field of view and/or resolution of unknown units.

    CARMEN's ``carmen.ini`` gives both in degrees (``laser_front_laser_fov 180``,
    ``laser_front_laser_resolution 0.5``), but logs also carry the field of view in radians
    (``3.14159``). Each reading is tried in both units and the pair for which (beams - 1) x
    resolution matches the field of view within one beam wins, degrees first. Alone, a field of
    view up to 2 pi is radians (a scanner of a few degrees with hundreds of beams does not exist)
    and a resolution is degrees unless that makes the scan narrower than 10 deg. The scan starts
    at -fov / 2 (CARMEN's convention, so 180 beams at 1 deg span -90..89 deg); without a field of
    view it follows CARMEN's guess for the beam count when that has the same resolution, else it
    is centred on the forward axis; when the two disagree it is centred at the resolution.

    Raises:
        MagslamError: A value that is not positive, or a scan wider than 360 deg.
    """
    for label, value in (("field of view", fov), ("resolution", resolution)):
        if value is not None and not value > 0:
            raise MagslamError(f"the laser {label} must be > 0, got {value:g}")
    span = beams - 1
    fov_options = [] if fov is None else [("deg", np.radians(fov))] + ([("rad", fov)] if fov <= 2 * np.pi + 1e-3
                                                                        else [])
    res_options = [] if resolution is None else [("deg", np.radians(resolution))] + (
        [("rad", resolution)] if resolution * span <= 2 * np.pi + 1e-3 else [])
    if fov_options and res_options:
        best = None
        for fu, fv in fov_options:
            for ru, rv in res_options:
                miss = abs(span * rv - fv)
                if best is None or miss < best[0] - 1e-12:
                    best = (miss, fu, fv, ru, rv)
        miss, fov_unit, f, res_unit, inc = best
        mismatch = miss > inc * (1 + 1e-6) + 1e-9
        if mismatch:
            fov_unit, f, res_unit, inc = "deg", np.radians(fov), "deg", np.radians(resolution)
            angles = (inc * (np.arange(beams) - span / 2)).astype(np.float32)
        else:
            angles = (-f / 2 + inc * np.arange(beams)).astype(np.float32)
    elif fov_options:
        fov_unit, f = fov_options[-1]
        res_unit, inc, mismatch = None, f / span, False
        angles = linspace_angles(-f / 2, f / 2, beams)
    else:
        res_unit, inc = res_options[0]
        if np.degrees(inc) * span < 10.0 and len(res_options) > 1:   # no scanner of 100s of beams spans < 10 deg
            res_unit, inc = res_options[1]
        fov_unit, f, mismatch = None, float("nan"), False
        guess = carmen_guess_angles(beams)
        if abs(float(guess[1]) - float(guess[0]) - inc) <= 1e-6:
            angles = guess                       # CARMEN's own layout for this beam count (180 beams: -90..89 deg)
        else:
            angles = (inc * (np.arange(beams) - span / 2)).astype(np.float32)
    if inc * span > 2 * np.pi + 1e-3:
        raise MagslamError(f"{beams} beams at {np.degrees(inc):g} deg span {np.degrees(inc * span):.1f} deg, over 360")
    return ScanGeometry(angles, float(f), float(inc), fov_unit, res_unit, bool(mismatch))


@dataclass(frozen=True)
class NoReturnSpike:
    """A cluster of readings at the scans' maximum that marks the sensor's no-return value.

    Attributes:
        threshold: Smallest reading of the cluster [m]: readings at or above it are no-returns.
        low: Same as ``threshold`` [m].
        high: Largest reading [m].
        count: Readings in the cluster.
        fraction: ``count`` over all finite readings.
        gap_from: Lower end of the empty band below the cluster [m].
    """

    threshold: float
    low: float
    high: float
    count: int
    fraction: float
    gap_from: float


SPIKE_WIDTH = 0.01
"""A no-return cluster spans at most this fraction of its value (51.05-51.10 m; 81.87-81.91 m)."""
SPIKE_GAP = 0.1
"""... and no reading lies within this fraction below it (a sensor's far returns thin out gradually)."""
SPIKE_MIN_COUNT = 10
"""... and it holds at least this many readings (one far wall seen a few times is not a spike)."""


def find_no_return(ranges: np.ndarray) -> NoReturnSpike | None:
    """The no-return value of a laser from its readings alone, or None.

    A scanner reports "nothing within reach" as one fixed maximum (SICK LMS: 81.91 m in cm mode;
    others 50, 51.05, 81.87 ...). In the data that is a spike: many readings packed within
    :data:`SPIKE_WIDTH` of the overall maximum, with an empty band of :data:`SPIKE_GAP` below it,
    holding at least :data:`SPIKE_MIN_COUNT` readings but under half of all (a scan of one constant
    range is not a no-return).
    """
    flat = np.asarray(ranges, dtype=np.float64).ravel()
    flat = flat[np.isfinite(flat) & (flat > 0)]
    if flat.size == 0:
        return None
    top = float(flat.max())
    low_edge = top * (1 - SPIKE_WIDTH)
    cluster = flat[flat >= low_edge]
    below = flat[flat < low_edge]
    low = float(cluster.min())
    gap_from = low * (1 - SPIKE_GAP)
    if cluster.size < SPIKE_MIN_COUNT or cluster.size * 2 >= flat.size or below.size == 0:
        return None
    if float(below.max()) >= gap_from:
        return None
    return NoReturnSpike(float(np.float32(low)), float(np.float32(low)), float(np.float32(top)), int(cluster.size),
                         cluster.size / flat.size, round(gap_from, 3))


def repair_stamps(stamps: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Stamps with each bad one (``bad[i - 1]`` flags ``stamps[i]``) set just after its predecessor.

    A run of bad stamps is spread evenly between the last good stamp before it and the first
    stamp after it that is later than that one; a run at the end continues at the median good
    step. Good stamps are kept exactly.
    """
    t = np.asarray(stamps, dtype=np.float64).copy()
    steps = np.diff(t)
    good = steps[(steps > 0) & ~bad]
    nominal = float(np.median(good)) if good.size else 1.0
    n = t.size
    i = 1
    while i < n:
        if not bad[i - 1]:
            i += 1
            continue
        prev = t[i - 1]
        j = i
        while j < n and (bad[j - 1] or t[j] <= prev):
            j += 1
        count = j - i
        step = (t[j] - prev) / (count + 1) if j < n else nominal
        t[i:j] = prev + step * np.arange(1, count + 1)
        i = j
    return t


def clock_period_from_motion(poses: np.ndarray, max_speed: float, max_turn_rate: float) -> float:
    """Seconds per sample of a pose stream whose stamps are lost, from the robot's velocity limits.

    Each move between consecutive samples needs at least ``distance / max_speed`` and
    ``|yaw change| / max_turn_rate``; the period is the :data:`CLOCK_QUANTILE` percentile of that
    over the moves (the robot drives at its limit in its fastest few percent of moves, and a
    percentile rather than the maximum ignores a gap in the stream). 1 s when nothing moves.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.shape[0] < 2:
        return 1.0
    dist, turn = pose_moves(p[:-1], p[1:])
    need = np.maximum(dist / max_speed, turn / max_turn_rate)
    need = need[np.isfinite(need) & (need > 0)]
    return float(np.percentile(need, CLOCK_QUANTILE)) if need.size else 1.0



STALE_FACTOR = 2.0
"""A scan's odometry is stale when its last ODOM message is older than this many of the stream's
usual periods (its median interval): a stream that drops one message stays below."""


def odometry_staleness(scan_times: np.ndarray, odom_times: np.ndarray) -> np.ndarray:
    """Per scan, how old [s] the newest ODOM message at or before it is (0 with none before it).

    Args:
        scan_times: Scan times [s], shape (steps,).
        odom_times: ODOM message times [s], any order.
    """
    scan_times = np.asarray(scan_times, np.float64)
    odom = np.sort(np.asarray(odom_times, np.float64))
    if odom.size == 0:
        return np.zeros(scan_times.size)
    k = np.searchsorted(odom, scan_times, side="right")      # odom[:k] <= the scan's time
    return np.where(k > 0, scan_times - odom[np.maximum(k - 1, 0)], 0.0)


def usual_period(odom_times: np.ndarray) -> float:
    """The ODOM stream's usual period [s]: the median of its positive intervals (0 with none)."""
    steps = np.diff(np.sort(np.asarray(odom_times, np.float64)))
    steps = steps[steps > 0]
    return float(np.median(steps)) if steps.size else 0.0


RATE_WINDOW = 10
"""The odometry's own rates are taken over this many consecutive ordinary ODOM intervals: a stamp
late or early by up to a period (the logger stamps a message when it arrives) moves a window's rate
by at most 2 / RATE_WINDOW of it, where one interval's rate can double (freiburg-079's reach 2.0 m/s
under its PARAM 0.5 m/s)."""


def odometry_rate_limits(odom_times: np.ndarray, odom_poses: np.ndarray, period: float) -> tuple[float, float]:
    """The fastest speed [m/s] and turn rate [rad/s] the odometry itself shows, (0, 0) where it shows none.

    Each is a window's rate: the path (summed chord lengths; summed absolute heading changes) over
    the duration of :data:`RATE_WINDOW` consecutive ordinary intervals (positive and at most
    :data:`STALE_FACTOR` usual periods: a silence is no measure of a rate, a tied stamp none at
    all), windows sliding by one message. The statistic is the largest window rate that is still
    there when any single ODOM message is struck out: the minimum, over the messages of the fastest
    window, of the largest rate among the windows that do not contain that message. One glitched
    message (a pose that jumps and comes back, a stamp far off, an odometry reset) raises only the
    windows that hold it, so it cannot raise this; a robot that really drove at a speed did so over
    many overlapping windows, so it keeps it (within one window's share of the top rate). A
    velocity limit that the robot's own odometry exceeds is wrong for the bounds that use it
    (:func:`unobserved_motion`, :func:`frozen_silences`).

    Args:
        odom_times: ODOM message times [s], shape (m,), increasing.
        odom_poses: The messages' odometry poses (x, y, theta), shape (m, 3).
        period: The stream's usual period [s] (:func:`usual_period`).
    """
    times = np.asarray(odom_times, np.float64)
    poses = np.asarray(odom_poses, np.float64)
    n = times.size - 1                      # intervals
    if period <= 0 or n < RATE_WINDOW:
        return 0.0, 0.0
    lengths = np.diff(times)
    with np.errstate(all="ignore"):         # a file's huge poses: inf / nan rates, never chosen below
        paths = pose_moves(poses[:-1], poses[1:])
        ordinary = (lengths > 0) & (lengths <= STALE_FACTOR * period)
        sums = [np.concatenate([[0.0], np.cumsum(np.where(ordinary, x, 0.0))]) for x in (lengths, *paths)]
        count = np.concatenate([[0], np.cumsum(ordinary)])
        start = np.arange(n - RATE_WINDOW + 1)
        end = start + RATE_WINDOW
        whole = count[end] - count[start] == RATE_WINDOW            # windows of ordinary intervals only
        out = []
        for c in sums[1:]:
            rate = np.where(whole, (c[end] - c[start]) / (sums[0][end] - sums[0][start]), -np.inf)
            rate[~np.isfinite(rate)] = -np.inf
            out.append(_robust_max(rate))
    return out[0], out[1]


def _robust_max(rate: np.ndarray) -> float:
    """The largest of the sliding windows' ``rate`` (window ``s`` holds messages ``s .. s +
    RATE_WINDOW``; -inf: no window) left when any one message is struck out, 0 when none is left."""
    if not rate.size or not np.isfinite(rate.max()):
        return 0.0
    windows = rate.size
    before = np.maximum.accumulate(rate)                        # best window starting at or before s
    after = np.maximum.accumulate(rate[::-1])[::-1]             # ... at or after s
    top = int(np.argmax(rate))
    worst = np.inf
    for m in range(top, top + RATE_WINDOW + 1):                 # only the fastest window's messages matter
        # windows holding message m start in [m - RATE_WINDOW, m]
        left = before[m - RATE_WINDOW - 1] if m - RATE_WINDOW - 1 >= 0 else -np.inf
        right = after[m + 1] if m + 1 < windows else -np.inf
        worst = min(worst, max(left, right))
    return float(worst) if np.isfinite(worst) else 0.0


def frozen_silences(scan_times: np.ndarray, odom_times: np.ndarray, odom_poses: np.ndarray, period: float,
                    max_speed: float, max_turn_rate: float,
                    velocities: np.ndarray | None = None) -> tuple[np.ndarray, list[tuple[int, float]]]:
    """Seconds per step of ODOM silences inside the step after which the odometry resumed without the
    robot's motion, and ``(step, seconds)`` of each such silence.

    :func:`odometry_staleness` sees a silence only where it covers a scan's time. One that begins
    and ends between two scans leaves both scans' odometry fresh, so the step's move is the
    odometry's increment across the silence: right where the counter went on counting while no
    message came, short of the robot's motion where the counter lost it (seattle's 3.2 s silence
    before its scan 27 reports 4 deg of an 81-deg turn). The two look alike in length (a silence
    longer than :data:`STALE_FACTOR` periods is no evidence of a loss: seattle's 0.06 s stream has
    135 of 19,069 intervals above it, nearly all 0.12-0.19 s of jitter that the counter counted
    through); they differ in what the counter reports. A silence (an interval longer than :data:`STALE_FACTOR` usual periods) has
    *frozen* where the odometry reports across it no more than the robot can do in that ordinary
    latency at its velocity limits (``STALE_FACTOR * period`` at ``max_speed`` and at
    ``max_turn_rate``: the motion model's to cover), while the odometry moved on both sides of it,
    at rates which over the silence's length come to more than that: the counter stood still
    where the robot, by its motion before and after, did not (each rate the odometry's over as
    many seconds of ordinary intervals on its side as the silence lasted, other silences skipped;
    the slower side's counts, per axis). A counter that reports a move across the silence was
    counting (seattle's 2.8 s silence before its scan 26 reports 36 deg and is right). A robot
    that stopped for exactly the silence looks frozen too (seattle's 4 s and 1.4 s before its
    scan 61): that costs a search over the window, which finds the odometry's own pose where
    nothing was lost and the map is clear.

    Args:
        scan_times: Scan times [s], shape (steps,), increasing.
        odom_times: ODOM message times [s], shape (m,), increasing.
        odom_poses: The messages' odometry poses (x, y, theta), shape (m, 3).
        period: The stream's usual period [s] (:func:`usual_period`).
        max_speed: Speed limit [m/s].
        max_turn_rate: Turn-rate limit [rad/s].
        velocities: The messages' reported velocities (tv [m/s], rv [rad/s]), shape (m, 2), where the
            log carries them (None: it does not, CARMEN's converters write 0). A silence both of whose
            ends report velocities that over its length come to no more than the latency's motion at
            the limits (per axis, as "still") is a stop, not a loss: a base that publishes ODOM only
            while it moves falls silent whenever it stands, and its poses alone cannot tell that
            from a counter that lost a motion.
    """
    scan_times = np.asarray(scan_times, np.float64)
    times = np.asarray(odom_times, np.float64)
    poses = np.asarray(odom_poses, np.float64)
    seconds = np.zeros(scan_times.size)
    if period <= 0 or times.size < 2:
        return seconds, []
    lengths = np.diff(times)
    with np.errstate(all="ignore"):
        dist, turn = pose_moves(poses[:-1], poses[1:])
    silent = lengths > STALE_FACTOR * period
    k = np.flatnonzero(silent)
    step = np.searchsorted(scan_times, times[k], side="right")
    inside = (step > 0) & (step < scan_times.size)       # not before the first scan, nor after the last
    inside[inside] = times[k[inside] + 1] <= scan_times[step[inside]]   # over a scan: staleness's
    k, step = k[inside], step[inside]
    if not k.size:
        return seconds, []
    ordinary = ~silent
    span = lengths[k]
    latency = STALE_FACTOR * period
    with np.errstate(all="ignore"):          # a file's huge or non-finite poses compare False: no flag
        sums = [np.concatenate([[0.0], np.cumsum(np.where(ordinary, x, 0.0))]) for x in (lengths, dist, turn)]
        # the nearest ordinary intervals before the silence (from a on) and after it (up to b) lasting `span`
        a = np.maximum(np.searchsorted(sums[0], sums[0][k] - span, side="right") - 1, 0)
        b = np.minimum(np.searchsorted(sums[0], sums[0][k + 1] + span, side="left"), lengths.size)
        before = [c[k] - c[a] for c in sums]
        after = [c[b] - c[k + 1] for c in sums]
        known = (before[0] > 0) & (after[0] > 0)
        speed = np.minimum(before[1] / before[0], after[1] / after[0])
        rate = np.minimum(before[2] / before[0], after[2] / after[0])
        still = within_latency(dist[k], turn[k], period, max_speed, max_turn_rate)
        lost = (speed * span - dist[k] > latency * max_speed) | (rate * span - turn[k] > latency * max_turn_rate)
    frozen = known & still & lost
    if velocities is not None:
        frozen &= ~stopped(velocities, k, span, period, max_speed, max_turn_rate)
    np.add.at(seconds, step[frozen], span[frozen])
    return seconds, [(int(i), float(t)) for i, t in zip(step[frozen], span[frozen])]


def pose_moves(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The chord length [m] and the absolute heading change [rad] from each pose (x, y, theta) of
    ``start`` to the same row of ``end``: the motion the odometry reports between two messages."""
    move = end - start
    return np.hypot(move[:, 0], move[:, 1]), np.abs(wrap_angle(move[:, 2]))


def within_latency(dist: np.ndarray, turn: np.ndarray, period: float, max_speed: float,
                   max_turn_rate: float) -> np.ndarray:
    """Whether a motion of ``dist`` [m] and ``turn`` [rad] is no more than the ordinary latency's at
    the velocity limits (:data:`STALE_FACTOR` periods at ``max_speed`` and at ``max_turn_rate``, per
    axis: what the motion model covers anyway). NaN compares False."""
    latency = STALE_FACTOR * period
    with np.errstate(all="ignore"):
        return (np.asarray(dist) <= latency * max_speed) & (np.asarray(turn) <= latency * max_turn_rate)


def stopped(velocities: np.ndarray, before: np.ndarray, seconds: np.ndarray, period: float, max_speed: float,
            max_turn_rate: float) -> np.ndarray:
    """Per silence, whether the robot stood through it by the velocities its ODOM messages report.

    A silence between messages ``before`` and ``before + 1`` is a stop where both report velocities
    that over its ``seconds`` come to no more than the ordinary latency's motion at the limits
    (:data:`STALE_FACTOR` periods at ``max_speed`` and at ``max_turn_rate``, per axis: what the
    motion model covers anyway). A base that publishes ODOM only while it moves falls silent
    whenever it stands; its poses alone cannot tell that from a counter that lost a motion, its
    reported velocities can. Only for logs that carry velocities (CARMEN's converters write 0).

    Args:
        velocities: The messages' (tv [m/s], rv [rad/s]), shape (m, 2).
        before: Index of the message before each silence, shape (k,); ``before + 1 < m``.
        seconds: Each silence's length [s], shape (k,).
        period: The stream's usual period [s].
        max_speed: Speed limit [m/s].
        max_turn_rate: Turn-rate limit [rad/s].
    """
    vel = np.abs(np.asarray(velocities, np.float64))
    before = np.asarray(before, np.intp)
    seconds = np.asarray(seconds, np.float64)
    with np.errstate(all="ignore"):
        ends = np.maximum(vel[before], vel[before + 1])
        return within_latency(ends[:, 0] * seconds, ends[:, 1] * seconds, period, max_speed, max_turn_rate)


def stale_stops(scan_times: np.ndarray, odom_times: np.ndarray, odom_poses: np.ndarray, velocities: np.ndarray,
                period: float, max_speed: float, max_turn_rate: float) -> np.ndarray:
    """Per scan, whether its stale odometry (:func:`odometry_staleness`) is a stop by :func:`stopped`:
    the ODOM messages before and after the scan's silence both report the robot standing, and their
    poses agree (moved no more than the latency's motion at the limits, per axis, as "still" in
    :func:`frozen_silences`): a base that reports 0 at both ends of a silence over which its poses
    moved drove unlogged between two stops, and that silence is a gap. False where no message
    follows the scan (the stream ended: nothing says how it ended).

    Args:
        scan_times: Scan times [s], shape (steps,).
        odom_times: ODOM message times [s], shape (m,), increasing.
        odom_poses: The messages' odometry poses (x, y, theta), shape (m, 3).
        velocities: The messages' (tv, rv), shape (m, 2).
        period: The stream's usual period [s].
        max_speed: Speed limit [m/s].
        max_turn_rate: Turn-rate limit [rad/s].
    """
    scan_times = np.asarray(scan_times, np.float64)
    times = np.asarray(odom_times, np.float64)
    k = np.searchsorted(times, scan_times, side="right") - 1        # the newest message at or before the scan
    known = (k >= 0) & (k + 1 < times.size)
    out = np.zeros(scan_times.size, bool)
    if known.any():
        kk = k[known]
        poses = np.asarray(odom_poses, np.float64)
        with np.errstate(all="ignore"):          # a file's huge or non-finite poses compare False: no stop
            still = within_latency(*pose_moves(poses[kk], poses[kk + 1]), period, max_speed, max_turn_rate)
        out[known] = still & stopped(velocities, kk, times[kk + 1] - times[kk], period, max_speed, max_turn_rate)
    return out


def unobserved_motion(staleness: np.ndarray, period: float, max_speed: float, max_turn_rate: float,
                      frozen: np.ndarray | None = None) -> np.ndarray:
    """How far [m] and how much [rad] the robot may have moved unseen in each step, (steps, 2) float32.

    A scan whose odometry is older than :data:`STALE_FACTOR` usual periods (the stream stopped
    while the laser went on) carries the robot's odometry pose of that older time: the move into
    its step misses whatever the robot did since, and the move into the next step may bring it in
    late (a cumulative counter that resumes) or never (one that lost it; both look the same). So
    step ``i`` may be off by what the robot can do, at its velocity limits, in the stale time of
    scan ``i`` plus that of scan ``i - 1``. Elsewhere 0: ordinary latency, within a period or two,
    is the motion model's to cover. ``frozen`` (seconds per step, :func:`frozen_silences`) adds the
    silences inside a step after which the odometry resumed without the robot's motion: only that
    step's move misses it. A bound past float32 (a file's huge limits) is the float32 maximum: no
    bound (the gap search caps its window), not an overflow to inf.
    """
    staleness = np.asarray(staleness, np.float64)
    stale = np.where((period > 0) & (staleness > STALE_FACTOR * period), staleness, 0.0)
    unseen = stale.copy()
    unseen[1:] += stale[:-1]
    unseen[0] = 0.0
    if frozen is not None:
        unseen += np.asarray(frozen, np.float64)
    out = np.zeros((staleness.size, 2), np.float32)
    out[:, 0] = np.minimum(unseen * float(max_speed), FLOAT32_MAX)
    out[:, 1] = np.minimum(unseen * float(max_turn_rate), FLOAT32_MAX)
    return out
