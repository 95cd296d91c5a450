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
    out = write_viz_mcap(tmp_path / "v.mcap", rec, runs, map_every=1, progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (12, 12)
    summary, msgs, meta = read_all(tmp_path / "v.mcap")
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    want = {"/tf": "tf2_msgs/msg/TFMessage", "/reference/pose": "geometry_msgs/msg/PoseStamped",
            "/reference/path/segment_1": "nav_msgs/msg/Path", "/reference/path/segment_2": "nav_msgs/msg/Path"}
    for ns in ("laser", "laser_mag"):
        want |= {f"/{ns}/map": "nav_msgs/msg/OccupancyGrid", f"/{ns}/mag_map": "nav_msgs/msg/OccupancyGrid",
                 f"/{ns}/mag_grid": "foxglove_msgs/msg/Grid",
                 f"/{ns}/particles": "geometry_msgs/msg/PoseArray", f"/{ns}/pose": "geometry_msgs/msg/PoseStamped",
                 f"/{ns}/odometry": "nav_msgs/msg/Odometry", f"/{ns}/path/segment_1": "nav_msgs/msg/Path",
                 f"/{ns}/path/segment_2": "nav_msgs/msg/Path", f"/{ns}/scan": "sensor_msgs/msg/LaserScan"}
    assert types == want
    counts = {t: 0 for t in want}
    for topic, *_ in msgs:
        counts[topic] += 1
    # one message per step per channel; each path segment (hijack at step 6) only over its steps
    assert counts == {t: 6 if "/segment_" in t else 12 for t in want}
    assert out.messages == counts
    for sc in summary.schemas.values():
        assert sc.encoding == "ros2msg"
        assert b"MSG: std_msgs/Header" in sc.data or b"MSG: builtin_interfaces/Time" in sc.data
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
    # each path segment grows one pose per step and restarts after the hijack
    assert [len(d.poses) for _, d in by_topic["/laser/path/segment_1"]] == list(range(1, 7))
    assert [len(d.poses) for _, d in by_topic["/laser/path/segment_2"]] == list(range(1, 7))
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
    assert out.messages["/laser/map"] == out.messages["/laser/mag_grid"] == 4   # entries 0, 5, 10, the last (11)
    assert out.messages["/laser/scan"] == out.messages["/laser/pose"] == 12
    # paths: at entries 0, 5 (also the end of segment 1) and 10, 11 (the end of segment 2)
    assert out.messages["/laser/path/segment_1"] == 2 and out.messages["/laser/path/segment_2"] == 2
    assert not any(t.startswith("/reference/") for t in out.messages)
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
    # the truth path restarts at the hijack (step 6) and is written at steps 0 and 10 (about 1 s) and at
    # the end of each segment (5, 11)
    assert counts == {"/scan": 12, "/odom": 12, "/magnetic_field": 12, "/ground_truth/pose": 12, "/tf": 12,
                      "/ground_truth/path/segment_1": 2, "/ground_truth/path/segment_2": 2}
    truth = [d for t, _, _, d in msgs if t.startswith("/ground_truth/path/")]
    assert [len(d.poses) for d in truth] == [1, 6, 5, 6]
    assert truth[3].poses[0].pose.position.x == pytest.approx(5.6, abs=1e-5)    # segment 2 starts at step 6
    pose = [d for t, _, _, d in msgs if t == "/ground_truth/pose"][3]
    assert (pose.header.frame_id, pose.pose.position.x) == ("world", pytest.approx(5.3, abs=1e-5))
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
    cells = np.zeros((2, 3), [("m", "<f4"), ("a", "u1")])
    cells["m"], cells["a"] = [[1.5, np.nan, -2.0], [0.0, 4.0, 8.0]], [[255, 0, 1], [2, 3, 4]]
    fields = [("m", 0, cdr.NUMERIC_FLOAT32), ("a", 4, cdr.NUMERIC_UINT8)]
    assert cdr.foxglove_grid(ns, frame, (1.0, -2.0), 0.25, cells, fields) == _encode("foxglove_msgs/msg/Grid", {
        "timestamp": _hdr(ns, "")["stamp"], "frame_id": frame, "pose": _pose(1.0, -2.0, 0.0), "column_count": 3,
        "cell_size": {"x": 0.25, "y": 0.25}, "row_stride": 15, "cell_stride": 5,
        "fields": [{"name": "m", "offset": 0, "type": 7}, {"name": "a", "offset": 4, "type": 1}],
        "data": cells.tobytes()})
    assert cdr.pose_stamped(ns, frame, (1, 2, 0.3)) == _encode("geometry_msgs/msg/PoseStamped", {
        "header": _hdr(ns, frame), "pose": _pose(1, 2, 0.3)})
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


def _yaw(q):
    return 2 * math.atan2(q.z, q.w)


def test_estimate_as_pose_and_odometry_topics_for_evo(tmp_path):
    """evo and PlotJuggler read PoseStamped / Odometry topics: every step's estimate, and the reference."""
    rec = make_recording()
    run = make_result(rec, "laser+mag")
    run.trajectory[:, 2] = np.linspace(-3.0, 3.0, rec.step_count)
    write_viz_mcap(tmp_path / "v.mcap", rec, run)
    _, msgs, _ = read_all(tmp_path / "v.mcap")
    poses = [(t, d) for topic, _, t, d in msgs if topic == "/laser_mag/pose"]
    odoms = [d for topic, _, _, d in msgs if topic == "/laser_mag/odometry"]
    assert [t for t, _ in poses] == [int(round(s * 1e9)) for s in rec.time]
    got = np.array([[d.pose.position.x, d.pose.position.y, _yaw(d.pose.orientation)] for _, d in poses])
    np.testing.assert_allclose(got, run.trajectory, atol=1e-9)
    assert {d.header.frame_id for _, d in poses} == {"map"}
    got = np.array([[d.pose.pose.position.x, d.pose.pose.position.y, _yaw(d.pose.pose.orientation)] for d in odoms])
    np.testing.assert_allclose(got, run.trajectory, atol=1e-9)
    assert {(d.header.frame_id, d.child_frame_id) for d in odoms} == {("map", "laser_mag/base_link")}
    np.testing.assert_allclose([d.twist.twist.linear.x for d in odoms], rec.control[:, 1])
    # the reference, in the map frame (aligned as the evaluation aligns it): x = 0.1 i + 0.1 before the hijack
    ref = [d for topic, _, _, d in msgs if topic == "/reference/pose"]
    assert len(ref) == rec.step_count
    np.testing.assert_allclose([d.pose.position.x for d in ref[:6]], 0.1 * np.arange(6) + 0.1, atol=1e-5)


def test_paths_break_at_the_hijack(tmp_path):
    """The robot is carried 30 m at the hijack: no path message may hold that jump."""
    rec = make_recording()
    rec.pose[6:, 0] += 30.0
    run = make_result(rec)
    run.trajectory[6:, 0] += 30.0
    write_viz_mcap(tmp_path / "v.mcap", rec, run, map_every=4)
    _, msgs, _ = read_all(tmp_path / "v.mcap")
    for prefix in ("/laser/path/segment_", "/reference/path/segment_"):
        paths = {t: d for t, _, _, d in msgs if t.startswith(prefix)}     # the last message of each segment
        assert sorted(paths) == [prefix + "1", prefix + "2"]
        xy = [np.array([[p.pose.position.x, p.pose.position.y] for p in paths[prefix + str(k)].poses]) for k in (1, 2)]
        assert [len(a) for a in xy] == [6, 6]
        for a in xy:
            assert np.max(np.hypot(*np.diff(a, axis=0).T)) < 0.2        # steps of 0.1 m, never the 30 m jump
        if prefix.startswith("/laser"):
            np.testing.assert_allclose(np.vstack(xy), run.trajectory[:, :2], atol=1e-9)


def _grid_cells(grid):
    """A decoded foxglove_msgs/Grid as a dict of field name -> (rows, columns) array."""
    kinds = {cdr.NUMERIC_FLOAT32: "<f4", cdr.NUMERIC_UINT8: "u1"}
    dtype = np.dtype({"names": [f.name for f in grid.fields], "formats": [kinds[f.type] for f in grid.fields],
                      "offsets": [f.offset for f in grid.fields], "itemsize": grid.cell_stride})
    assert grid.row_stride == grid.column_count * grid.cell_stride
    cells = np.frombuffer(bytes(grid.data), dtype).reshape(-1, grid.column_count)
    return {name: cells[name] for name in dtype.names}


def test_magnetic_map_as_foxglove_grid_of_float_values(tmp_path):
    from matplotlib import colormaps

    rec = make_recording()
    run = make_result(rec, "laser+mag")
    write_viz_mcap(tmp_path / "v.mcap", rec, run, map_every=1)
    _, msgs, meta = read_all(tmp_path / "v.mcap")
    grids = [d for t, _, _, d in msgs if t == "/laser_mag/mag_grid"]
    assert len(grids) == rec.step_count
    # the replayed mean after the last step, cropped to its known cells
    rep = MagneticReplay(run.mag_grid)
    for i in range(rec.step_count):
        if not run.relocalizing[i]:
            rep.insert(run.trajectory[i], float(rec.mag_planar[i]))
    mean = rep.mean
    rows, cols = np.flatnonzero(np.isfinite(mean).any(axis=1)), np.flatnonzero(np.isfinite(mean).any(axis=0))
    want = mean[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    g = grids[-1]
    cells = _grid_cells(g)
    np.testing.assert_allclose(cells["magnitude"], want.astype(np.float32), equal_nan=True)
    assert g.frame_id == "map" and g.cell_size.x == g.cell_size.y == 0.5
    assert g.pose.position.x == pytest.approx(-4.0 + 0.5 * cols[0]) and g.pose.position.y == pytest.approx(-4.0 + 0.5 * rows[0])
    assert np.array_equal(cells["alpha"], np.where(np.isfinite(want), 255, 0))
    lo, hi = float(meta["magslam"]["laser_mag.mag_map_lo"]), float(meta["magslam"]["laser_mag.mag_map_hi"])
    known = np.isfinite(want)
    rgba = colormaps["viridis"](np.clip((want[known] - lo) / (hi - lo), 0, 1), bytes=True)
    assert np.array_equal(np.column_stack([cells[c][known] for c in ("red", "green", "blue")]), rgba[:, :3])
    assert np.ptp(cells["red"][known].astype(int)) + np.ptp(cells["blue"][known].astype(int)) > 0   # a real colour map


@pytest.mark.parametrize("dt, every", [(0.1, 10), (0.026, 38), (2.0, 1)])
def test_default_map_interval_is_about_a_second(tmp_path, dt, every):
    from magslam_warp.writers.foxglove import default_map_every

    rec = make_recording(steps=40)
    times = 100.0 + dt * np.arange(40)
    times[20:] += 50.0                                    # a long gap does not move the median
    rec = Recording(time=times, ranges=rec.ranges, beam_angles=rec.beam_angles, range_min=rec.range_min,
                    range_max=rec.range_max, no_return=rec.no_return, control=rec.control, mag=rec.mag,
                    hijack=np.zeros(40, bool), metadata=rec.metadata)
    assert default_map_every(rec) == every
    out = write_viz_mcap(tmp_path / "v.mcap", rec, make_result(rec, hijack_at=0))
    assert out.metadata["map_every"] == str(every)
    assert out.messages["/laser/map"] == len(range(0, 40, every)) + (39 % every != 0)
    assert out.messages["/laser/pose"] == 40


def test_the_odometry_written_is_the_recordings_own_dead_reckoning(tmp_path):
    """A recording with exact odometry increments (a CARMEN log's, ``Recording.odometry``: here a
    drive then a quarter turn each step, which the control's arcs miss by 0.15 m a step): the raw
    file's /odom and each run's odom frame are its :meth:`Recording.dead_reckoning` (restarting at
    the hijack), as ``info``, eval's odometry baseline and the writers of the other formats give it,
    not a second integration of the arcs."""
    import dataclasses

    rec = make_recording()
    inc = np.tile([0.1, 0.0, math.pi / 2], (rec.step_count, 1))
    inc[0] = 0.0
    rec = dataclasses.replace(rec, odometry=inc)
    want = rec.dead_reckoning()
    assert np.abs(want - dataclasses.replace(rec, odometry=None).dead_reckoning())[:, :2].max() > 0.1
    write_raw_mcap(tmp_path / "r.mcap", rec)
    _, msgs, _ = read_all(tmp_path / "r.mcap")
    odom = [d.pose.pose.position for t, _, _, d in msgs if t == "/odom"]
    np.testing.assert_allclose([(p.x, p.y) for p in odom], want[:, :2], atol=1e-9)
    write_viz_mcap(tmp_path / "v.mcap", rec, make_result(rec), map_every=5)
    _, msgs, _ = read_all(tmp_path / "v.mcap")
    base = [tr.transform.translation for t, _, _, d in msgs if t == "/tf" for tr in d.transforms
            if tr.child_frame_id == "laser/base_link"]
    np.testing.assert_allclose([(p.x, p.y) for p in base], want[:, :2], atol=1e-9)
