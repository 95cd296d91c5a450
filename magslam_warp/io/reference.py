"""Reference poses kept beside a recording: ``NAME_ref.txt`` (one per scan) or a TUM trajectory.

Two layouts are read:

* **Index**: ``index timestamp x y theta`` per line, ``index`` the 0-based scan number of the
  recording (the layout of the Radish logs' ``NAME_ref.txt``: one line per ``FLASER``, in order).
  Poses are associated by scan index, so the file stays usable where the log's time stamps are not.
* **TUM**: ``timestamp tx ty tz qx qy qz qw`` per line (planar: the rotation is about z). Poses are
  associated by time: a scan takes the reference pose interpolated at its stamp, when a reference
  stamp lies within ``max_gap`` on each side. Where the recording's stamps had to be replaced
  (``metadata["time_repair"]`` is ``clock``) and the file has one pose per scan, they are
  associated by index instead, with a warning.

* **Corrected CARMEN log** (the published ``NAME.gfs.log`` / ``NAME-corrected.log`` beside a raw
  ``NAME.log``): its laser-line poses (or TRUEPOS), read by :func:`read_carmen`. With as many
  scans as the recording they are matched by index (their stamps must then agree within
  ``max_gap`` where both are usable); otherwise by time, as a TUM file.

Lines starting with ``#`` and blank lines are skipped. :func:`find_reference` picks
``NAME_ref.txt`` / ``NAME_ref.tum`` beside ``NAME_raw.log(.gz)`` (or ``NAME.log``).

Refused with a line naming the file: a SLAM-benchmark relations file (``*.relations``, Kuemmerle
et al. 2009: ``timestamp1 timestamp2 x y z roll pitch yaw``), which holds displacements between
pairs of scans, not poses (a line of one in a file of another name fails the quaternion check and
says what it looks like); a CARMEN log of raw odometry; comma-separated or other layouts.
"""

from __future__ import annotations

import dataclasses
import glob
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io._common import interpolate, is_number, line_fields, parse_float, read_input_bytes, text_lines
from magslam_warp.io.carmen import read_carmen
from magslam_warp.recording import Recording

REFERENCE_SUFFIXES = ("_ref.txt", "_ref.tum")
RELATIONS_SUFFIX = ".relations"
_CARMEN_MESSAGES = ("PARAM", "FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2", "RAWLASER1", "RAWLASER2", "ODOM",
                    "TRUEPOS", "SYNC")
DEFAULT_MAX_GAP_S = 1.0
"""Largest gap [s] between reference stamps that a time association interpolates over."""


@dataclass(frozen=True)
class ReferencePoses:
    """Reference poses associated with a recording's scans.

    Attributes:
        pose: (x [m], y [m], yaw [rad]) per recording step, shape (steps, 3), float64, NaN where
            the reference has no pose for that scan.
        association: ``"index"`` or ``"time"``: how rows were matched to scans.
        source: The file the poses came from.
    """

    pose: np.ndarray
    association: str
    source: str

    @property
    def matched(self) -> int:
        """Scans with a reference pose."""
        return int(np.all(np.isfinite(self.pose), axis=1).sum())


def find_reference(log: str | os.PathLike) -> Path | None:
    """``NAME_ref.txt`` or ``NAME_ref.tum`` beside ``NAME_raw.log(.gz)`` / ``NAME.log``, or None."""
    log = Path(log)
    name = log.name
    for ext in (".gz",):
        if name.lower().endswith(ext):
            name = name[: -len(ext)]
    stem = name.rsplit(".", 1)[0] if "." in name else name
    bases = [stem[: -len("_raw")]] if stem.endswith("_raw") else []
    bases.append(stem)
    for base in bases:
        for suffix in REFERENCE_SUFFIXES:
            candidate = log.with_name(base + suffix)
            if candidate.is_file():
                return candidate
    return None


