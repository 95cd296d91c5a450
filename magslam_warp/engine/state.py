"""Device arrays of a batch: allocated once, run-first, particle arrays at the hijack size.

Shapes use R = runs, P = particle slots (the hijack particle count rounded up to a tile),
T = longest schedule, H x W the occupancy grid, Hm x Wm the magnetic grid, S = steps of the
recording, B = beams.
"""

from __future__ import annotations

import mmap
from dataclasses import dataclass

import numpy as np
import warp as wp

from magslam_warp.engine.grid import GridSpec
from magslam_warp.errors import MagslamError
from magslam_warp.kernels.mapping import mark_words

BYTES_PER_PARTICLE = 12 * 3 + 4 * 13   # particles + resampled + motion-prior anchor (vec3), parents, carry,
                                      # 2 scores, logw, w, cdf, map index + its scratch, 4 scan-match outputs
BYTES_PER_CELL = 4                    # log-odds (per map); the 2-bit marks: kernels.mapping.mark_words
BYTES_PER_CAST_CELL = 1               # the ray cast's byte grid (per map), where the laser score ray-casts
BYTES_PER_MAG_CELL = 4 + 4 + 4        # sum, count, filled (per map)
BYTES_PER_MAP_FIXED = 16 + 12 + 4 * 4  # bbox, map pose, mapping flag, touched, slot scratch, copy source
BYTES_PER_RUN_FIXED = 256 + 12 + 36 + 4 + 24 + 8 + 12 + 144 + 8  # flags, counters, estimate, best; motion-prior
                                                     # delta, cov, flag; loop search (+ its clock and settled-map
                                                     # row); the learned heading noise (scale, error sum, count); the
                                                     # motion search (flags, centre, window, learned factors); the
                                                     # odometry since a hijack's reappearance
BYTES_PER_MOTION_PARTICLE = 16          # the motion search's second climb per particle: score, loglik, beams, d2
BYTES_PER_ENTRY = 12 + 4 + 4 + 4 + 4 + 4 + 4   # trajectory, ess, spread, reloc log, schedule, hijack, best
BYTES_PER_HISTORY = 12 + 4            # per entry and map slot (particle design): pose, parent
BYTES_PER_GAP_SLOT = 4 + 12           # odometry gap search scratch per (yaw, y row): score, pose
BYTES_PER_TABLE_CELL = 4 * 2          # match table per cell of a run (4 beam quadrants x uint16)
BYTES_PER_AGE_CELL = 2                # the loop search's wall age (uint16) per cell of every map
BYTES_PER_SETTLED_CELL = 4            # the loop search's settled map, per cell of a run (one map)

MAX_STRIDE_BYTES = 2**31 - 1
"""Most bytes of one stride of a Warp array (int32): the bytes of one map or run row. Warp keeps
strides in int32 and does not check them: a longer row wraps its stride and aliases rows."""

ROW_BYTES_PER_CELL = BYTES_PER_TABLE_CELL
"""Bytes a cell of the widest per-map or per-run row (the scan matcher's table, 8 bytes a cell;
the log-odds 4): a row's stride must stay within :data:`MAX_STRIDE_BYTES`."""


def check_row_bytes(grid: GridSpec) -> None:
    """Refuse a grid whose one row of the engine's arrays would be over :data:`MAX_STRIDE_BYTES`.

    Raises:
        MagslamError: Naming the grid and the most cells a row may hold.
    """
    if grid.cells * ROW_BYTES_PER_CELL > MAX_STRIDE_BYTES:
        raise MagslamError(f"a map of {grid.width} x {grid.height} cells is over what one engine array row "
                           f"indexes ({MAX_STRIDE_BYTES // ROW_BYTES_PER_CELL} cells); lower grid_max_cells "
                           "or raise cell_size")


@dataclass
class RunArrays:
    """Static per-run inputs.

    Attributes:
        seeds: Run seeds, (R,) int32.
        mode: Mode bit codes (see magslam_warp.modes.MODE_BITS), (R,) int32.
        length: Schedule length per run, (R,) int32.
        start: First entry the run processes itself (fork_at for forks, else 0), (R,) int32.
        schedule: Recording step per entry, (R, T) int32 (padded with 0).
        hijack: 1 where a hijack precedes the entry, (R, T) int32.
        compass_offset: Compass heading of the SLAM frame's yaw 0 [rad], NaN: unused, (R,) float32.
    """

    seeds: wp.array
    mode: wp.array
    length: wp.array
    start: wp.array
    schedule: wp.array
    hijack: wp.array
    compass_offset: wp.array


