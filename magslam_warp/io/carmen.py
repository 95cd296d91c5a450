"""CARMEN robot logs (``.log``, ``.clf``), read and written.

One line per message; every message ends with ``ipc_timestamp ipc_hostname logger_timestamp``.
The reader understands::

    FLASER n r1..rn x y theta odom_x odom_y odom_theta ts host logger_ts      (RLASER: rear laser)
    ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode
                n r1..rn m e1..em laser_x laser_y laser_theta robot_x robot_y robot_theta
                tv rv forward_safety side_safety turn_axis ts host logger_ts   (ROBOTLASER2: rear)
    ODOM x y theta tv rv accel ts host logger_ts
    TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ts host logger_ts
    PARAM name value ...
    # comment

How a :class:`Recording` is built:

* Each front-laser message is a step (``laser="rear"`` picks RLASER / ROBOTLASER2). Time = its
  ``ts``; ``dt[0] = 0``, ``dt[i] = ts[i] - ts[i-1]``.
* Beam angles: ROBOTLASER1 gives ``start_angle + k * angular_res``; FLASER uses the PARAMs
  ``laser_front_laser_fov`` / ``laser_front_laser_resolution`` [deg] (centred) when present,
  else CARMEN's own guess from the beam count (``carmen_laser_guess_fov`` /
  ``carmen_laser_guess_angle_increment``: start -90 deg, 1 deg for 180/181 beams, 0.5 deg for
  360/361, 0.25 deg for 400/401). ``range_max``: ROBOTLASER1 max_range, else PARAM
  ``robot_front_laser_max`` (``robot_rear_laser_max``), else 80 m (CARMEN's SICK default);
  readings >= range_max are no-returns.
* Motion (``motion="auto"``): ODOM ``tv``/``rv`` linearly interpolated to each laser time
  (clamped at the ends) when the log has ODOM messages with non-zero velocities; otherwise
  (``motion="poses"``) the differences of the laser line's odometry poses: speed = distance / dt,
  negative when moving backwards, turn rate = wrapped yaw change / dt.
* Poses: TRUEPOS, interpolated to the laser times, is ``pose_kind="ground_truth"``. Without it, a
  laser pose (x y theta) that differs from the raw odometry pose (shifted by the PARAM
  ``robot_frontlaser_offset``) on any step marks a corrected log: those laser poses become
  ``pose_kind="reference"``.
* A ``# HIJACK`` comment (or a bare ``HIJACK`` line, as in the paper's logs) flags the next step.
* Other CARMEN messages (SONAR, BUMPER, GPSNMEA, NMEAGGA, SYNC, VERSION, RAWLASER*, ...) are
  skipped and counted in ``metadata["carmen_skipped"]``.

The writer emits PARAM lines, then per step ODOM (the dead-reckoned pose, tv = speed,
rv = turn rate), TRUEPOS (ground truth only) and FLASER (laser pose = the reference pose for a
reference recording, else the odometry pose), all at the step's time stamp, so reading the
file back is exact for what CARMEN can carry. Lost: magnetometer, compass, dt[0] (always 0) and
any dt that is not the float32 difference of consecutive stamps. Beam angles that are not evenly
spaced, ``range_min`` and ``no_return`` travel in this package's own PARAMs
(``magslam_beam_angles``, ``magslam_range_min``, ``magslam_no_return``).
"""

from __future__ import annotations

import os
import re
from collections import Counter
from pathlib import Path

import numpy as np

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io._common import (angles_are_linspace, checked, format_float32, format_float32_array,
                                     format_float64, interpolate, linspace_angles, make_recording,
                                     motion_from_poses, parse_float)
from magslam_warp.recording import Recording, wrap_angle

DEFAULT_RANGE_MAX = 80.0
_MESSAGE_NAME = re.compile(r"^[A-Z][A-Z0-9_]*$")
LASER_TYPES = {"front": ("FLASER", "ROBOTLASER1"), "rear": ("RLASER", "ROBOTLASER2")}


def carmen_guess_angles(count: int) -> np.ndarray:
    """CARMEN's beam angles [rad] for an old-style FLASER with ``count`` readings."""
    fov = {181: np.pi, 180: np.pi / 180 * 179, 361: np.pi, 360: np.pi / 180 * 179.5,
           401: np.pi / 180 * 100, 400: np.pi / 100 * 99.75}.get(count, np.pi)
    inc = {181: np.pi / 180, 180: np.pi / 180, 361: np.pi / 360, 360: np.pi / 360,
           401: np.pi / 720, 400: np.pi / 720}.get(count, fov / (count - 1))
    return (-np.pi / 2 + inc * np.arange(count)).astype(np.float32)


