"""Foxglove MCAP outputs: read back with the mcap reader and the mcap_ros2 decoder."""

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from magslam_warp.errors import MagslamError
from magslam_warp.engine import FilterConfig
from magslam_warp.ros2 import cdr
from magslam_warp.writers.foxglove import write_raw_mcap, write_viz_mcap
from magslam_warp.writers.replay import MagneticReplay, OccupancyReplay
from magslam_warp.ros2.msgdefs import full_definition
from magslam_warp.recording import Recording


@dataclass(frozen=True)
class Grid:
    origin_x: float
    origin_y: float
    cell_size: float
    width: int
    height: int


@dataclass(frozen=True)
class Spec:
    mode: str
    label: str = ""
    hijack: np.ndarray | None = None


@dataclass
class FakeResult:
    """The RunResult fields the writer reads (CONTRACTS.md), built by hand."""
    spec: Spec
    steps: np.ndarray
    trajectory: np.ndarray
    relocalizing: np.ndarray
    snapshots: dict
    grid: Grid
    mag_grid: Grid
    mag_map: np.ndarray | None = None
    occupancy: np.ndarray | None = None
    ess: np.ndarray = field(default_factory=lambda: np.zeros(0))


def make_recording(steps=12, beams=9, hijack_at=6, poses=True):
    rng = np.random.default_rng(0)
    ctrl = np.tile([0.1, 1.0, 0.0], (steps, 1)).astype(np.float32)
    ranges = rng.uniform(0.5, 3.0, (steps, beams)).astype(np.float32)
    ranges[0, 0] = np.nan
    ranges[1, 1] = 10.0  # no-return
    hijack = np.zeros(steps, bool)
    hijack[hijack_at] = True
    pose = None
    if poses:
        pose = np.zeros((steps, 3), np.float32)
        pose[:, 0] = 5.0 + 0.1 * np.arange(steps)
        pose[:, 1] = 2.0
        pose[:, 2] = 0.0
    mag = np.column_stack([rng.normal(20, 3, steps), rng.normal(-5, 3, steps), np.full(steps, np.nan)])
    return Recording(time=np.arange(steps) * 0.1 + 100.0, ranges=ranges,
                     beam_angles=np.linspace(-math.pi / 2, math.pi / 2, beams), range_min=0.1,
                     range_max=10.0, no_return=10.0, control=ctrl, mag=mag, hijack=hijack,
                     pose=pose, pose_kind="ground_truth" if poses else None, metadata={"mag_unit": "uT"})


