"""Hostile files: what a reader allocates is bounded by what the file really holds, decompression by
what the chunk record declares, and every refusal is one MagslamError line naming the file and place.

Memory is checked with tracemalloc (NumPy and Python allocations are both traced), never by timing.
"""

from __future__ import annotations

import struct
import tracemalloc
import zlib

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io.mcap_ros2 import read_mcap

MAGIC = b"\x89MCAP0\r\n"
MIB = 1 << 20


def _peak(func, *args, **kwargs):
    """(result or exception, peak traced bytes) of one call."""
    tracemalloc.start()
    try:
        try:
            out = func(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - the caller asserts on it
            out = exc
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# --- hand-built MCAP records --------------------------------------------------------------------
def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _chunk(records: bytes, *, compression: str, uncompressed_size: int, crc: int = 0) -> bytes:
    body = struct.pack("<QQQI", 0, 0, uncompressed_size, crc) + _string(compression)
    return _record(0x06, body + struct.pack("<Q", len(records)) + records)


def _mcap(*records: bytes) -> bytes:
    header = _record(0x01, _string("ros2") + _string("test"))
    footer = _record(0x02, struct.pack("<QQI", 0, 0, 0))
    return MAGIC + header + b"".join(records) + footer + MAGIC


def _xxh32(data: bytes, seed: int = 0) -> int:
    """XXH32 (the lz4 frame header checksum), for inputs under 16 bytes."""
    p2, p3, p4, p5 = 2246822519, 3266489917, 668265263, 374761393
    mask = 0xFFFFFFFF
    assert len(data) < 16
    h = (seed + p5 + len(data)) & mask
    i = 0
    while i + 4 <= len(data):
        h = (h + struct.unpack_from("<I", data, i)[0] * p3) & mask
        h = (((h << 17) | (h >> 15)) & mask) * p4 & mask
        i += 4
    for b in data[i:]:
        h = (h + b * p5) & mask
        h = (((h << 11) | (h >> 21)) & mask) * 2654435761 & mask
    h ^= h >> 15
    h = h * p2 & mask
    h ^= h >> 13
    h = h * p3 & mask
    return h ^ (h >> 16)


def _lz4_frame(payload: bytes, content_size: int) -> bytes:
    """An lz4 frame whose header declares ``content_size`` and that holds ``payload`` (one raw block)."""
    descriptor = bytes([0b01101000, 0b01110000]) + struct.pack("<Q", content_size)  # v1, indep., size; 4 MB
    header = struct.pack("<I", 0x184D2204) + descriptor + bytes([(_xxh32(descriptor) >> 8) & 0xFF])
    return header + struct.pack("<I", 0x80000000 | len(payload)) + payload + b"\0\0\0\0"


def _zstd_frame(payload: bytes, content_size: int) -> bytes:
    """A zstd frame whose header declares ``content_size`` and that holds ``payload`` (one raw block)."""
    header = struct.pack("<I", 0xFD2FB528) + bytes([0b11000000, 7 << 3]) + struct.pack("<Q", content_size)
    block = (len(payload) << 3) | 1  # last block, raw
    return header + block.to_bytes(3, "little") + payload


def _message_records(n: int = 1) -> bytes:
    """``n`` Message records on channel 1 (no Channel record: reading them is an error at their place)."""
    return b"".join(_record(0x05, struct.pack("<HIQQ", 1, k, k, k) + b"abcd") for k in range(n))


@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_a_frame_header_declaring_a_terabyte_costs_only_what_the_chunk_record_declares(tmp_path, codec):
    inner = _message_records(3)
    frame = (_zstd_frame if codec == "zstd" else _lz4_frame)(inner + bytes(4096), 1 << 40)
    path = tmp_path / f"{codec}.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression=codec, uncompressed_size=len(inner))))
    err, peak = _peak(read_mcap, path)
    assert isinstance(err, MagslamError), repr(err)
    assert str(err).startswith(f"{path}: record 2 at byte 33: ") and "\n" not in str(err)
    assert "does not decompress" in str(err) or f"more than the {len(inner)} bytes" in str(err)
    assert peak < 4 * MIB


@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_a_chunk_that_decompresses_to_more_than_declared_stops_one_byte_past_it(tmp_path, codec):
    inner = _message_records(3)
    payload = inner + bytes(100_000)
    frame = (_zstd_frame if codec == "zstd" else _lz4_frame)(payload, len(payload))
    path = tmp_path / f"{codec}.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression=codec, uncompressed_size=len(inner))))
    with pytest.raises(MagslamError, match=rf"{codec}\.mcap: record 2 at byte 33: chunk decompresses to more than "
                                           rf"the {len(inner)} bytes its record declares"):
        read_mcap(path)


@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_a_chunk_that_decompresses_to_less_than_declared_names_both_sizes(tmp_path, codec):
    inner = _record(0x80, b"private") * 5  # records a reader skips: the sizes are the only fault
    frame = (_zstd_frame if codec == "zstd" else _lz4_frame)(inner, len(inner))
    path = tmp_path / "short.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression=codec, uncompressed_size=len(inner) + 1000)))
    with pytest.raises(MagslamError, match=rf"short\.mcap: record 2 at byte 33: chunk decompresses to "
                                           rf"{len(inner)} bytes, not the {len(inner) + 1000} bytes"):
        read_mcap(path)


def _zstd_zeros(total: int) -> bytes:
    """A zstd frame of ``total`` zero bytes as RLE blocks of 128 KiB: 4 bytes per block."""
    block = 1 << 17
    assert total % block == 0
    header = struct.pack("<I", 0xFD2FB528) + bytes([0b11000000, 7 << 3]) + struct.pack("<Q", total)
    count = total // block
    rle = lambda last: ((block << 3) | (1 << 1) | last).to_bytes(3, "little") + b"\0"  # noqa: E731
    return header + rle(0) * (count - 1) + rle(1)


def test_a_64_kb_chunk_of_2_gib_of_zeros_fails_at_its_first_record_within_a_piece(tmp_path):
    from magslam_warp.io.mcap_ros2 import MAX_CHUNK_BYTES

    frame = _zstd_zeros(MAX_CHUNK_BYTES)
    assert len(frame) < 70_000
    path = tmp_path / "bomb.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression="zstd", uncompressed_size=MAX_CHUNK_BYTES)))
    err, peak = _peak(read_mcap, path)
    assert isinstance(err, MagslamError), repr(err)
    assert "(chunk record 1 at chunk byte 0): record opcode 0x00 inside a chunk" in str(err)
    assert peak < 8 * MIB  # one decompressed piece, not the 2 GiB the chunk declares


def test_a_valid_record_then_zeros_fails_at_the_second_record_within_a_piece(tmp_path):
    first = _record(0x80, b"private")
    zeros = _zstd_zeros(1 << 27)
    import zstandard

    frame = zstandard.ZstdCompressor().compress(first) + zeros  # two frames: read across them
    path = tmp_path / "bomb2.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression="zstd", uncompressed_size=len(first) + (1 << 27))))
    err, peak = _peak(read_mcap, path)
    assert isinstance(err, MagslamError), repr(err)
    assert f"(chunk record 2 at chunk byte {len(first)}): record opcode 0x00" in str(err)
    assert peak < 8 * MIB


def test_a_chunk_of_zeros_fails_at_its_first_record_without_scanning_it(tmp_path):
    import zstandard

    zeros = bytes(8 * MIB)
    frame = zstandard.ZstdCompressor().compress(zeros)
    path = tmp_path / "zeros.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression="zstd", uncompressed_size=len(zeros))))
    with pytest.raises(MagslamError, match=r"zeros\.mcap: record 2 at byte 33 \(chunk record 1 at chunk byte 0\): "
                                           r"record opcode 0x00 inside a chunk"):
        read_mcap(path)


# --- declared counts ---------------------------------------------------------------------------
def _scan_file(path, scans: int, beams: int, *, statistics: bool) -> None:
    """A zstd-chunked MCAP of ``scans`` LaserScans of ``beams`` equal ranges, plus still odometry."""
    from mcap.writer import Writer

    from magslam_warp.ros2 import cdr
    from magslam_warp.ros2.msgdefs import full_definition

    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=8 * MIB, use_statistics=statistics, use_summary_offsets=statistics)
        w.start(profile="ros2", library="test")

        def channel(topic, schema):
            sid = w.register_schema(schema, "ros2msg", full_definition(schema).encode())
            return w.register_channel(topic, "cdr", sid)
        scan, odom = channel("/scan", "sensor_msgs/msg/LaserScan"), channel("/odom", "nav_msgs/msg/Odometry")
        ranges = np.full(beams, 2.5, np.float32)
        for k in range(scans):
            t = (100 + k) * 10**9
            w.add_message(scan, t, cdr.laser_scan(t, "laser", -1, 1, 2 / (beams - 1), 0.1, 0, 5, ranges), t)
            w.add_message(odom, t, cdr.odometry(t, "odom", "base_link", (0, 0, 0), 0, 0), t)
        w.finish()


