"""The paper's text log (Zhang & Martin, Fig. 3), read and written.

A step is one ``Laser`` line followed by its ``CTRMAG`` line::

    Laser   181   7.54  7.54 ... (N readings; they may wrap across lines)
    CTRMAG  0.080029  0.295245  0  255.34  -0.337986  -1.29203
    HIJACK                              (between two steps: the robot was moved)

Fields and units:

* ``Laser N r1 ... rN``: N ranges [m]; tabs and spaces both separate tokens, and the readings
  may continue on the following lines until N have been read. Every scan must have the beam
  count of the first one. Readings must be finite and >= 0.
* ``CTRMAG dt speed turn_rate compass_deg Bx By [Bz]``: dt [s] since the previous data point,
  forward speed [m/s], turn rate [rad/s], compass heading [degrees, as the sensor reports it;
  stored in radians without any frame change], planar magnetometer components Bx, By in
  ``mag_unit`` ("sensor units" unless a header names the unit). The optional 7th field Bz is
  this package's extension; without it Bz is NaN. ``nan`` marks a missing compass or
  magnetometer value.
* ``HIJACK``: the next step follows a hijack (``Recording.hijack``). Two ``HIJACK`` lines with no
  step between them are an error: a step follows at most one hijack (the robot moved twice
  without data is one move), and silently merging them would hide a broken log.
* ``GTPOSE x y yaw`` (extension): ground-truth or reference pose [m, m, rad] of the step whose
  ``CTRMAG`` it follows; ``nan nan nan`` where a step has none.

Optional header lines ``# key: value`` before the first ``Laser`` (other ``#`` lines are
comments):

* ``beams: N fov_deg`` -- N beams evenly over fov_deg degrees centred on the heading; or
  ``angle_min: rad`` + ``angle_max: rad`` (N from the first scan); or ``beam_angles: a1 ... aN``
  [rad]. Default: evenly over [-90 deg, +90 deg] (the paper's SICK LMS200, 181 beams at 1 deg).
* ``range_min``, ``range_max``, ``no_return`` [m]. Defaults 0, 81.83 and 81.87: the LMS200 in
  cm mode reports its status codes 81.83-81.91 m (81.87 "no return" in the paper's log, also an
  81.91), so every reading >= 81.83 m counts as a no-return.
* ``mag_unit``, ``pose_kind`` (``ground_truth`` | ``reference``; default ground_truth),
  ``time0`` (time of the first step [s]; default its dt). Step times are the running sum of dt:
  ``time[0] = time0``, ``time[i] = time[i-1] + dt[i]`` (float64).
* Any other key goes to ``Recording.metadata``.

Every number must fit float32 (the Recording's type): a reading, dt or Bx of ``1e39`` is an
error at its line, never an infinity. The reader streams the file a line at a time and parses a
scan's readings in pieces straight into float32, so its memory is a few times the longest line
plus the ranges, whatever the declared counts say.

What the format cannot carry: NaN ranges (dropouts are written as the no-return value), and
time stamps that are not the running sum of the float32 dt (the stamps are rebuilt from dt).
"""

from __future__ import annotations

import os
import re
import warnings

import numpy as np

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io._common import (FLOAT32_MAX, angles_are_linspace, checked, format_float32,
                                     format_float32_array, format_float64, is_number, linspace_angles, make_recording,
                                     open_input, parse_float, shown)
from magslam_warp.recording import Recording

DEFAULT_RANGE_MAX = 81.83
DEFAULT_NO_RETURN = 81.87
DEFAULT_FOV_DEG = 180.0
KEYWORDS = ("Laser", "CTRMAG", "GTPOSE", "HIJACK")
READING_PIECE = 1 << 16  # readings are parsed in pieces of about this many characters
_SPACE = re.compile(r"\s")
_TOKEN = re.compile(r"\S+")
_RESERVED = ("format", "beams", "angle_min", "angle_max", "beam_angles", "range_min",
             "range_max", "no_return", "pose_kind", "time0")


