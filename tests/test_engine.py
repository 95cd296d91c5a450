"""Engine properties: determinism, run independence in a batch, forks == replays, relocalisation,
memory estimate and chunking, and refusals of bad configurations (tiny recordings, CPU)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp

import kernel_refs as ref
from magslam_warp.engine import Engine, FilterConfig, RunSpec, bytes_per_run, run_batch
from magslam_warp.engine.config import design_config
from magslam_warp.engine.state import FilterState
from magslam_warp.errors import MagslamError
from test_engine_support import make_recording

CONFIG = FilterConfig(particle_count=32, hijack_particle_count=256, reloc_iterations=6)
SNAPS = (0, 1, 2, 5)


@pytest.fixture(scope="module")
def plain():
    """60 steps of the room loop, no hijack."""
    return make_recording(60, seed=0)


@pytest.fixture(scope="module")
def hijacked():
    """60 steps with the robot carried back to the start straight before step 36."""
    return make_recording(60, seed=1, hijack_at=36)


def run(recording, specs, config=CONFIG, **kw):
    return run_batch(recording, config, specs, device="cpu", snapshot_iterations=SNAPS, **kw)


def assert_same(a, b):
    """Bit-identical results (trajectory, records, snapshots, maps)."""
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    np.testing.assert_array_equal(a.ess, b.ess)
    np.testing.assert_array_equal(a.spread, b.spread)
    np.testing.assert_array_equal(a.relocalizing, b.relocalizing)
    assert a.snapshots.keys() == b.snapshots.keys()
    for h in a.snapshots:
        assert a.snapshots[h].keys() == b.snapshots[h].keys()
        for k in a.snapshots[h]:
            np.testing.assert_array_equal(a.snapshots[h][k], b.snapshots[h][k])
    for name in ("occupancy", "mag_map"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_array_equal(x, y)


def test_same_seed_same_result_and_another_seed_another(hijacked):
    spec = RunSpec(seed=7, mode="laser+mag")
    a, = run(hijacked, [spec], keep_maps=True)
    b, = run(hijacked, [spec], keep_maps=True)
    assert_same(a, b)
    c, = run(hijacked, [RunSpec(seed=8, mode="laser+mag")], keep_maps=True)
    assert not np.array_equal(a.trajectory, c.trajectory)
    assert a.trajectory.shape == (60, 3) and a.occupancy.shape == (a.grid.height, a.grid.width)


def test_a_run_gives_the_same_result_alone_as_in_any_batch(hijacked):
    """The run alone, then with runs of other seeds, modes, schedules (a part of the recording) and
    hijack flags around it, then with every run in its own chunk (max_bytes)."""
    target = RunSpec(seed=3, mode="laser+mag", label="target")
    alone, = run(hijacked, [target], keep_maps=True)
    flags = np.zeros(60, bool)
    flags[20] = True
    others = [RunSpec(seed=4, mode="mag"), RunSpec(seed=3, mode="laser", schedule=np.arange(10, 45)),
              RunSpec(seed=9, mode="laser+mag", hijack=flags)]
    batch = run(hijacked, [others[0], target, others[1], others[2]], keep_maps=True)
    assert_same(alone, batch[1])
    assert batch[2].trajectory.shape == (35, 3)
    per_run = bytes_per_run(hijacked, CONFIG, snapshot_iterations=SNAPS)
    chunked = run(hijacked, [others[0], target, others[2]], keep_maps=True, max_bytes=per_run)
    assert_same(alone, chunked[1])
    assert_same(batch[3], chunked[2])


def test_a_fork_at_a_hijack_equals_a_replay_from_the_start(plain):
    """Parent: no hijack. Fork at entry 30 with a hijack injected there, against a run of the same
    seed and mode that replays all 60 entries with the same hijack flags; the parent is unchanged
    by having a child."""
    flags = np.zeros(60, bool)
    flags[30] = True
    parent = RunSpec(seed=5, mode="laser+mag")
    fork = RunSpec(seed=5, mode="laser+mag", hijack=flags, fork_of=0, fork_at=30)
    replay = RunSpec(seed=5, mode="laser+mag", hijack=flags)
    got = run(plain, [parent, fork, replay], keep_maps=True)
    assert_same(got[1], got[2])
    assert got[1].snapshots and 30 in got[1].snapshots
    alone, = run(plain, [parent], keep_maps=True)
    assert_same(alone, got[0])
    np.testing.assert_array_equal(got[1].trajectory[:30], got[0].trajectory[:30])
    assert not np.array_equal(got[1].trajectory[30:], got[0].trajectory[30:])


def test_a_fork_in_the_middle_of_a_relocalisation_equals_a_replay(plain):
    """Parent hijacked at entry 20 (K = 6); the fork takes over at entry 23, inside the parent's
    relocalisation, and adds a second hijack at 45: it equals a replay with the fork's flags, its
    snapshots of the first hijack included (those before entry 23 come from the parent's history)."""
    first = np.zeros(60, bool)
    first[20] = True
    both = first.copy()
    both[45] = True
    got = run(plain, [RunSpec(seed=6, mode="laser", hijack=first),
                      RunSpec(seed=6, mode="laser", hijack=both, fork_of=0, fork_at=23),
                      RunSpec(seed=6, mode="laser", hijack=both)], config=CONFIG)
    assert_same(got[1], got[2])
    assert sorted(got[1].snapshots) == [20, 45] and sorted(got[1].snapshots[20]) == list(SNAPS)
    np.testing.assert_array_equal(np.flatnonzero(got[1].relocalizing), np.r_[20:26, 45:51])


def test_a_converged_relocalisation_ends_once_the_robot_has_driven_the_minimum(hijacked):
    """With every cloud counted as converged (a spread limit of 1 km), no entry minimum and
    ``reloc_min_travel`` D, the relocalisation that starts at the hijack (entry 36) ends at the first
    entry whose odometry since the reappearance (NumPy: |v| dt of entries 37..e) reaches D; with D = 0
    at the reset entry itself. A fork taken inside it equals a replay (the travel is forked state)."""
    flags = np.zeros(60, bool)
    flags[36] = True
    control = hijacked.control.astype(np.float64)
    driven = np.concatenate([[0.0], np.cumsum(np.abs(control[37:, 0] * control[37:, 1]))])
    for d in (0.0, 0.3, 0.8):
        c = CONFIG.replace(reloc_iterations=20, reloc_convergence_spread=1000.0, reloc_min_iterations=0,
                           reloc_min_travel=d)
        end = 36 + int(np.flatnonzero(np.float32(driven) >= np.float32(d))[0])
        got = run(hijacked, [RunSpec(seed=3, mode="laser", hijack=flags),
                             RunSpec(seed=3, mode="laser", hijack=flags, fork_of=0, fork_at=38)], config=c)
        np.testing.assert_array_equal(np.flatnonzero(got[0].relocalizing), np.arange(36, end + 1))
        assert_same(got[0], got[1])
    assert end > 38                             # the last minimum spans the fork point


def test_relocalisation_uses_the_hijack_count_freezes_the_map_and_returns_to_the_normal_count(hijacked):
    """At the hijack (entry 36) the particles are reset over the mapped area with the larger
    count; for K = 6 entries nothing is mapped; then the run is back to 32 particles and maps."""
    engine = Engine(hijacked, CONFIG, [RunSpec(seed=2, mode="laser+mag")], device="cpu", snapshot_iterations=SNAPS)
    s = engine.state
    history = []
    for e in range(60):
        occ_before = s.occupancy.numpy().copy()
        mag_before = s.mag_count.numpy().copy()
        engine.step()
        history.append((int(s.n_active.numpy()[0]), bool(np.array_equal(occ_before, s.occupancy.numpy())),
                        bool(np.array_equal(mag_before, s.mag_count.numpy()))))
    result, = engine.results()
    reloc = np.flatnonzero(result.relocalizing)
    np.testing.assert_array_equal(reloc, np.arange(36, 42))
    for e, (n, occ_same, mag_same) in enumerate(history):
        if 36 <= e < 42:
            assert occ_same and mag_same, e
            assert n == (256 if e < 41 else 32), e
        else:
            assert not occ_same, e            # every mapped entry changes the occupancy
            assert n == 32, e
    snaps = result.snapshots[36]
    assert sorted(snaps) == [0, 1, 2, 5]
    assert snaps[0].shape == (256, 3) and snaps[5].shape == (256, 3)
    # the reset spreads over the mapped area: far wider than the tracked cloud before the hijack;
    # yaw over the compass band (+-compass_error around atan2(By, Bx) of the magnetometer)
    assert np.ptp(snaps[0][:, 0]) > 3.0 and np.ptp(snaps[0][:, 2]) > 1.6 * CONFIG.compass_error
    assert result.spread[36] > 5 * result.spread[30]


def test_final_maps_equal_a_numpy_replay_of_every_scan_at_the_recorded_estimates(hijacked):
    """Occupancy: the NumPy beam update of every mapped entry's scan at that entry's estimate,
    relocalisation entries skipped, equals the engine's final log-odds cell for cell, but for rays
    passing within float32 rounding of a cell corner (float32 kernel vs float64 reference: measured
    one such pair of diagonal cells in ~6000 touched over 54 full scans; at most 0.2 % allowed). Magnetic map:
    the mean of the planar magnitudes of the entries whose estimate lies in each cell, NaN elsewhere."""
    c = CONFIG.replace(map_beam_stride=3)
    result, = run(hijacked, [RunSpec(seed=4, mode="laser+mag")], config=c, keep_maps=True)
    g, mg = result.grid, result.mag_grid
    occ = np.zeros((g.height, g.width))
    samples: dict = {}
    for e, step in enumerate(result.steps):
        if result.relocalizing[e]:
            continue
        pose = result.trajectory[e]
        marks = ref.scan_marks(g.width, g.height, (g.origin_x, g.origin_y), g.cell_size, pose,
                               hijacked.ranges[step].astype(np.float32), hijacked.beam_angles,
                               beam_stride=c.map_beam_stride, range_min=hijacked.range_min,
                               range_max=hijacked.range_max, free_clear_limit=c.free_clear_limit,
                               log_odds=occ, occupied_threshold=c.occupied_threshold)
        occ = ref.apply_marks(occ, marks, occupied=c.log_odds_occupied, free=c.log_odds_free, lo=c.log_odds_min,
                              hi=c.log_odds_max)
        samples.setdefault(mg.cell_of(*pose[:2]), []).append(hijacked.mag_planar[step])
    touched = np.count_nonzero(occ)
    assert touched > 1000
    mismatch = np.argwhere(np.abs(result.occupancy - occ) > 1e-5)
    assert len(mismatch) <= 0.002 * touched
    for iy, ix in mismatch:            # a corner case moves an update to a diagonal neighbour
        near = mismatch[np.max(np.abs(mismatch - [iy, ix]), axis=1) == 1]
        assert len(near) > 0, (iy, ix)
    want = np.full((mg.height, mg.width), np.nan)
    for (ix, iy), values in samples.items():
        want[iy, ix] = np.mean(np.array(values, np.float32))
    np.testing.assert_allclose(result.mag_map, want, rtol=1e-6)


def test_tracking_a_full_loop_without_hijack_stays_near_the_ground_truth():
    """The 204-step room loop, laser and laser+mag, three seeds. The SLAM frame is the start pose
    (0, -1, 0) (entry 0 applies control 0). Along the first straight no wall is in laser reach
    ahead, so the estimate drifts along the track with the configured motion noise (measured up to
    0.24 m over 4 recordings x 3 seeds x 2 modes); back at the start the loop is closed (final
    error measured <= 0.12 m, yaw <= 0.9 deg). Asserted: max < 0.35 m, final < 0.2 m and 2 deg."""
    loop = make_recording(204, seed=0)
    truth = loop.pose - np.array([0.0, -1.0, 0.0])
    specs = [RunSpec(seed=s, mode=m) for s in range(3) for m in ("laser+mag", "laser")]
    for result in run(loop, specs):
        err = np.hypot(*(result.trajectory[:, :2] - truth[:, :2]).T)
        yaw = np.degrees(abs((result.trajectory[-1, 2] - truth[-1, 2] + np.pi) % (2 * np.pi) - np.pi))
        assert err.max() < 0.35 and err[-1] < 0.2 and yaw < 2.0, (result.spec, err.max(), err[-1], yaw)


def test_bytes_per_run_bounds_what_the_engine_allocates(hijacked):
    """The reported bytes per run cover every per-run device array the engine allocates (within 10 %)
    and grow with the particle and grid sizes."""
    specs = [RunSpec(seed=s, mode="laser+mag") for s in range(3)]
    engine = Engine(hijacked, CONFIG, specs, device="cpu", snapshot_iterations=SNAPS)
    allocated = sum(getattr(engine.state, f.name).capacity for f in dataclasses.fields(FilterState)
                    if f.name != "entry")
    allocated += sum(getattr(engine.static, f.name).capacity for f in dataclasses.fields(engine.static))
    per_run = engine.bytes_per_run()
    assert allocated / 3 <= per_run <= 1.1 * allocated / 3
    # the planning estimate (run_batch's chunking) leaves room for one more hijack's snapshots
    planned = bytes_per_run(hijacked, CONFIG, snapshot_iterations=SNAPS)
    assert per_run <= planned <= per_run + 256 * 12 * len(SNAPS)
    bigger = bytes_per_run(hijacked, CONFIG.replace(hijack_particle_count=1024), snapshot_iterations=SNAPS)
    finer = bytes_per_run(hijacked, CONFIG.replace(cell_size=0.05), snapshot_iterations=SNAPS)
    assert bigger > per_run and finer > 3 * per_run // 2


def test_a_fork_tree_over_the_chunk_budget_is_refused(plain):
    per_run = bytes_per_run(plain, CONFIG, snapshot_iterations=SNAPS)
    with pytest.raises(MagslamError, match="over the chunk budget"):
        run(plain, [RunSpec(seed=1, mode="laser")], max_bytes=per_run - 1)
    flags = np.zeros(60, bool)
    flags[30] = True
    with pytest.raises(MagslamError, match="fork tree of 2 run"):
        run(plain, [RunSpec(seed=1, mode="laser"), RunSpec(seed=1, mode="laser", hijack=flags, fork_of=0,
                                                            fork_at=30)], max_bytes=per_run + 10)


@pytest.mark.parametrize("changes,message", [
    (dict(particle_count=0), "particle_count"),
    (dict(particle_count=2.5), "particle_count"),
    (dict(particle_count=500, hijack_particle_count=300), "hijack_particle_count"),
    (dict(reloc_iterations=0), "reloc_iterations"),
    (dict(speed_error=-0.1), "speed_error"),
    (dict(cell_size=0.0), "cell_size"),
    (dict(mag_sigma=float("nan")), "mag_sigma"),
    (dict(log_odds_free=0.4), "log_odds_free"),
    (dict(occupied_threshold=9.0), "occupied_threshold"),
    (dict(laser_model="lidar"), "laser_model"),
    (dict(resampler="residual"), "resampler"),
    (dict(mag_cell_size=0.05), "mag_cell_size"),
    (dict(reloc_mag_temperature_scale=0.0), "reloc_mag_temperature_scale"),
    (dict(reloc_resample_ess_ratio=-1.0), "reloc_resample_ess_ratio"),
    (dict(reloc_scan_match=1), "reloc_scan_match"),
    (dict(match_motion_bound=-1.0), "match_motion_bound"),
    (dict(match_motion_bound=float("inf")), "match_motion_bound"),
    (dict(match_motion_bound=True), "match_motion_bound"),
    (dict(match_motion_weight="yes"), "match_motion_weight"),
    (dict(match_degeneracy=1), "match_degeneracy"),
    (dict(loop_search=1), "loop_search"),
    (dict(loop_trigger=1.0), "loop_trigger"),
    (dict(loop_trigger=True), "loop_trigger"),
    (dict(loop_margin=0.9), "loop_margin"),
    (dict(loop_margin=float("nan")), "loop_margin"),
    (dict(loop_shift=0.0), "loop_shift"),
    (dict(loop_turn=4.0), "loop_turn"),
    (dict(loop_settle=-1), "loop_settle"),
    (dict(loop_settle=2.5), "loop_settle"),
    (dict(loop_settle=True), "loop_settle"),
    (dict(loop_settle=40000), "loop_settle"),
    (dict(loop_forget=1), "loop_forget"),
    (dict(odom_noise_prior=-1.0), "odom_noise_prior"),
    (dict(odom_noise_prior=float("nan")), "odom_noise_prior"),
    (dict(odom_noise_prior=True), "odom_noise_prior"),
])
def test_bad_filter_configs_are_magslam_errors_naming_the_field(changes, message):
    with pytest.raises(MagslamError, match=f"FilterConfig: {message}"):
        FilterConfig(**changes)


@pytest.mark.parametrize("changes", [dict(reloc_iterations=True), dict(graph="no")])
def test_non_integer_iterations_and_non_bool_graph_are_refused(changes):
    with pytest.raises(MagslamError, match="FilterConfig"):
        FilterConfig(**changes)


def test_unknown_config_fields_and_bad_runs_are_magslam_errors(plain):
    with pytest.raises(MagslamError, match="unknown field"):
        CONFIG.replace(particles=10)
    bad = [
        (RunSpec(seed=1, mode="both"), "unknown mode 'both'"),
        (RunSpec(seed=-1, mode="laser"), "seed must be an integer"),
        (RunSpec(seed=1, mode="laser", schedule=np.arange(50, 70)), "schedule holds steps outside"),
        (RunSpec(seed=1, mode="laser", schedule=np.array([], int)), "schedule must be a non-empty"),
        (RunSpec(seed=1, mode="laser", hijack=np.zeros(5, bool)), "hijack has 5 flags for 60"),
        (RunSpec(seed=1, mode="laser", fork_of=0, fork_at=3), "fork_of must index another run"),
    ]
    for spec, message in bad:
        with pytest.raises(MagslamError, match=message):
            run(plain, [spec])
    mismatch = RunSpec(seed=1, mode="laser", schedule=np.arange(1, 60), fork_of=0, fork_at=10)
    with pytest.raises(MagslamError, match="must equal those of run 0"):
        run(plain, [RunSpec(seed=1, mode="laser"), mismatch])
    with pytest.raises(MagslamError, match="unknown device"):
        run_batch(plain, CONFIG, [RunSpec(seed=1, mode="laser")], device="tpu")
    if not wp.is_cuda_available():
        with pytest.raises(MagslamError, match="CUDA device"):
            run_batch(plain, CONFIG, [RunSpec(seed=1, mode="laser")], device="cuda:0")


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
def test_on_cuda_with_graph_capture_runs_are_deterministic_independent_and_forks_replay(hijacked):
    """The captured CUDA step keeps the CPU's properties: same seed -> identical, a run alone ==
    the same run in a batch, a fork == a replay; and it tracks like the CPU run (within 0.3 m)."""
    flags = hijacked.hijack.copy()
    flags[20] = True
    target = RunSpec(seed=3, mode="laser+mag")
    specs = [RunSpec(seed=4, mode="mag"), target,
             RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=1, fork_at=20),
             RunSpec(seed=3, mode="laser+mag", hijack=flags)]
    a = run_batch(hijacked, CONFIG, specs, device="cuda:0", snapshot_iterations=SNAPS, keep_maps=True)
    b = run_batch(hijacked, CONFIG, [target], device="cuda:0", snapshot_iterations=SNAPS, keep_maps=True)
    c = run_batch(hijacked, CONFIG, [target], device="cuda:0", snapshot_iterations=SNAPS, keep_maps=True)
    assert_same(b[0], c[0])
    assert_same(a[1], b[0])
    assert_same(a[2], a[3])
    cpu, = run(hijacked, [target])
    assert np.hypot(*(cpu.trajectory[:36, :2] - b[0].trajectory[:36, :2]).T).max() < 0.3


