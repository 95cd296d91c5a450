"""Engine: one batch of filter runs on one device, advanced one schedule entry per step.

``Engine.__init__`` allocates every array; ``Engine.step`` is a fixed sequence of named launch
wrappers that read the entry index from a device counter, so the sequence is captured once as
four graphs (the prologue with and without the hijack reset, and the main step over every
particle slot or, outside every relocalisation window, over ``particle_count``'s: CUDA graphs on
the GPU, Warp's recorded launches on the CPU) and replayed. The host only
adds work it knows statically from the specs: fork copies at a fork's entry and particle
snapshots at the snapshot entries after each hijack. Results stay on the device until
:meth:`Engine.results` copies them back once.

One entry, per run:
  1. begin: flags (active, hijack reset, scored terms); a hijack resets the particles
     uniformly over the observed-free cells, yaw within the compass band (kernels.hijack), and
     starts K relocalisation entries (softer laser, rougher motion: see FilterConfig);
  2. motion (skipped on the reset entry); with the scan-matched proposal, where the recording's
     odometry fell silent (``Recording.unobserved_motion``), a correlative search over the window
     it leaves open moves the cloud (kernels.gapsearch), then each particle's hill climb
     (kernels.scanmatch), and where a run's scan then fits its map poorly, the loop-closure
     search (kernels.loopsearch); 3. laser score (ray cast fused with the beam score, or the matched
     likelihood) and magnetic likelihood; 4. combine + normalise (ESS); 5. estimate (weighted mean, spread);
  6. decide (relocalisation countdown, n_out, mapping, resampling); 7. prefix sum, sample,
     commit; 8. map update from the estimate (occupancy, then magnetic accumulate + local
     fill) unless relocalising; 9. record; 10. advance the entry counter.
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict

import numpy as np
import warp as wp

from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.fixed_map import FixedMaps, load_into_state
from magslam_warp.engine.grid import GridSpec, cast_range, grids_for
from magslam_warp.engine.odometry_sign import motion_recording
from magslam_warp.engine.reloc_search import GlobalSearch, search_bytes_per_run
from magslam_warp.engine.runs import ResolvedRun, RunResult, fork_depth, resolve_runs
from magslam_warp.errors import MagslamError
from magslam_warp.engine.state import (FilterState, RecordingArrays, RunArrays, allocate_state,
                                       bytes_per_run_for)
from magslam_warp.kernels.estimate import launch_estimate
from magslam_warp.kernels.gapsearch import GapSearchParams, gap_search_params, launch_gap_search
from magslam_warp.kernels.hijack import launch_hijack_reset
from magslam_warp.kernels.laser import LASER_MODELS, launch_laser_score
from magslam_warp.kernels.loopsearch import AGE_REFRESH_SCANS, launch_age_refresh, launch_loop_search
from magslam_warp.kernels.magnetic import launch_mag_accumulate, launch_mag_fill_local, launch_mag_likelihood
from magslam_warp.kernels.map_readback import bit_words, launch_occupied_bits
from magslam_warp.kernels.mapping import launch_scan_update
from magslam_warp.kernels.motion import MOTION_MODELS, launch_motion, launch_shift_along_heading
from magslam_warp.kernels.motion_prior import MOTION_BOUND_AXES, launch_prior_accumulate, launch_prior_anchor
from magslam_warp.kernels.motionsearch import MAX_TURN, launch_motion_merge, launch_motion_noise, launch_motion_search
from magslam_warp.kernels.odometry_noise import launch_odometry_noise_update
from magslam_warp.kernels.particle_maps import (launch_assign_maps, launch_best_map, launch_copy_maps,
                                                launch_fork_maps,
                                                launch_map_poses, launch_record_parents, launch_record_poses,
                                                launch_select_best, launch_track_best)
from magslam_warp.kernels.entry import (launch_advance, launch_begin_entry, launch_decide, launch_process_gate,
                                        launch_record, launch_reloc_travel)
from magslam_warp.kernels.scanmatch import (TABLE_KERNEL_SIZE, launch_match_table, launch_scan_match,
                                            scan_match_params)
from magslam_warp.kernels.resample import launch_commit, launch_prefix_sum, launch_sample, resampler_code
from magslam_warp.kernels.slab_copy import SlabPair, launch_copy_slabs, run_slabs, slab_groups
from magslam_warp.kernels.tiles import padded
from magslam_warp.kernels.weights import launch_combine, launch_normalize, launch_tempered
from magslam_warp.modes import MODE_BITS
from magslam_warp.recording import Recording

DEFAULT_SNAPSHOT_ITERATIONS = (0, 1, 2, 5, 10, 20, 40)
HIJACK_FREE_TRIES = 64
"""Rejection draws per particle for a free cell at a hijack reset (a miss keeps the last draw)."""


def snapshot_plan(run: ResolvedRun, iterations) -> list[tuple[int, int, int, int]]:
    """(hijack entry, iteration, entry taken, phase) of each snapshot of a run.

    Phase 0 is taken right after the reset, phase 1 after the entry's resampling; iteration k >= 1
    is taken after entry ``hijack + k - 1``. Snapshots that would fall past the schedule or after
    the next hijack are skipped.
    """
    hijacks = [int(e) for e in np.flatnonzero(run.hijack) if e > 0]
    plan = []
    for n, h in enumerate(hijacks):
        stop = hijacks[n + 1] if n + 1 < len(hijacks) else run.schedule.size
        for k in sorted(set(int(i) for i in iterations)):
            taken = h if k == 0 else h + k - 1
            if k >= 0 and taken < stop:
                plan.append((h, k, taken, 0 if k == 0 else 1))
    return plan


def compass_headings(recording: Recording) -> np.ndarray:
    """Compass heading [rad, clockwise] per step: the recording's, else atan2(By, Bx) of its magnetometer.

    A 3-axis magnetometer is a compass: in the body frame (x forward, y left) the horizontal field
    points at ``north azimuth - yaw``, so ``atan2(By, Bx)`` is the heading clockwise from magnetic
    north, the convention of the paper's CTRMAG compass field. Formats without a compass field
    (MCAP MagneticField, CARMEN) get it this way; NaN where neither exists. A magnetometer already
    rotated into the world frame (``metadata["mag_frame"] == "world"``, e.g. magnetic CSV) is no
    compass: NaN unless the recording has its own compass.
    """
    compass = np.asarray(recording.compass, np.float64)
    if recording.metadata.get("mag_frame") == "world":
        return compass.astype(np.float32)
    derived = np.arctan2(recording.mag[:, 1].astype(np.float64), recording.mag[:, 0].astype(np.float64))
    return np.where(np.isfinite(compass), compass, derived).astype(np.float32)


def storage_grids(recording: Recording, config: FilterConfig, device=None) -> tuple[GridSpec, GridSpec]:
    """The occupancy and magnetic grids the engine allocates for ``recording`` on ``device`` (None:
    the CPU; the odometry's signs are the device class's, :func:`~magslam_warp.engine.grid.grid_bounds`).

    A recording without a single magnetometer sample (CARMEN logs, laser-only data) can never
    write or read a magnetic map, so its magnetic grid is one cell at the grid origin: with a map
    per particle the full-size magnetic maps would cost a third of the run's memory for nothing.
    """
    grid, mag_grid = grids_for(recording, config, device)
    if not np.isfinite(recording.mag_planar).any():
        mag_grid = GridSpec(mag_grid.origin_x, mag_grid.origin_y, mag_grid.cell_size, 1, 1)
    return grid, mag_grid


def gap_search_for(recording: Recording, config: FilterConfig) -> GapSearchParams | None:
    """The odometry gap search's grid for ``recording``, or None where no step searches.

    A step searches where its unobserved motion exceeds one first climb step (``match_linear_step``
    in distance or ``match_angular_step`` in turn), with the scan-matched proposal, ``gap_search``
    on and a laser. The grid: x and y every two first climb steps, yaw every first climb step (see
    :mod:`magslam_warp.kernels.gapsearch`), sized for the recording's largest window.
    """
    if not (config.gap_search and config.proposal == "scanmatch" and recording.has_laser):
        return None
    u = recording.unobserved_motion
    searched = (u[:, 0] > config.match_linear_step) | (u[:, 1] > config.match_angular_step)
    if not searched.any():
        return None
    return gap_search_params(linear_step=2 * config.match_linear_step, angular_step=config.match_angular_step,
                             max_shift=config.gap_max_shift, max_distance=float(u[searched, 0].max()),
                             max_turn=float(u[searched, 1].max()))


def loop_search_for(recording: Recording, config: FilterConfig) -> GapSearchParams | None:
    """The loop-closure search's grid for ``recording`` (kernels.loopsearch), or None where it is off.

    With the scan-matched proposal, ``loop_search`` on and a laser: the odometry gap search's grid
    (x, y every two first climb steps, yaw every first climb step) over ``loop_shift`` [m] and
    ``loop_turn`` [rad].
    """
    if not (config.loop_search and config.proposal == "scanmatch" and recording.has_laser):
        return None
    return gap_search_params(linear_step=2 * config.match_linear_step, angular_step=config.match_angular_step,
                             max_shift=config.loop_shift, max_distance=config.loop_shift,
                             max_turn=config.loop_turn)


def motion_search_for(recording: Recording, config: FilterConfig) -> GapSearchParams | None:
    """The motion search's grid (kernels.motionsearch), or None where it is off.

    With the scan-matched proposal, its motion bound, ``motion_search`` on and a laser: the odometry
    gap search's grid (x, y every two first climb steps, yaw every first climb step) over at most
    ``gap_max_shift`` [m] and a quarter turn.
    """
    if not (config.motion_search and config.proposal == "scanmatch" and config.match_motion_bound > 0
            and recording.has_laser):
        return None
    return gap_search_params(linear_step=2 * config.match_linear_step, angular_step=config.match_angular_step,
                             max_shift=config.gap_max_shift, max_distance=config.gap_max_shift, max_turn=MAX_TURN)


def keeps_wall_ages(recording: Recording, config: FilterConfig) -> bool:
    """Whether the maps keep each wall's age (kernels.mapping): the loop search scores only walls
    older than ``loop_settle`` scans, with a map per particle (``FilterConfig.loop_settle``)."""
    return (loop_search_for(recording, config) is not None and config.loop_settle > 0
            and config.map_design == "particle")


def search_slots(params: GapSearchParams | None) -> int:
    """Scratch slots (yaw x y rows) of a correlative search's grid; 1 where it is off."""
    return 1 if params is None else params.yaw_slots * params.row_slots


