"""Tests of the simulator: determinism, sensor geometry, motion truth, the magnetic field, the worlds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.recording import wrap_angle
from magslam_warp.sim import WORLDS, run_simulation, simulate, world_map
from magslam_warp.sim import sensors
from magslam_warp.sim.magnetic import MAGNETIC_NORTH_AZIMUTH, MagneticField, earth_field
from magslam_warp.sim.worlds import HALLWAY_HALF_WIDTH, HALLWAY_PERIOD

H = HALLWAY_HALF_WIDTH


@pytest.fixture(scope="module")
def elevator():
    return run_simulation("hallway-elevator", 7)


@pytest.fixture(scope="module")
def hallway():
    return run_simulation("hallway", 5)


@pytest.fixture(scope="module")
def loop():
    return run_simulation("office-loop", 2)


# --- determinism -------------------------------------------------------------------------------

def test_same_seed_same_recording(elevator):
    again = simulate("hallway-elevator", 7)
    assert again.equals(elevator.recording)
    assert again.metadata == elevator.recording.metadata


def test_different_seed_differs(elevator):
    other = simulate("hallway-elevator", 8)
    assert not np.array_equal(other.mag[:100], elevator.recording.mag[:100])
    n = min(other.step_count, elevator.recording.step_count)
    assert not np.array_equal(other.ranges[:n], elevator.recording.ranges[:n])


def test_noise_options_leave_world_and_path_unchanged():
    a = run_simulation("office-loop", 4)
    b = run_simulation("office-loop", 4, range_noise=0.0, mag_noise=0.0)
    np.testing.assert_array_equal(a.recording.pose, b.recording.pose)
    np.testing.assert_array_equal(a.field.dipole_moments, b.field.dipole_moments)
    # Without noise the magnetometer reads the field model exactly.
    np.testing.assert_allclose(b.recording.mag_planar, b.field.planar_at(b.recording.pose[:, :2]), rtol=1e-5)


def test_metadata_and_fields(elevator):
    rec = elevator.recording
    assert rec.pose_kind == "ground_truth"
    assert rec.metadata["source"] == "magslam-warp simulate"
    assert rec.metadata["world"] == "hallway-elevator" and rec.metadata["seed"] == "7"
    assert rec.metadata["mag_unit"] == "uT"
    assert rec.beam_count == 181
    np.testing.assert_allclose(np.degrees(rec.beam_angles[[0, 90, 180]]), [-90, 0, 90], atol=1e-5)
    assert rec.no_return == pytest.approx(81.87) and rec.range_max == 20.0
    np.testing.assert_allclose(np.diff(rec.time), rec.control[1:, 0], atol=1e-6)
    dt = rec.control[:, 0]
    assert 0.08 * 0.95 - 1e-6 <= dt.min() and dt.max() <= 0.08 * 1.05 + 1e-6 and dt.std() > 0.001


# --- laser geometry ------------------------------------------------------------------------------

def test_beams_hit_known_walls_and_furniture():
    """Robot at x = 12.7 m (plain walls on both sides), 0.3 m left of the centre line, facing +x."""
    w = run_simulation("hallway", 0).world
    pose = np.array([[10.0 + 2.7, 0.3, 0.0]])
    exact = sensors.cast_rays(pose, sensors.BEAM_ANGLES, w.segments, 20.0)[0]
    assert exact[180] == pytest.approx(H - 0.3, abs=1e-9)          # +90 deg: left wall
    assert exact[0] == pytest.approx(H + 0.3, abs=1e-9)            # -90 deg: right wall
    # +45 deg reaches x = 13.65 m, where a cabinet stands 0.5 m deep against the left wall.
    assert exact[135] == pytest.approx((H - 0.5 - 0.3) * np.sqrt(2), abs=1e-6)   # float32 beam angle
    # Forward: the far end wall (at 40 m) is beyond the practical range.
    assert np.isinf(exact[90])
    rng = np.random.default_rng(0)
    noisy = sensors.laser_scans(np.repeat(pose, 400, axis=0), w.segments, rng, max_range=20.0,
                                noise=0.01, dropout_rate=0.0, resolution=0.01)
    assert np.all(noisy[:, 90] == np.float32(sensors.NO_RETURN))
    # Mean within 4 standard errors (sd 0.01 m + 1 cm rounding), spread ~1 cm.
    assert abs(noisy[:, 180].mean() - (H - 0.3)) < 4 * 0.011 / np.sqrt(400)
    assert 0.008 < noisy[:, 180].std() < 0.013


def test_recorded_side_beams_match_corridor_width(hallway):
    """In the recording, where the walls are plain, the +-90 deg beams read the lane offsets."""
    rec = hallway.recording
    x, y, yaw = rec.pose[:, 0], rec.pose[:, 1], rec.pose[:, 2]
    phase = np.mod(x, HALLWAY_PERIOD)
    plain = (np.abs(phase - 2.7) < 0.1) & (np.abs(yaw) < 0.01) & (x < 35)
    assert plain.sum() > 20
    left, right = rec.ranges[plain, 180], rec.ranges[plain, 0]
    ok = (left < rec.range_max) & (right < rec.range_max)       # skip dropouts
    np.testing.assert_allclose(left[ok], H - y[plain][ok], atol=0.05)
    np.testing.assert_allclose(right[ok], H + y[plain][ok], atol=0.05)


def test_ray_cast_matches_brute_force_reference():
    """Random segments and poses: the vectorised caster equals a per-ray loop in plain Python."""
    rng = np.random.default_rng(1)
    seg = rng.uniform(-5, 5, (30, 4))
    poses = np.column_stack([rng.uniform(-3, 3, (40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    angles = np.linspace(-np.pi / 2, np.pi / 2, 19)
    got = sensors.cast_rays(poses, angles, seg, 6.0, chunk=7)
    for i, (px, py, th) in enumerate(poses):
        for j, a in enumerate(angles):
            best = np.inf
            d = np.array([np.cos(th + a), np.sin(th + a)])
            for x0, y0, x1, y1 in seg:
                m = np.array([[d[0], x0 - x1], [d[1], y0 - y1]])
                if abs(np.linalg.det(m)) < 1e-12:
                    continue
                t, u = np.linalg.solve(m, [x0 - px, y0 - py])
                if t > 0 and 0 <= u <= 1:
                    best = min(best, t)
            want = best if best <= 6.0 else np.inf
            assert got[i, j] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_dropout_rate():
    """In a closed 4 m box every beam hits; dropouts then occur at the configured rate."""
    box = np.array([[-2, -2, 2, -2], [2, -2, 2, 2], [2, 2, -2, 2], [-2, 2, -2, -2]], float)
    poses = np.zeros((2000, 3))
    scans = sensors.laser_scans(poses, box, np.random.default_rng(2), max_range=20.0, noise=0.01,
                                dropout_rate=0.005, resolution=0.01)
    frac = np.mean(scans == np.float32(sensors.NO_RETURN))
    sd = np.sqrt(0.005 * 0.995 / scans.size)
    assert abs(frac - 0.005) < 4 * sd


# --- motion truth --------------------------------------------------------------------------------

def test_dead_reckoning_of_true_controls_reproduces_ground_truth(elevator):
    rec = elevator.recording
    segments = rec.segments()
    assert len(segments) == 2
    for (a, b), start in zip(segments, elevator.segment_starts):
        part = dataclasses.replace(rec.slice(a, b), control=elevator.true_control[a:b])
        dr = part.dead_reckoning(start=start)
        np.testing.assert_allclose(dr[:, :2], rec.pose[a:b, :2], atol=1e-4)
        np.testing.assert_allclose(wrap_angle(dr[:, 2] - rec.pose[a:b, 2]), 0.0, atol=1e-5)
    np.testing.assert_array_equal(rec.control[:, 0], elevator.true_control[:, 0].astype(np.float32))


def test_logged_odometry_deviates_by_a_few_percent(elevator):
    rec, true = elevator.recording, elevator.true_control
    moving = true[:, 1] > 0.05
    rel = rec.control[moving, 1] / true[moving, 1] - 1.0
    assert 0.01 < np.sqrt(np.mean(rel ** 2)) < 0.08
    # The logged controls drift away from the truth when integrated over segment 1.
    a, b = rec.segments()[0]
    dr = rec.slice(a, b).dead_reckoning(start=elevator.segment_starts[0])
    assert np.hypot(*(dr[-1, :2] - rec.pose[b - 1, :2])) > 0.05


# --- magnetic field ------------------------------------------------------------------------------

def test_planar_magnitude_varies_tens_of_percent_over_a_few_metres(elevator):
    """Over 3 m windows of segment 1 the (max - min) / median of sqrt(Bx^2+By^2) is >= 15% typically."""
    rec = elevator.recording
    a, b = rec.segments()[0]
    x, planar = rec.pose[a:b, 0], rec.mag_planar[a:b]
    med = np.median(planar)
    spans = np.array([np.ptp(planar[(x >= x0) & (x < x0 + 3)]) / med for x0 in np.arange(2, 40, 1.0)])
    assert np.median(spans) >= 0.15
    assert np.mean(spans >= 0.08) >= 0.8
    assert 10.0 < med < 35.0                     # near the earth's 20 uT horizontal field


def test_planar_magnitude_is_rotation_invariant(elevator):
    xy = np.array([[12.3, 0.2]])
    yaws = np.linspace(-np.pi, np.pi, 13)[:-1]
    poses = np.column_stack([np.repeat(xy, len(yaws), axis=0), yaws])
    exact, _ = sensors.magnetometer(elevator.field, poses, np.random.default_rng(0), noise=0.0)
    planar = np.hypot(exact[:, 0], exact[:, 1])
    np.testing.assert_allclose(planar, planar[0], rtol=1e-12)
    np.testing.assert_allclose(exact[:, 2], exact[0, 2], rtol=1e-12)
    assert np.ptp(exact[:, 0]) > 1.5 * planar[0] and np.ptp(exact[:, 1]) > 1.5 * planar[0]
    noisy, _ = sensors.magnetometer(elevator.field, poses, np.random.default_rng(1), noise=0.3)
    # 0.3 uT per axis: the planar magnitude scatters by ~0.3 uT; 5 sigma bound.
    assert np.max(np.abs(np.hypot(noisy[:, 0], noisy[:, 1]) - planar[0])) < 1.5


def test_compass_convention_in_the_earth_field():
    clean = MagneticField(earth_field(), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    yaws = np.linspace(-3, 3, 7)
    poses = np.column_stack([np.zeros(7), np.zeros(7), yaws])
    mag, compass = sensors.magnetometer(clean, poses, np.random.default_rng(0), noise=0.0)
    np.testing.assert_allclose(wrap_angle(compass - (MAGNETIC_NORTH_AZIMUTH - yaws)), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.hypot(mag[:, 0], mag[:, 1]), 20.0)
    np.testing.assert_allclose(mag[:, 2], -45.0)


def test_compass_is_distorted_by_anomalies(elevator):
    rec = elevator.recording
    err = wrap_angle(rec.compass.astype(np.float64) - (MAGNETIC_NORTH_AZIMUTH - rec.pose[:, 2]))
    assert np.degrees(np.max(np.abs(err))) > 5.0
    np.testing.assert_allclose(rec.compass, np.arctan2(rec.mag[:, 1], rec.mag[:, 0]), atol=1e-6)


def test_field_repeats_over_time_two_passes_agree(elevator):
    """Segment 2 re-drives segment 1's centre line: same places read the same within noise."""
    rec = elevator.recording
    (a1, b1), (a2, b2) = rec.segments()
    p1, p2 = rec.pose[a1:b1], rec.pose[a2:b2]
    turn_x = 0.5 * (elevator.world.lobby[0] + elevator.world.lobby[2])
    on_line = np.flatnonzero((np.abs(p2[:, 1]) < 0.01) & (p2[:, 0] < turn_x - 2.0))
    assert len(on_line) > 200
    nearest = np.searchsorted(p1[:, 0], p2[on_line, 0])
    assert np.all(np.abs(p1[nearest, 0] - p2[on_line, 0]) < 0.03)
    diff = rec.mag_planar[a2 + on_line] - rec.mag_planar[a1 + nearest]
    # Two readings with 0.3 uT per-axis noise: sd of the difference ~0.42 uT (+ <3 cm offset).
    assert np.sqrt(np.mean(diff ** 2)) < 0.7
    shuffled = rec.mag_planar[a2 + on_line] - rec.mag_planar[a1 + np.random.default_rng(0).permutation(nearest)]
    assert np.sqrt(np.mean(shuffled ** 2)) > 4 * np.sqrt(np.mean(diff ** 2))