def make_result(rec, mode="laser", hijack_at=6, particles=50):
    n = rec.step_count
    traj = np.column_stack([0.1 * np.arange(n) + 0.1, np.zeros(n), np.zeros(n)])
    reloc = np.zeros(n, bool)
    reloc[hijack_at:hijack_at + 3] = True
    rng = np.random.default_rng(1)
    snaps = {hijack_at: {0: rng.uniform(-1, 1, (particles, 3)), 1: rng.uniform(-1, 1, (particles - 1, 3)),
                          3: rng.uniform(-1, 1, (particles // 2, 3))}}
    return FakeResult(Spec(mode), np.arange(n), traj, reloc, snaps, Grid(-4.0, -4.0, 0.1, 80, 70),
                      Grid(-4.0, -4.0, 0.5, 16, 14))


def read_all(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs = [(ch.topic, sc.name, m.log_time, dec) for sc, ch, m, dec in reader.iter_decoded_messages()]
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
    return summary, msgs, meta


def test_viz_channels_counts_and_samples(tmp_path):
    rec = make_recording()
    runs = [make_result(rec, "laser"), make_result(rec, "laser+mag")]
    seen = []
    out = write_viz_mcap(tmp_path / "v.mcap", rec, runs, progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (12, 12)
    summary, msgs, meta = read_all(tmp_path / "v.mcap")
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    want = {"/tf": "tf2_msgs/msg/TFMessage", "/reference/path": "nav_msgs/msg/Path"}
    for ns in ("laser", "laser_mag"):
        want |= {f"/{ns}/map": "nav_msgs/msg/OccupancyGrid", f"/{ns}/mag_map": "nav_msgs/msg/OccupancyGrid",
                 f"/{ns}/particles": "geometry_msgs/msg/PoseArray", f"/{ns}/path": "nav_msgs/msg/Path",
                 f"/{ns}/scan": "sensor_msgs/msg/LaserScan"}
    assert types == want
    counts = {t: 0 for t in want}
    for topic, *_ in msgs:
        counts[topic] += 1
    assert counts == {t: 12 for t in want}          # one message per step per channel
    assert out.messages == counts
    for sc in summary.schemas.values():
        assert sc.encoding == "ros2msg" and b"MSG: std_msgs/Header" in sc.data
    by_topic = {}
    for topic, _, t, dec in msgs:
        by_topic.setdefault(topic, []).append((t, dec))
    # time stamps are the scan times
    assert [t for t, _ in by_topic["/laser/scan"]] == [int(round((100.0 + 0.1 * i) * 1e9)) for i in range(12)]
    scan = by_topic["/laser/scan"][3][1]
    assert scan.header.frame_id == "laser/base_link"
    np.testing.assert_array_equal(np.float32(scan.ranges), rec.ranges[3])
    assert scan.angle_min == pytest.approx(-math.pi / 2) and scan.angle_increment == pytest.approx(math.pi / 8)
    # particles: full cloud at the snapshot iterations after the hijack, else the estimate
    sizes = [len(d.poses) for _, d in by_topic["/laser/particles"]]
    assert sizes == [1] * 6 + [49, 1, 25] + [1] * 3
    p = by_topic["/laser/particles"][0][1].poses[0]
    assert (p.position.x, p.orientation.w) == (pytest.approx(0.1), pytest.approx(1.0))
    # the path grows one pose per step
    assert [len(d.poses) for _, d in by_topic["/laser/path"]] == list(range(1, 13))
    # maps: same grid as the run, growing knowledge, frozen while relocalizing
    grids = [d for _, d in by_topic["/laser/map"]]
    g = grids[-1]
    assert (g.info.width, g.info.height) == (80, 70) and g.info.resolution == pytest.approx(0.1)
    assert (g.info.origin.position.x, g.info.origin.position.y) == (-4.0, -4.0)
    known = [int(np.sum(np.array(d.data) != -1)) for d in grids]
    assert all(b >= a for a, b in zip(known, known[1:])) and known[0] > 0
    assert [np.array_equal(grids[i].data, grids[i + 1].data) for i in (4, 5, 6, 7, 8)] == [False, True, True, True, False]
    mags = [np.array(d.data) for _, d in by_topic["/laser/mag_map"]]
    assert set(np.unique(mags[-1])) <= set(range(-1, 101)) and np.sum(mags[-1] >= 0) >= 2
    assert float(meta["magslam"]["laser.mag_map_lo"]) < float(meta["magslam"]["laser.mag_map_hi"])
    # tf: map -> ns/odom -> ns/base_link for each run, and map -> ground_truth
    tf = by_topic["/tf"][4][1]
    pairs = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
    assert pairs == [("map", "laser/odom"), ("laser/odom", "laser/base_link"),
                     ("map", "laser_mag/odom"), ("laser_mag/odom", "laser_mag/base_link"), ("map", "ground_truth")]
    # the reference is aligned into the map frame: truth x = 5 + 0.1 i, estimate 0.1 i + 0.1
    truth = tf.transforms[-1].transform.translation
    assert truth.x == pytest.approx(0.5, abs=1e-5) and truth.y == pytest.approx(0.0, abs=1e-5)
    # map -> odom composed with odom -> base_link gives the estimate
    after = by_topic["/tf"][8][1].transforms
    assert after[0].transform.translation.x + after[1].transform.translation.x == pytest.approx(0.9)


def test_map_every_and_single_result(tmp_path):
    rec = make_recording(poses=False)
    out = write_viz_mcap(tmp_path / "v.mcap", rec, make_result(rec), map_every=5)
    assert out.messages["/laser/map"] == 4     # entries 0, 5, 10 and the last (11)
    assert out.messages["/laser/scan"] == 12
    assert "/reference/path" not in out.messages
    with pytest.raises(MagslamError, match="map_every"):
        write_viz_mcap(tmp_path / "w.mcap", rec, make_result(rec), map_every=0)
    assert not (tmp_path / "w.mcap").exists()


def test_raw_mcap(tmp_path):
    rec = make_recording()
    out = write_raw_mcap(tmp_path / "r.mcap", rec)
    summary, msgs, meta = read_all(tmp_path / "r.mcap")
    counts = {}
    for topic, *_ in msgs:
        counts[topic] = counts.get(topic, 0) + 1
    assert counts == {"/scan": 12, "/odom": 12, "/magnetic_field": 12, "/ground_truth/path": 12, "/tf": 12}
    assert out.messages == counts
    mag = [d for t, _, _, d in msgs if t == "/magnetic_field"][2]
    assert mag.magnetic_field.x == pytest.approx(float(rec.mag[2, 0]) * 1e-6)   # uT -> tesla
    assert math.isnan(mag.magnetic_field.z)
    odom = [d for t, _, _, d in msgs if t == "/odom"]
    assert odom[2].pose.pose.position.x == pytest.approx(0.3) and odom[2].twist.twist.linear.x == pytest.approx(1.0)
    assert odom[6].pose.pose.position.x == pytest.approx(0.1)   # odometry restarts at the hijack
    tf = [d for t, _, _, d in msgs if t == "/tf"]
    # world -> odom anchors each segment at its first true pose
    anchor = [t for t in tf[7].transforms if t.child_frame_id == "odom"][0].transform.translation
    assert anchor.x == pytest.approx(5.6 - 0.1, abs=1e-5)
    assert meta["magslam"]["magnetic_field"] == "tesla" and meta["magslam"]["hijack_steps"] == "6"


def _hdr(ns, frame):
    return {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame}


def _pose(x, y, yaw):
    return {"position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _encode(name, msg):
    return serialize_dynamic(name, full_definition(name))[name](msg)


@pytest.mark.parametrize("frame", ["map", "ma", "long_frame_name"])
def test_cdr_matches_mcap_ros2_encoder(frame):
    ns = 1_500_000_123
    poses = np.array([[1.0, 2.0, 0.3], [4.0, 5.0, -1.0]])
    d = np.array([[-1, 0, 100], [5, -1, 0]], np.int8)
    assert cdr.occupancy_grid(ns, frame, 0.05, 3, 2, (1.0, -2.0), d) == _encode("nav_msgs/msg/OccupancyGrid", {
        "header": _hdr(ns, frame), "info": {"map_load_time": _hdr(ns, "")["stamp"], "resolution": 0.05,
                                            "width": 3, "height": 2, "origin": _pose(1.0, -2.0, 0.0)},
        "data": d.ravel().tolist()})
    assert cdr.pose_array(ns, frame, poses) == _encode("geometry_msgs/msg/PoseArray", {
        "header": _hdr(ns, frame), "poses": [_pose(*p) for p in poses]})
    path = cdr.PathEncoder(frame)
    for k in range(5):
        path.append(ns + k, poses[k % 2] + k)
    expect = _encode("nav_msgs/msg/Path", {"header": _hdr(ns, frame), "poses": [
        {"header": _hdr(ns + k, frame), "pose": _pose(*(poses[k % 2] + k))} for k in range(5)]})
    assert path.encode(ns) == expect and path.encode(ns) == expect   # cached elements reused
    r = np.array([1.0, np.nan, 3.5], np.float32)
    assert cdr.laser_scan(ns, frame, -1.0, 1.0, 1.0, 0.1, 0.0, 8.0, r) == _encode("sensor_msgs/msg/LaserScan", {
        "header": _hdr(ns, frame), "angle_min": -1.0, "angle_max": 1.0, "angle_increment": 1.0,
        "time_increment": 0.0, "scan_time": 0.1, "range_min": 0.0, "range_max": 8.0,
        "ranges": r.tolist(), "intensities": []})
    assert cdr.tf_message([(ns, frame, "odom", (1, 2, 0.5))]) == _encode("tf2_msgs/msg/TFMessage", {"transforms": [
        {"header": _hdr(ns, frame), "child_frame_id": "odom",
         "transform": {"translation": {"x": 1.0, "y": 2.0, "z": 0.0}, "rotation": _pose(0, 0, 0.5)["orientation"]}}]})
    assert cdr.odometry(ns, frame, "base_link", (1, 2, 0.3), 0.5, 0.1) == _encode("nav_msgs/msg/Odometry", {
        "header": _hdr(ns, frame), "child_frame_id": "base_link",
        "pose": {"pose": _pose(1, 2, 0.3), "covariance": [0.0] * 36},
        "twist": {"twist": {"linear": {"x": 0.5, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.1}},
                  "covariance": [0.0] * 36}})
    assert cdr.magnetic_field(ns, frame, (1e-5, 2e-5, 0.0)) == _encode("sensor_msgs/msg/MagneticField", {
        "header": _hdr(ns, frame), "magnetic_field": {"x": 1e-5, "y": 2e-5, "z": 0.0},
        "magnetic_field_covariance": [0.0] * 9})


def test_full_definition_has_every_dependency():
    text = full_definition("nav_msgs/msg/Odometry")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance",
                "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
                "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist", "geometry_msgs/Vector3"):
        assert text.count(f"MSG: {dep}\n") == 1
    assert text.count("=" * 80) == 9


def test_occupancy_replay_matches_hand_computed_cells():
    grid = Grid(0.0, 0.0, 1.0, 10, 5)
    rep = OccupancyReplay(grid, np.array([0.0, math.pi / 2]), 0.1, 20.0)
    # beam 0 along +x from (0.5, 0.5) hits at x = 4.5 (cell col 4); beam 1 (+y) is a no-return
    rep.insert((0.5, 0.5, 0.0), np.array([4.0, 20.0]))
    row0 = rep.logodds[0]
    np.testing.assert_allclose(row0[:4], -0.4)
    assert row0[4] == pytest.approx(0.85) and np.all(row0[5:] == 0)
    # the no-return beam clears up to free_clear_limit (4 m): rows 1..4 of column 0 (all inside)
    np.testing.assert_allclose(rep.logodds[1:, 0], -0.4)
    for _ in range(20):
        rep.insert((0.5, 0.5, 0.0), np.array([4.0, np.nan]))
    # clamped at the engine's limits (one map-update semantics: FilterConfig's)
    cfg = FilterConfig()
    assert rep.logodds[0, 4] == pytest.approx(cfg.log_odds_max) and rep.logodds[0, 0] == pytest.approx(cfg.log_odds_min)


def test_magnetic_replay_mean():
    rep = MagneticReplay(Grid(0.0, 0.0, 1.0, 3, 2))
    for pose, value in [((0.2, 0.2), 10.0), ((0.8, 0.9), 20.0), ((2.5, 1.5), 7.0), ((9, 9), 1.0), ((1.5, 0.5), np.nan)]:
        rep.insert(pose, value)
    m = rep.mean
    assert m[0, 0] == 15.0 and m[1, 2] == 7.0 and np.isnan(m[0, 1]) and np.isnan(m[1, 0])


def test_percent_is_kept_in_step_with_logodds():
    rng = np.random.default_rng(4)
    grid = Grid(-5.0, -5.0, 0.1, 100, 100)
    rep = OccupancyReplay(grid, np.linspace(-1.5, 1.5, 31), 0.1, 8.0)
    for k in range(15):
        rep.insert((rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)), rng.uniform(0.2, 9.0, 31))
        if k % 4 == 0:
            rep.percent()
    l = rep.logodds.astype(np.float64)
    expect = np.rint(100.0 / (1.0 + np.exp(-l))).astype(np.int8)
    expect[l == 0] = -1
    np.testing.assert_array_equal(rep.percent(), expect)
    assert np.sum(expect >= 0) > 500


def test_particle_clouds_every_step(tmp_path):
    rec = make_recording()
    run = make_result(rec)
    rng = np.random.default_rng(5)
    clouds = [rng.normal(0, 1, (n, 3)).astype(np.float32) for n in [5] * 6 + [40, 40, 40] + [5] * 3]
    write_viz_mcap(tmp_path / "v.mcap", rec, run, clouds=clouds)
    _, msgs, _ = read_all(tmp_path / "v.mcap")
    arrays = [d for topic, _, _, d in msgs if topic == "/laser/particles"]
    assert [len(d.poses) for d in arrays] == [len(c) for c in clouds]
    got = np.array([[p.position.x, p.position.y, 2 * math.atan2(p.orientation.z, p.orientation.w)]
                    for p in arrays[7].poses])
    np.testing.assert_allclose(got, clouds[7], atol=1e-6)
    with pytest.raises(MagslamError, match="11 particle clouds for 12"):
        write_viz_mcap(tmp_path / "w.mcap", rec, run, clouds=clouds[:-1])
    with pytest.raises(MagslamError, match="2 particle tracks for 1 runs"):
        write_viz_mcap(tmp_path / "w.mcap", rec, [run], clouds=[clouds, clouds])
    assert not (tmp_path / "w.mcap").exists()
