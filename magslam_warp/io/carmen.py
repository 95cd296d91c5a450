"""CARMEN robot logs (``.log``, ``.clf``), read and written.

One line per message; every message ends with ``ipc_timestamp ipc_hostname logger_timestamp``.
The reader understands::

    FLASER n r1..rn x y theta odom_x odom_y odom_theta ts host logger_ts      (RLASER: rear laser)
    ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode
                n r1..rn m e1..em laser_x laser_y laser_theta robot_x robot_y robot_theta
                tv rv forward_safety side_safety turn_axis ts host logger_ts   (ROBOTLASER2: rear)
    RAWLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode
              n r1..rn m e1..em ts host logger_ts                            (RAWLASER2: rear)
    ODOM x y theta tv rv accel ts host logger_ts
    TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ts host logger_ts
    PARAM name value ...
    # comment

How a :class:`Recording` is built (the policies are pure functions in
:mod:`magslam_warp.io.carmen_repairs`; docs/FORMATS.md gives them with the numbers of the public
logs; each repair is one ``UserWarning`` and a line of ``metadata["repairs"]``):

* Each front-laser message is a step (``laser="rear"`` picks RLASER / ROBOTLASER2). A message
  with more fields than its counts declare is an error, never a shifted parse. One laser's scans
  come from one message type: ROBOTLASER1, else FLASER, else RAWLASER1 (the laser-new module's
  scan without a pose: it takes the ODOM pose interpolated to its stamp, as CARMEN's robot module
  does; the ODOM message before it in the file where the stamps have no resolution). Laser lines
  whose odometry fields never change while ODOM moves are posed the same way. RAWLASER1 beside
  ROBOTLASER1 is CARMEN's own layout and skipped silently; FLASER beside ROBOTLASER1 (the same
  scans twice) is skipped and reported.
* Readings that measure nothing: ``inf`` (a ROS LaserScan's no-return, REP 117) becomes a
  no-return at ``no_return``; ``nan`` and ``-inf`` become NaN dropouts, and so does exactly 0 (no
  echo: GMapping skips a reading of 0; see :func:`make_recording`); a negative finite reading is
  an error. Reported once with the counts.
* Time = the message's ``ts`` after the time policy (``time="repair"``, or ``"strict"`` to refuse):
  stamps that go backwards, or repeat while the odometry pose changes, are set just after their
  predecessor; stamps with no usable resolution (fewer distinct values than half the scans) give
  way to the lines' logger_timestamps where those are usable on every laser, ODOM and TRUEPOS line,
  else they are replaced by a clock from the ODOM stream (its stamps, else its message count times a period
  from the robot's velocity limits, :func:`clock_period_from_motion`). ``dt[0] = 0``,
  ``dt[i] = time[i] - time[i-1]``.
* Beam angles: ROBOTLASER1 gives ``start_angle + k * angular_res``; FLASER uses the PARAMs
  ``laser_front_laser_fov`` / ``laser_front_laser_resolution``, each read in degrees or radians,
  whichever fits the beam count (:func:`scan_geometry`), when present, else CARMEN's own guess
  from the beam count (``carmen_laser_guess_fov`` / ``carmen_laser_guess_angle_increment``: start
  -90 deg, 1 deg for 180/181 beams, 0.5 deg for 360/361, 0.25 deg for 400/401; 180 deg for any
  other count, reported for counts above 401, whose lasers usually cover 240-270 deg).
* ``range_max`` (readings at or above it are no-returns): ROBOTLASER1 max_range, else PARAM
  ``robot_front_laser_max`` (``robot_rear_laser_max``), else the spike of readings at the data's
  maximum (:func:`find_no_return`), else 80 m (CARMEN's SICK default). ``no_return`` is the most
  common reading at or above it.
* Motion (``motion="auto"``): ODOM ``tv``/``rv`` linearly interpolated to each laser time
  (clamped at the ends) when the log has ODOM messages with non-zero velocities; otherwise
  (``motion="poses"``) the differences of the laser line's odometry poses
  (:func:`magslam_warp.io._common.motion_from_poses`, the inverse of the motion model's arc).
  Unless ``motion="odom"``, the laser lines' exact odometry increments are kept too
  (``Recording.odometry``) where the control's arcs miss them (a drive-then-turn between scans).
* Poses: TRUEPOS, interpolated to the laser times, is ``pose_kind="ground_truth"``. Without it, a
  laser pose (x y theta) that differs from the raw odometry pose shifted by the front-laser
  offset (PARAM ``robot_frontlaser_offset``, or a constant shift no PARAM declares) on any step
  marks a corrected log: those laser poses become ``pose_kind="reference"``. The offset is kept
  in ``Recording.laser_offset``; ``metadata["pose_source"]`` says which and why. A rear laser
  looks backwards (CARMEN writes its pose as the odometry turned by pi, shifted along that
  heading): its beam angles are turned by pi and its offset is negative along the robot's heading.
* Odometry gaps (``Recording.unobserved_motion``): steps whose odometry may have missed motion
  (stale scans, :func:`odometry_staleness`; frozen ODOM silences inside a step,
  :func:`frozen_silences`) get their unobserved time at the velocity limits: the PARAMs, else
  0.5 m/s and 0.8 rad/s, raised to the odometry's own fastest rates
  (:func:`odometry_rate_limits`) where those are higher, reported. Where the ODOM lines carry
  velocities, a silence (stale or inside a step) between two messages that report the robot
  standing is a stop, not a gap (:func:`stopped`, :func:`stale_stops`).
* A ``# HIJACK`` comment (or a bare ``HIJACK`` line, as in the paper's logs) flags the next step;
  marks after the last scan, or repeated before one scan, are reported.
* Other CARMEN messages (SONAR, BUMPER, GPSNMEA, NMEAGGA, SYNC, VERSION, RAWLASER3/4, LASER3,
  ...) are skipped and counted in ``metadata["carmen_skipped"]``. A gzipped log is read as it is;
  CRLF line ends, tabs, a byte-order mark, Latin-1 host names and scientific notation are read.

The writer emits PARAM lines, then per step ODOM (the dead-reckoned pose, tv = speed,
rv = turn rate), TRUEPOS (ground truth only) and FLASER (laser pose = the reference pose for a
reference recording, else the odometry pose shifted by the laser offset), all at the step's time stamp, so reading the
file back is exact for what CARMEN can carry. Lost: magnetometer, compass, dt[0] (always 0) and
any dt that is not the float32 difference of consecutive stamps. Beam angles that are not evenly
spaced, ``range_min`` and ``no_return`` travel in this package's own PARAMs
(``magslam_beam_angles``, ``magslam_range_min``, ``magslam_no_return``).
"""

from __future__ import annotations

import contextlib
import gzip
import io
import os
import re
import warnings
from collections import Counter

import numpy as np

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io._common import (FLOAT32_MAX, angles_are_linspace, checked, format_float32, format_float32_array,
                                     float32_rows, format_float64, interpolate, is_gzip_name, is_number,
                                     linspace_angles, make_recording, motion_from_poses, parse_float,
                                     read_input_bytes, text_lines_and_fields)
from magslam_warp.io.carmen_repairs import (CLOCK_QUANTILE, RATE_WINDOW, STALE_FACTOR, carmen_guess_angles,
                                            clock_period_from_motion, find_no_return, frozen_silences,
                                            odometry_rate_limits, odometry_staleness, repair_stamps, scan_geometry,
                                            stale_stops, unobserved_motion, usual_period)
from magslam_warp.recording import Recording, arc_increments, pose_increments, wrap_angle

DEFAULT_RANGE_MAX = 80.0
"""No-return threshold [m] when neither a PARAM nor the data name one (CARMEN's SICK default)."""
DEFAULT_MAX_T_VEL = 0.5
"""Robot speed limit [m/s] for the derived clock without PARAM robot_max_t_vel (a B21 / Pioneer)."""
DEFAULT_MAX_R_VEL = 0.8
"""Robot turn-rate limit [rad/s] for the derived clock without PARAM robot_max_r_vel."""
TIME_POLICIES = ("repair", "strict")
READER_FINDINGS = ("source", "carmen_skipped", "time_repair", "no_return_source", "pose_source", "repairs",
                   "odometry_gaps", "laser_mount")
