"""Small hand-built recordings with random values for the format round-trip tests."""

from __future__ import annotations

import numpy as np

from magslam_warp.recording import Recording

PAPER_FIG3 = """\
Laser\t181\t7.54\t7.54\t7.54\t7.55\t7.54\t7.48\t7.49\t7.5\t7.53\t7.55\t7.56\t6.9
\t6.38\t6.14\t5.73\t5.37\t5.25\t4.95\t4.67\t2.34\t2.33\t2.31\t2.29\t2.27\t2.25
\t2.22\t2.21\t2.2\t2.19\t2.18\t2.17\t2.16\t2.15\t2.15\t2.13\t2.13\t2.13\t2.12
\t2.12\t2.12\t2.11\t2.11\t2.11\t2.12\t2.12\t2.12\t2.12\t2.12\t2.14\t2.79\t2.75
\t2.71\t2.67\t2.65\t2.62\t2.6\t2.56\t2.56\t2.64\t2.74\t2.9\t3.98\t3.97\t3.98
\t4.04\t4.07\t4.14\t4.22\t4.37\t4.65\t4.96\t5.3\t5.72\t6.17\t6.72\t7.37\t8.22
\t9.24\t10.54\t12.2\t81.87\t14.7\t24.95\t81.87\t81.87\t81.87\t81.87\t81.87\t15.24\t14.74
\t14.69\t10.51\t9.52\t4.77\t4.47\t81.91\t3.52\t81.87\t81.87\t81.87\t81.87\t81.87\t81.87
\t81.87\t3.67\t3.49\t3.33\t3.17\t3.03\t2.91\t2.79\t2.7\t2.61\t2.51\t2.44\t2.36
\t2.29\t2.22\t2.16\t2.1\t2.04\t1.9\t1.86\t1.82\t1.77\t1.73\t1.7\t1.69\t1.72
\t1.74\t1.8\t1.84\t1.86\t1.9\t1.94\t1.97\t2.02\t2.07\t2.11\t2.16\t2.21\t2.26
\t2.32\t2.39\t2.46\t2.53\t2.62\t2.57\t2.55\t2.53\t2.51\t2.5\t2.48\t2.47\t2.44
\t2.43\t2.41\t2.4\t2.38\t2.38\t2.36\t2.35\t2.34\t2.33\t2.33\t2.31\t2.32\t2.32
\t2.3\t2.24\t2.23\t1.86\t1.87\t1.87\t1.87\t1.87\t\t\t\t\t
\t1.87\t1.87\t\t\t\t\t\t\t\t\t\t\t
CTRMAG\t0.080029\t0.295245\t0\t255.34\t-0.337986\t-1.29203\t\t\t\t\t\t\t
"""
"""Fig. 3 of the paper, verbatim (tabs and trailing empty cells included)."""


