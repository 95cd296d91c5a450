"""The per-particle map design (a Rao-Blackwellized filter) and the scan-matched proposal in the
engine: selective resampling, maps that follow their particles, determinism, batch independence,
forks == replays, and every design x proposal x mode running (tiny recordings, CPU)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp

from magslam_warp.engine import Engine, FilterConfig, RunSpec, run_batch
from magslam_warp.engine.state import FilterState
from test_engine import assert_same
from test_engine_support import make_recording

PARTICLE = FilterConfig(particle_count=8, hijack_particle_count=64, reloc_iterations=6, map_design="particle",
                        motion_model="odometry", resample_ess_ratio=0.5)
SNAPS = (0, 1, 2)


@pytest.fixture(scope="module")
def plain():
    return make_recording(60, seed=0)


@pytest.fixture(scope="module")
def hijacked():
    return make_recording(60, seed=1, hijack_at=36)


def run(recording, specs, config=PARTICLE, **kw):
    return run_batch(recording, config, specs, device="cpu", snapshot_iterations=SNAPS, **kw)


def fork_and_replay(recording, config):
    """Seed 5, laser: a run, its fork with a hijack at entry 30, and the replay of that hijacked
    schedule from the start (a fork must equal its replay), with maps."""
    flags = np.zeros(60, bool)
    flags[30] = True
    return run(recording, [RunSpec(seed=5, mode="laser"), RunSpec(seed=5, mode="laser", hijack=flags, fork_of=0,
                                                                 fork_at=30),
                           RunSpec(seed=5, mode="laser", hijack=flags)], config, keep_maps=True)


def stepped(recording, config, spec, entries):
    engine = Engine(recording, config, [spec], device="cpu", snapshot_iterations=SNAPS)
    for _ in range(entries):
        engine.step()
    return engine


@pytest.mark.parametrize("proposal", ["none", "scanmatch", "scanmatch+degeneracy"])
def test_same_seed_same_result_alone_or_in_a_batch(hijacked, proposal):
    config = PARTICLE.replace(proposal=proposal.split("+")[0], match_degeneracy=proposal.endswith("degeneracy"))
    target = RunSpec(seed=3, mode="laser+mag")
    a, = run(hijacked, [target], config, keep_maps=True)
    b, = run(hijacked, [target], config, keep_maps=True)
    assert_same(a, b)
    np.testing.assert_array_equal(a.online_trajectory, b.online_trajectory)
    flags = np.zeros(60, bool)
    flags[20] = True
    batch = run(hijacked, [RunSpec(seed=4, mode="mag"), target, RunSpec(seed=3, mode="laser", hijack=flags)],
                config, keep_maps=True)
    assert_same(a, batch[1])
    c, = run(hijacked, [RunSpec(seed=8, mode="laser+mag")], config)
    assert not np.array_equal(a.trajectory, c.trajectory)


@pytest.mark.parametrize("proposal", ["none", "scanmatch"])
def test_a_fork_at_a_hijack_equals_a_replay_from_the_start(plain, proposal):
    config = PARTICLE.replace(proposal=proposal)
    got = fork_and_replay(plain, config)
    assert_same(got[1], got[2])
    # the fork's online estimate is its parent's up to the fork (the smoothed trajectory is not:
    # before a hijack it follows the best particle at the hijack, not the one at the end)
    np.testing.assert_array_equal(got[1].online_trajectory[:30], got[0].online_trajectory[:30])


def test_above_the_ess_threshold_particles_are_never_resampled(plain):
    """With a threshold no ESS falls under, no entry resamples: every slot's parent is itself, every
    particle keeps the map it started with, and the weights accumulate instead (ESS below n)."""
    engine = stepped(plain, PARTICLE.replace(resample_ess_ratio=1e-6), RunSpec(seed=2, mode="laser"), 60)
    s = engine.state
    np.testing.assert_array_equal(s.hist_parent.numpy()[0], np.tile(np.arange(8), (60, 1)))
    np.testing.assert_array_equal(s.map_index.numpy()[0, :8], np.arange(8))
    assert s.ess.numpy()[0] < 7.9
    always = stepped(plain, PARTICLE.replace(resample_ess_ratio=1.0), RunSpec(seed=2, mode="laser"), 60)
    assert (always.state.hist_parent.numpy()[0] != np.arange(8)).any()


def test_each_map_is_written_from_its_own_particles_path(plain):
    """Without resampling, map m is built along particle m's own poses: the maps differ from each
    other, the final map is the best particle's, and the reported trajectory is that particle's path."""
    config = PARTICLE.replace(resample_ess_ratio=1e-6)
    engine = stepped(plain, config, RunSpec(seed=2, mode="laser"), 60)
    s = engine.state
    occ = s.occupancy.numpy().reshape(8, -1)
    assert not np.array_equal(occ[0], occ[1])
    result, = engine.results()
    best = int(s.best.numpy()[0])
    np.testing.assert_array_equal(result.trajectory, s.hist_pose.numpy()[0, :, best].astype(np.float64))
    assert not np.array_equal(result.trajectory, result.online_trajectory)


def test_after_a_hijack_every_particle_uses_the_best_map_then_each_gets_its_own_copy(hijacked):
    """Hijack at entry 36, K = 6: while relocalising all particles index one map; when the count
    drops back every particle owns a distinct map, all identical copies of that one at first."""
    config = PARTICLE.replace(reloc_convergence_spread=0.0)
    engine = stepped(hijacked, config, RunSpec(seed=1, mode="laser"), 37)
    s = engine.state
    assert s.n_active.numpy()[0] == 64
    assert len(set(s.map_index.numpy()[0, :64])) == 1
    frozen = s.occupancy.numpy().copy()
    for _ in range(4):
        engine.step()
    np.testing.assert_array_equal(s.occupancy.numpy(), frozen)   # no map updates while relocalising
    engine.step()                                                 # the last of K: back to 8 particles
    assert s.n_active.numpy()[0] == 8
    index = s.map_index.numpy()[0, :8]
    assert sorted(index) == list(range(8))
    occ = s.occupancy.numpy().reshape(8, -1)
    for m in range(8):
        np.testing.assert_array_equal(occ[m], occ[index[0]])


@pytest.mark.parametrize("map_design", ["shared", "particle"])
@pytest.mark.parametrize("proposal", ["none", "scanmatch"])
def test_every_design_proposal_and_mode_tracks_the_loop(map_design, proposal):
    recording = make_recording(50, seed=0)
    config = PARTICLE.replace(map_design=map_design, proposal=proposal, hijack_particle_count=8)
    truth = recording.pose - np.array([0.0, -1.0, 0.0])
    for result in run(recording, [RunSpec(seed=0, mode=m) for m in ("laser", "laser+mag", "mag")], config,
                      keep_maps=True):
        err = np.hypot(*(result.trajectory[:, :2] - truth[:, :2]).T)
        assert np.isfinite(result.trajectory).all() and err.max() < 0.6, (map_design, proposal, result.spec.mode,
                                                                          err.max())
        assert result.occupancy is not None and (result.occupancy > 0).any()


def test_linear_and_angular_update_gate_which_scans_are_processed(plain):
    """Scans are processed once odometry has moved linear_update (or turned angular_update): fewer
    entries resample or map than with every scan, and the first entry always maps."""
    every = stepped(plain, PARTICLE.replace(resample_ess_ratio=1.0), RunSpec(seed=2, mode="laser"), 60)
    gated = stepped(plain, PARTICLE.replace(resample_ess_ratio=1.0, linear_update=0.2, angular_update=0.5),
                    RunSpec(seed=2, mode="laser"), 60)
    moved = lambda e: (e.state.hist_parent.numpy()[0] != np.arange(8)).any(axis=1).sum()
    speed = np.abs(plain.control[:, 1] * plain.control[:, 0]).sum()
    assert moved(gated) < moved(every)
    assert moved(gated) <= speed / 0.2 + 2


def test_bytes_per_run_covers_the_per_particle_maps(hijacked):
    specs = [RunSpec(seed=s, mode="laser+mag") for s in range(2)]
    engine = Engine(hijacked, PARTICLE, specs, device="cpu", snapshot_iterations=SNAPS)
    allocated = sum(getattr(engine.state, f.name).capacity for f in dataclasses.fields(FilterState)
                    if f.name != "entry")
    allocated += sum(getattr(engine.static, f.name).capacity for f in dataclasses.fields(engine.static))
    per_run = engine.bytes_per_run()
    assert allocated / 2 <= per_run <= 1.1 * allocated / 2
    shared = Engine(hijacked, PARTICLE.replace(map_design="shared"), specs, device="cpu",
                    snapshot_iterations=SNAPS).bytes_per_run()
    assert per_run > 6 * shared


def test_design_config_selects_gmappings_filter_or_the_papers_and_refuses_unknown_names():
    from magslam_warp.engine.config import PARTICLE_DESIGN, design_config
    from magslam_warp.errors import MagslamError

    particle = design_config("particle")
    assert {k: getattr(particle, k) for k in PARTICLE_DESIGN} == PARTICLE_DESIGN
    assert particle.maps_per_run == 30 and particle.hijack_particle_count >= 30
    back = design_config("shared", base=particle)
    assert back.map_design == "shared" and back.particle_count == FilterConfig().particle_count
    assert back.maps_per_run == 1 and back.linear_update == 0.0 and back.resample_ess_ratio == 1.0
    assert design_config("particle", "none").proposal == "none"
    assert design_config(None, "scanmatch").map_design == "shared"
    with pytest.raises(MagslamError, match="unknown map design 'tree'"):
        design_config("tree")
    with pytest.raises(MagslamError, match="unknown proposal"):
        design_config("shared", "icp")
    with pytest.raises(MagslamError, match="map_design"):
        FilterConfig(map_design="tree")
    with pytest.raises(MagslamError, match="motion_model"):
        FilterConfig(motion_model="ackermann")
    with pytest.raises(MagslamError, match="match_gain"):
        FilterConfig(match_gain=0.0)


def test_localization_on_a_saved_map_refuses_the_particle_design(plain):
    from magslam_warp.engine.fixed_map import fixed_maps
    from magslam_warp.errors import MagslamError

    maps = fixed_maps(PARTICLE, occupancy=np.zeros((20, 20), np.int8), resolution=PARTICLE.cell_size,
                      origin=(-1.0, -1.0))
    with pytest.raises(MagslamError, match="map_design 'shared'"):
        Engine(plain, PARTICLE, [RunSpec(seed=0, mode="laser")], device="cpu", fixed_maps=maps)


@pytest.mark.parametrize("map_design", ["particle", "shared"])
def test_the_match_table_changes_no_result_of_a_relocalising_cloud_scored_at_its_poses(plain, hijacked, monkeypatch,
                                                                                       map_design):
    """The scan-matched proposal with reloc_scan_match False scores relocalising clouds from the
    per-run match table: with a hijack, a fork at a hijack and a fork in the middle of a
    relocalisation (the fork builds its own table), every result equals the engine's without the
    table (the window search at every beam), bit for bit; the table is built and used."""
    import magslam_warp.engine.engine as engine_mod

    config = PARTICLE.replace(map_design=map_design, proposal="scanmatch", reloc_scan_match=False,
                              reloc_convergence_spread=0.0)
    flags = np.zeros(60, bool)
    flags[30] = True
    specs = [RunSpec(seed=5, mode="laser"), RunSpec(seed=5, mode="laser", hijack=flags, fork_of=0, fork_at=30),
             RunSpec(seed=5, mode="laser", hijack=flags, fork_of=0, fork_at=30),
             RunSpec(seed=6, mode="laser+mag", hijack=flags)]
    specs[2] = RunSpec(seed=5, mode="laser", hijack=flags, fork_of=1, fork_at=33)     # mid-relocalisation
    engine = Engine(plain, config, specs, device="cpu", snapshot_iterations=SNAPS, keep_maps=True)
    assert engine.match_table and sorted(engine.tables_at) == [30, 33]
    with_table = engine.run()
    assert engine.state.match_table.numpy().any()
    monkeypatch.setattr(engine_mod, "uses_match_table", lambda *a, **k: False)
    without = run(plain, specs, config, keep_maps=True)
    for a, b in zip(with_table, without):
        assert_same(a, b)
    relocalised, = run(hijacked, [RunSpec(seed=2, mode="laser")], config, keep_maps=True)
    monkeypatch.undo()
    assert_same(relocalised, run(hijacked, [RunSpec(seed=2, mode="laser")], config, keep_maps=True)[0])
    assert relocalised.relocalizing.any()


def test_the_motion_bound_leaves_the_papers_design_untouched(plain):
    """The bound belongs to the scan-matched proposal: with proposal 'none' any bound, weight and
    degeneracy setting gives the same result bit for bit (nothing is launched for it)."""
    config = PARTICLE.replace(proposal="none", map_design="shared")
    a, = run(plain, [RunSpec(seed=2, mode="laser+mag")], config.replace(match_motion_bound=0.0), keep_maps=True)
    b, = run(plain, [RunSpec(seed=2, mode="laser+mag")], config.replace(match_motion_bound=2.0,
                                                                        match_motion_weight=False,
                                                                        match_degeneracy=True), keep_maps=True)
    assert_same(a, b)


@pytest.mark.parametrize("map_design", ["shared", "particle"])
def test_the_motion_prior_is_anchored_at_each_processed_scan(plain, map_design):
    """With the scan-matched proposal, after a processed entry each particle's anchor is its pose
    (after resampling) and the odometry since restarts at 0; after an entry that only moves, the
    odometry since is the composition of the entries' arcs since then (to 1e-4 m, 1e-5 rad), and its
    covariance grows; the bound is off at entry 0 only (no relocalisation or gap here)."""
    import scanmatch_refs as ref

    config = PARTICLE.replace(proposal="scanmatch", map_design=map_design, linear_update=0.2, angular_update=0.5)
    engine = Engine(plain, config, [RunSpec(seed=2, mode="laser")], device="cpu", snapshot_iterations=SNAPS)
    delta, processed, moved_only = np.zeros(3), 0, 0
    previous = 0.0
    for e in range(30):
        engine.step()
        s = engine.state
        n = int(s.n_active.numpy()[0])
        assert s.prior_on.numpy()[0] == (0 if e == 0 else 1)
        if s.process.numpy()[0]:
            np.testing.assert_array_equal(s.prior_anchor.numpy()[0, :n], s.particles.numpy()[0, :n])
            assert np.all(s.prior_delta.numpy()[0] == 0) and np.all(s.prior_cov.numpy()[0] == 0)
            delta, previous = np.zeros(3), 0.0
            processed += 1
        else:
            dt, v, w = (float(x) for x in plain.control[e])
            delta = ref.compose(delta, ref.arc(v, w, dt))
            got = s.prior_delta.numpy()[0].astype(np.float64)
            np.testing.assert_allclose(got[:2], delta[:2], atol=1e-4)   # float32 arcs
            assert abs(ref.angle_diff(got[2], delta[2])) < 1e-5
            trace = float(np.trace(s.prior_cov.numpy()[0]))
            assert trace > previous
            previous = trace
            moved_only += 1
    assert processed >= 3 and moved_only >= 3


def kicked(recording):
    """``recording`` with its odometry turning 0.4 rad too far at entries 12, 24 and 45: three scans
    whose motion-model draw (and so the climb) starts far off, which the loop search corrects."""
    control = recording.control.copy()
    control[[12, 24, 45], 2] += 2.0
    return dataclasses.replace(recording, control=control)


def test_the_loop_search_leaves_the_papers_design_untouched(plain):
    """The loop search belongs to the scan-matched proposal: with proposal 'none' it launches
    nothing, bit for bit the same result whatever its settings."""
    config = PARTICLE.replace(proposal="none", map_design="shared")
    rec = kicked(plain)
    a, = run(rec, [RunSpec(seed=2, mode="laser+mag")], config.replace(loop_search=False), keep_maps=True)
    b, = run(rec, [RunSpec(seed=2, mode="laser+mag")], config.replace(loop_search=True, loop_trigger=0.0,
                                                                      loop_margin=1.0), keep_maps=True)
    assert_same(a, b)


@pytest.mark.parametrize("map_design", ["shared", "particle"])
def test_the_loop_search_is_deterministic_batch_independent_and_forks_equal_replays(plain, hijacked, map_design):
    """On recordings whose odometry is kicked 0.4 rad at three scans the loop search moves the cloud
    (else this test would test nothing; walls count once older than 3 scans, not the default 40: the
    recordings are 60 scans long, and the closures then move young walls too), and a run gives the
    same result alone, again, or in a batch beside others, and a fork at a hijack (after two moves,
    before the third) equals the replay from the start; without the search the result differs."""
    config = PARTICLE.replace(proposal="scanmatch", map_design=map_design, loop_search=True, loop_settle=3)
    plain, hijacked = kicked(plain), kicked(hijacked)
    for recording in (plain, hijacked):
        engine = stepped(recording, config, RunSpec(seed=3, mode="laser"), 60)
        assert engine.state.loop_closures.numpy()[0] >= 2
    target = RunSpec(seed=3, mode="laser")
    a, = run(hijacked, [target], config, keep_maps=True)
    b, = run(hijacked, [target], config, keep_maps=True)
    assert_same(a, b)
    batch = run(hijacked, [RunSpec(seed=4, mode="laser+mag"), target], config, keep_maps=True)
    assert_same(a, batch[1])
    off, = run(hijacked, [target], config.replace(loop_search=False), keep_maps=True)
    assert not np.array_equal(a.trajectory, off.trajectory)
    got = fork_and_replay(plain, config)
    assert_same(got[1], got[2])


def test_the_loop_search_grid_and_its_bytes(plain):
    """The loop search's grid covers loop_shift and loop_turn at the gap search's steps (two first
    climb steps in x, y, one in yaw); it is allocated only with the scan-matched proposal and
    loop_search on, and bytes_per_run counts its scratch (score + pose per slot; one slot when off),
    its settled map and the maps' wall ages."""
    from magslam_warp.engine.engine import bytes_per_run, loop_search_for, storage_grids
    config = PARTICLE.replace(proposal="scanmatch", loop_shift=0.7, loop_turn=0.32)
    grid = loop_search_for(plain, config)
    assert grid.row_slots == 2 * 7 + 1 and grid.yaw_slots == 2 * 7 + 1
    assert grid.linear_step == pytest.approx(2 * config.match_linear_step)
    assert loop_search_for(plain, config.replace(proposal="none")) is None
    assert loop_search_for(plain, config.replace(loop_search=False)) is None
    cells = storage_grids(plain, config)[0].cells
    # scratch (score + pose per slot), the settled map (4 bytes a cell of one map), clock and row
    # index (the fixed bytes), and the wall ages (2 bytes a cell of every map) where loop_settle > 0
    assert bytes_per_run(plain, config) - bytes_per_run(plain, config.replace(loop_search=False)) \
        == 16 * (grid.yaw_slots * grid.row_slots - 1) + 4 * cells + 2 * cells * config.maps_per_run
    assert bytes_per_run(plain, config) - bytes_per_run(plain, config.replace(loop_settle=0)) \
        == 2 * cells * config.maps_per_run