def test_a_huge_scan_without_statistics_allocates_about_its_own_size(tmp_path):
    beams = 1_000_000
    path = tmp_path / "wide.mcap"
    _scan_file(path, 1, beams, statistics=False)
    assert path.stat().st_size < 64 * 1024  # the ranges compress: the file is far smaller than the scan
    rec, peak = _peak(read_mcap, path)
    assert not isinstance(rec, Exception), repr(rec)
    assert rec.ranges.shape == (1, beams)
    decoded = rec.ranges.nbytes
    assert peak < 6 * decoded  # chunk + its message + the row block + the final array, not 8192 rows


def test_many_wide_scans_peak_at_a_few_times_the_decoded_arrays(tmp_path):
    scans, beams = 48, 50_000
    path = tmp_path / "wide.mcap"
    _scan_file(path, scans, beams, statistics=True)
    rec, peak = _peak(read_mcap, path)
    assert not isinstance(rec, Exception), repr(rec)
    np.testing.assert_array_equal(rec.ranges, np.full((scans, beams), 2.5, np.float32))
    assert peak < 3.5 * rec.ranges.nbytes  # no 8-bytes-per-message-byte index array for the batch decode


def test_an_unannounced_scan_count_grows_blocks_geometrically(tmp_path):
    from magslam_warp.io.mcap_ros2 import BLOCK_BYTES, _Scans

    scans = _Scans(beams=1000, fields=(), first_rows=0)
    for _ in range(100):
        scans.row()[:] = 1.0
        scans.stamps.append(0.0)
    sizes = [b.shape[0] for b in scans.blocks]
    assert sizes[0] == 1 and all(b <= a for a, b in zip(np.cumsum(sizes), sizes[1:]))
    assert sum(sizes) <= 2 * 100
    assert max(sizes) * 4 * 1000 <= BLOCK_BYTES
    assert scans.ranges().shape == (100, 1000)