def test_progress_counts_run_entries_up_to_the_total_across_chunks(hijacked):
    specs = [RunSpec(seed=1, mode="laser"), RunSpec(seed=2, mode="mag", schedule=np.arange(0, 30)),
             RunSpec(seed=3, mode="laser+mag")]
    per_run = bytes_per_run(hijacked, CONFIG, snapshot_iterations=SNAPS)
    seen = []
    run(hijacked, specs, max_bytes=2 * per_run, progress=lambda done, total: seen.append((done, total)))
    done = [d for d, _ in seen]
    assert {t for _, t in seen} == {150}
    assert done == sorted(done) and done[-1] == 150 and done[0] > 0


@pytest.mark.parametrize("design", [dict(), dict(map_design="particle", motion_model="odometry", particle_count=8,
                                                  hijack_particle_count=64, resample_ess_ratio=0.5),
                                    dict(map_design="particle", proposal="scanmatch", motion_model="odometry",
                                         particle_count=8, hijack_particle_count=64)])
def test_the_cpu_graph_replays_the_uncaptured_step_bit_for_bit(hijacked, design):
    """On the CPU the step is captured too (Warp's recorded launches): with forks, snapshots, a
    hijack and both map designs, every result equals the uncaptured step's."""
    config = CONFIG.replace(**design)
    flags = hijacked.hijack.copy()
    flags[20] = True
    specs = [RunSpec(seed=4, mode="mag"), RunSpec(seed=3, mode="laser+mag"),
             RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=1, fork_at=20),
             RunSpec(seed=5, mode="laser")]
    engine = Engine(hijacked, config, specs, device="cpu", snapshot_iterations=SNAPS, keep_maps=True)
    assert engine._graphs is not None            # the captured path is the one under test
    captured = engine.run()
    plain_step = run(hijacked, specs, config.replace(graph=False), keep_maps=True)
    for a, b in zip(captured, plain_step):
        assert_same(a, b)


