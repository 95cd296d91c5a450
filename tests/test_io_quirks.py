"""Real-world quirks and hostile files that the readers got wrong (session 10's input probe).

Each test is a few bytes in the shape a real tool writes (``cat a.gz b.gz``, a cp1252 host name or
spreadsheet header, a driver that never stamps its scans, a ROS 1 bag converted to MCAP) or a
hostile one (a gzipped line of twenty million readings), and asserts what the reader must make of
it: the same recording as the clean file, or one ``MagslamError`` line naming the file and place.
"""

from __future__ import annotations

import bz2
import gzip
import lzma
import tracemalloc
import warnings

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io import detect_format, load_recording, save_recording
from magslam_warp.io.carmen import MAX_LINE_CHARS, read_carmen
from magslam_warp.io.magcsv import read_magnetic_csv
from magslam_warp.io.mcap_ros2 import read_mcap
from magslam_warp.recording import Recording


def carmen_log(scans: int = 6, host: str = "nohost") -> str:
    """ODOM + FLASER lines of a robot driving along +x (5 readings a scan)."""
    lines = []
    for k in range(scans):
        t = 1.0 + 0.2 * k
        lines.append(f"ODOM {0.1 * k:.3f} 0 0 0.5 0 0 {t - 0.1:.3f} {host} {t - 0.1:.3f}")
        lines.append(f"FLASER 5 2 2.5 3 2.5 2 {0.1 * k:.3f} 0 0 {0.1 * k:.3f} 0 0 {t:.3f} {host} {t:.3f}")
    return "\n".join(lines) + "\n"


def _write(path, text: str):
    path.write_text(text)
    return path


