"""Magnetic CSV: a magnetometer with reference positions and no laser, as three CSV files.

The layout of the magnetic-aalto data set (Solin et al., IEEE T-RO 2018), one row per sample in
each file, the same number of rows in all three::

    S-time.csv   t                 time [s], non-decreasing
    S-loc.csv    x,y               reference position of the sensor [m] (motion capture)
    S-mag.csv    Bx,By,Bz          magnetic field [uT] in the fixed floor frame

Name the ``S-mag.csv`` file; the other two are found beside it (``S-loc.csv``, ``S-time.csv``).
Rows are comma-separated numbers; blank lines and lines starting with ``#`` are skipped. A
malformed row stops with one line naming the file and the line.

Spreadsheet and phone-app exports of the same columns are read too (:func:`read_rows`):

* one **header line** of column names before the first row (quoted or not, as phyphox writes
  ``"Time (s)"``); a unit in brackets at the end of a name, ``Bx (T)`` or ``x [mm]``, is converted
  (time: s, ms, us, ns; position: m, cm, mm; field: uT, T, mT, nT, G, mG). The columns of a file
  must state one unit or none;
* **separators** ``,``, ``;`` or tab (the file's first line decides); with ``;`` or tab, and in
  the one-column time file, a comma is a decimal comma (phyphox's "semicolon, decimal comma"
  export, a German spreadsheet);
* a UTF-8 byte-order mark, CRLF line ends, scientific notation (phyphox's ``1.234E1``).

Values whose unit nothing states are checked against physics instead of guessed: the median
field magnitude must lie in :data:`FIELD_RANGE_UT` (the Earth's field is 25-65 uT; tesla, as
ROS ``sensor_msgs/MagneticField`` carries it, gives 5e-5, gauss 0.5, nT 50000), the median
sample interval in :data:`INTERVAL_RANGE_S` (an Android stamp in ns or ms is far outside) and the
median speed under :data:`MAX_SPEED_M_S` (positions in mm or cm are far above). Outside, the
sequence is refused with the value found and the unit it looks like.

The result is a :class:`Recording` without laser (zero beams): ``mag`` holds the field (already
in the floor frame, so its planar magnitude is the paper's rotation-invariant value, and it is
*not* a compass: ``metadata["mag_frame"] = "world"``), ``pose`` the reference positions with a
heading taken from the path tangent, and ``control`` the speed and turn rate of those poses
(exact, noise-free odometry; add noise for a fair test). The heading of sample ``i`` is the
direction of the displacement from sample ``i - k`` to ``i + k`` (``k = heading_window``,
shrunk near the ends so the window stays centred), held where the robot moves less than ``HEADING_MIN_STEP_M`` over that
span, so the motion-capture jitter of a standing robot does not spin it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io._common import FLOAT32_MAX, make_recording, motion_from_poses, parse_float
from magslam_warp.recording import Recording
from magslam_warp.ros2.magnetic import FIELD_RANGE_UT, unit_it_looks_like

HEADING_MIN_STEP_M = 0.01
"""Least displacement over the heading window [m] for the tangent to set the heading."""
SUFFIXES = ("-mag.csv", "-loc.csv", "-time.csv")
INTERVAL_RANGE_S = (1e-5, 10.0)
"""Plausible median sample interval [s] of a magnetometer used for localisation."""
MAX_SPEED_M_S = 10.0
"""Median speed [m/s] over the moving samples above which positions cannot be metres indoors."""
UNITS = {
    "time": {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "\u00b5s": 1e-6, "\u03bcs": 1e-6, "ns": 1e-9},
    "position": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "field": {"ut": 1.0, "\u00b5t": 1.0, "\u03bct": 1.0, "microtesla": 1.0, "t": 1e6, "tesla": 1e6, "mt": 1e3,
              "nt": 1e-3, "g": 100.0, "gauss": 100.0, "mg": 0.1},
}
"""Units a header may state, per kind of column, as the factor to s, m and uT (lower case)."""
_UNIT_AT_END = re.compile(r"[(\[]\s*([^()\[\]]+?)\s*[)\]]\s*$")
_SEPARATOR_NAMES = {",": "comma", ";": "semicolon", "\t": "tab", "": "one"}


def companion_paths(mag_path: str | os.PathLike) -> tuple[Path, Path, Path]:
    """(time, loc, mag) paths of the sequence whose ``S-mag.csv`` is ``mag_path``.

    Raises:
        MagslamError: the name does not end in ``-mag.csv``.
    """
    mag = Path(mag_path)
    if not mag.name.lower().endswith("-mag.csv"):
        raise MagslamError(f"{mag}: a magnetic CSV sequence is named by its S-mag.csv file")
    stem = mag.name[:-len("-mag.csv")]
    return mag.with_name(f"{stem}-time.csv"), mag.with_name(f"{stem}-loc.csv"), mag


def read_rows(path: str | os.PathLike, columns: int, kind: str = "", lines: list[int] | None = None) -> np.ndarray:
    """The rows of a CSV of ``columns`` numbers each, float64 (rows, columns), in s, m or uT.

    Separator, decimal comma, header line and its unit are read as the module says; ``kind``
    (``"time"``, ``"position"``, ``"field"``) names the units a header may state; ``lines``, when
    given, receives the file's line number of each row.

    Raises:
        MagslamError: ``<file>:<line>: <what>`` for a row that is not ``columns`` finite numbers
            or a header that states an unknown or mixed unit; ``<file>: ...`` when the file
            cannot be read or holds no row.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(2)
    except OSError as exc:
        raise MagslamError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head in (b"\xff\xfe", b"\xfe\xff"):
        # a byte-order mark of UTF-16: a spreadsheet's "Unicode Text" export (Latin-1 would read it
        # as NUL-separated characters); the codec takes the mark's byte order
        return _read_rows(path, columns, kind, lines, "utf-16")
    try:
        return _read_rows(path, columns, kind, lines, "utf-8-sig")
    except UnicodeDecodeError:
        # a spreadsheet saved on Windows writes cp1252 / Latin-1 ('Bx (\xb5T)' with the byte 0xB5);
        # numbers are ASCII in either, and every byte is a Latin-1 character
        if lines is not None:
            lines.clear()
        return _read_rows(path, columns, kind, lines, "latin-1")


