"""Helpers shared by the format modules: exact float text, beam-angle encoding, interpolation.

Text formats write float32 values with the shortest decimal string that reads back (through
Python's ``float`` and a cast to float32) to the same float32, so a write + read round trip is
exact. Beam angles are stored compactly as ``(first, last)`` when ``numpy.linspace`` over them
reproduces the float32 array exactly, else as an explicit list.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import stat
import warnings
import zlib
from pathlib import Path

import numpy as np

from magslam_warp.errors import MagslamError, input_error
from magslam_warp.recording import FLOAT32_MAX, Recording, wrap_angle

FLOAT32_STEP_FIELDS = (("control", "control (dt, speed, turn rate)"),
                       ("odometry", "odometry increment (dx, dy, dyaw)"), ("pose", "pose (x, y, yaw)"),
                       ("mag", "magnetometer"), ("unobserved_motion", "unobserved motion"))
"""Per-step Recording fields a reader may derive in float64 (differences, interpolations) before
the Recording holds them as float32: :func:`make_recording` refuses a row beyond float32 by step."""
SHOWN_CHARS = 40  # the most characters of a file's token that an error message repeats


def shown(token: str) -> str:
    """``repr`` of a token from a file for an error message, cut to SHOWN_CHARS characters."""
    return repr(token) if len(token) <= SHOWN_CHARS else repr(token[:SHOWN_CHARS]) + f"... ({len(token)} characters)"


def open_input(path: str | os.PathLike):
    """Open an input file for binary reading; it must be a regular file.

    A FIFO, a device or a folder is refused before it is opened (opening a FIFO blocks until
    something writes to it).

    Raises:
        MagslamError: ``<file>: cannot read: ...`` or ``<file>: not a regular file (...)``.
    """
    try:
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):
            kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
                    else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket or special file")
            hint = ""
            if stat.S_ISDIR(mode):   # a rosbag2 bag is a folder of metadata.yaml and its .mcap files
                with contextlib.suppress(OSError):
                    parts = sorted(p.name for p in Path(path).glob("*.mcap"))
                    if parts:
                        hint = (f"; name its .mcap file ({', '.join(parts[:3])}{', ...' if len(parts) > 3 else ''})"
                                if len(parts) > 1 else f"; name its .mcap file ({parts[0]})")
            raise MagslamError(f"{os.fspath(path)}: not a regular file ({kind}); recordings are read from files{hint}")
        return open(path, "rb", buffering=1 << 20)
    except FileNotFoundError:
        raise MagslamError(f"{os.fspath(path)}: no such file") from None
    except OSError as exc:
        raise MagslamError(f"{os.fspath(path)}: cannot read: {exc.strerror or exc}") from None


def format_float32(value) -> str:
    """Shortest decimal text of a float32 that reads back to the same float32 ("nan" for NaN)."""
    x = np.float32(value)
    if np.isnan(x):
        return "nan"
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    positional = np.format_float_positional(x, unique=True, trim="-")
    scientific = np.format_float_scientific(x, unique=True, trim="-")
    for text in sorted((positional, scientific), key=len):
        if np.float32(float(text)) == x:
            return text
    return repr(float(x))  # the float64 repr is exact for every float32


def format_float32_array(values: np.ndarray) -> np.ndarray:
    """Vectorised :func:`format_float32`: an object array of strings with the input's shape.

    Each distinct value is formatted once, which keeps large logs (where ranges repeat a lot)
    fast to write.
    """
    flat = np.asarray(values, dtype=np.float32).ravel()
    if flat.size == 0:
        return np.empty(np.shape(values), dtype=object)
    unique, inverse = np.unique(flat, return_inverse=True)
    texts = np.array([format_float32(u) for u in unique], dtype=object)
    return texts[inverse.ravel()].reshape(np.shape(values))


def format_float64(value: float) -> str:
    """``repr`` of a float64 (exact round trip); "nan" for NaN."""
    value = float(value)
    return "nan" if value != value else repr(value)


def linspace_angles(first: float, last: float, count: int) -> np.ndarray:
    """Beam angles [rad] evenly spaced from ``first`` to ``last``, as float32."""
    return np.linspace(float(first), float(last), int(count)).astype(np.float32)


def angles_are_linspace(angles: np.ndarray) -> bool:
    """True when :func:`linspace_angles` over the end points reproduces ``angles`` exactly."""
    angles = np.asarray(angles, dtype=np.float32)
    return bool(np.array_equal(linspace_angles(float(angles[0]), float(angles[-1]), angles.size), angles))


def make_recording(path: str | os.PathLike, **fields) -> Recording:
    """Build a :class:`Recording`, prefixing any validation error with the file name.

    A step after the first with dt = 0 but a nonzero speed or turn rate moves nothing in the
    motion model (displacement = speed x dt): its motion is lost. That is never silent: one
    ``UserWarning`` names the file, how many steps and the first.

    With ``range_min`` 0, a reading of exactly 0 m becomes a NaN dropout (one ``UserWarning``
    with the count): no laser measures a distance of 0; drivers and converters write 0 for "no
    echo" (Hokuyo, LDS, ROS-to-CARMEN scripts) and GMapping skips ``r == 0``. Kept as a reading, it
    would mark the laser's own cell occupied. With ``range_min`` above 0 it is skipped anyway.
    """
    ranges = fields.get("ranges")
    if ranges is not None and fields.get("range_min") == 0:
        ranges = np.asarray(ranges)
        zeros = ranges == 0
        if zeros.any():
            if not (ranges.flags.writeable and ranges.dtype == np.float32):
                ranges = ranges.astype(np.float32)        # a reader's own array is changed in place
            ranges[zeros] = np.nan
            fields["ranges"] = ranges
            warnings.warn(f"{os.fspath(path)}: {int(zeros.sum())} laser readings of 0 m became dropouts (no echo: a "
                          "laser measures no distance of 0, and GMapping skips r == 0)", stacklevel=3)
    for name, what in FLOAT32_STEP_FIELDS:
        if fields.get(name) is not None:
            float32_rows(path, what, fields[name])
    try:
        rec = Recording(**fields)
    except MagslamError as exc:
        raise MagslamError(f"{os.fspath(path)}: {exc}") from None
    c = rec.control[1:]
    lost = np.flatnonzero((c[:, 0] == 0) & ((c[:, 1] != 0) | (c[:, 2] != 0)))
    if lost.size:
        warnings.warn(f"{os.fspath(path)}: {lost.size} step(s) have dt = 0 but a nonzero speed or turn rate (first "
                      f"at step {int(lost[0]) + 1}): the motion model moves nothing over dt = 0, so their motion is "
                      "lost", stacklevel=3)
    return rec


def float32_rows(path: str | os.PathLike, what: str, values, lines=None) -> None:
    """Refuse the first step (row) of ``values`` that holds a finite value beyond float32.

    A reader checks each number of a file against float32 where it reads it, but what it derives in
    float64 (a difference of two stamps, a speed, an odometry increment, an interpolation) can be
    beyond it though every number read fits; cast to the Recording's float32 it would be inf, with
    NumPy's overflow warning and no place named.

    Raises:
        MagslamError: ``<file>[:<line>]: <what> of step <k> [...] is beyond float32`` (the line where
            ``lines`` gives one per step).
    """
    values = np.asarray(values)
    if values.dtype.kind != "f" or values.dtype.itemsize <= 4 or values.size == 0:
        return
    rows = values.reshape(len(values), -1)
    big = np.flatnonzero(np.any(np.isfinite(rows) & (np.abs(rows) > FLOAT32_MAX), axis=1))
    if big.size:
        k = int(big[0])
        raise input_error(path, f"{what} of step {k} {rows[k].tolist()} is beyond float32",
                          line=None if lines is None else int(lines[k]))


def checked(recording: Recording, path: str | os.PathLike) -> Recording:
    """The recording, validated again before a writer uses it.

    A Recording is validated when it is built, but its arrays can be replaced afterwards; a
    writer must not turn such an inconsistent object into a file that reads back differently.

    Raises:
        MagslamError: ``<file>: cannot write: <what is wrong>``.
    """
    try:
        return dataclasses.replace(recording)
    except MagslamError as exc:
        raise MagslamError(f"{os.fspath(path)}: cannot write: {exc}") from None


def interpolate(t_src: np.ndarray, values: np.ndarray, t_query: np.ndarray, *,
                angle_columns: tuple[int, ...] = (), max_gap: float | None = None,
                outside: str = "nan") -> np.ndarray:
    """Linearly interpolate samples ``values`` (n, k) taken at sorted times ``t_src`` to ``t_query``.

    A query that falls exactly on a sample returns that sample bit for bit, which is what makes
    the writers' "one message per scan stamp" round trip exact. Angle columns are interpolated on
    the circle (along the shorter arc).

    Args:
        t_src: Sample times [s], shape (n,), non-decreasing.
        values: Samples, shape (n, k).
        t_query: Query times [s], shape (m,).
        angle_columns: Columns holding angles [rad].
        max_gap: Queries between two samples further apart than this [s] give NaN.
        outside: ``"nan"``: queries before the first or after the last sample give NaN;
            ``"clamp"``: they take the nearest sample.

    Returns:
        Interpolated values, shape (m, k), float64.
    """
    t_src = np.asarray(t_src, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2:
        values = values.reshape(t_src.size, -1)
    t_query = np.asarray(t_query, dtype=np.float64)
    out = np.full((t_query.size, values.shape[1]), np.nan)
    if t_src.size == 0 or t_query.size == 0:
        return out
    if t_src.size == 1:
        hit = t_query == t_src[0]
        if outside == "clamp":
            hit[:] = True
        out[hit] = values[0]
        return out
    i0 = np.clip(np.searchsorted(t_src, t_query, side="right") - 1, 0, t_src.size - 2)
    i1 = i0 + 1
    t0, t1 = t_src[i0], t_src[i1]
    span = t1 - t0
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (t_query - t0) / np.where(span > 0, span, 1.0), 0.0)
    v0, v1 = values[i0], values[i1]
    delta = v1 - v0
    for c in angle_columns:
        delta[:, c] = wrap_angle(delta[:, c])
    mixed = v0 + w[:, None] * delta
    res = np.where((w <= 0)[:, None], v0, np.where((w >= 1)[:, None], v1, mixed))
    exact0, exact1 = t_query == t0, t_query == t1
    res = np.where(exact0[:, None], v0, np.where(exact1[:, None], v1, res))
    before, after = t_query < t_src[0], t_query > t_src[-1]
    if outside == "clamp":
        res[before] = values[0]
        res[after] = values[-1]
        ok = np.ones(t_query.size, bool)
    else:
        ok = ~(before | after)
    if max_gap is not None:
        ok &= (span <= max_gap) | exact0 | exact1
    out[ok] = res[ok]
    return out


def motion_from_poses(time: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Forward speed [m/s] and turn rate [rad/s] per step from consecutive poses (x, y, yaw).

    The inverse of the motion model's exact arc (:func:`magslam_warp.recording.integrate_arc`): a
    constant-speed, constant-turn-rate arc that turns by the yaw change ``dyaw`` and ends at the
    next position has the chord as its straight-line distance, so its length is
    ``chord * (dyaw / 2) / sin(dyaw / 2)``; the speed is that length over dt, negative when the
    chord points backwards relative to the arc's mid heading ``yaw + dyaw / 2``. Integrating the
    result reproduces the poses wherever the displacement lies along that mid heading (a wheeled
    robot's odometry); the plain chord over dt would fall short on every turning step. The turn
    rate is the wrapped yaw change over dt. Step 0 and steps with dt <= 0 get zero motion.

    Returns:
        Array (steps, 2) float64: speed, turn rate.
    """
    time = np.asarray(time, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    out = np.zeros((time.size, 2))
    if time.size < 2:
        return out
    dt = np.diff(time)
    d = np.diff(poses[:, :2], axis=0)
    dyaw = wrap_angle(np.diff(poses[:, 2]))
    half = 0.5 * dyaw
    mid = poses[:-1, 2] + half
    forward = d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)
    chord = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        arc = np.where(np.abs(half) > 1e-9, half / np.sin(half), 1.0)
    length = chord * arc
    good = dt > 0
    safe = np.where(good, dt, 1.0)
    out[1:, 0] = np.where(good, np.where(forward < 0, -length, length) / safe, 0.0)
    out[1:, 1] = np.where(good, dyaw / safe, 0.0)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


