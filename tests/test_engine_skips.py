"""Work the engine skips because it cannot change a result: the window searches' bound and empty
maps (kernels.gapsearch) and the relocalising runs' unread scores (kernels.scanmatch). The engine's
results must equal those of the full work bit for bit (tiny recording, CPU, the particle design
with the scan-matched proposal, a marked hijack and a fork)."""

from __future__ import annotations

import numpy as np
import pytest

import magslam_warp.engine.engine as engine_mod
from magslam_warp.engine import Engine, FilterConfig, RunSpec
from test_engine import SNAPS, assert_same
from test_engine_support import make_recording

CONFIG = FilterConfig(map_design="particle", proposal="scanmatch", motion_model="odometry", particle_count=8,
                      hijack_particle_count=160, reloc_iterations=6, reloc_scan_match=False)


@pytest.fixture(scope="module")
def hijacked():
    """60 steps with the robot carried back to the start before step 36."""
    return make_recording(60, seed=1, hijack_at=36)


def run_engine(recording, full: bool, monkeypatch, counts: dict):
    """The engine's results; with ``full`` every window candidate scored in full and every
    relocalising score computed. ``counts`` gets the runs that searched a loop window and the
    launches that scored relocalising runs."""
    with monkeypatch.context() as m:
        if full:
            m.setattr(engine_mod, "gap_search_params", lambda **kw: orig_params(**kw, bounded=False))
        orig_match = engine_mod.launch_scan_match

        def match(*args, **kwargs):
            if full:
                kwargs["relocalizing_scores"] = True
            if kwargs.get("reloc_left") is not None and (kwargs["reloc_left"].numpy() > 0).any():
                counts["reloc_launches"] = counts.get("reloc_launches", 0) + 1
            return orig_match(*args, **kwargs)

        orig_search = engine_mod.launch_loop_search

        def search(*args, **kwargs):
            orig_search(*args, **kwargs)
            counts["searches"] = counts.get("searches", 0) + int(args[13].numpy().sum())

        m.setattr(engine_mod, "launch_scan_match", match)
        m.setattr(engine_mod, "launch_loop_search", search)
        flags = recording.hijack.copy()
        flags[20] = True
        specs = [RunSpec(seed=3, mode="laser+mag"), RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=0,
                                                             fork_at=20), RunSpec(seed=5, mode="laser")]
        engine = Engine(recording, CONFIG.replace(graph=False), specs, device="cpu", snapshot_iterations=SNAPS,
                        keep_maps=True)
        return engine.run()


orig_params = engine_mod.gap_search_params


def test_the_skipped_work_changes_no_result(hijacked, monkeypatch):
    """Bounded window search + unscored relocalising clouds == full window search + full scores, bit
    for bit (trajectories, records, snapshots, maps), with loop searches and relocalising runs
    taking place (otherwise the test would exercise nothing)."""
    full_counts, fast_counts = {}, {}
    full = run_engine(hijacked, True, monkeypatch, full_counts)
    fast = run_engine(hijacked, False, monkeypatch, fast_counts)
    assert full_counts == fast_counts
    assert fast_counts.get("searches", 0) > 0 and fast_counts.get("reloc_launches", 0) > 0
    assert len(full) == len(fast) == 3
    for a, b in zip(full, fast):
        assert_same(a, b)
    assert not np.array_equal(full[0].trajectory, full[2].trajectory)