def _read_rows(path: Path, columns: int, kind: str, lines: list[int] | None, encoding: str) -> np.ndarray:
    """:func:`read_rows` in one text encoding (UnicodeDecodeError where the file is not in it)."""
    try:
        fh = open(path, "r", encoding=encoding, errors="strict", newline="")
    except OSError as exc:
        raise MagslamError(f"{path}: cannot read: {exc.strerror or exc}") from None
    rows: list[list[float]] = []
    separator = None
    scale = 1.0
    with fh:
        for number, line in enumerate(fh, start=1):
            if "\0" in line:       # no character of a CSV; UTF-16 read as 8-bit text is every other byte
                raise input_error(path, "a NUL byte: not text (UTF-16 without its byte-order mark?); save it as "
                                        "UTF-8", line=number)
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            if separator is None:   # in a file of one column a comma can only be a decimal comma
                separator = "" if columns == 1 else ";" if ";" in text else "\t" if "\t" in text else ","
                header = _header(path, number, text, separator, columns, kind)
                if header is not None:
                    scale = header
                    continue
            parts = _fields(text, separator)
            if len(parts) != columns:
                hint = " (a decimal comma needs ';' or tab separators)" if separator == "," and \
                    len(parts) == 2 * columns else ""
                raise input_error(path, f"expected {columns} {_SEPARATOR_NAMES[separator]}-separated number(s), "
                                        f"got {len(parts)}{hint}", line=number)
            try:
                values = [parse_float(p) for p in parts]
            except ValueError:
                raise input_error(path, f"not a number in {text[:60]!r}", line=number) from None
            if not all(np.isfinite(values)):
                raise input_error(path, f"non-finite value in {text[:60]!r}", line=number)
            if kind != "time" and any(abs(v) * scale > FLOAT32_MAX for v in values):
                # the Recording holds positions and fields as float32 (and the magnitude check
                # would overflow before it said so)
                raise input_error(path, f"a value beyond float32 ({FLOAT32_MAX:.7g}) in {text[:60]!r}", line=number)
            rows.append(values)
            if lines is not None:
                lines.append(number)
    if not rows:
        raise MagslamError(f"{path}: no rows")
    out = np.asarray(rows, dtype=np.float64).reshape(-1, columns)
    if scale != 1.0:
        out *= scale
    return out


