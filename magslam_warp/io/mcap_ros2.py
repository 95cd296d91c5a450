"""MCAP files with the ROS 2 profile (CDR messages, ``ros2msg`` schemas), read and written.

Topics are found by their schema name; each choice can be overridden with a reader option:

=============  ============================================  ==========================================
option         schema                                        default choice
=============  ============================================  ==========================================
scan_topic     ``sensor_msgs/msg/LaserScan``                 ``/scan``, else the only LaserScan topic
odom_topic     ``nav_msgs/msg/Odometry`` (or                 ``/odom``, else the only Odometry topic
               ``geometry_msgs/msg/TwistStamped``)           that is not ground truth, else TwistStamped
mag_topic      ``sensor_msgs/msg/MagneticField``             the only MagneticField topic
truth_topic    ``nav_msgs/msg/Odometry`` or                  a topic whose name holds ``truth``, ``gt``,
               ``geometry_msgs/msg/PoseStamped``             ``mocap``, ``vicon`` or ``reference``
hijack_topic   ``std_msgs/msg/Header`` or ``std_msgs/msg/Empty``   ``/magslam/hijack``
=============  ============================================  ==========================================

How a :class:`Recording` is built:

* Each LaserScan is a step, at its header stamp (``sec + nanosec * 1e-9`` [s]). Steps are in stamp
  order. ``dt[0] = 0``, ``dt[i] = stamp[i] - stamp[i-1]``. Beam angles ``angle_min + k *
  angle_increment`` (a negative increment, a scan that sweeps clockwise, is read in reverse so the
  angles increase, each reading with its own angle); ``range_min`` / ``range_max`` from the first scan; ``no_return = range_max``.
  +Inf readings (REP 117 "no return") become ``no_return``, -Inf ("too close") and NaN become NaN.
* Motion: the odometry twist (linear.x, angular.z) linearly interpolated to the scan stamps
  (clamped at the ends). When every twist is zero (or with ``motion="poses"``) the odometry poses
  are interpolated to the scan stamps and differentiated between consecutive scans instead.
  A file without odometry (or whose odometry never published) is an error that asks for
  ``odom_topic=``: zero motion would silently turn the filter into a laser-only localiser.
* Magnetometer: ``magnetic_field`` [T] linearly interpolated to the scan stamps and stored in uT
  (``metadata["mag_unit"] = "uT"``); NaN outside the magnetometer's time span or where its two
  neighbouring samples are more than ``mag_max_gap`` (0.5 s) apart. Compass: not carried (NaN).
* Ground truth / reference: pose interpolated to the scan stamps (yaw on the circle, wrapped to
  [-pi, pi]); NaN outside its span. ``pose_kind`` is ``reference`` when the topic name holds
  ``reference`` (or the magslam metadata record says so), else ``ground_truth``.
* Hijack: a message on the hijack topic (Header: its stamp; Empty: its log time) flags the first
  scan at or after that time.
* A metadata record named ``magslam`` (written by :func:`write_mcap`) carries what the messages
  cannot: exact ``range_min`` / ``range_max`` / ``no_return``, explicit beam angles when they are
  not evenly spaced, ``pose_kind``, ``mag_unit`` and the recording's metadata (``meta.<key>``).

The reader streams: it walks the records once, decodes LaserScan / Odometry / MagneticField /
TwistStamped / PoseStamped with the fixed-layout decoders of :mod:`magslam_warp.ros2.cdr` (a chunk's
messages of one channel in NumPy batches when they share a layout, else one by one; other
encodings fall back to the generic ``mcap_ros2`` decoder) and keeps only numbers in blocks of
preallocated arrays, the first sized from the summary's Statistics record when that count fits in
4x the file size (so the ranges of a complete file are never copied), else growing geometrically
with the scans really read. Every declared length is checked against the bytes that are really
there before anything is allocated. A chunk is decompressed in pieces of 1 MiB, never past the
``uncompressed_size`` its record declares (the codec's own frame header is never trusted for an
allocation), and its records are parsed as each piece completes them, so a chunk costs one piece
plus its largest record; one that decompresses to more or less than declared is an error, as is a
chunk holding a record other than Schema, Channel or Message. A file that ends early (no footer: the writer never finished) is
read as far as its last complete record, with a warning naming the file; broken records raise
:class:`MagslamError` naming the record number and byte offset.

The writer puts one Odometry (``/odom``), MagneticField (``/imu/mag``, when the recording has a
magnetometer) and ground-truth Odometry (``/ground_truth``; ``/reference_pose`` for a reference)
message at every scan stamp (and the laser offset as a /tf_static base_link -> laser transform), so
reading the file back gives the same arrays. Lost on the way:
the compass, dt[0] (always 0), dt values that are not the float32 stamp differences, time below
1 ns, and yaw outside [-pi, pi]. A magnetometer whose unit is not uT is written as if it were uT
(the unit name is kept in the metadata record).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import struct
import warnings
import zlib
from array import array
from dataclasses import dataclass, field

import numpy as np
from mcap.records import Schema
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError, where
from magslam_warp.io._common import (FLOAT32_MAX, angles_are_linspace, checked, format_float32, format_float64,
                                     interpolate, make_recording, motion_from_poses, open_input, parse_float)
from magslam_warp.ros2 import cdr
from magslam_warp.ros2.magnetic import FIELD_RANGE_UT, tesla_per_unit, unit_it_looks_like, unit_per_tesla
from magslam_warp.ros2.msgdefs import full_definition
from magslam_warp.recording import Recording, wrap_angle

MAGIC = b"\x89MCAP0\r\n"
LASERSCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
MAGNETIC = "sensor_msgs/msg/MagneticField"
TWIST = "geometry_msgs/msg/TwistStamped"
POSE = "geometry_msgs/msg/PoseStamped"
HEADER = "std_msgs/msg/Header"
EMPTY = "std_msgs/msg/Empty"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
STATIC_TF_TOPIC = "/tf_static"
BASE_FRAMES = ("base_link", "base_footprint")
"""The robot's body frames (REP 105) that a laser's mount is looked up against in /tf_static."""
MAX_STATIC_FRAMES = 4096  # most child frames kept from /tf_static (robots have tens)
MAX_BEAM_COUNTS = 16  # most beam counts kept apart on one scan topic (a varying driver gives a few)
LEVEL_TOLERANCE_DEG = 5.0
"""A laser tilted more than this from level is reported: its ranges overstate the floor distance."""
MAX_TILT_DEG = 45.0
"""A laser tilted more than this scans a plane nearer vertical than level (a wall or 3-D scanner):
refused, not read as level (slam_gmapping refuses any mount whose z axis is off by 0.001)."""
HIJACK_TOPIC = "/magslam/hijack"
BLOCK_ROWS = 8192
BATCH_MESSAGES = 512  # most messages per NumPy batch decode ...
BATCH_BYTES = 1 << 22  # ... and most message bytes per batch (its copy of the messages)
BLOCK_BYTES = 1 << 24  # most bytes of one block of scan rows that is not announced by the file
MAX_CHUNK_BYTES = 1 << 31
DECOMPRESS_PIECE = 1 << 20  # chunks are decompressed in pieces of this many bytes
ZSTD_MAX_WINDOW = 1 << 27  # zstd's own default limit; a smaller chunk gets a smaller window
_TRUTH_NAME = re.compile(r"truth|(^|[/_])gt($|[/_])|mocap|vicon|reference", re.I)
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_METADATA = 0x0C
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


def _short_schema(name: str) -> str:
    """``sensor_msgs/LaserScan`` and ``sensor_msgs/msg/LaserScan`` -> ``sensor_msgs/msg/LaserScan``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


# --- container parsing -----------------------------------------------------------------------
class _Corrupt(Exception):
    """A malformed record; the reader turns it into a MagslamError with the place."""