def read_text(path: str | os.PathLike, *, short_scans: str = "error", **options) -> Recording:
    """Read a paper-style text log (see the module docstring for the grammar).

    Args:
        path: The ``.txt`` / ``.mslog`` file.
        short_scans: What to do with a ``Laser`` line that declares more readings than come
            before the next keyword: ``"error"`` (default), or ``"pad"``: fill the missing
            trailing readings with NaN (dropouts) and warn, when at least half of the
            declared readings are there. The paper's own Fig. 3 example declares 181 readings
            but prints 178, so it needs ``"pad"``.

    Raises:
        MagslamError: ``<file>:<line>: <what was expected>`` for any malformed input.
    """
    if options:
        raise MagslamError(f"{os.fspath(path)}: unknown text reader options {sorted(options)}")
    if short_scans not in ("error", "pad"):
        raise MagslamError(f"{os.fspath(path)}: short_scans must be 'error' or 'pad', got {short_scans!r}")
    with open_input(path) as fh:
        return _Parser(path, short_scans == "pad").parse(fh)


class _Parser:
    """Line-by-line state machine; keeps only the parsed numbers, never the declared counts.

    The file is read one line at a time, and a scan's readings are parsed in pieces of about
    READING_PIECE characters straight into float32 arrays, so no reading is ever kept as a Python
    string: memory stays within a few times the longest line plus the float32 ranges.
    """

    def __init__(self, path, pad_short: bool = False):
        self.path = path
        self.pad_short = pad_short
        self.padded: list[tuple[int, int, int]] = []  # (line, declared, found)
        self.header: dict[str, tuple[str, int]] = {}
        self.beams: int | None = None
        self.ranges: list[np.ndarray] = []
        self.ctrmag: list[tuple] = []
        self.ctrmag_lines: list[int] = []
        self.poses: dict[int, tuple] = {}
        self.hijack: list[bool] = []
        self.pending_hijack = False
        self.hijack_line = 0
        self.laser: tuple[int, int, list[np.ndarray], int] | None = None  # (line, N, float32 pieces, count)
        self.awaiting_ctrmag: int | None = None  # line of the complete Laser waiting for CTRMAG
        self.last_ctrmag_line: int | None = None
        self.seen_data = False

    def err(self, line: int, msg: str) -> MagslamError:
        return input_error(self.path, msg, line=line)

    def parse(self, fh) -> Recording:
        number, ended = 0, True
        for number, raw in enumerate(fh, start=1):
            ended = raw.endswith(b"\n")
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise self.err(number, "not UTF-8 text (expected a Laser/CTRMAG log)") from None
            raw = None  # one copy of a long line at a time
            if number == 1:
                text = text.removeprefix("\ufeff")   # a byte-order mark from a Windows editor
            if "\r" in text.rstrip("\r\n"):  # old Mac line ends: the line holds several lines
                for part in text.splitlines():
                    self._line(number, part)
            else:
                self._line(number, text)
        end = number + 1 if ended else number
        if self.laser is not None and self._can_pad():
            self._pad_scan()
        if self.laser is not None:
            lno, n, _, got = self.laser
            raise self.err(end, f"end of file: Laser at line {lno} declares {n} readings, found {got}"
                                f"{self._pad_hint()}")
        if self.awaiting_ctrmag is not None:
            raise self.err(end, f"end of file: expected CTRMAG after the Laser at line {self.awaiting_ctrmag}")
        if self.pending_hijack:
            raise self.err(self.hijack_line, "HIJACK must be followed by a step (Laser + CTRMAG)")
        if not self.ranges:
            raise self.err(1, "no Laser scans found (expected 'Laser N r1 ... rN' lines)")
        if self.padded:
            lno, n, found = self.padded[0]
            warnings.warn(f"{os.fspath(self.path)}:{lno}: Laser declares {n} readings but has {found}; "
                          f"padded with NaN dropouts ({len(self.padded)} scan(s) padded)", stacklevel=3)
        return self._build()

    def _line(self, number: int, line: str) -> None:
        first = _TOKEN.search(line)  # offsets into the line instead of copies of it
        if first is None:
            return
        kw = first.group()
        if kw.startswith("#"):
            if not self.seen_data:
                self._header(number, line.strip()[1:])
            return
        if self.laser is not None:
            if _is_keyword(kw):
                lno, n, _, got = self.laser
                if not self._can_pad():
                    raise self.err(number, f"Laser at line {lno} declares {n} readings but only "
                                           f"{got} came before {kw[:40]!r}{self._pad_hint()}")
                self._pad_scan()
            else:
                self._more_readings(number, line, first.start())
                return
        self._keyword(number, kw, line, first.end())

    def _can_pad(self) -> bool:
        # Padding fills at most half a scan, so a crafted count (Laser 999999999999 1 2) can never
        # make the reader allocate more than twice the readings that are really in the file.
        _lno, n, _pieces, got = self.laser
        return self.pad_short and got >= 2 and 2 * got >= n

    def _pad_hint(self) -> str:
        return " (too few to pad: short_scans='pad' fills at most half a scan)" if self.pad_short else ""

    def _pad_scan(self) -> None:
        lno, n, pieces, got = self.laser
        self.padded.append((lno, n, got))
        self.laser = None
        self._finish_scan(lno, pieces, pad_to=n)

    # --- lines -----------------------------------------------------------------------------
    def _header(self, number: int, body: str) -> None:
        key, sep, value = body.partition(":")
        key = key.strip()
        if not sep or not key or " " in key:
            return  # a plain comment
        if key == "format" and value.split()[:1] == ["magslam-text"] and value.split()[1:] != ["1"]:
            raise self.err(number, f"header format {value.strip()[:40]!r}: this reader reads magslam-text 1")
        self.header[key] = (value.strip(), number)

    def _keyword(self, number: int, kw: str, line: str, at: int) -> None:
        """The keyword line ``line`` whose fields start at offset ``at``."""
        upper = kw.upper()
        if upper == "LASER":
            self.seen_data = True
            self._laser(number, line, at)
        elif upper == "CTRMAG":
            self._ctrmag(number, line[at:])
        elif upper == "GTPOSE":
            self._gtpose(number, line[at:])
        elif upper == "HIJACK":
            if _TOKEN.search(line, at):
                raise self.err(number, "HIJACK takes no fields")
            if self.awaiting_ctrmag is not None:
                raise self.err(number, f"HIJACK between a Laser (line {self.awaiting_ctrmag}) and its CTRMAG")
            if self.pending_hijack:
                raise self.err(number, f"second HIJACK in a row (the first at line {self.hijack_line}); a step "
                                       f"follows at most one hijack")
            self.pending_hijack = True
            self.hijack_line = number
        else:
            if is_number(kw):
                raise self.err(number, "numbers outside a Laser scan; expected a keyword "
                                       "(Laser, CTRMAG, GTPOSE, HIJACK)")
            raise self.err(number, f"unknown keyword {shown(kw)}; expected Laser, CTRMAG, GTPOSE or HIJACK")

    def _laser(self, number: int, line: str, at: int) -> None:
        if self.awaiting_ctrmag is not None:
            raise self.err(number, f"expected CTRMAG after the Laser at line {self.awaiting_ctrmag}, got another Laser")
        found = _TOKEN.search(line, at)
        if found is None:
            raise self.err(number, "Laser needs a reading count N (expected 'Laser N r1 ... rN')")
        count = found.group()
        try:
            n = int(count)
        except ValueError:
            raise self.err(number, f"Laser reading count must be an integer, got {shown(count)}") from None
        if n < 2:
            raise self.err(number, f"Laser reading count must be >= 2, got {n}")
        if self.beams is not None and n != self.beams:
            raise self.err(number, f"Laser has {n} readings, expected {self.beams} like the first scan")
        self.laser = (number, n, [], 0)
        self._more_readings(number, line, found.end())

    def _more_readings(self, number: int, text: str, at: int = 0) -> None:
        """Parse the readings in ``text[at:]`` (of line ``number``) in pieces, checking each."""
        size = len(text)
        while at < size and self.laser is not None:
            stop = min(size, at + READING_PIECE)
            if stop < size:  # cut at a space, never inside a token
                space = _SPACE.search(text, stop)
                stop = size if space is None else space.start()
            tokens = text[at:stop].split()
            at = stop
            if not tokens:
                continue
            lno, n, pieces, got = self.laser
            if got + len(tokens) > n:
                raise self.err(number, f"Laser at line {lno} declares {n} readings but more follow")
            pieces.append(self._readings(number, tokens, got))
            got += len(tokens)
            del tokens
            self.laser = (lno, n, pieces, got)
            if got == n:
                self.laser = None
                self._finish_scan(lno, pieces)

    def _readings(self, number: int, tokens: list[str], before: int) -> np.ndarray:
        """Readings ``before + 1 ...`` of the current scan as float32, or an error at ``number``."""
        try:
            values = np.array(tokens, dtype=np.float64)
            if any("_" in t for t in tokens):
                raise ValueError
        except ValueError:
            bad = next(t for t in tokens if not is_number(t))
            raise self.err(number, f"Laser reading {shown(bad)} is not a number") from None
        bad = np.flatnonzero(~np.isfinite(values) | (values < 0) | (values > FLOAT32_MAX))
        if bad.size:
            k = int(bad[0])
            v, tok = values[k], tokens[k]
            if not np.isfinite(v):
                what = f"is {shown(tok)}; expected a finite range [m]"
            elif v < 0:
                what = f"is negative ({tok[:40]}); expected a range >= 0 [m]"
            else:
                what = f"{shown(tok)} does not fit float32 (largest {FLOAT32_MAX:.7g})"
            raise self.err(number, f"Laser reading {before + k + 1} {what}")
        return values.astype(np.float32)

    def _finish_scan(self, lno: int, pieces: list[np.ndarray], pad_to: int | None = None) -> None:
        values = pieces[0] if len(pieces) == 1 else np.concatenate(pieces)
        pieces.clear()
        if pad_to is not None:
            values = np.concatenate([values, np.full(pad_to - values.size, np.nan, np.float32)])
        if self.beams is None:
            self.beams = values.size
        self.ranges.append(values)
        self.hijack.append(self.pending_hijack)
        self.pending_hijack = False
        self.awaiting_ctrmag = lno

    def _ctrmag(self, number: int, rest: str) -> None:
        if self.awaiting_ctrmag is None:
            if not self.ranges:
                raise self.err(number, "CTRMAG before any Laser scan (expected 'Laser N ...' first)")
            raise self.err(number, f"CTRMAG without a Laser before it (the previous scan already "
                                   f"has its CTRMAG at line {self.last_ctrmag_line})")
        fields = rest.split(None, 7)
        if len(fields) not in (6, 7):
            got = "more than 7" if len(fields) > 7 else len(fields)
            raise self.err(number, f"CTRMAG needs 6 fields (dt speed turn_rate compass_deg Bx By) "
                                   f"or 7 (+ Bz), got {got}")
        names = ("dt", "speed", "turn_rate", "compass_deg", "Bx", "By", "Bz")
        values = []
        for name, tok in zip(names, fields):
            try:
                v = parse_float(tok)
            except ValueError:
                raise self.err(number, f"CTRMAG {name} {shown(tok)} is not a number") from None
            if name in ("dt", "speed", "turn_rate") and not np.isfinite(v):
                raise self.err(number, f"CTRMAG {name} must be finite, got {tok[:40]}")
            if np.isinf(v):
                raise self.err(number, f"CTRMAG {name} must be finite or nan, got {tok[:40]}")
            if abs(v) > FLOAT32_MAX:
                raise self.err(number, f"CTRMAG {name} {shown(tok)} does not fit float32 (largest {FLOAT32_MAX:.7g})")
            values.append(v)
        if values[0] < 0:
            raise self.err(number, f"CTRMAG dt must be >= 0 [s], got {fields[0][:40]}")
        if len(values) == 6:
            values.append(float("nan"))
        self.ctrmag.append(tuple(values))
        self.ctrmag_lines.append(number)
        self.awaiting_ctrmag = None
        self.last_ctrmag_line = number

    def _gtpose(self, number: int, rest: str) -> None:
        step = len(self.ctrmag) - 1
        if self.awaiting_ctrmag is not None or step < 0 or self.last_ctrmag_line is None:
            raise self.err(number, "GTPOSE must follow the CTRMAG line of a step")
        if step in self.poses:
            raise self.err(number, f"second GTPOSE for step {step}")
        fields = rest.split(None, 3)
        if len(fields) != 3:
            raise self.err(number, f"GTPOSE needs 3 fields (x y yaw), got {'more' if len(fields) > 3 else len(fields)}")
        try:
            values = tuple(parse_float(t) for t in fields)
        except ValueError:
            raise self.err(number, "GTPOSE fields must be numbers (x [m] y [m] yaw [rad])") from None
        if any(np.isinf(v) for v in values):
            raise self.err(number, "GTPOSE fields must be finite or nan")
        if any(abs(v) > FLOAT32_MAX for v in values):
            raise self.err(number, f"GTPOSE fields must fit float32 (largest {FLOAT32_MAX:.7g})")
        self.poses[step] = values

    # --- assembly --------------------------------------------------------------------------
    def _float_header(self, key: str, default: float) -> float:
        if key not in self.header:
            return default
        value, line = self.header[key]
        try:
            out = parse_float(value)
        except ValueError:
            raise self.err(line, f"header {key} must be a number, got {value[:40]!r}") from None
        if not np.isfinite(out):
            raise self.err(line, f"header {key} must be finite, got {value[:40]!r}")
        return out

    def _beam_angles(self, n: int) -> np.ndarray:
        h = self.header
        if "beam_angles" in h:
            value, line = h["beam_angles"]
            try:
                angles = np.array([parse_float(t) for t in value.split()], dtype=np.float32)
            except ValueError:
                raise self.err(line, "header beam_angles must be numbers [rad]") from None
            if angles.size != n:
                raise self.err(line, f"header beam_angles lists {angles.size} angles, the scans have {n} readings")
        elif "angle_min" in h or "angle_max" in h:
            if not ("angle_min" in h and "angle_max" in h):
                line = (h.get("angle_min") or h.get("angle_max"))[1]
                raise self.err(line, "header needs both angle_min and angle_max [rad]")
            angles = linspace_angles(self._float_header("angle_min", 0.0), self._float_header("angle_max", 0.0), n)
        elif "beams" in h:
            value, line = h["beams"]
            parts = value.split()
            try:
                count, fov = int(parts[0]), parse_float(parts[1])
                if len(parts) != 2:
                    raise ValueError
            except (ValueError, IndexError):
                raise self.err(line, f"header beams must be 'N fov_deg', got {value[:40]!r}") from None
            if count != n:
                raise self.err(line, f"header beams says {count} beams, the scans have {n} readings")
            half = np.radians(fov) / 2
            angles = linspace_angles(-half, half, n)
        else:
            half = np.radians(DEFAULT_FOV_DEG) / 2
            angles = linspace_angles(-half, half, n)
        if not np.all(np.isfinite(angles)) or np.any(np.diff(angles) <= 0):
            line = next((h[k][1] for k in ("beam_angles", "angle_min", "beams") if k in h), 1)
            raise self.err(line, "beam angles must be finite and increasing")
        return angles

    def _build(self) -> Recording:
        n = self.beams
        ctr = np.array(self.ctrmag, dtype=np.float64).reshape(-1, 7)
        steps = len(self.ranges)
        dt = ctr[:, 0].astype(np.float32)
        time = dt.astype(np.float64)
        time[0] = self._float_header("time0", float(time[0]))
        time = np.cumsum(time)
        pose_kind = None
        pose = None
        if self.poses:
            pose = np.full((steps, 3), np.nan, np.float32)
            for step, values in self.poses.items():
                pose[step] = values
            value, line = self.header.get("pose_kind", ("ground_truth", 1))
            if value not in ("ground_truth", "reference"):
                raise self.err(line, f"header pose_kind must be ground_truth or reference, got {value[:40]!r}")
            pose_kind = value
        metadata = {k: v for k, (v, _) in self.header.items() if k not in _RESERVED}
        metadata.setdefault("mag_unit", "sensor units")
        metadata.setdefault("source", "text")
        range_min = self._float_header("range_min", 0.0)
        range_max = self._float_header("range_max", DEFAULT_RANGE_MAX)
        no_return = self._float_header("no_return", max(DEFAULT_NO_RETURN, range_max))
        line_of = {k: self.header[k][1] for k in ("range_min", "range_max", "no_return") if k in self.header}
        if not 0 <= range_min < range_max:
            line = line_of.get("range_min", line_of.get("range_max", 1))
            raise self.err(line, f"header range_min / range_max: need 0 <= range_min < range_max [m], got "
                                 f"{range_min:g}, {range_max:g}")
        if not no_return >= range_max:
            line = line_of.get("no_return", line_of.get("range_max", 1))
            raise self.err(line, f"header no_return ({no_return:g}) must be >= range_max ({range_max:g})")
        if not np.isfinite(time[-1]):
            raise self.err(self.header.get("time0", ("", 1))[1], "the step times (time0 + running sum of dt) "
                                                                  "overflow float64")
        ranges = np.stack(self.ranges)
        self.ranges.clear()
        return make_recording(
            self.path, time=time, ranges=ranges, beam_angles=self._beam_angles(n),
            range_min=range_min, range_max=range_max, no_return=no_return,
            control=np.stack([dt, ctr[:, 1].astype(np.float32), ctr[:, 2].astype(np.float32)], axis=1),
            compass=np.radians(ctr[:, 3]).astype(np.float32), mag=ctr[:, 4:7].astype(np.float32),
            hijack=np.array(self.hijack), pose=pose, pose_kind=pose_kind, metadata=metadata)


