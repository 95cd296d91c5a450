"""MCAP files for Foxglove (and any ROS 2 tool): a run's SLAM over time, or a recording's raw sensors.

Messages are ROS 2 types in CDR, each schema holding the full ``.msg`` definitions
(:mod:`magslam_warp.ros2.schemas`), so Foxglove shows them without a ROS installation.
Time stamps are the recording's scan times (``Recording.time`` [s] as nanoseconds).

**SLAM file** (:func:`write_viz_mcap`); each run gets a namespace ``NS`` (its label, or its mode
with ``+`` written ``_``: ``laser``, ``laser_mag``):

==================================  =============================  =====================================
topic                               type                           content
==================================  =============================  =====================================
``/NS/pose``                        geometry_msgs/msg/PoseStamped  the estimate in ``map``, every step
                                                                   (what ``evo_traj bag2`` and
                                                                   PlotJuggler read)
``/NS/odometry``                    nav_msgs/msg/Odometry          the same estimate, child frame
                                                                   ``NS/base_link``, twist = logged
                                                                   speed and turn rate
``/NS/path/segment_K``              nav_msgs/msg/Path              estimated trajectory of segment K
                                                                   (K = 1, 2, ...: a new path after
                                                                   every hijack, so no line joins the
                                                                   place the robot was carried from
                                                                   to where it was put down)
``/NS/map``                         nav_msgs/msg/OccupancyGrid     occupancy map as it grows (replayed,
                                                                   see :mod:`~magslam_warp.writers.replay`;
                                                                   0 free ... 100 occupied, -1 unknown)
``/NS/mag_map``                     nav_msgs/msg/OccupancyGrid     magnetic map for ROS tools: mean
                                                                   planar magnitude per cell scaled
                                                                   linearly to 0-100 over [lo, hi] of
                                                                   the final map (the metadata record
                                                                   ``magslam`` gives lo, hi, unit)
``/NS/mag_grid``                    foxglove_msgs/msg/Grid         the same magnetic map as float values
                                                                   (field ``magnitude``, sensor units,
                                                                   NaN unknown) with a viridis colour
                                                                   over [lo, hi] (fields ``red``,
                                                                   ``green``, ``blue``, ``alpha``; 0
                                                                   where unknown), cropped to the known
                                                                   cells
``/NS/particles``                   geometry_msgs/msg/PoseArray    the particle cloud after the step's
                                                                   resampling, every step, the uniform
                                                                   spread after a hijack and its
                                                                   collapse included (``clouds``, from
                                                                   :func:`~magslam_warp.run.particles.run_with_particles`);
                                                                   without ``clouds`` only where the
                                                                   engine kept them
                                                                   (``RunResult.snapshots``: iteration
                                                                   k >= 1 at the entry of the k-th
                                                                   resampling) and the one estimated
                                                                   pose elsewhere
``/NS/scan``                        sensor_msgs/msg/LaserScan      the step's scan in ``NS/base_link``
``/reference/pose``                 geometry_msgs/msg/PoseStamped  ground truth / reference pose in the
                                                                   map frame (when the recording has
                                                                   poses), every step it has one
``/reference/path/segment_K``       nav_msgs/msg/Path              the reference poses of segment K
``/tf``                             tf2_msgs/msg/TFMessage         ``map -> NS/odom -> NS/base_link``
                                                                   for every run, ``map -> ground_truth``
==================================  =============================  =====================================

``evo_traj bag2 FILE.mcap --all_topics`` reads every ``pose``/``odometry`` topic, and
``evo_ape bag2 FILE.mcap /reference/pose /laser_mag/pose`` compares a run with the reference
(the stamps are the same scan times; both already share the map frame).

Frames: ``map`` is the SLAM frame (the robot starts at (0, 0, 0)); ``NS/odom`` is the
dead-reckoning frame (restarted at every hijack, as the odometry knows nothing of the move), so
``map -> NS/odom`` is the correction ``estimate * odometry^-1``. Reference poses are moved into
the map frame by the rigid 2-D fit of the first run's estimate on its pre-hijack segment
(:func:`magslam_warp.evaluation.metrics.rigid_fit`), the same alignment the evaluation uses.

The maps and paths are the large messages (a path grows by a pose per step, so writing it at
every step costs bytes quadratic in the steps; the occupancy map of a building is some 10^5
cells). They are written every ``map_every`` steps, by default about once per second of
recording time (:data:`MAP_PERIOD_S`, the period at which Cartographer publishes its map), and
at the end of every path segment; every other channel keeps one message per step. Chunks are
large (:data:`CHUNK_BYTES`) so that zstd sees consecutive messages of a topic together: a growing
path or a slowly changing map repeats most of the previous message's bytes, which then cost
almost nothing. ``magslam-warp run datasets/hallway-elevator.txt --viz v.mcap`` (both modes,
2835 steps, default particles): 349 MB of messages in a 36.6 MB file with the default (a map
and a path every 12 steps), against 3350 MB of messages (52.7 MB file) with both at every step
(``--viz-map-every 1``, the earlier default); the particle clouds (96 MB) and the maps (200 MB)
are then most of it.

**Raw file** (:func:`write_raw_mcap`, for ``convert --foxglove``): ``/scan`` (LaserScan),
``/odom`` (Odometry: dead-reckoned pose in ``odom``, twist = logged speed and turn rate),
``/magnetic_field`` (MagneticField in tesla, scaled by :mod:`magslam_warp.ros2.magnetic` as every
writer scales it; an unknown unit as if microtesla, which the metadata record says), ``/ground_truth/pose`` (PoseStamped in
``world``, every step with a pose), ``/ground_truth/path/segment_K`` (Path in ``world``, a new one after each
hijack, at the interval of :func:`default_map_every`) and ``/tf`` (``odom -> base_link``; with poses also ``world -> ground_truth`` and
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
from magslam_warp.errors import MagslamError, os_failure
from magslam_warp.evaluation.frames import reference_in_slam_frame, run_hijack_entries
from magslam_warp.io import load_recording
from magslam_warp.recording import Recording, dead_reckon, wrap_angle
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
    "pose": "geometry_msgs/msg/PoseStamped",
    "fgrid": "foxglove_msgs/msg/Grid",
}
CHUNK_BYTES = 32 * 1024 * 1024
"""MCAP chunk size [bytes] of the written files (see the module docstring)."""
MAP_PERIOD_S = 1.0
"""Default interval [s] of recording time between map (and path) messages: Cartographer's
``occupancy_grid_publish_period_sec`` (GMapping's ``map_update_interval`` is 5 s)."""
_MAG_CELL = np.dtype([("magnitude", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")])
_MAG_FIELDS = [(name, _MAG_CELL.fields[name][1], cdr.NUMERIC_FLOAT32 if name == "magnitude" else cdr.NUMERIC_UINT8)
               for name in _MAG_CELL.names]


def _mag_colormap():
    """Viridis, the magnetic layer's colours (Matplotlib is imported on first use: a command that
    writes no magnetic layer, or none at all, never pays its ~0.3 s import)."""
    from matplotlib import colormaps              # deferred: heavy, see the docstring

    return colormaps["viridis"]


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


def default_map_every(recording: Recording, period_s: float = MAP_PERIOD_S) -> int:
    """Steps between map messages giving about one map per ``period_s`` of recording time.

    Uses the median time between steps, so a recording's gaps and bursts do not move it.
    """
    dt = np.diff(np.asarray(recording.time, dtype=np.float64))
    dt = dt[np.isfinite(dt) & (dt > 0)]
    if dt.size == 0:
        return 1
    return max(1, int(round(period_s / float(np.median(dt)))))


def _mag_grid_cells(mean: np.ndarray, lo: float, hi: float) -> tuple[int, int, np.ndarray]:
    """The known part of a magnetic map as ``foxglove_msgs/Grid`` cells: float magnitude + RGBA.

    Returns ``(row0, col0, cells)``: the bounding box of the known cells (one unknown cell when
    none is known) starting at grid cell (row0, col0); unknown cells hold NaN and alpha 0, known
    ones the viridis colour of the magnitude over [lo, hi].
    """
    known = np.isfinite(mean)
    if not known.any():
        cells = np.zeros((1, 1), _MAG_CELL)
        cells["magnitude"] = np.nan
        return 0, 0, cells
    rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
    box = mean[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    span = hi - lo if hi > lo else 1.0
    rgba = _mag_colormap()(np.clip((np.nan_to_num(box, nan=lo) - lo) / span, 0.0, 1.0), bytes=True)
    cells = np.zeros(box.shape, _MAG_CELL)
    cells["magnitude"] = box
    for k, name in enumerate(("red", "green", "blue")):
        cells[name] = rgba[..., k]
    cells["alpha"] = np.where(np.isfinite(box), 255, 0)
    return int(rows[0]), int(cols[0]), cells


def _odometry(recording: Recording, steps: np.ndarray, hijack_entries: Sequence[int]) -> np.ndarray:
    """Dead-reckoned poses along a schedule (the recording's odometry, as
    :meth:`Recording.dead_reckoning` composes it), restarted at (0, 0, 0) after each hijack."""
    restart = np.zeros(len(steps), bool)
    restart[[int(h) for h in hijack_entries if 0 <= int(h) < len(steps)]] = True
    return dead_reckon(recording.control[steps], None if recording.odometry is None else recording.odometry[steps],
                       restart)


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
        self.breaks = {h for h in hijacks if h > 0}   # entries that open a new path segment
        self.segment = 1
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

    def path_entry(self, out: "_Out", entry: int, stamp: int, pose, due: bool) -> None:
        """Append the pose to the path of its segment; write that path when ``due`` or at its end."""
        if entry in self.breaks and len(self.path):
            self.segment += 1
            self.path = cdr.PathEncoder("map")
        self.path.append(stamp, pose)
        if due or entry + 1 in self.breaks or entry == len(self.steps) - 1:
            out.write(f"/{self.ns}/path/segment_{self.segment}", "path", stamp, self.path.encode(stamp))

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


def write_viz_mcap(path: str | os.PathLike, recording: Recording, results, *, clouds=None,
                   map_every: int | None = None, replay_config: ReplayConfig | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   chunk_size: int = CHUNK_BYTES, metadata_extra: dict[str, str] | None = None) -> McapSummary:
    """Write a Foxglove MCAP showing one or more runs of the filter over time.

    Args:
        path: Output ``.mcap`` file (written atomically).
        recording: The recording the runs consumed.
        results: One ``RunResult`` or a sequence of them (``steps``, ``trajectory``,
            ``relocalizing``, ``snapshots``, ``grid``, ``mag_grid``, ``mag_map``, ``spec``).
        clouds: Per run, the particles (n, 3) after each schedule entry (None: the snapshots).
        map_every: Write the map and path topics every this many steps (and at the end of each
            path segment); None: :func:`default_map_every` (about one per second).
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
    if map_every is None:
        map_every = default_map_every(recording)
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
    # the reference jumps where the robot was carried: a new path segment after every hijack
    ref_breaks = {int(v) for v in recording.hijack_steps if v > 0}
    for s in streams:
        ref_breaks |= {int(s.steps[e]) for e in s.breaks}
    ref_segment = 1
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
        metadata[f"{s.ns}.path_segments"] = str(len(s.breaks) + 1)
    metadata.update({str(k): str(v) for k, v in (metadata_extra or {}).items()})
    with atomic_write(path, "wb") as fh:
        out = _Out(fh, chunk_size)
        for k, step in enumerate(steps):
            step = int(step)
            stamp = _stamp(recording.time[step])
            dt, speed, turn = (float(v) for v in recording.control[step])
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
                due = entry % map_every == 0
                if due or entry == len(s.steps) - 1:
                    g = s.occupancy.grid
                    out.write(f"/{s.ns}/map", "grid", stamp, cdr.occupancy_grid(
                        stamp, "map", float(g.cell_size), int(g.width), int(g.height),
                        (float(g.origin_x), float(g.origin_y)), s.occupancy.percent()))
                    if s.magnetic is not None:
                        mg, mean = s.magnetic.grid, s.magnetic.mean
                        out.write(f"/{s.ns}/mag_map", "grid", stamp, cdr.occupancy_grid(
                            stamp, "map", float(mg.cell_size), int(mg.width), int(mg.height),
                            (float(mg.origin_x), float(mg.origin_y)), _mag_percent(mean, *lo_hi[s.ns])))
                        row0, col0, cells = _mag_grid_cells(mean, *lo_hi[s.ns])
                        corner = (float(mg.origin_x) + col0 * float(mg.cell_size),
                                  float(mg.origin_y) + row0 * float(mg.cell_size))
                        out.write(f"/{s.ns}/mag_grid", "fgrid", stamp, cdr.foxglove_grid(
                            stamp, "map", corner, float(mg.cell_size), cells, _MAG_FIELDS))
                cloud = s.particles.get(entry)
                out.write(f"/{s.ns}/particles", "poses", stamp,
                          cdr.pose_array(stamp, "map", cloud if cloud is not None else np.array([pose])))
                out.write(f"/{s.ns}/pose", "pose", stamp, cdr.pose_stamped(stamp, "map", pose))
                out.write(f"/{s.ns}/odometry", "odom", stamp,
                          cdr.odometry(stamp, "map", f"{s.ns}/base_link", pose, speed, turn))
                s.path_entry(out, entry, stamp, pose, due)
                out.write(f"/{s.ns}/scan", "scan", stamp, cdr.laser_scan(
                    stamp, f"{s.ns}/base_link", scan_lo, scan_hi, scan_inc,
                    dt, recording.range_min, recording.range_max, recording.ranges[step]))
                odom = tuple(s.odom[entry])
                transforms.append((stamp, "map", f"{s.ns}/odom", _compose(pose, _inverse(odom))))
                transforms.append((stamp, f"{s.ns}/odom", f"{s.ns}/base_link", odom))
            if reference is not None:
                if step in ref_breaks and len(ref_path):
                    ref_segment += 1
                    ref_path = cdr.PathEncoder("map")
                if np.all(np.isfinite(reference[step])):
                    truth = tuple(float(v) for v in reference[step])
                    transforms.append((stamp, "map", "ground_truth", truth))
                    out.write("/reference/pose", "pose", stamp, cdr.pose_stamped(stamp, "map", truth))
                    ref_path.append(stamp, truth)
                ends = k == len(steps) - 1 or int(steps[k + 1]) in ref_breaks
                if len(ref_path) and (k % map_every == 0 or ends):
                    out.write(f"/reference/path/segment_{ref_segment}", "path", stamp, ref_path.encode(stamp))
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
    path_every = default_map_every(recording)
    segment = 1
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
                if recording.hijack[step] and step > 0 and len(truth_path):
                    segment += 1                                # the robot was carried: a new path
                    truth_path = cdr.PathEncoder("world")
                if have:
                    transforms.append((stamp, "world", "ground_truth", tuple(truth[step])))
                    out.write("/ground_truth/pose", "pose", stamp, cdr.pose_stamped(stamp, "world", truth[step]))
                    truth_path.append(stamp, truth[step])
                ends = step == recording.step_count - 1 or bool(recording.hijack[step + 1])
                if len(truth_path) and (step % path_every == 0 or ends):
                    out.write(f"/ground_truth/path/segment_{segment}", "path", stamp, truth_path.encode(stamp))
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
        raise os_failure(dst, exc) from None