def quiet(read, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read(*args, **kwargs)


# --- gzip -----------------------------------------------------------------------------------------
def test_a_concatenation_of_gzip_members_is_refused_not_cut_to_its_first(tmp_path):
    # `cat day1.log.gz day2.log.gz > all.log.gz` is a valid gzip file (gunzip joins the members);
    # the reader read the first member only and silently dropped the rest of the log
    text = carmen_log(6).encode()
    half = text.index(b"ODOM", len(text) // 2)
    first = gzip.compress(text[:half])
    path = tmp_path / "all.log.gz"
    path.write_bytes(first + gzip.compress(text[half:]))
    with pytest.raises(MagslamError, match=rf"all\.log\.gz: the gzip stream ends at byte {len(first)}, followed by "
                                           r"another gzip member \(a concatenation of \.gz files\): gunzip it"):
        load_recording(path)
    one = tmp_path / "one.log.gz"
    one.write_bytes(gzip.compress(text))
    assert quiet(load_recording, one).step_count == 6


def test_bytes_after_the_gzip_stream_are_an_error(tmp_path):
    # the trailer read is then not the stream's: it no longer caps the inflated size either
    path = tmp_path / "padded.log.gz"
    path.write_bytes(gzip.compress(carmen_log().encode()) + b"\x07" * 8)
    with pytest.raises(MagslamError, match=r"padded\.log\.gz: the gzip stream ends at byte \d+, followed by 8 bytes "
                                           r"that are not gzip data"):
        load_recording(path)


def test_a_gzipped_line_of_millions_of_readings_costs_what_its_text_costs(tmp_path):
    # 1.4 MB of '0 ' that gzips to 1.5 KB: splitting it into Python strings cost ~60 bytes a
    # reading (the 40 KB version of this file, 20 million readings, took 950 MB); a line longer
    # than MAX_LINE_CHARS is refused at its line before it is split
    n = MAX_LINE_CHARS // 2 + 1000
    body = b"FLASER %d " % n + b"0 " * n + b"0 0 0 0 0 0 1 nohost 1\n"
    path = tmp_path / "bomb.log.gz"
    path.write_bytes(gzip.compress(body))
    tracemalloc.start()
    try:
        with pytest.raises(MagslamError, match=rf"bomb\.log\.gz:1: line of {len(body) - 1} characters, longer than "
                                               rf"the {MAX_LINE_CHARS} read"):
            read_carmen(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 6 * len(body), peak      # the bytes, their text and its line (was ~40x: 60 MB)


def test_a_writer_never_writes_a_line_the_reader_refuses(tmp_path):
    beams = MAX_LINE_CHARS // 7
    rng = np.random.default_rng(0)
    rec = Recording(time=np.array([0.0]), range_min=0.0, ranges=rng.uniform(1, 9, (1, beams)).astype(np.float32),
                    beam_angles=np.linspace(-1.5, 1.5, beams).astype(np.float32), range_max=10.0, no_return=10.0,
                    control=np.zeros((1, 3), np.float32))
    with pytest.raises(MagslamError, match=rf"wide\.log: cannot write: the FLASER line of step 0 has \d+ characters, "
                                           rf"more than the {MAX_LINE_CHARS} a CARMEN reader takes"):
        save_recording(rec, tmp_path / "wide.log")
    assert list(tmp_path.iterdir()) == []


def test_a_carmen_log_named_gz_is_written_gzipped(tmp_path):
    # before, `convert run.txt out.log.gz` wrote plain text under a .gz name (gunzip refused it)
    rec = quiet(read_carmen, _write(tmp_path / "in.log", carmen_log()))
    save_recording(rec, tmp_path / "out.log")
    save_recording(rec, tmp_path / "out.log.gz")
    packed = (tmp_path / "out.log.gz").read_bytes()
    assert packed[:2] == b"\x1f\x8b"
    assert gzip.decompress(packed) == (tmp_path / "out.log").read_bytes()
    assert quiet(load_recording, tmp_path / "out.log.gz").equals(quiet(load_recording, tmp_path / "out.log"))
    assert packed[4:8] == b"\x00\x00\x00\x00" and packed[10:17] == b"out.log"   # no time; the inner name
    save_recording(rec, tmp_path / "out.log.gz")               # so the same recording gives the same bytes
    assert (tmp_path / "out.log.gz").read_bytes() == packed


def test_a_log_cut_inside_its_last_line_reads_the_lines_before_it(tmp_path):
    # a logger killed mid-write (a robot whose battery died) leaves a last line without its end;
    # the whole log was refused for it, where an MCAP without its footer reads up to there
    text = carmen_log(6)
    whole = quiet(read_carmen, _write(tmp_path / "whole.log", text))
    cut = _write(tmp_path / "cut.log", text[:-40])
    with pytest.warns(UserWarning, match=r"cut\.log: the log ends inside line 12 \(no line end after it: the logger "
                                         r"was cut off\) and that message is incomplete; it is skipped"):
        rec = read_carmen(cut)
    assert rec.equals(whole.select(np.arange(5)))
    with pytest.raises(MagslamError, match=r"ended\.log:12: FLASER"):     # with its line end it is an error
        read_carmen(_write(tmp_path / "ended.log", text[:-40] + "\n"))
    assert quiet(read_carmen, _write(tmp_path / "noend.log", text[:-1])).equals(whole)   # only the line end lost


@pytest.mark.parametrize("value", ["0", "-5"])
def test_a_laser_max_that_is_no_range_is_named_at_its_param(tmp_path, value):
    # was "Recording: need 0 <= range_min < range_max, got 0.0, -5.0", without the line
    path = _write(tmp_path / "p.log", f"PARAM robot_front_laser_max {value} nohost 0\n" + carmen_log())
    with pytest.raises(MagslamError, match=rf"p\.log:1: PARAM robot_front_laser_max must be > 0 \[m\], got '{value}'"):
        read_carmen(path)


# --- text encodings -------------------------------------------------------------------------------
@pytest.mark.parametrize("byte", [b"\x85", b"\xa0", b"\x1c", b"\xe2\x80\xa8"], ids=["nel", "nbsp", "fs", "u2028"])
def test_a_host_name_with_a_line_or_space_character_of_unicode_reads_like_a_plain_one(tmp_path, byte):
    # cp1252's ellipsis 0x85 read as Latin-1 is NEL, which str.splitlines splits a line at (as it
    # does at 0x1c and U+2028); str.split separates fields at them and at no-break space, where
    # C's isspace (CARMEN's reader) does not: the line became two and every later line number was off
    plain = quiet(read_carmen, _write(tmp_path / "plain.log", carmen_log()))
    odd = tmp_path / "odd.log"
    odd.write_bytes(carmen_log().replace("nohost", "caf").encode().replace(b"caf", b"caf" + byte + b"x"))
    assert quiet(read_carmen, odd).equals(plain)
    broken = odd.read_bytes().replace(b"FLASER 5 2 2.5 3 2.5 2 0.300", b"FLASER 5 2 2.5 3 -1 2 0.300")
    odd.write_bytes(broken)
    with pytest.raises(MagslamError, match=r"odd\.log:8: FLASER ranges must be >= 0"):
        read_carmen(odd)


def test_a_reference_line_of_millions_of_fields_is_refused_without_splitting_it(tmp_path):
    # a reference line holds 5 or 8 numbers; it was split whole first (a gzipped few KB of '0 '
    # became millions of Python strings)
    from magslam_warp.io.reference import read_reference

    rec = quiet(read_carmen, _write(tmp_path / "run.log", carmen_log()))
    path = tmp_path / "ref.txt.gz"
    path.write_bytes(gzip.compress(b"0 " * 2_000_000 + b"\n"))
    tracemalloc.start()
    try:
        with pytest.raises(MagslamError, match=r"ref\.txt\.gz:1: expected 5 numbers \(index timestamp x y theta\) or 8 "
                                               r"\(TUM: .*\), got more than 8"):
            read_reference(path, rec)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20, peak                     # 4 MB of text (was ~130 MB)
    short = tmp_path / "short.txt"
    short.write_text("0 1.0 0 0 0 7 7 7 7\n")
    with pytest.raises(MagslamError, match=r"short\.txt:1: expected 5 numbers .* got 9"):
        read_reference(short, rec)


def test_a_reference_comment_holding_a_unicode_line_separator_stays_one_line(tmp_path):
    from magslam_warp.io.reference import read_reference

    rec = quiet(read_carmen, _write(tmp_path / "run.log", carmen_log()))
    rows = "".join(f"{k} {1.0 + 0.2 * k:.3f} {0.1 * k:.3f} 0 0\n" for k in range(6))
    plain, odd = tmp_path / "plain_ref.txt", tmp_path / "odd_ref.txt"
    plain.write_text("# reference poses\n" + rows)
    odd.write_text("# reference poses \u2028 by hand\n" + rows)
    np.testing.assert_array_equal(read_reference(odd, rec).pose, read_reference(plain, rec).pose)


# --- other containers -----------------------------------------------------------------------------
@pytest.mark.parametrize("name, data, message", [
    ("run.log.bz2", bz2.compress(b"FLASER 3 1 2 3"), r"a bzip2 file \(only gzip is read\): decompress it first"),
    ("run.log.xz", lzma.compress(b"FLASER 3 1 2 3"), r"an xz file \(only gzip is read\)"),
    ("run.bag", b"#ROSBAG V2.0\n" + bytes(64), r"a ROS 1 bag; convert it to a ROS 2 MCAP first"),
    ("run_0.db3", b"SQLite format 3\x00" + bytes(64), r"an SQLite file \(a rosbag2 \.db3 bag\?\)"),
], ids=["bzip2", "xz", "ros1-bag", "sqlite"])
def test_a_file_in_another_container_is_named_as_one(tmp_path, name, data, message):
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(MagslamError, match=rf"{name.replace('.', '[.]')}: {message}"):
        detect_format(path)


def test_an_empty_file_of_no_known_extension_is_named_empty(tmp_path):
    # standard input with nothing piped into it, or a download that never started
    (tmp_path / "stdin").write_bytes(b"")
    with pytest.raises(MagslamError, match=r"stdin: empty file \(0 bytes\)"):
        load_recording(tmp_path / "stdin")


def test_a_rosbag2_folder_names_its_mcap_file(tmp_path):
    bag = tmp_path / "rosbag2_2024_05_01"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "rosbag2_2024_05_01_0.mcap").write_bytes(b"")
    with pytest.raises(MagslamError, match=r"rosbag2_2024_05_01: not a regular file \(a folder\); recordings are "
                                           r"read from files; name its \.mcap file \(rosbag2_2024_05_01_0\.mcap\)"):
        load_recording(bag)


# --- magnetic CSV ---------------------------------------------------------------------------------
def _sequence(tmp_path, stem="s", times=None, mag=b"", n=40):
    times = np.arange(n) * 0.02 if times is None else times
    (tmp_path / f"{stem}-time.csv").write_text("".join(f"{float(t)!r}\n" for t in times))
    (tmp_path / f"{stem}-loc.csv").write_text("".join(f"{0.01 * k},0.5\n" for k in range(n)))
    (tmp_path / f"{stem}-mag.csv").write_bytes(mag or b"30,10,-40\n" * n)
    return tmp_path / f"{stem}-mag.csv"


def test_a_spreadsheet_header_in_cp1252_reads_with_its_unit(tmp_path):
    # Excel on Windows saves 'Bx (µT)' with the byte 0xB5; it was "not UTF-8 text"
    latin = _sequence(tmp_path, "w", mag=b"Bx (\xb5T),By (\xb5T),Bz (\xb5T)\n" + b"30,10,-40\n" * 40)
    plain = _sequence(tmp_path, "p")
    assert read_magnetic_csv(latin).mag.tolist() == read_magnetic_csv(plain).mag.tolist()
    nano = _sequence(tmp_path, "n", mag=b"Bx (nT);By (nT);Bz (nT)\n" + b"30000;10000;-40000\n" * 40)
    np.testing.assert_allclose(read_magnetic_csv(nano).mag, read_magnetic_csv(plain).mag)


def test_a_field_beyond_float32_is_an_error_at_its_line_and_nothing_else(tmp_path):
    path = _sequence(tmp_path, mag=b"30,10,-40\n" * 5 + b"1e300,10,-40\n" + b"30,10,-40\n" * 34)
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # before: NumPy's 'overflow encountered in multiply' came first
        with pytest.raises(MagslamError, match=r"s-mag\.csv:6: a value beyond float32 \(3\.402823e\+38\) in "
                                               r"'1e300,10,-40'"):
            read_magnetic_csv(path)


def test_times_without_resolution_are_refused(tmp_path):
    # a time column rounded to whole seconds (or one constant): every step had dt = 0 and lost the
    # motion between its positions, silently
    path = _sequence(tmp_path, times=np.floor(np.arange(40) * 0.02))
    with pytest.raises(MagslamError, match=r"s-time\.csv: 39 of 39 samples have the time of the one before; the "
                                           r"times have no usable resolution"):
        read_magnetic_csv(path)
    repeated = np.arange(40) * 0.02
    repeated[1::4] = repeated[0::4]                 # a quarter of the samples repeat a time: still read
    assert read_magnetic_csv(_sequence(tmp_path, "h", times=repeated)).step_count == 40


def test_a_magnetic_map_declaring_more_cells_than_it_holds_is_refused_before_allocating(tmp_path):
    # NumPy allocates a member's declared shape before reading it: a 2 KB file declaring
    # 200000 x 200000 float32 asked for 149 GiB (MemoryError: "out of memory", exit 1)
    import io
    import zipfile

    from numpy.lib import format as npformat

    from magslam_warp.io.magmap import MagneticMap, read_magnetic_map, write_magnetic_map

    good = write_magnetic_map(tmp_path / "good.npz", MagneticMap(np.full((2, 3), 40.0, np.float32),
                                                                 np.ones((2, 3), np.int32), 0.0, 0.0, 0.5, "uT"))
    assert read_magnetic_map(good).mean.shape == (2, 3)
    head = io.BytesIO()
    npformat.write_array_header_1_0(head, {"descr": "<f4", "fortran_order": False, "shape": (200000, 200000)})
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_STORED) as dst:
        for name in src.namelist():
            dst.writestr(name, head.getvalue() + bytes(24) if name == "mean.npy" else src.read(name))
    with pytest.raises(MagslamError, match=r"bomb\.npz: member mean\.npy declares shape \(200000, 200000\) "
                                           r"\(160000000000 bytes\) but holds 24 bytes"):
        read_magnetic_map(tmp_path / "bomb.npz")


# --- MCAP -----------------------------------------------------------------------------------------
def _bag(path, *, scan_encoding="cdr", scan_stamp=lambda k: 10 * 10**9 + k * 10**8,
         odom_stamp=lambda j: 10 * 10**9 + j * 2 * 10**7 - 5 * 10**7, scans=8, field=None, static_tf=(),
         scan_frame="laser"):
    """/scan (5 beams) at 10 Hz with log times 10 s + k/10, /odom at 50 Hz driving at 0.5 m/s, and
    with ``field`` (x, y, z) a /imu/mag MagneticField of that value beside each odometry message;
    ``static_tf``: (parent, child, (x, y, z), (qx, qy, qz, qw)) transforms published on /tf_static."""
    from mcap.writer import Writer

    from magslam_warp.ros2 import cdr
    from magslam_warp.ros2.msgdefs import full_definition

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/LaserScan", "ros2msg",
                                full_definition("sensor_msgs/msg/LaserScan").encode())
        oid = w.register_schema("nav_msgs/msg/Odometry", "ros2msg", full_definition("nav_msgs/msg/Odometry").encode())
        scan = w.register_channel("/scan", scan_encoding, sid)
        odom = w.register_channel("/odom", "cdr", oid)
        if static_tf:
            from mcap_ros2._dynamic import serialize_dynamic

            tf_type = "tf2_msgs/msg/TFMessage"
            tid = w.register_schema(tf_type, "ros2msg", full_definition(tf_type).encode())
            encode = serialize_dynamic(tf_type, full_definition(tf_type))[tf_type]
            w.add_message(w.register_channel("/tf_static", "cdr", tid), 10 * 10**9, encode({"transforms": [
                {"header": {"stamp": {"sec": 10, "nanosec": 0}, "frame_id": parent}, "child_frame_id": child,
                 "transform": {"translation": dict(zip("xyz", t)), "rotation": dict(zip("xyzw", q))}}
                for parent, child, t, q in static_tf]}), 0)
        if field is not None:
            mid = w.register_schema("sensor_msgs/msg/MagneticField", "ros2msg",
                                    full_definition("sensor_msgs/msg/MagneticField").encode())
            mag = w.register_channel("/imu/mag", "cdr", mid)
        for j in range(5 * scans + 5):
            if field is not None:
                w.add_message(mag, 10 * 10**9 + j * 2 * 10**7, cdr.magnetic_field(odom_stamp(j), "imu", field), 0)
            w.add_message(odom, 10 * 10**9 + j * 2 * 10**7, cdr.odometry(odom_stamp(j), "odom", "base_link",
                                                                        (0.01 * j, 0, 0), 0.5, 0.0), 0)
            if j % 5 == 4 and j // 5 < scans:
                k = j // 5
                log = 10 * 10**9 + k * 10**8
                w.add_message(scan, log, cdr.laser_scan(scan_stamp(k), scan_frame, -1, 1, 0.5, 0.1, 0.05, 9,
                                                        2.0 + k + 0.25 * np.arange(5, dtype=np.float32)), log)
        w.finish()
    return path