def test_result_maps_are_the_runs_own_never_the_engines_memory(hijacked):
    """Engine.results hands each run a view of one host copy of the batch's maps: it does not
    share memory with the engine's state (on the CPU its arrays are host memory too), so an engine
    that keeps going leaves earlier results as they were."""
    specs = [RunSpec(seed=1, mode="laser+mag"), RunSpec(seed=2, mode="laser")]
    engine = Engine(hijacked, CONFIG, specs, device="cpu", snapshot_iterations=SNAPS, keep_maps=True)
    results = engine.run()
    kept = [(r.occupancy.copy(), r.mag_map.copy()) for r in results]
    state = engine.state.occupancy.numpy()
    for r in results:
        assert not np.shares_memory(r.occupancy, state)
        assert not np.shares_memory(r.mag_map, engine.state.mag_sum.numpy())
    engine.state.occupancy.fill_(7.0)
    engine.state.mag_sum.fill_(7.0)
    for r, (occ, mag) in zip(results, kept):
        np.testing.assert_array_equal(r.occupancy, occ)
        np.testing.assert_array_equal(r.mag_map, mag)
    np.testing.assert_array_equal(results[0].occupancy, run(hijacked, specs[:1], keep_maps=True)[0].occupancy)


def test_host_zeros_are_zero_warp_arrays_over_numpy_memory_that_kernels_write_and_that_stay_alive():
    """The engine's CPU state is allocated as NumPy zeros under Warp arrays (pages zero-filled on
    first touch instead of a memset of every map): zeros of the asked shape and type, written by
    kernels, and alive after the NumPy name is gone."""
    import gc

    from magslam_warp.engine.state import host_zeros

    for base_pages in (False, True):
        for shape, dtype, want in ((7, wp.float32, (7,)), ((3, 4), wp.int32, (3, 4)), ((2, 5), wp.vec3, (2, 5)),
                                   (11, wp.uint8, (11,))):
            a = host_zeros(shape, dtype, base_pages=base_pages)
            assert a.shape == want and a.dtype == dtype and a.device.is_cpu
            assert not a.numpy().any()
        a = host_zeros((2, 5), wp.vec3, base_pages=base_pages)
        gc.collect()
        a.fill_(wp.vec3(1.0, 2.0, 3.0))
        np.testing.assert_array_equal(a.numpy(), np.tile(np.float32([1, 2, 3]), (2, 5, 1)))
        b = host_zeros(1000, wp.float32, base_pages=base_pages)
        wp.copy(b, wp.array(np.arange(1000, dtype=np.float32), device="cpu"))
        np.testing.assert_array_equal(b.numpy(), np.arange(1000))
        assert host_zeros((0, 3), wp.float32, base_pages=base_pages).shape == (0, 3)
        # a large map's pages come one by one: an array of 64 MB, written in one band, holds
        # zeros around the band and the band's values
        big = host_zeros((4096, 4096), wp.float32, base_pages=base_pages)
        del a, b
        gc.collect()
        band = wp.array(np.full((16, 4096), 2.5, np.float32), device="cpu")
        wp.copy(big, band, dest_offset=2000 * 4096, count=16 * 4096)
        got = big.numpy()
        assert (got[2000:2016] == 2.5).all() and not got[:2000].any() and not got[2016:].any()