def test_laser_repeats_with_the_period_but_magnetism_does_not(hallway):
    """Pairs of outbound poses one period (5 m) apart: scans agree to ~1%, magnetism differs by >5%.

    Quantified: mean relative range difference over the beams valid in both scans, versus the
    relative planar-magnitude difference, over pairs between x = 3 and 30 m.
    """
    rec = hallway.recording
    out = np.flatnonzero(np.abs(rec.pose[:, 2]) < 0.01)
    xo = rec.pose[out, 0]
    laser, mag, half = [], [], []
    for i in out[(xo > 3) & (xo < 25)][::25]:
        j = out[np.argmin(np.abs(xo - (rec.pose[i, 0] + HALLWAY_PERIOD)))]
        k = out[np.argmin(np.abs(xo - (rec.pose[i, 0] + HALLWAY_PERIOD / 2)))]
        for other, bucket in ((j, laser), (k, half)):
            ok = (rec.ranges[i] < rec.range_max) & (rec.ranges[other] < rec.range_max)
            bucket.append(np.mean(np.abs(rec.ranges[i, ok] - rec.ranges[other, ok]) / rec.ranges[i, ok]))
        mag.append(abs(rec.mag_planar[i] - rec.mag_planar[j]) / rec.mag_planar[i])
    laser, mag, half = np.mean(laser), np.mean(mag), np.mean(half)
    assert laser < 0.03            # one period apart the scans differ only by noise and rounding
    assert half > 0.2              # ...while half a period apart they differ a lot
    assert mag > 0.05 and mag > 3 * laser