def test_a_laserscan_in_another_encoding_is_named(tmp_path):
    # a ROS 1 bag converted with `mcap convert` keeps 'ros1' messages; before: "no LaserScan messages"
    path = _bag(tmp_path / "ros1.mcap", scan_encoding="ros1")
    with pytest.raises(MagslamError, match=r"ros1\.mcap: LaserScan on /scan \(ros1 encoding\); only ROS 2 messages "
                                           r"\('cdr'\) are read"):
        read_mcap(path)


def test_scans_whose_header_stamps_are_never_set_take_their_log_times(tmp_path):
    stamped = quiet(read_mcap, _bag(tmp_path / "stamped.mcap", scan_stamp=lambda k: 10 * 10**9 + k * 10**8))
    with pytest.warns(UserWarning, match=r"unset\.mcap: LaserScan on /scan: 8 scans on 1 distinct header stamps "
                                         r"\(a driver that leaves header\.stamp unset\?\); their log times"):
        unset = read_mcap(_bag(tmp_path / "unset.mcap", scan_stamp=lambda k: 0))
    np.testing.assert_array_equal(unset.time, stamped.time)
    np.testing.assert_array_equal(unset.control, stamped.control)
    assert np.all(unset.control[1:, 0] > 0) and np.all(unset.control[:, 1] == np.float32(0.5))
    np.testing.assert_array_equal(unset.ranges, stamped.ranges)


