"""MCAP (ROS 2 profile): exact round trips, bags as rosbag2 records them, topic choice, interpolation
to scan stamps, the hijack marker, ground truth, and broken files."""

from __future__ import annotations

import contextlib
import re
import warnings

import numpy as np
import pytest

from io_fixtures import (T0, bag_field_tesla, bag_scan_times, bag_truth, bag_twist, describe_difference,
                         make_recording, write_ros2_bag)
from magslam_warp.errors import MagslamError
from magslam_warp.io import load_recording, save_recording
from magslam_warp.io.mcap_ros2 import read_mcap, write_mcap
from magslam_warp.recording import wrap_angle


def _mcap_copy(rec):
    """What the MCAP format can carry of ``rec``: no compass, dt[0] = 0 (io/mcap_ros2.py)."""
    import dataclasses

    control = rec.control.copy()
    control[0, 0] = 0
    return dataclasses.replace(rec, compass=None, control=control)


@pytest.mark.parametrize("options", [
    {}, {"pose_kind": "reference"}, {"pose_kind": None}, {"mag": "xy"}, {"mag": ""}, {"even_angles": False},
    {"nan_pose_rows": (0, 4)}, {"hijack_at": (0, 3, 11)}, {"dropouts": True}, {"seed": 5, "steps": 30, "beams": 181},
])
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_is_exact(tmp_path, options, compression):
    rec = _mcap_copy(make_recording(ns_time=True, compass=False, **options))
    path = tmp_path / "rt.mcap"
    write_mcap(rec, path, compression=compression, chunk_size=2048)
    back = load_recording(path)
    assert rec.equals(back), describe_difference(rec, back)
    assert back.metadata["sensor"] == "test scanner" and back.metadata["world"] == "unit-test"
    assert back.metadata["format"] == "mcap"
    if rec.has_mag:
        assert back.metadata["mag_unit"] == "uT"