def _fields(text: str, separator: str) -> list[str]:
    """The fields of a line, unquoted, with a decimal comma made a point where ``,`` cannot separate."""
    parts = [p.strip().strip('"').strip() for p in (text.split(separator) if separator else [text])]
    if separator != ",":
        parts = [p.replace(",", ".") for p in parts]
    return parts


def _header(path: Path, number: int, text: str, separator: str, columns: int, kind: str) -> float | None:
    """The unit factor of a header line (1 where it states none), or None when ``text`` is a row."""
    names = _fields(text, separator)
    if any(_is_float(name) for name in names):
        return None
    if len(names) != columns:
        shown = ", ".join(repr(n[:24]) for n in names[:6])
        raise input_error(path, f"a header of {len(names)} column(s) ({shown}); this file holds {columns}", line=number)
    found = [_UNIT_AT_END.search(name) for name in names]
    units = {m.group(1).strip().lower().replace(" ", "") for m in found if m}
    if not units:
        return 1.0
    known = UNITS.get(kind, {})
    if len(units) > 1 or not all(found):
        which = "mixed units" if len(units) > 1 else "a unit for some columns only"
        raise input_error(path, f"the header states {which} ({', '.join(repr(n[:24]) for n in names)}); give one "
                                "unit for all", line=number)
    unit = units.pop()
    if unit not in known:
        raise input_error(path, f"unknown {kind or 'column'} unit {unit[:20]!r} in the header (known: "
                                f"{', '.join(sorted(known))})", line=number)
    return known[unit]


def _is_float(token: str) -> bool:
    try:
        parse_float(token)
    except ValueError:
        return False
    return True


def _check_plausible(t_path: Path, loc_path: Path, mag_path: Path, time: np.ndarray, loc: np.ndarray,
                     mag: np.ndarray) -> None:
    """Refuse values that cannot be seconds, metres and microtesla (see the module docstring)."""
    field = float(np.median(np.linalg.norm(mag, axis=1)))
    lo, hi = FIELD_RANGE_UT
    if not lo <= field <= hi:
        looks = unit_it_looks_like(field)
        raise MagslamError(f"{mag_path}: median field magnitude {field:.3g} is not microtesla (the Earth's field is "
                           f"25-65 uT; plausible {lo:g}-{hi:g}); it looks like {looks}: state the unit in a header "
                           "line ('Bx (T),By (T),Bz (T)') or convert the file")
    steps = np.diff(time)
    repeats = int(np.count_nonzero(steps == 0))
    if steps.size and 2 * repeats > steps.size:
        # as for CARMEN stamps: most samples on the time of the one before is a clock without
        # resolution (rounded to seconds, or one constant), not a sensor; every such step's motion
        # between its positions would be lost (dt = 0)
        raise MagslamError(f"{t_path}: {repeats} of {steps.size} samples have the time of the one before; the "
                           "times have no usable resolution: give them in full precision")
    steps = steps[steps > 0]
    if steps.size:
        interval = float(np.median(steps))
        lo, hi = INTERVAL_RANGE_S
        if not lo <= interval <= hi:
            raise MagslamError(f"{t_path}: median sample interval {interval:.3g} is not seconds (plausible {lo:g}-"
                               f"{hi:g} s); an Android stamp is in ns or ms: state the unit in a header line "
                               "('t (ns)') or convert the file")
        dist = np.hypot(*np.diff(loc, axis=0).T)
        dt = np.diff(time)
        moving = (dist > 0) & (dt > 0)
        if moving.any():
            speed = float(np.median(dist[moving] / dt[moving]))
            if speed > MAX_SPEED_M_S:
                raise MagslamError(f"{loc_path}: median speed {speed:.3g} m/s if the positions are metres (plausible "
                                   f"under {MAX_SPEED_M_S:g} m/s); positions in mm or cm? state the unit in a "
                                   "header line ('x (mm),y (mm)') or convert the file")