# --- worlds --------------------------------------------------------------------------------------

def test_hallway_elevator_structure(elevator):
    rec, world = elevator.recording, elevator.world
    assert list(rec.hijack_steps) == [rec.segments()[1][0]]
    (a1, b1), (a2, b2) = rec.segments()
    s1, s2 = rec.pose[a1:b1], rec.pose[a2:b2]
    assert np.ptp(s1[:, 0]) > 40 and np.all(np.abs(s1[:, 1]) < 0.05)       # left to right
    assert s1[-1, 0] > s1[0, 0]
    start = s2[0]
    assert abs(start[1]) < H and s1[:, 0].min() < start[0] < s1[:, 0].max()
    in_hall = s2[np.abs(s2[:, 1]) < H - 0.3]
    overlap = min(in_hall[:, 0].max(), s1[:, 0].max()) - max(in_hall[:, 0].min(), s1[:, 0].min())
    assert overlap >= 10.0
    x0, y0, x1, y1 = world.lobby
    assert x0 < s2[-1, 0] < x1 and y0 + 2.5 < s2[-1, 1] < y1
    # The hijack moved the robot by metres: the jump is not in the controls.
    assert np.hypot(*(s2[0, :2] - s1[-1, :2])) > 10


def test_hallway_elevator_start_is_from_seed_or_option():
    starts = {round(float(run_simulation("hallway-elevator", s).segment_starts[1, 0]), 3) for s in range(4)}
    assert len(starts) == 4 and all(8.0 <= x <= 14.0 for x in starts)
    sim = run_simulation("hallway-elevator", 0, start_x=5.0)
    assert sim.segment_starts[1, 0] == pytest.approx(5.0)


