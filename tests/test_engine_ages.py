"""The engine's wall-age refresh (kernels.loopsearch.launch_age_refresh): a log longer than 2^16
scans keeps its old walls old. The refresh changes stamps but no decision, so an engine that
refreshes every few entries must give the results of one that never does, bit for bit (tiny
recording, CPU, the particle design with the loop search keeping ages, a fork)."""

from __future__ import annotations

import numpy as np

import magslam_warp.engine.engine as engine_mod
from magslam_warp.engine import Engine, FilterConfig, RunSpec
from test_engine import SNAPS, assert_same
from test_engine_support import make_recording

CONFIG = FilterConfig(map_design="particle", proposal="scanmatch", motion_model="odometry", particle_count=8,
                      hijack_particle_count=160, reloc_iterations=6, loop_settle=3, loop_trigger=0.2)


def young(occupancy, since, clock, maps_per_run, settle, threshold):
    """NumPy's age test (kernels.loopsearch.young_wall) of every cell, (maps, cells)."""
    now = np.repeat(clock.astype(np.int64), maps_per_run)[:, None]
    return (occupancy > threshold) & (((now - since.astype(np.int64)) & 65535) <= settle)


def run_engine(recording, every: int, monkeypatch, stamps: list):
    """The results with the ages refreshed every ``every`` entries; ``stamps`` gets each refresh's
    count of changed stamps, after checking that the age test calls the same walls young."""
    orig = engine_mod.launch_age_refresh

    def counted(occupancy, since, bbox, clock, **kwargs):
        before = since.numpy().copy()
        orig(occupancy, since, bbox, clock, **kwargs)
        after, occ, now = since.numpy(), occupancy.numpy(), clock.numpy()
        args = (now, kwargs["maps_per_run"], kwargs["settle"], kwargs["threshold"])
        np.testing.assert_array_equal(young(occ, after, *args), young(occ, before, *args))
        assert np.all(((np.repeat(now, kwargs["maps_per_run"])[:, None] - after.astype(np.int64)) & 65535)
                      [occ > kwargs["threshold"]] <= max(kwargs["settle"] + 1, every))
        stamps.append(int((after != before).sum()))

    with monkeypatch.context() as m:
        m.setattr(engine_mod, "launch_age_refresh", counted)
        flags = recording.hijack.copy()
        flags[25] = True
        specs = [RunSpec(seed=3, mode="laser"), RunSpec(seed=3, mode="laser", hijack=flags, fork_of=0, fork_at=25),
                 RunSpec(seed=4, mode="laser+mag")]
        engine = Engine(recording, CONFIG, specs, device="cpu", snapshot_iterations=SNAPS, keep_maps=True)
        assert engine.state.loop_since.shape[0] > 1               # ages kept
        engine.age_refresh_entries = every
        return engine.run()


def test_refreshed_wall_ages_change_no_result(monkeypatch):
    """Refreshing every 4 entries == never (the default period is longer than the log): the age test
    calls the same walls young before and after each refresh (every wall's age read is then at
    most ``settle`` + 1 or the period), and the results are the same bit for bit, while the
    refresh does restamp old walls (otherwise the test would exercise nothing)."""
    recording = make_recording(48, seed=2)
    never, often = [], []
    a = run_engine(recording, 10**9, monkeypatch, never)
    b = run_engine(recording, 4, monkeypatch, often)
    assert never == [] and len(often) == 11 and sum(often) > 0
    assert len(a) == len(b) == 3
    for x, y in zip(a, b):
        assert_same(x, y)
    assert not np.array_equal(a[0].trajectory, a[2].trajectory)
