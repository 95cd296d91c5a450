"""MCAP files for Foxglove (and any ROS 2 tool): a run's SLAM over time, or a recording's raw sensors.

Messages are ROS 2 types in CDR, each schema holding the full ``.msg`` definitions
(:mod:`magslam_warp.ros2.schemas`), so Foxglove shows them without a ROS installation.
Time stamps are the recording's scan times (``Recording.time`` [s] as nanoseconds).

**SLAM file** (:func:`write_viz_mcap`), one message per recording step per channel; each run
gets a namespace ``NS`` (its label, or its mode with ``+`` written ``_``: ``laser``,
``laser_mag``):

=====================  =============================  ==========================================
topic                  type                           content
=====================  =============================  ==========================================
``/NS/map``            nav_msgs/msg/OccupancyGrid     occupancy map as it grows (replayed, see
                                                      :mod:`~magslam_warp.writers.replay`;
                                                      0 free ... 100 occupied, -1 unknown)
``/NS/mag_map``        nav_msgs/msg/OccupancyGrid     magnetic map: mean planar magnitude per
                                                      cell scaled linearly to 0-100 over
                                                      [lo, hi] of the final map (the metadata
                                                      record ``magslam`` gives lo, hi, unit)
``/NS/particles``      geometry_msgs/msg/PoseArray    the particle cloud after the step's
                                                      resampling, every step, the uniform spread
                                                      after a hijack and its collapse included
                                                      (``clouds``, from
                                                      :func:`~magslam_warp.run.particles.run_with_particles`);
                                                      without ``clouds`` only where the engine
                                                      kept them (``RunResult.snapshots``: iteration
                                                      k >= 1 at the entry of the k-th resampling)
                                                      and the one estimated pose elsewhere
``/NS/path``           nav_msgs/msg/Path              estimated trajectory up to the step
``/NS/scan``           sensor_msgs/msg/LaserScan      the step's scan in ``NS/base_link``
``/reference/path``    nav_msgs/msg/Path              ground truth / reference poses in the map
                                                      frame (when the recording has poses)
``/tf``                tf2_msgs/msg/TFMessage         ``map -> NS/odom -> NS/base_link`` for
                                                      every run, ``map -> ground_truth``
=====================  =============================  ==========================================

Frames: ``map`` is the SLAM frame (the robot starts at (0, 0, 0)); ``NS/odom`` is the
dead-reckoning frame (restarted at every hijack, as the odometry knows nothing of the move), so
``map -> NS/odom`` is the correction ``estimate * odometry^-1``. Reference poses are moved into
the map frame by the rigid 2-D fit of the first run's estimate on its pre-hijack segment
(:func:`magslam_warp.evaluation.metrics.rigid_fit`), the same alignment the evaluation uses.

``map_every`` > 1 writes the two map topics only every that many steps (and at the last step),
which keeps files of long runs with large maps small; every other channel keeps one message per
step. Chunks are large (:data:`CHUNK_BYTES`) so that zstd sees consecutive messages of a topic
together: a growing path or a slowly changing map repeats most of the previous message's bytes,
which then cost almost nothing. Both modes of ``datasets/hallway-elevator.txt`` with a map per step
(3.2 GB of messages): 331 MB with 1 MiB chunks, 79 MB with 8 MiB, 46 MB with 32 MiB.

**Raw file** (:func:`write_raw_mcap`, for ``convert --foxglove``): ``/scan`` (LaserScan),
``/odom`` (Odometry: dead-reckoned pose in ``odom``, twist = logged speed and turn rate),
``/magnetic_field`` (MagneticField in tesla, scaled by :mod:`magslam_warp.ros2.magnetic` as every
writer scales it; an unknown unit as if microtesla, which the metadata record says), ``/ground_truth/path`` (Path in
``world``) and ``/tf`` (``odom -> base_link``; with poses also ``world -> ground_truth`` and
``world -> odom`` anchoring each segment's odometry at its first true pose).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from mcap.writer import CompressionType, Writer

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError
from magslam_warp.evaluation.frames import reference_in_slam_frame, run_hijack_entries
from magslam_warp.io import load_recording
from magslam_warp.recording import Recording, integrate_arc, wrap_angle
from magslam_warp.ros2 import cdr
from magslam_warp.ros2.magnetic import is_tesla_unit, tesla_per_unit
from magslam_warp.ros2.msgdefs import full_definition
from magslam_warp.writers.replay import MagneticReplay, OccupancyReplay, ReplayConfig

_TYPES = {
    "grid": "nav_msgs/msg/OccupancyGrid",
    "poses": "geometry_msgs/msg/PoseArray",
    "path": "nav_msgs/msg/Path",
    "scan": "sensor_msgs/msg/LaserScan",
    "tf": "tf2_msgs/msg/TFMessage",
    "odom": "nav_msgs/msg/Odometry",
    "mag": "sensor_msgs/msg/MagneticField",
}
CHUNK_BYTES = 32 * 1024 * 1024
"""MCAP chunk size [bytes] of the written files (see the module docstring)."""


@dataclass
class McapSummary:
    """What a writer wrote: message count per topic, and the metadata record."""

    path: str
    messages: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)


class _Out:
    """An MCAP writer with one channel per topic and a message counter."""

    def __init__(self, fh, chunk_size: int = CHUNK_BYTES) -> None:
        self.writer = Writer(fh, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        self.writer.start(profile="ros2", library="magslam-warp")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def channel(self, topic: str, kind: str) -> int:
        if topic not in self._channels:
            name = _TYPES[kind]
            if name not in self._schemas:
                self._schemas[name] = self.writer.register_schema(
                    name=name, encoding="ros2msg", data=full_definition(name).encode())
            self._channels[topic] = self.writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[name])
            self.counts[topic] = 0
        return self._channels[topic]

    def write(self, topic: str, kind: str, stamp_ns: int, data: bytes) -> None:
        channel = self.channel(topic, kind)
        self.writer.add_message(channel_id=channel, log_time=stamp_ns, publish_time=stamp_ns,
                                data=data, sequence=self.counts[topic])
        self.counts[topic] += 1


def namespace(result, index: int = 0) -> str:
    """Topic/frame namespace of a run: its label, else its mode (``laser+mag`` -> ``laser_mag``)."""
    spec = getattr(result, "spec", None)
    raw = (getattr(spec, "label", "") or getattr(spec, "mode", "") or f"run{index}")
    text = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in raw)
    return text.strip("_") or f"run{index}"


def _stamp(t: float) -> int:
    return int(round(float(t) * 1e9))


def _compose(a, b):
    """Pose a * b of planar poses (x, y, yaw)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2])))