def test_office_loop_returns_to_start(loop):
    p = loop.recording.pose
    assert not loop.recording.hijack.any()
    assert np.hypot(*(p[-1, :2] - p[0, :2])) < 1.5
    assert abs(wrap_angle(p[-1, 2] - p[0, 2])) < 0.1
    assert np.ptp(p[:, 0]) > 17 and np.ptp(p[:, 1]) > 9
    assert loop.recording.path_length() > 50
    yaw_total = np.sum(wrap_angle(np.diff(p[:, 2].astype(np.float64))))
    assert yaw_total == pytest.approx(2 * np.pi, abs=0.2)          # one full turn, counter-clockwise


def test_hallway_drives_there_and_back(hallway):
    rec = hallway.recording
    p = rec.pose
    assert not rec.hijack.any() and np.ptp(p[:, 0]) > 36
    assert abs(p[-1, 0] - p[0, 0]) < 0.5 and abs(wrap_angle(p[-1, 2] - np.pi)) < 0.05
    one_way = run_simulation("hallway", 5, return_trip=False, length=20).recording
    assert np.ptp(one_way.pose[:, 0]) == pytest.approx(17.5, abs=0.1) and one_way.step_count < rec.step_count / 3


def test_a_bare_hallway_has_only_its_four_walls_and_side_beams_read_the_width():
    """``furniture=False``: two walls along x and the two end walls, nothing else; the same path as
    with furniture, and every side beam (+-90 deg) reads the distance to its wall."""
    sim = run_simulation("hallway", 2, return_trip=False, length=30, furniture=False)
    seg = sim.world.segments
    assert len(seg) == 4 and sim.world.boxes.size == 0 and sim.world.period is None
    assert np.all((seg[:, 0] == seg[:, 2]) | (seg[:, 1] == seg[:, 3]))
    furnished = run_simulation("hallway", 2, return_trip=False, length=30).recording
    np.testing.assert_array_equal(sim.recording.pose, furnished.pose)
    rec = sim.recording
    left, right = rec.ranges[:, -1].astype(float), rec.ranges[:, 0].astype(float)
    y = rec.pose[:, 1]
    ok = np.isfinite(left) & np.isfinite(right) & (left < 3) & (right < 3)
    assert ok.mean() > 0.95
    assert np.median(np.abs(left[ok] - (HALLWAY_HALF_WIDTH - y[ok]))) < 0.05
    assert np.median(np.abs(right[ok] - (HALLWAY_HALF_WIDTH + y[ok]))) < 0.05
    with pytest.raises(MagslamError, match="furniture"):
        simulate("office-loop", 0, furniture=False)


