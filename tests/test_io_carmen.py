"""CARMEN logs: FLASER / RLASER, ROBOTLASER1, ODOM, TRUEPOS, PARAM, corrected logs, round trips and errors."""

from __future__ import annotations

import numpy as np
import pytest

from io_fixtures import describe_difference, make_recording
from magslam_warp.errors import MagslamError
from magslam_warp.io import detect_format, load_recording, save_recording
from magslam_warp.io.carmen import carmen_guess_angles, read_carmen, write_carmen
from magslam_warp.recording import Recording

HOST = "pioneer 0.0"


def flaser(ts, ranges, laser_pose, odom_pose, kind="FLASER"):
    return (f"{kind} {len(ranges)} {' '.join(map(str, ranges))} {' '.join(map(str, laser_pose))} "
            f"{' '.join(map(str, odom_pose))} {ts} {HOST}")


def odom(ts, x, y, th, tv, rv):
    return f"ODOM {x} {y} {th} {tv} {rv} 0.0 {ts} {HOST}"


def robotlaser(ts, ranges, laser_pose, robot_pose, tv=0.0, rv=0.0, start=-1.5, res=0.75, max_range=8.0,
               remissions=(), kind="ROBOTLASER1"):
    return (f"{kind} 0 {start} {res * (len(ranges) - 1)} {res} {max_range} 0.01 0 {len(ranges)} "
            f"{' '.join(map(str, ranges))} {len(remissions)} {' '.join(map(str, remissions))} "
            f"{' '.join(map(str, laser_pose))} {' '.join(map(str, robot_pose))} {tv} {rv} 0.55 0.375 1000000 "
            f"{ts} {HOST}")