@dataclass
class RecordingArrays:
    """The recording on the device: ranges [m] (S, B), beam angles [rad] (B,), control
    (dt [s], speed [m/s], turn rate [rad/s]) (S, 3), compass [rad] (S,), planar magnitude
    [sensor units] (S,), NaN where absent, unobserved motion (distance [m], turn [rad]) (S,) vec2,
    the loop search's window (shift [m], turn [rad]) per step (S,) vec2 ((1,) where it is off)."""

    ranges: wp.array
    beam_angles: wp.array
    control: wp.array
    compass: wp.array
    mag_planar: wp.array
    unobserved: wp.array
    loop_window: wp.array


@dataclass
class FilterState:
    """Mutable filter state of every run.

    Attributes:
        entry: Current schedule entry, (1,) int32.
        particles: Poses (x [m], y [m], yaw [rad]), (R, P) vec3; ``resampled`` the resampling output.
        parents: Parent index per resampled slot, (R, P) int32.
        carry: Normalised log-weights kept when a resample is skipped, (R, P) float32.
        logw_laser, logw_mag, logw: Log-weights per term and in total, (R, P) float32.
        w: exp(logw - max), (R, P); cdf: its inclusive prefix sum, (R, P).
        n_active, n_out, reloc_left: Particle counts and relocalisation entries left, (R,) int32.
        active, reset, moving, laser_on, mag_on, mapping, resampling, relocalizing: Entry flags (R,).
        log_max, w_sum, ess, spread: Weight max, weight sum, ESS and spread [m], (R,) float32.
        estimate: Weighted mean pose, (R,) vec3.
        bbox: Known-cell box (min_ix, min_iy, max_ix, max_iy), (R, 4) int32.
        occupancy, cast: Log-odds and byte grid (1 = occupied), a map a row (R*M, H*W) (cast: (1, 1)
            where nothing ray-casts, the scan-matched proposal); mark: the map update's 2-bit marks,
            16 cells a word, (R*M, kernels.mapping.mark_words(H*W)) int32. No kernel indexes these
            over all maps together (a Warp index is int32): a batch may hold more than 2^31 cells.
        mag_sum, mag_count, mag_fill: Magnetic sums, counts and filled means (NaN unknown), (R, Hm, Wm).
        mag_touched: Magnetic cell updated at this entry or -1, (R,) int32.
        trajectory, ess_log, spread_log, reloc_log: Per-entry records, (R, T).
        snapshots, snapshot_counts: Particle snapshots, (slots, P) vec3, and their counts (slots,).
        process: 1 where the run processes (weights, resamples, maps) this entry's scan, (R,).
        travel: Odometry distance [m] and turn [rad] since the last processed scan, (R,) vec2.
        reloc_travel: Odometry distance [m] and turn [rad] since the last hijack's reappearance,
            counted while relocalising (kernels.entry.launch_reloc_travel), (R,) vec2.
        map_index: Map slot of each particle, (R, P) int32 (M = maps per run: 1 or particle_count);
            next_index its resampling scratch; slot_used (R, M) scratch; copy_src (R, M) pending
            copies (-1 none); map_slot (R,) the best particle's slot at a hijack.
        best: Index of the best (largest-weight) particle, followed through resampling, (R,).
        map_pose, row_mapping: Pose each map is written from and whether it is, (R*M,).
        hist_pose, hist_parent: Per entry the first M particles' poses before resampling and
            their parents in the resampling, (R, T, M) (particle design; (R, 1, 1) otherwise).
        best_log: Best particle per entry (-1 while relocalising with more particles than maps), (R, T).
        match_score, match_loglik, match_beams: Scan matcher outputs per particle (score, matched
            log-likelihood, matched beams), (R, P).
        search: 1 where the run searches an odometry gap's window at this entry, (R,) int32.
        gap_center, gap_row, gap_found: The search's centre pose, its map row and the best pose, (R,).
        gap_score, gap_pose: The search's best candidate per (yaw, y row), (R, A, J) (A, J: the
            search's slots; 1 x 1 where no step of the recording searches).
        match_table: Per run the scan matcher's table of the map its relocalising particles share
            (:func:`magslam_warp.kernels.scanmatch.launch_match_table`), (R, H*W, 4) uint16;
            (R, 1, 4) where it is not used.
        prior_anchor: Each particle's pose after its last processed scan, (R, P) vec3;
            prior_delta, prior_cov: the odometry since, in the anchor's frame, and its motion-model
            covariance, (R,) vec3 and mat33; prior_on: 1 where the scan matcher's motion bound
            applies at this entry, (R,) int32 (:mod:`magslam_warp.kernels.motion_prior`);
            prior_distance: each matched pose's squared Mahalanobis distance to it, (R, P).
        odom_scale, odom_error, odom_count: The odometry model's learned heading noise factor
            (starts at 1), the sum of the squared normalised heading errors it is learned from and
            their count, (R,) (:mod:`magslam_warp.kernels.odometry_noise`).
        loop_misfit: Per run the last processed scan's misfit, 1 - best score / scored beams (R,)
            (:mod:`magslam_warp.kernels.loopsearch`); loop_search: 1 where the run searches for a
            loop at this entry; loop_found: the search's best pose; loop_closures: the moves taken
            so far, (R,) int32; loop_score, loop_pose: the search's scratch, (R, A, J) (1 x 1 off).
            loop_clock: per run its processed laser scans, (R,) int32; loop_since: per map cell the
            clock (modulo 2^16) at which it last became a wall, uint16 like occupancy ((1, 1)
            where no ages are kept); loop_map: per run the searched map with its young walls taken
            out, (R, H*W) float32 ((1, 1) without the search); loop_rows: arange(R) int32.
        motion_search, motion_center, motion_climbed, motion_row, motion_near, motion_window,
            motion_found, motion_moved: the motion search's per-run flags (1 searched, 2 moved) and
            scratch (:mod:`magslam_warp.kernels.motionsearch`), (R,); motion_moves: its moves so far;
            motion_noise, motion_error, motion_count: the learned variance coefficients (str^2,
            srr^2, stt^2, srt^2; 0 before any scan), the least squares' moments and their count, (R,);
            motion_score, motion_pose: the window's scratch, (R, A, J); motion_climb_*: the second
            climb's score, log-likelihood, beams and prior distance, (R, P) ((1, 1) where it is off).
        Map arrays (occupancy, cast, mark, bbox, mag_*) hold R*M maps, run-major.
    """

    entry: wp.array
    particles: wp.array
    resampled: wp.array
    parents: wp.array
    carry: wp.array
    logw_laser: wp.array
    logw_mag: wp.array
    logw: wp.array
    w: wp.array
    cdf: wp.array
    n_active: wp.array
    n_out: wp.array
    reloc_left: wp.array
    active: wp.array
    reset: wp.array
    moving: wp.array
    laser_on: wp.array
    mag_on: wp.array
    mapping: wp.array
    resampling: wp.array
    relocalizing: wp.array
    log_max: wp.array
    w_sum: wp.array
    ess: wp.array
    spread: wp.array
    estimate: wp.array
    bbox: wp.array
    occupancy: wp.array
    cast: wp.array
    mark: wp.array
    mag_sum: wp.array
    mag_count: wp.array
    mag_fill: wp.array
    mag_touched: wp.array
    trajectory: wp.array
    ess_log: wp.array
    spread_log: wp.array
    reloc_log: wp.array
    snapshots: wp.array
    snapshot_counts: wp.array
    process: wp.array
    travel: wp.array
    reloc_travel: wp.array
    map_index: wp.array
    next_index: wp.array
    slot_used: wp.array
    copy_src: wp.array
    map_slot: wp.array
    best: wp.array
    map_pose: wp.array
    row_mapping: wp.array
    hist_pose: wp.array
    hist_parent: wp.array
    best_log: wp.array
    match_score: wp.array
    match_loglik: wp.array
    match_beams: wp.array
    search: wp.array
    gap_center: wp.array
    gap_row: wp.array
    gap_found: wp.array
    gap_score: wp.array
    gap_pose: wp.array
    match_table: wp.array
    prior_anchor: wp.array
    prior_delta: wp.array
    prior_cov: wp.array
    prior_on: wp.array
    prior_distance: wp.array
    odom_scale: wp.array
    odom_error: wp.array
    odom_count: wp.array
    loop_misfit: wp.array
    loop_near: wp.array
    loop_search: wp.array
    loop_found: wp.array
    loop_closures: wp.array
    loop_score: wp.array
    loop_pose: wp.array
    loop_clock: wp.array
    loop_since: wp.array
    loop_map: wp.array
    loop_rows: wp.array
    motion_search: wp.array
    motion_center: wp.array
    motion_climbed: wp.array
    motion_row: wp.array
    motion_near: wp.array
    motion_window: wp.array
    motion_found: wp.array
    motion_moved: wp.array
    motion_moves: wp.array
    motion_noise: wp.array
    motion_error: wp.array
    motion_count: wp.array
    motion_score: wp.array
    motion_pose: wp.array
    motion_climb_score: wp.array
    motion_climb_loglik: wp.array
    motion_climb_beams: wp.array
    motion_climb_distance: wp.array

    # arrays whose slot a fork copies from its parent
    FORKED = ("particles", "carry", "n_active", "reloc_left", "estimate", "bbox", "occupancy", "cast",
              "mag_sum", "mag_count", "mag_fill", "trajectory", "ess_log", "spread_log", "reloc_log",
              "travel", "reloc_travel", "map_index", "best", "hist_pose", "hist_parent", "best_log", "prior_anchor", "prior_delta",
              "prior_cov", "odom_scale", "odom_error", "odom_count", "loop_closures", "loop_clock", "loop_since",
              "motion_moves", "motion_noise", "motion_error", "motion_count")
    # the forked map arrays (copied inside the known boxes with a map per particle)
    MAPS = ("bbox", "occupancy", "cast", "mag_sum", "mag_count", "mag_fill", "loop_since")