def test_world_map_marks_walls_and_furniture():
    occ, (ox, oy) = world_map("hallway", 0, 0.05)
    world = run_simulation("hallway", 0, return_trip=False, length=40).world
    assert occ.dtype == bool and occ.shape == (int(np.ceil((world.bounds[3] - world.bounds[1] + 2) / 0.05)),
                                                  int(np.ceil((world.bounds[2] - world.bounds[0] + 2) / 0.05)))

    def cell(x, y):
        return occ[int((y - oy) / 0.05), int((x - ox) / 0.05)]

    def wall_at(x, y):  # a wall on a cell boundary may land in either neighbour
        return cell(x, y - 0.025) or cell(x, y + 0.025)

    assert wall_at(12.7, H) and wall_at(12.7, -H)               # plain walls
    assert wall_at(11.7, H + 0.3)                               # back of a door recess
    assert not cell(12.7, 0.0) and not cell(12.7, 1.0)          # corridor is free
    assert cell(11.65, -H + 0.27)                               # inside a bench (solid)
    assert not cell(11.7, H + 0.15)                             # inside a door recess: free


def test_laser_endpoints_lie_on_the_ground_truth_map(loop):
    rec = loop.recording
    occ, (ox, oy) = world_map("office-loop", 2, 0.05)
    hits = rec.ranges[::10] < rec.range_max
    pose = rec.pose[::10].astype(np.float64)
    ang = pose[:, 2:3] + rec.beam_angles[None, :]
    r = rec.ranges[::10].astype(np.float64)
    x = (pose[:, 0:1] + r * np.cos(ang))[hits]
    y = (pose[:, 1:2] + r * np.sin(ang))[hits]
    ix, iy = ((x - ox) / 0.05).astype(int), ((y - oy) / 0.05).astype(int)
    near = np.zeros_like(ix, bool)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            near |= occ[np.clip(iy + dy, 0, occ.shape[0] - 1), np.clip(ix + dx, 0, occ.shape[1] - 1)]
    assert near.mean() > 0.97


# --- errors --------------------------------------------------------------------------------------

def test_worlds_listing():
    assert set(WORLDS) == {"hallway", "hallway-elevator", "office-loop"}
    assert all(isinstance(v, str) and v for v in WORLDS.values())


@pytest.mark.parametrize("call, message", [
    (lambda: simulate("mall", 0), "unknown world 'mall'"),
    (lambda: simulate("hallway", -1), "seed must be an integer >= 0"),
    (lambda: simulate("hallway", 0, sped=0.3), "unknown option(s) sped"),
    (lambda: simulate("hallway", 0, speed=0.0), "speed must be a positive number"),
    (lambda: simulate("hallway", 0, mag_noise=-1.0), "mag_noise must be a number >= 0"),
    (lambda: simulate("hallway", 0, length=5.0), "length must be >= 12 m"),
    (lambda: simulate("office-loop", 0, start_x=3.0), "start_x"),
    (lambda: simulate("hallway-elevator", 0, start_x=40.0), "start_x must be in"),
    (lambda: world_map("hallway", 0, 0.0), "cell_size must be > 0"),
])
def test_bad_requests_raise_one_line_errors(call, message):
    with pytest.raises(MagslamError) as info:
        call()
    assert message in str(info.value) and "\n" not in str(info.value)
