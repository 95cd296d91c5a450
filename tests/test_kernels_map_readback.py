"""kernels/map_readback.py: a final map's occupied cells packed one bit a cell on the device, against
NumPy's ``log-odds > threshold``; the engine's occupied-only results (``RunSpec.occupied_above``)
against its whole maps; and a sweep whose records come from the packed cells against one that
reads every whole map back."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from magslam_warp.engine import RunSpec, run_batch
from magslam_warp.evaluation import metrics as ev
from magslam_warp.kernels.map_readback import bit_words, launch_occupied_bits, unpack_occupied
from magslam_warp.sweep import SweepConfig, run_sources
from magslam_warp.sweep import tasks
from magslam_warp.sweep.executors import LocalExecutor
from magslam_warp.sweep.plan import RecordingSource
from sweep_compare import assert_same_store
from test_sweep_fakes import hallway
from test_sweep_schedule import SMALL


@pytest.mark.parametrize("width", [1, 31, 32, 45, 64, 70])
def test_packed_cells_are_numpys_comparison_of_each_chosen_map(width, device):
    rng = np.random.default_rng(width)
    maps, height = 5, 7
    occ = rng.normal(0.5, 1.0, (maps, height, width)).astype(np.float32)
    t = ev.OCCUPIED_LOGODDS
    edge = np.float32(t)                               # values at the threshold's float32 neighbours
    occ.flat[::3] = np.nextafter(edge, np.float32(-np.inf))
    occ.flat[1::5] = edge
    occ.flat[2::7] = np.nextafter(edge, np.float32(np.inf))
    assert float(edge) != t                            # the float32 comparison is what is tested
    rows = np.array([3, 0, 3, 4], np.int32)
    limits = [t, t, -0.25, 1.5]
    bits = launch_occupied_bits(wp.array(occ.reshape(len(occ), -1), dtype=wp.float32, device=device),
                                wp.array(rows, dtype=wp.int32, device=device),
                                wp.array(np.array(limits, np.float32), dtype=wp.float32,
                                         device=device), width=width, height=height, device=device)
    packed = bits.numpy().reshape(rows.size, height, bit_words(width))
    for k, (row, limit) in enumerate(zip(rows, limits)):
        np.testing.assert_array_equal(unpack_occupied(packed[k], width), occ[row] > limit)
        spare = bit_words(width) * 32 - width     # the bits past the width are 0
        if spare:
            assert not np.any(packed[k][:, -1] >> np.uint32(32 - spare))
    # with the known boxes' lines: the lines outside are 0 in the map (the engine's maps are) and
    # not read (NaN there would read as not occupied, 0 reads as 0 > limit: occupied for -0.25)
    bands = np.array([[2, 4], [0, height - 1], [2, 4], [3, 2]], np.int32)      # row 3 twice: one box
    zeroed = occ.copy()
    marked = occ.copy()
    for row, (first, last) in zip(rows, bands):
        outside = np.ones(height, bool)
        outside[first:last + 1] = False
        zeroed[row, outside] = 0.0
        marked[row, outside] = np.nan
    banded = launch_occupied_bits(wp.array(marked.reshape(maps, -1), dtype=wp.float32, device=device),
                                  wp.array(rows, dtype=wp.int32, device=device),
                                  wp.array(np.array(limits, np.float32), dtype=wp.float32, device=device),
                                  width=width, height=height, bands=wp.array(bands, dtype=wp.int32, device=device),
                                  device=device).numpy().reshape(rows.size, height, bit_words(width))
    for k, (row, limit) in enumerate(zip(rows, limits)):
        np.testing.assert_array_equal(unpack_occupied(banded[k], width), zeroed[row] > limit)
    assert unpack_occupied(banded[2], width)[0].all() and not unpack_occupied(banded[0], width)[0].any()


def test_an_occupied_only_run_gets_the_cells_of_the_whole_map_and_nothing_else(device):
    """Both map designs: a run asking for its occupied cells gets those of its twin's whole map
    (same seed and mode, in the same batch), no log-odds, no magnetic map, the same trajectory."""
    rec = hallway(120, hijack_at=(60,))
    for design in (dict(), dict(map_design="particle", particle_count=8, hijack_particle_count=64)):
        cfg = SMALL.replace(**design)
        runs = [RunSpec(seed=2, mode="laser+mag"), RunSpec(seed=2, mode="laser+mag", occupied_above=ev.OCCUPIED_LOGODDS),
                RunSpec(seed=5, mode="laser", occupied_above=-0.5)]
        whole, light, other = run_batch(rec, cfg, runs, device=device, keep_maps=True)
        assert light.occupancy is None and light.mag_map is None and whole.occupied is None
        np.testing.assert_array_equal(light.trajectory, whole.trajectory)
        assert light.occupancy_box == whole.occupancy_box
        cells = light.occupied_mask()
        assert cells.shape == whole.occupancy.shape and 20 < cells.sum() < cells.size // 2
        np.testing.assert_array_equal(cells, whole.occupancy > ev.OCCUPIED_LOGODDS)
        alone = run_batch(rec, cfg, [RunSpec(seed=5, mode="laser")], device=device, keep_maps=True)[0]
        np.testing.assert_array_equal(other.occupied_mask(), alone.occupancy > -0.5)   # free cells too


def test_occupied_above_must_be_a_finite_number():
    from magslam_warp.errors import MagslamError
    with pytest.raises(MagslamError, match=r"run 0: occupied_above must be a finite number"):
        run_batch(hallway(20), SMALL, [RunSpec(seed=0, mode="laser", occupied_above=float("nan"))], device="cpu")


def test_records_from_the_packed_cells_equal_those_from_the_whole_maps(tmp_path, monkeypatch):
    """The real engine on the CPU: the default (whole maps for the figure runs only,
    packed cells for the rest) against every run's whole maps; the store equal field by field."""
    rec = hallway(160, hijack_at=(90,))
    sources = [RecordingSource("hall-txt", "hall.txt", "text", "0" * 64)]
    base = dict(seeds=(3, 4), hijacks="auto", hijack_rule="even", hijack_gap=10, hold_steps=5, device="cpu",
                filter=SMALL)
    seen = []
    run_engine = tasks.run_engine

    def spy(*args, **kw):
        batch = run_engine(*args, **kw)
        seen.extend(batch.results)
        return batch

    monkeypatch.setattr(tasks, "run_engine", spy)
    run_sources(SweepConfig(out_dir=tmp_path / "packed", **base), sources, executor=LocalExecutor(), load=lambda s: rec)
    assert any(r.occupied is not None for r in seen) and any(r.occupancy is not None for r in seen)
    monkeypatch.setattr(tasks, "_occupied_above", lambda *a: None)
    whole = run_sources(SweepConfig(out_dir=tmp_path / "whole", **base), sources, executor=LocalExecutor(),
                        load=lambda s: rec)
    assert any(r["map_consistency"] is not None for r in whole.records)
    assert_same_store(tmp_path / "packed", tmp_path / "whole")