def write(tmp_path, lines, name="run.log"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_old_style_flaser_with_odom_velocities(tmp_path):
    r = [1.0 + 0.01 * k for k in range(181)]
    lines = ["# CARMEN Logfile", "PARAM robot_front_laser_max 50.0 host 0",
             odom(9.9, 0, 0, 0, 0.2, 0.0), odom(10.05, 0.03, 0, 0, 0.4, 0.1), odom(10.25, 0.1, 0, 0, 0.8, 0.3),
             flaser(10.0, r, (0, 0, 0), (0, 0, 0)),
             flaser(10.15, r, (0.05, 0, 0), (0.05, 0, 0)),
             flaser(10.3, r, (0.1, 0, 0), (0.1, 0, 0)),
             "SONAR 16 0 0 0 10.1 host 10.1", "RLASER 2 1 1 0 0 0 0 0 0 10.2 host 10.2"]
    rec = read_carmen(write(tmp_path, lines))
    assert rec.step_count == 3 and rec.beam_count == 181
    np.testing.assert_array_equal(rec.time, [10.0, 10.15, 10.3])
    np.testing.assert_array_equal(rec.control[:, 0], np.float32([0, 10.15 - 10.0, 10.3 - 10.15]))
    # tv / rv interpolated linearly to the laser stamps, clamped after the last ODOM
    np.testing.assert_allclose(rec.control[:, 1], [0.2 + 0.2 * 0.1 / 0.15, 0.4 + 0.4 * 0.1 / 0.2, 0.8], rtol=1e-6)
    np.testing.assert_allclose(rec.control[:, 2], [0.1 * 0.1 / 0.15, 0.1 + 0.2 * 0.1 / 0.2, 0.3], rtol=1e-6)
    np.testing.assert_array_equal(rec.beam_angles, carmen_guess_angles(181))
    np.testing.assert_allclose(rec.beam_angles[[0, 90, 180]], [-np.pi / 2, 0, np.pi / 2], atol=1e-6)
    assert rec.range_max == 50.0 and rec.no_return == 50.0
    assert rec.pose is None and not rec.has_mag and not rec.has_compass  # laser-only
    assert rec.metadata["carmen_skipped"] == "RLASER=1,SONAR=1"
    assert detect_format(write(tmp_path, lines, "noext")) == "carmen"
    rear = read_carmen(tmp_path / "run.log", laser="rear")  # the RLASER line, with the front laser skipped
    assert rear.step_count == 1 and rear.beam_count == 2 and rear.time.tolist() == [10.2]
    assert rear.metadata["carmen_skipped"] == "FLASER=3,SONAR=1"
    np.testing.assert_allclose(rear.control[0, 1:], [0.4 + 0.4 * 0.75, 0.1 + 0.2 * 0.75], rtol=1e-6)


def test_laser_line_odometry_gives_the_motion_without_odom(tmp_path):
    r = [2.0] * 5
    lines = [flaser(1.0, r, (0, 0, 0), (0, 0, 0)),
             flaser(1.5, r, (0.2, 0, 0.1), (0.2, 0, 0.1)),
             flaser(2.0, r, (0.2, 0, 0.3), (0.2, 0, 0.3)),
             flaser(2.5, r, (0.1, 0, 0.3), (0.1, 0, 0.3))]  # moved backwards along -x while facing ~+x
    rec = read_carmen(write(tmp_path, lines))
    # the arc that turns by 0.1 rad and ends 0.2 m away is 0.2 * 0.05 / sin(0.05) long
    np.testing.assert_allclose(rec.control[:, 1], [0, 0.4 * 0.05 / np.sin(0.05), 0, -0.2], atol=1e-6)
    np.testing.assert_allclose(rec.control[:, 2], [0, 0.2, 0.4, 0], atol=1e-6)
    assert rec.pose is None  # laser pose == odometry pose: not a corrected log
    # FLASER with 5 beams and no PARAMs: CARMEN's guess, 180 deg evenly from -90 deg
    np.testing.assert_allclose(rec.beam_angles, np.linspace(-np.pi / 2, np.pi / 2, 5), atol=1e-6)
    assert rec.range_max == 80.0


def test_corrected_log_keeps_the_laser_pose_as_reference(tmp_path):
    r = [2.0] * 4
    lines = ["PARAM robot_frontlaser_offset 0.1 host 0",
             # laser pose = raw odometry shifted by the laser offset on step 0, corrected afterwards
             flaser(1.0, r, (0.1, 0, 0), (0, 0, 0)),
             flaser(1.5, r, (0.35, 0.05, 0.02), (0.2, 0, 0)),
             flaser(2.0, r, (0.55, 0.1, 0.05), (0.4, 0, 0))]
    rec = read_carmen(write(tmp_path, lines, "corrected.clf"))
    assert rec.pose_kind == "reference"
    np.testing.assert_array_equal(rec.pose, np.float32([[0.1, 0, 0], [0.35, 0.05, 0.02], [0.55, 0.1, 0.05]]))
    # motion still comes from the raw odometry
    np.testing.assert_allclose(rec.control[1:, 1], [0.4, 0.4], atol=1e-6)
    # the same poses, but equal to odometry + offset everywhere: not corrected
    lines = ["PARAM robot_frontlaser_offset 0.1 host 0",
             flaser(1.0, r, (0.1, 0, 0), (0, 0, 0)), flaser(1.5, r, (0.3, 0, 0), (0.2, 0, 0))]
    assert read_carmen(write(tmp_path, lines, "raw.clf")).pose is None


def test_truepos_is_ground_truth_interpolated_to_laser_times(tmp_path):
    r = [2.0] * 3
    lines = [f"TRUEPOS 0 0 3.0 0 0 0 0.5 {HOST}", f"TRUEPOS 1 2 -3.0 0 0 0 1.5 {HOST}",
             flaser(0.5, r, (0, 0, 0), (0, 0, 0)), flaser(1.0, r, (0, 0, 0), (0, 0, 0)),
             flaser(2.0, r, (0, 0, 0), (0, 0, 0))]
    rec = read_carmen(write(tmp_path, lines))
    assert rec.pose_kind == "ground_truth"
    np.testing.assert_allclose(rec.pose[:2, :2], [[0, 0], [0.5, 1.0]], atol=1e-6)
    # yaw interpolated along the shorter arc through pi: 3.0 -> -3.0 is +0.283 rad, not -6 rad
    want = 3.0 + 0.5 * (2 * np.pi - 6.0)
    assert np.cos(rec.pose[1, 2]) == pytest.approx(np.cos(want), abs=1e-6)
    assert np.sin(rec.pose[1, 2]) == pytest.approx(np.sin(want), abs=1e-6)
    assert np.isnan(rec.pose[2]).all()  # after the last TRUEPOS


def test_robotlaser1_geometry_remissions_and_rear_laser(tmp_path):
    r = [1.0, 2.0, 9.0, 3.0, 4.0]
    lines = [robotlaser(5.0, r, (0.1, 0, 0), (0, 0, 0), tv=0.3, rv=0.1, remissions=(0.5,) * 5),
             robotlaser(5.2, r, (0.16, 0, 0.02), (0.06, 0, 0.02), tv=0.3, rv=0.1),
             robotlaser(5.1, [7.0, 7.0], (0, 0, 0), (0, 0, 0), start=-0.5, res=1.0, max_range=4.0,
                        kind="ROBOTLASER2"),
             robotlaser(5.3, [7.0, 7.0], (0, 0, 0), (0, 0, 0), start=-0.5, res=1.0, max_range=4.0,
                        kind="ROBOTLASER2")]
    path = write(tmp_path, lines)
    rec = read_carmen(path)
    assert rec.beam_count == 5
    np.testing.assert_allclose(rec.beam_angles, [-1.5, -0.75, 0, 0.75, 1.5], atol=1e-7)
    assert rec.range_max == 8.0
    assert rec.no_return_mask()[0].tolist() == [False, False, True, False, False]
    # these ROBOTLASER2 poses are not turned by pi as CARMEN's robot module writes a rear laser: the data win
    with pytest.warns(UserWarning, match=r"not turned at all 2 scans, where no laser offset is declared and CARMEN "
                                         r"turns a rear laser by 180 deg"):
        rear = read_carmen(path, laser="rear")
    assert rear.beam_count == 2 and rear.range_max == 4.0
    np.testing.assert_allclose(rear.beam_angles, [-0.5, 0.5])
    np.testing.assert_array_equal(rear.time, [5.1, 5.3])


def test_param_fov_and_resolution_for_flaser(tmp_path):
    lines = ["PARAM laser_front_laser_fov 100 host 0", "PARAM laser_front_laser_resolution 25 host 0",
             flaser(1.0, [1] * 5, (0, 0, 0), (0, 0, 0))]
    rec = read_carmen(write(tmp_path, lines))
    np.testing.assert_allclose(np.degrees(rec.beam_angles), [-50, -25, 0, 25, 50], atol=1e-4)


def test_hijack_comment_flags_the_next_scan(tmp_path):
    r = [1.0] * 3
    lines = [flaser(1.0, r, (0, 0, 0), (0, 0, 0)), "# HIJACK", flaser(2.0, r, (0, 0, 0), (0, 0, 0)),
             "HIJACK", flaser(3.0, r, (0, 0, 0), (0, 0, 0))]
    assert read_carmen(write(tmp_path, lines)).hijack.tolist() == [False, True, True]


@pytest.mark.parametrize("options", [
    {"mag": "", "compass": False}, {"pose_kind": "reference", "mag": "", "compass": False},
    {"pose_kind": None, "mag": "", "compass": False}, {"even_angles": False, "mag": "", "compass": False},
    {"hijack_at": (0, 3, 11), "mag": "", "compass": False, "nan_pose_rows": (2,)},
    {"seed": 4, "steps": 30, "beams": 181, "mag": "", "compass": False},
])
def test_round_trip_is_exact_for_what_carmen_carries(tmp_path, options):
    rec = make_recording(dt_from_time=True, **options)
    for name in ("clf", "log"):
        path = tmp_path / f"rt.{name}"
        save_recording(rec, path)
        back = load_recording(path)
        assert rec.equals(back), describe_difference(rec, back)
        assert back.metadata["sensor"] == "test scanner" and back.metadata["world"] == "unit-test"


def test_round_trip_drops_the_magnetometer(tmp_path):
    rec = make_recording(dt_from_time=True)
    write_carmen(rec, tmp_path / "m.log")
    back = read_carmen(tmp_path / "m.log")
    assert not back.has_mag and not back.has_compass
    np.testing.assert_array_equal(back.ranges, rec.ranges)
    np.testing.assert_array_equal(back.control, rec.control)


def test_180_deg_carmen_guess_matches_default_and_writer_adds_no_angle_params(tmp_path):
    rec = make_recording(dt_from_time=True, beams=181, mag="", compass=False)
    import dataclasses
    rec = dataclasses.replace(rec, beam_angles=carmen_guess_angles(181))
    write_carmen(rec, tmp_path / "g.log")
    text = (tmp_path / "g.log").read_text()
    assert "magslam_angle" not in text and "magslam_beam_angles" not in text
    assert read_carmen(tmp_path / "g.log").equals(rec)


@pytest.mark.parametrize("line, message", [
    ("FLASER 3 1 2", r"run\.log:2: FLASER declares 3 readings but the line has only 2 more fields"),
    ("FLASER x 1 2", r"run\.log:2: FLASER reading count must be an integer, got 'x'"),
    ("FLASER 3 1 2 abc 0 0 0 0 0 0 1 h 1", r"run\.log:2: FLASER ranges must be numbers \[m\]"),
    ("FLASER 3 1 2 -3 0 0 0 0 0 0 1 h 1", r"run\.log:2: FLASER ranges must be >= 0 \[m\] \(a negative finite reading\)"),
    ("FLASER 3 1 2 1e400 0 0 0 0 0 0 1 h 1", r"run\.log:2: FLASER ranges must fit float32 \(reading 3 '1e400'\)"),
    ("FLASER 4 1 2 3 4 0 0 0 0 0 0 2 h 2", r"run\.log:2: FLASER has 4 readings, expected 3 like the first scan"),
    ("FLASER 3 1 2 3 0 0 0 0 0", r"run\.log:2: FLASER has 9 fields, expected 'FLASER n r1\.\.rn x y theta"),
    ("FLASER 3 1 2 3 0 0 0 0 0 0 zz h 1", r"run\.log:2: FLASER field 'zz' is not a number"),
    ("ODOM 1 2 3", r"run\.log:2: ODOM has 3 fields, expected 'ODOM x y theta tv rv accel timestamp"),
    ("ODOM 1 2 inf 0 0 0 1 h 1", r"run\.log:2: ODOM holds a non-finite value"),
    ("TRUEPOS 1 2", r"run\.log:2: TRUEPOS has 2 fields"),
    ("PARAM lonely", r"run\.log:2: PARAM needs a name and a value"),
    ("flaser 3 1 2 3", r"run\.log:2: expected a CARMEN message name \(FLASER, ROBOTLASER1, ODOM, TRUEPOS, PARAM, "
                       r"\.\.\.\), got 'flaser'"),
    ("FLASER 1 5 0 0 0 0 0 0 2 h 2", r"run\.log:2: FLASER has 1 readings, expected at least 2"),
    ("ROBOTLASER1 0 -1 2 1 0 0.01 0 3 1 2 3 0 0 0 0 0 0 0 0 0 0 0 0 2 h 2",
     r"run\.log:2: ROBOTLASER1 needs angular_res > 0 and max_range > 0"),
    ("ROBOTLASER1 0 -1 2 1 8 0.01 0 3 1 2 3 30 0 0 0 0 0 0 0 0 0 0 0 0 2 h 2",
     r"run\.log:2: ROBOTLASER1 declares 30 remissions but the line has only 15 more fields"),
    ("ROBOTLASER1 0 -1 2 1 8 0.01 0 3 1 2 3 0 0 0 0 0 0 0 0 0 0 0 2 h 2",
     r"run\.log:2: ROBOTLASER1 field 'h' is not a number \(expected '\.\.\. laser_x laser_y laser_theta robot_x"),
])
def test_malformed_lines_name_file_line_and_expectation(tmp_path, line, message):
    path = write(tmp_path, ["FLASER 3 1 2 3 0 0 0 0 0 0 1.0 h 1", line])
    with pytest.raises(MagslamError, match=message):
        read_carmen(path)


def test_no_laser_messages(tmp_path):
    with pytest.raises(MagslamError, match=r"run\.log:2: no FLASER, ROBOTLASER1 or RAWLASER1 messages found "
                                           r"\(expected a CARMEN laser log\)$"):
        read_carmen(write(tmp_path, ["PARAM a 1 h 0", odom(1, 0, 0, 0, 0, 0)]))
    with pytest.raises(MagslamError, match=r"run\.log:1: no RLASER, ROBOTLASER2 or RAWLASER2 messages found "
                                           r"\(expected a CARMEN laser log\); it has FLASER lines: laser=front reads "
                                           r"them$"):
        read_carmen(write(tmp_path, [flaser(1.0, [1, 2], (0, 0, 0), (0, 0, 0))]), laser="rear")


def test_bad_params_and_options(tmp_path):
    lines = ["PARAM robot_front_laser_max far h 0", flaser(1.0, [1, 2], (0, 0, 0), (0, 0, 0))]
    with pytest.raises(MagslamError, match=r"run\.log:1: PARAM robot_front_laser_max must be a number, got 'far'"):
        read_carmen(write(tmp_path, lines))
    path = write(tmp_path, [flaser(1.0, [1, 2], (0, 0, 0), (0, 0, 0))])
    with pytest.raises(MagslamError, match=r"run\.log: laser must be 'front' or 'rear', got 'top'"):
        read_carmen(path, laser="top")
    with pytest.raises(MagslamError, match=r"run\.log: motion='odom' but the log has no ODOM messages"):
        read_carmen(path, motion="odom")
    with pytest.raises(MagslamError, match=r"run\.log: unknown CARMEN reader options \['scan_topic'\]"):
        read_carmen(path, scan_topic="/scan")


@pytest.mark.parametrize("field", ["time", "control"])
def test_the_writer_refuses_what_the_reader_would_refuse_and_writes_nothing(tmp_path, field):
    """Every number of a CARMEN line must fit float32 for the reader (and CARMEN's own readers); a
    recording with stamps beyond it (a text log's time0 of 1e39) or a dead-reckoned path beyond it
    (a speed of 3e38 m/s for 2 s) was written as a log that then read as an error at its ODOM line.
    The writer refuses such a recording with one error and leaves no file."""
    steps = 3
    time = np.arange(steps) * 1.0 + (1e39 if field == "time" else 0.0)
    control = np.column_stack([np.r_[0.0, np.ones(steps - 1)], np.zeros((steps, 2))])
    if field == "control":
        control[1:, 1] = 3e38
    rec = Recording(time=time, ranges=np.ones((steps, 4)), beam_angles=np.linspace(-1, 1, 4), range_min=0.0,
                    range_max=5.0, no_return=5.0, control=control)
    path = tmp_path / "out.log"
    with pytest.raises(MagslamError, match=r"out\.log: cannot write: .*float32"):
        write_carmen(rec, path)
    assert not path.exists() and list(tmp_path.iterdir()) == []