def test_odometry_on_another_clock_is_refused(tmp_path):
    # odometry stamped in sim time (from 0) beside scans in wall time: clamped to its last message,
    # every scan took one twist
    path = _bag(tmp_path / "clocks.mcap", odom_stamp=lambda j: j * 2 * 10**7)
    with pytest.raises(MagslamError, match=r"clocks\.mcap: odometry on /odom \(0\.000 \.\. 0\.880 s\) and the scans "
                                           r"\(10\.000 \.\. 10\.700 s\) do not overlap in time"):
        read_mcap(path)
    # an odometry stream that stops a little before the scans is no other clock: clamped, as documented
    late = _bag(tmp_path / "late.mcap", odom_stamp=lambda j: 10 * 10**9 + j * 2 * 10**7 - 10**9)
    assert quiet(read_mcap, late).step_count == 8


def test_a_magnetometer_publishing_microtesla_as_tesla_is_left_out_and_said(tmp_path):
    # sensor_msgs/MagneticField holds tesla; a driver publishing uT in it read as a 4.5e7 uT field
    tesla = quiet(read_mcap, _bag(tmp_path / "tesla.mcap", field=(20e-6, -5e-6, -40e-6)))
    np.testing.assert_allclose(tesla.mag[0], [20, -5, -40], rtol=1e-6)
    with pytest.warns(UserWarning, match=r"micro\.mcap: MagneticField on /imu/mag: median magnitude 45, read as "
                                         r"tesla 4\.5e\+07 uT, is no Earth's field .* the driver seems to publish "
                                         r"microtesla where the message holds tesla; the magnetometer is left out"):
        micro = read_mcap(_bag(tmp_path / "micro.mcap", field=(20.0, -5.0, -40.0)))
    assert not micro.has_mag and micro.step_count == tesla.step_count
    with pytest.warns(UserWarning, match=r"the driver seems to publish gauss"):
        read_mcap(_bag(tmp_path / "gauss.mcap", field=(0.2, -0.05, -0.4)))