def host_zeros(shape, dtype, *, base_pages: bool = False) -> wp.array:
    """A zero-filled CPU Warp array over memory that the OS zero-fills page by page on first touch.

    ``wp.zeros`` on the CPU allocates and then memsets every byte, so every page of every map
    is faulted in and written at once: with a map per particle that is 0.1-0.9 GB per run of
    which the scans touch a few percent (the known area of each map; outside it a map stays
    blank). ``np.zeros`` asks the allocator for zeroed memory (``calloc``: fresh pages of a large
    block are the kernel's zero pages until written), so only the pages a kernel writes ever take
    memory and time; NumPy also asks for transparent huge pages on every large array. With
    ``base_pages`` the array is instead a private anonymous memory map in base pages
    (``MADV_NOHUGEPAGE``): with a map per particle the 30 maps of a run are each written in a
    band of rows (the known box), and each first write into a 2 MB huge page zeroed all of it,
    most of it never read (hallway-elevator's 8-run particle-design task with NumPy's huge pages
    turned off: 6.9 -> 1.7 s of kernel time; the README job's 26.0 -> 9.5 s, BENCHMARKS.md). The
    paper design's one map a run is read by ray casts all over it and measured 0.4-0.7 % slower in
    base pages, so it keeps NumPy's. The values are the same zeros either way: results are
    unchanged. The Warp array keeps the NumPy array, and through it the memory, alive
    (``copy=False`` aliases it on the CPU).
    """
    shape = (int(shape),) if np.isscalar(shape) else tuple(int(n) for n in shape)
    scalar = getattr(dtype, "_wp_scalar_type_", dtype)
    inner = tuple(getattr(dtype, "_shape_", ()))
    np_dtype = np.dtype(wp.dtype_to_numpy(scalar))
    count = int(np.prod(shape + inner, dtype=np.int64))
    if count == 0 or not base_pages:
        return wp.array(np.zeros(shape + inner, dtype=np_dtype), dtype=dtype, device="cpu", copy=False)
    private = {"flags": mmap.MAP_PRIVATE} if hasattr(mmap, "MAP_PRIVATE") else {}   # not shared with a fork
    try:
        memory = mmap.mmap(-1, count * np_dtype.itemsize, **private)
    except OSError as exc:       # as np.zeros would report it
        raise MemoryError(f"cannot allocate {count * np_dtype.itemsize} bytes of engine state: {exc}") from None
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        memory.madvise(mmap.MADV_NOHUGEPAGE)
    data = np.frombuffer(memory, dtype=np_dtype, count=count).reshape(shape + inner)
    return wp.array(data, dtype=dtype, device="cpu", copy=False)