def test_crc_is_checked_on_the_bounded_output(tmp_path):
    inner = _message_records(2)
    frame = _zstd_frame(inner, len(inner))
    path = tmp_path / "crc.mcap"
    path.write_bytes(_mcap(_chunk(frame, compression="zstd", uncompressed_size=len(inner),
                                  crc=zlib.crc32(inner) ^ 1)))
    with pytest.raises(MagslamError, match=r"crc\.mcap: record 2 at byte 33: chunk CRC mismatch"):
        read_mcap(path)


# --- the text log -----------------------------------------------------------------------------
def test_a_text_log_with_one_huge_scan_never_keeps_readings_as_strings(tmp_path):
    from magslam_warp.io.text import read_text

    beams = 1_000_000
    path = tmp_path / "wide.txt"
    path.write_text(f"Laser {beams} " + "1 " * (beams - 1) + "2\nCTRMAG 0.1 0 0 0 0 0\n")
    size = path.stat().st_size
    rec, peak = _peak(read_text, path)
    assert not isinstance(rec, Exception), repr(rec)
    assert rec.ranges.shape == (1, beams) and rec.ranges[0, -1] == 2 and rec.ranges[0, 0] == 1
    # the line (read, decoded), the float32 pieces and the arrays of the Recording (ranges and the
    # beam angles, built through float64): under 3x the output; with every reading a Python string
    # it was over 5x
    assert peak < 3 * (rec.ranges.nbytes + rec.beam_angles.nbytes), (peak, size)