def test_writer_embeds_full_message_definitions_readable_by_mcap_ros2(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rec = _mcap_copy(make_recording(ns_time=True, compass=False, steps=6, beams=5))
    path = tmp_path / "w.mcap"
    save_recording(rec, path)
    by_topic = {}
    with open(path, "rb") as fh:
        for schema, channel, _message, decoded in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((schema, decoded))
    assert set(by_topic) == {"/scan", "/odom", "/imu/mag", "/ground_truth", "/magslam/hijack"}
    schema, scan = by_topic["/scan"][2]
    assert schema.name == "sensor_msgs/msg/LaserScan"
    assert b"# Single scan from a planar laser range-finder" in schema.data
    assert b"MSG: std_msgs/Header" in schema.data
    np.testing.assert_array_equal(np.array(scan.ranges, np.float32), rec.ranges[2])
    mag = by_topic["/imu/mag"][0][1].magnetic_field
    assert mag.x == pytest.approx(float(rec.mag[0, 0]) * 1e-6, rel=1e-12)  # written in tesla
    assert [m.stamp.sec + m.stamp.nanosec * 1e-9 for _, m in by_topic["/magslam/hijack"]] \
        == pytest.approx(rec.time[rec.hijack], abs=1e-9)
    assert by_topic["/magslam/hijack"][0][0].name == "std_msgs/msg/Header"


def test_rosbag2_style_file_interpolates_every_sensor_to_the_scan_stamps(tmp_path):
    ranges = write_ros2_bag(tmp_path / "bag.mcap", hijack_before=10, mag_gap=(0.8, 1.45))
    rec = read_mcap(tmp_path / "bag.mcap")
    times = bag_scan_times()
    s = times - T0
    assert rec.step_count == 20 and rec.beam_count == 11
    np.testing.assert_array_equal(rec.time, times)
    # dt = float32 stamp differences, dt[0] = 0
    np.testing.assert_array_equal(rec.control[:, 0], np.concatenate([[0], np.diff(times)]).astype(np.float32))
    # twist linear in time: linear interpolation from the 50 Hz odometry is exact (float32)
    v, w = bag_twist(s)
    np.testing.assert_allclose(rec.control[:, 1], v, rtol=2e-6)
    np.testing.assert_allclose(rec.control[:, 2], w, rtol=2e-6)
    # magnetometer: tesla on the wire -> uT; NaN before its first sample (s = 0.05) and across the gap
    field_ut = np.column_stack(bag_field_tesla(s)) * 1e6
    inside = (s > 0.05) & ~((s > 0.8) & (s < 1.45))
    assert list(np.flatnonzero(~inside)) == [0, 8, 9, 10, 11, 12, 13, 14]
    assert np.isnan(rec.mag[~inside]).all()
    np.testing.assert_allclose(rec.mag[inside], field_ut[inside], rtol=1e-6, atol=1e-5)
    assert rec.metadata["mag_unit"] == "uT"
    # PoseStamped ground truth at 30 Hz
    assert rec.pose_kind == "ground_truth"
    np.testing.assert_allclose(rec.pose, np.column_stack(bag_truth(s)), rtol=1e-6, atol=1e-6)
    # the hijack marker (std_msgs/Header) between scans 9 and 10 flags scan 10
    assert list(rec.hijack_steps) == [10]
    # REP 117: +inf = no return -> no_return (= range_max), -inf (too close) -> NaN dropout, NaN stays
    assert rec.ranges[1, 2] == np.float32(10.0) and rec.no_return == 10.0
    assert np.isnan(rec.ranges[2, 3]) and np.isnan(rec.ranges[3, 4])
    finite = np.isfinite(ranges)
    np.testing.assert_array_equal(rec.ranges[finite], ranges[finite])
    np.testing.assert_allclose(rec.beam_angles[[0, 5, 10]], [-1.5, 0.0, 1.5], atol=1e-6)
    assert (rec.range_min, rec.range_max) == (pytest.approx(0.05), 10.0)
    assert np.isnan(rec.compass).all()


def test_empty_hijack_marker_uses_its_log_time(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap", hijack_before=4, hijack_type="empty")
    assert list(read_mcap(tmp_path / "bag.mcap").hijack_steps) == [4]


def test_twist_stamped_motion_matches_odometry_twist(tmp_path):
    write_ros2_bag(tmp_path / "odom.mcap", motion="odometry")
    write_ros2_bag(tmp_path / "twist.mcap", motion="twist", odom_topic="/cmd_vel_stamped")
    a, b = read_mcap(tmp_path / "odom.mcap"), read_mcap(tmp_path / "twist.mcap")
    np.testing.assert_array_equal(a.control, b.control)
    assert np.any(a.control[:, 1] != 0)


def test_odometry_without_twist_is_differentiated_from_its_poses(tmp_path):
    write_ros2_bag(tmp_path / "poses.mcap", motion="odometry-poses")
    rec = read_mcap(tmp_path / "poses.mcap")
    # the control of step i moves pose i-1 -> pose i: the mean twist over the interval, i.e. the
    # (linear) twist at its midpoint; the bag's poses integrate the twist in 20 ms Euler steps (~1e-3)
    mid = (rec.time[1:] + rec.time[:-1]) / 2 - T0
    v, w = bag_twist(mid)
    np.testing.assert_allclose(rec.control[1:, 1], v, atol=1e-3)
    np.testing.assert_allclose(rec.control[1:, 2], w, atol=1e-3)
    assert np.abs(rec.control[1:, 1] - bag_twist(rec.time[1:] - T0)[0]).min() > 1e-3  # not the end-point twist
    assert rec.control[0, 1] == 0 and rec.control[0, 2] == 0
    # motion="twist" takes the (zero) twist as it is
    assert not np.any(read_mcap(tmp_path / "poses.mcap", motion="twist").control[:, 1:])


def test_motion_poses_option_on_an_odometry_with_twist(tmp_path):
    write_ros2_bag(tmp_path / "odom.mcap")
    twist = read_mcap(tmp_path / "odom.mcap")
    poses = read_mcap(tmp_path / "odom.mcap", motion="poses")
    mid = (poses.time[1:] + poses.time[:-1]) / 2 - T0
    np.testing.assert_allclose(poses.control[1:, 1:], np.column_stack(bag_twist(mid)), atol=1e-3)
    np.testing.assert_allclose(twist.control[:, 1:], np.column_stack(bag_twist(twist.time - T0)), rtol=2e-6)


def test_no_odometry_is_an_error_that_names_the_schemas_and_the_option(tmp_path):
    # zero motion would silently run the filter blind to the robot's movement
    write_ros2_bag(tmp_path / "bag.mcap", motion=None)
    with pytest.raises(MagslamError, match=r"^\S*bag\.mcap: no odometry topic \(looked for nav_msgs/msg/Odometry not "
                                           r"named like ground truth, then geometry_msgs/msg/TwistStamped\); name "
                                           r"the motion topic with odom_topic=$"):
        read_mcap(tmp_path / "bag.mcap")
    # a ground-truth Odometry is not taken as the motion sensor unless it is named
    write_ros2_bag(tmp_path / "gt.mcap", motion=None, truth="odometry", truth_topic="/ground_truth")
    with pytest.raises(MagslamError, match=r"gt\.mcap: no odometry topic"):
        read_mcap(tmp_path / "gt.mcap")
    rec = read_mcap(tmp_path / "gt.mcap", odom_topic="/ground_truth", motion="poses")
    assert np.any(rec.control[1:, 1] != 0)


def test_topics_are_found_by_schema_name_whatever_they_are_called(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap", scan_topic="/front/laser", odom_topic="/wheel/odometry",
                   mag_topics=("/sensors/magnetometer",), truth="odometry", truth_topic="/vicon/base")
    rec = read_mcap(tmp_path / "bag.mcap")
    assert rec.metadata["scan_topic"] == "/front/laser"
    np.testing.assert_allclose(rec.control[:, 1], bag_twist(rec.time - T0)[0], rtol=2e-6)
    assert rec.has_mag and rec.pose_kind == "ground_truth"
    np.testing.assert_allclose(rec.pose, np.column_stack(bag_truth(rec.time - T0)), rtol=1e-6, atol=1e-6)


def test_reference_topic_gives_a_reference_pose(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap", truth="odometry", truth_topic="/reference_pose")
    assert read_mcap(tmp_path / "bag.mcap").pose_kind == "reference"


def test_topic_overrides(tmp_path):
    path = tmp_path / "bag.mcap"
    write_ros2_bag(path, extra_scan_topic="/rear/scan", mag_topics=("/imu/mag", "/mag_raw"))
    assert read_mcap(path).metadata["scan_topic"] == "/scan"  # /scan is preferred
    rear = read_mcap(path, scan_topic="/rear/scan")
    assert rear.beam_count == 5 and rear.metadata["scan_topic"] == "/rear/scan"
    np.testing.assert_array_equal(rear.ranges[0], [1, 2, 3, 4, 5])
    assert read_mcap(path, mag_topic="/mag_raw").has_mag
    # the odometry can be dropped into the truth role and vice versa by naming it
    as_truth = read_mcap(path, truth_topic="/odom")
    assert as_truth.pose_kind == "ground_truth" and np.isfinite(as_truth.pose).all()
    with pytest.raises(MagslamError, match=r"bag\.mcap: no scan topic '/nope' \(found: /rear/scan, /scan\)"):
        read_mcap(path, scan_topic="/nope")
    with pytest.raises(MagslamError, match=r"bag\.mcap: no mag topic '/x' \(found: /imu/mag, /mag_raw\)"):
        read_mcap(path, mag_topic="/x")


def test_ambiguous_topics_ask_for_an_override(tmp_path):
    path = tmp_path / "bag.mcap"
    write_ros2_bag(path, mag_topics=("/imu/mag_a", "/imu/mag_b"))
    with pytest.raises(MagslamError, match=r"bag\.mcap: several mag topics \(/imu/mag_a, /imu/mag_b\); "
                                           r"name one with mag_topic="):
        read_mcap(path)
    assert read_mcap(path, mag_topic="/imu/mag_b").has_mag


def test_missing_laser_topic_names_the_file(tmp_path):
    path = tmp_path / "nolaser.mcap"
    write_ros2_bag(path, scan_topic=None)
    with pytest.raises(MagslamError, match=r"nolaser\.mcap: no LaserScan messages \(expected a "
                                           r"sensor_msgs/msg/LaserScan channel with data\)"):
        read_mcap(path)


def test_truncated_file_is_read_up_to_its_last_complete_chunk_with_a_warning(tmp_path):
    full_path, cut_path = tmp_path / "full.mcap", tmp_path / "cut.mcap"
    write_ros2_bag(full_path, chunk_size=4096)
    data = full_path.read_bytes()
    cut_path.write_bytes(data[:len(data) // 2])
    full = read_mcap(full_path)
    with pytest.warns(UserWarning, match=r"cut\.mcap: MCAP ends at byte \d+ without a footer \(the writer did not "
                                         r"finish\); read the \d+ scans before it"):
        cut = read_mcap(cut_path)
    assert 0 < cut.step_count < full.step_count
    n = cut.step_count
    np.testing.assert_array_equal(cut.ranges, full.ranges[:n])
    np.testing.assert_array_equal(cut.time, full.time[:n])


@pytest.mark.parametrize("cut", [1, 3, 8])
def test_cut_closing_magic_is_a_truncated_tail_with_a_warning(tmp_path, cut):
    full_path, cut_path = tmp_path / "full.mcap", tmp_path / "cut.mcap"
    write_ros2_bag(full_path)
    data = full_path.read_bytes()
    cut_path.write_bytes(data[:-cut])
    size = len(data) - cut
    with pytest.warns(UserWarning, match=rf"^\S*cut\.mcap: MCAP ends at byte {size} inside its closing magic "
                                         rf"\({8 - cut} of 8 bytes from byte {len(data) - 8}: the file was cut "
                                         rf"after its footer\); read every record before it$"):
        got = read_mcap(cut_path)
    want = read_mcap(full_path)
    assert got.equals(want), describe_difference(got, want)


def test_wrong_closing_magic_is_an_error_at_its_byte(tmp_path):
    path = tmp_path / "bad.mcap"
    write_ros2_bag(path)
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(MagslamError, match=rf"bad\.mcap: record \d+ at byte {len(data) - 8}: bad closing magic"):
        read_mcap(path)


def test_truncated_before_any_scan_is_one_clear_error(tmp_path):
    full = tmp_path / "full.mcap"
    write_ros2_bag(full)
    (tmp_path / "cut.mcap").write_bytes(full.read_bytes()[:300])
    with pytest.raises(MagslamError, match=r"cut\.mcap: MCAP ends at byte \d+ without a footer \(the writer did not "
                                           r"finish\), before any complete LaserScan message"):
        read_mcap(tmp_path / "cut.mcap")


def test_corrupt_chunk_names_record_and_byte_offset(tmp_path):
    path = tmp_path / "w.mcap"
    write_mcap(make_recording(ns_time=True), path, compression="none", chunk_size=1 << 20)
    data = bytearray(path.read_bytes())
    # flip a byte inside the (uncompressed, CRC-checked) chunk: the first LaserScan range
    scan_at = data.index(b"laser\x00")
    data[scan_at + 60] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(MagslamError, match=r"w\.mcap: record \d+ at byte \d+: chunk CRC mismatch"):
        read_mcap(path)


def test_not_an_mcap(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"Laser 3 1 2 3\n")
    with pytest.raises(MagslamError, match=r"x\.mcap: not an MCAP file \(bad magic at byte 0\)"):
        read_mcap(path)


def test_record_length_larger_than_the_file_is_not_allocated(tmp_path):
    path = tmp_path / "big.mcap"
    # magic, then a Header record claiming 2**62 bytes: treated as a truncated file, never allocated
    path.write_bytes(b"\x89MCAP0\r\n" + bytes([0x01]) + (2**62).to_bytes(8, "little") + b"xx")
    with pytest.raises(MagslamError, match=r"big\.mcap: MCAP ends at byte 8 without a footer"):
        read_mcap(path)


def _still_odometry(w, secs):
    """Register ``/odom`` on the raw mcap Writer ``w`` and publish a standing-still Odometry at each second."""
    from magslam_warp.ros2 import cdr
    from magslam_warp.ros2.msgdefs import full_definition

    sid = w.register_schema("nav_msgs/msg/Odometry", "ros2msg", full_definition("nav_msgs/msg/Odometry").encode())
    cid = w.register_channel("/odom", "cdr", sid)
    for sec in secs:
        w.add_message(cid, sec * 10**9, cdr.odometry(sec * 10**9, "odom", "base_link", (0, 0, 0), 0, 0), sec * 10**9)


@contextlib.contextmanager
def _scan_writer(path, *, message_encoding="cdr", chunked=True):
    """A raw mcap Writer on ``path`` with a ``/scan`` LaserScan channel: yields ``(writer, channel id)``."""
    from mcap.writer import Writer

    from magslam_warp.ros2.msgdefs import full_definition

    with open(path, "wb") as fh:
        w = Writer(fh, use_chunking=chunked)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/LaserScan", "ros2msg",
                                full_definition("sensor_msgs/msg/LaserScan").encode())
        yield w, w.register_channel("/scan", message_encoding, sid)
        w.finish()


def _raw_scans(path, counts, *, message_encoding="cdr", odometry=True, poke=None, chunked=True):
    """An MCAP written with the raw mcap Writer and this package's CDR encoder: one scan per count."""
    from magslam_warp.ros2 import cdr

    with _scan_writer(path, message_encoding=message_encoding, chunked=chunked) as (w, cid):
        for k, n in enumerate(counts):
            ranges = np.full(n, 1.5, np.float32)
            if poke is not None and poke[0] == k:  # (scan, beam, value)
                ranges[poke[1]] = poke[2]
            data = cdr.laser_scan((100 + k) * 10**9, "laser", -1, 1, 2 / (n - 1), 0.1, 0, 5, ranges)
            w.add_message(cid, (100 + k) * 10**9, data, (100 + k) * 10**9)
        if odometry:
            _still_odometry(w, [100, 100 + len(counts)])


def test_raw_cdr_scans_read(tmp_path):
    _raw_scans(tmp_path / "ok.mcap", [4, 4, 4])
    rec = read_mcap(tmp_path / "ok.mcap")
    np.testing.assert_array_equal(rec.time, [100, 101, 102])
    np.testing.assert_array_equal(rec.ranges, np.full((3, 4), 1.5, np.float32))
    assert not rec.has_mag and rec.pose is None and not np.any(rec.control[:, 1:])


def test_laser_scans_of_another_beam_count_than_most_are_dropped(tmp_path):
    # slam_gmapping and slam_toolbox drop a scan whose count differs; so does the reader, against
    # the most common count (before: the whole file was refused); more is in test_io_quirks.py
    _raw_scans(tmp_path / "w.mcap", [5, 5, 4])
    with pytest.warns(UserWarning, match=r"w\.mcap: LaserScan on /scan: 1 of 3 scans have another beam count than the "
                                         r"5 of most \(5 beams: 2, 4 beams: 1\); they are dropped"):
        rec = read_mcap(tmp_path / "w.mcap")
    assert rec.ranges.shape == (2, 5)
    np.testing.assert_array_equal(rec.time, [100, 101])


@pytest.mark.parametrize("batched", [True, False])
def test_negative_range_names_the_message_and_the_scan(tmp_path, monkeypatch, batched):
    _raw_scans(tmp_path / "neg.mcap", [4, 4, 4, 4], poke=(2, 1, -0.5))
    if not batched:
        _one_by_one(monkeypatch)
    # the chunk holds Schema, Channel, then the scans: scan 2 is chunk record 5
    with pytest.raises(MagslamError, match=r"^\S*neg\.mcap: record \d+ at byte \d+ \(chunk record 5 at chunk byte "
                                           r"\d+\): LaserScan on /scan \(scan 2 in file order, stamp "
                                           r"102\.000000000 s\): range -0\.5 at beam 1 is negative \(1 such\); "
                                           r"ranges must be >= 0 \(NaN is a dropout"):
        read_mcap(tmp_path / "neg.mcap")


def test_negative_range_outside_a_chunk_names_its_record(tmp_path):
    _raw_scans(tmp_path / "neg.mcap", [4, 4, 4], poke=(0, 3, -2.0), chunked=False)
    data = (tmp_path / "neg.mcap").read_bytes()
    with pytest.raises(MagslamError, match=r"neg\.mcap: record (\d+) at byte (\d+): LaserScan on /scan \(scan 0 "
                                           r"in file order, stamp 100\.000000000 s\): range -2\.0 at beam 3") as err:
        read_mcap(tmp_path / "neg.mcap")
    at = int(str(err.value).split(" at byte ")[1].split(":")[0])
    assert data[at] == 0x05  # the Message record that holds the scan


@pytest.mark.parametrize("value", [np.nan, -np.inf, np.inf, 0.0])
def test_nan_and_infinite_ranges_are_not_negative(tmp_path, value):
    _raw_scans(tmp_path / "ok.mcap", [4, 4, 4], poke=(1, 2, value))
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        rec = read_mcap(tmp_path / "ok.mcap")
    assert [str(w.message).split(": ", 1)[1] for w in said] == (
        ["1 laser readings of 0 m became dropouts (no echo: a laser measures no distance of 0, and GMapping skips "
         "r == 0)"] if value == 0 else [])
    # +Inf: no return (range_max); NaN, -Inf: dropout; 0 with range_min 0: dropout (no echo), never a hit at 0 m
    expect = {np.inf: 5.0}.get(value, np.nan)
    np.testing.assert_array_equal(rec.ranges[1, 2], np.float32(expect))


def test_laser_scan_declaring_more_ranges_than_it_holds(tmp_path):
    from magslam_warp.ros2 import cdr

    good = cdr.laser_scan(10**9, "laser", -1, 1, 0.5, 0.1, 0, 5, np.ones(5, np.float32))
    # the range count sits after the header (4 + 8 + 4 + len("laser\0") = 22, aligned to 24) and 7 floats
    bad = bytearray(good)
    bad[24 + 28:24 + 32] = (10**9).to_bytes(4, "little")
    with pytest.raises(ValueError, match=r"CDR LaserScan ranges needs \d+ bytes, the message has \d+"):
        cdr.decode_laserscan(bytes(bad))
    assert cdr.decode_laserscan(good)[2].size == 5
    for cut in (1, 3, 4):                                   # cut inside the intensities' length field
        with pytest.raises(ValueError, match=r"CDR LaserScan intensities length needs \d+ bytes"):
            cdr.decode_laserscan(good[:-cut])
    rows = np.frombuffer(good * 3, np.uint8).reshape(3, -1)
    assert cdr.batch_laserscan(rows)[2].shape == (3, 5)
    assert cdr.batch_laserscan(np.ascontiguousarray(rows[:, :-3])) is None   # short: decoded one by one, which says where


def test_mcap_yaw_survives_to_float32_precision(tmp_path):
    rec = _mcap_copy(make_recording(ns_time=True, compass=False, steps=50, seed=3))
    save_recording(rec, tmp_path / "y.mcap")
    back = load_recording(tmp_path / "y.mcap")
    np.testing.assert_allclose(wrap_angle(back.pose[:, 2] - rec.pose[:, 2]), 0, atol=1e-6)


def test_no_warning_for_a_complete_file(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_mcap(tmp_path / "bag.mcap")


def _one_by_one(monkeypatch):
    from magslam_warp.io import mcap_ros2

    monkeypatch.setattr(mcap_ros2._McapIngest, "_batch", lambda self, *args: False)


@pytest.mark.parametrize("bag", [
    {"hijack_before": 7, "mag_gap": (0.5, 1.2)}, {"motion": "twist", "truth": "odometry", "hijack_type": "empty"},
    {"motion": "odometry-poses", "chunk_size": 1500},
])
def test_batch_decoding_equals_message_by_message(tmp_path, monkeypatch, bag):
    write_ros2_bag(tmp_path / "bag.mcap", **bag)
    rec = _mcap_copy(make_recording(ns_time=True, compass=False, steps=40, beams=13, seed=9))
    write_mcap(rec, tmp_path / "w.mcap", chunk_size=3000)
    fast = [read_mcap(tmp_path / "bag.mcap"), read_mcap(tmp_path / "w.mcap")]
    _one_by_one(monkeypatch)
    slow = [read_mcap(tmp_path / "bag.mcap"), read_mcap(tmp_path / "w.mcap")]
    for a, b in zip(fast, slow):
        assert a.equals(b), describe_difference(a, b)
    assert fast[1].equals(rec)


def test_messages_of_varying_layout_in_one_chunk(tmp_path):
    from magslam_warp.ros2 import cdr

    with _scan_writer(tmp_path / "mixed.mcap") as (w, cid):
        for k in range(6):  # frame ids of different lengths (one frame, ROS 1 slashes): the batch is not uniform
            data = cdr.laser_scan((10 + k) * 10**9 + 5, "/" * (k % 3) + "laser", -1, 1, 1, 0.1, 0, 5,
                                  np.full(3, k + 1, np.float32))
            w.add_message(cid, (10 + k) * 10**9, data, (10 + k) * 10**9)
        _still_odometry(w, [10])
    rec = read_mcap(tmp_path / "mixed.mcap")
    np.testing.assert_array_equal(rec.ranges[:, 0], np.arange(6) + 1)
    np.testing.assert_array_equal(rec.time, 10 + np.arange(6) + 5e-9)


def test_missing_magnetometer_and_truth_give_a_laser_odometry_recording(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap", mag_topics=(), truth=None)
    rec = read_mcap(tmp_path / "bag.mcap")
    assert not rec.has_mag and np.isnan(rec.mag).all() and "mag_unit" not in rec.metadata
    assert rec.pose is None and rec.pose_kind is None
    assert np.any(rec.control[:, 1] != 0)
    with pytest.raises(MagslamError, match=r"bag\.mcap: no mag topic '/imu/mag' \(found: none\)"):
        read_mcap(tmp_path / "bag.mcap", mag_topic="/imu/mag")


def test_sensor_channels_without_messages_count_as_absent(tmp_path):
    from mcap.writer import Writer

    from magslam_warp.ros2 import cdr
    from magslam_warp.ros2.msgdefs import full_definition

    with open(tmp_path / "silent.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        ids = {}
        for name, topic in [("sensor_msgs/msg/LaserScan", "/scan"), ("sensor_msgs/msg/MagneticField", "/imu/mag"),
                            ("geometry_msgs/msg/PoseStamped", "/ground_truth"), ("nav_msgs/msg/Odometry", "/odom")]:
            sid = w.register_schema(name, "ros2msg", full_definition(name).encode())
            ids[topic] = w.register_channel(topic, "cdr", sid)
        for k in range(3):  # a magnetometer, a mocap and an odometry that never published
            data = cdr.laser_scan((5 + k) * 10**9, "laser", -1, 1, 1, 0.1, 0, 5, np.ones(3, np.float32))
            w.add_message(ids["/scan"], (5 + k) * 10**9, data, (5 + k) * 10**9)
        sid = w.register_schema("nav_msgs/msg/Odometry", "ros2msg", full_definition("nav_msgs/msg/Odometry").encode())
        wheel = w.register_channel("/wheel_odom", "cdr", sid)  # the one that did publish
        for k in range(3):
            w.add_message(wheel, (5 + k) * 10**9, cdr.odometry((5 + k) * 10**9, "odom", "base_link", (0, 0, 0), 0.5, 0.1),
                          (5 + k) * 10**9)
        w.finish()
    # the silent /odom is preferred by name and has nothing to give: an error, not zero motion
    with pytest.raises(MagslamError, match=r"silent\.mcap: odometry topic /odom has no messages \(looked for "
                                           r"nav_msgs/msg/Odometry .*; name the motion topic with odom_topic="):
        read_mcap(tmp_path / "silent.mcap")
    rec = read_mcap(tmp_path / "silent.mcap", odom_topic="/wheel_odom")
    assert rec.step_count == 3 and not rec.has_mag and rec.pose is None
    np.testing.assert_allclose(rec.control[:, 1:], [[0.5, 0.1]] * 3)


def test_announced_message_counts_are_read_from_the_summary(tmp_path):
    import os

    from magslam_warp.io.mcap_ros2 import _announced_counts

    write_ros2_bag(tmp_path / "bag.mcap", scans=17)
    with open(tmp_path / "bag.mcap", "rb") as fh:
        counts = _announced_counts(fh, os.path.getsize(tmp_path / "bag.mcap"))
    assert sorted(counts.values())[-1] > 17 and 17 in counts.values()  # scans; odometry at 50 Hz is more
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((tmp_path / "bag.mcap").read_bytes()[:-10])
    with open(cut, "rb") as fh:
        assert _announced_counts(fh, os.path.getsize(cut)) == {}


@pytest.mark.parametrize("announced", [0, 2, 20, 10**12])
def test_wrong_announced_counts_only_change_the_preallocation(tmp_path, monkeypatch, announced):
    from magslam_warp.io import mcap_ros2

    write_ros2_bag(tmp_path / "bag.mcap")
    want = read_mcap(tmp_path / "bag.mcap")
    monkeypatch.setattr(mcap_ros2, "_announced_counts", lambda fh, size: {cid: announced for cid in range(20)})
    monkeypatch.setattr(mcap_ros2, "BLOCK_ROWS", 8)  # several blocks when the announcement is too small
    got = read_mcap(tmp_path / "bag.mcap")
    assert got.equals(want), describe_difference(got, want)


def test_big_endian_cdr_goes_through_the_generic_decoder(tmp_path):
    import struct

    def be_scan(sec: int, values) -> bytes:
        out = bytearray(b"\x00\x00\x00\x00")  # CDR_BE encapsulation
        out += struct.pack(">iI", sec, 250_000_000) + struct.pack(">I", 6) + b"laser\x00"
        out += b"\x00" * (-(len(out) - 4) % 4)
        out += struct.pack(">7f", -1, 1, 1, 0, 0.1, 0, 5) + struct.pack(">I", len(values))
        out += struct.pack(f">{len(values)}f", *values) + struct.pack(">I", 0)
        return bytes(out)

    with _scan_writer(tmp_path / "be.mcap") as (w, cid):
        for k in range(3):
            w.add_message(cid, (5 + k) * 10**9, be_scan(5 + k, [k + 1, 2.5, 4.0]), (5 + k) * 10**9)
        _still_odometry(w, [5])
    rec = read_mcap(tmp_path / "be.mcap")
    np.testing.assert_array_equal(rec.time, [5.25, 6.25, 7.25])
    np.testing.assert_array_equal(rec.ranges, [[1, 2.5, 4], [2, 2.5, 4], [3, 2.5, 4]])
    np.testing.assert_array_equal(rec.beam_angles, [-1, 0, 1])


def test_a_scan_that_sweeps_clockwise_is_read_in_increasing_angle_order(tmp_path):
    # Webots' lidar bridge, upside-down lasers and flipping nodes publish angle_increment < 0; it was refused
    from magslam_warp.ros2 import cdr

    with _scan_writer(tmp_path / "cw.mcap") as (w, cid):
        for k in range(3):
            data = cdr.laser_scan((100 + k) * 10**9, "laser", 1.0, -1.0, -0.5, 0.1, 0, 5,
                                  np.array([1, 2, 3, 4, k + 1], np.float32))
            w.add_message(cid, (100 + k) * 10**9, data, (100 + k) * 10**9)
        _still_odometry(w, [100, 103])
    rec = read_mcap(tmp_path / "cw.mcap")
    np.testing.assert_array_equal(rec.beam_angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(rec.ranges, [[1, 4, 3, 2, 1], [2, 4, 3, 2, 1], [3, 4, 3, 2, 1]])


@pytest.mark.parametrize("meta, message", [
    ({"range_min": "105", "range_max": "30"}, r"need 0 <= range_min < range_max \[m\], got 105.0, 30.0"),
    ({"range_max": "nan"}, r"need 0 <= range_min < range_max"),
])
def test_a_bad_range_in_the_metadata_record_names_the_file(tmp_path, meta, message):
    """The magslam metadata record's range_min / range_max (written by write_mcap) that cannot be a
    range: the error named the record but not the file (found by the damaged-file fuzz test)."""
    from magslam_warp.ros2 import cdr

    path = tmp_path / "meta.mcap"
    with _scan_writer(path) as (w, cid):
        for k in range(3):
            data = cdr.laser_scan((100 + k) * 10**9, "laser", -1, 1, 1.0, 0.1, 0, 5, np.full(3, 1.5, np.float32))
            w.add_message(cid, (100 + k) * 10**9, data, (100 + k) * 10**9)
        _still_odometry(w, [100, 103])
        w.add_metadata("magslam", meta)
    with pytest.raises(MagslamError, match=rf"^{re.escape(str(path))}: metadata record magslam: {message}"):
        read_mcap(path)