"""Metadata the reader derives from a log, not written back (the written log has none of those defects)."""
POSE_TOLERANCE_M = 1e-3
"""Laser and odometry poses printed to a log agree to this [m] (and rad) when they are the same pose."""
MAX_LINE_CHARS = 1 << 20
"""Longest line read [characters]: ten times the 100,000 of CARMEN's own playback
(``logger/playback.c`` ``MAX_LINE_LENGTH``), over 100,000 readings at the logger's ``%.3f``. A line
is split into Python strings (about 60 bytes per field), so without a bound one line of a
40 KB gzipped log (20 million readings) cost a gigabyte; with it, a line costs at most ~40 MB."""
_MESSAGE_NAME = re.compile(r"^[A-Z][A-Z0-9_]*$")
LASER_TYPES = {"front": ("FLASER", "ROBOTLASER1"), "rear": ("RLASER", "ROBOTLASER2")}
CARMEN_KNOWN_BEAMS = (180, 181, 360, 361, 400, 401)
"""Beam counts for which CARMEN's ``carmen_laser_guess_fov`` knows the SICK / PLS field of view."""
RAW_LASER_TYPES = {"front": "RAWLASER1", "rear": "RAWLASER2"}
"""The laser-new module's message of each laser (no pose: the robot module's ROBOTLASER adds it)."""


def _logger_stamp(tokens: list[str], ts_index: int) -> float:
    """The logger_timestamp of a line whose ipc_timestamp is at ``ts_index`` (NaN where it has none)."""
    if len(tokens) != ts_index + 3:
        return float("nan")
    try:
        value = parse_float(tokens[ts_index + 2])
    except ValueError:
        return float("nan")
    return value if np.isfinite(value) else float("nan")


class _Stream:
    """The scans of one laser message type (FLASER, ROBOTLASER1 or RAWLASER1 for the front laser)."""

    def __init__(self) -> None:
        self.scans: list[np.ndarray] = []
        self.rows: list[tuple] = []       # ts, laser x y theta, odom x y theta (NaN for RAWLASER)
        self.logger: list[float] = []     # each scan's logger_timestamp (NaN where the line has none)
        self.lines: list[int] = []
        self.odom_counts: list[int] = []  # ODOM messages read before each scan (file order)
        self.configs: list[tuple | None] = []  # ROBOTLASER / RAWLASER (start, res, max_range, fov, line) or None
        self.hijack: list[bool] = []
        self.pending = False              # a HIJACK mark waits for this stream's next scan
        self.beams: int | None = None
        self.invalid: Counter = Counter()  # readings that measure nothing, by kind (see _count_invalid)


def read_carmen(path: str | os.PathLike, *, laser: str = "front", motion: str = "auto", time: str = "repair",
                clock_period: float = 0.0, **options) -> Recording:
    """Read a CARMEN log (see the module docstring for what becomes what and what is repaired).

    Each repair is reported once, as a ``UserWarning`` that names the file, what was done and to
    how many scans, and is listed in ``metadata["repairs"]`` (``info`` shows it).

    Args:
        path: The ``.log`` / ``.clf`` file (or ``.log.gz``).
        laser: ``"front"`` (FLASER / ROBOTLASER1) or ``"rear"`` (RLASER / ROBOTLASER2).
        motion: ``"auto"``, ``"odom"`` (ODOM velocities) or ``"poses"`` (laser-line odometry).
        time: ``"repair"`` (default: repair stamps that go backwards, repeat while the robot
            moves, or have no usable resolution) or ``"strict"`` (refuse such a log).
        clock_period: Seconds per ODOM message (per scan in a log without ODOM) of the clock that
            replaces unusable stamps; 0 derives it from the robot's velocity limits.

    Raises:
        MagslamError: ``<file>:<line>: <what was expected>`` for a malformed known message.
    """
    if options:
        raise MagslamError(f"{os.fspath(path)}: unknown CARMEN reader options {sorted(options)}")
    if laser not in LASER_TYPES:
        raise MagslamError(f"{os.fspath(path)}: laser must be 'front' or 'rear', got {laser!r}")
    if motion not in ("auto", "odom", "poses"):
        raise MagslamError(f"{os.fspath(path)}: motion must be 'auto', 'odom' or 'poses', got {motion!r}")
    if time not in TIME_POLICIES:
        raise MagslamError(f"{os.fspath(path)}: time must be 'repair' or 'strict', got {time!r}")
    if not (np.isfinite(clock_period) and clock_period >= 0):
        raise MagslamError(f"{os.fspath(path)}: clock_period must be >= 0 s, got {clock_period!r}")
    data = read_input_bytes(path)          # gunzips ``.log.gz`` (capped by the declared size)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # old logs carry odd host names; numbers are ASCII anyway
    parser = _CarmenParser(path, laser, motion, time, clock_period)
    rec = parser.parse(text.removeprefix("\ufeff"))   # a byte-order mark from a Windows editor
    for line in parser.repairs:
        warnings.warn(f"{os.fspath(path)}: {line}", stacklevel=2)
    return rec


