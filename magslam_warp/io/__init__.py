"""Recording formats: the paper's text log, MCAP (ROS 2 profile) and CARMEN logs.

One module per format, each with ``read_<format>(path, **options) -> Recording`` and
``write_<format>(recording, path)``. This package picks the module::

    rec = load_recording("run.mcap")                  # format from the extension or the content
    save_recording(rec, "run.txt")                     # atomic: temp file + rename
    convert_file("run.clf", "run.mcap")                # load + save, returns the Recording

Extensions: ``.txt`` / ``.mslog`` text, ``.mcap`` MCAP, ``.log`` / ``.clf`` CARMEN (also gzipped,
``.log.gz``, as public logs are published). Anything
else is sniffed: the MCAP magic bytes, then CARMEN message names (FLASER, ROBOTLASER1, ODOM,
PARAM, ...), then the text log's ``Laser`` / ``CTRMAG`` keywords.
"""

from __future__ import annotations

import inspect
import os
import re
import warnings
from pathlib import Path
from typing import Callable

from magslam_warp.errors import MagslamError
from magslam_warp.io._common import GZIP_MAGIC, gunzip_head, inner_suffix, is_gzip_name, open_input
from magslam_warp.io.carmen import read_carmen, write_carmen
from magslam_warp.io.magcsv import read_magnetic_csv
from magslam_warp.io.mcap_ros2 import read_mcap, write_mcap
from magslam_warp.io.summary import summarize
from magslam_warp.io.text import read_text, write_text
from magslam_warp.recording import Recording

FORMATS = ("text", "mcap", "carmen")
_LABELS = {"text": "the text log", "mcap": "MCAP", "carmen": "CARMEN"}
EXTENSIONS = {".txt": "text", ".mslog": "text", ".mcap": "mcap", ".log": "carmen", ".clf": "carmen"}
GZIP_FORMATS = ("carmen",)
"""Formats read gzipped (``NAME.log.gz``, as the Radish logs are published)."""
MCAP_MAGIC = b"\x89MCAP0\r\n"
_READERS: dict[str, Callable[..., Recording]] = {"text": read_text, "mcap": read_mcap, "carmen": read_carmen,
                                                 "magcsv": read_magnetic_csv}
READ_ONLY_FORMATS = ("magcsv",)
"""Formats that are read but not written (a magnetic CSV sequence: ``S-mag.csv`` + ``S-loc.csv`` + ``S-time.csv``)."""
_WRITERS: dict[str, Callable[[Recording, str | os.PathLike], None]] = {
    "text": write_text, "mcap": write_mcap, "carmen": write_carmen}
_CARMEN_LINE = re.compile(rb"^(FLASER|RLASER|ROBOTLASER[12]|ODOM|TRUEPOS|PARAM|RAWLASER[1-4])\s", re.M)
_TEXT_LINE = re.compile(rb"^\s*(Laser|LASER|CTRMAG)\s", re.M)
_OTHER_CONTAINERS = (
    (b"BZh", "a bzip2 file (only gzip is read): decompress it first (bunzip2)"),
    (b"\xfd7zXZ\x00", "an xz file (only gzip is read): decompress it first (unxz)"),
    (b"\x28\xb5\x2f\xfd", "a zstd file (only gzip is read): decompress it first (unzstd)"),
    (b"PK\x03\x04", "a zip archive: extract the recording from it first"),
    (b"#ROSBAG V", "a ROS 1 bag; convert it to a ROS 2 MCAP first (e.g. rosbags-convert)"),
    (b"SQLite format 3\x00", "an SQLite file (a rosbag2 .db3 bag?); convert it to MCAP first "
                              "(ros2 bag convert)"),
)
"""Files that are none of the formats but whose first bytes say what they are (the message says so)."""

__all__ = ["FORMATS", "load_recording", "save_recording", "detect_format", "convert_file", "summarize",
           "reader_options", "parse_reader_options", "dropped_fields", "refuse_same_file",
           "read_text", "write_text", "read_mcap", "write_mcap", "read_carmen", "write_carmen", "read_magnetic_csv"]