def _rows(path: Path) -> list[tuple[int, list[float]]]:
    data = read_input_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise input_error(path, "not UTF-8 text (expected reference poses)") from None
    rows = []
    width = None
    for number, line in enumerate(text_lines(text), start=1):
        # at most 9 fields are split off: a line of millions of fields (a gzipped few KB) costs no
        # Python string per field
        tokens = line_fields(line, 8)
        if not tokens or tokens[0].startswith("#"):
            continue
        if len(tokens) > 8:
            more = len(line_fields(line)) if len(line) <= 4096 else None
            raise input_error(path, f"expected 5 numbers (index timestamp x y theta) or 8 (TUM: timestamp tx ty "
                                    f"tz qx qy qz qw), got {more or 'more than 8'}", line=number)
        if len(tokens) not in (5, 8):
            hint = {3: " (x y theta without a stamp or scan index cannot be matched to the scans)",
                    4: " ('timestamp x y theta'? give the scan index first, or write it as TUM)"}.get(len(tokens), "")
            if len(tokens) < 5 and "," in line:
                hint = " (fields separated by commas: a reference file separates them by spaces)"
            raise input_error(path, f"expected 5 numbers (index timestamp x y theta) or 8 (TUM: timestamp tx ty "
                                    f"tz qx qy qz qw), got {len(tokens)}{hint}", line=number)
        if width is not None and len(tokens) != width:
            raise input_error(path, f"{len(tokens)} numbers after lines of {width}", line=number)
        width = len(tokens)
        try:
            values = [parse_float(t) for t in tokens]
        except ValueError:
            bad = next(t for t in tokens if not is_number(t))
            raise input_error(path, f"expected numbers, got {bad[:40]!r}", line=number) from None
        if not all(math.isfinite(v) for v in values):
            raise input_error(path, "holds a non-finite value", line=number)
        rows.append((number, values))
    if not rows:
        raise input_error(path, "no reference poses found")
    return rows


def read_reference(path: str | os.PathLike, recording: Recording, *,
                   max_gap: float = DEFAULT_MAX_GAP_S) -> ReferencePoses:
    """Reference poses of ``recording``'s scans from ``path`` (index or TUM layout, see the module).

    Raises:
        MagslamError: ``<file>:<line>: ...`` for a malformed line, an index outside the
            recording or out of order, a non-planar quaternion, or no scan matched.
    """
    path = Path(path)
    if path.name.lower().endswith(RELATIONS_SUFFIX):
        raise MagslamError(f"{os.fspath(path)}: a SLAM-benchmark relations file (Kuemmerle et al. 2009: 'timestamp1 "
                           "timestamp2 x y z roll pitch yaw' per line) holds displacements between pairs of scans, "
                           "not poses; a reference needs poses ('index timestamp x y theta', TUM, or a corrected "
                           "CARMEN log)")
    if _is_carmen_log(path):
        return _carmen_reference(path, recording, max_gap)
    rows = _rows(path)
    steps = recording.step_count
    pose = np.full((steps, 3), np.nan)
    if len(rows[0][1]) == 5:
        last = -1
        for number, (index, _t, x, y, th) in rows:
            k = int(index)
            if k != index or not last < k < steps:
                raise input_error(path, f"scan index {index:g} must be an integer in ({last}, {steps}): increasing "
                                        f"and below the recording's {steps} scans", line=number)
            pose[k] = (x, y, th)
            last = k
        return ReferencePoses(pose, "index", os.fspath(path))
    t = np.empty(len(rows))
    ref = np.empty((len(rows), 3))
    for i, (number, (stamp, x, y, z, qx, qy, qz, qw)) in enumerate(rows):
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if abs(norm - 1.0) > 1e-3 or math.hypot(qx, qy) > 1e-3:
            # a relations line (t1 t2 x y z roll pitch yaw) of a planar run reads as qx = z = 0,
            # qy = roll = 0, qz = pitch = 0, qw = yaw, and tx = t2 >= t1
            looks = " (it looks like a SLAM-benchmark relations line 'timestamp1 timestamp2 x y z roll pitch yaw': " \
                    "displacements between scans, not poses)" if qx == qy == qz == 0 and x >= stamp else ""
            raise input_error(path, f"quaternion must be unit length and about z (planar poses expected){looks}",
                              line=number)
        if i and stamp < t[i - 1]:
            raise input_error(path, "time stamps go backwards", line=number)
        t[i], ref[i] = stamp, (x, y, 2.0 * math.atan2(qz, qw))
    if recording.metadata.get("time_repair") == "clock":
        if len(rows) != steps:
            raise MagslamError(f"{os.fspath(path)}: the recording's time stamps were replaced by a derived clock, "
                               f"so poses are matched by scan index, but the file has {len(rows)} poses for "
                               f"{steps} scans")
        warnings.warn(f"{os.fspath(path)}: the recording's time stamps are unusable; TUM poses matched by scan "
                      "index", stacklevel=2)
        return ReferencePoses(ref, "index", os.fspath(path))
    return _by_time(path, t, ref, recording, max_gap, "reference stamp")