def test_host_zeros_reports_memory_the_os_refuses_as_a_memory_error(monkeypatch):
    """An anonymous mapping the OS refuses (ENOMEM) is a MemoryError naming the size, as np.zeros's."""
    import errno

    from magslam_warp.engine import state

    def refuse(*args, **kwargs):
        raise OSError(errno.ENOMEM, "Cannot allocate memory")

    monkeypatch.setattr(state.mmap, "mmap", refuse)
    with pytest.raises(MemoryError, match="4000 bytes"):
        state.host_zeros(1000, wp.float32, base_pages=True)


def test_chunks_keep_their_map_rows_within_int32_indices(plain, monkeypatch):
    """A chunk holds its maps a map a row, so only the rows are capped by an int32 index, not the
    cells of all maps together: the cap is 2^31 - 1 maps; with it lowered to 2.5 runs' maps, 5
    runs go in chunks of 2 and give the results of one chunk of 5; a fork tree over the cap is
    refused; a grid whose one row would be over an int32 stride is refused."""
    import magslam_warp.engine.batch as batch
    import magslam_warp.engine.state as state_mod
    from magslam_warp.engine.engine import storage_grids

    assert batch.max_runs_per_chunk(plain, CONFIG) == (2**31 - 1) // CONFIG.maps_per_run
    particle = design_config("particle")
    assert batch.max_runs_per_chunk(plain, particle) == (2**31 - 1) // particle.particle_count
    specs = [RunSpec(seed=s, mode="laser") for s in range(5)]
    whole = run(plain, specs)
    grid, _ = storage_grids(plain, CONFIG)
    monkeypatch.setattr(state_mod, "MAX_STRIDE_BYTES", grid.cells * state_mod.ROW_BYTES_PER_CELL - 1)
    with pytest.raises(MagslamError, match=f"a map of {grid.width} x {grid.height} cells is over"):
        batch.max_runs_per_chunk(plain, CONFIG)
    monkeypatch.setattr(state_mod, "MAX_STRIDE_BYTES", 2**31 - 1)
    monkeypatch.setattr(batch, "MAX_ELEMENTS", int(2.5 * CONFIG.maps_per_run))
    assert batch.max_runs_per_chunk(plain, CONFIG) == 2
    sizes = []
    real_engine = batch.Engine
    monkeypatch.setattr(batch, "Engine", lambda rec, cfg, chunk, **kw: sizes.append(len(chunk)) or real_engine(
        rec, cfg, chunk, **kw))
    for a, b in zip(run(plain, specs), whole):
        assert_same(a, b)
    assert sizes == [2, 2, 1]
    flags = np.zeros(60, bool)
    flags[30] = True
    tree = [RunSpec(seed=1, mode="laser")] + [RunSpec(seed=1, mode="laser", hijack=flags, fork_of=0, fork_at=30)] * 2
    with pytest.raises(MagslamError, match="more maps than one engine can index"):
        run(plain, tree)