def _check_format(format: str, *, reading: bool = False) -> str:
    known = FORMATS + (READ_ONLY_FORMATS if reading else ())
    if format not in known:
        raise MagslamError(f"unknown format {format!r}; expected one of {', '.join(known)}")
    return format


def format_from_extension(path: str | os.PathLike) -> str | None:
    """The format that the file name's extension names (``run.log.gz`` names CARMEN), or None."""
    if is_gzip_name(path):
        fmt = EXTENSIONS.get(inner_suffix(path))
        return fmt if fmt in GZIP_FORMATS else None
    return EXTENSIONS.get(Path(path).suffix.lower())


def detect_format(path: str | os.PathLike) -> str:
    """The format of an existing file: by extension, else by sniffing its first 64 KiB.

    Raises:
        MagslamError: The file cannot be read or looks like none of the formats.
    """
    with open_input(path) as fh:  # a FIFO or a folder is refused before it is opened
        by_ext = format_from_extension(path)
        if by_ext is not None:
            return by_ext
        if Path(path).name.lower().endswith("-mag.csv"):
            return "magcsv"
        try:
            head = fh.read(65536)
        except OSError as exc:
            raise MagslamError(f"{os.fspath(path)}: cannot read: {exc.strerror or exc}") from None
    if not head:
        raise MagslamError(f"{os.fspath(path)}: empty file (0 bytes); a recording holds at least one scan")
    if head.startswith(GZIP_MAGIC):
        if _CARMEN_LINE.search(gunzip_head(head, 65536)):
            return "carmen"
        raise MagslamError(f"{os.fspath(path)}: a gzip file that holds no CARMEN log (only CARMEN logs "
                           "are read gzipped)")
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if _CARMEN_LINE.search(head):
        return "carmen"
    if _TEXT_LINE.search(head):
        return "text"
    for magic, what in _OTHER_CONTAINERS:
        if head.startswith(magic):
            raise MagslamError(f"{os.fspath(path)}: {what}")
    raise MagslamError(f"{os.fspath(path)}: unknown format (expected MCAP magic, CARMEN messages or "
                       f"Laser/CTRMAG lines); name it with format=")


def load_recording(path: str | os.PathLike, *, format: str | None = None, **options) -> Recording:
    """Read a recording.

    Args:
        path: The file.
        format: ``"text"``, ``"mcap"`` or ``"carmen"``; None detects it (:func:`detect_format`).
        **options: Passed to the format's reader (e.g. ``scan_topic=`` for MCAP).

    Raises:
        MagslamError: ``<file>:<place>: <what was expected>`` for malformed input.
    """
    if not os.path.lexists(path):
        raise MagslamError(f"{os.fspath(path)}: no such file")
    open_input(path).close()  # a regular file, readable (a FIFO would block the reader)
    fmt = detect_format(path) if format is None else _check_format(format, reading=True)
    known = reader_options(fmt)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise MagslamError(f"{os.fspath(path)}: unknown {fmt} reader option(s) {', '.join(unknown)}; "
                           f"expected {', '.join(known) or 'none'}")
    rec = _READERS[fmt](path, **options)
    rec.metadata.setdefault("format", fmt)
    return rec


def reader_options(format: str) -> dict[str, object]:
    """The options a format's reader takes, with their defaults."""
    params = inspect.signature(_READERS[_check_format(format, reading=True)]).parameters.values()
    return {p.name: p.default for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY}


def split_option(pair: str) -> tuple[str, str] | None:
    """``" scan-topic = /front/scan"`` -> ``("scan_topic", "/front/scan")``; None without ``=`` or a key.

    One rule for every KEY=VALUE option of the command line (reader options, ``--set``): the key
    stripped, dashes read as underscores, the value stripped.
    """
    key, sep, value = pair.partition("=")
    key = key.strip().replace("-", "_")
    return (key, value.strip()) if sep and key else None