def ray_casts(config: FilterConfig, fixed_maps: FixedMaps | None = None) -> bool:
    """Whether the engine keeps the ray cast's byte grids: the laser score casts rays on them
    (proposal ``"none"``); the scan-matched proposal reads the log-odds instead, so they would be
    written and copied and never read (a fifth of a map's bytes). Saved maps load them anyway."""
    return config.proposal != "scanmatch" or fixed_maps is not None


def uses_match_table(config: FilterConfig, fixed_maps: FixedMaps | None = None) -> bool:
    """Whether the engine keeps the scan matcher's match table per run (kernels.scanmatch).

    With the scan-matched proposal and ``reloc_scan_match`` False a relocalising run scores its
    whole cloud (3000 particles) at every scan against the one map they share, which nobody writes
    until the relocalisation ends: the table, built once at the hijack, answers each beam's window
    search with one read instead of up to 27, bit for bit the same terms (14.5 -> 3.3 us a particle
    on a mid-run state of hallway-elevator, CPU). GMapping's window (``match_kernel_size`` 1) only;
    not on saved maps.
    """
    return (config.proposal == "scanmatch" and not config.reloc_scan_match and fixed_maps is None
            and config.match_kernel_size == TABLE_KERNEL_SIZE)


def bytes_per_run(recording: Recording, config: FilterConfig, entries: int | None = None,
                  snapshot_iterations=DEFAULT_SNAPSHOT_ITERATIONS, device=None) -> int:
    """Device memory [bytes] one run of ``recording`` on ``device`` needs (``entries`` defaults to
    its step count; ``device`` None: the CPU's grid, :func:`storage_grids`)."""
    grid, mag_grid = storage_grids(recording, config, device)
    entries = recording.step_count if entries is None else int(entries)
    hijacks = int(np.count_nonzero(recording.hijack[1:])) + 1
    motion = motion_search_for(recording, config)
    slots = (search_slots(gap_search_for(recording, config)) + search_slots(loop_search_for(recording, config))
             + search_slots(motion))
    return bytes_per_run_for(padded(config.hijack_particle_count), grid, mag_grid, entries,
                             hijacks * len(tuple(snapshot_iterations)), config.maps_per_run,
                             config.map_design == "particle", slots,
                             uses_match_table(config), ray_casts(config),
                             loop_map=loop_search_for(recording, config) is not None,
                             loop_ages=keeps_wall_ages(recording, config),
                             motion_search=motion is not None) + search_bytes_per_run(grid, config)