def test_an_engine_made_directly_refuses_a_row_over_an_int32_stride(plain, monkeypatch):
    """Not only run_batch's planner: an Engine made by hand (as localize makes one) refuses a grid
    whose one row would be over an int32 stride, before it allocates (Warp would wrap the stride
    and alias the rows of its runs' maps without a word)."""
    import magslam_warp.engine.state as state_mod
    from magslam_warp.engine.engine import storage_grids

    grid, _ = storage_grids(plain, CONFIG)
    monkeypatch.setattr(state_mod, "MAX_STRIDE_BYTES", grid.cells * state_mod.ROW_BYTES_PER_CELL - 1)
    with pytest.raises(MagslamError, match=f"a map of {grid.width} x {grid.height} cells is over"):
        Engine(plain, CONFIG, [RunSpec(seed=0, mode="laser"), RunSpec(seed=1, mode="laser")], device="cpu")
    monkeypatch.setattr(state_mod, "MAX_STRIDE_BYTES", grid.cells * state_mod.ROW_BYTES_PER_CELL)
    Engine(plain, CONFIG, [RunSpec(seed=0, mode="laser")], device="cpu")       # a row just within: made


def test_every_real_valued_field_must_fit_the_kernels_float32():
    """The kernels take float32: a finite value beyond it (1e39) became inf there and NaN poses
    (odom_noise_prior=1e39 or odom_srr=1e39: every trajectory NaN, records from them corrupted);
    now every field whose default is a real number refuses it, naming the field."""
    real = [f.name for f in dataclasses.fields(FilterConfig) if type(f.default) is float]
    assert {"odom_noise_prior", "odom_srr", "match_motion_bound", "log_odds_min"} <= set(real)
    for name in real:
        for value in (1e39, -1e39):
            with pytest.raises(MagslamError, match=f"FilterConfig: {name} = .*"):
                FilterConfig(**{name: value})
    FilterConfig(odom_noise_prior=1e38, match_minimum_score=3e38)       # large but float32: accepted
