"""The engine's narrow step: outside every relocalisation window the per-particle launches run over
``particle_count``'s slots, and the hijack reset is left out where no run is reset; the results
must be those of launching every kernel over every slot at every entry (tiny recordings, CPU)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from magslam_warp.engine import Engine, FilterConfig, RunSpec
from test_engine import SNAPS, assert_same
from test_engine_support import make_recording

CONFIG = FilterConfig(particle_count=32, hijack_particle_count=256, reloc_iterations=6)
DESIGNS = [dict(), dict(map_design="particle", motion_model="odometry", particle_count=8,
                        hijack_particle_count=160, resample_ess_ratio=0.5),
           dict(map_design="particle", proposal="scanmatch", motion_model="odometry", particle_count=8,
                hijack_particle_count=160),
           dict(map_design="particle", proposal="scanmatch", motion_model="odometry", particle_count=8,
                hijack_particle_count=160, reloc_global_search=True, reloc_search_candidates=8)]


@pytest.fixture(scope="module")
def hijacked():
    """60 steps with the robot carried back to the start before step 36."""
    return make_recording(60, seed=1, hijack_at=36)


def specs_for(recording):
    flags = recording.hijack.copy()
    flags[20] = True
    return [RunSpec(seed=4, mode="mag"), RunSpec(seed=3, mode="laser+mag"),
            RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=1, fork_at=20),
            RunSpec(seed=5, mode="laser")]


def wide_everywhere(recording, config, specs):
    """Every entry stepped uncaptured with every launch over every slot and the reset launched."""
    engine = Engine(recording, config.replace(graph=False), specs, device="cpu", snapshot_iterations=SNAPS,
                    keep_maps=True)
    engine.wide_entries = frozenset(range(engine.entries))
    engine.reset_entries = frozenset(range(engine.entries))
    return engine.run()


@pytest.mark.parametrize("offset", [0.0, 0.15])
@pytest.mark.parametrize("design", DESIGNS)
def test_the_narrow_step_gives_the_results_of_launching_over_every_slot(hijacked, design, offset):
    """With a marked hijack, a fork at an injected one, snapshots, both map designs, the
    scan-matched proposal with its motion bound and a laser ahead of the robot centre (the shift
    along the heading is narrowed too), the captured narrow step equals the all-wide step bit for bit."""
    recording = dataclasses.replace(hijacked, laser_offset=offset)
    config = CONFIG.replace(**design)
    specs = specs_for(recording)
    engine = Engine(recording, config, specs, device="cpu", snapshot_iterations=SNAPS, keep_maps=True)
    narrow = set(range(engine.entries)) - engine.wide_entries
    # the test is only worth something where both shapes and both prologues are taken
    assert engine.match_slots < engine.slots and len(narrow) > engine.entries // 2
    assert engine.reset_entries == {20, 36} and engine.wide_entries >= set(range(20, 27)) | set(range(36, 43))
    assert engine._graphs is not None
    for a, b in zip(engine.run(), wide_everywhere(recording, config, specs)):
        assert_same(a, b)


def test_entries_with_more_particles_than_particle_count_are_wide(hijacked):
    """Every entry at which a run holds more than ``particle_count`` active particles (read back
    after every step) is in the engine's wide set, and every reset happens at a reset entry."""
    engine = Engine(hijacked, CONFIG.replace(graph=False), specs_for(hijacked), device="cpu",
                    snapshot_iterations=SNAPS)
    crowded, resets = set(), set()
    while engine.entry_index < engine.entries:
        e = engine.entry_index
        engine.step()
        if (engine.state.n_active.numpy() > CONFIG.particle_count).any():
            crowded.update({e, e + 1} & set(range(engine.entries)))   # held during e, and at the start of e + 1
        if engine.state.reset.numpy().any():
            resets.add(e)
    assert crowded and crowded <= engine.wide_entries
    assert resets == engine.reset_entries


def test_slot_dim_narrows_the_second_axis_only():
    from magslam_warp.kernels.tiles import slot_dim
    assert slot_dim((5, 3008)) == (5, 3008)
    assert slot_dim((5, 3008), 256) == (5, 256)
    assert slot_dim((5, 64), 256) == (5, 64)
    assert np.prod(slot_dim((0, 64), 8)) == 0