def make_recording(steps: int = 12, beams: int = 9, *, seed: int = 0, pose_kind: str | None = "ground_truth",
                   hijack_at: tuple[int, ...] = (5,), mag: str = "xyz", compass: bool = True,
                   nan_pose_rows: tuple[int, ...] = (), even_angles: bool = True, dt_from_time: bool = False,
                   ns_time: bool = False, dropouts: bool = False) -> Recording:
    """A recording with random values in every field.

    Args:
        steps: Number of scans.
        beams: Beams per scan.
        seed: Seed of the random values.
        pose_kind: None for no poses.
        hijack_at: Steps flagged as following a hijack.
        mag: ``"xyz"`` all three components, ``"xy"`` Bz NaN, ``""`` no magnetometer.
        compass: False for an all-NaN compass.
        nan_pose_rows: Pose rows set to NaN.
        even_angles: Beam angles evenly spaced (else random increasing).
        dt_from_time: Time stamps first, dt = float32 differences, dt[0] = 0 (stamp-based formats).
        ns_time: Time stamps on whole nanoseconds as ``sec + nsec * 1e-9`` (MCAP stamps).
        dropouts: Put NaN readings into the ranges.
    """
    rng = np.random.default_rng(seed)
    range_max = 30.0
    ranges = rng.uniform(0.05, range_max * 1.1, (steps, beams)).astype(np.float32)
    ranges[rng.random((steps, beams)) < 0.1] = np.float32(range_max + 1.5)
    if dropouts:
        ranges[0, 1] = np.nan
    if even_angles:
        angles = np.linspace(-2.0, 2.1, beams).astype(np.float32)
    else:
        angles = np.sort(rng.uniform(-3, 3, beams)).astype(np.float32)
    speed = rng.normal(0.4, 0.3, steps).astype(np.float32)
    turn = rng.normal(0, 0.5, steps).astype(np.float32)
    if dt_from_time or ns_time:
        t_ns = 1_700_000_000 * 10**9 + np.cumsum(rng.integers(20_000_000, 120_000_000, steps))
        if ns_time:
            time = (t_ns // 10**9).astype(np.float64) + (t_ns % 10**9).astype(np.float64) * 1e-9
        else:
            time = 12.5 + np.cumsum(rng.uniform(0.02, 0.12, steps))
        dt = np.zeros(steps, np.float32)
        dt[1:] = np.diff(time).astype(np.float32)
    else:
        dt = rng.uniform(0.02, 0.12, steps).astype(np.float32)
        time = dt.astype(np.float64)
        time[0] = 3.25
        time = np.cumsum(time)
    control = np.stack([dt, speed, turn], axis=1)
    mag_values = None
    if mag:
        mag_values = rng.normal(0, 40, (steps, 3)).astype(np.float32)
        if mag == "xy":
            mag_values[:, 2] = np.nan
        mag_values[2] = np.nan
    compass_values = rng.uniform(-np.pi, np.pi, steps).astype(np.float32) if compass else None
    if compass_values is not None:
        compass_values[3] = np.nan
    hijack = np.zeros(steps, bool)
    hijack[list(hijack_at)] = True
    pose = None
    if pose_kind is not None:
        pose = np.column_stack([rng.uniform(-20, 20, (steps, 2)), rng.uniform(-np.pi, np.pi, steps)]).astype(np.float32)
        pose[list(nan_pose_rows)] = np.nan
    return Recording(time=time, ranges=ranges, beam_angles=angles, range_min=0.05, range_max=range_max,
                     no_return=range_max + 1.5, control=control, compass=compass_values, mag=mag_values,
                     hijack=hijack, pose=pose, pose_kind=pose_kind,
                     metadata={"mag_unit": "uT", "sensor": "test scanner", "world": "unit-test"})


def describe_difference(a: Recording, b: Recording) -> str:
    """Names of the fields where two recordings differ (for assertion messages)."""
    out = []
    for name in ("time", "ranges", "beam_angles", "control", "compass", "mag", "hijack", "pose"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            if (x is None) != (y is None):
                out.append(f"{name}: one is None")
            continue
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            out.append(name)
    for name in ("pose_kind", "range_min", "range_max", "no_return"):
        if getattr(a, name) != getattr(b, name):
            out.append(f"{name}: {getattr(a, name)!r} != {getattr(b, name)!r}")
    return ", ".join(out) or "none"


# --- MCAP files as ROS 2 (rosbag2) records them ------------------------------------------------
T0 = 1_700_000_000.0
"""Start of the synthetic ROS 2 bags [s since the epoch]."""


def _stamp(t: float) -> dict:
    ns = int(round(t * 1e9))
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def _header(t: float, frame: str) -> dict:
    return {"stamp": _stamp(t), "frame_id": frame}


def _quat(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}


def _vec(x=0.0, y=0.0, z=0.0) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def bag_scan_times(scans: int = 20) -> np.ndarray:
    """Scan stamps [s] of :func:`write_ros2_bag` (10 Hz, off the other sensors' sample grids)."""
    ns = np.array([int(round((T0 + 0.013 + 0.1 * k) * 1e9)) for k in range(scans)])
    return (ns // 10**9).astype(np.float64) + (ns % 10**9).astype(np.float64) * 1e-9


def bag_twist(s):
    """Forward speed [m/s] and turn rate [rad/s] of the bags' odometry at s seconds after T0 (linear in s)."""
    return 0.2 + 0.05 * s, -0.1 + 0.02 * s


def bag_field_tesla(s):
    """The bags' magnetic field (x, y, z) [T] at s seconds after T0 (linear in s)."""
    return 20e-6 + 1e-6 * s, -5e-6 + 2e-6 * s, -40e-6 + 0 * s


def bag_truth(s):
    """The bags' ground-truth pose (x, y, yaw) at s seconds after T0 (linear in s)."""
    return 1.0 + 0.3 * s, 2.0 - 0.1 * s, 0.5 + 0.2 * s


def write_ros2_bag(path, *, scans: int = 20, beams: int = 11, scan_topic: str | None = "/scan",
                   extra_scan_topic: str | None = None, motion: str | None = "odometry",
                   odom_topic: str = "/odom", mag_topics: tuple[str, ...] = ("/imu/mag",),
                   mag_gap: tuple[float, float] | None = None, truth: str | None = "pose",
                   truth_topic: str = "/mocap/pose", hijack_before: int | None = None,
                   hijack_type: str = "header", chunk_size: int = 1 << 20, seed: int = 0) -> np.ndarray:
    """Write an MCAP the way rosbag2 records one, with ``mcap_ros2``'s own (generic) serializer.

    Schemas are the full ``.msg`` texts with comments and ``MSG:`` dependency sections; sensors
    run at their own rates (scans 10 Hz, odometry 50 Hz, magnetometer 100 Hz, mocap 30 Hz) and
    carry signals linear in time, so interpolation to the scan stamps has a closed-form answer
    (see ``bag_twist``, ``bag_field_tesla``, ``bag_truth``). ``/tf`` and ``/rosout`` messages are
    there to be ignored.

    Args:
        motion: ``"odometry"`` (twist + poses), ``"odometry-poses"`` (Odometry with zero twist,
            poses integrating ``bag_twist``), ``"twist"`` (TwistStamped) or None.
        mag_gap: (start, end) seconds after T0 without magnetometer messages.
        truth: ``"pose"`` (PoseStamped), ``"odometry"`` (Odometry) or None.
        hijack_before: Scan index whose stamp a hijack marker precedes.
        hijack_type: ``"header"`` (std_msgs/Header, stamped) or ``"empty"`` (std_msgs/Empty, log time).

    Returns:
        The ranges written, shape (scans, beams), float32 (+inf: no return, -inf: too close, NaN).
    """
    from mcap_ros2.writer import Writer

    from magslam_warp.ros2.msgdefs import full_definition

    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.1, 9.0, (scans, beams)).astype(np.float32)
    ranges[1, 2] = np.inf
    ranges[2, 3] = -np.inf
    ranges[3, 4] = np.nan
    times = bag_scan_times(scans)
    end = times[-1] - T0 + 0.1
    events = []  # (t, order, topic, type, message)
    for k, t in enumerate(times if scan_topic else ()):
        events.append((t, 1, scan_topic, "sensor_msgs/msg/LaserScan", {
            "header": _header(t, "laser"), "angle_min": -1.5, "angle_max": 1.5,
            "angle_increment": 3.0 / (beams - 1), "time_increment": 0.0, "scan_time": 0.1,
            "range_min": 0.05, "range_max": 10.0, "ranges": ranges[k].tolist(),
            "intensities": [100.0] * beams}))
        if extra_scan_topic:
            events.append((t, 1, extra_scan_topic, "sensor_msgs/msg/LaserScan", {
                "header": _header(t, "rear"), "angle_min": -1.0, "angle_max": 1.0,
                "angle_increment": 2.0 / 4, "time_increment": 0.0, "scan_time": 0.1,
                "range_min": 0.05, "range_max": 5.0, "ranges": [1.0, 2.0, 3.0, 4.0, 5.0], "intensities": []}))
    x = y = yaw = 0.0
    for j in range(int(end / 0.02) + 2):
        s = j * 0.02 - 0.01
        v, w = bag_twist(s)
        if motion in ("odometry", "odometry-poses"):
            twist = (v, w) if motion == "odometry" else (0.0, 0.0)
            events.append((T0 + s, 0, odom_topic, "nav_msgs/msg/Odometry", {
                "header": _header(T0 + s, "odom"), "child_frame_id": "base_link",
                "pose": {"pose": {"position": _vec(x, y), "orientation": _quat(yaw)}, "covariance": [0.0] * 36},
                "twist": {"twist": {"linear": _vec(twist[0]), "angular": _vec(z=twist[1])},
                          "covariance": [0.0] * 36}}))
        elif motion == "twist":
            events.append((T0 + s, 0, odom_topic, "geometry_msgs/msg/TwistStamped", {
                "header": _header(T0 + s, "base_link"), "twist": {"linear": _vec(v), "angular": _vec(z=w)}}))
        x, y, yaw = x + v * 0.02 * np.cos(yaw), y + v * 0.02 * np.sin(yaw), yaw + w * 0.02
    for j in range(int(end / 0.01) + 1):
        s = 0.05 + j * 0.01
        if mag_gap is not None and mag_gap[0] < s < mag_gap[1]:
            continue
        for topic in mag_topics:
            events.append((T0 + s, 0, topic, "sensor_msgs/msg/MagneticField", {
                "header": _header(T0 + s, "imu"), "magnetic_field": _vec(*bag_field_tesla(s)),
                "magnetic_field_covariance": [0.0] * 9}))
    for j in range(int(end * 30) + 2):
        s = j / 30 - 0.02
        px, py, pyaw = bag_truth(s)
        if truth == "pose":
            events.append((T0 + s, 0, truth_topic, "geometry_msgs/msg/PoseStamped", {
                "header": _header(T0 + s, "map"), "pose": {"position": _vec(px, py), "orientation": _quat(pyaw)}}))
        elif truth == "odometry":
            events.append((T0 + s, 0, truth_topic, "nav_msgs/msg/Odometry", {
                "header": _header(T0 + s, "map"), "child_frame_id": "base_link",
                "pose": {"pose": {"position": _vec(px, py), "orientation": _quat(pyaw)}, "covariance": [0.0] * 36},
                "twist": {"twist": {"linear": _vec(), "angular": _vec()}, "covariance": [0.0] * 36}}))
    for j in range(int(end * 5)):
        t = T0 + 0.2 * j
        events.append((t, 0, "/tf", "tf2_msgs/msg/TFMessage", {"transforms": [{
            "header": _header(t, "odom"), "child_frame_id": "base_link",
            "transform": {"translation": _vec(1, 2), "rotation": _quat(0.3)}}]}))
    events.append((T0, 0, "/rosout", "rcl_interfaces/msg/Log", {
        "stamp": _stamp(T0), "level": 20, "name": "rosbag2_recorder", "msg": "Recording...",
        "file": "recorder.cpp", "function": "record", "line": 42}))
    if hijack_before is not None:
        t = (times[hijack_before - 1] + times[hijack_before]) / 2
        if hijack_type == "header":
            events.append((t, 0, "/magslam/hijack", "std_msgs/msg/Header", _header(t, "map")))
        else:
            events.append((t, 0, "/magslam/hijack", "std_msgs/msg/Empty", {}))
    events.sort(key=lambda e: (e[0], e[1]))
    with open(path, "wb") as fh:
        writer = Writer(fh, chunk_size=chunk_size)
        schemas = {}
        for t, _, topic, datatype, message in events:
            if datatype not in schemas:
                schemas[datatype] = writer.register_msgdef(datatype, full_definition(datatype))
            ns = int(round(t * 1e9))
            writer.write_message(topic, schemas[datatype], message, log_time=ns, publish_time=ns)
        writer.finish()
    return ranges