GZIP_MAGIC = b"\x1f\x8b"
_LINE_END = re.compile(r"\r\n|\r|\n")
_ASCII_SPACE = re.compile(r"[ \t\n\r\x0b\x0c]+")
_ASCII_SEPARATOR = re.compile(r"[\x1c-\x1f]")
_ODD_ASCII = "\x0b\x0c\x1c\x1d\x1e\x1f"
"""Where str.splitlines breaks an ASCII text besides CR / LF (the first five) or str.split separates
it besides C's whitespace (0x1c-0x1f)."""
ASCII_WHITESPACE = " \t\n\r\x0b\x0c"
"""What C's ``isspace`` (and so CARMEN's own reader) separates fields at."""


def text_lines(text: str) -> list[str]:
    """The lines of a decoded text file, split at LF, CRLF and CR only.

    ``str.splitlines`` also splits at NEL (U+0085, which the byte 0x85 of a cp1252 ellipsis
    becomes when read as Latin-1), U+2028, form feed and the ASCII separators 0x1c-0x1e: a
    host name or comment holding one became two lines, every later line number was off by one
    and the second half was read as a message of its own.
    """
    if text.isascii() and not any(ch in text for ch in _ODD_ASCII[:5]):
        return text.splitlines()        # the same lines, faster (no trailing "" after a final line end)
    return _LINE_END.split(text)