def read_carmen(path: str | os.PathLike, *, laser: str = "front", motion: str = "auto", **options) -> Recording:
    """Read a CARMEN log (see the module docstring for what becomes what).

    Args:
        path: The ``.log`` / ``.clf`` file.
        laser: ``"front"`` (FLASER / ROBOTLASER1) or ``"rear"`` (RLASER / ROBOTLASER2).
        motion: ``"auto"``, ``"odom"`` (ODOM velocities) or ``"poses"`` (laser-line odometry).

    Raises:
        MagslamError: ``<file>:<line>: <what was expected>`` for a malformed known message.
    """
    if options:
        raise MagslamError(f"{os.fspath(path)}: unknown CARMEN reader options {sorted(options)}")
    if laser not in LASER_TYPES:
        raise MagslamError(f"{os.fspath(path)}: laser must be 'front' or 'rear', got {laser!r}")
    if motion not in ("auto", "odom", "poses"):
        raise MagslamError(f"{os.fspath(path)}: motion must be 'auto', 'odom' or 'poses', got {motion!r}")
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MagslamError(f"{os.fspath(path)}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # old logs carry odd host names; numbers are ASCII anyway
    return _CarmenParser(path, laser, motion).parse(text)


class _CarmenParser:
    def __init__(self, path, laser: str, motion: str):
        self.path = path
        self.laser_names = LASER_TYPES[laser]
        self.laser = laser
        self.motion = motion
        self.params: dict[str, str] = {}
        self.scans: list[np.ndarray] = []
        self.scan_rows: list[tuple] = []  # ts, laser x y theta, odom x y theta
        self.scan_line: list[int] = []
        self.configs: list[tuple | None] = []  # ROBOTLASER1 (start, res, max_range) or None
        self.odom: list[tuple] = []  # ts, x, y, theta, tv, rv
        self.truepos: list[tuple] = []  # ts, x, y, theta
        self.hijack_next = False
        self.hijack: list[bool] = []
        self.skipped: Counter = Counter()
        self.beams: int | None = None

    def err(self, line: int, msg: str) -> MagslamError:
        return input_error(self.path, msg, line=line)

    def parse(self, text: str) -> Recording:
        for number, raw in enumerate(text.splitlines(), start=1):
            tokens = raw.split()
            if not tokens:
                continue
            kind = tokens[0]
            if kind.startswith("#"):
                if " ".join(tokens).lstrip("#").strip().upper() == "HIJACK":
                    self.hijack_next = True
                continue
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
            elif kind == "ODOM":
                v = self._floats(number, tokens, 1, 7, "ODOM x y theta tv rv accel timestamp")
                self.odom.append((v[6], v[0], v[1], v[2], v[3], v[4]))
            elif kind == "TRUEPOS":
                v = self._floats(number, tokens, 1, 7, "TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta "
                                                        "timestamp", nan_ok=(0, 1, 2))
                self.truepos.append((v[6], v[0], v[1], v[2]))
            elif kind == "PARAM":
                if len(tokens) < 3:
                    raise self.err(number, "PARAM needs a name and a value")
                self.params[tokens[1]] = tokens[2]
            elif kind == "HIJACK":
                self.hijack_next = True
            elif _MESSAGE_NAME.match(kind):
                self.skipped[kind] += 1
            else:
                raise self.err(number, f"expected a CARMEN message name (FLASER, ROBOTLASER1, ODOM, "
                                       f"TRUEPOS, PARAM, ...), got {kind[:40]!r}")
        if not self.scans:
            names = " or ".join(self.laser_names)
            raise self.err(max(1, text.count("\n")), f"no {names} messages found (expected a CARMEN laser log)")
        return self._build()

    # --- messages --------------------------------------------------------------------------
    def _floats(self, number: int, tokens: list[str], start: int, count: int, what: str,
                nan_ok: tuple[int, ...] = ()) -> list[float]:
        if len(tokens) < start + count:
            raise self.err(number, f"{tokens[0]} has {len(tokens) - 1} fields, expected '{what} ...'")
        try:
            out = [parse_float(t) for t in tokens[start:start + count]]
        except ValueError:
            bad = next(t for t in tokens[start:start + count] if not _is_number(t))
            raise self.err(number, f"{tokens[0]} field {bad[:40]!r} is not a number (expected '{what}')") from None
        if not all(np.isfinite(v) or (k in nan_ok and v != v) for k, v in enumerate(out)):
            raise self.err(number, f"{tokens[0]} holds a non-finite value (expected '{what}')")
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
        if n < 2:
            raise self.err(number, f"{tokens[0]} has {n} readings, expected at least 2")
        if self.beams is not None and n != self.beams:
            raise self.err(number, f"{tokens[0]} has {n} readings, expected {self.beams} like the first scan")
        try:
            if any("_" in t for t in tokens[start:start + n]):
                raise ValueError
            values = np.array(tokens[start:start + n], dtype=np.float64)
        except ValueError:
            raise self.err(number, f"{tokens[0]} ranges must be numbers [m]") from None
        if not np.all(np.isfinite(values)) or np.any(values < 0):
            raise self.err(number, f"{tokens[0]} ranges must be finite and >= 0 [m]")
        self.beams = n
        return values.astype(np.float32)

    def _add_scan(self, number: int, ranges, ts, laser_pose, odom_pose, config) -> None:
        self.scans.append(ranges)
        self.scan_rows.append((ts, *laser_pose, *odom_pose))
        self.scan_line.append(number)
        self.configs.append(config)
        self.hijack.append(self.hijack_next)
        self.hijack_next = False

    def _flaser(self, number: int, tokens: list[str]) -> None:
        n = self._count(number, tokens, 1, "reading count")
        ranges = self._ranges(number, tokens, 2, n)
        v = self._floats(number, tokens, 2 + n, 7, f"{tokens[0]} n r1..rn x y theta odom_x odom_y odom_theta "
                                                   "timestamp", nan_ok=(0, 1, 2))
        self._add_scan(number, ranges, v[6], v[0:3], v[3:6], None)

    def _robotlaser(self, number: int, tokens: list[str]) -> None:
        head = self._floats(number, tokens, 1, 7, "laser_type start_angle fov angular_res max_range accuracy remission_mode")
        n = self._count(number, tokens, 8, "reading count")
        ranges = self._ranges(number, tokens, 9, n)
        m = self._count(number, tokens, 9 + n, "remission count")
        at = 10 + n + m
        v = self._floats(number, tokens, at, 12, "... laser_x laser_y laser_theta robot_x robot_y robot_theta "
                                                 "tv rv forward_safety side_safety turn_axis timestamp")
        start, res, max_range = head[1], head[3], head[4]
        if not (res > 0 and max_range > 0):
            raise self.err(number, f"{tokens[0]} needs angular_res > 0 and max_range > 0, got {res}, {max_range}")
        self._add_scan(number, ranges, v[11], v[0:3], v[3:6], (start, res, max_range))

    # --- assembly --------------------------------------------------------------------------
    def _param_float(self, name: str) -> float | None:
        if name not in self.params:
            return None
        try:
            value = parse_float(self.params[name])
        except ValueError:
            raise MagslamError(f"{os.fspath(self.path)}: PARAM {name} must be a number, "
                               f"got {self.params[name][:40]!r}") from None
        if not np.isfinite(value):
            raise MagslamError(f"{os.fspath(self.path)}: PARAM {name} must be finite")
        return value

    def _geometry(self) -> tuple[np.ndarray, float]:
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
        elif config is not None:
            angles = (config[0] + config[1] * np.arange(n)).astype(np.float32)
        elif self._param_float(f"laser_{side}_laser_fov") is not None:
            fov = np.radians(self._param_float(f"laser_{side}_laser_fov"))
            res = self._param_float(f"laser_{side}_laser_resolution")
            if res is not None:
                inc = np.radians(res)
                angles = (-fov / 2 + inc * np.arange(n)).astype(np.float32)
            else:
                angles = linspace_angles(-fov / 2, fov / 2, n)
        elif "magslam_angle_min" in self.params and "magslam_angle_max" in self.params:
            angles = linspace_angles(self._param_float("magslam_angle_min"), self._param_float("magslam_angle_max"), n)
        else:
            angles = carmen_guess_angles(n)
        range_max = self._param_float(f"robot_{side}_laser_max")
        if config is not None:
            range_max = config[2]
        return angles, DEFAULT_RANGE_MAX if range_max is None else range_max

    def _build(self) -> Recording:
        rows = np.array(self.scan_rows, dtype=np.float64)
        time = rows[:, 0]
        bad = np.flatnonzero(np.diff(time) < 0)
        if bad.size:
            raise self.err(self.scan_line[int(bad[0]) + 1], "laser time stamp goes backwards "
                                                           f"({float(time[bad[0] + 1])!r} after {float(time[bad[0]])!r})")
        laser_pose, odom_pose = rows[:, 1:4], rows[:, 4:7]
        dt = np.zeros(time.size, np.float32)
        dt[1:] = np.diff(time).astype(np.float32)
        speed_turn = None
        if self.motion in ("auto", "odom") and self.odom:
            odom = np.array(sorted(self.odom, key=lambda r: r[0]), dtype=np.float64)
            if self.motion == "odom" or np.any(odom[:, 4:6] != 0):
                speed_turn = interpolate(odom[:, 0], odom[:, 4:6], time, outside="clamp")
        if speed_turn is None:
            if self.motion == "odom":
                raise MagslamError(f"{os.fspath(self.path)}: motion='odom' but the log has no ODOM messages")
            speed_turn = motion_from_poses(time, odom_pose)
        pose, pose_kind = None, None
        if self.truepos:
            tp = np.array(sorted(self.truepos, key=lambda r: r[0]), dtype=np.float64)
            pose = interpolate(tp[:, 0], tp[:, 1:4], time, angle_columns=(2,))
            pose_kind = "ground_truth"
        else:
            offset = self._param_float(f"robot_{self.laser}laser_offset") or 0.0
            raw = odom_pose.copy()
            raw[:, 0] += offset * np.cos(odom_pose[:, 2])
            raw[:, 1] += offset * np.sin(odom_pose[:, 2])
            diff = np.abs(laser_pose - raw)
            diff[:, 2] = np.abs(wrap_angle(diff[:, 2]))
            if np.any(~(diff <= 1e-4)):  # a NaN laser pose also differs
                pose, pose_kind = laser_pose, "reference"
        angles, range_max = self._geometry()
        range_min = self._param_float("magslam_range_min")
        no_return = self._param_float("magslam_no_return")
        metadata = {"source": "carmen"}
        if self.skipped:
            metadata["carmen_skipped"] = ",".join(f"{k}={v}" for k, v in sorted(self.skipped.items()))
        for key, value in self.params.items():
            if key.startswith("magslam_meta_"):
                metadata[key[len("magslam_meta_"):]] = value.replace("\\s", " ")
        return make_recording(
            self.path, time=time, ranges=np.stack(self.scans), beam_angles=angles,
            range_min=0.0 if range_min is None else range_min, range_max=range_max,
            no_return=range_max if no_return is None else no_return,
            control=np.column_stack([dt, speed_turn.astype(np.float32)]),
            hijack=np.array(self.hijack), pose=pose, pose_kind=pose_kind, metadata=metadata)


def _is_number(token: str) -> bool:
    try:
        parse_float(token)
    except ValueError:
        return False
    return True


def write_carmen(recording: Recording, path: str | os.PathLike, *, host: str = "magslam") -> None:
    """Write ``recording`` as a CARMEN log with PARAM, ODOM, TRUEPOS and FLASER lines (atomically)."""
    rec = checked(recording, path)
    lines = ["# CARMEN Logfile", "# file format is one message per line",
             "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp",
             "# written by magslam-warp; '# HIJACK' marks a hijack before the next laser message"]
    angles = rec.beam_angles
    t0 = format_float64(rec.time[0])
    lines.append(f"PARAM robot_front_laser_max {format_float64(rec.range_max)} {host} {t0}")
    if not np.array_equal(carmen_guess_angles(rec.beam_count), angles):
        if angles_are_linspace(angles):
            lines.append(f"PARAM magslam_angle_min {format_float64(angles[0])} {host} {t0}")
            lines.append(f"PARAM magslam_angle_max {format_float64(angles[-1])} {host} {t0}")
        else:
            lines.append("PARAM magslam_beam_angles " + ",".join(format_float32(a) for a in angles) + f" {host} {t0}")
    lines.append(f"PARAM magslam_range_min {format_float64(rec.range_min)} {host} {t0}")
    lines.append(f"PARAM magslam_no_return {format_float64(rec.no_return)} {host} {t0}")
    for key, value in rec.metadata.items():
        key = "_".join(str(key).split())
        if key and key not in ("source", "carmen_skipped"):
            value = "\\s".join(str(value).split()) or "-"
            lines.append(f"PARAM magslam_meta_{key} {value} {host} {t0}")
    odom = rec.dead_reckoning(restart_at_hijack=False)
    ranges = np.where(np.isfinite(rec.ranges), rec.ranges, np.float32(rec.no_return))
    range_text = format_float32_array(ranges)
    speed = format_float32_array(rec.control[:, 1])
    turn = format_float32_array(rec.control[:, 2])
    odom_text = np.vectorize(format_float64, otypes=[object])(odom) if odom.size else odom
    truth = reference = None
    if rec.pose is not None:
        text = format_float32_array(rec.pose)
        if rec.pose_kind == "ground_truth":
            truth = text
        else:
            reference = text
    with atomic_write(path, "w") as fh:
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
            lx, ly, lth = (ox, oy, oth) if reference is None else reference[i]
            fh.write(f"FLASER {rec.beam_count} {' '.join(range_text[i])} {lx} {ly} {lth} {ox} {oy} {oth} {tail}\n")
