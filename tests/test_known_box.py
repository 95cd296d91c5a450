"""RunResult.occupancy_box (the engine's known-cell box of each final map) and the map consistency
searched inside it: every mapped cell lies in the box, and the score is the whole map's."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.engine import RunSpec
from magslam_warp.evaluation import metrics as ev
from test_engine import CONFIG, run
from test_engine_support import make_recording


@pytest.mark.parametrize("design", [dict(), dict(map_design="particle", particle_count=8, hijack_particle_count=64)])
def test_every_mapped_cell_lies_in_the_runs_box_and_the_box_is_tight_to_a_cell(design):
    recording = make_recording(60, seed=1, hijack_at=36)
    flags = recording.hijack.copy()
    flags[20] = True
    specs = [RunSpec(seed=3, mode="laser+mag"), RunSpec(seed=3, mode="laser", hijack=flags, fork_of=0, fork_at=20),
             RunSpec(seed=4, mode="mag")]
    for res in run(recording, specs, CONFIG.replace(**design), keep_maps=True):
        occ = res.occupancy
        rows, cols = np.nonzero(occ != 0.0)
        x0, y0, x1, y1 = res.occupancy_box
        assert rows.size > 100
        assert x0 <= cols.min() and cols.max() <= x1 and y0 <= rows.min() and rows.max() <= y1
        # tight: the box's edges hold updated cells (a cell updated back to exactly 0 is unlikely)
        assert (cols.min(), rows.min(), cols.max(), rows.max()) == (x0, y0, x1, y1)


def test_consistency_inside_the_box_equals_the_whole_map():
    rng = np.random.default_rng(5)
    grid = ev.Grid(-3.0, -2.0, 0.1, 60, 40)
    occ = np.zeros((40, 60))
    occ[8:30, 11:47] = np.where(rng.random((22, 36)) < 0.2, 2.0, rng.normal(0, 0.3, (22, 36)))
    ref = np.zeros((40, 60), bool)
    ref[8:30, 11:47] = rng.random((22, 36)) < 0.3
    near = ev.dilate(ref, 2)
    t = ev.Rigid2D(0.03, -0.05, 0.02)
    whole = ev.consistency_with_near(occ, grid, t, near, grid)
    assert 0.2 < whole < 0.99
    for box in [(11, 8, 46, 29), (0, 0, 59, 39), (-5, -5, 70, 50), (10, 7, 46, 29)]:
        assert ev.consistency_with_near(occ, grid, t, near, grid, box) == whole
    assert ev.consistency_with_near(np.zeros((40, 60)), grid, t, near, grid, (3, 3, 9, 9)) is None


def test_host_rows_copies_the_chosen_rows_into_new_host_memory():
    import warp as wp
    from magslam_warp.engine.engine import host_rows
    rng = np.random.default_rng(2)
    values = rng.normal(size=(6, 4, 5)).astype(np.float32)
    rows = np.array([4, 0, 4, 5])
    flat = wp.array(values.ravel(), dtype=wp.float32, device="cpu")
    cube = wp.array(values, dtype=wp.float32, device="cpu")
    for arr in (flat, cube):
        got = host_rows(arr, rows, (4, 5))
        np.testing.assert_array_equal(got, values[rows])
        assert not np.shares_memory(got, arr.numpy())
    counts = wp.array(rng.integers(0, 9, (6, 2, 3)).astype(np.int32), dtype=wp.int32, device="cpu")
    np.testing.assert_array_equal(host_rows(counts, rows, (2, 3)), counts.numpy()[rows])
    assert host_rows(counts, np.array([], np.int64), (2, 3)).shape == (0, 2, 3)


def test_a_particle_design_run_gets_its_best_particles_final_map():
    """With a map per particle the result holds the map of the run's final best particle, read
    back alone: the same array as that row of the engine's maps."""
    from magslam_warp.engine import Engine
    recording = make_recording(40, seed=2)
    config = CONFIG.replace(map_design="particle", particle_count=8, hijack_particle_count=64)
    engine = Engine(recording, config, [RunSpec(seed=1, mode="laser"), RunSpec(seed=2, mode="laser+mag")],
                    device="cpu", keep_maps=True)
    results = engine.run()
    s = engine.state
    best = s.best.numpy()
    m = engine.maps_per_run
    occ = s.occupancy.numpy().reshape(2 * m, engine.grid.height, engine.grid.width)
    for i, res in enumerate(results):
        row = i * m + int(s.map_index.numpy()[i, best[i]])
        np.testing.assert_array_equal(res.occupancy, occ[row])
        total, n = s.mag_sum.numpy()[row], s.mag_count.numpy()[row]
        with np.errstate(invalid="ignore", divide="ignore"):
            np.testing.assert_array_equal(res.mag_map, np.where(n > 0, total / np.maximum(n, 1), np.nan).astype(np.float32))
    assert not np.array_equal(results[0].occupancy, results[1].occupancy)