def text_lines_and_fields(text: str):
    """``(lines, fields)``: :func:`text_lines` of ``text`` and the function that splits one of them
    as :func:`line_fields` does (``str.split`` itself where the whole text is ASCII without the
    characters it would differ at, so a large log pays for the check once, not per line)."""
    if text.isascii() and not any(ch in text for ch in _ODD_ASCII):     # `in`: a fast memchr-like search
        return text.splitlines(), str.split
    return _LINE_END.split(text), line_fields


def line_fields(line: str, most: int = -1) -> list[str]:
    """The fields of a line, separated at ASCII whitespace only, as C's ``isspace`` (``str.split``
    also separates at the ASCII separators 0x1c-0x1f, NEL, no-break space and other Unicode
    spaces, which a Latin-1 host name may hold). With ``most`` >= 0, at most ``most`` splits are
    made (``str.split``'s ``maxsplit``): the rest of the line is the last field."""
    if line.isascii() and not _ASCII_SEPARATOR.search(line):
        return line.split(None, most)
    line = line.strip(ASCII_WHITESPACE)
    return _ASCII_SPACE.split(line, max(most, 0)) if line else []


def is_gzip_name(path: str | os.PathLike) -> bool:
    """True when the file name ends in ``.gz``."""
    return Path(path).suffix.lower() == ".gz"