class Engine:
    """A batch of runs of one recording on one device.

    Args:
        recording: The recording every run consumes.
        config: Filter configuration.
        runs: The runs; forks must come with their parents.
        device: A Warp device name (``"cpu"``, ``"cuda:0"``).
        snapshot_iterations: Iterations after each hijack at which particles are kept.
        keep_maps: Copy the final maps into the results.
        fixed_maps: Localize on these maps instead of mapping (:mod:`magslam_warp.engine.fixed_map`):
            their grids replace the recording's, the map update never runs, the compass is not
            used (its offset to the map frame is unknown) and every run starts at the maps'
            start pose or with the uniform hijack reset over the mapped free cells.
    """

    def __init__(self, recording: Recording, config: FilterConfig, runs, *, device: str = "cpu",
                 snapshot_iterations=DEFAULT_SNAPSHOT_ITERATIONS, keep_maps: bool = False,
                 resolved: list[ResolvedRun] | None = None, fixed_maps: FixedMaps | None = None):
        self.device = wp.get_device(device)
        # the odometry the filter composes: the scans' signs where it has none (odometry_sign "auto"),
        # scored on this device the first time a recording comes
        recording = motion_recording(recording, config, self.device)
        self.recording = recording
        self.config = config
        self.keep_maps = keep_maps
        self.runs = resolved if resolved is not None else resolve_runs(recording, list(runs))
        self.fixed_maps = fixed_maps
        if fixed_maps is not None and config.map_design == "particle":
            raise MagslamError("localize: a saved map is shared by every particle and never written; "
                               "use map_design 'shared'")
        self.grid, self.mag_grid = (storage_grids(recording, config, self.device) if fixed_maps is None
                                    else (fixed_maps.grid, fixed_maps.mag_grid))
        self.max_range = cast_range(recording, config)
        self.run_count = len(self.runs)
        self.entries = max(r.schedule.size for r in self.runs)
        self.slots = padded(config.hijack_particle_count)
        self.laser_model = LASER_MODELS[config.laser_model]
        self.scheme = resampler_code(config.resampler)
        self.entry_index = 0
        self.compass = compass_headings(recording)
        self._plan_host_work(snapshot_iterations)
        self.static = self._upload_runs()
        self.data = self._upload_recording()
        self.per_particle = config.map_design == "particle"
        self.maps_per_run = config.maps_per_run
        self.motion_model = MOTION_MODELS[config.motion_model]
        self.scan_match = config.proposal == "scanmatch"
        usable = recording.range_max if config.usable_range <= 0 else min(config.usable_range, recording.range_max)
        self.match_params = scan_match_params(
            occupied_threshold=config.occupied_threshold, usable_range=usable, range_min=recording.range_min,
            range_max=recording.range_max, kernel_size=config.match_kernel_size,
            score_sigma=config.match_score_sigma, likelihood_sigma=config.match_likelihood_sigma,
            beam_skip=config.match_beam_skip, linear_step=config.match_linear_step,
            angular_step=config.match_angular_step, iterations=config.match_iterations,
            minimum_score=config.match_minimum_score, motion_bound=config.match_motion_bound,
            bound_axes=MOTION_BOUND_AXES[config.match_motion_bound_axes],
            degeneracy=config.match_degeneracy, laser_offset=recording.laser_offset)
        self.motion_bound = self.scan_match and config.match_motion_bound > 0
        self.motion_weight = self.motion_bound and config.match_motion_weight
        self.learn_noise = (self.motion_bound and config.motion_model == "odometry"
                            and config.odom_noise_prior > 0)
        self.gap_params = gap_search_for(recording, config)
        gap_slots = (1, 1) if self.gap_params is None else (self.gap_params.yaw_slots, self.gap_params.row_slots)
        self.loop_params = loop_search_for(recording, config)
        loop_slots = (1, 1) if self.loop_params is None else (self.loop_params.yaw_slots, self.loop_params.row_slots)
        self.motion_params = motion_search_for(recording, config) if self.scan_match else None
        motion_slots = (None if self.motion_params is None
                        else (self.motion_params.yaw_slots, self.motion_params.row_slots))
        self.geometry = self.grid.geometry()
        self.mag_geometry = self.mag_grid.geometry()
        self.mag_ratio = self.grid.cell_size / self.mag_grid.cell_size
        self.match_table = self.scan_match and uses_match_table(config, fixed_maps)
        self.ray_cast = ray_casts(config, fixed_maps)
        self.state: FilterState = allocate_state(self.run_count, self.slots, self.entries, self.grid,
                                                 self.mag_grid, len(self.snapshot_slots), config.particle_count,
                                                 self.device, maps_per_run=self.maps_per_run,
                                                 history=self.per_particle, gap_slots=gap_slots,
                                                 match_table=self.match_table,
                                                 ray_cast=self.ray_cast, loop_slots=loop_slots,
                                                 loop_map=self.loop_params is not None,
                                                 loop_ages=keeps_wall_ages(recording, config),
                                                 motion_slots=motion_slots)
        self.age_refresh_entries = AGE_REFRESH_SCANS
        self._plan_copies()
        self._plan_tables()
        self._plan_match_width()
        self._plan_global_search()
        if fixed_maps is not None:
            self._start_on_fixed_maps()
        # The step is captured on both devices: a CUDA graph on the GPU, and on the CPU Warp's
        # recorded launch list (Warp >= 1.13), replayed in C++ without packing every launch's
        # arguments in Python again (an eighth of a CPU sweep's time). Same kernels in the same
        # order on the same arrays: the results are bit-identical to the uncaptured step.
        self._graphs = None
        if config.graph:
            self._graphs = (self._capture(lambda t: self._prologue(t, True)),
                            self._capture(lambda t: self._prologue(t, False)),
                            self._capture(lambda t: self._main(t, True)),
                            self._capture(lambda t: self._main(t, False)))

    # --- set-up --------------------------------------------------------------------------
    def _plan_host_work(self, snapshot_iterations) -> None:
        self.forks_at: dict[int, list[tuple[int, int]]] = defaultdict(list)
        order = sorted(range(self.run_count), key=lambda i: fork_depth(self.runs, i))
        for i in order:
            spec = self.runs[i].spec
            if spec.fork_of is not None:
                self.forks_at[spec.fork_at].append((spec.fork_of, i))
        self.snapshot_slots: list[tuple[int, int, int]] = []   # (run, hijack entry, iteration)
        self.snapshots_at: dict[tuple[int, int], list[tuple[int, int]]] = defaultdict(list)
        for i, run in enumerate(self.runs):
            start = run.spec.fork_at if run.spec.fork_of is not None else 0
            for h, k, taken, phase in snapshot_plan(run, snapshot_iterations):
                if taken >= start:
                    self.snapshots_at[(taken, phase)].append((i, len(self.snapshot_slots)))
                    self.snapshot_slots.append((i, h, k))

    def _plan_copies(self) -> None:
        """The host-scheduled copies of each entry as device index arrays, and the arrays' slabs
        (:mod:`~magslam_warp.kernels.slab_copy`): an entry's forks (source runs, destination runs:
        every forked array's run slab) and its particle snapshots (runs, snapshot slots: the cloud
        and its count) are copied in one launch per unit group each, not one copy per array and
        fork or snapshot (tens of microseconds of Python each; about 200 forks at one entry of a
        large sweep batch, and their snapshots at the same iterations after it).

        A fork whose parent forks at the same entry copies from that parent's own source: the
        sequential copies (parents first) would have given the parent that source's state, inside
        the maps' known boxes too (a fork's maps are blank before its fork entry), so the result
        is the same and no destination of a launch is also its source.
        """
        self._fork_runs: dict[int, tuple[wp.array, wp.array]] = {}
        for e, pairs in self.forks_at.items():
            forked_here = {child: parent for parent, child in pairs}
            sources = []
            for parent, _ in pairs:
                while parent in forked_here:
                    parent = forked_here[parent]
                sources.append(parent)
            self._fork_runs[e] = (self._indices(sources), self._indices([c for _, c in pairs]))
        skip = FilterState.MAPS if self.per_particle else ()
        s = self.state
        self._fork_slabs = (slab_groups(run_slabs([getattr(s, n) for n in FilterState.FORKED if n not in skip],
                                                  self.run_count),
                                        max_copies=max(map(len, self.forks_at.values())), device=self.device)
                            if self.forks_at else [])
        self._snapshot_copies = {key: (self._indices([r for r, _ in todo]), self._indices([k for _, k in todo]))
                                 for key, todo in self.snapshots_at.items() if todo}
        rows = s.particles.strides[0]
        self._snapshot_slabs = (slab_groups([SlabPair(s.particles, s.snapshots, rows, s.snapshots.strides[0], rows),
                                             SlabPair(s.n_active, s.snapshot_counts, 4, 4, 4)],
                                            max_copies=max(map(len, self.snapshots_at.values())), device=self.device)
                                if self._snapshot_copies else [])

    def _indices(self, values) -> wp.array:
        return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=self.device)

    def _plan_tables(self) -> None:
        """The entries at which runs (re)build their match table, with a device flag array each:
        a hijack reset's entry (its cloud relocalises on the best map), and a fork's entry (the
        fork may inherit a relocalisation; its parent's table is not copied)."""
        self.tables_at: dict[int, wp.array] = {}
        if not self.match_table:
            return
        flags: dict[int, np.ndarray] = {}
        for i, run in enumerate(self.runs):
            start = run.spec.fork_at if run.spec.fork_of is not None else 0
            entries = [int(e) for e in np.flatnonzero(run.hijack) if start <= e < run.schedule.size and e > 0]
            if run.spec.fork_of is not None:
                entries.append(int(start))
            for e in entries:
                flags.setdefault(e, np.zeros(self.run_count, np.int32))[i] = 1
        self.tables_at = {e: wp.array(f, dtype=wp.int32, device=self.device) for e, f in flags.items()}

    def _plan_global_search(self) -> None:
        """The entries at which runs reset after a hijack, with a device flag array each, and the
        global search's arrays (``FilterConfig.reloc_global_search``; never on saved maps)."""
        self.global_search: GlobalSearch | None = None
        self.search_at: dict[int, wp.array] = {}
        c, rec = self.config, self.recording
        if not c.reloc_global_search or self.fixed_maps is not None or not rec.has_laser:
            return
        flags: dict[int, np.ndarray] = {}
        for i, run in enumerate(self.runs):
            start = run.spec.fork_at if run.spec.fork_of is not None else 0
            for e in np.flatnonzero(run.hijack):
                if 0 < e < run.schedule.size and e >= start:
                    flags.setdefault(int(e), np.zeros(self.run_count, np.int32))[i] = 1
        if not flags:
            return
        self.search_at = {e: wp.array(f, dtype=wp.int32, device=self.device) for e, f in flags.items()}
        self.global_search = GlobalSearch(c, self.grid, self.mag_grid, self.run_count, scan_match=self.scan_match,
                                          match_params=self.match_params, cast_range=self.max_range,
                                          beams=rec.ranges.shape[1], range_min=rec.range_min,
                                          range_max=rec.range_max, laser_offset=rec.laser_offset,
                                          device=self.device)

    def _search(self, e: int, timings) -> None:
        search = self.search_at.get(e)
        if search is None:
            return
        with self._stage(timings, "global_search"):
            self.global_search.run(search, self.state, self.static, self.data, maps_per_run=self.maps_per_run)

    def _build_tables(self, e: int, timings) -> None:
        build = self.tables_at.get(e)
        if build is None:
            return
        s = self.state
        with self._stage(timings, "match_table"):
            launch_match_table(build, s.map_index, s.occupancy, s.bbox, s.match_table, grid=self.geometry,
                               params=self.match_params, maps_per_run=self.maps_per_run, device=self.device)

    def _upload_runs(self) -> RunArrays:
        r, t = self.run_count, self.entries
        schedule = np.zeros((r, t), np.int32)
        hijack = np.zeros((r, t), np.int32)
        offset = np.full(r, np.nan, np.float32)
        for i, run in enumerate(self.runs):
            schedule[i, :run.schedule.size] = run.schedule
            hijack[i, :run.hijack.size] = run.hijack
            heading = -self.compass[run.schedule[0]]
            if self.config.compass_error > 0 and np.isfinite(heading) and self.fixed_maps is None:
                offset[i] = heading
        d = self.device

        def arr(values, dtype=wp.int32):
            return wp.array(np.asarray(values), dtype=dtype, device=d)

        return RunArrays(
            seeds=arr([int(run.spec.seed) for run in self.runs]),
            mode=arr([MODE_BITS[run.spec.mode] for run in self.runs]),
            length=arr([run.schedule.size for run in self.runs]),
            start=arr([run.spec.fork_at if run.spec.fork_of is not None else 0 for run in self.runs]),
            schedule=arr(schedule), hijack=arr(hijack), compass_offset=arr(offset, wp.float32))

    def _upload_recording(self) -> RecordingArrays:
        rec, d = self.recording, self.device
        return RecordingArrays(
            ranges=wp.array(rec.ranges, dtype=wp.float32, device=d),
            beam_angles=wp.array(rec.beam_angles, dtype=wp.float32, device=d),
            # (dt, speed, turn rate), and the odometry's exact increment (dx, dy, dyaw) where the reader
            # kept it and exact_odometry asks for it; else the kernels take the arc
            # (kernels/motion.py odometry_increment)
            control=wp.array(np.column_stack([rec.control, rec.odometry])
                             if rec.odometry is not None and self.config.exact_odometry else rec.control,
                             dtype=wp.float32, device=d),
            # a compass heading turns clockwise; yaw turns counter-clockwise
            compass=wp.array(-self.compass, dtype=wp.float32, device=d),
            mag_planar=wp.array(rec.mag_planar, dtype=wp.float32, device=d),
            unobserved=wp.array(rec.unobserved_motion, dtype=wp.vec2, device=d),
            loop_window=wp.array(np.tile(np.array([[self.config.loop_shift, self.config.loop_turn]], np.float32),
                                         (rec.step_count, 1)) if self.config.loop_search
                                 else np.zeros((1, 2), np.float32), dtype=wp.vec2, device=d))

    def _start_on_fixed_maps(self) -> None:
        """Load the fixed maps into every run; without a start pose, reset every run uniformly."""
        s, st, c, g, d = self.state, self.static, self.config, self.grid, self.device
        load_into_state(s, self.fixed_maps, self.run_count, c, d)
        if self.fixed_maps.start is not None:
            return
        s.reset.fill_(1)
        launch_hijack_reset(s.reset, s.bbox, st.seeds, s.entry, s.occupancy, st.schedule, self.data.compass,
                            st.compass_offset, s.particles, s.carry, s.n_active, s.reloc_left,
                            geometry=g.geometry(), free_threshold=c.hijack_free_threshold, tries=HIJACK_FREE_TRIES,
                            yaw_half_width=c.compass_error, hijack_count=c.hijack_particle_count,
                            particle_count=c.particle_count, reloc_iterations=c.reloc_iterations, device=d)
        s.reset.zero_()

    def _capture(self, body):
        with wp.ScopedCapture(device=self.device) as capture:
            body(None)
        return capture.graph

    # --- the step ------------------------------------------------------------------------
    def _stage(self, timings, name):
        if timings is None:
            return contextlib.nullcontext()
        return _Timed(timings, name, self.device)

    def _prologue(self, timings, reset: bool = True) -> None:
        """Flags, hijack resets and the process gate of the entry; without ``reset`` (an entry at
        which no run is reset, :meth:`_plan_match_width`) the reset, which would do nothing, is
        not launched."""
        s, st, c, g, d = self.state, self.static, self.config, self.grid, self.device
        with self._stage(timings, "begin"):
            launch_begin_entry(s.entry, st.length, st.start, st.hijack, st.mode, s.active, s.reset, s.moving,
                               s.laser_on, s.mag_on, device=d)
        with self._stage(timings, "hijack"):
            if self.per_particle and reset:
                launch_best_map(s.best, s.map_index, s.map_slot, device=d)
            if reset:
                launch_hijack_reset(s.reset, s.bbox, st.seeds, s.entry, s.occupancy, st.schedule, self.data.compass,
                                    st.compass_offset, s.particles, s.carry, s.n_active, s.reloc_left,
                                    geometry=g.geometry(), free_threshold=c.hijack_free_threshold,
                                    tries=HIJACK_FREE_TRIES, yaw_half_width=c.compass_error,
                                    hijack_count=c.hijack_particle_count, particle_count=c.particle_count,
                                    reloc_iterations=c.reloc_iterations, map_slot=s.map_slot, map_index=s.map_index,
                                    maps_per_run=self.maps_per_run, device=d)
            launch_reloc_travel(s.entry, s.active, s.reset, s.reloc_left, st.schedule, self.data.control,
                                s.reloc_travel, device=d)
            launch_process_gate(s.entry, s.active, s.reset, s.reloc_left, st.schedule, self.data.control, s.travel,
                                s.laser_on, s.mag_on, s.process, self.data.unobserved, s.search,
                                linear_update=c.linear_update, angular_update=c.angular_update,
                                gap_linear=c.match_linear_step if self.gap_params is not None else 0.0,
                                gap_angular=c.match_angular_step if self.gap_params is not None else 0.0, device=d)

    def _plan_match_width(self) -> None:
        """The entries at which some run may hold more than ``particle_count`` particles, and those
        at which some run is reset.

        A run holds the hijack count from its reset until its relocalisation ends, at most
        ``reloc_iterations`` processed entries later (every relocalising entry is processed); a fork
        inherits its parent's (and its parent's window covers it), a start on saved maps relocalises
        from entry 0. Elsewhere every run holds at most ``particle_count`` particles, and every
        per-particle launch of the main step (motion, scan matcher, laser and magnetic scores,
        weights, resampling, map poses) runs over those slots only (``match_slots``, padded to the
        tile: the tiled reductions read up to it): on the CPU the ~3000 idle slots a run cost as
        much as the work, on a GPU they are 12x the threads. Every such kernel does nothing past a
        run's active count or writes a constant that no launch reads before a wide entry writes it
        again, so both launches give the same results. A reset happens where a run's hijack flag is
        set inside its schedule (``begin_entry``); at every other entry the reset kernel, which
        would do nothing, is left out of the step.
        """
        self.match_slots = min(self.slots, padded(self.config.particle_count))
        wide: set[int] = set()
        resets: set[int] = set()
        k = int(self.config.reloc_iterations)
        starts = [0] if self.fixed_maps is not None else []
        for run in self.runs:
            hijacks = [int(e) for e in np.flatnonzero(run.hijack) if e > 0]
            for h in hijacks + starts:
                wide.update(range(h, h + k + 1))
            start = run.spec.fork_at if run.spec.fork_of is not None else 0
            resets.update(h for h in hijacks if start <= h < run.schedule.size)
        self.wide_entries = frozenset(wide)
        self.reset_entries = frozenset(resets)

    def _main(self, timings, wide: bool = True) -> None:
        s, st, rd, c, mg, d = self.state, self.static, self.data, self.config, self.mag_grid, self.device
        slots = None if wide else self.match_slots
        with self._stage(timings, "motion"):
            launch_motion(s.particles, s.n_active, s.moving, s.reloc_left, st.seeds, st.schedule, s.entry,
                          rd.control, rd.compass, st.compass_offset, speed_error=c.speed_error,
                          speed_error_ratio=c.speed_error_ratio, turn_rate_error=c.turn_rate_error,
                          turn_rate_error_ratio=c.turn_rate_error_ratio, reloc_noise_scale=c.reloc_noise_scale,
                          compass_error=c.compass_error, model=self.motion_model, srr=c.odom_srr, srt=c.odom_srt,
                          str_=c.odom_str, stt=c.odom_stt, slots=slots, heading_scale=s.odom_scale, device=d)
        if self.motion_bound:
            with self._stage(timings, "motion_prior"):
                launch_prior_accumulate(s.entry, s.moving, s.reloc_left, s.search, st.schedule, rd.control,
                                        s.prior_delta, s.prior_cov, s.prior_on, model=self.motion_model,
                                        speed_error=c.speed_error, speed_error_ratio=c.speed_error_ratio,
                                        turn_rate_error=c.turn_rate_error,
                                        turn_rate_error_ratio=c.turn_rate_error_ratio,
                                        reloc_noise_scale=c.reloc_noise_scale, srr=c.odom_srr, srt=c.odom_srt,
                                        str_=c.odom_str, stt=c.odom_stt, device=d)
        m = self.maps_per_run
        offset = self.recording.laser_offset
        if offset != 0.0:   # the laser sees from ahead of (or behind) the robot centre
            launch_shift_along_heading(s.particles, s.particles, distance=offset, slots=slots, device=d)
        if self.gap_params is not None:
            with self._stage(timings, "gapsearch"):
                launch_gap_search(s.search, s.n_active, s.carry, s.particles, s.map_index,
                                  s.occupancy, rd.unobserved, st.schedule,
                                  s.entry, rd.ranges, rd.beam_angles, s.gap_center, s.gap_row, s.gap_score,
                                  s.gap_pose, s.gap_found, grid=self.geometry, params=self.match_params,
                                  search_params=self.gap_params, maps_per_run=m, device=d, known_box=s.bbox)
        if self.scan_match:
            with self._stage(timings, "scanmatch"):
                launch_scan_match(s.particles, s.n_active, s.laser_on, s.map_index,
                                  s.occupancy, rd.ranges, rd.beam_angles,
                                  st.schedule, s.entry, s.particles, s.match_score, s.match_loglik, s.match_beams,
                                  grid=self.geometry, params=self.match_params, maps_per_run=m, device=d,
                                  reloc_left=s.reloc_left, climb_relocalizing=c.reloc_scan_match,
                                  table=s.match_table if self.match_table else None,
                                  relocalizing_scores=False, slots=slots,
                                  prior=(s.prior_on, s.prior_anchor, s.prior_delta, s.prior_cov),
                                  prior_distance=s.prior_distance)
                if self.motion_params is not None:
                    self._motion_search(slots)
                launch_tempered(s.match_loglik, s.laser_on, s.n_active, s.reloc_left, s.logw_laser,
                                temperature=c.match_gain * c.particle_count,
                                prior_distance=s.prior_distance if self.motion_weight else None,
                                reloc_temperature_scale=c.reloc_temperature_scale, slots=slots, device=d)
            if self.loop_params is not None:
                launch_loop_search(s.laser_on, s.reloc_left, s.search, s.n_active, s.match_score, s.particles,
                                   s.map_index, s.occupancy, rd.loop_window,
                                   st.schedule, s.entry, rd.ranges, rd.beam_angles, s.loop_search, s.gap_center,
                                   s.gap_row, s.loop_near, s.loop_misfit, s.loop_score, s.loop_pose, s.loop_found,
                                   s.loop_closures, s.loop_clock, s.loop_since, s.loop_map,
                                   s.loop_rows, s.cast, s.bbox, grid=self.geometry,
                                   params=self.match_params, search_params=self.loop_params, trigger=c.loop_trigger,
                                   margin=c.loop_margin, settle=c.loop_settle, forget=c.loop_forget,
                                   maps_per_run=m, device=d)
        else:
            self._laser_score(timings, slots)
        if offset != 0.0:
            launch_shift_along_heading(s.particles, s.particles, distance=-offset, slots=slots, device=d)
        self._main_rest(timings, slots)

    def _motion_search(self, slots: int | None) -> None:
        """Where a run's climbed scan fits poorly: the motion search (kernels.motionsearch), the moved
        runs' second climb (unbounded: the window was the support) and the learned variance model."""
        s, st, rd, c, d = self.state, self.static, self.data, self.config, self.device
        m = self.maps_per_run
        occupancy = s.occupancy
        launch_motion_search(s.laser_on, s.prior_on, s.reloc_left, s.n_active, s.match_score, s.particles,
                             s.map_index, occupancy, st.schedule, s.entry, rd.ranges, rd.beam_angles, s.prior_anchor,
                             s.prior_delta, s.prior_cov, s.motion_noise, s.motion_search, s.motion_center,
                             s.motion_climbed, s.motion_row, s.motion_near, s.motion_window, s.motion_score,
                             s.motion_pose, s.motion_found, s.motion_moved, s.motion_moves, s.bbox,
                             grid=self.geometry, params=self.match_params, search_params=self.motion_params,
                             k=c.match_motion_bound, trigger=c.loop_trigger, margin=c.loop_margin,
                             max_shift=c.gap_max_shift, maps_per_run=m, device=d)
        launch_scan_match(s.particles, s.n_active, s.motion_moved, s.map_index, occupancy, rd.ranges, rd.beam_angles,
                          st.schedule, s.entry, s.particles, s.motion_climb_score, s.motion_climb_loglik,
                          s.motion_climb_beams, grid=self.geometry, params=self.match_params, maps_per_run=m,
                          device=d, reloc_left=s.reloc_left, climb_relocalizing=c.reloc_scan_match,
                          table=s.match_table if self.match_table else None, relocalizing_scores=False,
                          slots=slots, prior_distance=s.motion_climb_distance)
        launch_motion_merge(s.motion_moved, s.n_active, s.motion_climb_score, s.motion_climb_loglik,
                            s.motion_climb_beams, s.match_score, s.match_loglik, s.match_beams, s.prior_distance,
                            device=d)
        launch_motion_noise(s.laser_on, s.prior_on, s.reloc_left, s.n_active, s.match_score, s.particles,
                            s.prior_anchor, s.prior_delta, s.motion_error, s.motion_noise, s.motion_count,
                            params=self.match_params, prior_count=c.motion_search_prior, srr=c.odom_srr,
                            srt=c.odom_srt, str_=c.odom_str, stt=c.odom_stt, device=d)

    def _laser_score(self, timings, slots: int | None = None) -> None:
        s, st, rd, c, d = self.state, self.static, self.data, self.config, self.device
        geo = self.geometry
        m = self.maps_per_run
        with self._stage(timings, "laser"):
            launch_laser_score(s.particles, s.n_active, s.laser_on, s.cast, s.map_index, rd.ranges, rd.beam_angles, st.schedule,
                               s.entry, s.reloc_left, s.logw_laser, reloc_temperature_scale=c.reloc_temperature_scale,
                               reloc_tolerance=c.reloc_laser_tolerance, geometry=geo, beam_stride=c.beam_stride,
                               max_range=self.max_range, range_max=self.recording.range_max, model=self.laser_model,
                               tolerance=c.laser_tolerance,
                               temperature=c.laser_temperature if self.laser_model == 0 else c.beam_temperature,
                               sigma_hit=c.beam_sigma, lambda_short=c.beam_lambda_short, z_hit=c.beam_z_hit,
                               z_short=c.beam_z_short, z_max=c.beam_z_max, z_rand=c.beam_z_rand, maps_per_run=m,
                               slots=slots, device=d)

    def _main_rest(self, timings, slots: int | None = None) -> None:
        s, st, rd, c, g, mg, d = self.state, self.static, self.data, self.config, self.grid, self.mag_grid, self.device
        geo, mag_geo = self.geometry, self.mag_geometry
        m = self.maps_per_run
        with self._stage(timings, "mag"):
            launch_mag_likelihood(s.particles, s.n_active, s.mag_on, st.schedule, s.entry, rd.mag_planar, s.mag_fill,
                                  s.logw_mag, geometry=mag_geo, sigma=c.mag_sigma, unknown_score=c.mag_unknown_score,
                                  map_index=s.map_index, maps_per_run=m, relocalizing=s.reloc_left,
                                  reloc_temperature_scale=c.reloc_mag_temperature_scale, slots=slots, device=d)
        with self._stage(timings, "weights"):
            launch_combine(s.logw_laser, s.logw_mag, s.carry, s.n_active, s.active, s.logw, slots=slots, device=d)
            launch_normalize(s.logw, s.n_active, s.active, s.w, s.log_max, s.w_sum, s.ess, device=d)
            if self.per_particle:
                launch_select_best(s.logw, s.n_active, s.active, s.best, device=d)
            if self.learn_noise:
                launch_odometry_noise_update(s.process, s.laser_on, s.prior_on, s.search, s.loop_search,
                                             s.reloc_left, s.n_active, s.logw, s.particles, s.prior_anchor,
                                             s.prior_delta, s.prior_cov, s.odom_scale, s.odom_error, s.odom_count,
                                             prior_count=c.odom_noise_prior, device=d)
        with self._stage(timings, "estimate"):
            launch_estimate(s.particles, s.w, s.n_active, s.active, s.estimate, s.spread, device=d)
            if self.per_particle:
                launch_record_poses(s.entry, s.active, s.particles, s.n_active, s.estimate, s.best, s.hist_pose,
                                    s.best_log, maps_per_run=m, device=d)
            launch_decide(s.active, s.process, s.ess, s.spread, s.n_active, s.reloc_left, s.n_out, s.mapping, s.resampling,
                          s.relocalizing, particle_count=c.particle_count, resample_ess_ratio=c.resample_ess_ratio,
                          convergence_spread=c.reloc_convergence_spread,
                          convergence_left=c.reloc_iterations - c.reloc_min_iterations,
                          reloc_resample_ess_ratio=c.reloc_resample_ess_ratio, reloc_travel=s.reloc_travel,
                          min_travel=c.reloc_min_travel, min_turn=c.reloc_min_turn, device=d)
        with self._stage(timings, "resample"):
            launch_prefix_sum(s.w, s.n_active, s.resampling, s.cdf, device=d)
            launch_sample(s.particles, s.cdf, s.n_active, s.n_out, s.resampling, st.seeds, s.entry, s.parents,
                          s.resampled, scheme=self.scheme, slots=slots, device=d)
            if self.per_particle:
                launch_record_parents(s.entry, s.active, s.resampling, s.n_active, s.n_out, s.parents, s.hist_parent,
                                      maps_per_run=m, device=d)
                launch_track_best(s.resampling, s.parents, s.n_out, s.best, device=d)
                launch_assign_maps(s.resampling, s.parents, s.n_out, s.map_index, s.next_index, s.slot_used,
                                   s.copy_src, maps_per_run=m, device=d)
                launch_copy_maps(s.copy_src, s.occupancy, s.cast, s.bbox, s.mag_sum, s.mag_count, s.mag_fill,
                                 maps_per_run=m, width=g.width, height=g.height, mag_ratio=self.mag_ratio,
                                 mag_reach=int(c.mag_fill_radius / mg.cell_size) + 1, since=s.loop_since, device=d)
            launch_commit(s.resampled, s.logw, s.log_max, s.w_sum, s.n_out, s.active, s.resampling, s.particles,
                          s.carry, s.n_active, slots=slots, device=d)
            if self.motion_bound:
                launch_prior_anchor(s.process, s.particles, s.n_active, s.prior_anchor, s.prior_delta, s.prior_cov,
                                    slots=slots, device=d)
        if self.fixed_maps is not None:          # localization: the maps stay as loaded
            self._record(timings)
            return
        map_pose, map_on = s.estimate, s.mapping
        if self.per_particle:
            launch_map_poses(s.particles, s.n_active, s.map_index, s.mapping, s.map_pose, s.row_mapping,
                             maps_per_run=m, slots=slots, device=d)
            map_pose, map_on = s.map_pose, s.row_mapping
        offset = self.recording.laser_offset
        if offset != 0.0:   # scans are written from the laser's position
            launch_shift_along_heading(map_pose, s.map_pose, distance=offset, device=d)
            map_pose = s.map_pose
        with self._stage(timings, "mapping"):
            launch_scan_update(map_pose, map_on, st.schedule, s.entry, rd.ranges, rd.beam_angles, s.mark,
                               s.occupancy, s.cast, s.bbox, beam_stride=c.map_beam_stride, geometry=geo,
                               range_min=self.recording.range_min, range_max=self.recording.range_max,
                               free_clear_limit=c.free_clear_limit, log_odds_occupied=c.log_odds_occupied,
                               log_odds_free=c.log_odds_free, log_odds_min=c.log_odds_min,
                               log_odds_max=c.log_odds_max, threshold=c.occupied_threshold,
                               usable_range=c.usable_range, maps_per_run=m, since=s.loop_since,
                               clock=s.loop_clock, device=d)
        with self._stage(timings, "mag_map"):
            launch_mag_accumulate(map_pose, map_on, st.schedule, s.entry, rd.mag_planar, s.mag_sum, s.mag_count,
                                  s.mag_touched, geometry=mag_geo, maps_per_run=m, device=d)
            launch_mag_fill_local(s.mag_sum, s.mag_count, s.mag_touched, s.mag_fill,
                                  fill_radius_cells=c.mag_fill_radius / mg.cell_size, device=d)
        self._record(timings)

    def _record(self, timings) -> None:
        s, d = self.state, self.device
        with self._stage(timings, "record"):
            launch_record(s.entry, s.active, s.estimate, s.ess, s.spread, s.relocalizing, s.trajectory, s.ess_log,
                          s.spread_log, s.reloc_log, device=d)
            launch_advance(s.entry, device=d)

    def step(self, timings: dict | None = None) -> None:
        """Process the next schedule entry of every run.

        Args:
            timings: When a dict, the step runs uncaptured with a device synchronisation around
                every stage and adds each stage's seconds under its name.
        """
        e = self.entry_index
        if e >= self.entries:
            raise RuntimeError("Engine.step: every schedule is finished")
        if e in self._fork_runs:
            with self._stage(timings, "fork"):
                self._copy_forks(e)
        self._refresh_ages(e, timings)
        reset = e in self.reset_entries
        if self._graphs is not None and timings is None:
            wp.capture_launch(self._graphs[0 if reset else 1])
        else:
            self._prologue(timings, reset)
        self._search(e, timings)
        self._take_snapshots(e, 0, timings)
        self._build_tables(e, timings)
        wide = e in self.wide_entries
        if self._graphs is not None and timings is None:
            wp.capture_launch(self._graphs[2 if wide else 3])
        else:
            self._main(timings, wide)
        self._take_snapshots(e, 1, timings)
        self.entry_index = e + 1

    def run(self, progress=None) -> list[RunResult]:
        """Step through every entry and return the results; ``progress(done, total)`` counts entries."""
        every = max(1, self.entries // 100)
        while self.entry_index < self.entries:
            self.step()
            if progress is not None and (self.entry_index % every == 0 or self.entry_index == self.entries):
                progress(self.entry_index, self.entries)
        return self.results()

    # --- host-scheduled copies ---------------------------------------------------------
    def _copy_forks(self, e: int) -> None:
        """Every fork of entry ``e`` takes its parent's state (the planned launches, :meth:`_plan_copies`)."""
        sources, children = self._fork_runs[e]
        if self.per_particle:
            # a fork's maps are blank until its fork entry: its parent's maps are copied inside
            # their known boxes (kernels.particle_maps), not cell by cell over the whole grid
            # (30 maps a run; 0.4 GB a fork on hallway.mcap)
            s, g, mg, c = self.state, self.grid, self.mag_grid, self.config
            launch_fork_maps(sources, children, s.occupancy, s.cast, s.bbox, s.mag_sum, s.mag_count, s.mag_fill,
                             maps_per_run=self.maps_per_run, width=g.width, height=g.height, mag_ratio=self.mag_ratio,
                             mag_reach=int(c.mag_fill_radius / mg.cell_size) + 1, since=s.loop_since,
                             device=self.device)
        launch_copy_slabs(self._fork_slabs, sources, children, device=self.device)

    def _refresh_ages(self, e: int, timings) -> None:
        """Every ``age_refresh_entries`` entries, the wall ages' stamps brought forward
        (:func:`~magslam_warp.kernels.loopsearch.launch_age_refresh`: old walls stay old past 2^16
        scans; nothing any kernel decides changes, so the results are those without it)."""
        if e == 0 or e % self.age_refresh_entries != 0 or self.state.loop_since.shape[1] == 1:
            return
        s, g = self.state, self.grid
        with self._stage(timings, "ages"):
            launch_age_refresh(s.occupancy,
                               s.loop_since, s.bbox, s.loop_clock, settle=self.config.loop_settle,
                               threshold=self.config.occupied_threshold, maps_per_run=self.maps_per_run,
                               width=g.width, height=g.height, device=self.device)

    def _take_snapshots(self, e: int, phase: int, timings) -> None:
        todo = self.snapshots_at.get((e, phase))
        if not todo:
            return
        with self._stage(timings, "snapshot"):
            launch_copy_slabs(self._snapshot_slabs, *self._snapshot_copies[(e, phase)], device=self.device)

    # --- results -------------------------------------------------------------------------
    def results(self) -> list[RunResult]:
        """Copy the records (and maps with keep_maps) back and build one RunResult per run."""
        s = self.state
        traj = s.trajectory.numpy().astype(np.float64)
        ess, spread, reloc = s.ess_log.numpy(), s.spread_log.numpy(), s.reloc_log.numpy()
        snaps, counts = s.snapshots.numpy(), s.snapshot_counts.numpy()
        m = self.maps_per_run
        final_slot = np.zeros(self.run_count, np.int64)
        online = None
        if self.per_particle:
            online = traj
            best = s.best.numpy()
            final_slot = s.map_index.numpy()[np.arange(self.run_count), best].astype(np.int64)
            traj = best_ancestry(traj, s.hist_pose.numpy(), s.hist_parent.numpy(), s.best_log.numpy(),
                                 np.array([r.schedule.size for r in self.runs]))
        rows = np.arange(self.run_count) * m + final_slot
        occ, mag = {}, {}
        occupied: dict[int, np.ndarray] = {}
        boxes: list = [None] * self.run_count
        if self.keep_maps:
            # only each run's final map comes back (with a map per particle 1 of its maps_per_run;
            # reading all of them back was most of a GPU sweep's copy-back), one copy a map
            boxes = [(int(b[0]), int(b[1]), int(b[2]), int(b[3])) if b[0] <= b[2] and b[1] <= b[3] else None
                     for b in s.bbox.numpy()[rows]]
            light = [i for i, r in enumerate(self.runs) if r.spec.occupied_above is not None]
            full = [i for i, r in enumerate(self.runs) if r.spec.occupied_above is None]
            if full:
                # outside its known box a map is 0: only the box's rows come back
                maps = host_rows(s.occupancy, rows[full], (self.grid.height, self.grid.width),
                                 bands=[None if boxes[i] is None else (boxes[i][1], boxes[i][3]) for i in full])
                mag_shape = (self.mag_grid.height, self.mag_grid.width)
                total, n = host_rows(s.mag_sum, rows[full], mag_shape), host_rows(s.mag_count, rows[full], mag_shape)
                with np.errstate(invalid="ignore", divide="ignore"):
                    means = np.where(n > 0, total / np.maximum(n, 1), np.nan).astype(np.float32)
                occ, mag = dict(zip(full, maps)), dict(zip(full, means))
            if light:
                thresholds = np.array([self.runs[i].spec.occupied_above for i in light], np.float32)
                # outside its known box's rows a map is 0: those rows are not read
                bands = np.array([(1, 0) if boxes[i] is None else (boxes[i][1], boxes[i][3]) for i in light], np.int32)
                bits = launch_occupied_bits(
                    s.occupancy,
                    wp.array(rows[light].astype(np.int32), dtype=wp.int32, device=self.device),
                    wp.array(thresholds, dtype=wp.float32, device=self.device),
                    width=self.grid.width, height=self.grid.height,
                    bands=wp.array(bands, dtype=wp.int32, device=self.device), device=self.device)
                packed = bits.numpy().reshape(len(light), self.grid.height, bit_words(self.grid.width))
                occupied = dict(zip(light, packed))
        own: list[dict] = [defaultdict(dict) for _ in self.runs]
        for slot, (run, h, k) in enumerate(self.snapshot_slots):
            own[run][h][k] = snaps[slot, :counts[slot]].copy()
        results: list[RunResult | None] = [None] * self.run_count
        for i in sorted(range(self.run_count), key=lambda j: fork_depth(self.runs, j)):
            run = self.runs[i]
            t = run.schedule.size
            snapshots = {h: dict(v) for h, v in own[i].items()}
            if run.spec.fork_of is not None:   # snapshots taken before the fork belong to the parent's history
                for h, items in results[run.spec.fork_of].snapshots.items():
                    for k, a in items.items():
                        taken = h if k == 0 else h + k - 1
                        if taken < run.spec.fork_at:
                            snapshots.setdefault(h, {})[k] = a.copy()
            results[i] = RunResult(
                spec=run.spec, steps=run.schedule.astype(np.int64), trajectory=traj[i, :t].copy(),
                ess=ess[i, :t].astype(np.float64), spread=spread[i, :t].astype(np.float64),
                relocalizing=reloc[i, :t].astype(bool),
                snapshots={h: dict(sorted(v.items())) for h, v in sorted(snapshots.items())},
                # occ and mag are this call's own arrays (fancy-indexed and computed above), never the
                # engine's memory: a run's map is a view of them, not a second host copy of every map
                occupancy=occ.get(i), mag_map=mag.get(i), grid=self.grid, mag_grid=self.mag_grid,
                occupancy_box=boxes[i], occupied=occupied.get(i))
            if online is not None:
                results[i].online_trajectory = online[i, :t].copy()
        return results  # type: ignore[return-value]

    def bytes_per_run(self) -> int:
        search = 0 if self.global_search is None else search_bytes_per_run(self.grid, self.config)
        return bytes_per_run_for(self.slots, self.grid, self.mag_grid, self.entries,
                                 len(self.snapshot_slots) // max(1, self.run_count), self.maps_per_run,
                                 self.per_particle, search_slots(self.gap_params) + search_slots(self.loop_params)
                                 + search_slots(self.motion_params),
                                 self.match_table, self.ray_cast, loop_map=self.loop_params is not None,
                                 loop_ages=self.state.loop_since.shape[1] > 1,
                                 motion_search=self.motion_params is not None) + search


def host_rows(array: wp.array, rows: np.ndarray, row_shape: tuple[int, ...], bands=None) -> np.ndarray:
    """Rows ``rows`` of a device array whose first axis (or flat layout) holds rows of
    ``prod(row_shape)`` elements, as a new host array (len(rows), *row_shape).

    One copy a row straight into host memory (device to host on a GPU), instead of reading back
    every row and picking some: with a map per particle the final map of a run is one of its 30.
    With ``bands`` (per row (first, last) index along ``row_shape[0]``, or None), only that band
    is copied and the rest of the row is 0: for a map, the rows of its known-cell box (every cell
    outside it is 0), None for a map that was never written. The result never aliases the
    engine's memory (on the CPU too).
    """
    size = int(np.prod(row_shape))
    line = size // max(1, int(row_shape[0]))
    host = (np.zeros if bands is not None else np.empty)((len(rows), *row_shape), dtype=wp.dtype_to_numpy(array.dtype))
    out = wp.array(host.reshape(-1), dtype=array.dtype, device="cpu", copy=False)
    for k, r in enumerate(rows):
        first, count = 0, size
        if bands is not None:
            if bands[k] is None:
                continue
            first, count = int(bands[k][0]) * line, (int(bands[k][1]) - int(bands[k][0]) + 1) * line
        row = _row(array, int(r), size)
        wp.copy(out, row, dest_offset=k * size + first, src_offset=first, count=count)
    if array.device.is_cuda:
        wp.synchronize_device(array.device)
    return host


def _row(array: wp.array, r: int, size: int) -> wp.array:
    """Row ``r`` (``size`` elements) of an array whose first axis, or flat layout, holds the rows,
    as a 1-D view: a map is copied by its own offsets, never by one over all maps together."""
    if array.ndim == 1:
        return array[r * size:(r + 1) * size]
    row = array[r]
    return row if row.ndim == 1 else row.flatten()


def best_ancestry(estimates: np.ndarray, hist_pose: np.ndarray, hist_parent: np.ndarray, best_log: np.ndarray,
                  lengths: np.ndarray) -> np.ndarray:
    """The trajectory of each run's final best particle, back through its ancestors (particle design).

    Args:
        estimates: Per-entry estimate (weighted mean), (R, T, 3): used where a run held more
            particles than maps (relocalising), where ``best_log`` is -1.
        hist_pose: First M particles' poses per entry before resampling, (R, T, M, 3).
        hist_parent: Their parents in the entry's resampling (themselves when none), (R, T, M).
        best_log: Best particle per entry, -1 while relocalising, (R, T).
        lengths: Schedule length per run, (R,).

    Returns:
        (R, T, 3) float64: entry ``e`` of run ``r`` is the pose at ``e`` of the ancestor of the
        particle that is best at the run's last entry; where the ancestry passes through a
        relocalisation the estimate stands in, and before it the ancestry restarts from the best
        particle of the last entry before the relocalisation.
    """
    out = estimates.astype(np.float64).copy()
    lengths = np.asarray(lengths, np.int64)
    runs = np.arange(estimates.shape[0])
    j = np.full(runs.size, -1, np.int64)        # the followed particle per run (-1: none)
    # one pass over the entries, every run at once (each run's chase is sequential in e)
    for e in range(int(lengths.max(initial=0)) - 1, -1, -1):
        b = best_log[:, e].astype(np.int64)
        live = e < lengths
        j[live & (b < 0)] = -1
        on = live & (b >= 0)
        j = np.where(on & (j < 0), b, j)
        r = runs[on]
        out[r, e] = hist_pose[r, e, j[r]]
        if e > 0:
            j[r] = np.where(best_log[r, e - 1] >= 0, hist_parent[r, e - 1, j[r]], -1)
    return out


class _Timed:
    """Context manager adding the synchronised wall time of a stage to ``timings[name]``."""

    def __init__(self, timings: dict, name: str, device):
        self.timings, self.name, self.device = timings, name, device

    def __enter__(self):
        wp.synchronize_device(self.device)
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        wp.synchronize_device(self.device)
        self.timings[self.name] = self.timings.get(self.name, 0.0) + time.perf_counter() - self.t0