def tangent_heading(xy: np.ndarray, window: int) -> np.ndarray:
    """Heading [rad] of the path at each sample (see the module doc)."""
    n = xy.shape[0]
    i = np.arange(n)
    # a symmetric window, shrunk near the ends (a chord centred on the sample is its tangent);
    # the first and last samples take the one-step difference
    k = np.minimum(max(1, int(window)), np.minimum(i, n - 1 - i))
    lo = np.where(k > 0, i - k, np.maximum(i - 1, 0))
    hi = np.where(k > 0, i + k, np.minimum(i + 1, n - 1))
    d = xy[hi] - xy[lo]
    moving = np.hypot(d[:, 0], d[:, 1]) >= HEADING_MIN_STEP_M
    yaw = np.arctan2(d[:, 1], d[:, 0])
    if not moving.any():
        return np.zeros(n)
    # hold the last heading where the robot stands (the first moving one before any motion)
    idx = np.where(moving, i, -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.flatnonzero(moving)[0])
    return yaw[idx]


def read_magnetic_csv(path: str | os.PathLike, *, heading_window: float = 10.0) -> Recording:
    """Read a magnetic CSV sequence (see the module doc) into a Recording without laser.

    Args:
        path: The sequence's ``S-mag.csv``.
        heading_window: Samples on each side for the path-tangent heading.

    Raises:
        MagslamError: a missing or malformed file (one line naming it and the line), files of
            different lengths, or time going backwards.
    """
    t_path, loc_path, mag_path = companion_paths(path)
    for p in (t_path, loc_path, mag_path):
        if not p.is_file():
            raise MagslamError(f"{p}: no such file (a magnetic CSV sequence needs S-time.csv, S-loc.csv, S-mag.csv)")
    if not (heading_window >= 1 and float(heading_window).is_integer()):
        raise MagslamError(f"{mag_path}: heading_window must be a whole number >= 1, got {heading_window}")
    time_lines: list[int] = []
    time = read_rows(t_path, 1, "time", time_lines)[:, 0]
    loc = read_rows(loc_path, 2, "position")
    mag = read_rows(mag_path, 3, "field")
    if not (time.size == loc.shape[0] == mag.shape[0]):
        raise MagslamError(f"{mag_path}: {time.size} times, {loc.shape[0]} positions and {mag.shape[0]} "
                           "field rows; a sequence needs one of each per sample")
    back = np.flatnonzero(np.diff(time) < 0)
    if back.size:
        raise input_error(t_path, "time goes backwards", line=time_lines[int(back[0]) + 1])
    _check_plausible(t_path, loc_path, mag_path, time, loc, mag)
    yaw = tangent_heading(loc, int(heading_window))
    pose = np.column_stack([loc, yaw])
    dt = np.concatenate([[0.0], np.diff(time)])
    motion = motion_from_poses(time, pose)
    control = np.column_stack([dt, motion])
    stem = mag_path.name[:-len("-mag.csv")]
    return make_recording(
        mag_path, time=time - time[0], ranges=np.zeros((time.size, 0), np.float32),
        beam_angles=np.zeros(0, np.float32), range_min=0.0, range_max=1.0, no_return=1.0, control=control,
        mag=mag, pose=pose, pose_kind="ground_truth",
        metadata={"source": os.fspath(mag_path), "sensor": "magnetometer only (no laser)", "mag_unit": "uT",
                  "mag_frame": "world", "sequence": stem, "time_offset_s": repr(float(time[0]))})

