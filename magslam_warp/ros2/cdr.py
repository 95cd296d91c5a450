"""Fast little-endian CDR decoders and encoders of the ROS 2 messages read and written here.

**Decoders.** The generic decoder of ``mcap_ros2`` builds a Python object per message, which is
too slow for 100,000-scan recordings. These functions read the fields we need straight out of
the buffer with ``struct`` / ``numpy.frombuffer`` (CDR v1, ``CDR_LE`` encapsulation; alignment
counted from after the 4-byte encapsulation header, as ``mcap_ros2`` does). Every decoder raises
ValueError on a buffer that is too short for what it declares; other encapsulations return None
so the caller can fall back to the generic decoder. The ``batch_*`` decoders read a uniform
batch of messages at once.

**Encoders.** ``mcap_ros2``'s generic encoder writes arrays one element at a time, which is far
too slow for an occupancy grid or a particle cloud at every step; these encoders write arrays
with NumPy. Their output is byte-identical to what ``mcap_ros2`` produces for the same message
(tested), and follows the CDR rules: a 4-byte encapsulation header ``00 01 00 00``, every
primitive aligned to its size relative to the end of that header, strings as uint32 length
(with the NUL) + bytes + NUL, sequences as a uint32 count followed by the elements. Planar poses
are (x [m], y [m], yaw [rad]); their quaternion is the rotation about z by yaw. Time stamps are
integer nanoseconds. The recording writer (:mod:`magslam_warp.io.mcap_ros2`) and the Foxglove
writer (:mod:`magslam_warp.writers.foxglove`) both use them.
"""

from __future__ import annotations

import math
import struct

import numpy as np

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F32X7 = struct.Struct("<7f")
_F64X3 = struct.Struct("<3d")
_F64X6 = struct.Struct("<6d")
_F64X7 = struct.Struct("<7d")
CDR_LE = b"\x00\x01\x00\x00"


def _align(pos: int, size: int) -> int:
    rem = (pos - 4) % size
    return pos + (size - rem if rem else 0)


def _need(data, end: int, what: str) -> None:
    if end > len(data):
        raise ValueError(f"CDR {what} needs {end} bytes, the message has {len(data)}")


def _header(data) -> tuple[float, int]:
    """(stamp [s], position after frame_id) of a message that starts with std_msgs/Header."""
    if len(data) < 16:
        raise ValueError(f"CDR message of {len(data)} bytes is too short for a std_msgs/Header")
    sec, nsec = _STAMP.unpack_from(data, 4)
    (length,) = _U32.unpack_from(data, 12)
    end = 16 + length
    _need(data, end, "frame_id")
    return sec + nsec * 1e-9, end


def _string_end(data, pos: int) -> int:
    pos = _align(pos, 4)
    _need(data, pos + 4, "string length")
    (length,) = _U32.unpack_from(data, pos)
    end = pos + 4 + length
    _need(data, end, "string")
    return end


def is_little_endian_cdr(data) -> bool:
    return len(data) >= 4 and data[0] == 0 and data[1] == 1


def decode_laserscan(data):
    """LaserScan -> (stamp [s], (angle_min, angle_max, angle_increment, time_increment, scan_time,
    range_min, range_max), ranges float32 array view), or None for a non-CDR_LE buffer."""
    if not is_little_endian_cdr(data):
        return None
    stamp, pos = _header(data)
    pos = _align(pos, 4)
    _need(data, pos + 32, "LaserScan fields")
    fields = _F32X7.unpack_from(data, pos)
    (count,) = _U32.unpack_from(data, pos + 28)
    end = pos + 32 + 4 * count
    _need(data, end, "LaserScan ranges")
    _need(data, end + 4, "LaserScan intensities length")       # a cut message ends short of its last field
    (intensities,) = _U32.unpack_from(data, end)
    _need(data, end + 4 + 4 * intensities, "LaserScan intensities")
    return stamp, fields, np.frombuffer(data, dtype="<f4", count=count, offset=pos + 32)


def decode_odometry(data):
    """Odometry -> (stamp, x, y, qx, qy, qz, qw, linear.x, angular.z) or None."""
    if not is_little_endian_cdr(data):
        return None
    stamp, pos = _header(data)
    pos = _align(_string_end(data, pos), 8)
    _need(data, pos + (7 + 36 + 6) * 8, "Odometry fields")
    x, y, _z, qx, qy, qz, qw = _F64X7.unpack_from(data, pos)
    vx, _vy, _vz, _wx, _wy, wz = _F64X6.unpack_from(data, pos + 43 * 8)
    return stamp, x, y, qx, qy, qz, qw, vx, wz