def allocate_state(runs: int, slots: int, entries: int, grid: GridSpec, mag_grid: GridSpec,
                   snapshot_slots: int, particle_count: int, device, maps_per_run: int = 1,
                   history: bool = False, gap_slots: tuple[int, int] = (1, 1),
                   match_table: bool = False, ray_cast: bool = True,
                   loop_slots: tuple[int, int] = (1, 1), loop_map: bool = False,
                   loop_ages: bool = False, motion_slots: tuple[int, int] | None = None) -> FilterState:
    """Allocate and initialise the state: every run at the origin with ``particle_count`` particles.

    ``maps_per_run`` maps per run (particle ``p < maps_per_run`` starts on map ``p``); ``history``
    allocates the per-entry particle history the particle design rebuilds its trajectory from;
    ``match_table`` the scan matcher's table per run (a grid's cells each); without ``ray_cast``
    (nothing casts rays: the scan-matched proposal) the cast bytes are a one-element placeholder;
    ``loop_map`` the loop search's settled map per run, ``loop_ages`` its wall age per map cell,
    ``motion_slots`` the motion search's grid (None: off, one-element placeholders).

    Raises:
        MagslamError: Where a row of ``grid`` is over an int32 stride (:func:`check_row_bytes`).
    """
    check_row_bytes(grid)       # every allocation, not only the batch planner's: Warp would alias the rows
    cpu = wp.get_device(device).is_cpu
    base_pages = maps_per_run > 1       # maps written in bands, 30 a run (host_zeros)

    def z(shape, dtype):
        return host_zeros(shape, dtype, base_pages=base_pages) if cpu else wp.zeros(shape, dtype=dtype, device=device)

    maps = runs * maps_per_run
    cells = (maps, grid.cells)          # a map a row
    mag_shape = (maps, mag_grid.height, mag_grid.width)
    bbox = np.tile(np.array([[2**30, 2**30, -1, -1]], np.int32), (maps, 1))
    index = np.tile(np.minimum(np.arange(slots), maps_per_run - 1).astype(np.int32), (runs, 1))
    hist = (runs, entries, maps_per_run) if history else (runs, 1, 1)
    return FilterState(
        entry=z(1, wp.int32),
        particles=z((runs, slots), wp.vec3), resampled=z((runs, slots), wp.vec3), parents=z((runs, slots), wp.int32),
        carry=z((runs, slots), wp.float32), logw_laser=z((runs, slots), wp.float32),
        logw_mag=z((runs, slots), wp.float32), logw=z((runs, slots), wp.float32), w=z((runs, slots), wp.float32),
        cdf=z((runs, slots), wp.float32),
        n_active=wp.array(np.full(runs, particle_count, np.int32), device=device),
        n_out=z(runs, wp.int32), reloc_left=z(runs, wp.int32), active=z(runs, wp.int32), reset=z(runs, wp.int32),
        moving=z(runs, wp.int32), laser_on=z(runs, wp.int32), mag_on=z(runs, wp.int32), mapping=z(runs, wp.int32),
        resampling=z(runs, wp.int32), relocalizing=z(runs, wp.int32),
        log_max=z(runs, wp.float32), w_sum=z(runs, wp.float32), ess=z(runs, wp.float32), spread=z(runs, wp.float32),
        estimate=z(runs, wp.vec3), bbox=wp.array(bbox, dtype=wp.int32, device=device),
        occupancy=z(cells, wp.float32), cast=z(cells if ray_cast else (1, 1), wp.uint8),
        mark=z((maps, mark_words(grid.cells)), wp.int32),
        mag_sum=z(mag_shape, wp.float32), mag_count=z(mag_shape, wp.int32),
        mag_fill=wp.array(np.full(mag_shape, np.nan, np.float32), device=device, copy=not cpu),
        mag_touched=z(maps, wp.int32),
        trajectory=z((runs, entries), wp.vec3), ess_log=z((runs, entries), wp.float32),
        spread_log=z((runs, entries), wp.float32), reloc_log=z((runs, entries), wp.int32),
        snapshots=z((max(snapshot_slots, 1), slots), wp.vec3), snapshot_counts=z(max(snapshot_slots, 1), wp.int32),
        process=z(runs, wp.int32), travel=z(runs, wp.vec2), reloc_travel=z(runs, wp.vec2),
        map_index=wp.array(index, dtype=wp.int32, device=device), next_index=z((runs, slots), wp.int32),
        slot_used=z((runs, maps_per_run), wp.int32),
        copy_src=wp.array(np.full((runs, maps_per_run), -1, np.int32), dtype=wp.int32, device=device),
        map_slot=z(runs, wp.int32), best=z(runs, wp.int32), map_pose=z(maps, wp.vec3), row_mapping=z(maps, wp.int32),
        hist_pose=z(hist, wp.vec3), hist_parent=z(hist, wp.int32), best_log=z((runs, entries), wp.int32),
        match_score=z((runs, slots), wp.float32), match_loglik=z((runs, slots), wp.float32),
        match_beams=z((runs, slots), wp.int32),
        search=z(runs, wp.int32), gap_center=z(runs, wp.vec3), gap_row=z(runs, wp.int32), gap_found=z(runs, wp.vec3),
        gap_score=z((runs, *gap_slots), wp.float32), gap_pose=z((runs, *gap_slots), wp.vec3),
        match_table=z((runs, grid.cells if match_table else 1, 4), wp.uint16),
        prior_anchor=z((runs, slots), wp.vec3), prior_delta=z(runs, wp.vec3), prior_cov=z(runs, wp.mat33),
        prior_on=z(runs, wp.int32), prior_distance=z((runs, slots), wp.float32),
        odom_scale=wp.array(np.ones(runs, np.float32), dtype=wp.float32, device=device),
        odom_error=z(runs, wp.float32), odom_count=z(runs, wp.int32),
        loop_misfit=z(runs, wp.float32), loop_near=z(runs, wp.vec2), loop_search=z(runs, wp.int32), loop_found=z(runs, wp.vec3),
        loop_closures=z(runs, wp.int32), loop_score=z((runs, *loop_slots), wp.float32),
        loop_pose=z((runs, *loop_slots), wp.vec3), loop_clock=z(runs, wp.int32),
        loop_since=z(cells if loop_ages else (1, 1), wp.uint16),
        loop_map=z((runs, grid.cells) if loop_map else (1, 1), wp.float32),
        loop_rows=wp.array(np.arange(runs, dtype=np.int32), dtype=wp.int32, device=device),
        motion_search=z(runs, wp.int32), motion_center=z(runs, wp.vec3), motion_climbed=z(runs, wp.vec3),
        motion_row=z(runs, wp.int32), motion_near=z(runs, wp.vec3), motion_window=z(runs, wp.vec2),
        motion_found=z(runs, wp.vec3), motion_moved=z(runs, wp.int32), motion_moves=z(runs, wp.int32),
        motion_noise=z(runs, wp.vec4), motion_error=z((runs, 7), wp.float32), motion_count=z(runs, wp.int32),
        motion_score=z((runs, *(motion_slots or (1, 1))), wp.float32),
        motion_pose=z((runs, *(motion_slots or (1, 1))), wp.vec3),
        motion_climb_score=z((runs, slots) if motion_slots else (1, 1), wp.float32),
        motion_climb_loglik=z((runs, slots) if motion_slots else (1, 1), wp.float32),
        motion_climb_beams=z((runs, slots) if motion_slots else (1, 1), wp.int32),
        motion_climb_distance=z((runs, slots) if motion_slots else (1, 1), wp.float32),
    )