def parse_reader_options(format: str, pairs: list[str]) -> dict[str, object]:
    """``["scan_topic=/front/scan", "mag_max_gap=1"]`` -> reader options, typed like their defaults.

    Raises:
        MagslamError: A pair without ``=``, an option the reader does not take, or a number that is not one.
    """
    known = reader_options(format)
    out: dict[str, object] = {}
    for pair in pairs:
        key, value = split_option(pair) or ("", "")
        if not key:
            raise MagslamError(f"reader option {pair!r}: expected KEY=VALUE")
        if key not in known:
            raise MagslamError(f"unknown {format} reader option {key!r}; expected {', '.join(known) or 'none'}")
        if isinstance(known[key], float):
            try:
                out[key] = float(value)
            except ValueError:
                raise MagslamError(f"reader option {key}: {value!r} is not a number") from None
        else:
            out[key] = value
    return out


def save_recording(recording: Recording, path: str | os.PathLike, *, format: str | None = None) -> None:
    """Write a recording atomically; the format comes from ``format`` or the extension of ``path``."""
    fmt = format_from_extension(path) if format is None else _check_format(format)
    if fmt is None:
        raise MagslamError(f"{os.fspath(path)}: cannot tell the output format from the extension "
                           f"(use .txt/.mslog, .mcap, .log/.clf, or name the format)")
    _WRITERS[fmt](recording, path)


def dropped_fields(recording: Recording, format: str) -> list[str]:
    """What of ``recording`` a file in ``format`` cannot hold (empty when nothing is lost).

    MCAP has no compass (the reader leaves it NaN) and no dt[0] (the first step's dt is 0 on
    read: the stamps hold only differences); CARMEN also has no magnetometer; the text log has no
    laser offset (CARMEN carries it in a PARAM, MCAP in /tf_static). No writer carries odometry
    gaps (``Recording.unobserved_motion``, what the CARMEN reader infers from a stream of ODOM
    messages that stops): the CARMEN writer puts one
    ODOM at each scan, which reads back as odometry without gaps. Only CARMEN carries the
    odometry's exact increments (``Recording.odometry``: its laser lines' odometry poses); the text
    and MCAP formats hold the control's arcs.
    """
    fmt = _check_format(format)
    lost = []
    if fmt == "carmen" and recording.has_mag:
        lost.append("magnetometer")
    if fmt == "text" and recording.laser_offset:
        lost.append("laser offset")
    if fmt in ("mcap", "carmen"):
        if recording.has_compass:
            lost.append("compass")
        if recording.step_count and recording.control[0, 0] != 0:
            lost.append("dt[0]")
    if recording.unobserved_motion.any():
        lost.append("odometry gaps")
    if fmt in ("text", "mcap") and recording.odometry is not None:
        lost.append("odometry increments")
    return lost


def refuse_same_file(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Refuse an output that is the input itself (the same path, a symbolic or a hard link to it).

    Raises:
        MagslamError: ``<dst>: is the input <src>; write the output to another file``.
    """
    try:
        same = os.path.exists(dst) and os.path.samefile(src, dst)
    except OSError:
        same = False
    if same or (not os.path.exists(dst) and os.path.abspath(src) == os.path.abspath(dst)):
        raise MagslamError(f"{os.fspath(dst)}: is the input {os.fspath(src)}; write the output to another file")


def convert_file(src: str | os.PathLike, dst: str | os.PathLike, *, format: str | None = None,
                 src_format: str | None = None, **options) -> Recording:
    """Read ``src`` and write it to ``dst``; returns the recording that was converted.

    When the output format cannot hold some of the data (:func:`dropped_fields`), one
    ``UserWarning`` ``<dst>: <format> does not hold <fields>; dropped`` says so after the file is
    written (the CLI prints it as ``magslam-warp: warning: ...``).

    Other outputs (for example a raw-sensor Foxglove MCAP) can be written from the returned
    recording by the caller.
    """
    refuse_same_file(src, dst)
    rec = load_recording(src, format=src_format, **options)
    save_recording(rec, dst, format=format)
    fmt = format_from_extension(dst) if format is None else format
    lost = dropped_fields(rec, fmt)
    if lost:
        warnings.warn(f"{os.fspath(dst)}: {_LABELS[fmt]} does not hold {', '.join(lost)}; dropped", stacklevel=2)
    return rec