def decode_magnetic_field(data):
    """MagneticField -> (stamp, x, y, z) [T] or None."""
    if not is_little_endian_cdr(data):
        return None
    stamp, pos = _header(data)
    pos = _align(pos, 8)
    _need(data, pos + 24, "MagneticField vector")
    return (stamp, *_F64X3.unpack_from(data, pos))


def decode_twist_stamped(data):
    """TwistStamped -> (stamp, linear.x, angular.z) or None."""
    if not is_little_endian_cdr(data):
        return None
    stamp, pos = _header(data)
    pos = _align(pos, 8)
    _need(data, pos + 48, "TwistStamped twist")
    vx, _vy, _vz, _wx, _wy, wz = _F64X6.unpack_from(data, pos)
    return stamp, vx, wz


def decode_pose_stamped(data):
    """PoseStamped -> (stamp, x, y, qx, qy, qz, qw) or None."""
    if not is_little_endian_cdr(data):
        return None
    stamp, pos = _header(data)
    pos = _align(pos, 8)
    _need(data, pos + 56, "PoseStamped pose")
    x, y, _z, qx, qy, qz, qw = _F64X7.unpack_from(data, pos)
    return stamp, x, y, qx, qy, qz, qw


def header_frame_id(data) -> str | None:
    """The ``header.frame_id`` of a message that starts with std_msgs/Header, or None for a
    non-CDR_LE buffer (ValueError for one too short for what it declares)."""
    if not is_little_endian_cdr(data):
        return None
    _, end = _header(data)
    return bytes(data[16:end]).rstrip(b"\0").decode("utf-8", "replace")


def _string(data, pos: int) -> tuple[str, int]:
    """(text, position after it) of the CDR string at ``pos``."""
    end = _string_end(data, pos)
    start = _align(pos, 4) + 4
    return bytes(data[start:end]).rstrip(b"\0").decode("utf-8", "replace"), end


_TRANSFORM_MIN_BYTES = 8 + 5 + 3 + 5 + 7 + 56
"""Fewest bytes of one TransformStamped: stamp, two strings of only their NUL (with padding), Transform."""


def decode_tf_message(data):
    """tf2_msgs/TFMessage -> [(parent frame, child frame, (x, y, z), (qx, qy, qz, qw)), ...], or None
    for a non-CDR_LE buffer. The declared count is checked against the bytes there before the loop."""
    if not is_little_endian_cdr(data):
        return None
    _need(data, 8, "TFMessage count")
    (count,) = _U32.unpack_from(data, 4)
    _need(data, 8 + count * (_TRANSFORM_MIN_BYTES - 8), "TFMessage transforms")
    out, pos = [], 8
    for _ in range(count):
        pos = _align(pos, 4) + 8                      # header.stamp
        _need(data, pos, "TransformStamped stamp")
        parent, pos = _string(data, pos)
        child, pos = _string(data, pos)
        pos = _align(pos, 8)
        _need(data, pos + 56, "TransformStamped transform")
        tx, ty, tz, qx, qy, qz, qw = _F64X7.unpack_from(data, pos)
        pos += 56
        out.append((parent, child, (tx, ty, tz), (qx, qy, qz, qw)))
    return out


def decode_header(data):
    """std_msgs/Header -> (stamp,) or None."""
    if not is_little_endian_cdr(data):
        return None
    return (_header(data)[0],)