@pytest.mark.parametrize("proposal", ["none", "scanmatch"])
def test_the_global_search_keeps_forks_equal_to_replays_and_runs_independent_of_the_batch(plain, proposal):
    config = PARTICLE.replace(proposal=proposal, reloc_global_search=True, reloc_search_candidates=8)
    flags = np.zeros(60, bool)
    flags[30] = True
    target = RunSpec(seed=5, mode="laser+mag", hijack=flags)
    got = run(plain, [RunSpec(seed=5, mode="laser+mag"), RunSpec(seed=5, mode="laser+mag", hijack=flags, fork_of=0,
                                                                  fork_at=30),
                      target, RunSpec(seed=6, mode="laser", hijack=flags)], config, keep_maps=True)
    assert_same(got[1], got[2])
    alone, = run(plain, [target], config, keep_maps=True)
    assert_same(alone, got[2])
    # the search moved the seeded part of the reset cloud; the uniform tenth is the reset's own draws
    uniform, = run(plain, [target], config.replace(reloc_global_search=False))
    seeded = 64 - int(np.floor(config.reloc_search_uniform * 64))
    a, b = alone.snapshots[30][0], uniform.snapshots[30][0]
    assert a.shape == b.shape == (64, 3)
    np.testing.assert_array_equal(a[seeded:], b[seeded:])
    assert not np.array_equal(a[:seeded], b[:seeded])


