"""benchmarks/lookalike.py: the frozen map it keeps of a watched fork is that fork's own map, so its
offline scores of the particles the fork weighed are the fork's own log-weights (README cites it)."""

from __future__ import annotations


import numpy as np

from magslam_warp.engine import FilterConfig, RunSpec
from bench_support import load_benchmark
from test_engine_support import make_recording

def test_a_watched_forks_offline_scores_are_its_own_laser_weights():
    """Run 1 of three (a fork, as lookalike's run_point makes them): its kept map scores the
    particles it weighed while relocalizing as the engine did (the map is frozen then), paired with
    the poses as they were scored, not as resampled after."""
    la = load_benchmark("lookalike")
    rec = make_recording(36, seed=1)
    config = FilterConfig(particle_count=8, hijack_particle_count=16, reloc_iterations=3)
    h = 24
    flags = np.zeros(rec.step_count, bool)
    flags[h] = True
    specs = [RunSpec(seed=0, mode="laser"), RunSpec(seed=0, mode="laser", hijack=flags, fork_of=0, fork_at=h),
             RunSpec(seed=1, mode="laser")]
    engine = la.ProbeEngine(rec, config, specs, device="cpu", watch={1: (h, h + config.reloc_iterations)})
    engine.run()
    records = engine.records[1]
    assert records and all(r["reloc"] for r in records)
    cast, fill = engine.maps[1]
    assert cast.size == engine.grid.cells and cast.any()       # one map, with walls on it
    for r in records:
        poses = r["poses"][None]
        scored = la.score_poses(engine, engine.maps[1], np.array([int(engine.runs[1].schedule[r["entry"]])]), poses)
        np.testing.assert_allclose(scored["laser"][0], r["laser"], rtol=1e-6, atol=1e-6)