def _is_keyword(token: str) -> bool:
    return token.upper() in ("LASER", "CTRMAG", "GTPOSE", "HIJACK")


def write_text(recording: Recording, path: str | os.PathLike) -> None:
    """Write ``recording`` as a paper-style text log (atomically).

    Every float32 field is written with its shortest exact decimal text, the compass in degrees
    with the float64 repr, so :func:`read_text` gives back an equal recording (see the module
    docstring for what the format cannot carry).
    """
    rec = checked(recording, path)
    lines = ["# format: magslam-text 1"]
    angles = rec.beam_angles
    if angles_are_linspace(angles):
        lines += [f"# angle_min: {format_float64(angles[0])}", f"# angle_max: {format_float64(angles[-1])}"]
    else:
        lines.append("# beam_angles: " + " ".join(format_float32(a) for a in angles))
    lines += [f"# range_min: {format_float64(rec.range_min)}", f"# range_max: {format_float64(rec.range_max)}",
              f"# no_return: {format_float64(rec.no_return)}", f"# time0: {format_float64(rec.time[0])}"]
    if rec.pose is not None:
        lines.append(f"# pose_kind: {rec.pose_kind}")
    for key, value in rec.metadata.items():
        key = "_".join(str(key).split()).replace(":", "_")
        if key and key not in _RESERVED and key != "source":
            lines.append(f"# {key}: {' '.join(str(value).split())}")
    ranges = np.where(np.isfinite(rec.ranges), rec.ranges, np.float32(rec.no_return))
    range_text = format_float32_array(ranges)
    ctr = format_float32_array(rec.control)
    mag = format_float32_array(rec.mag)
    with np.errstate(invalid="ignore"):
        compass_deg = np.degrees(rec.compass.astype(np.float64))
    pose_text = None if rec.pose is None else format_float32_array(rec.pose)
    head = f"Laser\t{rec.beam_count}\t"
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
        for i in range(rec.step_count):
            if rec.hijack[i]:
                fh.write("HIJACK\n")
            fh.write(head + "\t".join(range_text[i]) + "\n")
            fields = [*ctr[i], format_float64(compass_deg[i]), mag[i, 0], mag[i, 1]]
            if not np.isnan(rec.mag[i, 2]):
                fields.append(mag[i, 2])
            fh.write("CTRMAG\t" + "\t".join(fields) + "\n")
            if pose_text is not None:
                fh.write("GTPOSE\t" + "\t".join(pose_text[i]) + "\n")