def _quat(roll=0.0, pitch=0.0, yaw=0.0):
    """(qx, qy, qz, qw) of the rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _hits_in_base(rec: Recording) -> np.ndarray:
    """Each reading's point in the robot frame as the Recording has it: (steps, beams, 2)."""
    a = rec.beam_angles.astype(np.float64)
    r = rec.ranges.astype(np.float64)
    return np.stack([rec.laser_offset + r * np.cos(a), r * np.sin(a)], axis=-1)


def _hits_by_tf(rec_plain: Recording, rotation: np.ndarray, t) -> np.ndarray:
    """The same points from the laser-frame readings (a level laser: angles as published) moved by
    the mount (R, t) with NumPy: the reference."""
    a = rec_plain.beam_angles.astype(np.float64)
    r = rec_plain.ranges.astype(np.float64)
    p = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)], axis=-1)
    return (p @ rotation.T + np.asarray(t))[..., :2]


def _matrix(roll=0.0, pitch=0.0, yaw=0.0) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), from the axis rotations (independent of any quaternion formula)."""
    c, s_ = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s_(roll)], [0, s_(roll), c(roll)]])
    ry = np.array([[c(pitch), 0, s_(pitch)], [0, 1, 0], [-s_(pitch), 0, c(pitch)]])
    rz = np.array([[c(yaw), -s_(yaw), 0], [s_(yaw), c(yaw), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _as_set(points: np.ndarray) -> np.ndarray:
    """The (x, y) points of every reading in one canonical order, to compare two readings' sets."""
    pts = points.reshape(-1, 2)
    return pts[np.lexsort((np.round(pts[:, 1], 5), np.round(pts[:, 0], 5)))]