def _inverse(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), -(-s * a[0] + c * a[1]), float(wrap_angle(-a[2])))


def _scan_geometry(recording: Recording) -> tuple[float, float, float]:
    a = recording.beam_angles.astype(np.float64)
    return float(a[0]), float(a[-1]), float((a[-1] - a[0]) / (a.size - 1))


def _uniform_beams(recording: Recording) -> bool:
    a = recording.beam_angles.astype(np.float64)
    lo, hi, inc = _scan_geometry(recording)
    return bool(np.max(np.abs(a - (lo + inc * np.arange(a.size)))) < 1e-4)


def _mag_percent(mean: np.ndarray, lo: float, hi: float) -> np.ndarray:
    span = hi - lo if hi > lo else 1.0
    with np.errstate(invalid="ignore"):
        scaled = np.clip(np.rint(100.0 * (mean - lo) / span), 0, 100)
    return np.where(np.isfinite(mean), scaled, -1).astype(np.int8)


def _odometry(recording: Recording, steps: np.ndarray, hijack_entries: Sequence[int]) -> np.ndarray:
    """Dead-reckoned poses along a schedule, restarted at (0, 0, 0) after each hijack."""
    out = np.empty((len(steps), 3))
    x = y = th = 0.0
    restart = set(int(h) for h in hijack_entries)
    for i, step in enumerate(steps):
        if i in restart:
            x = y = th = 0.0
        dt, v, w = (float(c) for c in recording.control[step])
        x, y, th = integrate_arc(x, y, th, v, w, dt)
        out[i] = (x, y, th)
    return out