def test_bytes_per_run_covers_the_global_search(hijacked):
    config = PARTICLE.replace(reloc_global_search=True, reloc_search_candidates=8)
    specs = [RunSpec(seed=s, mode="laser+mag") for s in range(2)]
    engine = Engine(hijacked, config, specs, device="cpu", snapshot_iterations=SNAPS)
    assert engine.global_search is not None
    searched = sum(a.capacity for a in vars(engine.global_search).values() if isinstance(a, wp.array)) / 2
    extra = engine.bytes_per_run() - Engine(hijacked, PARTICLE, specs, device="cpu",
                                            snapshot_iterations=SNAPS).bytes_per_run()
    assert searched <= extra <= searched + 16


@pytest.mark.parametrize("map_design", ["shared", "particle"])
def test_the_learned_heading_noise_forks_with_its_run_and_leaves_others_alone(plain, map_design):
    """With the scan-matched proposal and ``odom_noise_prior`` 10 each run learns its heading noise
    factor from its matches: by entry 30 it has left 1 (the recording's odometry is not GMapping's
    robot's), a fork at 30 (which must take the parent's factor, sum and count) equals a replay from
    the start, a run gives the same result alone or beside another, and with ``odom_noise_prior`` 0
    (the default) the factor stays exactly 1 and the result differs; the paper's design (proposal
    'none') never learns."""
    config = PARTICLE.replace(proposal="scanmatch", map_design=map_design, odom_noise_prior=10.0)
    engine = stepped(plain, config, RunSpec(seed=5, mode="laser"), 30)
    learned = float(engine.state.odom_scale.numpy()[0])
    assert engine.state.odom_count.numpy()[0] >= 5 and abs(learned - 1.0) > 0.05
    fixed = stepped(plain, config.replace(odom_noise_prior=0.0), RunSpec(seed=5, mode="laser"), 30)
    assert fixed.state.odom_scale.numpy()[0] == 1.0 and fixed.state.odom_count.numpy()[0] == 0
    none = stepped(plain, config.replace(proposal="none"), RunSpec(seed=5, mode="laser"), 30)
    assert none.state.odom_scale.numpy()[0] == 1.0 and none.state.odom_count.numpy()[0] == 0
    got = fork_and_replay(plain, config)
    assert_same(got[1], got[2])
    alone, = run(plain, [RunSpec(seed=5, mode="laser")], config, keep_maps=True)
    assert_same(alone, got[0])
    off, = run(plain, [RunSpec(seed=5, mode="laser")], config.replace(odom_noise_prior=0.0), keep_maps=True)
    assert not np.array_equal(alone.trajectory, off.trajectory)