class _Cursor:
    """Reads MCAP primitive fields from a bytes-like buffer, checking every length."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf, pos: int = 0, end: int | None = None):
        self.buf, self.pos, self.end = buf, pos, len(buf) if end is None else end

    def take(self, n: int):
        if n < 0 or self.pos + n > self.end:
            raise _Corrupt(f"field of {n} bytes runs past the end of its record")
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        raw = self.take(self.u32())
        try:
            return bytes(raw).decode("utf-8")
        except UnicodeDecodeError:
            raise _Corrupt("string is not UTF-8") from None

    def bytes_(self):
        return self.take(self.u32())

    def string_map(self) -> dict[str, str]:
        size = self.u32()
        inner = _Cursor(self.take(size))
        out = {}
        while inner.pos < inner.end:
            key = inner.string()
            out[key] = inner.string()
        return out


@dataclass
class _Channel:
    topic: str
    schema: str
    encoding: str
    schema_data: bytes
    schema_encoding: str


@dataclass
class _Scans:
    """LaserScan rows kept in preallocated blocks, plus per-scan stamps.

    The first block holds ``first_rows`` rows when the file's Statistics record announces that
    many scans (the caller accepts an announcement only within a fixed factor of the file size),
    so that a complete file fills exactly one block and :meth:`ranges` returns it without a copy.
    Otherwise blocks grow geometrically with the rows really read, each at most BLOCK_ROWS rows and
    BLOCK_BYTES bytes: what is allocated stays within twice the rows decoded plus one block.
    """
    beams: int
    fields: tuple
    first_rows: int = 0
    place: str = ""  # where the first scan is: "run.mcap: record 7 at byte 1024"
    blocks: list = field(default_factory=list)
    fill: int = 0
    allocated: int = 0
    stamps: array = field(default_factory=lambda: array("d"))
    log_times: array = field(default_factory=lambda: array("Q"))  # ns, when the recorder received each
    frame_id: str | None = None  # the first scan's header.frame_id (None: not decoded by the fast decoder)
    other_frames: int = 0  # scans whose header.frame_id is not the first's (two lasers on one topic)
    other_frame: str | None = None  # the first such frame_id

    def see_frame(self, frame: str | None, scans: int = 1) -> None:
        """Count ``scans`` scans of header.frame_id ``frame`` against the first scan's (a leading
        slash, ROS 1's, aside)."""
        if (frame or "").lstrip("/") != (self.frame_id or "").lstrip("/"):
            self.other_frames += scans
            if self.other_frame is None:
                self.other_frame = frame

    def _room(self) -> None:
        if not self.blocks or self.fill == self.blocks[-1].shape[0]:
            if not self.blocks and self.first_rows > 0:
                rows = self.first_rows
            else:
                cap = max(1, min(BLOCK_ROWS, BLOCK_BYTES // (4 * self.beams)))
                rows = max(1, min(cap, self.allocated))
            self.blocks.append(np.empty((rows, self.beams), np.float32))
            self.allocated += rows
            self.fill = 0

    def row(self) -> np.ndarray:
        self._room()
        out = self.blocks[-1][self.fill]
        self.fill += 1
        return out

    def extend(self, ranges: np.ndarray, stamps: np.ndarray, log_times) -> None:
        at = 0
        while at < ranges.shape[0]:
            self._room()
            block = self.blocks[-1]
            take = min(block.shape[0] - self.fill, ranges.shape[0] - at)
            block[self.fill:self.fill + take] = ranges[at:at + take]
            self.fill += take
            at += take
        self.stamps.frombytes(np.ascontiguousarray(stamps, dtype=np.float64).tobytes())
        self.log_times.extend(log_times)

    def count(self) -> int:
        return len(self.stamps)

    def ranges(self) -> np.ndarray:
        n = self.count()
        if len(self.blocks) == 1:
            block = self.blocks.pop()
            return block if block.shape[0] == n else block[:n].copy()
        out = np.empty((n, self.beams), np.float32)
        at = 0
        while self.blocks:
            block = self.blocks.pop(0)
            take = min(block.shape[0], n - at)
            out[at:at + take] = block[:take]
            at += take
        return out


class _Series:
    """Numbers of one non-scan topic: stamp + k values per message."""

    def __init__(self, width: int):
        self.width = width
        self.values = array("d")

    def add(self, row) -> None:
        self.values.extend(row)

    def add_table(self, table: np.ndarray) -> None:
        self.values.frombytes(np.ascontiguousarray(table, dtype=np.float64).tobytes())

    def table(self) -> np.ndarray:
        return np.frombuffer(self.values, dtype=np.float64).reshape(-1, self.width + 1)


def _announced_counts(fh, size: int) -> dict[int, int]:
    """Messages per channel id from the Statistics record of the summary section, or {}.

    Only a hint for preallocation: any inconsistency gives {} and the reader grows blocks instead.
    """
    footer = 9 + 20 + len(MAGIC)
    if size < 8 + footer:
        return {}
    fh.seek(size - footer)
    tail = fh.read(footer)
    if len(tail) != footer or tail[-8:] != MAGIC or tail[0] != _OP_FOOTER or _U64.unpack_from(tail, 1)[0] != 20:
        return {}
    start = _U64.unpack_from(tail, 9)[0]
    if not 8 <= start < size - footer:
        return {}
    fh.seek(start)
    data = fh.read(size - footer - start)
    pos, counts = 0, {}
    try:
        while pos + 9 <= len(data):
            opcode, length = _REC.unpack_from(data, pos)
            body = data[pos + 9:pos + 9 + length]
            if len(body) != length:
                return {}
            if opcode == 0x0B:
                c = _Cursor(body, 8 + 2 + 4 * 4 + 8 + 8)
                entries = _Cursor(c.take(c.u32()))
                while entries.pos < entries.end:
                    cid = entries.u16()
                    counts[cid] = entries.u64()
                return counts
            pos += 9 + length
    except _Corrupt:
        return {}
    return {}


def _negative(ranges: np.ndarray) -> np.ndarray:
    """Finite negative readings (NaN and -Inf are dropouts under REP 117, not errors)."""
    return (ranges < 0) & ~np.isneginf(ranges)


def _decoder_for(schema: str):
    return {LASERSCAN: cdr.decode_laserscan, ODOMETRY: cdr.decode_odometry, MAGNETIC: cdr.decode_magnetic_field,
            TWIST: cdr.decode_twist_stamped, POSE: cdr.decode_pose_stamped, HEADER: cdr.decode_header}.get(schema)


def _generic_fields(schema: str, msg) -> tuple:
    """The same tuple as the fast decoders, from an ``mcap_ros2`` decoded object.

    The object has whatever fields the file's own schema declares under that name: one without
    the message's fields, or with text or messages where numbers belong, is a ValueError naming
    the schema (never an AttributeError or TypeError out of the reader).
    """
    try:
        return _fields_of(schema, msg)
    except (AttributeError, TypeError, ValueError) as exc:
        raise ValueError(f"the {schema} schema of this file does not give that message's fields as "
                         f"numbers ({exc})") from None


def _fields_of(schema: str, msg) -> tuple:
    def stamp(h):
        return float(h.stamp.sec) + float(h.stamp.nanosec) * 1e-9

    def numbers(*values):
        return tuple(float(v) for v in values)
    if schema == LASERSCAN:
        ranges = np.asarray(msg.ranges, dtype=np.float32)
        if ranges.ndim != 1:
            raise ValueError(f"ranges of shape {ranges.shape}")
        return (stamp(msg.header), numbers(msg.angle_min, msg.angle_max, msg.angle_increment, msg.time_increment,
                                           msg.scan_time, msg.range_min, msg.range_max), ranges)
    if schema == ODOMETRY:
        p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
        return (stamp(msg.header), *numbers(p.x, p.y, q.x, q.y, q.z, q.w, t.linear.x, t.angular.z))
    if schema == MAGNETIC:
        m = msg.magnetic_field
        return (stamp(msg.header), *numbers(m.x, m.y, m.z))
    if schema == TWIST:
        return (stamp(msg.header), *numbers(msg.twist.linear.x, msg.twist.angular.z))
    if schema == POSE:
        p, q = msg.pose.position, msg.pose.orientation
        return (stamp(msg.header), *numbers(p.x, p.y, q.x, q.y, q.z, q.w))
    if schema == HEADER:
        return (stamp(msg),)
    raise KeyError(schema)


def _pieces(compression: str, records, size: int):
    """The records of a chunk, decompressed in pieces of at most DECOMPRESS_PIECE bytes.

    The codecs' own frame headers (content size, zstd window) are never trusted for an allocation:
    output stops one byte past the ``size`` the chunk record declares (itself capped at
    MAX_CHUNK_BYTES), so the caller sees that a chunk decompresses to more than declared without
    ever holding more than one piece of it.
    """
    if compression == "":
        yield records
        return
    if compression == "zstd":
        import zstandard
        # a window larger than the chunk is never needed; 8 MiB covers writers that stream-compress
        window = min(ZSTD_MAX_WINDOW, max(1 << 23, 1 << max(size - 1, 1).bit_length()))
        try:
            reader = zstandard.ZstdDecompressor(max_window_size=window).stream_reader(
                bytes(records), read_across_frames=True)
            read = reader.read
            total = 0
            while total <= size:
                piece = read(min(DECOMPRESS_PIECE, size + 1 - total))
                if not piece:
                    return
                total += len(piece)
                yield piece
        except zstandard.ZstdError as exc:
            raise _Corrupt(f"zstd chunk does not decompress: {exc}") from None
        return
    if compression == "lz4":
        import lz4.frame
        dec = lz4.frame.LZ4FrameDecompressor()
        data, total = bytes(records), 0
        try:
            while total <= size and not dec.eof:
                piece = dec.decompress(data, max_length=min(DECOMPRESS_PIECE, size + 1 - total))
                data = b""  # unconsumed input stays inside the decompressor
                if not piece:
                    return
                total += len(piece)
                yield piece
        except RuntimeError as exc:
            raise _Corrupt(f"lz4 chunk does not decompress: {exc}") from None
        return
    raise _Corrupt(f"unsupported chunk compression {compression!r} (expected zstd, lz4 or none)")


class _McapIngest:
    """One streaming pass over an MCAP file."""

    WANTED = (LASERSCAN, ODOMETRY, MAGNETIC, TWIST, POSE, HEADER, EMPTY, TFMESSAGE)

    def __init__(self, path, fh, size: int, scan_topic: str | None):
        self.path, self.fh, self.size = path, fh, size
        self.scan_topic = scan_topic
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, _Channel] = {}
        self.handlers: dict[int, object] = {}
        self.scans: dict[int, _Scans] = {}
        self.odd_scans: dict[int, dict[int, _Scans]] = {}  # scans of another beam count than the first, by count
        self.series: dict[int, _Series] = {}
        self.metadata: dict[str, str] = {}
        self.record = 0
        self.offset = 0
        self.inner = None
        self.finished = False
        self.truncated_at: int | None = None
        self.magic_cut_at: tuple[int, int] | None = None  # (byte, magic bytes present) when the file ends in it
        self.generic = None
        self.batched: dict[int, object] = {}
        self.message_counts: dict[int, int] = {}
        self.static_tf: dict[str, tuple[str, tuple, tuple]] = {}  # child frame -> (parent, translation, rotation)

    def _place(self) -> str:
        return where(self.path, record=self.record, offset=self.offset)

    def fail(self, msg: str) -> MagslamError:
        place = where(self.path, record=self.record, offset=self.offset)
        if self.inner is not None:
            place += f" (chunk record {self.inner[0]} at chunk byte {self.inner[1]})"
        return MagslamError(f"{place}: {msg}")

    # top level ---------------------------------------------------------------------------
    def run(self) -> None:
        fh = self.fh
        if fh.read(8) != MAGIC:
            raise MagslamError(f"{os.fspath(self.path)}: not an MCAP file (bad magic at byte 0)")
        self.message_counts = _announced_counts(fh, self.size)
        fh.seek(8)
        pos = 8
        while True:
            head = fh.read(9)
            self.record += 1
            self.offset = pos
            if len(head) < 9:
                self.truncated_at = pos
                return
            opcode, length = _REC.unpack(head)
            if length > self.size - pos - 9:
                self.truncated_at = pos
                return
            body = fh.read(length)
            if len(body) < length:
                self.truncated_at = pos
                return
            pos += 9 + length
            try:
                if opcode == _OP_FOOTER:
                    self.finished = True
                    self._closing_magic(pos)
                    return
                if opcode == _OP_CHUNK:
                    self._chunk(body)
                elif opcode == _OP_METADATA:
                    c = _Cursor(body)
                    name = c.string()
                    values = c.string_map()
                    if name == "magslam":
                        self.metadata.update(values)
                elif opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                    self._record(opcode, memoryview(body), 0, length)
                elif opcode == 0 or opcode > 0x0F and opcode < 0x80:
                    raise _Corrupt(f"unknown record opcode 0x{opcode:02x} (not an MCAP record)")
            except _Corrupt as exc:
                raise self.fail(str(exc)) from None
            except (ValueError, struct.error) as exc:
                raise self.fail(f"undecodable message: {exc}") from None

    def _closing_magic(self, pos: int) -> None:
        """Check the 8 magic bytes after the footer; a cut-off magic is a truncated tail (``magic_cut_at``)."""
        tail = self.fh.read(len(MAGIC))
        if tail == MAGIC:
            return
        if MAGIC.startswith(tail):
            self.magic_cut_at = (pos, len(tail))
            return
        self.record += 1
        self.offset = pos
        raise _Corrupt(f"bad closing magic {bytes(tail[:8])!r} after the footer (expected {MAGIC!r})")

    def _chunk(self, body: bytes) -> None:
        """Decompress a chunk piece by piece and parse its records as they complete.

        Memory is one piece plus the record being completed, never the whole chunk: a chunk of
        zeros fails at its first record header, whatever size it declares. When the chunk has a CRC
        and its records do not parse, the CRC is checked over the rest first: a mismatch is the cause.
        """
        c = _Cursor(body)
        c.u64(), c.u64()  # message start / end time
        size = c.u64()
        crc = c.u32()
        compression = c.string()
        records = c.take(c.u64())
        if size > MAX_CHUNK_BYTES:
            raise _Corrupt(f"chunk declares {size} uncompressed bytes (limit {MAX_CHUNK_BYTES})")
        pieces = _pieces(compression, records, size)
        state = {"total": 0, "crc": 0}

        def take():
            for piece in pieces:
                state["total"] += len(piece)
                if state["total"] > size:
                    raise _Corrupt(f"chunk decompresses to more than the {size} bytes its record declares")
                if crc:
                    state["crc"] = zlib.crc32(piece, state["crc"])
                yield piece
        parts, have, need, base, k = [], 0, 9, 0, 0
        try:
            for piece in take():
                parts.append(piece)
                have += len(piece)
                if have < need and state["total"] < size:
                    continue
                buf = parts[0] if len(parts) == 1 else b"".join(parts)
                used, need, k = self._chunk_records(buf, base, size - base, k, final=state["total"] == size)
                base += used
                rest = bytes(memoryview(buf)[used:]) if used < len(buf) else b""
                del buf
                parts, have = ([rest], len(rest)) if rest else ([], 0)
            if state["total"] != size:
                raise _Corrupt(f"chunk decompresses to {state['total']} bytes, not the {size} bytes its record "
                               f"declares")
        except _Corrupt:
            if crc and state["total"] <= size:
                inner = self.inner
                try:
                    for _ in take():
                        pass
                except _Corrupt:
                    pass
                if state["total"] == size and state["crc"] != crc:
                    self.inner = None
                    raise _Corrupt("chunk CRC mismatch (corrupt data)") from None
                self.inner = inner
            raise
        if crc and state["crc"] != crc:
            raise _Corrupt("chunk CRC mismatch (corrupt data)")
        self.inner = None

    def _chunk_records(self, buf, base: int, limit: int, k: int, *, final: bool) -> tuple[int, int, int]:
        """Parse the complete records at the start of ``buf`` (chunk byte ``base`` on; ``limit`` bytes
        of the chunk are left from there). Returns (bytes used, bytes the next record needs, records seen)."""
        view = memoryview(buf)
        pos, end = 0, len(buf)
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        handlers, batched = self.handlers, self.batched
        pending: dict[int, tuple[list, list, list, list]] = {}  # channel -> starts, stops, log times, (k, pos)
        need = 9
        while pos < end:
            if pos + 9 > end:
                if final:
                    self.inner = (k + 1, base + pos)
                    raise _Corrupt("chunk ends inside a record header")
                break
            opcode, length = unpack_rec(view, pos)
            if opcode not in (_OP_MESSAGE, _OP_SCHEMA, _OP_CHANNEL) and opcode < 0x80:
                # a chunk holds only Schema, Channel and Message records (0x80 and up: private)
                self.inner = (k + 1, base + pos)
                raise _Corrupt(f"record opcode 0x{opcode:02x} inside a chunk (expected Schema, Channel or Message)")
            if pos + 9 + length > limit:
                self.inner = (k + 1, base + pos)
                raise _Corrupt(f"record of {length} bytes runs past the end of its chunk")
            start, stop = pos + 9, pos + 9 + length
            if stop > end:
                need = 9 + length
                break
            k += 1
            if opcode == _OP_MESSAGE:
                if length < 22:
                    self.inner = (k, base + pos)
                    raise _Corrupt("message record shorter than its fixed fields")
                channel_id, _seq, log_time, _pub = unpack_msg(view, start)
                if channel_id in batched:
                    lists = pending.get(channel_id)
                    if lists is None:
                        lists = pending[channel_id] = ([], [], [], [])
                    lists[0].append(start + 22)
                    lists[1].append(stop)
                    lists[2].append(log_time)
                    lists[3].append((k, base + pos))
                elif channel_id in handlers:
                    self._one(channel_id, view, start + 22, stop, log_time, k, base + pos)
                elif channel_id not in self.channels:
                    self.inner = (k, base + pos)
                    raise _Corrupt(f"message on channel {channel_id}, which no Channel record defines")
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
                try:
                    self._record(opcode, view, start, stop)
                except _Corrupt:
                    self.inner = (k, base + pos)
                    raise
            pos = stop  # private records (0x80 and up) are skipped
        if pending:
            raw = np.frombuffer(buf, dtype=np.uint8)
            for channel_id, (starts, stops, log_times, places) in pending.items():
                per_batch = max(1, min(BATCH_MESSAGES, BATCH_BYTES // max(1, stops[0] - starts[0])))
                for at in range(0, len(starts), per_batch):
                    part = slice(at, at + per_batch)
                    if not self._batch(channel_id, raw, starts[part], stops[part], log_times[part]):
                        for a, b, t, (kk, pp) in zip(starts[part], stops[part], log_times[part], places[part]):
                            self._one(channel_id, view, a, b, t, kk, pp)
        return pos, need, k

    def _one(self, channel_id: int, view, start: int, stop: int, log_time: int, k: int, pos: int) -> None:
        """Decode one message of a chunk; errors name the chunk record."""
        try:
            self.handlers[channel_id](view[start:stop], log_time)
        except _Corrupt:
            self.inner = (k, pos)
            raise
        except (ValueError, struct.error) as exc:
            self.inner = (k, pos)
            raise _Corrupt(f"undecodable message on {self.channels[channel_id].topic}: {exc}") from None

    def _batch(self, channel_id: int, raw: np.ndarray, starts: list, stops: list, log_times: list) -> bool:
        """Decode messages of one channel with one NumPy view per field; False: not uniform, do one by one."""
        length = stops[0] - starts[0]
        if any(b - a != length for a, b in zip(starts, stops)):
            return False
        rows = np.empty((len(starts), length), np.uint8)  # one copy of the messages, no index array
        for i, a in enumerate(starts):
            rows[i] = raw[a:a + length]
        return self.batched[channel_id](rows, log_times)

    def _record(self, opcode: int, buf, start: int, stop: int) -> None:
        c = _Cursor(buf, start, stop)
        if opcode == _OP_SCHEMA:
            sid = c.u16()
            name, encoding, data = c.string(), c.string(), bytes(c.bytes_())
            self.schemas[sid] = (name, encoding, data)
        elif opcode == _OP_CHANNEL:
            cid, sid = c.u16(), c.u16()
            topic, encoding = c.string(), c.string()
            c.string_map()
            if cid in self.channels:
                return
            if sid != 0 and sid not in self.schemas:
                raise _Corrupt(f"channel {topic!r} refers to schema {sid}, which no Schema record defines")
            name, sch_enc, data = self.schemas.get(sid, ("", "", b""))
            channel = _Channel(topic, _short_schema(name), encoding, data, sch_enc)
            self.channels[cid] = channel
            self._attach(cid, channel)
        else:
            if stop - start < 22:
                raise _Corrupt("message record shorter than its fixed fields")
            cid, _, log_time, _ = _MSG.unpack_from(buf, start)
            handler = self.handlers.get(cid)
            if handler is not None:
                handler(buf[start + 22:stop], log_time)
            elif cid not in self.channels:
                raise _Corrupt(f"message on channel {cid}, which no Channel record defines")

    # per-channel handlers --------------------------------------------------------------------
    def _attach(self, cid: int, ch: _Channel) -> None:
        if ch.schema not in self.WANTED or ch.encoding != "cdr":
            return
        if ch.schema == LASERSCAN and self.scan_topic is not None and ch.topic != self.scan_topic:
            return
        if ch.schema == TFMESSAGE:
            if ch.topic == STATIC_TF_TOPIC:          # the laser's mount; /tf itself is never decoded
                self.handlers[cid] = self._static_tf
                self.batched[cid] = lambda rows, log_times: False   # a few latched messages: one by one
            return
        fast = _decoder_for(ch.schema)
        schema = ch.schema

        def decode(data):
            out = fast(data) if fast is not None else None
            if out is None:
                out = _generic_fields(schema, self._generic_decoder(cid, ch)(bytes(data)))
            return out

        if schema == LASERSCAN:
            self.handlers[cid] = self._scan_handler(cid, ch, decode)
            self.batched[cid] = self._scan_batch(cid)
        elif schema == EMPTY:
            series = self.series[cid] = _Series(0)
            self.handlers[cid] = lambda data, log_time: series.add((log_time * 1e-9,))

            def empty_batch(rows, log_times):
                series.add_table(np.array(log_times, dtype=np.uint64).astype(np.float64)[:, None] * 1e-9)
                return True
            self.batched[cid] = empty_batch
        else:
            width = {ODOMETRY: 8, MAGNETIC: 3, TWIST: 2, POSE: 6, HEADER: 0}[schema]
            series = self.series[cid] = _Series(width)
            self.handlers[cid] = lambda data, log_time: series.add(decode(data))
            batch = {ODOMETRY: cdr.batch_odometry, MAGNETIC: cdr.batch_magnetic_field, TWIST: cdr.batch_twist_stamped,
                     POSE: cdr.batch_pose_stamped, HEADER: cdr.batch_header}[schema]

            def series_batch(rows, log_times):
                table = batch(rows)
                if table is None:
                    return False
                series.add_table(table)
                return True
            self.batched[cid] = series_batch

    def _static_tf(self, data, log_time) -> None:
        transforms = cdr.decode_tf_message(data)
        for parent, child, translation, rotation in transforms or ():
            child = child.lstrip("/")
            if child in self.static_tf or len(self.static_tf) < MAX_STATIC_FRAMES:
                self.static_tf[child] = (parent.lstrip("/"), translation, rotation)

    def _first_rows(self, cid: int, beams: int) -> int:
        """Rows of the first block of a scan channel: the announced count when its rows fit in 4x the
        file size (or in BLOCK_BYTES), else 0 (blocks grow with the scans read)."""
        announced = self.message_counts.get(cid, 0)
        return announced if 0 < announced * 4 * beams <= max(4 * self.size, BLOCK_BYTES) else 0

    def _scan_batch(self, cid: int):
        def handle(rows, log_times) -> bool:
            out = cdr.batch_laserscan(rows)
            if out is None:
                return False
            stamps, fields, ranges = out
            if _negative(ranges).any():
                return False  # the one-by-one handler names the message
            first = rows[0].tobytes()
            end = 16 + int.from_bytes(first[12:16], "little")       # the frame_id's length and text
            if not np.array_equal(rows[:, 12:end], np.broadcast_to(rows[0, 12:end], rows[:, 12:end].shape)):
                return False  # frames differ within the batch: the one-by-one handler counts them
            scans = self.scans.get(cid)
            if scans is None:
                if ranges.shape[1] < 2:
                    return False  # the one-by-one decoder reports it
                scans = self.scans[cid] = _Scans(ranges.shape[1], tuple(float(v) for v in fields[0]),
                                                 self._first_rows(cid, ranges.shape[1]), self._place(),
                                                 frame_id=cdr.header_frame_id(first))
            elif ranges.shape[1] != scans.beams:
                return False
            scans.see_frame(cdr.header_frame_id(first), rows.shape[0])
            scans.extend(ranges, stamps, log_times)
            return True
        return handle

    def _scan_handler(self, cid: int, ch: _Channel, decode):
        def handle(data, log_time):
            stamp, fields, ranges = decode(data)
            scans = self.scans.get(cid)
            if scans is None:
                if ranges.size < 2:
                    raise ValueError(f"LaserScan on {ch.topic} has {ranges.size} ranges, expected at least 2")
                scans = self.scans[cid] = _Scans(ranges.size, fields, self._first_rows(cid, ranges.size), self._place(),
                                                 frame_id=cdr.header_frame_id(data))
            elif ranges.size != scans.beams:
                scans = self._odd_scans(cid, ch.topic, ranges.size, fields, data)
                if scans.count():
                    scans.see_frame(cdr.header_frame_id(data))
            else:
                scans.see_frame(cdr.header_frame_id(data))
            bad = np.flatnonzero(_negative(ranges))
            if bad.size:
                raise _Corrupt(f"LaserScan on {ch.topic} (scan {scans.count()} in file order, stamp {stamp:.9f} s): "
                               f"range {float(ranges[bad[0]])!r} at beam {int(bad[0])} is negative ({bad.size} such); "
                               f"ranges must be >= 0 (NaN is a dropout, +Inf no return, -Inf too close)")
            scans.row()[:] = ranges
            scans.stamps.append(stamp)
            scans.log_times.append(log_time)
        return handle

    def _odd_scans(self, cid: int, topic: str, beams: int, fields, data) -> _Scans:
        """The block of ``cid``'s scans of ``beams`` beams, another count than its first scan's (a
        driver that varies its count; the most common count wins in :func:`_majority`)."""
        if beams < 2:
            raise ValueError(f"LaserScan on {topic} has {beams} ranges, expected at least 2")
        odd = self.odd_scans.setdefault(cid, {})
        if beams not in odd:
            if len(odd) >= MAX_BEAM_COUNTS:
                raise ValueError(f"LaserScan on {topic} has scans of more than {MAX_BEAM_COUNTS + 1} beam counts")
            odd[beams] = _Scans(beams, tuple(float(v) for v in fields), 0, self._place(),
                                frame_id=cdr.header_frame_id(data))
        return odd[beams]

    def _generic_decoder(self, cid: int, ch: _Channel):
        if self.generic is None:
            self.generic = {}
        dec = self.generic.get(cid)
        if dec is None:
            try:
                # the vendored rosidl parser prints its own "Error processing ..." line: ours names the place
                with contextlib.redirect_stderr(io.StringIO()):
                    dec = DecoderFactory().decoder_for("cdr", Schema(id=cid, name=ch.schema,
                                                                     encoding=ch.schema_encoding, data=ch.schema_data))
            except Exception as exc:  # the vendored IDL parser raises many types
                raise ValueError(f"cannot parse the {ch.schema} schema: {exc}") from None
            if dec is None:
                raise ValueError(f"no decoder for {ch.schema} ({ch.schema_encoding})")
            self.generic[cid] = dec

        def safe(data):
            try:
                return dec(data)
            except Exception as exc:  # the generic decoder raises assorted errors on bad bytes
                raise ValueError(str(exc)) from None
        return safe


def _choose(path, kind: str, candidates: dict[int, str], override: str | None, preferred: tuple[str, ...],
            required: bool = False) -> int | None:
    """Channel id for one role: the override, else a preferred name, else the only candidate."""
    if override is not None:
        for cid, topic in candidates.items():
            if topic == override:
                return cid
        raise MagslamError(f"{os.fspath(path)}: no {kind} topic {override!r} (found: "
                           f"{', '.join(sorted(set(candidates.values()))) or 'none'})")
    for name in preferred:
        for cid, topic in candidates.items():
            if topic == name:
                return cid
    if len(set(candidates.values())) == 1:
        return next(iter(candidates))
    if len(candidates) > 1:
        raise MagslamError(f"{os.fspath(path)}: several {kind} topics ({', '.join(sorted(candidates.values()))}); "
                           f"name one with {kind}_topic=")
    if required:
        raise MagslamError(f"{os.fspath(path)}: no {kind} topic (expected a {LASERSCAN} channel)")
    return None


def read_mcap(path: str | os.PathLike, *, scan_topic: str | None = None, odom_topic: str | None = None,
              mag_topic: str | None = None, truth_topic: str | None = None, hijack_topic: str | None = None,
              motion: str = "auto", mag_max_gap: float = 0.5) -> Recording:
    """Read a ROS 2 MCAP recording (see the module docstring for what becomes what).

    Args:
        path: The ``.mcap`` file.
        scan_topic, odom_topic, mag_topic, truth_topic, hijack_topic: Topic overrides.
        motion: ``"auto"`` (twist, else differentiated poses), ``"twist"`` or ``"poses"``.
        mag_max_gap: Largest gap [s] between magnetometer samples that is interpolated across.

    Raises:
        MagslamError: Bad magic, corrupt records (with record number and byte offset), missing or
            ambiguous topics.
    """
    if motion not in ("auto", "twist", "poses"):
        raise MagslamError(f"{os.fspath(path)}: motion must be 'auto', 'twist' or 'poses', got {motion!r}")
    if isinstance(mag_max_gap, bool) or not isinstance(mag_max_gap, (int, float)) or not 0 <= mag_max_gap < math.inf:
        raise MagslamError(f"{os.fspath(path)}: mag_max_gap must be a finite number >= 0 [s], got {mag_max_gap!r}")
    fh = open_input(path)
    with fh:
        size = os.fstat(fh.fileno()).st_size
        ingest = _McapIngest(path, fh, size, scan_topic)
        ingest.run()
    scans_of = {cid: ingest.channels[cid].topic for cid in ingest.scans}
    if not ingest.finished and not scans_of:
        raise MagslamError(f"{os.fspath(path)}: MCAP ends at byte {ingest.truncated_at} without a footer (the "
                           f"writer did not finish), before any complete LaserScan message")
    if not ingest.finished:
        warnings.warn(f"{os.fspath(path)}: MCAP ends at byte {ingest.truncated_at} without a footer (the writer "
                      f"did not finish); read the {sum(s.count() for s in ingest.scans.values())} scans before it",
                      stacklevel=2)
    if ingest.magic_cut_at is not None:
        at, have = ingest.magic_cut_at
        warnings.warn(f"{os.fspath(path)}: MCAP ends at byte {size} inside its closing magic ({have} of 8 bytes "
                      f"from byte {at}: the file was cut after its footer); read every record before it",
                      stacklevel=2)
    if not scans_of:
        found = sorted({c.topic for c in ingest.channels.values() if c.schema == LASERSCAN})
        if scan_topic is not None and found:
            raise MagslamError(f"{os.fspath(path)}: no scan topic {scan_topic!r} (found: {', '.join(found)})")
        other = sorted({f"{c.topic} ({c.encoding or 'no'} encoding)" for c in ingest.channels.values()
                        if c.schema == LASERSCAN and c.encoding != "cdr"})
        if other:   # a ROS 1 bag converted to MCAP ('ros1'), Foxglove's 'json' or 'protobuf'
            raise MagslamError(f"{os.fspath(path)}: LaserScan on {', '.join(other)}; only ROS 2 messages ('cdr') "
                               "are read (a ROS 1 bag converts with rosbags-convert)")
        raise MagslamError(f"{os.fspath(path)}: no LaserScan messages (expected a {LASERSCAN} channel with data)")
    scan_cid = _choose(path, "scan", scans_of, scan_topic, ("/scan",), required=True)
    return _assemble(path, ingest, scan_cid, odom_topic, mag_topic, truth_topic, hijack_topic, motion, mag_max_gap)


def _assemble(path, ingest: _McapIngest, scan_cid: int, odom_topic, mag_topic, truth_topic, hijack_topic,
              motion: str, mag_max_gap: float) -> Recording:
    meta = ingest.metadata
    scans = _majority(path, ingest.channels[scan_cid].topic, ingest.scans.pop(scan_cid),
                      ingest.odd_scans.pop(scan_cid, {}))
    if scans.other_frames:
        # two lasers on one topic (or a driver renamed midway): interleaved, they were read as one
        # laser at the first scan's mount
        raise MagslamError(f"{os.fspath(path)}: LaserScan on {ingest.channels[scan_cid].topic}: {scans.other_frames} of "
                           f"{scans.count()} scans have another header.frame_id than the first's {scans.frame_id!r} "
                           f"({scans.other_frame!r}): two lasers on one topic? Only one laser's scans are read")
    time, keep = _scan_times(path, ingest.channels[scan_cid].topic, scans)
    ranges = scans.ranges()
    del scans.blocks
    if keep is not None:
        ranges = ranges[keep]
    if np.any(np.diff(time) < 0):
        order = np.argsort(time, kind="stable")
        time, ranges = time[order], ranges[order]
    angle_min, _angle_max, increment, _ti, _st, range_min, range_max = (float(v) for v in scans.fields)

    def meta_float(key: str, default: float) -> float:
        if key not in meta:
            return default
        try:
            return parse_float(meta[key])
        except ValueError:
            raise MagslamError(f"{os.fspath(path)}: metadata record magslam: {key} must be a number, "
                               f"got {meta[key][:40]!r}") from None

    first = f"{scans.place}: LaserScan on {ingest.channels[scan_cid].topic} (its first scan)"
    range_min = meta_float("range_min", range_min)
    range_max = meta_float("range_max", range_max)
    no_return = meta_float("no_return", range_max)
    by = (f"{os.fspath(path)}: metadata record magslam" if "range_min" in meta or "range_max" in meta else first)
    if not (math.isfinite(range_min) and math.isfinite(range_max) and 0 <= range_min < range_max):
        raise MagslamError(f"{by}: need 0 <= range_min < range_max [m], got {range_min!r}, {range_max!r}")
    if not (math.isfinite(no_return) and no_return >= range_max):
        raise MagslamError(f"{os.fspath(path)}: metadata record magslam: no_return ({no_return!r}) must be >= "
                           f"range_max ({range_max!r})")
    ranges[np.isposinf(ranges)] = np.float32(no_return)  # REP 117: +Inf = no return
    ranges[np.isneginf(ranges)] = np.nan  # -Inf = too close: treated as a dropout
    if "beam_angles" in meta:
        try:
            angles = np.array([parse_float(t) for t in meta["beam_angles"].split()], np.float32)
        except ValueError:
            raise MagslamError(f"{os.fspath(path)}: metadata record magslam: beam_angles must be numbers") from None
        if angles.size != ranges.shape[1]:
            raise MagslamError(f"{os.fspath(path)}: metadata record magslam: {angles.size} beam angles for "
                               f"{ranges.shape[1]} ranges")
        if not np.all(np.isfinite(angles)) or np.any(np.diff(angles) <= 0):
            raise MagslamError(f"{os.fspath(path)}: metadata record magslam: beam_angles must be finite and increasing")
    else:
        angles = (angle_min + increment * np.arange(ranges.shape[1], dtype=np.float64)).astype(np.float32)
        if math.isfinite(increment) and increment < 0:
            # a scan that sweeps clockwise (a laser mounted upside down, Webots' lidar, flipping nodes):
            # the same beams in increasing order, each reading kept with its own angle
            angles = angles[::-1].copy()
            for lo in range(0, ranges.shape[0], 4096):          # in place, a block of rows at a time
                ranges[lo:lo + 4096] = ranges[lo:lo + 4096, ::-1]
        if not (math.isfinite(angle_min) and math.isfinite(increment) and increment != 0
                and np.all(np.isfinite(angles)) and np.all(np.diff(angles) > 0)):
            raise MagslamError(f"{first}: angle_min {angle_min!r} + k * angle_increment {increment!r} must give "
                               f"finite, increasing beam angles (angle_increment != 0; a negative one is read in "
                               f"reverse)")
    mount = _laser_mount(path, ingest.static_tf, scans.frame_id)
    laser_offset = 0.0
    if mount is not None:
        # the beams as the robot sees them: turned by the mount's yaw, mirrored when it hangs
        # upside down (then read in reverse, so the angles still increase), shifted forward
        laser_offset, yaw, flipped, text = mount
        if flipped:
            angles = (-angles[::-1]).copy()
            for lo in range(0, ranges.shape[0], 4096):
                ranges[lo:lo + 4096] = ranges[lo:lo + 4096, ::-1]
        angles = (angles.astype(np.float64) + yaw).astype(np.float32)
    steps = time.size
    dt = np.zeros(steps, np.float32)
    dt[1:] = np.diff(time).astype(np.float32)

    topics = {cid: ingest.channels[cid].topic for cid in ingest.series}
    schema_of = {cid: ingest.channels[cid].schema for cid in ingest.series}

    def of(*schemas, truth: bool | None = None):
        return {cid: t for cid, t in topics.items() if schema_of[cid] in schemas
                and (truth is None or bool(_TRUTH_NAME.search(t)) == truth)}

    truth_cands = of(ODOMETRY, POSE) if truth_topic is not None else of(ODOMETRY, POSE, truth=True)
    truth_cid = _choose(path, "truth", truth_cands, truth_topic, ("/ground_truth",))
    odom_cands = of(ODOMETRY) if odom_topic is not None else of(ODOMETRY, truth=False)
    if odom_topic is not None:
        odom_cands.update(of(TWIST))
    odom_cid = _choose(path, "odom", odom_cands, odom_topic, ("/odom",))
    if odom_cid is None:
        odom_cid = _choose(path, "odom", of(TWIST), None, ("/odom",))
    mag_cid = _choose(path, "mag", of(MAGNETIC), mag_topic, ("/imu/mag", "/mag"))
    hijack_cands = of(HEADER, EMPTY)
    hijack_cid = None
    if hijack_topic is not None or HIJACK_TOPIC in hijack_cands.values():
        hijack_cid = _choose(path, "hijack", hijack_cands, hijack_topic or HIJACK_TOPIC, ())

    if odom_cid is None or not ingest.series[odom_cid].table().shape[0]:
        what = "no odometry topic" if odom_cid is None else f"odometry topic {topics[odom_cid]} has no messages"
        raise MagslamError(f"{os.fspath(path)}: {what} (looked for {ODOMETRY} not named like ground truth, "
                           f"then {TWIST}); name the motion topic with odom_topic=")
    table = _sorted(ingest.series[odom_cid].table())
    apart = max(table[0, 0] - time[-1], time[0] - table[-1, 0])   # > 0: the two spans do not overlap
    if apart > max(time[-1] - time[0], table[-1, 0] - table[0, 0], 1.0):
        # farther apart than either lasts: not a stream that stops early but another clock; clamped
        # to one end, every scan would take the same twist (or no motion from poses)
        raise MagslamError(f"{os.fspath(path)}: odometry on {topics[odom_cid]} ({table[0, 0]:.3f} .. {table[-1, 0]:.3f} "
                           f"s) and the scans ({time[0]:.3f} .. {time[-1]:.3f} s) do not overlap in time: stamps "
                           "from different clocks (sim time against wall time, or a header.stamp left 0)?")
    twist_cols = {"twist linear.x": 7, "twist angular.z": 8} if schema_of[odom_cid] == ODOMETRY else \
        {"twist linear.x": 1, "twist angular.z": 2}
    _check_values(path, topics[odom_cid], table, twist_cols, nan=False)
    if schema_of[odom_cid] == ODOMETRY:
        twist = table[:, [7, 8]]
        use_poses = motion == "poses" or (motion == "auto" and not np.any(twist != 0))
        if use_poses:
            _check_values(path, topics[odom_cid], table, {"position.x": 1, "position.y": 2, "orientation.x": 3,
                                                          "orientation.y": 4, "orientation.z": 5, "orientation.w": 6},
                          nan=False)
            yaw = cdr.yaw_from_quaternion(table[:, 3], table[:, 4], table[:, 5], table[:, 6])
            poses = interpolate(table[:, 0], np.column_stack([table[:, 1:3], yaw]), time,
                                angle_columns=(2,), outside="clamp")
            speed_turn = motion_from_poses(time, poses)
        else:
            speed_turn = interpolate(table[:, 0], twist, time, outside="clamp")
    else:
        if motion == "poses":
            raise MagslamError(f"{os.fspath(path)}: motion='poses' needs an Odometry topic, "
                               f"{topics[odom_cid]} is TwistStamped")
        speed_turn = interpolate(table[:, 0], table[:, 1:3], time, outside="clamp")
    mag = None
    mag_unit = meta.get("mag_unit", "uT")
    if mag_cid is not None:
        table = _sorted(ingest.series[mag_cid].table())
        _check_values(path, topics[mag_cid], table, {"magnetic_field.x": 1, "magnetic_field.y": 2,
                                                     "magnetic_field.z": 3}, nan=True, scale=unit_per_tesla(mag_unit),
                      unit=f" [{mag_unit}]")
        if "mag_unit" not in meta and table.shape[0]:     # a foreign bag: its driver's tesla is checked
            mag_cid = _plausible_field(path, topics[mag_cid], table, mag_cid)
    if mag_cid is not None:
        mag = (interpolate(table[:, 0], table[:, 1:4], time, max_gap=mag_max_gap)
               * unit_per_tesla(mag_unit)).astype(np.float32)
    pose, pose_kind = None, None
    if truth_cid is not None and ingest.series[truth_cid].table().shape[0]:
        table = _sorted(ingest.series[truth_cid].table())
        _check_values(path, topics[truth_cid], table, {"position.x": 1, "position.y": 2}, nan=True)
        yaw = cdr.yaw_from_quaternion(table[:, 3], table[:, 4], table[:, 5], table[:, 6])
        pose = interpolate(table[:, 0], np.column_stack([table[:, 1:3], yaw]), time, angle_columns=(2,))
        pose[:, 2] = wrap_angle(pose[:, 2])
        pose = pose.astype(np.float32)
        default_kind = "reference" if "reference" in topics[truth_cid].lower() else "ground_truth"
        pose_kind = meta.get("pose_kind", default_kind)
        if pose_kind not in ("ground_truth", "reference"):
            pose_kind = default_kind
    hijack = np.zeros(steps, bool)
    if hijack_cid is not None:
        stamps = ingest.series[hijack_cid].table()[:, 0]
        idx = np.searchsorted(time, stamps, side="left")
        hijack[idx[idx < steps]] = True
    metadata = {"source": "mcap", "scan_topic": ingest.channels[scan_cid].topic}
    if mount is not None:
        metadata["laser_mount"] = mount[3]
    if mag is not None:
        metadata["mag_unit"] = mag_unit
    for key, value in meta.items():
        if key.startswith("meta."):
            metadata[key[5:]] = value
    return make_recording(path, time=time, ranges=ranges, beam_angles=angles, range_min=range_min,
                          range_max=range_max, no_return=no_return,
                          control=np.column_stack([dt, speed_turn.astype(np.float32)]), mag=mag,
                          hijack=hijack, pose=pose, pose_kind=pose_kind, metadata=metadata,
                          laser_offset=laser_offset)


def _laser_mount(path, static_tf: dict, frame: str | None) -> tuple[float, float, bool, str] | None:
    """(forward offset [m], yaw [rad], upside down?, description) of the scan frame on the robot,
    from the /tf_static chain up to its body frame (:data:`BASE_FRAMES`), or None without one.

    ROS gives a laser's mount only in tf (REP 105): a laser turned backwards, sideways or hung
    upside down publishes increasing angles in its own frame, and read as they are, its scans were
    mapped turned or mirrored against the motion (slam_gmapping and slam_toolbox look the mount up
    in tf). A lateral offset cannot be held (the Recording's laser sits on the robot's axis) and a
    tilt above LEVEL_TOLERANCE_DEG makes ranges overstate floor distances: both are warned about;
    a tilt above MAX_TILT_DEG (a scan plane nearer vertical than level) is a MagslamError.
    """
    frame = (frame or "").lstrip("/")
    if not frame or frame in BASE_FRAMES or not static_tf:
        return None

    def unknown(why: str) -> None:
        # a /tf_static that does not place the laser: read as published, but said (a backwards laser
        # read as a forward one maps its scans turned against the motion)
        warnings.warn(f"{os.fspath(path)}: the scans' frame {frame} has no /tf_static chain to "
                      f"{' or '.join(BASE_FRAMES)} ({why}; a mount on /tf is not read); the scans are read as "
                      "published, from the robot's centre", stacklevel=5)
        return None

    if frame not in static_tf:
        return unknown(f"/tf_static holds {len(static_tf)} other frame(s)")
    rotation, translation = np.eye(3), np.zeros(3)      # of the laser frame in the frame reached so far
    seen, top = {frame}, frame
    while top in static_tf and not (top in BASE_FRAMES and static_tf[top][0] not in BASE_FRAMES):
        parent, t, q = static_tf[top]
        if parent in seen or len(seen) > 64:
            return unknown(f"a loop through {parent}" if parent in seen else "a chain of more than 64 frames")
        r = _rotation(q)
        if r is None:
            warnings.warn(f"{os.fspath(path)}: /tf_static {parent} -> {top}: rotation {q} is no unit quaternion; "
                          "the laser's mount is not used", stacklevel=4)
            return None
        rotation, translation = r @ rotation, r @ translation + np.asarray(t, np.float64)
        seen.add(parent)
        top = parent
    if top not in BASE_FRAMES:
        return unknown(f"it ends at {top}")
    if not np.all(np.isfinite(translation)):
        return unknown("its translation is not finite")
    x, y = float(translation[0]), float(translation[1])
    yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    flipped = bool(rotation[2, 2] < 0)
    tilt = math.degrees(math.acos(min(1.0, abs(float(rotation[2, 2])))))
    text = (f"/tf_static {top} -> {frame}: x {x:.3f} m, y {y:.3f} m, yaw {math.degrees(yaw):.1f} deg"
            + (", upside down" if flipped else "") + (f", tilted {tilt:.1f} deg" if tilt > 0.5 else ""))
    if tilt > MAX_TILT_DEG:
        raise MagslamError(f"{os.fspath(path)}: the laser {frame} is tilted {tilt:.1f} deg from level ({text}); its "
                           f"scans do not lie in the floor's plane (at most {MAX_TILT_DEG:g} deg is read; a level laser "
                           "on another topic is chosen with scan_topic=)")
    if abs(y) > 0.01 or tilt > LEVEL_TOLERANCE_DEG:
        what = [f"a lateral offset of {y:.3f} m, which the recording cannot hold (the laser is taken on the "
                "robot's axis)"] if abs(y) > 0.01 else []
        if tilt > LEVEL_TOLERANCE_DEG:
            what.append(f"a tilt of {tilt:.1f} deg (its ranges are read as level)")
        warnings.warn(f"{os.fspath(path)}: the laser {frame} has {' and '.join(what)} ({text})", stacklevel=4)
    return x, yaw, flipped, text


def _rotation(q) -> np.ndarray | None:
    """The rotation matrix of quaternion (x, y, z, w), or None where it is not one (norm off by > 1 %)."""
    qx, qy, qz, qw = (float(v) for v in q)
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not (math.isfinite(n) and abs(n - 1.0) <= 0.01):
        return None
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    return np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                     [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                     [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])


def _majority(path, topic: str, first: _Scans, odd: dict[int, _Scans]) -> _Scans:
    """The scans of the most common beam count; the others are dropped with a warning.

    A driver may vary its count (RPLIDAR without angle compensation) or restart with other
    settings; slam_gmapping and slam_toolbox drop a scan whose count differs from what they were
    configured with, and so is done here, against the most common count (ties: the first scan's).
    Where that count holds under half the scans, dropping would lose most of the run: refused.
    """
    if not odd:
        return first
    groups = [first, *odd.values()]
    best = max(groups, key=lambda g: g.count())          # max keeps the first of equal counts
    total = sum(g.count() for g in groups)
    counts = ", ".join(f"{g.beams} beams: {g.count()}" for g in sorted(groups, key=lambda g: -g.count())[:6])
    if 2 * best.count() < total:
        raise MagslamError(f"{os.fspath(path)}: LaserScan on {topic}: scans of {len(groups)} beam counts ({counts}); "
                           f"the most common holds only {best.count()} of {total} scans (a driver that varies its "
                           "count: RPLIDAR's angle_compensate gives a fixed one)")
    warnings.warn(f"{os.fspath(path)}: LaserScan on {topic}: {total - best.count()} of {total} scans have another beam "
                  f"count than the {best.beams} of most ({counts}); they are dropped, as slam_gmapping and slam_toolbox "
                  "drop them", stacklevel=3)
    return best


def _scan_times(path, topic: str, scans: _Scans) -> tuple[np.ndarray, np.ndarray | None]:
    """(times [s], the scans kept or None for all): their header stamps, or the log times where the
    stamps have no resolution.

    A driver that never sets ``header.stamp`` publishes every scan at 0 (or at one constant): read
    as it is, every step had dt = 0 and the odometry was clamped to its first message, so the
    filter saw a robot that never moved. Where fewer distinct stamps than half the scans come,
    the messages' log times (when the recorder received them, rosbag2's receive time) have the
    resolution the stamps lack, and are taken instead, with a warning; where they have none
    either, the file is refused. Where only some scans are stamped 0 (an unset header beside set
    ones: a restarted or second driver; one scan at 0 that comes first is a clock starting there,
    as sim time does, and is read), their times are unknown: sorted by stamp they went ahead
    of the run at t = 0 and one step took the clock's whole offset as its dt. Where they are at
    most half the scans they are dropped, with a warning (the stamps of the others are not mixed
    with log times, another clock); where more, the log times are taken for all, as above.
    """
    time = np.frombuffer(scans.stamps, dtype=np.float64).copy()
    n = time.size
    unset = time == 0.0
    if n and unset[0] and not unset[1:].any():
        unset[0] = False        # one scan at 0, the first: a clock that starts there (sim time), a time
    if n < 2 or (2 * np.unique(time).size >= n and 2 * int(unset.sum()) <= n):   # most scans stamped
        if not unset.any() or unset.all():
            return time, None
        keep = ~unset
        warnings.warn(f"{os.fspath(path)}: LaserScan on {topic}: {int(unset.sum())} of {n} scans have header.stamp 0 "
                      f"(unset) beside stamped ones; they are dropped (first in file order: scan "
                      f"{int(np.flatnonzero(unset)[0])})", stacklevel=3)
        return time[keep], keep
    log_ns = np.frombuffer(scans.log_times, dtype=np.uint64)
    distinct = np.unique(time).size
    if 2 * np.unique(log_ns).size < n:
        raise MagslamError(f"{os.fspath(path)}: LaserScan on {topic}: {n} scans on {distinct} distinct header "
                           f"stamps and as few distinct log times: the scans have no usable times")
    warnings.warn(f"{os.fspath(path)}: LaserScan on {topic}: {n} scans on {distinct} distinct header stamps "
                  f"(a driver that leaves header.stamp unset?); their log times (when the recorder received "
                  f"them) are used instead", stacklevel=3)
    return (log_ns // 10**9).astype(np.float64) + (log_ns % 10**9).astype(np.float64) * 1e-9, None


def _plausible_field(path, topic: str, table: np.ndarray, cid: int | None) -> int | None:
    """``cid``, or None (no magnetometer, with a warning) where the field of a foreign bag is no tesla.

    ``sensor_msgs/MagneticField`` holds tesla, but drivers publish microtesla or gauss in it as
    well; read as tesla, a 48 uT field became 4.8e7 uT and the magnetic weight saw noise a million
    times the signal. The median magnitude is checked against the Earth's field, as for a magnetic
    CSV (:data:`~magslam_warp.ros2.magnetic.FIELD_RANGE_UT`); outside it the magnetometer is left
    out, so the recording stays usable for the laser, and the warning says what the unit looks like.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        norms = np.linalg.norm(table[:, 1:4], axis=1) * 1e6
    norms = norms[np.isfinite(norms)]
    if not norms.size:
        return cid
    field_ut = float(np.median(norms))
    lo, hi = FIELD_RANGE_UT
    if lo <= field_ut <= hi:
        return cid
    raw = field_ut * 1e-6
    warnings.warn(f"{os.fspath(path)}: MagneticField on {topic}: median magnitude {raw:.3g}, read as tesla "
                  f"{field_ut:.3g} uT, is no Earth's field (25-65 uT; plausible {lo:g}-{hi:g}): the driver seems to "
                  f"publish {unit_it_looks_like(raw)} where the message holds tesla; the magnetometer is left out",
                  stacklevel=3)
    return None


def _check_values(path, topic: str, table: np.ndarray, columns: dict[str, int], *, nan: bool,
                  scale: float = 1.0, unit: str = "") -> None:
    """Columns of a message table must be finite (or NaN, with ``nan``) and fit float32 after ``scale``.

    Raises:
        MagslamError: ``<file>: message k on <topic> (stamp t s): <field> <value> ...`` for the first.
    """
    for name, col in columns.items():
        values = table[:, col]
        with np.errstate(over="ignore", invalid="ignore"):
            bad = np.isinf(values) | (np.abs(values * scale) > FLOAT32_MAX)
            if not nan:
                bad |= np.isnan(values)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            what = "is not finite" if not np.isfinite(values[k]) else f"does not fit float32{unit}"
            raise MagslamError(f"{os.fspath(path)}: message {k} on {topic} (stamp {table[k, 0]:.9f} s, in stamp "
                               f"order): {name} {float(values[k])!r} {what}")


def _sorted(table: np.ndarray) -> np.ndarray:
    if table.shape[0] > 1 and np.any(np.diff(table[:, 0]) < 0):
        return table[np.argsort(table[:, 0], kind="stable")]
    return table


# --- writer ----------------------------------------------------------------------------------
def time_to_stamp(t: float) -> tuple[int, int]:
    """(sec, nanosec) whose ``sec + nanosec * 1e-9`` is ``t`` (exactly when ``t`` is on a nanosecond)."""
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    for cand in (nsec, nsec - 1, nsec + 1, nsec - 2, nsec + 2):
        if 0 <= cand < 1_000_000_000 and sec + cand * 1e-9 == t:
            return sec, cand
    return sec, nsec


def write_mcap(recording: Recording, path: str | os.PathLike, *, compression: str = "zstd",
               chunk_size: int = 1 << 20, frame_id: str = "laser") -> None:
    """Write ``recording`` as a ROS 2 MCAP (atomically), one message per topic per scan stamp.

    Args:
        recording: The recording.
        path: The ``.mcap`` file.
        compression: Chunk compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
        chunk_size: Target uncompressed chunk size [bytes].
        frame_id: Frame of the scans and the magnetometer.
    """
    rec = checked(recording, path)
    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    if compression not in kinds:
        raise MagslamError(f"{os.fspath(path)}: compression must be zstd, lz4 or none, got {compression!r}")
    stamps = [time_to_stamp(float(t)) for t in rec.time]
    if any(not (-2**31 <= s < 2**31) for s, _ in stamps):
        raise MagslamError(f"{os.fspath(path)}: time stamps do not fit ROS 2 int32 seconds")
    angles = rec.beam_angles
    n = rec.beam_count
    increment = np.float32((np.float64(angles[-1]) - np.float64(angles[0])) / (n - 1))
    rebuilt = (np.float64(np.float32(angles[0])) + np.float64(increment) * np.arange(n)).astype(np.float32)
    meta = {"format_version": "1", "range_min": format_float64(rec.range_min),
            "range_max": format_float64(rec.range_max), "no_return": format_float64(rec.no_return),
            "mag_unit": rec.metadata.get("mag_unit", "uT")}
    if not np.array_equal(rebuilt, angles):
        meta["beam_angles"] = " ".join(format_float32(a) for a in angles)
    if rec.pose is not None:
        meta["pose_kind"] = rec.pose_kind
    for key, value in rec.metadata.items():
        if key not in ("source", "format", "scan_topic", "laser_mount"):   # the mount is the reader's finding
            meta[f"meta.{key}"] = str(value)
    scan_time = float(np.median(rec.control[1:, 0])) if rec.step_count > 1 else 0.0
    fields = (float(angles[0]), float(angles[-1]), float(increment), scan_time,
              float(rec.range_min), float(rec.range_max))
    odom = rec.dead_reckoning(restart_at_hijack=False)
    ranges = rec.ranges
    with atomic_write(path, "wb") as fh:
        writer = Writer(fh, chunk_size=chunk_size, compression=kinds[compression])
        writer.start(profile="ros2", library="magslam-warp")

        def channel(topic: str, datatype: str) -> int:
            sid = writer.register_schema(datatype, "ros2msg", full_definition(datatype).encode())
            return writer.register_channel(topic, "cdr", sid)

        scan_ch = channel("/scan", LASERSCAN)
        odom_ch = channel("/odom", ODOMETRY)
        mag_ch = channel("/imu/mag", MAGNETIC) if rec.has_mag else None
        truth_ch = None
        if rec.pose is not None:
            truth_ch = channel("/ground_truth" if rec.pose_kind == "ground_truth" else "/reference_pose", ODOMETRY)
        hijack_ch = channel(HIJACK_TOPIC, HEADER) if rec.hijack.any() else None
        writer.add_metadata("magslam", meta)
        if rec.laser_offset and stamps:       # where the laser sits, as ROS says it (see _laser_mount)
            first = max(0, stamps[0][0] * 1_000_000_000 + stamps[0][1])
            writer.add_message(channel(STATIC_TF_TOPIC, TFMESSAGE), first, cdr.tf_message(
                [(first, BASE_FRAMES[0], frame_id, (float(rec.laser_offset), 0.0, 0.0))]), first, 0)
        speed = rec.control[:, 1].astype(np.float64)
        turn = rec.control[:, 2].astype(np.float64)
        mag = rec.mag.astype(np.float64) * tesla_per_unit(meta["mag_unit"])
        pose = None if rec.pose is None else rec.pose.astype(np.float64)
        for i, (sec, nsec) in enumerate(stamps):
            stamp = sec * 1_000_000_000 + nsec
            ns = max(0, stamp)
            if hijack_ch is not None and rec.hijack[i]:
                writer.add_message(hijack_ch, ns, cdr.header(stamp, "map"), ns, i)
            writer.add_message(scan_ch, ns, cdr.laser_scan(stamp, frame_id, *fields, ranges[i]), ns, i)
            writer.add_message(odom_ch, ns, cdr.odometry(stamp, "odom", "base_link", odom[i], speed[i], turn[i]), ns, i)
            if mag_ch is not None:
                writer.add_message(mag_ch, ns, cdr.magnetic_field(stamp, frame_id, mag[i]), ns, i)
            if truth_ch is not None:
                writer.add_message(truth_ch, ns, cdr.odometry(stamp, "map", "base_link", pose[i], 0.0, 0.0), ns, i)
        writer.finish()