class _RunStream:
    """Per-run state while writing: replayed maps, path, odometry, particle snapshots."""

    def __init__(self, recording: Recording, result, index: int, replay_config: ReplayConfig,
                 clouds: Sequence[np.ndarray] | None = None) -> None:
        self.result = result
        self.ns = namespace(result, index)
        self.steps = np.asarray(result.steps, dtype=np.int64)
        if self.steps.size and np.any(np.diff(self.steps) <= 0):
            raise MagslamError(f"write_viz_mcap: run {self.ns}: schedule steps must increase")
        self.entry_of = {int(s): i for i, s in enumerate(self.steps)}
        self.trajectory = np.asarray(result.trajectory, dtype=np.float64)
        self.relocalizing = np.asarray(getattr(result, "relocalizing", np.zeros(len(self.steps), bool)), bool)
        hijacks = run_hijack_entries(recording, result)
        self.odom = _odometry(recording, self.steps, hijacks)
        self.particles: dict[int, np.ndarray] = {}
        if clouds is not None:
            if len(clouds) != len(self.steps):
                raise MagslamError(f"write_viz_mcap: run {self.ns}: {len(clouds)} particle clouds for "
                                   f"{len(self.steps)} schedule entries")
            self.particles = dict(enumerate(clouds))
        else:
            for entry, by_iteration in (getattr(result, "snapshots", None) or {}).items():
                # iteration 0 is the uniform reset at the hijack entry, iteration k >= 1 the set after
                # the k-th resampling (entry + k - 1); where both fall on one entry, k = 1 is shown
                for iteration in sorted(by_iteration):
                    at = int(entry) + max(int(iteration) - 1, 0)
                    self.particles[at] = np.asarray(by_iteration[iteration], dtype=np.float64)
        self.occupancy = OccupancyReplay(result.grid, recording.beam_angles, recording.range_min,
                                         recording.range_max, replay_config)
        mag_grid = getattr(result, "mag_grid", None)
        self.magnetic = MagneticReplay(mag_grid) if mag_grid is not None else None
        self.path = cdr.PathEncoder("map")

    def mag_range(self, recording: Recording) -> tuple[float, float]:
        """Scale [lo, hi] of the magnetic map: the final map's range (engine map when kept)."""
        final = getattr(self.result, "mag_map", None)
        values = np.asarray(final, dtype=np.float64) if final is not None else None
        if values is None or not np.isfinite(values).any():
            values = recording.mag_planar[self.steps].astype(np.float64)
        values = values[np.isfinite(values)]
        if values.size == 0:
            return 0.0, 1.0
        return float(values.min()), float(values.max())