class _CarmenParser:
    def __init__(self, path, laser: str, motion: str, time_policy: str = "repair", clock_period: float = 0.0):
        self.path = path
        self.time_policy = time_policy
        self.clock_period = float(clock_period)
        self.repairs: list[str] = []
        self.hijack_lines: list[int] = []
        self.doubled_hijacks = 0
        self.laser_names = LASER_TYPES[laser]
        self.raw_name = RAW_LASER_TYPES[laser]
        self.streams = {name: _Stream() for name in (*self.laser_names, self.raw_name)}
        self.laser = laser
        self.motion = motion
        self.params: dict[str, str] = {}
        self.param_lines: dict[str, int] = {}  # line of each PARAM's (last) definition, for its errors
        self.odom: list[tuple] = []  # ts, x, y, theta, tv, rv
        self.truepos: list[tuple] = []  # ts, x, y, theta
        self.odom_logger: list[float] = []     # their logger_timestamps (NaN where a line has none)
        self.truepos_logger: list[float] = []
        self.hijack_next = False
        self.skipped: Counter = Counter()

    def err(self, line: int, msg: str) -> MagslamError:
        return input_error(self.path, msg, line=line)

    def param_err(self, name: str, msg: str) -> MagslamError:
        """An error about PARAM ``name``, at the line that defined it."""
        return input_error(self.path, f"PARAM {name}{msg}", line=self.param_lines.get(name))

    def parse(self, text: str) -> Recording:
        lines, fields = text_lines_and_fields(text)
        cut = not text.endswith(("\n", "\r"))   # a logger killed mid-write ends inside a line
        for number, raw in enumerate(lines, start=1):
            if len(raw) > MAX_LINE_CHARS:
                raise self.err(number, f"line of {len(raw)} characters, longer than the {MAX_LINE_CHARS} read "
                                       f"(CARMEN's own playback reads 100000; no laser gives so many readings)")
            tokens = fields(raw)
            if not tokens or not tokens[0]:
                continue
            try:
                self._message(number, tokens)
            except MagslamError:
                if not (cut and number == len(lines)):
                    raise
                # as for an MCAP without its footer: what came before is the log
                self.repairs.append(f"the log ends inside line {number} (no line end after it: the logger was cut "
                                    "off) and that message is incomplete; it is skipped")
        self._select_stream(max(1, text.count("\n")))
        if self.stream.pending:
            self.repairs.append(f"HIJACK at line {self.hijack_lines[-1]} follows the last laser scan: there is no "
                                "scan for it to flag; ignored")
        if self.doubled_hijacks:
            self.repairs.append(f"{self.doubled_hijacks} HIJACK mark(s) repeat one before the same scan; a scan "
                                "can follow one hijack only, so each run of marks counts once")
        return self._build()

    def _message(self, number: int, tokens: list[str]) -> None:
        """Read one message (a line's fields); errors name line ``number``. Nothing is kept of a line
        that raises."""
        kind = tokens[0]
        if kind.startswith("#"):
            if " ".join(tokens).lstrip("#").strip().upper() == "HIJACK":
                self._mark_hijack(number)
            return
        if kind in ("FLASER", "RLASER"):
            if kind == self.laser_names[0]:
                self._flaser(number, tokens)
            else:
                self.skipped[kind] += 1
        elif kind in ("ROBOTLASER1", "ROBOTLASER2"):
            if kind == self.laser_names[1]:
                self._robotlaser(number, tokens)
            else:
                self.skipped[kind] += 1
        elif kind == self.raw_name:
            self._rawlaser(number, tokens)
        elif kind == "ODOM":
            v = self._floats(number, tokens, 1, 7, "ODOM x y theta tv rv accel timestamp")
            self._check_tail(number, tokens, 7, "ODOM x y theta tv rv accel")
            self.odom.append((v[6], v[0], v[1], v[2], v[3], v[4]))
            self.odom_logger.append(_logger_stamp(tokens, 7))
        elif kind == "TRUEPOS":
            v = self._floats(number, tokens, 1, 7, "TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta "
                                                    "timestamp", nan_ok=(0, 1, 2))
            self.truepos.append((v[6], v[0], v[1], v[2]))
            self.truepos_logger.append(_logger_stamp(tokens, 7))
        elif kind == "PARAM":
            if len(tokens) < 3:
                raise self.err(number, "PARAM needs a name and a value")
            self.params[tokens[1]] = tokens[2]
            self.param_lines[tokens[1]] = number
        elif kind == "HIJACK":
            self._mark_hijack(number)
        elif _MESSAGE_NAME.match(kind):
            self.skipped[kind] += 1
        else:
            raise self.err(number, f"expected a CARMEN message name (FLASER, ROBOTLASER1, ODOM, "
                                   f"TRUEPOS, PARAM, ...), got {kind[:40]!r}")

    def _mark_hijack(self, number: int) -> None:
        if self.hijack_next:
            self.doubled_hijacks += 1
        self.hijack_next = True
        for stream in self.streams.values():
            stream.pending = True
        self.hijack_lines.append(number)

    def _select_stream(self, last_line: int) -> None:
        """Pick the laser messages that make the steps: ROBOTLASER (it carries its geometry and
        max range), else FLASER, else RAWLASER with poses from the ODOM stream. A log that holds
        two of them for one laser holds each scan twice: the others are skipped and reported."""
        flaser, robotlaser = self.laser_names
        order = (robotlaser, flaser, self.raw_name)
        chosen = next((name for name in order if self.streams[name].scans), None)
        if chosen is None:
            other_side = [name for name in (*LASER_TYPES["rear" if self.laser == "front" else "front"],
                                            RAW_LASER_TYPES["rear" if self.laser == "front" else "front"])
                          if self.skipped[name]]
            hint = (f"; it has {', '.join(other_side)} lines: laser={'rear' if self.laser == 'front' else 'front'} "
                    "reads them") if other_side else ""
            raise self.err(last_line, f"no {flaser}, {robotlaser} or {self.raw_name} messages found (expected a "
                                      f"CARMEN laser log){hint}")
        others = [name for name in order if name != chosen and self.streams[name].scans]
        for name in others:
            self.skipped[name] += len(self.streams[name].scans)
        twice = [name for name in others if name != self.raw_name]   # RAWLASER beside ROBOTLASER is CARMEN's norm
        if twice:
            self.repairs.append(f"the log holds {chosen} ({len(self.streams[chosen].scans)}) and "
                                + " and ".join(f"{name} ({len(self.streams[name].scans)})" for name in twice)
                                + f" lines for the {self.laser} laser: read {chosen}, the others are skipped "
                                  "(the same scans written twice)")
        self.stream = stream = self.streams[chosen]
        self.stream_name = chosen
        self.scan_logger = stream.logger
        logger = self._logger_clock(np.array([row[0] for row in stream.rows]))
        self.on_logger_clock = logger is not None
        if logger is not None:
            stream.rows = [(t, *row[1:]) for t, row in zip(logger, stream.rows)]
        if chosen == self.raw_name:
            self._rawlaser_poses(stream)
        else:
            self._constant_line_odometry(stream)
        self.scans, self.scan_rows, self.scan_line = stream.scans, stream.rows, stream.lines
        self.scan_odom, self.configs, self.hijack, self.beams = stream.odom_counts, stream.configs, stream.hijack, \
            stream.beams
        self.invalid = stream.invalid

    # --- messages --------------------------------------------------------------------------
    def _floats(self, number: int, tokens: list[str], start: int, count: int, what: str,
                nan_ok: tuple[int, ...] = ()) -> list[float]:
        if len(tokens) < start + count:
            raise self.err(number, f"{tokens[0]} has {len(tokens) - 1} fields, expected '{what} ...'")
        try:
            out = [parse_float(t) for t in tokens[start:start + count]]
        except ValueError:
            bad = next(t for t in tokens[start:start + count] if not is_number(t))
            raise self.err(number, f"{tokens[0]} field {bad[:40]!r} is not a number (expected '{what}')") from None
        if not all(np.isfinite(v) or (k in nan_ok and v != v) for k, v in enumerate(out)):
            raise self.err(number, f"{tokens[0]} holds a non-finite value (expected '{what}')")
        if any(abs(v) > FLOAT32_MAX for v in out):
            raise self.err(number, f"{tokens[0]} holds a value beyond float32 (expected '{what}')")
        return out

    def _count(self, number: int, tokens: list[str], at: int, what: str) -> int:
        if len(tokens) <= at:
            raise self.err(number, f"{tokens[0]} ends before its {what}")
        try:
            n = int(tokens[at])
        except ValueError:
            raise self.err(number, f"{tokens[0]} {what} must be an integer, got {tokens[at][:40]!r}") from None
        if n < 0 or at + 1 + n > len(tokens):
            noun = what.replace("count", "").strip() + "s"
            raise self.err(number, f"{tokens[0]} declares {n} {noun} "
                                   f"but the line has only {len(tokens) - at - 1} more fields")
        return n

    def _ranges(self, number: int, tokens: list[str], start: int, n: int) -> np.ndarray:
        stream = self.streams[tokens[0]]
        if n < 2:
            raise self.err(number, f"{tokens[0]} has {n} readings, expected at least 2")
        if stream.beams is not None and n != stream.beams:
            raise self.err(number, f"{tokens[0]} has {n} readings, expected {stream.beams} like the first scan")
        try:
            if any("_" in t for t in tokens[start:start + n]):
                raise ValueError
            values = np.array(tokens[start:start + n], dtype=np.float64)
        except ValueError:
            raise self.err(number, f"{tokens[0]} ranges must be numbers [m]") from None
        finite = np.isfinite(values)
        if not finite.all():
            for k in np.flatnonzero(np.isinf(values)):      # 1e400 overflows to inf: not a no-return
                if tokens[start + k].lstrip("+-").lower() not in ("inf", "infinity"):
                    raise self.err(number, f"{tokens[0]} ranges must fit float32 (reading {k + 1} "
                                           f"{tokens[start + k][:40]!r})")
        if np.any(values[finite] < 0):
            raise self.err(number, f"{tokens[0]} ranges must be >= 0 [m] (a negative finite reading)")
        if np.any(values[finite] > FLOAT32_MAX):
            raise self.err(number, f"{tokens[0]} ranges must fit float32 (a reading beyond 3.4e38 m)")
        if not finite.all():
            self._count_invalid(values, stream.invalid)
        stream.beams = n
        return values.astype(np.float32)

    @staticmethod
    def _count_invalid(values: np.ndarray, invalid: Counter) -> None:
        """Turn the readings that measure nothing into the Recording's marks, counting each kind.

        ``+inf`` (a ROS-converted no-return, REP 117) stays ``inf`` until the no-return value is
        known (:meth:`_build`); ``-inf`` (too close) and ``nan`` (an error) become NaN dropouts,
        which neither mark nor clear a cell. (A reading of 0 m is made a dropout for every format
        by :func:`~magslam_warp.io._common.make_recording`.)
        """
        invalid["+inf"] += int(np.count_nonzero(np.isposinf(values)))
        invalid["-inf"] += int(np.count_nonzero(np.isneginf(values)))
        invalid["nan"] += int(np.count_nonzero(np.isnan(values)))
        values[np.isneginf(values)] = np.nan

    def _report_invalid(self, no_return: float) -> None:
        """One line for the readings that measured nothing (:meth:`_count_invalid`)."""
        done = []
        if self.invalid["+inf"]:
            done.append(f"{self.invalid['+inf']} 'inf' became no-returns ({no_return:g} m)")
        drop = [f"{self.invalid[k]} '{k}'" for k in ("nan", "-inf") if self.invalid[k]]
        if drop:
            done.append(", ".join(drop) + " became dropouts")
        total = sum(self.invalid.values())
        if total:
            self.repairs.append(f"{total} laser readings measured nothing: " + "; ".join(done))

    def _add_scan(self, kind: str, number: int, ranges, ts, laser_pose, odom_pose, config, logger) -> None:
        stream = self.streams[kind]
        stream.scans.append(ranges)
        stream.rows.append((ts, *laser_pose, *odom_pose))
        stream.logger.append(logger)
        stream.lines.append(number)
        stream.odom_counts.append(len(self.odom))
        stream.configs.append(config)
        stream.hijack.append(stream.pending)
        stream.pending = False
        self.hijack_next = False

    def _check_tail(self, number: int, tokens: list[str], at: int, what: str) -> None:
        """A message ends with ``ipc_timestamp ipc_hostname logger_timestamp`` after its fields at
        ``[.., at)``: at most those three fields may follow (older logs drop the last two)."""
        extra = len(tokens) - at
        if extra > 3:
            raise self.err(number, f"{tokens[0]} has {extra} fields after '{what}', expected 'ipc_timestamp "
                                   f"ipc_hostname logger_timestamp' (3): a reading count that is too small?")

    def _flaser(self, number: int, tokens: list[str]) -> None:
        n = self._count(number, tokens, 1, "reading count")
        ranges = self._ranges(number, tokens, 2, n)
        v = self._floats(number, tokens, 2 + n, 7, f"{tokens[0]} n r1..rn x y theta odom_x odom_y odom_theta "
                                                   "timestamp", nan_ok=(0, 1, 2))
        if len(tokens) - (2 + n + 6) > 3:
            raise self.err(number, f"{tokens[0]} declares {n} readings but has {len(tokens) - 2 - n} fields after "
                                   "them, expected 9 (x y theta odom_x odom_y odom_theta ipc_timestamp "
                                   "ipc_hostname logger_timestamp)")
        self._add_scan(tokens[0], number, ranges, v[6], v[0:3], v[3:6], None, _logger_stamp(tokens, 2 + n + 6))

    def _robotlaser(self, number: int, tokens: list[str]) -> None:
        head = self._floats(number, tokens, 1, 7, "laser_type start_angle fov angular_res max_range accuracy remission_mode")
        n = self._count(number, tokens, 8, "reading count")
        ranges = self._ranges(number, tokens, 9, n)
        m = self._count(number, tokens, 9 + n, "remission count")
        at = 10 + n + m
        v = self._floats(number, tokens, at, 12, "... laser_x laser_y laser_theta robot_x robot_y robot_theta "
                                                 "tv rv forward_safety side_safety turn_axis timestamp")
        self._check_tail(number, tokens, at + 11, f"{tokens[0]} ... turn_axis")
        start, res, max_range = head[1], head[3], head[4]
        if not (res > 0 and max_range > 0):
            raise self.err(number, f"{tokens[0]} needs angular_res > 0 and max_range > 0, got {res}, {max_range}")
        self._add_scan(tokens[0], number, ranges, v[11], v[0:3], v[3:6], (start, res, max_range, head[2], number),
                       _logger_stamp(tokens, at + 11))

    def _rawlaser(self, number: int, tokens: list[str]) -> None:
        """``RAWLASERk laser_type start_angle fov angular_res max_range accuracy remission_mode n
        r1..rn m e1..em ts host logger_ts``: the laser-new module's scan, without a pose."""
        head = self._floats(number, tokens, 1, 7, "laser_type start_angle fov angular_res max_range accuracy remission_mode")
        n = self._count(number, tokens, 8, "reading count")
        ranges = self._ranges(number, tokens, 9, n)
        m = self._count(number, tokens, 9 + n, "remission count")
        at = 10 + n + m
        v = self._floats(number, tokens, at, 1, "... timestamp")
        self._check_tail(number, tokens, at, f"{tokens[0]} ... remissions")
        start, res, max_range = head[1], head[3], head[4]
        if not (res > 0 and max_range > 0):
            raise self.err(number, f"{tokens[0]} needs angular_res > 0 and max_range > 0, got {res}, {max_range}")
        unknown = (float("nan"),) * 3
        self._add_scan(tokens[0], number, ranges, v[0], unknown, unknown, (start, res, max_range, head[2], number),
                       _logger_stamp(tokens, at))

    def _constant_line_odometry(self, stream: _Stream) -> None:
        """Laser lines whose odometry fields never change while the ODOM stream moves carry no
        odometry (a converter wrote zeros): their poses come from the ODOM stream, as for RAWLASER
        (the laser-line pose too where it is as constant)."""
        if len(stream.rows) < 2 or len(self.odom) < 2:
            return
        rows = np.array(stream.rows, dtype=np.float64)
        odom_moves = np.array([r[1:4] for r in self.odom])
        if not (np.all(rows[:, 4:7] == rows[0, 4:7])
                and np.max(np.abs(odom_moves - odom_moves[0])) > POSE_TOLERANCE_M):
            return
        laser_fixed = bool(np.all(rows[:, 1:4] == rows[0, 1:4]))
        kept = None if laser_fixed else rows[:, 1:4]
        self._rawlaser_poses(stream, what=f"{self.stream_name} lines hold one odometry pose throughout while the "
                                          "ODOM stream moves: they carry no odometry")
        if kept is not None:          # corrected laser poses stay: only the odometry comes from ODOM
            stream.rows = [(row[0], *lp, *row[4:7]) for row, lp in zip(stream.rows, kept)]

    def _odometry_by_time(self) -> np.ndarray:
        """The ODOM messages (time [s], x [m], y [m], theta [rad], tv, rv) in time order, shape (m, 6):
        a stable sort, so messages that share a stamp keep the stream's (file) order, never an
        order of their pose values (which would make a drive go back and forth within a stamp)."""
        return np.array(sorted(self.odom, key=lambda r: r[0]), dtype=np.float64)

    def _rawlaser_poses(self, stream: _Stream, what: str | None = None) -> None:
        """The poses of RAWLASER scans: the ODOM pose interpolated to each scan's stamp, as CARMEN's
        robot module builds a ROBOTLASER from the two; the laser pose is that pose shifted by the
        laser offset (PARAM ``robot_frontlaser_offset``) along the heading."""
        if not self.odom:
            raise self.err(stream.lines[0], f"{self.raw_name} carries no pose and the log has no ODOM messages to "
                                            "give one (expected FLASER / ROBOTLASER lines, or ODOM beside RAWLASER)")
        stamps = np.array([row[0] for row in stream.rows])
        if np.unique(stamps).size * 2 >= stamps.size:
            odom = self._odometry_by_time()
            pose = interpolate(odom[:, 0], odom[:, 1:4], stamps, angle_columns=(2,), outside="clamp")
            outside = int(np.count_nonzero((stamps < odom[0, 0]) | (stamps > odom[-1, 0])))
            how = "interpolated to its stamp" + (f" ({outside} outside the ODOM stream's time span hold its "
                                                 "nearest pose)" if outside else "")
        else:    # stamps without resolution (see _clock): the ODOM message before the scan in the file
            odom = np.array([r[1:4] for r in self.odom], dtype=np.float64)
            pose = odom[np.clip(np.array(stream.odom_counts) - 1, 0, len(self.odom) - 1)]
            how = "of the ODOM message before it in the file (the stamps have no usable resolution)"
        pose[:, 2] = wrap_angle(pose[:, 2])
        offset = self._param_float(f"robot_{self.laser}laser_offset") or 0.0
        laser = pose.copy()
        laser[:, 2] = wrap_angle(pose[:, 2] + self._nominal_mount())
        laser[:, 0] += offset * np.cos(laser[:, 2])
        laser[:, 1] += offset * np.sin(laser[:, 2])
        stream.rows = [(t, *lp, *op) for t, lp, op in zip(stamps, laser, pose)]
        self.repairs.append((what or f"{self.raw_name} scans carry no pose") + f": each takes the ODOM pose {how}")

    # --- assembly --------------------------------------------------------------------------
    def _param_float(self, name: str) -> float | None:
        if name not in self.params:
            return None
        try:
            value = parse_float(self.params[name])
        except ValueError:
            raise self.param_err(name, f" must be a number, got {self.params[name][:40]!r}") from None
        if not np.isfinite(value):
            raise self.param_err(name, " must be finite")
        return value

    def _first_param(self, *names: str) -> tuple[str, float] | tuple[None, None]:
        for name in names:
            value = self._param_float(name)
            if value is not None:
                return name, value
        return None, None

    def _geometry(self) -> np.ndarray:
        n = self.beams
        side = self.laser
        config = self.configs[0]
        if "magslam_beam_angles" in self.params:
            try:
                angles = np.array([parse_float(t) for t in self.params["magslam_beam_angles"].split(",")], np.float32)
            except ValueError:
                raise MagslamError(f"{os.fspath(self.path)}: PARAM magslam_beam_angles must be "
                                   "comma-separated numbers [rad]") from None
            if angles.size != n:
                raise MagslamError(f"{os.fspath(self.path)}: PARAM magslam_beam_angles lists {angles.size} "
                                   f"angles, the scans have {n} readings")
            return angles
        if config is not None:
            start, res, _, fov, line = config
            if abs((n - 1) * res - fov) > res * (1 + 1e-6) + 1e-9:
                self.repairs.append(f"{self.stream_name} at line {line}: fov {fov:g} rad does not fit {n} beams at "
                                    f"angular_res {res:g} rad ({n - 1} x {res:g} = {(n - 1) * res:.4g}); using "
                                    "start_angle + k x angular_res")
            return (start + res * np.arange(n)).astype(np.float32)
        fov = self._first_param(f"laser_{side}_laser_fov", f"laser_{side}laser_fov")
        res = self._first_param(f"laser_{side}_laser_resolution", f"laser_{side}laser_resolution")
        if fov[0] is not None or res[0] is not None:
            return self._param_angles(fov, res, n)
        if "magslam_angle_min" in self.params and "magslam_angle_max" in self.params:
            return linspace_angles(self._param_float("magslam_angle_min"), self._param_float("magslam_angle_max"), n)
        if n > max(CARMEN_KNOWN_BEAMS):
            # CARMEN's guess is 180 deg; lasers of more beams (Hokuyo URG 683, UTM 1081; SICK LMS1xx 541,
            # TiM 811) cover 240-270 deg, so the guess is most likely wrong: say so
            self.repairs.append(f"{n} beams and no PARAM laser_{side}_laser_fov / laser_{side}_laser_resolution: "
                                "spread over 180 deg from -90 deg, as CARMEN guesses for a beam count it does not "
                                f"know; lasers of more than {max(CARMEN_KNOWN_BEAMS)} beams usually cover 240-270 "
                                "deg: give those PARAMs (degrees) if this one does")
        return carmen_guess_angles(n)

    def _param_angles(self, fov: tuple, res: tuple, n: int) -> np.ndarray:
        """Beam angles from PARAM field of view and resolution, each in degrees (CARMEN's
        ``carmen.ini`` convention) or radians (as some logs write the field of view), whichever
        fits the beam count; see :func:`scan_geometry`."""
        try:
            geometry = scan_geometry(n, fov[1], res[1])
        except MagslamError as exc:
            names = [name for name in (fov[0], res[0]) if name is not None]
            raise self.param_err(names[0], "".join(f" and {n}" for n in names[1:]) + f": {exc}") from None
        for label, (name, value), unit in (("field of view", fov, geometry.fov_unit),
                                           ("resolution", res, geometry.res_unit)):
            if name is not None and unit == "rad":
                self.repairs.append(f"PARAM {name} {value:g} read as radians ({np.degrees(value):.4g} deg): as "
                                    f"degrees it would not fit {n} beams" + (f" at {res[1]:g} deg" if
                                                                             label == "field of view" and
                                                                             res[0] is not None else ""))
        if geometry.mismatch:
            self.repairs.append(f"PARAM {fov[0]} {fov[1]:g} and {res[0]} {res[1]:g} do not fit {n} beams "
                                f"({n - 1} x {np.degrees(geometry.increment):.4g} deg = "
                                f"{np.degrees((n - 1) * geometry.increment):.4g} deg against a field of view of "
                                f"{np.degrees(geometry.fov):.4g} deg); using the resolution, centred on the "
                                "forward axis")
        return geometry.angles

    def _ranges_limits(self, ranges: np.ndarray) -> tuple[float, float, str]:
        """(range_max, no_return, where they came from) for the scans."""
        side = self.laser
        config = self.configs[0]
        name = f"robot_{side}_laser_max"
        range_max = self._param_float(name)
        if config is not None:
            range_max, source = config[2], f"{self.stream_name} max_range"
        elif range_max is not None:
            if range_max <= 0:
                raise self.param_err(name, f" must be > 0 [m], got {self.params[name][:40]!r}")
            source = f"PARAM {name}"
            spike = find_no_return(ranges)
            if spike is not None and spike.high < range_max:
                self.repairs.append(f"PARAM {name} {range_max:g} m, but {spike.count} readings pile up at "
                                    f"{spike.low:g}..{spike.high:g} m below it: those are the sensor's no-returns "
                                    f"(readings >= {spike.threshold:g} m), not walls")
                range_max = spike.threshold
                source = (f"data: {spike.count} readings at {spike.low:g}..{spike.high:g} m, below PARAM {name}")
        else:
            spike = find_no_return(ranges)
            if spike is not None:
                range_max = spike.threshold
                source = (f"data: {spike.count} readings ({100 * spike.fraction:.2f} %) at "
                          f"{spike.low:g}..{spike.high:g} m and none in [{spike.gap_from:g}, {spike.low:g}) m")
            else:
                range_max, source = DEFAULT_RANGE_MAX, "default (no PARAM, no spike at a maximum in the data)"
        no_return = self._param_float("magslam_no_return")
        if no_return is None:
            flat = ranges[np.isfinite(ranges)]
            above = flat[flat >= np.float32(range_max)]
            if above.size:
                values, counts = np.unique(above, return_counts=True)
                no_return = float(values[np.argmax(counts)])
            else:
                no_return = range_max
        return float(range_max), float(max(no_return, range_max)), source

    def _pose_frame(self, laser_pose: np.ndarray, odom_pose: np.ndarray) -> tuple[bool, float, float, str]:
        """(corrected?, laser offset [m], laser mounting yaw [rad], why): whether the laser-line
        poses are a corrected solution, and where the laser sits on a raw log's robot.

        CARMEN's robot module writes a raw log's laser pose as the odometry pose turned by the
        laser's mounting yaw (0 for the front laser, pi for the rear one, which looks backwards)
        and shifted by its offset (PARAM ``robot_frontlaser_offset`` / ``robot_rearlaser_offset``)
        along the laser's heading. Poses that agree with that (to the printed precision) at every
        scan are raw; a constant yaw and shift along the robot's axis that no PARAM declares are
        taken as the mounting. The offset returned is along the robot's heading (negative for a
        rear laser behind the centre).
        """
        name = f"robot_{self.laser}laser_offset"
        offset = self._param_float(name) or 0.0
        mount = self._nominal_mount()
        n = laser_pose.shape[0]
        c, s = np.cos(odom_pose[:, 2]), np.sin(odom_pose[:, 2])
        dx, dy = laser_pose[:, 0] - odom_pose[:, 0], laser_pose[:, 1] - odom_pose[:, 1]
        body = np.column_stack([c * dx + s * dy, -s * dx + c * dy])
        turn = wrap_angle(laser_pose[:, 2] - odom_pose[:, 2])
        dyaw = np.abs(wrap_angle(turn - mount))
        along = offset * np.cos(mount)                    # CARMEN shifts along the laser's heading
        dev = np.hypot(body[:, 0] - along, body[:, 1])
        differ = ~((dev <= POSE_TOLERANCE_M) & (dyaw <= POSE_TOLERANCE_M))   # a NaN laser pose differs
        said = f"the {offset:g} m laser offset of PARAM {name}" if name in self.params else "no laser offset"
        looks = f" and turned by {np.degrees(mount):g} deg (a rear laser looks backwards)" if mount else ""
        if not differ.any():
            return False, along, mount, (f"raw odometry: the laser-line poses equal the odometry shifted by {said}"
                                         f"{looks} at all {n} scans")
        finite = np.all(np.isfinite(laser_pose), axis=1)
        if finite.all() and n >= 2:
            med = np.median(body, axis=0)
            yaw = float(np.arctan2(np.median(np.sin(turn)), np.median(np.cos(turn))))
            spread = np.hypot(body[:, 0] - med[0], body[:, 1] - med[1])
            yaw_spread = float(np.max(np.abs(wrap_angle(turn - yaw))))
            if spread.max() <= POSE_TOLERANCE_M and yaw_spread <= POSE_TOLERANCE_M and abs(med[1]) <= POSE_TOLERANCE_M:
                yaw = 0.0 if abs(yaw) <= POSE_TOLERANCE_M else yaw
                other_yaw = abs(wrap_angle(yaw - mount)) > POSE_TOLERANCE_M
                turned = f" and turned by a constant {np.degrees(yaw):.4g} deg" if yaw else \
                    " and not turned" if other_yaw else ""
                if self.configs[0] is None or other_yaw:
                    # ROBOTLASER lines carry laser and robot pose: an offset alone is normal there
                    self.repairs.append(f"laser-line poses equal the odometry shifted by a constant {med[0]:.3g} m "
                                        f"along the heading{turned} at all {n} scans, where {said} is declared"
                                        + (f" and CARMEN turns a {self.laser} laser by {np.degrees(mount):g} deg"
                                           if other_yaw else "")
                                        + f": read as raw odometry with a {med[0]:.3g} m laser offset"
                                        + (f", beams turned by {np.degrees(yaw):.4g} deg" if yaw else ""))
                why = (f"raw odometry: the laser-line poses equal the odometry shifted by a constant {med[0]:.3g} m "
                       f"along the heading{turned} at all {n} scans")
                return False, float(med[0]), yaw, why
        worst = float(np.nanmax(dev)) if np.isfinite(dev).any() else float("nan")
        return True, along, mount, (f"corrected: the laser-line poses differ from the odometry (shifted by {said}"
                                    f"{looks}) by up to {worst:.3g} m / "
                                    f"{np.degrees(np.nanmax(dyaw)) if np.isfinite(dyaw).any() else 0:.3g} deg at "
                                    f"{int(differ.sum())} of {n} scans; they are the reference poses")

    def _nominal_mount(self) -> float:
        """The laser's mounting yaw [rad] in CARMEN's robot module: 0 front, pi rear."""
        return float(np.pi) if self.laser == "rear" else 0.0

    def _clock(self, stamps: np.ndarray, moved: np.ndarray) -> tuple[np.ndarray, str]:
        """Scan times after the time policy (see the module docstring), and what was done."""
        n = stamps.size
        distinct = np.unique(stamps).size
        steps = np.diff(stamps)
        if n >= 3 and distinct * 2 < n:
            if self.time_policy == "strict":
                raise MagslamError(f"{os.fspath(self.path)}: laser time stamps have no usable resolution ({distinct} "
                                   f"distinct values for {n} scans); -o time=repair derives a clock from the odometry")
            return self._derived_clock(stamps, distinct)
        backwards = steps < 0
        stalled = (steps == 0) & moved[1:]
        bad = backwards | stalled
        if not bad.any():
            return stamps, "as logged"
        first = int(np.flatnonzero(bad)[0]) + 1
        if self.time_policy == "strict":
            line = self.scan_line[first]
            if backwards.any():
                k = int(np.flatnonzero(backwards)[0]) + 1
                raise self.err(self.scan_line[k], "laser time stamp goes backwards "
                                                  f"({float(stamps[k])!r} after {float(stamps[k - 1])!r})")
            raise self.err(line, f"laser time stamp repeats ({float(stamps[first])!r}) while the robot moves: "
                                 "dt = 0 would drop the motion")
        fixed = repair_stamps(stamps, bad)
        what = []
        if backwards.any():
            what.append(f"go backwards at {int(backwards.sum())}")
        if stalled.any():
            what.append(f"repeat while the robot moves at {int(stalled.sum())}")
        self.repairs.append(f"laser time stamps {' and '.join(what)} of {n} scans (first at line "
                            f"{self.scan_line[first]}): each set just after its predecessor, evenly before the next "
                            "good stamp (-o time=strict refuses such a log)")
        return fixed, "stamps"

    def _logger_clock(self, stamps: np.ndarray) -> np.ndarray | None:
        """The scans' logger_timestamps where the ipc_timestamps have no usable resolution and these
        do (they are the logger's one clock, which CARMEN's playback and GMapping read); the ODOM
        and TRUEPOS stamps move to the logger's clock with them. None where that does not hold (all
        three streams need their logger stamps)."""
        n = stamps.size
        if n < 3 or np.unique(stamps).size * 2 >= n:
            return None
        logger = np.array(self.scan_logger, dtype=np.float64)
        others = (np.array(self.odom_logger, dtype=np.float64), np.array(self.truepos_logger, dtype=np.float64))
        if not (np.isfinite(logger).all() and np.unique(logger).size * 2 >= n
                and all(np.isfinite(o).all() for o in others)):
            return None
        self.odom = [(t, *r[1:]) for t, r in zip(others[0], self.odom)]
        self.truepos = [(t, *r[1:]) for t, r in zip(others[1], self.truepos)]
        self.repairs.append(f"laser ipc_timestamps have no usable resolution ({np.unique(stamps).size} distinct values for "
                            f"{n} scans): every message takes its logger_timestamp instead (the logger's clock, which "
                            "CARMEN's playback and GMapping read)")
        return logger

    def _derived_clock(self, stamps: np.ndarray, distinct: int) -> tuple[np.ndarray, str]:
        """A clock for stamps without resolution: the ODOM stream's own stamps where they are usable,
        else the count of ODOM messages (of scans, without ODOM) times a period derived from the
        robot's velocity limits (``clock_period`` overrides it)."""
        n = stamps.size
        odom_t = np.array([r[0] for r in self.odom])
        counts = np.array(self.scan_odom)
        head = f"laser time stamps have no usable resolution ({distinct} distinct values for {n} scans): "
        if odom_t.size >= n and np.unique(odom_t).size * 2 >= odom_t.size and np.all(np.diff(odom_t) >= 0):
            at = np.clip(counts - 1, 0, odom_t.size - 1)
            times = odom_t[at]
            bad = np.zeros(n - 1, bool)
            bad[:] = np.diff(times) <= 0
            times = repair_stamps(times, bad) if bad.any() else times
            self.repairs.append(head + "each scan takes the stamp of the ODOM message before it")
            return times, "clock"
        if self.odom:
            ticks = counts.astype(np.float64)
            poses = np.array([r[1:4] for r in self.odom])
            unit = "ODOM message"
        else:
            ticks = np.arange(n, dtype=np.float64)
            poses = np.array([r[4:7] for r in self.scan_rows])
            unit = "scan"
        period, why = self.clock_period, "given by clock_period"
        if period <= 0:
            (v_name, v_max), (w_name, w_max) = self._velocity_limits()
            period = clock_period_from_motion(poses, v_max, w_max)
            why = (f"the robot reaches its limits of {v_max:g} m/s ({v_name}) or {w_max:g} rad/s ({w_name}) in "
                   f"the top {100 - CLOCK_QUANTILE:g} % of its moves")
        rel = ticks - ticks[0]
        for i in range(1, n):                    # two scans between the same ODOM messages: half a period
            if rel[i] <= rel[i - 1]:
                rel[i] = rel[i - 1] + 0.5
        times = float(stamps[0]) + rel * period
        self.repairs.append(head + f"replaced by a clock of {period:.3g} s per {unit} ({why}); "
                                   "reference poses are matched by scan index")
        return times, "clock"

    def _velocity_limits(self, shown: tuple[float, float] | None = None
                         ) -> tuple[tuple[str, float], tuple[str, float]]:
        """((source, speed limit [m/s]), (source, turn-rate limit [rad/s])): the PARAMs, else defaults;
        ``shown`` (the odometry's own fastest rates, :func:`odometry_rate_limits`) raises a limit it
        exceeds (a missing PARAM's default, or a PARAM the robot drove past)."""
        limits = []
        for param, default, rate in (("robot_max_t_vel", DEFAULT_MAX_T_VEL, None if shown is None else shown[0]),
                                     ("robot_max_r_vel", DEFAULT_MAX_R_VEL, None if shown is None else shown[1])):
            name, value = f"PARAM {param}", self._param_float(param)
            if not value or value <= 0:
                name, value = "default", default
            if rate is not None and rate > value:
                name, value = f"the odometry's own, above {value:g} ({name})", rate
            limits.append((name, float(value)))
        return limits[0], limits[1]

    def _odometry_gaps(self, time: np.ndarray, time_repair: str) -> tuple[np.ndarray | None, str | None]:
        """The steps' unobserved motion (None: no ODOM stream with usable stamps) and a line for ``info``."""
        if not self.odom or time_repair == "clock":
            return None, None
        odom = self._odometry_by_time()
        odom_t = odom[:, 0]
        if np.unique(odom_t).size * 2 < odom_t.size:
            return None, None
        staleness = odometry_staleness(time, odom_t)
        period = usual_period(odom_t)
        shown = odometry_rate_limits(odom_t, odom[:, 1:4], period)
        (v_name, v_max), (w_name, w_max) = self._velocity_limits(shown)
        raised = [f"{what} limit {value:.3g} {unit}: {name}" for what, unit, (name, value) in
                  (("speed", "m/s", (v_name, v_max)), ("turn-rate", "rad/s", (w_name, w_max)))
                  if name.startswith("the odometry")]
        if raised:
            self.repairs.append(f"the ODOM stream moves faster than the robot's velocity limits: {'; '.join(raised)} "
                                f"(the fastest it sustains over {RATE_WINDOW} ODOM intervals, whichever one message is "
                                "struck out); the odometry-gap bounds use it")
        velocities = odom[:, 4:6] if np.any(odom[:, 4:6] != 0) else None     # a log that carries them
        frozen, silences = frozen_silences(time, odom_t, odom[:, 1:4], period, v_max, w_max, velocities)
        stops = (0, 0)
        if velocities is not None:      # a stale scan between two messages of a robot standing: no gap
            standing = stale_stops(time, odom_t, odom[:, 1:4], velocities, period, v_max, w_max)
            by_poses = frozen_silences(time, odom_t, odom[:, 1:4], period, v_max, w_max)[1]
            stops = (int(np.count_nonzero(standing & (staleness > STALE_FACTOR * period))) if period > 0 else 0,
                     len(by_poses) - len(silences))
            staleness = np.where(standing, 0.0, staleness)
        bound = unobserved_motion(staleness, period, v_max, w_max, frozen)
        stale = np.flatnonzero(staleness > STALE_FACTOR * period) if period > 0 else np.zeros(0, int)
        notes = []
        limits = f"limits {v_max:g} m/s, {v_name}; {w_max:g} rad/s, {w_name}"
        if stale.size:
            worst = int(stale[np.argmax(staleness[stale])])
            notes.append(f"{stale.size} scan(s) (first {int(stale[0])}) with odometry older than {STALE_FACTOR:g} "
                         f"periods of the ODOM stream ({period:.3g} s), up to {staleness[worst]:.3g} s at scan "
                         f"{worst}: the moves into it and the next may be off by up to {bound[worst, 0]:.3g} m and "
                         f"{bound[worst, 1]:.3g} rad ({limits})")
        if silences:
            step, seconds = max(silences, key=lambda s: s[1])
            notes.append(f"{len(silences)} ODOM silence(s) inside a step (first into scan {silences[0][0]}) after "
                         f"which the odometry resumed without the motion it showed on both sides, up to "
                         f"{seconds:.3g} s into scan {step}: that move may be off by up to {bound[step, 0]:.3g} m "
                         f"and {bound[step, 1]:.3g} rad ({limits})")
        if any(stops):
            notes.append(f"{stops[0]} stale scan(s) and {stops[1]} silence(s) inside a step lie between ODOM messages "
                         "that report the robot standing (tv, rv): stops, not gaps")
        return bound, ("; ".join(notes) or None)

    @staticmethod
    def _odometry_increments(odom_pose: np.ndarray, control: np.ndarray) -> np.ndarray | None:
        """The laser lines' odometry increments (``Recording.odometry``: what GMapping's motion model
        takes), or None where the control's arcs already give them (to POSE_TOLERANCE_M, m and rad):
        an arc holds two of a planar move's three degrees of freedom, so a robot that drives and
        turns between two scans ends off it."""
        exact = pose_increments(odom_pose)
        arcs = arc_increments(control)
        miss = np.abs(exact - arcs)
        miss[:, 2] = np.abs(wrap_angle(exact[:, 2] - arcs[:, 2]))
        return exact if miss.size and float(miss.max()) > POSE_TOLERANCE_M else None

    def _build(self) -> Recording:
        rows = np.array(self.scan_rows, dtype=np.float64)
        laser_pose, odom_pose = rows[:, 1:4], rows[:, 4:7]
        step = np.zeros(rows.shape[0], bool)
        step[1:] = np.any(np.diff(odom_pose, axis=0) != 0, axis=1)
        time, time_repair = self._clock(rows[:, 0], step)
        if self.on_logger_clock and time_repair == "as logged":
            time_repair = "logger"
        steps = np.zeros(time.size)
        steps[1:] = np.diff(time)
        float32_rows(self.path, "time from the previous scan [s]", steps, self.scan_line)
        dt = steps.astype(np.float32)
        speed_turn = increments = None
        if self.motion in ("auto", "odom") and self.odom:
            odom = np.array(sorted(self.odom, key=lambda r: r[0]), dtype=np.float64)
            if self.motion == "odom" or np.any(odom[:, 4:6] != 0):
                if time_repair == "clock":
                    raise MagslamError(f"{os.fspath(self.path)}: the ODOM velocities cannot be matched to the scans: "
                                       "the time stamps are unusable (use -o motion=poses)")
                speed_turn = interpolate(odom[:, 0], odom[:, 4:6], time, outside="clamp")
        if speed_turn is None:
            if self.motion == "odom":
                raise MagslamError(f"{os.fspath(self.path)}: motion='odom' but the log has no ODOM messages")
            speed_turn = motion_from_poses(time, odom_pose)
        float32_rows(self.path, "speed [m/s] and turn rate [rad/s]", speed_turn, self.scan_line)
        if self.motion != "odom":
            increments = self._odometry_increments(odom_pose, np.column_stack([dt, speed_turn]))
            if increments is not None:
                float32_rows(self.path, "odometry increment (dx, dy [m], dyaw [rad])", increments, self.scan_line)
        pose, pose_kind = None, None
        offset, mount = 0.0, self._nominal_mount()
        if self.truepos:
            tp = np.array(sorted(self.truepos, key=lambda r: r[0]), dtype=np.float64)
            pose = interpolate(tp[:, 0], tp[:, 1:4], time, angle_columns=(2,))
            pose_kind = "ground_truth"
            pose_source = "TRUEPOS messages (ground truth)"
        else:
            corrected, offset, mount, pose_source = self._pose_frame(laser_pose, odom_pose)
            if corrected:       # the laser's poses, headed like the robot
                pose, pose_kind = laser_pose.copy(), "reference"
                pose[:, 2] = wrap_angle(pose[:, 2] - mount)
        unobserved, gap_note = self._odometry_gaps(time, time_repair)
        ranges = np.stack(self.scans)
        angles = self._geometry()
        if mount:           # beam angles are in the robot's frame: a laser turned by `mount` looks that way
            angles = (angles.astype(np.float64) + mount).astype(np.float32)
        range_max, no_return, no_return_source = self._ranges_limits(ranges)
        if self.invalid:
            ranges[np.isposinf(ranges)] = np.float32(no_return)
            self._report_invalid(no_return)
        range_min = self._param_float("magslam_range_min")
        metadata = {"source": "carmen", "time_repair": time_repair, "no_return_source": no_return_source,
                    "pose_source": pose_source}
        if self.repairs:
            metadata["repairs"] = "\n".join(self.repairs)
        if gap_note:
            metadata["odometry_gaps"] = gap_note
        if self.skipped:
            metadata["carmen_skipped"] = ",".join(f"{k}={v}" for k, v in sorted(self.skipped.items()))
        for key, value in self.params.items():
            if key.startswith("magslam_meta_"):
                metadata[key[len("magslam_meta_"):]] = value.replace("\\s", " ")
        return make_recording(
            self.path, time=time, ranges=ranges, beam_angles=angles,
            range_min=0.0 if range_min is None else range_min, range_max=range_max, no_return=no_return,
            control=np.column_stack([dt, speed_turn.astype(np.float32)]),
            hijack=np.array(self.hijack), pose=pose, pose_kind=pose_kind, metadata=metadata, laser_offset=offset,
            unobserved_motion=unobserved, odometry=increments)


