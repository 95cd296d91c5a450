"""Recording: the one in-memory form of a robot log that every format reads into and writes from.

One step is one laser scan. The control of step ``i`` moves the robot from its pose at step
``i - 1`` to its pose at step ``i`` (for step 0, from the start pose); this is the paper's
convention, where the ``CTRMAG`` line after a scan holds the time elapsed since the previous
data point. A hijack flag on step ``i`` means the robot was moved, with no data, before step
``i`` was taken: the control of a hijacked step carries no information about the move.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from magslam_warp.errors import MagslamError

POSE_KINDS = ("ground_truth", "reference")
FLOAT32_MAX = float(np.finfo(np.float32).max)
"""The largest float32 [1]: the recording's arrays and the kernels' numbers are float32."""

_DERIVED: "weakref.WeakKeyDictionary[Recording, dict]" = weakref.WeakKeyDictionary()


def _as(array, dtype, name: str, shape: tuple) -> np.ndarray:
    out = np.ascontiguousarray(np.asarray(array, dtype=dtype))
    if out.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, out.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise MagslamError(f"Recording: {name} has shape {out.shape}, expected {want}")
    return out


@dataclass(eq=False)
class Recording:
    """A laser + odometry + magnetometer log, one entry per laser scan.

    A recording without laser (a magnetometer with odometry or reference positions, such as
    :mod:`magslam_warp.io.magcsv`) has zero beams: one entry per magnetometer sample.

    Attributes:
        time: Scan time stamps [s], shape (steps,), float64, non-decreasing.
        ranges: Measured ranges [m], shape (steps, beams), float32. Readings at or above
            ``range_max`` (or equal to ``no_return``) are no-returns; NaN marks a dropout.
        beam_angles: Beam angles in the body frame [rad], shape (beams,), float32, increasing.
        range_min: Smallest valid range [m].
        range_max: Largest valid range [m].
        no_return: The value the sensor reports when a beam has no return [m]
            (81.87 for the paper's SICK LMS200 logs), >= ``range_max``.
        control: Motion-model input per step, shape (steps, 3), float32: dt [s] since the
            previous step, forward speed [m/s], turn rate [rad/s] (counter-clockwise positive).
        compass: Compass heading [rad] per step, shape (steps,), float32, NaN where absent.
        mag: Magnetometer (Bx, By, Bz) in the body frame, sensor units (see
            ``metadata["mag_unit"]``), shape (steps, 3), float32, NaN where absent.
        hijack: True where a hijack happened before this step, shape (steps,), bool.
        pose: Ground-truth or reference pose (x [m], y [m], yaw [rad]) per step, shape
            (steps, 3), float32, or None. Rows may be NaN where a pose is missing.
        pose_kind: ``"ground_truth"`` (a simulator or motion capture) or ``"reference"``
            (for example a corrected CARMEN log), or None without poses.
        metadata: Free-form strings: ``source``, ``sensor``, ``mag_unit``, ``world``, ...
        laser_offset: Position of the laser ahead of the robot's centre along its heading [m]
            (CARMEN's ``robot_frontlaser_offset``; 0 when the scans are taken at the centre). Read
            and written by the CARMEN format and reported by ``info``; the engine still casts rays
            from the robot's centre, so an offset of ``o`` places the scans up to ``o`` off.
        unobserved_motion: How far the robot may have moved [m] and turned [rad] during each
            step without its odometry seeing it, shape (steps, 2), float32, >= 0: a reader that
            sees the odometry fall silent for longer than its usual period puts the silence times
            the robot's velocity limits here (:mod:`magslam_warp.io.carmen`); 0 where the
            odometry covers the step (the default). The control of such a step may be wrong by up
            to this much; the scan-matched proposal searches that window
            (:mod:`magslam_warp.kernels.gapsearch`).
        odometry: The odometry's own increment into each step, shape (steps, 3), float32: forward and
            leftward [m] in the frame of the previous step's odometry pose, and the turn [rad]
            (row 0: zero); None (the default) where a reader has only velocities, and then
            the control's arc stands for it (:func:`arc_increments`). The arc has two degrees of freedom
            (length, turn) for the three of a planar move: a robot that drives and turns between two
            scans ends off the arc's chord, by 0.19 m (95th percentile) a step on csail at its ~1 m a
            scan, 0.62 m when every 2nd scan is dropped (BENCHMARKS.md, *Other sensors and scan
            rates*), so a reader that has the odometry poses (CARMEN) keeps their exact increments
            here; GMapping's motion model takes that increment.
    """

    time: np.ndarray
    ranges: np.ndarray
    beam_angles: np.ndarray
    range_min: float
    range_max: float
    no_return: float
    control: np.ndarray
    compass: np.ndarray | None = None
    mag: np.ndarray | None = None
    hijack: np.ndarray | None = None
    pose: np.ndarray | None = None
    pose_kind: str | None = None
    metadata: dict[str, str] = field(default_factory=dict)
    laser_offset: float = 0.0
    unobserved_motion: np.ndarray | None = None
    odometry: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.ranges = _as(self.ranges, np.float32, "ranges", (None, None))
        steps, beams = self.ranges.shape
        if steps == 0:
            raise MagslamError("Recording: no laser scans")
        if beams == 1:
            raise MagslamError(f"Recording: a scan needs at least 2 beams, got {beams} (or none: a recording without laser)")
        self.time = _as(self.time, np.float64, "time", (steps,))
        self.beam_angles = _as(self.beam_angles, np.float32, "beam_angles", (beams,))
        self.control = _as(self.control, np.float32, "control", (steps, 3))
        nan = np.float32(np.nan)
        self.compass = (np.full(steps, nan, np.float32) if self.compass is None
                        else _as(self.compass, np.float32, "compass", (steps,)))
        self.mag = (np.full((steps, 3), nan, np.float32) if self.mag is None
                    else _as(self.mag, np.float32, "mag", (steps, 3)))
        self.hijack = (np.zeros(steps, bool) if self.hijack is None
                       else _as(self.hijack, bool, "hijack", (steps,)))
        self.unobserved_motion = (np.zeros((steps, 2), np.float32) if self.unobserved_motion is None
                                  else _as(self.unobserved_motion, np.float32, "unobserved_motion", (steps, 2)))
        if self.odometry is not None:
            self.odometry = _as(self.odometry, np.float32, "odometry", (steps, 3))
        if self.pose is not None:
            self.pose = _as(self.pose, np.float32, "pose", (steps, 3))
            if self.pose_kind not in POSE_KINDS:
                raise MagslamError(f"Recording: pose_kind must be one of {POSE_KINDS}, got {self.pose_kind!r}")
        elif self.pose_kind is not None:
            raise MagslamError("Recording: pose_kind given without poses")
        self.range_min = float(self.range_min)
        self.range_max = float(self.range_max)
        self.no_return = float(self.no_return)
        self.laser_offset = float(self.laser_offset)
        self.metadata = {str(k): str(v) for k, v in dict(self.metadata).items()}
        self._validate()

    def _validate(self) -> None:
        if not np.all(np.isfinite(self.time)):
            raise MagslamError("Recording: time holds non-finite values")
        bad = np.flatnonzero(np.diff(self.time) < 0)
        if bad.size:
            raise MagslamError(f"Recording: time goes backwards at step {int(bad[0]) + 1}")
        if not np.all(np.isfinite(self.control)):
            step = int(np.flatnonzero(~np.all(np.isfinite(self.control), axis=1))[0])
            raise MagslamError(f"Recording: control (dt, speed, turn rate) is not finite at step {step}")
        if np.any(self.control[:, 0] < 0):
            step = int(np.flatnonzero(self.control[:, 0] < 0)[0])
            raise MagslamError(f"Recording: negative dt at step {step}")
        if not np.all(np.isfinite(self.beam_angles)) or np.any(np.diff(self.beam_angles) <= 0):
            raise MagslamError("Recording: beam_angles must be finite and increasing")
        if not (np.isfinite(self.range_min) and np.isfinite(self.range_max) and 0 <= self.range_min < self.range_max):
            raise MagslamError(f"Recording: need 0 <= range_min < range_max, got {self.range_min}, {self.range_max}")
        bad = ~(np.isfinite(self.unobserved_motion) & (self.unobserved_motion >= 0))
        if bad.any():
            step = int(np.flatnonzero(bad.any(axis=1))[0])
            raise MagslamError(f"Recording: unobserved_motion must be finite and >= 0, got "
                               f"{self.unobserved_motion[step].tolist()} at step {step}")
        if self.odometry is not None and not np.all(np.isfinite(self.odometry)):
            step = int(np.flatnonzero(~np.all(np.isfinite(self.odometry), axis=1))[0])
            raise MagslamError(f"Recording: odometry (dx, dy, dyaw) is not finite at step {step}")
        if not np.isfinite(self.laser_offset):
            raise MagslamError(f"Recording: laser_offset must be finite, got {self.laser_offset}")
        if not (np.isfinite(self.no_return) and self.no_return >= self.range_max):
            raise MagslamError(f"Recording: no_return ({self.no_return}) must be >= range_max ({self.range_max})")
        if np.any(np.isinf(self.ranges)) or np.any(self.ranges < 0):  # NaN < 0 is False: no copy
            raise MagslamError("Recording: ranges must be >= 0 (NaN marks a dropout, inf is not allowed)")
        if self.pose is not None and np.any(np.isinf(self.pose)):
            raise MagslamError("Recording: pose holds infinite values")
        for name in ("mag", "compass"):   # NaN marks a missing value; inf is no reading a format can hold
            bad = np.isinf(getattr(self, name))
            if bad.any():
                step = int(np.flatnonzero(bad.reshape(self.step_count, -1).any(axis=1))[0])
                raise MagslamError(f"Recording: {name} holds an infinite value at step {step} (NaN marks a missing one)")

    def __getstate__(self):
        """The fields, and :func:`derived_values` where there are any: a recording pickled to a
        worker process or a Ray task takes what was derived from it along."""
        memo = _DERIVED.get(self)
        return (self.__dict__, dict(memo)) if memo else self.__dict__

    def __setstate__(self, state) -> None:
        if isinstance(state, tuple):
            state, memo = state
            _DERIVED[self] = {key: _read_only(value) for key, value in memo.items()}
        self.__dict__.update(state)

    # --- derived views -------------------------------------------------------------------
    @property
    def step_count(self) -> int:
        """Number of laser scans."""
        return int(self.ranges.shape[0])

    @property
    def beam_count(self) -> int:
        """Beams per scan."""
        return int(self.ranges.shape[1])

    @property
    def has_laser(self) -> bool:
        """True when the scans have beams (False for a magnetometer-only recording)."""
        return self.beam_count > 0

    @property
    def has_mag(self) -> bool:
        """True when any step has a planar magnetometer reading (Bx and By)."""
        return bool(np.any(np.isfinite(self.mag[:, 0]) & np.isfinite(self.mag[:, 1])))

    @property
    def has_compass(self) -> bool:
        return bool(np.any(np.isfinite(self.compass)))

    @property
    def mag_planar(self) -> np.ndarray:
        """sqrt(Bx^2 + By^2) per step, the paper's rotation-invariant anomaly value; NaN where absent."""
        return np.hypot(self.mag[:, 0], self.mag[:, 1]).astype(np.float32)

    @property
    def hijack_steps(self) -> np.ndarray:
        """Indices of the steps that follow a hijack."""
        return np.flatnonzero(self.hijack)

    def segments(self) -> list[tuple[int, int]]:
        """Half-open step ranges between hijacks, in order."""
        cuts = [0, *[int(s) for s in self.hijack_steps if s > 0], self.step_count]
        return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]

    def no_return_mask(self) -> np.ndarray:
        """True where a reading is a no-return (>= range_max) or a dropout (NaN)."""
        r = self.ranges
        return ~np.isfinite(r) | (r >= np.float32(self.range_max))

    def odometry_increments(self) -> np.ndarray:
        """Per step, the odometry's increment (dx, dy [m] in the previous pose's frame, dyaw [rad]),
        shape (steps, 3), float32: :attr:`odometry` where the reader kept it, else each step's
        control arc from the origin (:func:`arc_increments`). What the odometry says the robot did,
        as the sign test of :mod:`magslam_warp.engine.odometry_sign` reads it; the motion model
        composes :attr:`odometry` only with ``exact_odometry``."""
        if self.odometry is not None:
            return self.odometry
        return arc_increments(self.control).astype(np.float32)

    def dead_reckoning(self, start=(0.0, 0.0, 0.0), restart_at_hijack: bool = True) -> np.ndarray:
        """Integrate the odometry into poses (x, y, yaw), shape (steps, 3), float64.

        Composes :attr:`odometry`'s increments where the recording has them, else integrates the
        control by the same exact arc model as the motion kernel, with no noise
        (:func:`dead_reckon`). At a hijack the integration restarts from ``start`` when
        ``restart_at_hijack`` is true.
        """
        restart = self.hijack if restart_at_hijack else np.zeros(self.step_count, bool)
        return dead_reckon(self.control, self.odometry, restart, start)

    def distance_along(self) -> np.ndarray:
        """Distance travelled up to each step [m], shape (steps,): along the poses when present
        (hijack jumps not counted, :func:`path_distance`), else |speed| * dt summed from step 1."""
        if self.pose is not None:
            return path_distance(self.pose[:, :2].astype(float), self.hijack)
        moved = np.abs(self.control[:, 0].astype(float) * self.control[:, 1].astype(float))
        moved[0] = 0.0
        return np.cumsum(moved)

    def path_length(self) -> float:
        """Distance travelled [m]: the last entry of :meth:`distance_along` (0 without steps)."""
        d = self.distance_along()
        return float(d[-1]) if d.size else 0.0

    def slice(self, start: int, stop: int) -> "Recording":
        """Steps ``start:stop`` as a new recording (a hijack on the first step is kept)."""
        if not (0 <= start < stop <= self.step_count):
            raise MagslamError(f"Recording: bad slice {start}:{stop} of {self.step_count} steps")
        return self.select(np.arange(start, stop))

    def select(self, steps: np.ndarray, hijack_at: np.ndarray | None = None) -> "Recording":
        """The given steps (in order) as a new recording; ``hijack_at`` overrides the hijack flags."""
        steps = np.asarray(steps, dtype=np.int64)
        return dataclasses.replace(
            self,
            time=self.time[steps], ranges=self.ranges[steps], control=self.control[steps],
            compass=self.compass[steps], mag=self.mag[steps],
            hijack=self.hijack[steps] if hijack_at is None else hijack_at,
            pose=None if self.pose is None else self.pose[steps],
            unobserved_motion=self.unobserved_motion[steps], metadata=dict(self.metadata),
            odometry=None if self.odometry is None else self.odometry[steps],
        )

    def equals(self, other: "Recording") -> bool:
        """Exact equality of every array (NaN equal to NaN) and of the scalar fields."""
        def same(a, b):
            if a is None or b is None:
                return a is None and b is None
            return a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        return (same(self.time, other.time) and same(self.ranges, other.ranges)
                and same(self.beam_angles, other.beam_angles) and same(self.control, other.control)
                and same(self.compass, other.compass) and same(self.mag, other.mag)
                and same(self.hijack, other.hijack) and same(self.pose, other.pose)
                and same(self.unobserved_motion, other.unobserved_motion)
                and same(self.odometry, other.odometry)
                and self.pose_kind == other.pose_kind
                and (self.range_min, self.range_max, self.no_return, self.laser_offset)
                == (other.range_min, other.range_max, other.no_return, other.laser_offset))


def _read_only(value):
    """``value`` with its arrays (alone or in a tuple) read-only again, as they were kept: an
    unpickled array is writeable."""
    for a in value if isinstance(value, tuple) else (value,):
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return value


def derived_values(recording: Recording) -> dict:
    """The memo of values that pure functions derive from ``recording``'s arrays and that cost
    enough to compute once (the engine's odometry sign scores, :mod:`magslam_warp.engine.odometry_sign`):
    each function keeps its values under its own keys. One memo per recording object, never
    shared with a new recording (``dataclasses.replace``, :meth:`Recording.select`), and carried
    with the recording when it is pickled (a sweep's worker processes and Ray tasks get the
    sweep's values instead of computing them again; arrays come back read-only). A recording's
    arrays are not changed in place once it is made (what changes one makes a new recording), so
    its values stay true."""
    memo = _DERIVED.get(recording)
    if memo is None:
        memo = _DERIVED[recording] = {}
    return memo


def dead_reckon(control: np.ndarray, odometry: np.ndarray | None, restart: np.ndarray,
                start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Poses (x, y, yaw), shape (steps, 3), float64, composed step by step from ``start``: each
    step's odometry increment (``odometry`` rows, :attr:`Recording.odometry`), or where ``odometry``
    is None its ``control`` row's exact arc (:func:`integrate_arc`); from ``start`` again at every
    step where ``restart`` is true (before that step's move)."""
    out = np.empty((len(control), 3))
    x, y, th = (float(v) for v in start)
    inc = None if odometry is None else np.asarray(odometry).astype(np.float64)
    for i, (dt, v, w) in enumerate(np.asarray(control).astype(np.float64)):
        if restart[i]:
            x, y, th = (float(v) for v in start)
        if inc is None:
            x, y, th = integrate_arc(x, y, th, v, w, dt)
        else:
            dx, dy, dth = inc[i]
            c, s = math.cos(th), math.sin(th)
            x, y, th = x + c * dx - s * dy, y + s * dx + c * dy, float(wrap_angle(th + dth))
        out[i] = (x, y, th)
    return out


def integrate_arc(x: float, y: float, yaw: float, speed: float, turn_rate: float, dt: float):
    """Exact constant-speed, constant-turn-rate motion over dt (straight line when turn_rate ~ 0)."""
    if abs(turn_rate) < 1e-6:
        return (x + speed * dt * np.cos(yaw), y + speed * dt * np.sin(yaw), wrap_angle(yaw))
    r = speed / turn_rate
    yaw2 = yaw + turn_rate * dt
    return (x + r * (np.sin(yaw2) - np.sin(yaw)), y - r * (np.cos(yaw2) - np.cos(yaw)), wrap_angle(yaw2))


def arc_increments(control: np.ndarray) -> np.ndarray:
    """Per step, the increment (dx, dy, dyaw) of the control's (dt, speed, turn rate) arc from the
    origin, shape (steps, 3), float64."""
    control = np.asarray(control, dtype=np.float64)
    out = np.zeros((control.shape[0], 3))
    for i, (dt, v, w) in enumerate(control):
        out[i] = integrate_arc(0.0, 0.0, 0.0, v, w, dt)
    return out


def pose_increments(poses: np.ndarray) -> np.ndarray:
    """Per step, the move from the previous pose (x, y, yaw) in that pose's frame: (dx, dy, dyaw),
    shape (steps, 3), float64, row 0 zero; the inverse of :meth:`Recording.dead_reckoning`'s composition."""
    poses = np.asarray(poses, dtype=np.float64)
    out = np.zeros((poses.shape[0], 3))
    if poses.shape[0] > 1:
        d = np.diff(poses[:, :2], axis=0)
        c, s = np.cos(poses[:-1, 2]), np.sin(poses[:-1, 2])
        out[1:, 0] = c * d[:, 0] + s * d[:, 1]
        out[1:, 1] = -s * d[:, 0] + c * d[:, 1]
        out[1:, 2] = wrap_angle(np.diff(poses[:, 2]))
    return out


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi if np.ndim(a) else (float(a) + np.pi) % (2 * np.pi) - np.pi


def path_distance(xy: np.ndarray, jumps: np.ndarray | None = None) -> np.ndarray:
    """Distance travelled along a path up to each point [m], shape (N,).

    Args:
        xy: Points (N, 2); NaN rows contribute nothing.
        jumps: Bool (N,): the move into point i is a hijack (not travelled).
    """
    xy = np.asarray(xy, float)
    if xy.shape[0] == 0:
        return np.zeros(0)
    d = np.hypot(*np.diff(xy, axis=0).T)
    d = np.where(np.isfinite(d), d, 0.0)
    if jumps is not None:
        d = np.where(np.asarray(jumps, bool)[1:], 0.0, d)
    return np.concatenate([[0.0], np.cumsum(d)])