@pytest.mark.parametrize("name, chain", [   # (parent, child, translation, (roll, pitch, yaw))
    ("backwards", [("base_link", "laser", (-0.2, 0.0, 0.3), (0, 0, np.pi))]),
    ("sideways", [("base_link", "laser", (0.1, 0.0, 0.3), (0, 0, np.pi / 2))]),
    ("upside-down", [("base_link", "laser", (0.15, 0.0, 0.3), (np.pi, 0, 0))]),
    ("via-mount", [("base_footprint", "base_link", (0.0, 0.0, 0.05), (0, 0, 0)),
                   ("base_link", "mount", (0.1, 0.0, 0.2), (0, 0, 0.3)),
                   ("mount", "laser", (0.0, 0.0, 0.1), (np.pi, 0, 0.2))]),
])
def test_a_laser_mount_in_tf_static_turns_and_shifts_its_beams_onto_the_robot(tmp_path, name, chain):
    # ROS gives a laser's mount only in tf: a laser turned backwards or hung upside down was read
    # as if it looked forward from the robot's centre (its map turned or mirrored against the motion)
    plain = quiet(read_mcap, _bag(tmp_path / "plain.mcap"))
    assert plain.laser_offset == 0 and "laser_mount" not in plain.metadata
    rec = quiet(read_mcap, _bag(tmp_path / f"{name}.mcap",
                                static_tf=[(a, b, t, _quat(*rpy)) for a, b, t, rpy in chain]))
    rotation, t = np.eye(3), np.zeros(3)
    for _parent, _child, tc, rpy in reversed(chain):          # compose from the laser up, by hand
        rotation, t = _matrix(*rpy) @ rotation, _matrix(*rpy) @ t + np.asarray(tc)
    np.testing.assert_allclose(_as_set(_hits_in_base(rec)), _as_set(_hits_by_tf(plain, rotation, t)), atol=1e-5)
    assert np.all(np.diff(rec.beam_angles) > 0) and rec.laser_offset == pytest.approx(t[0])
    assert rec.metadata["laser_mount"].startswith(f"/tf_static {chain[0][0]} -> laser: x {t[0]:.3f} m")


def test_a_laser_off_the_robot_axis_or_tilted_is_said(tmp_path):
    with pytest.warns(UserWarning, match=r"side\.mcap: the laser laser has a lateral offset of 0\.200 m, which the "
                                         r"recording cannot hold .* and a tilt of 10\.0 deg"):
        read_mcap(_bag(tmp_path / "side.mcap",
                       static_tf=[("base_link", "laser", (0.1, 0.2, 0.3), _quat(pitch=np.radians(10)))]))
    # no chain to a body frame, or a broken rotation: the scans are read as published
    lone = quiet(read_mcap, _bag(tmp_path / "lone.mcap", static_tf=[("chassis", "laser", (1, 0, 0), _quat(yaw=1))]))
    assert lone.laser_offset == 0 and "laser_mount" not in lone.metadata
    with pytest.warns(UserWarning, match=r"bad\.mcap: /tf_static base_link -> laser: rotation .* is no unit quaternion"):
        bad = read_mcap(_bag(tmp_path / "bad.mcap", static_tf=[("base_link", "laser", (1, 0, 0), (0, 0, 0, 3.0))]))
    assert bad.laser_offset == 0


def test_a_laser_offset_round_trips_through_mcap_as_tf_static(tmp_path):
    import dataclasses

    from io_fixtures import describe_difference, make_recording

    rec = dataclasses.replace(make_recording(ns_time=True, compass=False, dt_from_time=True), laser_offset=-0.25)
    save_recording(rec, tmp_path / "off.mcap")
    back = quiet(load_recording, tmp_path / "off.mcap")
    assert back.laser_offset == -0.25 and back.metadata["laser_mount"].startswith("/tf_static base_link -> laser")
    assert rec.equals(back), describe_difference(rec, back)
    save_recording(back, tmp_path / "again.mcap")           # the mount line is the reader's, not copied
    assert quiet(load_recording, tmp_path / "again.mcap").metadata["laser_mount"] == back.metadata["laser_mount"]


def _scans(path, counts, frames=None):
    """/scan messages of the given beam counts (readings 1 + k, one scan a second, from -1 to 1 rad) in the
    given header.frame_ids ("laser" for all by default) beside /odom."""
    from mcap.writer import Writer

    from magslam_warp.ros2 import cdr
    from magslam_warp.ros2.msgdefs import full_definition

    frames = frames or ["laser"] * len(counts)
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/LaserScan", "ros2msg",
                                full_definition("sensor_msgs/msg/LaserScan").encode())
        oid = w.register_schema("nav_msgs/msg/Odometry", "ros2msg", full_definition("nav_msgs/msg/Odometry").encode())
        scan, odom = w.register_channel("/scan", "cdr", sid), w.register_channel("/odom", "cdr", oid)
        for k, (n, frame) in enumerate(zip(counts, frames)):
            t = (100 + k) * 10**9
            w.add_message(odom, t, cdr.odometry(t, "odom", "base_link", (0.1 * k, 0, 0), 0.1, 0), t)
            w.add_message(scan, t, cdr.laser_scan(t, frame, -1, 1, 2 / (n - 1), 0.1, 0.05, 9,
                                                  np.full(n, 1.0 + k, np.float32)), t)
        w.finish()
    return path