@contextlib.contextmanager
def _text_sink(raw, path: str | os.PathLike):
    """UTF-8 text into the binary file ``raw``, gzipped when ``path`` ends in ``.gz`` (``run.log.gz``,
    as the reader takes it; before, such a name got plain text that gunzip refuses). The gzip header
    names the file without ``.gz`` and no time, so the same recording gives the same bytes; ``raw``
    stays open for :func:`~magslam_warp.atomic.atomic_write` to sync and rename."""
    packed = (gzip.GzipFile(filename=os.path.basename(os.fspath(path))[:-3], mode="wb", fileobj=raw, mtime=0)
              if is_gzip_name(path) else None)
    fh = io.TextIOWrapper(raw if packed is None else packed, encoding="utf-8", newline="\n")
    yield fh
    fh.detach()                  # flushes the text; leaves ``raw`` open
    if packed is not None:
        packed.close()           # the gzip trailer (a GzipFile given a file object never closes it)


def write_carmen(recording: Recording, path: str | os.PathLike, *, host: str = "magslam") -> None:
    """Write ``recording`` as a CARMEN log with PARAM, ODOM, TRUEPOS and FLASER lines (atomically);
    gzipped when ``path`` ends in ``.gz``."""
    rec = checked(recording, path)
    lines = ["# CARMEN Logfile", "# file format is one message per line",
             "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp",
             "# written by magslam-warp; '# HIJACK' marks a hijack before the next laser message"]
    angles = rec.beam_angles
    t0 = format_float64(rec.time[0])
    lines.append(f"PARAM robot_front_laser_max {format_float64(rec.range_max)} {host} {t0}")
    if rec.laser_offset:
        lines.append(f"PARAM robot_frontlaser_offset {format_float64(rec.laser_offset)} {host} {t0}")
    if rec.beam_count > max(CARMEN_KNOWN_BEAMS) or not np.array_equal(carmen_guess_angles(rec.beam_count), angles):
        if angles_are_linspace(angles):
            lines.append(f"PARAM magslam_angle_min {format_float64(angles[0])} {host} {t0}")
            lines.append(f"PARAM magslam_angle_max {format_float64(angles[-1])} {host} {t0}")
        else:
            lines.append("PARAM magslam_beam_angles " + ",".join(format_float32(a) for a in angles) + f" {host} {t0}")
    lines.append(f"PARAM magslam_range_min {format_float64(rec.range_min)} {host} {t0}")
    lines.append(f"PARAM magslam_no_return {format_float64(rec.no_return)} {host} {t0}")
    for key, value in rec.metadata.items():
        key = "_".join(str(key).split())
        if key and key not in READER_FINDINGS:
            value = "\\s".join(str(value).split()) or "-"
            lines.append(f"PARAM magslam_meta_{key} {value} {host} {t0}")
    odom = rec.dead_reckoning(restart_at_hijack=False)
    ranges = np.where(np.isfinite(rec.ranges), rec.ranges, np.float32(rec.no_return))
    range_text = format_float32_array(ranges)
    speed = format_float32_array(rec.control[:, 1])
    turn = format_float32_array(rec.control[:, 2])
    odom_text = np.vectorize(format_float64, otypes=[object])(odom) if odom.size else odom
    laser_text = None
    if rec.laser_offset:       # a raw log's laser pose: odometry shifted by the offset along the heading
        shifted = odom.copy()
        shifted[:, 0] += rec.laser_offset * np.cos(odom[:, 2])
        shifted[:, 1] += rec.laser_offset * np.sin(odom[:, 2])
        laser_text = np.vectorize(format_float64, otypes=[object])(shifted)
    for what, values in (("time stamp", rec.time[:, None]), ("dead-reckoned odometry pose", odom),
                         ("laser pose", odom if laser_text is None else shifted)):
        bad = np.flatnonzero(~np.all(np.abs(values) <= FLOAT32_MAX, axis=1))
        if bad.size:          # the reader (and CARMEN's) takes every number of a line as float32
            k = int(bad[0])
            raise MagslamError(f"{os.fspath(path)}: cannot write: the {what} of step {k} {values[k].tolist()} "
                               "does not fit float32, which a CARMEN reader requires of every number")
    truth = reference = None
    if rec.pose is not None:
        text = format_float32_array(rec.pose)
        if rec.pose_kind == "ground_truth":
            truth = text
        else:
            reference = text
    with atomic_write(path, "wb") as raw, _text_sink(raw, path) as fh:
        fh.write("\n".join(lines) + "\n")
        for i in range(rec.step_count):
            ts = format_float64(rec.time[i])
            tail = f"{ts} {host} {ts}"
            ox, oy, oth = odom_text[i]
            if rec.hijack[i]:
                fh.write("# HIJACK\n")
            fh.write(f"ODOM {ox} {oy} {oth} {speed[i]} {turn[i]} 0 {tail}\n")
            if truth is not None:
                fh.write(f"TRUEPOS {' '.join(truth[i])} {ox} {oy} {oth} {tail}\n")
            lx, ly, lth = (laser_text[i] if laser_text is not None else (ox, oy, oth)) if reference is None \
                else reference[i]
            line = f"FLASER {rec.beam_count} {' '.join(range_text[i])} {lx} {ly} {lth} {ox} {oy} {oth} {tail}\n"
            if len(line) > MAX_LINE_CHARS:    # what the reader would refuse (atomic_write leaves no file)
                raise MagslamError(f"{os.fspath(path)}: cannot write: the FLASER line of step {i} has {len(line)} "
                                   f"characters, more than the {MAX_LINE_CHARS} a CARMEN reader takes")
            fh.write(line)