# --- encoders --------------------------------------------------------------------------------
class CdrBuffer:
    """A growing CDR byte buffer (alignment counted from the end of the encapsulation header)."""

    def __init__(self, phase: int = 0) -> None:
        self.data = bytearray(CDR_LE) + bytearray(phase)
        self._base = 4 + phase  # bytes before the payload proper; used to strip a phase pad

    def align(self, size: int) -> None:
        pad = (-(len(self.data) - 4)) % size
        if pad:
            self.data += bytes(pad)

    def u8(self, value: int) -> None:
        self.data += struct.pack("<B", value)

    def u32(self, value: int) -> None:
        self.align(4)
        self.data += struct.pack("<I", value)

    def i32(self, value: int) -> None:
        self.align(4)
        self.data += struct.pack("<i", value)

    def f32(self, *values: float) -> None:
        self.align(4)
        self.data += struct.pack(f"<{len(values)}f", *values)

    def f64(self, *values: float) -> None:
        self.align(8)
        self.data += struct.pack(f"<{len(values)}d", *values)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self.u32(len(raw) + 1)
        self.data += raw + b"\x00"

    def time(self, stamp_ns: int) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.align(4)
        self.data += struct.pack("<iI", sec, nsec)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        self.time(stamp_ns)
        self.string(frame_id)

    def pose(self, x: float, y: float, yaw: float) -> None:
        self.f64(x, y, 0.0, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))

    def f64_array(self, values: np.ndarray) -> None:
        """Elements of a fixed-size float64 array (no count)."""
        self.align(8)
        self.data += np.ascontiguousarray(values, dtype="<f8").tobytes()

    def f32_sequence(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype="<f4").ravel()
        self.u32(values.size)
        if values.size:
            self.align(4)
            self.data += values.tobytes()

    def i8_sequence(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype=np.int8).ravel()
        self.u32(values.size)
        self.data += values.tobytes()

    def u8_sequence(self, raw: bytes) -> None:
        self.u32(len(raw))
        self.data += raw

    def payload(self) -> bytes:
        """Bytes after the phase pad (for a fragment encoded at a given alignment phase)."""
        return bytes(self.data[self._base:])

    def bytes(self) -> bytes:
        return bytes(self.data)