def test_scans_of_the_most_common_beam_count_are_kept_whatever_the_first_has(tmp_path):
    with pytest.warns(UserWarning, match=r"odd\.mcap: LaserScan on /scan: 2 of 6 scans have another beam count than "
                                         r"the 361 of most \(361 beams: 4, 360 beams: 1, 359 beams: 1\)"):
        rec = read_mcap(_scans(tmp_path / "odd.mcap", [360, 361, 361, 359, 361, 361]))
    assert rec.ranges.shape == (4, 361)
    np.testing.assert_array_equal(rec.ranges[:, 0], [2, 3, 5, 6])       # scans 1, 2, 4, 5, in order
    np.testing.assert_allclose(rec.beam_angles[[0, -1]], [-1, 1], atol=1e-6)
    with pytest.raises(MagslamError, match=r"vary\.mcap: LaserScan on /scan: scans of 3 beam counts .*; the most "
                                           r"common holds only 2 of 5 scans"):
        read_mcap(_scans(tmp_path / "vary.mcap", [360, 361, 362, 361, 360]))
    with pytest.raises(MagslamError, match=r"many\.mcap: .*LaserScan on /scan has scans of more than 17 beam counts"):
        read_mcap(_scans(tmp_path / "many.mcap", [10 + k for k in range(20)]))


def test_scans_stamped_zero_beside_stamped_ones_are_dropped_not_sorted_to_the_start(tmp_path):
    # a driver that leaves header.stamp unset on some scans (a restart, a second node): sorted by
    # stamp, those scans moved to t = 0 ahead of the run and one step took the whole clock's
    # offset as its dt (10 s here; 1.7e9 s on wall time)
    stamped = quiet(read_mcap, _bag(tmp_path / "stamped.mcap"))
    for name, unset in (("tail", {5, 6, 7}), ("head", {0, 1, 2}), ("middle", {3})):
        path = _bag(tmp_path / f"{name}.mcap", scan_stamp=lambda k: 0 if k in unset else 10 * 10**9 + k * 10**8)
        with pytest.warns(UserWarning, match=rf"{name}\.mcap: LaserScan on /scan: {len(unset)} of 8 scans have "
                                             r"header\.stamp 0 \(unset\) beside stamped ones; they are dropped"):
            rec = read_mcap(path)
        kept = [k for k in range(8) if k not in unset]
        np.testing.assert_array_equal(rec.time, stamped.time[kept])
        np.testing.assert_array_equal(rec.ranges, stamped.ranges[kept])
        assert np.all(rec.control[1:, 0] > 0) and np.all(rec.control[1:, 0] <= np.float32(0.31))
    # most scans unset: the log times, for all of them (one clock), as where none is stamped
    path = _bag(tmp_path / "most.mcap", scan_stamp=lambda k: 0 if k < 5 else 10 * 10**9 + k * 10**8)
    with pytest.warns(UserWarning, match=r"most\.mcap: LaserScan on /scan: 8 scans on 4 distinct header stamps"):
        most = read_mcap(path)
    np.testing.assert_array_equal(most.time, stamped.time)
    np.testing.assert_array_equal(most.ranges, stamped.ranges)


def test_a_laser_frame_whose_static_chain_misses_the_robot_is_said_not_read_as_forward(tmp_path):
    # the laser's /tf_static parent is a frame published on /tf (a pan joint) or a body frame of
    # another name: its mount cannot be composed, and read as a forward laser at the centre
    # without a word, a backwards laser's map was turned against the motion
    for name, tf in (("pan", [("pan", "laser", (0.1, 0, 0.3), _quat(yaw=np.pi))]),
                     ("chassis", [("chassis", "laser", (1, 0, 0), _quat(yaw=1))]),
                     ("elsewhere", [("base_link", "imu", (0, 0, 0.1), _quat())])):
        with pytest.warns(UserWarning, match=rf"{name}\.mcap: the scans' frame laser has no /tf_static chain to "
                                             r"base_link or base_footprint .*; the scans are read as published"):
            rec = read_mcap(_bag(tmp_path / f"{name}.mcap", static_tf=tf))
        assert rec.laser_offset == 0 and "laser_mount" not in rec.metadata
    with warnings.catch_warnings():
        warnings.simplefilter("error")                      # no /tf_static at all: nothing to say
        read_mcap(_bag(tmp_path / "none.mcap"))


@pytest.mark.parametrize("roll, pitch, tilt", [(0, 90, 90), (60, 0, 60), (120, 0, 60), (-30, 30, 41.4)])
def test_a_laser_whose_scan_plane_is_nearer_vertical_than_level_is_refused(tmp_path, roll, pitch, tilt):
    # a vertical laser (a wall or 3-D scanner) read as level gave a map of nothing that is there,
    # with a warning only; slam_gmapping refuses any mount off level by more than 0.001 in its z
    path = _bag(tmp_path / "vertical.mcap",
                static_tf=[("base_link", "laser", (0.1, 0, 0.3), _quat(np.radians(roll), np.radians(pitch)))])
    if tilt < 45:        # below 45 deg it is read, with the tilt warned about (as before)
        with pytest.warns(UserWarning, match=rf"a tilt of {tilt:.1f} deg"):
            read_mcap(path)
        return
    with pytest.raises(MagslamError, match=rf"vertical\.mcap: the laser laser is tilted {tilt:.1f} deg from level "
                                           r"\(/tf_static base_link -> laser: .*\); its scans do not lie in the floor's "
                                           r"plane"):
        read_mcap(path)