def write_viz_mcap(path: str | os.PathLike, recording: Recording, results, *, clouds=None, map_every: int = 1,
                   replay_config: ReplayConfig | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   chunk_size: int = CHUNK_BYTES, metadata_extra: dict[str, str] | None = None) -> McapSummary:
    """Write a Foxglove MCAP showing one or more runs of the filter over time.

    Args:
        path: Output ``.mcap`` file (written atomically).
        recording: The recording the runs consumed.
        results: One ``RunResult`` or a sequence of them (``steps``, ``trajectory``,
            ``relocalizing``, ``snapshots``, ``grid``, ``mag_grid``, ``mag_map``, ``spec``).
        clouds: Per run, the particles (n, 3) after each schedule entry (None: the snapshots).
        map_every: Write the map topics every this many steps (and at the last step).
        replay_config: Parameters of the replayed map update (default: :class:`ReplayConfig`).
        progress: Called with (steps written, total steps).
        chunk_size: MCAP chunk size [bytes].
        metadata_extra: Extra entries of the ``magslam`` metadata record.

    Returns:
        The message count per topic and the metadata record.
    """
    single = hasattr(results, "trajectory")
    results = [results] if single else list(results)
    if clouds is not None and single:
        clouds = [clouds]
    if clouds is not None and len(clouds) != len(results):
        raise MagslamError(f"write_viz_mcap: {len(clouds)} particle tracks for {len(results)} runs")
    if not results:
        raise MagslamError("write_viz_mcap: no runs given")
    if map_every < 1:
        raise MagslamError(f"write_viz_mcap: map_every must be >= 1, got {map_every}")
    config = replay_config or ReplayConfig()
    streams = [_RunStream(recording, r, i, config, None if clouds is None else clouds[i])
               for i, r in enumerate(results)]
    if len({s.ns for s in streams}) != len(streams):
        for i, s in enumerate(streams):
            s.ns = f"{s.ns}_{i}"
    steps = np.unique(np.concatenate([s.steps for s in streams]))
    reference = reference_in_slam_frame(recording, results[0])
    ref_path = cdr.PathEncoder("map")
    lo_hi = {s.ns: s.mag_range(recording) for s in streams}
    scan_lo, scan_hi, scan_inc = _scan_geometry(recording)
    planar = recording.mag_planar
    metadata = {"unit_mag": recording.metadata.get("mag_unit", "sensor units"),
                "map_every": str(map_every), "runs": ",".join(s.ns for s in streams),
                "reference": "none" if reference is None else str(recording.pose_kind),
                "beams_uniform": str(_uniform_beams(recording)).lower()}
    for s in streams:
        metadata[f"{s.ns}.mag_map_lo"], metadata[f"{s.ns}.mag_map_hi"] = (repr(v) for v in lo_hi[s.ns])
        metadata[f"{s.ns}.mode"] = str(getattr(getattr(s.result, "spec", None), "mode", ""))
    metadata.update({str(k): str(v) for k, v in (metadata_extra or {}).items()})
    with atomic_write(path, "wb") as fh:
        out = _Out(fh, chunk_size)
        for k, step in enumerate(steps):
            step = int(step)
            stamp = _stamp(recording.time[step])
            transforms = []
            for s in streams:
                entry = s.entry_of.get(step)
                if entry is None:
                    continue
                pose = tuple(float(v) for v in s.trajectory[entry])
                if not s.relocalizing[entry]:
                    s.occupancy.insert(pose, recording.ranges[step])
                    if s.magnetic is not None:
                        s.magnetic.insert(pose, float(planar[step]))
                last = entry == len(s.steps) - 1
                if entry % map_every == 0 or last:
                    g = s.occupancy.grid
                    out.write(f"/{s.ns}/map", "grid", stamp, cdr.occupancy_grid(
                        stamp, "map", float(g.cell_size), int(g.width), int(g.height),
                        (float(g.origin_x), float(g.origin_y)), s.occupancy.percent()))
                    if s.magnetic is not None:
                        mg = s.magnetic.grid
                        out.write(f"/{s.ns}/mag_map", "grid", stamp, cdr.occupancy_grid(
                            stamp, "map", float(mg.cell_size), int(mg.width), int(mg.height),
                            (float(mg.origin_x), float(mg.origin_y)), _mag_percent(s.magnetic.mean, *lo_hi[s.ns])))
                cloud = s.particles.get(entry)
                out.write(f"/{s.ns}/particles", "poses", stamp,
                          cdr.pose_array(stamp, "map", cloud if cloud is not None else np.array([pose])))
                s.path.append(stamp, pose)
                out.write(f"/{s.ns}/path", "path", stamp, s.path.encode(stamp))
                out.write(f"/{s.ns}/scan", "scan", stamp, cdr.laser_scan(
                    stamp, f"{s.ns}/base_link", scan_lo, scan_hi, scan_inc,
                    float(recording.control[step, 0]), recording.range_min, recording.range_max,
                    recording.ranges[step]))
                odom = tuple(s.odom[entry])
                transforms.append((stamp, "map", f"{s.ns}/odom", _compose(pose, _inverse(odom))))
                transforms.append((stamp, f"{s.ns}/odom", f"{s.ns}/base_link", odom))
            if reference is not None and np.all(np.isfinite(reference[step])):
                truth = tuple(float(v) for v in reference[step])
                transforms.append((stamp, "map", "ground_truth", truth))
                ref_path.append(stamp, truth)
            if reference is not None:
                out.write("/reference/path", "path", stamp, ref_path.encode(stamp))
            out.write("/tf", "tf", stamp, cdr.tf_message(transforms))
            if progress is not None:
                progress(k + 1, len(steps))
        out.writer.add_metadata("magslam", metadata)
        out.writer.finish()
    return McapSummary(os.fspath(path), dict(out.counts), metadata)