def test_a_declared_count_larger_than_the_readings_costs_nothing(tmp_path):
    from magslam_warp.io.text import read_text

    path = tmp_path / "liar.txt"
    path.write_text("Laser 999999999999 1 2\n" + "3 " * 10_000 + "\nCTRMAG 0.1 0 0 0 0 0\n")
    err, peak = _peak(read_text, path, short_scans="pad")
    assert isinstance(err, MagslamError) and "declares 999999999999 readings but only 10002 came" in str(err)
    assert peak < 2 * MIB


# --- every refusal names the place -------------------------------------------------------------
def _bag(path, *, fields=(-1, 1, 0.5, 0, 0.1, 0, 5), twist=(0.2, 0.0), mag=None, scans=3):
    """An MCAP of ``scans`` 5-beam LaserScans with ``fields`` (angle_min, angle_max, angle_increment,
    time_increment, scan_time, range_min, range_max), Odometry with ``twist`` and optional MagneticField."""
    from mcap.writer import Writer

    from magslam_warp.ros2 import cdr
    from magslam_warp.ros2.msgdefs import full_definition

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")

        def channel(topic, schema):
            return w.register_channel(topic, "cdr", w.register_schema(schema, "ros2msg", full_definition(schema).encode()))
        scan, odom = channel("/scan", "sensor_msgs/msg/LaserScan"), channel("/odom", "nav_msgs/msg/Odometry")
        magc = channel("/imu/mag", "sensor_msgs/msg/MagneticField") if mag is not None else None
        a_min, a_max, inc, _ti, scan_time, r_min, r_max = fields
        for k in range(scans):
            t = (100 + k) * 10**9
            w.add_message(scan, t, cdr.laser_scan(t, "laser", a_min, a_max, inc, scan_time, r_min, r_max,
                                                  np.full(5, 1.5, np.float32)), t)
            w.add_message(odom, t, cdr.odometry(t, "odom", "base_link", (0, 0, 0),
                                                twist[0] if k == 1 else 0.1, twist[1]), t)
            if magc is not None:
                w.add_message(magc, t, cdr.magnetic_field(t, "laser", mag if k == 2 else (0, 0, 0)), t)
        w.finish()


