"""Fast little-endian CDR encoders and decoders for the few fixed-layout ROS 2 messages we ingest.

The generic decoder of ``mcap_ros2`` builds a Python object per message, which is too slow for
100,000-scan recordings. These functions read the fields we need straight out of the buffer
with ``struct`` / ``numpy.frombuffer`` (CDR v1, ``CDR_LE`` encapsulation; alignment counted from
after the 4-byte encapsulation header, as ``mcap_ros2`` does). Every decoder raises ValueError on
a buffer that is too short for what it declares; other encapsulations return None so the caller
can fall back to the generic decoder.
"""

from __future__ import annotations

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
    _need(data, pos + 32 + 4 * count, "LaserScan ranges")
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


def decode_header(data):
    """std_msgs/Header -> (stamp,) or None."""
    if not is_little_endian_cdr(data):
        return None
    return (_header(data)[0],)


# --- encoders --------------------------------------------------------------------------------
def _encode_header(sec: int, nsec: int, frame_id: str) -> bytearray:
    name = frame_id.encode() + b"\x00"
    out = bytearray(CDR_LE)
    out += _STAMP.pack(sec, nsec) + _U32.pack(len(name)) + name
    return out


def _pad(buf: bytearray, size: int) -> None:
    rem = (len(buf) - 4) % size
    if rem:
        buf += b"\x00" * (size - rem)


def encode_laserscan(sec: int, nsec: int, frame_id: str, fields: tuple, ranges: np.ndarray) -> bytes:
    """LaserScan with the 7 float32 fields (see :func:`decode_laserscan`), ranges, no intensities."""
    buf = _encode_header(sec, nsec, frame_id)
    _pad(buf, 4)
    buf += _F32X7.pack(*fields) + _U32.pack(ranges.size)
    buf += np.ascontiguousarray(ranges, dtype="<f4").tobytes()
    buf += _U32.pack(0)
    return bytes(buf)


def encode_odometry(sec: int, nsec: int, frame_id: str, child_frame_id: str, x: float, y: float, yaw: float,
                    vx: float, wz: float) -> bytes:
    """Odometry with a planar pose (yaw about z), zero covariances and twist (vx, 0, 0; 0, 0, wz)."""
    buf = _encode_header(sec, nsec, frame_id)
    _pad(buf, 4)
    child = child_frame_id.encode() + b"\x00"
    buf += _U32.pack(len(child)) + child
    _pad(buf, 8)
    buf += _F64X7.pack(x, y, 0.0, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)) + bytes(36 * 8)
    buf += _F64X6.pack(vx, 0.0, 0.0, 0.0, 0.0, wz) + bytes(36 * 8)
    return bytes(buf)


def encode_magnetic_field(sec: int, nsec: int, frame_id: str, x: float, y: float, z: float) -> bytes:
    buf = _encode_header(sec, nsec, frame_id)
    _pad(buf, 8)
    buf += _F64X3.pack(x, y, z) + bytes(9 * 8)
    return bytes(buf)


def encode_header(sec: int, nsec: int, frame_id: str) -> bytes:
    return bytes(_encode_header(sec, nsec, frame_id))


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
    if np.any(count != count[0]) or pos + 32 + 4 * int(count[0]) > rows.shape[1]:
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
