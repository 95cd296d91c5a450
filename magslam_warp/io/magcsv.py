"""Magnetic CSV: a magnetometer with reference positions and no laser, as three CSV files.

The layout of the magnetic-aalto data set (Solin et al., IEEE T-RO 2018), one row per sample in
each file, the same number of rows in all three::

    S-time.csv   t                 time [s], non-decreasing
    S-loc.csv    x,y               reference position of the sensor [m] (motion capture)
    S-mag.csv    Bx,By,Bz          magnetic field [uT] in the fixed floor frame

Name the ``S-mag.csv`` file; the other two are found beside it (``S-loc.csv``, ``S-time.csv``).
Rows are comma-separated numbers; blank lines and lines starting with ``#`` are skipped. A
malformed row stops with one line naming the file and the line.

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
from pathlib import Path

import numpy as np

from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io._common import make_recording, motion_from_poses, parse_float
from magslam_warp.recording import Recording

HEADING_MIN_STEP_M = 0.01
"""Least displacement over the heading window [m] for the tangent to set the heading."""
SUFFIXES = ("-mag.csv", "-loc.csv", "-time.csv")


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


def read_rows(path: str | os.PathLike, columns: int) -> np.ndarray:
    """The rows of a CSV of ``columns`` numbers each, float64 (rows, columns).

    Raises:
        MagslamError: ``<file>:<line>: <what>`` for a row that is not ``columns`` finite numbers;
            ``<file>: ...`` when the file cannot be read or holds no row.
    """
    path = Path(path)
    try:
        fh = open(path, "r", encoding="utf-8", errors="strict", newline="")
    except OSError as exc:
        raise MagslamError(f"{path}: cannot read: {exc.strerror or exc}") from None
    rows: list[list[float]] = []
    with fh:
        try:
            for number, line in enumerate(fh, start=1):
                text = line.strip()
                if not text or text.startswith("#"):
                    continue
                parts = [p.strip() for p in text.split(",")]
                if len(parts) != columns:
                    raise input_error(path, f"expected {columns} comma-separated number(s), got {len(parts)}",
                                      line=number)
                try:
                    values = [parse_float(p) for p in parts]
                except ValueError:
                    raise input_error(path, f"not a number in {text[:60]!r}", line=number) from None
                if not all(np.isfinite(values)):
                    raise input_error(path, f"non-finite value in {text[:60]!r}", line=number)
                rows.append(values)
        except UnicodeDecodeError as exc:
            raise MagslamError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    if not rows:
        raise MagslamError(f"{path}: no rows")
    return np.asarray(rows, dtype=np.float64).reshape(-1, columns)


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
    time = read_rows(t_path, 1)[:, 0]
    loc = read_rows(loc_path, 2)
    mag = read_rows(mag_path, 3)
    if not (time.size == loc.shape[0] == mag.shape[0]):
        raise MagslamError(f"{mag_path}: {time.size} times, {loc.shape[0]} positions and {mag.shape[0]} "
                           "field rows; a sequence needs one of each per sample")
    back = np.flatnonzero(np.diff(time) < 0)
    if back.size:
        raise input_error(t_path, "time goes backwards", line=int(back[0]) + 2)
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