def inner_suffix(path: str | os.PathLike) -> str:
    """The extension that names the format: ``.log`` for ``run.log.gz``, else the last suffix."""
    p = Path(path)
    if p.suffix.lower() == ".gz":
        p = Path(p.stem)
    return p.suffix.lower()


def gunzip_head(data: bytes, size: int) -> bytes:
    """Up to ``size`` bytes inflated from the start of a gzip stream (b"" where it is corrupt)."""
    try:
        return zlib.decompressobj(wbits=16 + zlib.MAX_WBITS).decompress(data, size)
    except zlib.error:
        return b""


def read_input_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of an input file, gunzipped when it starts with the gzip magic.

    Decompression is capped by what the file declares: the gzip trailer's ISIZE (the
    uncompressed size modulo 2**32) of a single-member file. A stream that inflates past it
    (a bomb, or a concatenation of members) is an error, never an unbounded allocation. So are
    bytes after the end of the first member: another member (``cat a.gz b.gz``), whose trailer is
    the one read, so the cap would not hold, or trailing garbage; reading only the first member
    would drop the rest of the log silently.

    Raises:
        MagslamError: ``<file>: cannot read: ...`` or ``<file>: gzip ...`` for a broken stream.
    """
    name = os.fspath(path)
    with open_input(path) as fh:          # a FIFO or a folder is refused before it is opened
        try:
            data = fh.read()
        except OSError as exc:
            raise MagslamError(f"{name}: cannot read: {exc.strerror or exc}") from None
    if not data.startswith(GZIP_MAGIC):
        return data
    if len(data) < 18:
        raise MagslamError(f"{name}: gzip stream of {len(data)} bytes is truncated (expected at least 18)")
    declared = int.from_bytes(data[-4:], "little")
    inflater = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
    try:
        out = inflater.decompress(data, declared + 1)
    except zlib.error as exc:
        raise MagslamError(f"{name}: gzip stream is corrupt ({exc})") from None
    if len(out) > declared or inflater.unconsumed_tail:
        raise MagslamError(f"{name}: gzip stream inflates past the {declared} bytes its trailer declares "
                           "(a multi-member or hostile file; gunzip it first)")
    if not inflater.eof:
        raise MagslamError(f"{name}: gzip stream is truncated after {len(out)} bytes")
    if inflater.unused_data:
        end = len(data) - len(inflater.unused_data)
        what = ("another gzip member (a concatenation of .gz files): gunzip it, which joins them, and read the "
                "result" if inflater.unused_data.startswith(GZIP_MAGIC) else
                f"{len(inflater.unused_data)} bytes that are not gzip data")
        raise MagslamError(f"{name}: the gzip stream ends at byte {end}, followed by {what}")
    return out


def parse_float(token: str) -> float:
    """``float(token)`` that raises ValueError for tokens Python accepts but logs never hold."""
    if "_" in token:
        raise ValueError(token)
    return float(token)


def is_number(token: str) -> bool:
    """Whether :func:`parse_float` reads ``token``."""
    try:
        parse_float(token)
    except ValueError:
        return False
    return True
