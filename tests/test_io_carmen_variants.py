"""CARMEN layouts that public logs use beyond the four in shared/datasets (docs/FORMATS.md "CARMEN").

Each fixture is a few lines in the layout CARMEN's own logger (``carmen_logwrite_*``), Dirk
Haehnel's logtools converter or a ROS-to-CARMEN script writes; the assertions are what the
reader must make of it.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io import load_recording
from magslam_warp.io.carmen import read_carmen, write_carmen

TAIL = "nohost {ts}"


def flaser(ts, ranges, pose=(0.0, 0.0, 0.0), odom=None, kind="FLASER"):
    odom = pose if odom is None else odom
    return (f"{kind} {len(ranges)} {' '.join(map(str, ranges))} {' '.join(map(str, pose))} "
            f"{' '.join(map(str, odom))} {ts} nohost {ts}")


def config(n, start=-1.570796, fov=3.141593, max_range=8.0):
    return f"0 {start} {fov} {fov / (n - 1)} {max_range} 0.01 0"


def robotlaser(ts, ranges, pose=(0.0, 0.0, 0.0), kind="ROBOTLASER1", remissions=(), **geometry):
    p = " ".join(map(str, pose))
    return (f"{kind} {config(len(ranges), **geometry)} {len(ranges)} {' '.join(map(str, ranges))} "
            f"{len(remissions)} {' '.join(map(str, remissions))} {p} {p} 0.0 0.0 0.55 0.375 1000000 {ts} nohost {ts}")


def rawlaser(ts, ranges, kind="RAWLASER1", remissions=(), **geometry):
    return (f"{kind} {config(len(ranges), **geometry)} {len(ranges)} {' '.join(map(str, ranges))} "
            f"{len(remissions)} {' '.join(map(str, remissions))} {ts} nohost {ts}")


def odom(ts, x, y=0.0, th=0.0, tv=0.0, rv=0.0):
    return f"ODOM {x} {y} {th} {tv} {rv} 0.000000 {ts} nohost {ts}"


def write(tmp_path, lines, name="run.log", newline="\n", encoding="utf-8"):
    path = tmp_path / name
    path.write_bytes((newline.join(lines) + newline).encode(encoding))
    return path


def read(path, **options):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = read_carmen(path, **options)
    return rec, [str(w.message) for w in caught]


def test_inf_nan_and_zero_readings_are_no_returns_and_dropouts(tmp_path):
    # ROS-to-CARMEN scripts print a LaserScan's +inf (no return, REP 117), -inf (too close) and nan;
    # Hokuyo and converted logs write 0 for "no echo", which GMapping skips (r == 0.0 is no reading)
    lines = ["PARAM robot_front_laser_max 30.0 nohost 0",
             flaser(1.0, [1.5, "inf", "nan", "-inf", 0.0, 2.0]),
             flaser(2.0, [1.5, "Infinity", 0, 2.5, 3.0, "+inf"], (0.1, 0.0, 0.0))]
    rec, said = read(write(tmp_path, lines))
    nan = np.nan
    np.testing.assert_array_equal(rec.ranges, np.array([[1.5, 30.0, nan, nan, nan, 2.0],
                                                        [1.5, 30.0, nan, 2.5, 3.0, 30.0]], np.float32))
    assert rec.range_max == 30.0 and rec.no_return == 30.0
    assert said == [f"{tmp_path / 'run.log'}: 2 laser readings of 0 m became dropouts (no echo: a laser measures no "
                    "distance of 0, and GMapping skips r == 0)",
                    f"{tmp_path / 'run.log'}: 5 laser readings measured nothing: 3 'inf' became no-returns (30 m); "
                    "1 'nan', 1 '-inf' became dropouts"]
    # a no-return clears free space, a dropout neither marks nor clears a cell: both are "not a hit"
    assert rec.no_return_mask()[0].tolist() == [False, True, True, True, True, False]


def test_a_log_without_such_readings_reports_nothing(tmp_path):
    rec, said = read(write(tmp_path, [flaser(1.0, [1.0, 2.0, 3.0]), flaser(2.0, [1.0, 2.0, 3.0], (0.1, 0, 0))]))
    assert said == [] and np.isfinite(rec.ranges).all()


def test_rawlaser_with_odom_takes_the_odometry_pose_at_its_stamp(tmp_path):
    # CARMEN's laser-new module logs RAWLASER1 (no pose); without the robot module running there is
    # no ROBOTLASER1, only ODOM beside it. The robot module would interpolate odometry to the scan.
    lines = ["PARAM robot_frontlaser_offset 0.2 nohost 0",
             odom(0.5, 0.0), rawlaser(1.0, [1.0, 2.0, 3.0], max_range=5.6, start=-2.094395, fov=4.18879),
             odom(1.5, 1.0, 0.0, 0.2), rawlaser(2.0, [1.0, 2.5, 3.0], max_range=5.6, start=-2.094395, fov=4.18879),
             odom(2.5, 2.0, 0.0, 0.4), rawlaser(3.0, [1.0, 2.0, 3.5], max_range=5.6, start=-2.094395, fov=4.18879)]
    rec, said = read(write(tmp_path, lines))
    assert rec.step_count == 3 and rec.pose is None          # raw odometry, not a reference
    assert rec.range_max == pytest.approx(5.6) and rec.laser_offset == pytest.approx(0.2)
    assert rec.metadata["no_return_source"] == "RAWLASER1 max_range"
    np.testing.assert_allclose(rec.beam_angles, [-2.094395, 0.0, 2.094395], atol=1e-6)
    # the odometry at the scans: (0.5, 0, 0.1), (1.5, 0, 0.3) interpolated, (2, 0, 0.4) held at the end;
    # the motion between them keeps each chord and heading change exactly
    dr = rec.dead_reckoning(start=(0.5, 0.0, 0.1), restart_at_hijack=False)
    np.testing.assert_allclose(dr[:, 2], [0.1, 0.3, 0.4], atol=1e-6)
    np.testing.assert_allclose(np.hypot(*np.diff(dr[:, :2], axis=0).T), [1.0, 0.5], atol=1e-5)
    assert said == [f"{tmp_path / 'run.log'}: RAWLASER1 scans carry no pose: each takes the ODOM pose interpolated "
                    "to its stamp (1 outside the ODOM stream's time span hold its nearest pose)"]


def test_rawlaser_without_odom_is_refused_at_its_first_line(tmp_path):
    path = write(tmp_path, ["PARAM a 1 nohost 0", rawlaser(1.0, [1.0, 2.0, 3.0]), rawlaser(2.0, [1.0, 2.0, 3.0])])
    with pytest.raises(MagslamError, match=r"run\.log:2: RAWLASER1 carries no pose and the log has no ODOM messages "
                                           r"to give one"):
        read_carmen(path)


def test_rawlaser_beside_robotlaser_is_carmens_normal_layout(tmp_path):
    # CARMEN >= 0.6 logs each scan twice: RAWLASER1 from the laser, ROBOTLASER1 from the robot module
    lines = [rawlaser(1.0, [1, 2, 3]), robotlaser(1.0, [1, 2, 3]), odom(1.0, 0.0),
             rawlaser(2.0, [1, 2, 4]), robotlaser(2.0, [1, 2, 4], (0.1, 0, 0)), odom(2.0, 0.1)]
    rec, said = read(write(tmp_path, lines))
    assert rec.step_count == 2 and said == []
    assert rec.metadata["carmen_skipped"] == "RAWLASER1=2"


def test_flaser_and_robotlaser_of_one_laser_are_not_read_twice(tmp_path):
    # a converted log holding both spellings of every scan gave twice the steps, every other one dt = 0
    lines = ["# HIJACK", robotlaser(1.0, [1, 2, 3]), flaser(1.0, [1, 2, 3]),
             robotlaser(2.0, [1, 2, 4], (0.1, 0, 0)), "# HIJACK", flaser(2.0, [1, 2, 4], (0.1, 0, 0)),
             robotlaser(3.0, [1, 2, 5], (0.2, 0, 0)), flaser(3.0, [1, 2, 5], (0.2, 0, 0))]
    rec, said = read(write(tmp_path, lines))
    assert rec.step_count == 3 and rec.range_max == 8.0
    assert rec.hijack.tolist() == [True, False, True]        # the mark after ROBOTLASER1 of t=2 flags t=3
    assert rec.metadata["carmen_skipped"] == "FLASER=3"
    assert said == [f"{tmp_path / 'run.log'}: the log holds ROBOTLASER1 (3) and FLASER (3) lines for the front laser: "
                    "read ROBOTLASER1, the others are skipped (the same scans written twice)"]


def test_a_rear_laser_log_read_for_the_front_names_the_option(tmp_path):
    path = write(tmp_path, [robotlaser(1.0, [1, 2, 3], kind="ROBOTLASER2"), robotlaser(2.0, [1, 2, 3], kind="ROBOTLASER2")])
    with pytest.raises(MagslamError, match=r"run\.log:2: no FLASER, ROBOTLASER1 or RAWLASER1 messages found \(expected "
                                           r"a CARMEN laser log\); it has ROBOTLASER2 lines: laser=rear reads them"):
        read_carmen(path)
    assert read(path, laser="rear")[0].step_count == 2


def test_robotlaser_remissions_and_a_wide_hokuyo_scan(tmp_path):
    # a UTM-30LX: 1081 beams over 270 deg, remission_mode 1 with one remission per beam
    n = 1081
    ranges = [round(2.0 + 0.001 * k, 3) for k in range(n)]
    rem = [float(k % 7) for k in range(n)]
    lines = [robotlaser(1.0, ranges, remissions=rem, start=-2.356194, fov=4.712389, max_range=30.0),
             robotlaser(2.0, ranges, (0.1, 0, 0), remissions=rem, start=-2.356194, fov=4.712389, max_range=30.0)]
    rec, said = read(write(tmp_path, lines))
    assert rec.beam_count == n and said == []
    np.testing.assert_allclose(rec.beam_angles[[0, 540, -1]], [-2.356194, 0.0, 2.356194], atol=1e-5)
    np.testing.assert_array_equal(rec.ranges[0], np.array(ranges, np.float32))


def test_a_wide_flaser_without_params_is_guessed_as_carmen_does_and_said(tmp_path):
    n = 683                                                   # a Hokuyo URG-04LX: 240 deg
    lines = [flaser(1.0, [2.0] * n), flaser(2.0, [2.0] * n, (0.1, 0, 0))]
    rec, said = read(write(tmp_path, lines))
    np.testing.assert_allclose(rec.beam_angles[[0, -1]], [-np.pi / 2, np.pi / 2], atol=1e-6)
    assert len(said) == 1 and "683 beams and no PARAM laser_front_laser_fov / laser_front_laser_resolution: spread " \
                              "over 180 deg from -90 deg" in said[0]
    with_params = ["PARAM laser_front_laser_fov 240 nohost 0", "PARAM laser_front_laser_resolution 0.3515625 nohost 0",
                   *lines]
    rec, said = read(write(tmp_path, with_params, "p.log"))
    assert said == [] and rec.beam_angles[0] == pytest.approx(np.radians(-120), abs=1e-5)
    np.testing.assert_allclose(np.diff(rec.beam_angles), np.radians(0.3515625), atol=1e-6)
    # what the writer writes for such a scan reads back without the guess, exactly
    write_carmen(rec, tmp_path / "back.log")
    back, said = read(tmp_path / "back.log")
    assert said == [] and back.equals(rec)


@pytest.mark.parametrize("variant", ["crlf", "tabs", "scientific", "bom", "latin1-host", "no-logger-fields"])
def test_the_same_log_in_other_spellings_reads_the_same(tmp_path, variant):
    plain = ["# CARMEN Logfile", "PARAM robot_front_laser_max 20.0 b21 1134863807.658743",
             odom(10.0, 0.0, 0.0, 0.0, 0.1, 0.0), flaser(10.0, [1.25, 2.5, 3.0]),
             odom(11.0, 0.1, 0.0, 0.0, 0.1, 0.0), flaser(11.0, [1.25, 2.5, 3.5], (0.1, 0.0, 0.0))]
    want, _ = read(write(tmp_path, plain, "plain.log"))
    lines, newline, encoding = list(plain), "\n", "utf-8"
    if variant == "crlf":
        newline = "\r\n"
    elif variant == "tabs":
        lines = [line.replace(" ", "\t") if not line.startswith("#") else line for line in lines]
    elif variant == "scientific":
        lines[3] = lines[3].replace("1.25 2.5 3.0", "1.25e+00 2.5E0 3e0").replace(" 10.0 ", " 1.0e+01 ")
    elif variant == "bom":
        lines[0] = "\ufeff" + lines[0]
    elif variant == "latin1-host":
        lines = [line.replace("nohost", "r\u00f6bot") for line in lines]
        encoding = "latin-1"
    elif variant == "no-logger-fields":
        lines = [line.rsplit(" ", 2)[0] if line.startswith(("ODOM", "FLASER")) else line for line in lines]
    rec, said = read(write(tmp_path, lines, newline=newline, encoding=encoding))
    assert said == []
    for name in ("time", "ranges", "beam_angles", "control", "hijack"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(want, name), err_msg=name)
    assert (rec.range_max, rec.no_return) == (want.range_max, want.no_return)


def test_a_gzipped_clf_with_rawlaser_reads_through_load_recording(tmp_path):
    import gzip

    lines = [odom(0.0, 0.0), rawlaser(0.5, [1, 2, 3]), odom(1.0, 1.0), rawlaser(1.0, [1, 2, 3]), odom(1.5, 1.5)]
    path = tmp_path / "aces.clf.gz"
    path.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(path)
    assert rec.step_count == 2 and rec.control[1, 1] == pytest.approx(1.0)   # 0.5 m in 0.5 s


def rear_pose(odom, offset):
    """CARMEN's robot module: a rear laser's pose is the odometry turned by pi, shifted along that heading."""
    x, y, th = odom
    lth = float(np.arctan2(np.sin(th + np.pi), np.cos(th + np.pi)))
    return (round(x + offset * np.cos(lth), 6), round(y + offset * np.sin(lth), 6), round(lth, 6))


def test_a_rear_laser_looks_backwards_as_carmen_logs_it(tmp_path):
    # before: the laser-line heading (odometry + pi) made every raw rear log "corrected", its laser poses
    # the reference, and the scan was mapped ahead of the robot although the laser looked behind it
    odoms = [(0.0, 0.0, 0.0), (0.5, 0.1, 0.3), (1.0, 0.3, 0.6)]
    lines = ["PARAM robot_rearlaser_offset 0.3 nohost 0"]
    for k, o in enumerate(odoms):
        lines += [odom(float(k), *o), flaser(float(k), [1.0, 2.0, 3.0], rear_pose(o, 0.3), o, kind="RLASER")]
    rec, said = read(write(tmp_path, lines), laser="rear")
    assert said == [] and rec.pose is None and rec.laser_offset == pytest.approx(-0.3)
    np.testing.assert_allclose(rec.beam_angles, [np.pi / 2, np.pi, 3 * np.pi / 2], atol=1e-6)
    assert "turned by 180 deg (a rear laser looks backwards)" in rec.metadata["pose_source"]
    write_carmen(rec, tmp_path / "back.log")                 # written as a front laser facing 90..270 deg
    back, said = read(tmp_path / "back.log")
    assert said == [] and back.equals(rec)


def test_a_corrected_rear_log_gives_poses_headed_like_the_robot(tmp_path):
    odoms = [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (1.0, 0.0, 0.0)]
    corrected = [(0.0, 0.0, 0.0), (0.48, 0.05, 0.1), (0.95, 0.12, 0.2)]
    lines = [flaser(float(k), [1.0, 2.0, 3.0], rear_pose(c, 0.0), o, kind="RLASER")
             for k, (o, c) in enumerate(zip(odoms, corrected))]
    rec, _ = read(write(tmp_path, lines), laser="rear")
    assert rec.pose_kind == "reference"
    np.testing.assert_allclose(rec.pose, corrected, atol=1e-5)


def test_rawlaser2_takes_the_odometry_pose_turned_backwards(tmp_path):
    lines = ["PARAM robot_rearlaser_offset 0.2 nohost 0", odom(0.0, 0.0), rawlaser(0.5, [1, 2, 3], kind="RAWLASER2"),
             odom(1.0, 1.0), rawlaser(1.0, [1, 2, 3], kind="RAWLASER2")]
    rec, _ = read(write(tmp_path, lines), laser="rear")
    assert rec.pose is None and rec.laser_offset == pytest.approx(-0.2)
    np.testing.assert_allclose(rec.beam_angles[[0, -1]], [np.pi / 2, 3 * np.pi / 2], atol=1e-5)


@pytest.mark.parametrize("line, message", [
    # an ODOM without its accel field: the stamp lands in accel and the host in the stamp
    ("ODOM 0.1 0 0 0.2 0 2.0 nohost 2.0", r"run\.log:2: ODOM field 'nohost' is not a number \(expected 'ODOM x y "
                                          r"theta tv rv accel timestamp'\)"),
    ("RAWLASER1 0 -1.5 3.0 1.5 8 0.01 0 3 1 2 3 6 1 2 2.0 nohost 2.0",
     r"run\.log:2: RAWLASER1 declares 6 remissions but the line has only 5 more fields"),
    ("RAWLASER1 0 -1.5 3.0 1.5 8 0.01 0 3 1 2 3 0 2.0 nohost 2.0 extra", r"run\.log:2: RAWLASER1 has 4 fields after "
                                                                        r"'RAWLASER1 \.\.\. remissions'"),
    ("RAWLASER1 0 -1.5 3.0 0 8 0.01 0 3 1 2 3 0 2.0 nohost 2.0", r"run\.log:2: RAWLASER1 needs angular_res > 0"),
])
def test_malformed_variant_lines_name_the_line(tmp_path, line, message):
    with pytest.raises(MagslamError, match=message):
        read_carmen(write(tmp_path, [odom(1.0, 0.0), line, rawlaser(3.0, [1, 2, 3])]))


def test_unusable_ipc_stamps_give_way_to_usable_logger_stamps(tmp_path):
    # ipc_timestamp 0 on every line (a converter that had none), the logger's clock in the last field
    lines = []
    for k in range(6):
        t = 100.0 + 0.25 * k
        lines.append(f"ODOM {0.1 * k} 0 0 0.4 0 0 0.0 nohost {t - 0.01}")
        lines.append(f"FLASER 3 1 2 3 {0.1 * k} 0 0 {0.1 * k} 0 0 0.0 nohost {t}")
    rec, said = read(write(tmp_path, lines))
    np.testing.assert_allclose(rec.time, 100.0 + 0.25 * np.arange(6))
    np.testing.assert_allclose(rec.control[1:, 1], 0.4)           # ODOM tv, matched on the same clock
    assert rec.metadata["time_repair"] == "logger"
    assert said == [f"{tmp_path / 'run.log'}: laser ipc_timestamps have no usable resolution (1 distinct values for 6 "
                    "scans): every message takes its logger_timestamp instead (the logger's clock, which CARMEN's "
                    "playback and GMapping read)"]
    # without logger stamps on the ODOM lines the streams cannot share a clock: the derived clock as before
    no_odom_logger = [line.rsplit(" ", 2)[0] if line.startswith("ODOM") else line for line in lines]
    rec, _ = read(write(tmp_path, no_odom_logger, "b.log"), motion="poses")
    assert rec.metadata["time_repair"] == "clock"


def test_usable_ipc_stamps_are_kept_whatever_the_logger_says(tmp_path):
    lines = [f"FLASER 3 1 2 3 {0.1 * k} 0 0 {0.1 * k} 0 0 {10.0 + k} nohost {0.5 * k}" for k in range(4)]
    rec, said = read(write(tmp_path, lines))
    np.testing.assert_allclose(rec.time, 10.0 + np.arange(4))
    assert rec.metadata["time_repair"] == "as logged" and said == []


def test_laser_lines_with_zero_odometry_take_it_from_the_odom_stream(tmp_path):
    # a converter that wrote 0 0 0 0 0 0 for the FLASER poses and the odometry on ODOM lines (tv = rv = 0):
    # the motion came from the constant laser-line poses, so the robot never moved
    lines = []
    for k in range(4):
        lines += [odom(1.0 * k, 0.5 * k, 0.0, 0.1 * k), flaser(1.0 * k, [1.0, 2.0, 3.0])]
    rec, said = read(write(tmp_path, lines))
    dr = rec.dead_reckoning(start=(0.0, 0.0, 0.0), restart_at_hijack=False)
    np.testing.assert_allclose(dr[:, 2], 0.1 * np.arange(4), atol=1e-6)
    np.testing.assert_allclose(np.hypot(*np.diff(dr[:, :2], axis=0).T), 0.5, atol=1e-6)
    assert rec.pose is None
    assert said == [f"{tmp_path / 'run.log'}: FLASER lines hold one odometry pose throughout while the ODOM stream "
                    "moves: they carry no odometry: each takes the ODOM pose interpolated to its stamp"]
    # a robot that stands still throughout is not that
    still = [line for k in range(3) for line in (odom(1.0 * k, 0.0), flaser(1.0 * k, [1.0, 2.0, 3.0]))]
    rec, said = read(write(tmp_path, still, "still.log"))
    assert said == [] and np.all(rec.control[:, 1:] == 0)


def test_rawlaser_with_stamps_without_resolution_takes_the_odom_message_before_it(tmp_path):
    # every stamp printed as 1.13486e+09 (csail's six significant digits): time cannot place the scans
    lines = []
    for k in range(4):
        lines += [odom(1.13486e9, 0.5 * k, 0.0, 0.0), rawlaser(1.13486e9, [1, 2, 3])]
    rec, said = read(write(tmp_path, lines), motion="poses")
    dr = rec.dead_reckoning(start=(0.0, 0.0, 0.0), restart_at_hijack=False)
    np.testing.assert_allclose(dr[:, 0], 0.5 * np.arange(4), atol=1e-6)
    assert f"{tmp_path / 'run.log'}: RAWLASER1 scans carry no pose: each takes the ODOM pose of the ODOM message " \
           "before it in the file (the stamps have no usable resolution)" in said