def _poses_f64(poses: np.ndarray) -> np.ndarray:
    """(n, 3) planar poses -> (n, 7) position + quaternion rows."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((poses.shape[0], 7))
    out[:, 0], out[:, 1] = poses[:, 0], poses[:, 1]
    out[:, 5], out[:, 6] = np.sin(0.5 * poses[:, 2]), np.cos(0.5 * poses[:, 2])
    return out


def occupancy_grid(stamp_ns: int, frame_id: str, resolution: float, width: int, height: int,
                   origin_xy: tuple[float, float], data: np.ndarray) -> bytes:
    """``nav_msgs/msg/OccupancyGrid``; ``data`` int8 (height, width), row 0 at ``origin_y``."""
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    buf.time(stamp_ns)
    buf.f32(resolution)
    buf.u32(width)
    buf.u32(height)
    buf.f64(origin_xy[0], origin_xy[1], 0.0, 0.0, 0.0, 0.0, 1.0)
    buf.i8_sequence(data)
    return buf.bytes()


#: ``foxglove_msgs/PackedElementField`` numeric types (Foxglove's NumericType enum).
NUMERIC_UINT8, NUMERIC_FLOAT32 = 1, 7


def foxglove_grid(stamp_ns: int, frame_id: str, origin_xy: tuple[float, float], cell_size: float,
                  cells: np.ndarray, fields: list[tuple[str, int, int]]) -> bytes:
    """``foxglove_msgs/msg/Grid`` of packed cells; row 0 at ``origin_y``, as in an OccupancyGrid.

    Args:
        stamp_ns: Time stamp [ns].
        frame_id: Frame of the grid.
        origin_xy: Corner of cell (0, 0) in ``frame_id`` [m].
        cell_size: Cell edge [m] (square cells).
        cells: Structured or byte array of shape (rows, columns[, bytes]): each cell's packed bytes.
        fields: ``(name, byte offset, numeric type)`` of each field inside a cell.
    """
    raw = np.ascontiguousarray(cells)
    columns = raw.shape[1]
    cell_stride = raw.itemsize * (int(np.prod(raw.shape[2:])) if raw.ndim > 2 else 1)
    buf = CdrBuffer()
    buf.time(stamp_ns)
    buf.string(frame_id)
    buf.f64(float(origin_xy[0]), float(origin_xy[1]), 0.0, 0.0, 0.0, 0.0, 1.0)
    buf.u32(columns)
    buf.f64(float(cell_size), float(cell_size))
    buf.u32(columns * cell_stride)
    buf.u32(cell_stride)
    buf.u32(len(fields))
    for name, offset, numeric_type in fields:
        buf.string(name)
        buf.u32(offset)
        buf.u8(numeric_type)
    buf.u8_sequence(raw.tobytes())
    return buf.bytes()


def pose_array(stamp_ns: int, frame_id: str, poses: np.ndarray) -> bytes:
    """``geometry_msgs/msg/PoseArray`` of planar poses (n, 3)."""
    rows = _poses_f64(poses)
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    buf.u32(rows.shape[0])
    if rows.shape[0]:
        buf.f64_array(rows)
    return buf.bytes()


def pose_stamped(stamp_ns: int, frame_id: str, pose) -> bytes:
    """``geometry_msgs/msg/PoseStamped`` of one planar pose."""
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    buf.pose(*(float(v) for v in pose))
    return buf.bytes()


class PathEncoder:
    """``nav_msgs/msg/Path`` messages that grow by one pose per step.

    The header (fixed frame id, so fixed length) and the element count sit at the same offsets
    in every message, so the encoded PoseStamped elements form the same byte sequence in each:
    they are encoded once, appended to a growing body, and every message is header + count +
    body. Writing the path at each of T steps costs O(T) encodings and O(T^2) byte copies.
    """

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        head = CdrBuffer()
        head.header(0, frame_id)
        head.u32(0)
        self._start = len(head.data) - 4   # payload offset of the first element
        self._body = bytearray()
        self._count = 0

    def append(self, stamp_ns: int, pose) -> None:
        frag = CdrBuffer(phase=(self._start + len(self._body)) % 8)
        frag.header(int(stamp_ns), self.frame_id)
        frag.pose(*(float(v) for v in pose))
        self._body += frag.payload()
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def encode(self, stamp_ns: int) -> bytes:
        """The path of every pose appended so far, stamped ``stamp_ns``."""
        buf = CdrBuffer()
        buf.header(stamp_ns, self.frame_id)
        buf.u32(self._count)
        return bytes(buf.data) + self._body


def laser_scan(stamp_ns: int, frame_id: str, angle_min: float, angle_max: float,
               angle_increment: float, scan_time: float, range_min: float, range_max: float,
               ranges: np.ndarray) -> bytes:
    """``sensor_msgs/msg/LaserScan`` without intensities (time_increment 0)."""
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    buf.f32(angle_min, angle_max, angle_increment, 0.0, scan_time, range_min, range_max)
    buf.f32_sequence(ranges)
    buf.f32_sequence(np.zeros(0, np.float32))
    return buf.bytes()


def tf_message(transforms: list[tuple[int, str, str, tuple[float, float, float]]]) -> bytes:
    """``tf2_msgs/msg/TFMessage`` of planar transforms ``(stamp_ns, parent, child, (x, y, yaw))``."""
    buf = CdrBuffer()
    buf.u32(len(transforms))
    for stamp_ns, parent, child, (x, y, yaw) in transforms:
        buf.header(stamp_ns, parent)
        buf.string(child)
        buf.f64(float(x), float(y), 0.0, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
    return buf.bytes()


def odometry(stamp_ns: int, frame_id: str, child_frame_id: str, pose, speed: float,
             turn_rate: float) -> bytes:
    """``nav_msgs/msg/Odometry``: planar pose in ``frame_id``, twist (speed, turn rate) in the body."""
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    buf.string(child_frame_id)
    buf.pose(*(float(v) for v in pose))
    buf.f64_array(np.zeros(36))
    buf.f64(float(speed), 0.0, 0.0, 0.0, 0.0, float(turn_rate))
    buf.f64_array(np.zeros(36))
    return buf.bytes()


def magnetic_field(stamp_ns: int, frame_id: str, field_tesla) -> bytes:
    """``sensor_msgs/msg/MagneticField`` (x, y, z in tesla, NaN where not measured)."""
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    buf.f64(*(float(v) for v in field_tesla))
    buf.f64_array(np.zeros(9))
    return buf.bytes()


def header(stamp_ns: int, frame_id: str) -> bytes:
    """``std_msgs/msg/Header`` alone (the hijack marker topic)."""
    buf = CdrBuffer()
    buf.header(stamp_ns, frame_id)
    return buf.bytes()


def yaw_from_quaternion(qx, qy, qz, qw):
    """Yaw [rad] (rotation about z) of quaternions; works on scalars and arrays."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


