"""run_batch's waves: chunks that together fit the budget run at the same time, stepped entry by
entry in turn (on a GPU each on its own stream); the results are those of one chunk after another
(CPU: the same interleaving, no streams)."""

from __future__ import annotations

import numpy as np

import magslam_warp.engine.batch as batch
from magslam_warp.engine import RunSpec
from magslam_warp.engine.engine import storage_grids
from test_engine import CONFIG, assert_same, run
from test_engine_support import make_recording


def test_plan_waves_fills_the_budget_with_consecutive_chunks():
    chunks = [[0, 1], [2, 3], [4], [5, 6, 7]]
    assert batch.plan_waves(chunks, 10, 50, True) == [[[0, 1], [2, 3], [4]], [[5, 6, 7]]]
    assert batch.plan_waves(chunks, 10, 80, True) == [chunks]
    assert batch.plan_waves(chunks, 10, 80, False) == [[c] for c in chunks]
    assert batch.plan_waves(chunks, 10, 10, True) == [[c] for c in chunks]     # a chunk over it stays alone


def test_chunks_run_together_give_the_results_of_chunks_run_in_turn(monkeypatch):
    """Five runs (one a fork tree at a hijack), chunks of two by a lowered int32 cap: run as one
    wave (stepped in turn, entry by entry, with progress counted over the wave) and one chunk after
    another, every result is the same bit for bit, and every engine is built before any steps."""
    recording = make_recording(60, seed=1, hijack_at=36)
    flags = recording.hijack.copy()
    flags[20] = True
    specs = [RunSpec(seed=4, mode="mag"), RunSpec(seed=3, mode="laser+mag"),
             RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=1, fork_at=20),
             RunSpec(seed=5, mode="laser"), RunSpec(seed=6, mode="laser")]
    grid, _ = storage_grids(recording, CONFIG)
    monkeypatch.setattr(batch, "MAX_ELEMENTS", int(2.5 * CONFIG.maps_per_run))
    events = []
    real_engine = batch.Engine

    class Counted(real_engine):
        def __init__(self, *args, **kwargs):
            events.append("build")
            super().__init__(*args, **kwargs)

        def step(self, timings=None):
            events.append("step")
            super().step(timings)

    monkeypatch.setattr(batch, "Engine", Counted)
    seen = []
    together = run(recording, specs, keep_maps=True, concurrent=True, progress=lambda d, t: seen.append((d, t)))
    assert events[:3] == ["build"] * 3 and "build" not in events[3:]        # chunks [0], [1, 2] (a tree), [3, 4]
    assert seen[-1][0] == seen[-1][1] == sum(r.steps.size for r in together)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))
    events.clear()
    in_turn = run(recording, specs, keep_maps=True, concurrent=False)
    assert events.count("build") == 3 and events.index("step") < events.index("build", 1)
    for a, b in zip(together, in_turn):
        assert_same(a, b)
    assert not np.array_equal(together[3].trajectory, together[4].trajectory)