def write_raw_mcap(path: str | os.PathLike, recording: Recording,
                   progress: Callable[[int, int], None] | None = None) -> McapSummary:
    """Write a recording's raw sensors as a Foxglove MCAP (see the module docstring).

    Args:
        path: Output ``.mcap`` file (written atomically).
        recording: The recording.
        progress: Called with (steps written, total steps).

    Returns:
        The message count per topic and the metadata record.
    """
    unit = recording.metadata.get("mag_unit", "")
    scale = tesla_per_unit(unit)
    metadata = {"mag_unit_in": unit or "sensor units",
                "magnetic_field": "tesla" if is_tesla_unit(unit) else "sensor units x 1e-6 (unit unknown, as if uT)",
                "beams_uniform": str(_uniform_beams(recording)).lower(),
                "hijack_steps": ",".join(str(int(s)) for s in recording.hijack_steps)}
    odom = _odometry(recording, np.arange(recording.step_count), list(recording.hijack_steps))
    truth = recording.pose.astype(np.float64) if recording.pose is not None else None
    scan_lo, scan_hi, scan_inc = _scan_geometry(recording)
    truth_path = cdr.PathEncoder("world")
    anchor = None
    with atomic_write(path, "wb") as fh:
        out = _Out(fh)
        for step in range(recording.step_count):
            stamp = _stamp(recording.time[step])
            dt, speed, turn = (float(v) for v in recording.control[step])
            out.write("/scan", "scan", stamp, cdr.laser_scan(
                stamp, "base_link", scan_lo, scan_hi, scan_inc, dt, recording.range_min,
                recording.range_max, recording.ranges[step]))
            out.write("/odom", "odom", stamp, cdr.odometry(stamp, "odom", "base_link", odom[step], speed, turn))
            b = recording.mag[step].astype(np.float64) * scale
            out.write("/magnetic_field", "mag", stamp, cdr.magnetic_field(stamp, "base_link", b))
            transforms = [(stamp, "odom", "base_link", tuple(odom[step]))]
            if truth is not None:
                have = bool(np.all(np.isfinite(truth[step])))
                if have and (anchor is None or recording.hijack[step]):
                    # odometry restarts at each segment's first pose: anchor it on the truth there
                    anchor = _compose(tuple(truth[step]), _inverse(tuple(odom[step])))
                if anchor is not None:
                    transforms.append((stamp, "world", "odom", anchor))
                if have:
                    transforms.append((stamp, "world", "ground_truth", tuple(truth[step])))
                    truth_path.append(stamp, truth[step])
                out.write("/ground_truth/path", "path", stamp, truth_path.encode(stamp))
            out.write("/tf", "tf", stamp, cdr.tf_message(transforms))
            if progress is not None:
                progress(step + 1, recording.step_count)
        out.writer.add_metadata("magslam", metadata)
        out.writer.finish()
    return McapSummary(os.fspath(path), dict(out.counts), metadata)


def convert_to_foxglove(src: str | os.PathLike, dst: str | os.PathLike, *, src_format: str | None = None,
                        format: str | None = None) -> tuple[Recording, McapSummary]:
    """Read a recording and write its raw sensors as a Foxglove MCAP (``convert --foxglove``).

    Args:
        src: The recording (any format :func:`magslam_warp.io.load_recording` reads).
        dst: Output file; must end in ``.mcap``.
        src_format: Input format (None: detected).
        format: Must be None or ``"mcap"`` (the Foxglove file is always MCAP).

    Returns:
        The recording and what was written.
    """
    if format not in (None, "mcap"):
        raise MagslamError(f"convert --foxglove writes MCAP; --format {format} does not go with it")
    if not os.fspath(dst).lower().endswith(".mcap"):
        raise MagslamError(f"{dst}: a Foxglove file must end in .mcap")
    recording = load_recording(src, format=src_format)
    try:
        return recording, write_raw_mcap(dst, recording)
    except OSError as exc:
        raise MagslamError(f"{dst}: cannot write ({exc.strerror or exc})") from None