def _by_time(path: Path, t: np.ndarray, poses: np.ndarray, recording: Recording, max_gap: float,
             what: str) -> ReferencePoses:
    """``poses`` stamped ``t``, interpolated to ``recording``'s scans (none farther than ``max_gap`` [s]
    from a stamp); an error naming ``what`` when no scan matches."""
    out = ReferencePoses(interpolate(t, poses, recording.time, angle_columns=(2,), max_gap=max_gap), "time",
                         os.fspath(path))
    if out.matched == 0:
        raise MagslamError(f"{os.fspath(path)}: no {what} within {max_gap:g} s of any scan (reference "
                           f"{t[0]:.3f} .. {t[-1]:.3f} s, recording {recording.time[0]:.3f} .. "
                           f"{recording.time[-1]:.3f} s)")
    return out


def _is_carmen_log(path: Path) -> bool:
    """Whether the first line that is not blank or a comment starts with a CARMEN message name."""
    head = read_input_bytes(path)[:65536]
    for line in head.splitlines():
        tokens = line.split()
        if tokens and not tokens[0].startswith(b"#"):
            return tokens[0].decode("latin-1") in _CARMEN_MESSAGES
    return False


def _carmen_reference(path: Path, recording: Recording, max_gap: float) -> ReferencePoses:
    """The poses of a corrected CARMEN log, matched to ``recording``'s scans (see the module)."""
    corrected = read_carmen(path)
    if corrected.pose is None:
        raise MagslamError(f"{os.fspath(path)}: a CARMEN log of raw odometry ({corrected.metadata['pose_source']}); "
                           "a reference needs a corrected log, whose laser-line poses are a SLAM solution")
    pose = corrected.pose.astype(np.float64)
    usable = "clock" not in (corrected.metadata.get("time_repair"), recording.metadata.get("time_repair"))
    if corrected.step_count == recording.step_count:
        if usable and recording.metadata.get("source") == "carmen":
            off = np.abs(corrected.time - recording.time)
            if float(off.max()) > max_gap:
                k = int(np.argmax(off))
                raise MagslamError(f"{os.fspath(path)}: {corrected.step_count} scans like the recording, but scan "
                                   f"{k} is at {corrected.time[k]:.3f} s against the recording's "
                                   f"{recording.time[k]:.3f} s: not the same scans")
        return ReferencePoses(pose, "index", os.fspath(path))
    if not usable:
        raise MagslamError(f"{os.fspath(path)}: {corrected.step_count} scans against the recording's "
                           f"{recording.step_count} and time stamps replaced by a derived clock: the poses cannot be "
                           "matched by index or by time")
    return _by_time(path, corrected.time, pose, recording, max_gap, "corrected pose")


def with_reference(recording: Recording, log: str | os.PathLike) -> Recording:
    """``recording`` with the reference poses found beside ``log`` (:func:`find_reference`) as its poses.

    A recording that has poses of its own (a simulator's ground truth, GTPOSE lines, a pose topic)
    keeps them; one without poses and without a reference file beside it is returned as it is.
    The poses get ``pose_kind="reference"`` and ``metadata["reference"]`` names the file and how its
    rows were matched, so that a sweep over a folder of real logs evaluates (and places its solvable
    hijack points) against the published poses, as ``eval`` does.

    Raises:
        MagslamError: The reference file beside ``log`` is malformed (see :func:`read_reference`).
    """
    if recording.pose is not None:
        return recording
    path = find_reference(log)
    if path is None:
        return recording
    ref = read_reference(path, recording)
    shown = f"{path.name} ({ref.association}, {ref.matched} of {recording.step_count} scans)"
    return dataclasses.replace(recording, pose=ref.pose.astype(np.float32), pose_kind="reference",
                               metadata={**recording.metadata, "reference": shown})


def is_reference_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is the reference file of a log beside it (``NAME_ref.txt`` next to ``NAME_raw.log``)."""
    path = Path(path)
    lower = path.name.lower()
    suffix = next((s for s in REFERENCE_SUFFIXES if lower.endswith(s)), None)
    if suffix is None:
        return False
    base = path.name[: -len(suffix)]
    for stem in (base + "_raw", base):
        for candidate in path.parent.glob(glob.escape(stem) + ".*"):
            found = find_reference(candidate) if candidate.is_file() and candidate != path else None
            if found is not None and found.resolve() == path.resolve():
                return True
    return False