def test_a_spreadsheet_saved_as_unicode_text_reads_and_nul_bytes_are_no_text(tmp_path):
    # Excel's "Unicode Text" is UTF-16 with a byte-order mark: read as Latin-1 (the cp1252 fallback)
    # its header passed as a header and line 2 was "not a number in '\x002\x000...'"
    plain = read_magnetic_csv(_sequence(tmp_path, "p"))
    text = "Bx (µT)\tBy (µT)\tBz (µT)\n" + "30\t10\t-40\n" * 40
    for codec in ("utf-16", "utf-16-be"):
        data = text.encode(codec) if codec == "utf-16" else b"\xfe\xff" + text.encode(codec)
        rec = read_magnetic_csv(_sequence(tmp_path, codec.replace("-", ""), mag=data))
        assert rec.mag.tolist() == plain.mag.tolist()
    # NUL bytes without a byte-order mark are no text in any 8-bit code page: named, not parsed
    for stem, data in (("nul", text.encode("utf-16-le")), ("ascii", "Bx,By,Bz\n30,10,-40\n".encode("utf-16-le"))):
        with pytest.raises(MagslamError, match=rf"{stem}-mag\.csv:1: a NUL byte: not text \(UTF-16 without its "
                                               r"byte-order mark\?\); save it as UTF-8"):
            read_magnetic_csv(_sequence(tmp_path, stem, mag=data))


def _framed_scans(path, frames):
    """/scan messages (5 beams, one a second) of the given header.frame_ids beside /odom."""
    return _scans(path, [5] * len(frames), frames)


@pytest.mark.parametrize("frames", [["front", "rear"] * 4, ["front"] * 6 + ["rear_", "front"], ["laser"] * 7 + ["lidar"]])
def test_scans_of_two_frames_on_one_topic_are_refused_not_read_as_one_laser(tmp_path, frames):
    # two lasers publishing on one /scan (or a driver renamed midway): their scans interleaved were
    # read as one laser, at the first scan's mount, in silence
    others = len(frames) - frames.count(frames[0])
    with pytest.raises(MagslamError, match=rf"two\.mcap: LaserScan on /scan: {others} of {len(frames)} scans have "
                                           rf"another header\.frame_id than the first's {frames[0]!r}"):
        read_mcap(_framed_scans(tmp_path / "two.mcap", frames))
    # one frame, with or without ROS 1's leading slash, reads
    assert quiet(read_mcap, _framed_scans(tmp_path / "one.mcap", ["laser", "/laser"] * 4)).step_count == 8


def test_one_scan_stamped_zero_first_is_a_time_not_an_unset_stamp(tmp_path):
    # sim time from 0, or a recording whose clock starts at 0 written by write_mcap: its first scan
    # at t = 0 is a time; only zeros out of order or repeated are unset stamps
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        rec = read_mcap(_bag(tmp_path / "sim.mcap", scan_stamp=lambda k: k * 10**8,
                             odom_stamp=lambda j: j * 2 * 10**7))
    assert rec.step_count == 8 and rec.time[0] == 0.0
    np.testing.assert_allclose(rec.time, np.arange(8) * 0.1)


def test_figure_data_declaring_more_cells_than_it_holds_is_a_note_before_allocating(tmp_path):
    # the report reads a results folder's figdata/*.npz (untrusted, deflated as np.savez_compressed
    # writes them) with np.load, which allocates a member's declared shape before reading it
    import io
    import zipfile

    from numpy.lib import format as npformat

    from magslam_warp.report.load import _read_figdata

    head = io.BytesIO()
    npformat.write_array_header_1_0(head, {"descr": "<f4", "fortran_order": False, "shape": (100000, 100000)})
    with zipfile.ZipFile(tmp_path / "run.npz", "w", zipfile.ZIP_DEFLATED) as dst:
        dst.writestr("occupancy.npy", head.getvalue() + bytes(64))
        grid = io.BytesIO()
        np.save(grid, np.array([0.0, 0.0, 0.1]))
        dst.writestr("grid.npy", grid.getvalue())
    tracemalloc.start()
    try:
        with pytest.raises(MagslamError, match=r"run\.npz: member occupancy\.npy declares shape \(100000, 100000\) "
                                               r"\(40000000000 bytes\) but holds 64 bytes"):
            _read_figdata(tmp_path / "run.npz")
        assert tracemalloc.get_traced_memory()[1] < 50 * 2**20
    finally:
        tracemalloc.stop()