def noisier(recording):
    """``recording`` with odometry far noisier than GMapping's model (1 m/s and 1 rad/s a step, about
    4 times the model at 0.3 m between processed scans)."""
    rng = np.random.default_rng(7)
    control = recording.control.astype(np.float64).copy()
    control[:, 1:3] += rng.normal(0.0, 1.0, (len(control), 2))
    return dataclasses.replace(recording, control=control.astype(np.float32), odometry=None)


def test_the_motion_search_learns_moves_forks_and_leaves_others_alone(plain):
    """With ``motion_search`` on odometry noisier than the model, a run learns variance coefficients
    above GMapping's from its matches and moves its cloud where a climbed scan misfits (at least
    once); a fork at 30 (which must take the parent's model and moves) equals a replay from the start,
    a run gives the same result alone or beside another; off (the default), nothing is learned,
    nothing moves, and the result differs."""
    rec = noisier(plain)
    config = PARTICLE.replace(proposal="scanmatch", motion_search=True, linear_update=0.3, angular_update=0.3)
    engine = stepped(rec, config, RunSpec(seed=5, mode="laser"), 60)
    gmapping = config.odom_str ** 2 + config.odom_srr ** 2 + config.odom_stt ** 2 + config.odom_srt ** 2
    assert engine.state.motion_moves.numpy()[0] >= 1 and engine.state.motion_noise.numpy()[0].sum() > 2 * gmapping
    off = stepped(rec, config.replace(motion_search=False), RunSpec(seed=5, mode="laser"), 60)
    assert off.state.motion_moves.numpy()[0] == 0 and off.state.motion_count.numpy()[0] == 0
    searched, = run(rec, [RunSpec(seed=5, mode="laser")], config, keep_maps=True)
    without, = run(rec, [RunSpec(seed=5, mode="laser")], config.replace(motion_search=False), keep_maps=True)
    assert not np.array_equal(searched.trajectory, without.trajectory)
    got = fork_and_replay(rec, config)
    assert_same(got[1], got[2])
    assert_same(searched, got[0])
