"""Trajectories in the TUM RGB-D format, as ``evo`` (``evo_ape tum ref.tum est.tum -a``) reads them.

One pose per line, eight space-separated numbers: ``timestamp tx ty tz qx qy qz qw``; lines
starting with ``#`` are comments. A planar pose (x, y, yaw) becomes ``tz = 0`` and the rotation
about z by ``yaw``: ``(qx, qy, qz, qw) = (0, 0, sin(yaw / 2), cos(yaw / 2))``.

Rows with a non-finite pose (a missing ground-truth pose) are left out of the file, since evo
rejects non-numbers; the reader therefore gives back only the rows that were written.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError, input_error


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """Quaternions (qx, qy, qz, qw) of rotations by ``yaw`` [rad] about z, shape (..., 4)."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(half)
    return np.stack([zero, zero, np.sin(half), np.cos(half)], axis=-1)


def quaternion_to_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw [rad] in (-pi, pi] of quaternions (qx, qy, qz, qw), shape (..., 4) -> (...)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def write_tum(path: str | os.PathLike, time: np.ndarray, poses: np.ndarray, *,
              comment: str | None = None) -> int:
    """Write planar poses as a TUM trajectory.

    Args:
        path: Output file.
        time: Time stamps [s], shape (T,).
        poses: (x [m], y [m], yaw [rad]), shape (T, 3).
        comment: Optional header text, written as ``#`` comment lines.

    Returns:
        The number of pose lines written (non-finite rows are skipped).
    """
    time = np.asarray(time, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or time.shape != (poses.shape[0],):
        raise MagslamError(f"write_tum: need time (T,) and poses (T, 3), got {time.shape} and {poses.shape}")
    keep = np.isfinite(time) & np.all(np.isfinite(poses), axis=1)
    q = yaw_to_quaternion(poses[:, 2])
    lines = []
    if comment:
        lines += [f"# {c}" for c in comment.splitlines()]
    lines.append("# timestamp tx ty tz qx qy qz qw")
    for i in np.flatnonzero(keep):
        values = (time[i], poses[i, 0], poses[i, 1], 0.0, *q[i])
        lines.append(" ".join(repr(float(v)) for v in values))
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return int(keep.sum())


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory into ``(time (T,) [s], poses (T, 3) (x, y, yaw))``, float64.

    Raises:
        MagslamError: a line without exactly 8 numbers, a non-finite value, a quaternion that
            is not unit length (within 1e-3), a rotation that is not about z (a planar file is
            expected), or time stamps that go backwards.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise input_error(path, f"cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise input_error(path, "not a UTF-8 text file") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        tokens = line.split()
        if len(tokens) != 8:
            raise input_error(path, f"expected 8 numbers (timestamp tx ty tz qx qy qz qw), got {len(tokens)}",
                              line=number)
        try:
            values = [float(t) for t in tokens]
        except ValueError:
            raise input_error(path, "expected 8 numbers (timestamp tx ty tz qx qy qz qw), "
                              "found a non-numeric token", line=number) from None
        if not all(math.isfinite(v) for v in values):
            raise input_error(path, "non-finite value", line=number)
        qx, qy, qz, qw = values[4:]
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if abs(norm - 1.0) > 1e-3:
            raise input_error(path, f"quaternion has norm {norm:.6g}, expected 1", line=number)
        if abs(qx) > 1e-3 * norm or abs(qy) > 1e-3 * norm:
            raise input_error(path, "rotation is not about z (qx, qy must be 0 for a planar pose)", line=number)
        if rows and values[0] < rows[-1][0]:
            raise input_error(path, "timestamp goes backwards", line=number)
        rows.append(values)
    if not rows:
        return np.zeros(0), np.zeros((0, 3))
    arr = np.array(rows, dtype=np.float64)
    poses = np.stack([arr[:, 1], arr[:, 2], quaternion_to_yaw(arr[:, 4:8])], axis=1)
    return arr[:, 0], poses