def bytes_per_run_for(slots: int, grid: GridSpec, mag_grid: GridSpec, entries: int, snapshot_slots: int,
                      maps_per_run: int = 1, history: bool = False, gap_slots: int = 1,
                      match_table: bool = False, ray_cast: bool = True, loop_map: bool = False,
                      loop_ages: bool = False, motion_search: bool = False) -> int:
    """Device bytes one run needs (state, its ``maps_per_run`` maps, records, snapshot buffers, the
    per-entry particle history of the particle design, ``gap_slots`` slots of the gap search, and
    the scan matcher's table with ``match_table``; the cast bytes with ``ray_cast``; the loop
    search's settled map with ``loop_map`` and its wall ages with ``loop_ages``; the motion search's
    second climb with ``motion_search``, whose grid ``gap_slots`` counts)."""
    cell = BYTES_PER_CELL + (BYTES_PER_CAST_CELL if ray_cast else 0) + (BYTES_PER_AGE_CELL if loop_ages else 0)
    maps = maps_per_run * (grid.cells * cell + mag_grid.cells * BYTES_PER_MAG_CELL + BYTES_PER_MAP_FIXED)
    maps += maps_per_run * 4 * mark_words(grid.cells)      # the marks, a row of words a map
    hist = entries * maps_per_run * BYTES_PER_HISTORY if history else 0
    return (slots * BYTES_PER_PARTICLE + maps + entries * BYTES_PER_ENTRY + hist + snapshot_slots * slots * 12
            + gap_slots * BYTES_PER_GAP_SLOT + BYTES_PER_RUN_FIXED
            + (grid.cells * BYTES_PER_TABLE_CELL if match_table else 0)
            + (grid.cells * BYTES_PER_SETTLED_CELL if loop_map else 0)
            + (slots * BYTES_PER_MOTION_PARTICLE if motion_search else 0))
