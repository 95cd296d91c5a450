"""CARMEN logs as real robots write them: each defect of the public logs, crafted small, read and repaired.

Time stamps that go backwards, repeat while moving or have no resolution; a field of view in
radians; no-return readings at a sensor-specific maximum; a front-laser offset; raw vs corrected;
field counts; trailing HIJACK marks; gzipped logs.
"""

from __future__ import annotations

import gzip
import warnings

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io import detect_format, load_recording, summarize
from magslam_warp.io.carmen import read_carmen
from magslam_warp.io.carmen_repairs import clock_period_from_motion, find_no_return, repair_stamps, scan_geometry

HOST = "nohost 0.0"


def flaser(ts, ranges, pose, odom=None):
    odom = pose if odom is None else odom
    return (f"FLASER {len(ranges)} {' '.join(f'{r:g}' for r in ranges)} {' '.join(map(str, pose))} "
            f"{' '.join(map(str, odom))} {ts} {HOST}")


def odom_line(ts, x, y, th):
    return f"ODOM {x} {y} {th} 0 0 0 {ts} {HOST}"


def write(tmp_path, lines, name="run.log"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def read(path, **options):
    """Read with warnings captured: (recording, warning texts)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = read_carmen(path, **options)
    return rec, [str(w.message) for w in caught]


def straight(stamps, step=0.1, beams=5):
    """FLASER lines of a robot driving along +x by ``step`` per scan."""
    return [flaser(t, [2.0] * beams, (round(k * step, 6), 0, 0)) for k, t in enumerate(stamps)]


# --- time --------------------------------------------------------------------------------------
def test_backwards_stamp_is_set_between_its_neighbours_with_one_warning(tmp_path):
    path = write(tmp_path, straight([1.0, 1.2, 1.4, 1.1, 1.8, 2.0]))
    rec, caught = read(path)
    np.testing.assert_allclose(rec.time, [1.0, 1.2, 1.4, 1.6, 1.8, 2.0])
    assert np.all(rec.control[1:, 0] > 0) and np.all(rec.control[1:, 1] > 0)   # motion kept on every step
    assert len(caught) == 1
    assert caught[0].startswith(f"{path}: laser time stamps go backwards at 1 of 6 scans (first at line 4)")
    assert "-o time=strict" in caught[0]
    summary = summarize(rec)
    assert summary["repairs"] == [caught[0][len(f"{path}: "):]]
    assert summary["time_source"] == "the logged stamps, repaired"


def test_a_run_of_backwards_stamps_is_spread_evenly():
    t = np.array([0.0, 1.0, 2.0, 1.5, 1.7, 3.0])
    bad = np.diff(t) <= 0
    bad[3] = True                         # 1.7 is after 1.5 but still before 2.0: part of the same run
    np.testing.assert_allclose(repair_stamps(t, bad), [0, 1, 2, 2 + 1 / 3, 2 + 2 / 3, 3])
    # a bad run at the end continues at the median good step
    np.testing.assert_allclose(repair_stamps(np.array([0.0, 0.5, 1.0, 0.2]), np.array([False, False, True])),
                               [0, 0.5, 1.0, 1.5])


def test_strict_policy_keeps_the_refusal(tmp_path):
    path = write(tmp_path, straight([1.0, 1.2, 1.4, 1.1, 1.8, 2.0]))
    with pytest.raises(MagslamError, match=r"run\.log:4: laser time stamp goes backwards \(1\.1 after 1\.4\)"):
        read_carmen(path, time="strict")
    with pytest.raises(MagslamError, match=r"time must be 'repair' or 'strict', got 'lax'"):
        read_carmen(path, time="lax")


def test_repeated_stamp_while_moving_is_never_silent(tmp_path):
    path = write(tmp_path, straight([1.0, 1.5, 1.5, 2.5]))
    rec, caught = read(path)
    np.testing.assert_allclose(rec.time, [1.0, 1.5, 2.0, 2.5])
    np.testing.assert_allclose(rec.control[1:, 1], 0.2, rtol=1e-6)   # 0.1 m per 0.5 s on every step
    assert len(caught) == 1 and "repeat while the robot moves at 1 of 4 scans (first at line 3)" in caught[0]
    with pytest.raises(MagslamError, match=r"run\.log:3: laser time stamp repeats \(1\.5\) while the robot moves"):
        read_carmen(path, time="strict")
    # a repeated stamp of a robot standing still loses nothing: kept as it is, no warning
    lines = [flaser(1.0, [2.0] * 5, (0, 0, 0)), flaser(1.5, [2.0] * 5, (0, 0, 0)), flaser(1.5, [2.0] * 5, (0, 0, 0))]
    rec, caught = read(write(tmp_path, lines, "still.log"))
    assert rec.time.tolist() == [1.0, 1.5, 1.5] and caught == []


def csail_like(odom_stamps_usable=False, params=True):
    """8 scans printed with 6 significant digits (all stamps equal), 2 ODOM lines of 0.1 m before each."""
    lines = ["PARAM robot_max_t_vel 0.5 b21 1134863807.65", "PARAM robot_max_r_vel 0.8 b21 1134863807.65"] if params \
        else []
    x, tick = 0.0, 0
    for k in range(8):
        for _ in range(2):
            x += 0.1
            tick += 1
            lines.append(odom_line(100.0 + 0.25 * tick if odom_stamps_usable else 1.13486e+09, round(x, 6), 0, 0))
        lines.append(flaser("1.13486e+09", [2.0] * 5, (round(x, 6), 0, 0)))
    return lines


def test_stamps_without_resolution_get_a_clock_from_the_odometry(tmp_path):
    path = write(tmp_path, csail_like())
    rec, caught = read(path)
    # 0.1 m per ODOM message at the robot's 0.5 m/s limit: 0.2 s per message, 2 messages per scan
    np.testing.assert_allclose(np.diff(rec.time), 0.4, rtol=1e-6)
    assert rec.time[0] == 1.13486e9
    np.testing.assert_allclose(rec.control[1:, 1], 0.5, rtol=1e-5)
    assert len(caught) == 1
    assert ("laser time stamps have no usable resolution (1 distinct values for 8 scans): replaced by a clock of "
            "0.2 s per ODOM message") in caught[0]
    assert rec.metadata["time_repair"] == "clock"
    assert summarize(rec)["duration_s"] == pytest.approx(2.8)
    rec, _ = read(path, clock_period=0.5)
    np.testing.assert_allclose(np.diff(rec.time), 1.0, rtol=1e-6)
    with pytest.raises(MagslamError, match=r"run\.log: laser time stamps have no usable resolution \(1 distinct "
                                           r"values for 8 scans\); -o time=repair derives a clock"):
        read_carmen(path, time="strict")


def test_stamps_without_resolution_take_usable_odom_stamps(tmp_path):
    rec, caught = read(write(tmp_path, csail_like(odom_stamps_usable=True)))
    np.testing.assert_allclose(rec.time, 100.0 + 0.25 * (2 + 2 * np.arange(8)))
    assert "each scan takes the stamp of the ODOM message before it" in caught[0]


def test_clock_period_from_motion_is_a_percentile_of_the_time_each_move_needs():
    poses = np.zeros((101, 3))
    poses[1:, 0] = np.cumsum(np.linspace(0.01, 0.2, 100))     # moves of 0.01 .. 0.2 m
    need = np.linspace(0.01, 0.2, 100) / 0.5
    assert clock_period_from_motion(poses, 0.5, 1.0) == pytest.approx(np.percentile(need, 95))
    turns = np.zeros((3, 3))
    turns[:, 2] = [0.0, 0.4, 0.8]                                # turning in place at the 0.8 rad/s limit
    assert clock_period_from_motion(turns, 0.5, 0.8) == pytest.approx(0.5)
    assert clock_period_from_motion(np.zeros((5, 3)), 0.5, 0.8) == 1.0


# --- scan geometry ----------------------------------------------------------------------------
def test_field_of_view_in_radians_is_recognised_and_reported(tmp_path):
    lines = ["PARAM laser_front_laser_fov 3.14159 b21 0", "PARAM laser_front_laser_resolution 0.5 b21 0",
             flaser(1.0, [2.0] * 361, (0, 0, 0))]
    rec, caught = read(write(tmp_path, lines))
    np.testing.assert_allclose(np.degrees(rec.beam_angles[[0, 180, 360]]), [-90, 0, 90], atol=1e-3)
    assert len(caught) == 1 and "PARAM laser_front_laser_fov 3.14159 read as radians (180 deg)" in caught[0]
    # the same scan in CARMEN's own degrees: same angles, nothing to report
    lines[0] = "PARAM laser_front_laser_fov 180 b21 0"
    rec2, caught = read(write(tmp_path, lines, "deg.log"))
    np.testing.assert_allclose(rec2.beam_angles, rec.beam_angles, atol=1e-5)   # 3.14159 is not quite pi
    assert caught == []


def test_field_of_view_that_does_not_fit_the_beams_is_a_warning_not_a_rotation(tmp_path):
    lines = ["PARAM laser_front_laser_fov 180 b21 0", "PARAM laser_front_laser_resolution 0.25 b21 0",
             flaser(1.0, [2.0] * 361, (0, 0, 0))]
    rec, caught = read(write(tmp_path, lines))
    np.testing.assert_allclose(np.degrees(rec.beam_angles[[0, 180, 360]]), [-45, 0, 45], atol=1e-3)
    assert len(caught) == 1
    assert "laser_front_laser_fov 180 and laser_front_laser_resolution 0.25 do not fit 361 beams" in caught[0]


def test_robotlaser_fov_that_does_not_fit_its_beams_is_reported(tmp_path):
    line = ("ROBOTLASER1 0 -1.5 {fov} 0.75 8 0.01 0 5 1 2 3 4 5 0 0 0 0 0 0 0 0 0 0.5 0.3 1000 1.0 h 1.0")
    rec, caught = read(write(tmp_path, [line.format(fov=3.0)]))
    np.testing.assert_allclose(rec.beam_angles, [-1.5, -0.75, 0, 0.75, 1.5], atol=1e-7)
    assert caught == []
    rec, caught = read(write(tmp_path, [line.format(fov=6.0)], "bad.log"))
    np.testing.assert_allclose(rec.beam_angles, [-1.5, -0.75, 0, 0.75, 1.5], atol=1e-7)
    assert len(caught) == 1 and "ROBOTLASER1 at line 1: fov 6 rad does not fit 5 beams at angular_res 0.75" in caught[0]


def test_impossible_field_of_view_names_the_file_and_param(tmp_path):
    lines = ["PARAM laser_front_laser_fov 0 b21 0", flaser(1.0, [2.0] * 5, (0, 0, 0))]
    with pytest.raises(MagslamError, match=r"run\.log:1: PARAM laser_front_laser_fov: the laser field of view must "
                                           r"be > 0, got 0"):
        read_carmen(write(tmp_path, lines))


@pytest.mark.parametrize("field", [4, 9])   # a laser-pose x, a reading
def test_a_value_beyond_float32_is_an_error_at_its_line(tmp_path, field):
    bad = flaser(2.0, [2.0] * 5, (0.1, 0, 0)).split()
    bad[field] = "1e39"
    lines = [flaser(1.0, [2.0] * 5, (0, 0, 0)), " ".join(bad), flaser(3.0, [2.0] * 5, (0.2, 0, 0))]
    with pytest.raises(MagslamError, match=r"run\.log:2: FLASER .*(beyond float32|fit float32)"):
        read_carmen(write(tmp_path, lines))


def test_scan_geometry_units():
    # field of view alone: up to 2 pi is radians
    g = scan_geometry(181, 3.14159, None)
    assert g.fov_unit == "rad" and g.angles[0] == pytest.approx(-3.14159 / 2)
    assert scan_geometry(181, 180.0, None).fov_unit == "deg"
    # resolution alone: degrees; CARMEN's own layout where it has that resolution (180 beams: -90..89 deg)
    g = scan_geometry(180, None, 1.0)
    np.testing.assert_allclose(np.degrees(g.angles[[0, -1]]), [-90, 89], atol=1e-4)
    g = scan_geometry(5, None, 10.0)
    np.testing.assert_allclose(np.degrees(g.angles), [-20, -10, 0, 10, 20], atol=1e-4)
    # a resolution in radians (0.5 deg) with hundreds of beams
    g = scan_geometry(361, None, np.radians(0.5))
    assert g.res_unit == "rad" and g.angles[-1] == pytest.approx(np.pi / 2, abs=1e-5)
    with pytest.raises(MagslamError, match="the laser field of view must be > 0, got 0"):
        scan_geometry(5, 0.0, None)
    with pytest.raises(MagslamError, match="span 720.0 deg, over 360"):
        scan_geometry(721, None, 1.0)


# --- no-returns -------------------------------------------------------------------------------
def spiky_scans(rng, no_return=51.05, spikes=40, scans=6, beams=30):
    r = rng.uniform(0.5, 40.0, (scans, beams))
    flat = r.ravel()
    flat[rng.choice(flat.size, spikes, replace=False)] = no_return
    return np.round(r, 2)


def test_no_return_value_found_in_the_data(tmp_path):
    rng = np.random.default_rng(3)
    r = spiky_scans(rng)
    r[0, 0] = 51.1                    # a second value within the spike (51.05-51.10 m in fhw)
    lines = [flaser(1.0 + k, list(row), (0.1 * k, 0, 0)) for k, row in enumerate(r)]
    rec, caught = read(write(tmp_path, lines))
    assert rec.range_max == pytest.approx(51.05, abs=1e-5) and rec.no_return == pytest.approx(51.05, abs=1e-5)
    assert rec.no_return_mask().sum() == 40
    summary = summarize(rec)
    assert summary["no_return_source"].startswith("data: 40 readings (22.22 %) at 51.05..51.1 m and none in")
    assert caught == []


def test_no_return_spike_rules():
    rng = np.random.default_rng(4)
    spike = find_no_return(spiky_scans(rng, no_return=81.91))
    assert spike is not None and spike.threshold == pytest.approx(81.91, abs=1e-5)
    assert find_no_return(np.full((4, 5), 2.0)) is None               # one constant range is no spike
    few = spiky_scans(rng, spikes=5)
    assert find_no_return(few) is None                                # a far wall seen a few times
    near = spiky_scans(rng)
    near[0, :3] = 49.0                                                # real readings just below the maximum
    assert find_no_return(near) is None


def test_param_max_range_wins_and_the_no_return_value_is_the_spike_above_it(tmp_path):
    rng = np.random.default_rng(5)
    r = spiky_scans(rng, no_return=81.91)
    lines = ["PARAM robot_front_laser_max 50 b21 0"] + [flaser(1.0 + k, list(row), (0, 0, 0))
                                                        for k, row in enumerate(r)]
    rec, _ = read(write(tmp_path, lines))
    assert rec.range_max == 50.0 and rec.no_return == pytest.approx(81.91, abs=1e-5)
    assert summarize(rec)["no_return_source"] == "PARAM robot_front_laser_max"


def test_a_spike_below_the_param_maximum_is_the_no_return(tmp_path):
    rng = np.random.default_rng(6)
    r = spiky_scans(rng, no_return=51.05)
    lines = ["PARAM robot_front_laser_max 80 b21 0"] + [flaser(1.0 + k, list(row), (0, 0, 0)) for k, row in enumerate(r)]
    rec, caught = read(write(tmp_path, lines))
    assert rec.range_max == pytest.approx(51.05, abs=1e-5) and rec.no_return_mask().sum() == 40
    assert len(caught) == 1 and "PARAM robot_front_laser_max 80 m, but 40 readings pile up at 51.05..51.05 m" in caught[0]


def test_no_return_beams_only_clear_free_space(tmp_path):
    """A no-return found in the data must never become a wall: the engine maps it as free space only."""
    from magslam_warp.engine import FilterConfig, RunSpec, run_batch

    ranges = np.full((6, 21), 3.0)           # a wall 3 m ahead of (and around) the robot ...
    ranges[:, 8:13] = 51.05                  # ... but the beams straight ahead see nothing
    ranges[0, 0] = 40.0                      # a real far reading, so the spike stands apart
    lines = [flaser(1.0 + 0.5 * k, list(row), (0, 0, 0)) for k, row in enumerate(ranges)]
    rec, _ = read(write(tmp_path, lines))
    assert rec.range_max == pytest.approx(51.05, abs=1e-5)
    config = FilterConfig(particle_count=2, hijack_particle_count=2, max_range=8.0, graph=False)
    (result,) = run_batch(rec, config, [RunSpec(seed=0, mode="laser")], device="cpu", keep_maps=True)
    g = result.grid
    ys, xs = np.nonzero(result.occupancy > config.occupied_threshold)
    cx = g.origin_x + (xs + 0.5) * g.cell_size
    cy = g.origin_y + (ys + 0.5) * g.cell_size
    assert xs.size > 0 and np.all(np.hypot(cx, cy) < 3.2)         # the 3 m wall; nothing at 51 m
    assert not np.any(np.abs(np.arctan2(cy, cx)) < np.radians(12))  # nothing where the no-return beams point
    fy, fx = np.nonzero(result.occupancy < 0)
    fcx, fcy = g.origin_x + (fx + 0.5) * g.cell_size, g.origin_y + (fy + 0.5) * g.cell_size
    ahead = np.abs(np.arctan2(fcy, fcx)) < np.radians(5)
    dist = np.hypot(fcx, fcy)[ahead]
    # cleared straight ahead, but only up to free_clear_limit (GMapping's maxUrange), not out to 51 m
    assert dist.size > 0 and dist.max() > config.free_clear_limit - 0.3
    assert dist.max() <= config.free_clear_limit + 1.5 * g.cell_size


# --- raw vs corrected, laser offset --------------------------------------------------------------
def test_raw_log_with_a_front_laser_offset_is_raw_and_says_why(tmp_path):
    odoms = [(0.0, 0.0, 0.0), (0.2, 0.0, 0.5), (0.35, 0.1, 1.0)]
    lines = ["PARAM robot_frontlaser_offset -0.04 merci 0"]
    for k, (x, y, th) in enumerate(odoms):
        laser = (round(x - 0.04 * np.cos(th), 6), round(y - 0.04 * np.sin(th), 6), th)
        lines.append(flaser(1.0 + k, [2.0] * 5, laser, (x, y, th)))
    rec, caught = read(write(tmp_path, lines))
    assert rec.pose is None and caught == []
    s = summarize(rec)
    assert s["pose_source"] == ("raw odometry: the laser-line poses equal the odometry shifted by the -0.04 m laser "
                                "offset of PARAM robot_frontlaser_offset at all 3 scans")
    assert s["laser_offset_m"] == -0.04


def test_undeclared_constant_offset_is_found_and_reported(tmp_path):
    lines = []
    for k, th in enumerate([0.0, 0.3, 0.9]):
        x = 0.1 * k
        lines.append(flaser(1.0 + k, [2.0] * 5, (round(x + 0.2 * np.cos(th), 6), round(0.2 * np.sin(th), 6), th),
                            (x, 0, th)))
    rec, caught = read(write(tmp_path, lines))
    assert rec.pose is None and len(caught) == 1
    assert "shifted by a constant 0.2 m along the heading at all 3 scans, where no laser offset is declared" in caught[0]


def test_corrected_log_says_how_far_its_poses_are_from_odometry(tmp_path):
    lines = [flaser(1.0, [2.0] * 5, (0, 0, 0)), flaser(2.0, [2.0] * 5, (0.5, 0.2, 0.1), (0.4, 0, 0)),
             flaser(3.0, [2.0] * 5, (1.0, 0.5, 0.2), (0.8, 0, 0))]
    rec, _ = read(write(tmp_path, lines))
    assert rec.pose_kind == "reference"
    assert summarize(rec)["pose_source"].startswith("corrected: the laser-line poses differ from the odometry "
                                                    "(shifted by no laser offset) by up to 0.539 m / 11.5 deg at "
                                                    "2 of 3 scans")


# --- field counts, HIJACK, gzip ---------------------------------------------------------------
@pytest.mark.parametrize("line, message", [
    ("FLASER 3 1 2 3 4 5 0 0 0 0 0 0 1 h 1",
     r"run\.log:2: FLASER declares 3 readings but has 11 fields after them, expected 9 \(x y theta odom_x odom_y "
     r"odom_theta ipc_timestamp ipc_hostname logger_timestamp\)"),
    ("ODOM 0 0 0 0 0 0 1 h 1 extra", r"run\.log:2: ODOM has 4 fields after 'ODOM x y theta tv rv accel', expected "
                                     r"'ipc_timestamp ipc_hostname logger_timestamp' \(3\)"),
    ("ROBOTLASER1 0 -1 2 1 8 0.01 0 3 1 2 3 0 0 0 0 0 0 0 0 0 0 0 0 2 h 2 7 7",
     r"run\.log:2: ROBOTLASER1 has 5 fields after 'ROBOTLASER1 \.\.\. turn_axis'"),
])
def test_field_counts_are_checked(tmp_path, line, message):
    path = write(tmp_path, ["FLASER 3 1 2 3 0 0 0 0 0 0 1.0 h 1", line])
    with pytest.raises(MagslamError, match=message):
        read_carmen(path)


def test_a_flaser_count_too_small_no_longer_reads_odometry_as_time(tmp_path):
    # issue 16 item 6: 'FLASER 3' followed by 5 readings took odom_theta as the time stamp
    path = write(tmp_path, [flaser(1.0, [1, 2, 3, 4, 5], (0, 0, 0)).replace("FLASER 5", "FLASER 3")])
    with pytest.raises(MagslamError, match=r"FLASER declares 3 readings but has 11 fields after them"):
        read_carmen(path)


def test_trailing_and_repeated_hijack_marks_are_reported(tmp_path):
    r = [1.0] * 3
    lines = [flaser(1.0, r, (0, 0, 0)), "# HIJACK", "HIJACK", flaser(2.0, r, (0, 0, 0)), "# HIJACK"]
    rec, caught = read(write(tmp_path, lines))
    assert rec.hijack.tolist() == [False, True]
    assert any("HIJACK at line 5 follows the last laser scan: there is no scan for it to flag; ignored" in c
               for c in caught)
    assert any("1 HIJACK mark(s) repeat one before the same scan" in c for c in caught)


def test_gzipped_log_reads_and_a_lying_trailer_is_refused(tmp_path):
    text = "\n".join(straight([1.0, 1.5, 2.0])) + "\n"
    path = tmp_path / "run_raw.log.gz"
    path.write_bytes(gzip.compress(text.encode()))
    rec = load_recording(path)
    assert rec.step_count == 3 and rec.metadata["format"] == "carmen"
    plain = tmp_path / "noext"
    plain.write_bytes(gzip.compress(text.encode()))
    assert detect_format(plain) == "carmen"
    bomb = bytearray(gzip.compress(text.encode() * 50))
    bomb[-4:] = (100).to_bytes(4, "little")                 # declares 100 bytes, inflates to far more
    (tmp_path / "bomb.log.gz").write_bytes(bytes(bomb))
    with pytest.raises(MagslamError, match=r"bomb\.log\.gz: gzip stream inflates past the 100 bytes its trailer"):
        load_recording(tmp_path / "bomb.log.gz")
    (tmp_path / "cut.log.gz").write_bytes(gzip.compress(text.encode())[:-12])
    with pytest.raises(MagslamError, match=r"cut\.log\.gz: gzip stream"):
        load_recording(tmp_path / "cut.log.gz")


def test_dt_zero_with_motion_is_a_warning_in_every_format(tmp_path):
    # CARMEN: two scans on one stamp with the pose unchanged, but ODOM says the robot drives
    lines = [f"ODOM 0 0 0 0.4 0.1 0 0.9 {HOST}", flaser(1.0, [2.0] * 5, (0, 0, 0)),
             flaser(1.0, [2.0] * 5, (0, 0, 0)), f"ODOM 0 0 0 0.4 0.1 0 1.1 {HOST}", flaser(1.2, [2.0] * 5, (0, 0, 0))]
    rec, caught = read(write(tmp_path, lines))
    assert rec.control[1, 0] == 0 and rec.control[1, 1] != 0
    assert caught == [f"{tmp_path / 'run.log'}: 1 step(s) have dt = 0 but a nonzero speed or turn rate (first at "
                      "step 1): the motion model moves nothing over dt = 0, so their motion is lost"]
    # the paper's text log: a CTRMAG line with dt 0 and a speed
    text = tmp_path / "t.txt"
    text.write_text("Laser 3 1 2 3\nCTRMAG 0.1 0.5 0 90 10 20\nLaser 3 1 2 3\nCTRMAG 0 0.5 0 90 10 20\n")
    with pytest.warns(UserWarning, match=r"t\.txt: 1 step\(s\) have dt = 0 but a nonzero speed or turn rate "
                                         r"\(first at step 1\)"):
        load_recording(text)


def test_laser_offset_round_trips_through_carmen_and_is_named_where_dropped(tmp_path):
    import dataclasses

    from io_fixtures import describe_difference, make_recording
    from magslam_warp.io import dropped_fields, save_recording

    for kind in (None, "reference"):
        rec = dataclasses.replace(make_recording(dt_from_time=True, pose_kind=kind, mag="", compass=False),
                                  laser_offset=0.25)
        save_recording(rec, tmp_path / "off.log")
        back, caught = read(tmp_path / "off.log")
        assert rec.equals(back), describe_difference(rec, back)
        assert back.laser_offset == 0.25 and back.pose_kind == kind and caught == []
    assert "laser offset" in dropped_fields(rec, "text")
    assert "laser offset" not in dropped_fields(rec, "carmen") and "laser offset" not in dropped_fields(rec, "mcap")


def test_info_reports_what_was_repaired(tmp_path):
    from typer.testing import CliRunner

    from magslam_warp.cli.main import app

    lines = ["PARAM laser_front_laser_fov 3.14159 b21 0", "PARAM laser_front_laser_resolution 0.5 b21 0",
             "PARAM robot_frontlaser_offset -0.04 b21 0"]
    for line in csail_like():
        if line.startswith("FLASER"):
            x = float(line.split()[7])      # the laser-line pose's x (after 'FLASER 5' and 5 readings)
            line = flaser("1.13486e+09", [2.0] * 361, (round(x - 0.04, 6), 0, 0), (x, 0, 0))
        lines.append(line)
    path = write(tmp_path, lines)
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 0, result.output
    rows = dict((line[:15].strip(), line[15:].strip()) for line in result.output.splitlines() if line[:1] != " "
                and not line.startswith("magslam-warp"))
    assert rows["beams"] == "361 over [-90.00, 90.00] deg"
    assert rows["time"] == "a derived clock (the logged stamps are unusable)"
    assert rows["poses"].startswith("raw odometry: the laser-line poses equal the odometry shifted by the -0.04 m")
    assert rows["laser offset"].startswith("0.04 m behind the robot centre")
    assert rows["repaired"].startswith("laser time stamps have no usable resolution (1 distinct values for 8 scans)")
    assert "PARAM laser_front_laser_fov 3.14159 read as radians (180 deg)" in result.output