@pytest.mark.parametrize("kwargs, message", [
    ({"fields": (-1, 1, 0.0, 0, 0.1, 0, 5)}, r"record \d+ at byte \d+: LaserScan on /scan \(its first scan\): "
                                              r"angle_min -1\.0 \+ k \* angle_increment 0\.0 must give finite, "
                                              r"increasing beam angles"),
    ({"fields": (-1, 1, float("nan"), 0, 0.1, 0, 5)}, r"LaserScan on /scan \(its first scan\): angle_min -1\.0 "
                                                       r"\+ k \* angle_increment nan"),
    ({"fields": (-1, 1, 0.5, 0, 0.1, 5, 5)}, r"record \d+ at byte \d+: LaserScan on /scan \(its first scan\): need "
                                              r"0 <= range_min < range_max \[m\], got 5\.0, 5\.0"),
    ({"twist": (float("nan"), 0)}, r"bag\.mcap: message 1 on /odom \(stamp 101\.000000000 s, in stamp order\): "
                                   r"twist linear\.x nan is not finite"),
    ({"twist": (0.1, 1e39)}, r"message 0 on /odom .*: twist angular\.z 1e\+39 does not fit float32"),
    ({"mag": (1e33, 0, 0)}, r"message 2 on /imu/mag .*: magnetic_field\.x 1e\+33 does not fit float32 \[uT\]"),
])
def test_bad_values_in_messages_are_errors_at_their_message(tmp_path, kwargs, message):
    path = tmp_path / "bag.mcap"
    _bag(path, **kwargs)
    with pytest.raises(MagslamError, match=message) as info:
        read_mcap(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_a_broken_schema_prints_nothing_of_its_own(tmp_path, capfd):
    from mcap.writer import Writer

    with open(tmp_path / "be.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/LaserScan", "ros2msg", b"std_msgs/Header header\nfloat32[] ranges\n"
                                                                         b"bad-type!! field\n")
        cid = w.register_channel("/scan", "cdr", sid)
        w.add_message(cid, 1, b"\x00\x00\x00\x00" + bytes(40), 1)  # big-endian CDR: the generic decoder
        w.finish()
    with pytest.raises(MagslamError, match=r"be\.mcap: record \d+ at byte \d+.*cannot parse the "
                                           r"sensor_msgs/msg/LaserScan schema"):
        read_mcap(tmp_path / "be.mcap")
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == ""


@pytest.mark.parametrize("field", ["mag", "compass"])
def test_an_infinite_magnetometer_or_compass_is_never_written(tmp_path, field):
    import dataclasses

    from io_fixtures import make_recording
    from magslam_warp.io import save_recording

    rec = make_recording(steps=6, hijack_at=())
    values = getattr(rec, field).copy()
    values[3] = np.inf
    object.__setattr__(rec, field, values)  # replaced after validation, as a library user could
    with pytest.raises(MagslamError, match=rf"out\.txt: cannot write: Recording: {field} holds an infinite value "
                                           rf"at step 3"):
        save_recording(rec, tmp_path / "out.txt")
    assert not (tmp_path / "out.txt").exists()
    with pytest.raises(MagslamError, match=f"{field} holds an infinite value at step 3"):
        dataclasses.replace(rec)


# --- random damage: a Recording or one MagslamError line, never anything else ----------------------
def _mutated_reads(tmp_path, compression: str):
    import warnings

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from io_fixtures import make_recording
    from magslam_warp.io.mcap_ros2 import write_mcap

    clean = tmp_path / f"clean-{compression}.mcap"
    write_mcap(make_recording(steps=20, beams=7, ns_time=True, dt_from_time=True), clean,
               compression=compression, chunk_size=600)
    data = clean.read_bytes()
    path = tmp_path / f"m-{compression}.mcap"

    @settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.lists(st.tuples(st.integers(0, len(data) - 1), st.integers(0, 255)), min_size=1, max_size=6),
           st.integers(len(data) // 2, len(data)))
    def check(flips, cut):
        raw = bytearray(data)
        for at, value in flips:
            raw[at] = value
        path.write_bytes(bytes(raw[:cut]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                read_mcap(path)
            except MagslamError as exc:
                assert "\n" not in str(exc) and str(exc).startswith(str(path)), str(exc)
    check()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_randomly_damaged_mcap_files_end_in_a_recording_or_one_error_line(tmp_path, compression):
    _mutated_reads(tmp_path, compression)


@pytest.mark.parametrize("name, definition, payload", [
    # a LaserScan definition without the fields a LaserScan has (parsed and decoded without error)
    ("sensor_msgs/msg/LaserScan", b"int32 x\n", struct.pack(">i", 5)),
    ("sensor_msgs/msg/LaserScan", b"string s\n", struct.pack(">I", 2) + b"a\x00"),
    # an Odometry definition whose header has no stamp
    ("nav_msgs/msg/Odometry", b"pkg/Head header\n================\nMSG: pkg/Head\nint32 seq\n", struct.pack(">i", 1)),
    # a hijack Header whose stamp is text
    ("std_msgs/msg/Header", b"string stamp\n", struct.pack(">I", 2) + b"a\x00"),
])
def test_a_schema_without_the_fields_of_its_name_is_an_error_at_its_message(tmp_path, name, definition, payload):
    """Big-endian CDR goes through the generic decoder, which builds whatever the file's schema
    declares: a definition under a known name that lacks that message's fields (or holds text
    where numbers belong) is one MagslamError at the message, never an AttributeError or TypeError
    traceback."""
    from mcap.writer import Writer

    topic = {"nav_msgs/msg/Odometry": "/odom", "std_msgs/msg/Header": "/magslam/hijack"}.get(name, "/scan")
    with open(tmp_path / "bogus.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name, "ros2msg", definition)
        cid = w.register_channel(topic, "cdr", sid)
        for k in range(3):
            w.add_message(cid, k + 1, b"\x00\x00\x00\x00" + payload, k + 1)      # CDR_BE encapsulation
        w.finish()
    with pytest.raises(MagslamError, match=rf"bogus\.mcap: record \d+ at byte \d+.*undecodable message on "
                                           rf"{topic}: the {name} schema"):
        read_mcap(tmp_path / "bogus.mcap")