# --- batch decoders --------------------------------------------------------------------------
# Messages of one channel in one chunk usually have the same length and layout (fixed frame
# ids, fixed beam count). Gathered into an (n, length) uint8 array, their fields are read with
# one NumPy view per field instead of a struct call per message. Each function returns None
# when the batch is not uniform (or not CDR_LE), and the caller decodes message by message,
# which also reports the exact message at fault.
def _batch_header(rows: np.ndarray):
    """(stamps float64 (n,), position after frame_id) of uniform std_msgs/Header messages, or None."""
    n, length = rows.shape
    if length < 16 or not (np.all(rows[:, 0] == 0) and np.all(rows[:, 1] == 1)):
        return None
    frame = rows[:, 12:16].copy().view("<u4")[:, 0]
    if np.any(frame != frame[0]) or 16 + int(frame[0]) > length:
        return None
    sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.float64)
    nsec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.float64)
    return sec + nsec * 1e-9, 16 + int(frame[0])


def _columns(rows: np.ndarray, pos: int, count: int, dtype: str) -> np.ndarray:
    size = np.dtype(dtype).itemsize
    return np.ascontiguousarray(rows[:, pos:pos + size * count]).view(dtype)


def batch_laserscan(rows: np.ndarray):
    """Uniform LaserScans -> (stamps (n,), fields (n, 7) float32, ranges (n, count) float32) or None."""
    head = _batch_header(rows)
    if head is None:
        return None
    stamps, pos = head
    pos = _align(pos, 4)
    if pos + 32 > rows.shape[1]:
        return None
    count = _columns(rows, pos + 28, 1, "<u4")[:, 0]
    if np.any(count != count[0]):
        return None
    end = pos + 32 + 4 * int(count[0])
    if end + 4 > rows.shape[1]:
        return None
    intensities = _columns(rows, end, 1, "<u4")[:, 0]
    if np.any(intensities != intensities[0]) or end + 4 + 4 * int(intensities[0]) > rows.shape[1]:
        return None
    fields = _columns(rows, pos, 7, "<f4")
    return stamps, fields, _columns(rows, pos + 32, int(count[0]), "<f4")


def batch_odometry(rows: np.ndarray):
    """Uniform Odometry -> (n, 9): stamp, x, y, qx, qy, qz, qw, linear.x, angular.z; or None."""
    head = _batch_header(rows)
    if head is None:
        return None
    stamps, pos = head
    pos = _align(pos, 4)
    if pos + 4 > rows.shape[1]:
        return None
    child = _columns(rows, pos, 1, "<u4")[:, 0]
    if np.any(child != child[0]):
        return None
    pos = _align(pos + 4 + int(child[0]), 8)
    if pos + (7 + 36 + 6) * 8 > rows.shape[1]:
        return None
    pose = _columns(rows, pos, 7, "<f8")
    twist = _columns(rows, pos + 43 * 8, 6, "<f8")
    return np.column_stack([stamps, pose[:, 0], pose[:, 1], pose[:, 3:7], twist[:, 0], twist[:, 5]])


def batch_magnetic_field(rows: np.ndarray):
    """Uniform MagneticField -> (n, 4): stamp, x, y, z [T]; or None."""
    head = _batch_header(rows)
    if head is None:
        return None
    stamps, pos = head
    pos = _align(pos, 8)
    if pos + 24 > rows.shape[1]:
        return None
    return np.column_stack([stamps, _columns(rows, pos, 3, "<f8")])


def batch_twist_stamped(rows: np.ndarray):
    """Uniform TwistStamped -> (n, 3): stamp, linear.x, angular.z; or None."""
    head = _batch_header(rows)
    if head is None:
        return None
    stamps, pos = head
    pos = _align(pos, 8)
    if pos + 48 > rows.shape[1]:
        return None
    twist = _columns(rows, pos, 6, "<f8")
    return np.column_stack([stamps, twist[:, 0], twist[:, 5]])


def batch_pose_stamped(rows: np.ndarray):
    """Uniform PoseStamped -> (n, 7): stamp, x, y, qx, qy, qz, qw; or None."""
    head = _batch_header(rows)
    if head is None:
        return None
    stamps, pos = head
    pos = _align(pos, 8)
    if pos + 56 > rows.shape[1]:
        return None
    pose = _columns(rows, pos, 7, "<f8")
    return np.column_stack([stamps, pose[:, 0], pose[:, 1], pose[:, 3:7]])


def batch_header(rows: np.ndarray):
    """Uniform std_msgs/Header -> (n, 1): stamp; or None."""
    head = _batch_header(rows)
    return None if head is None else head[0][:, None]
