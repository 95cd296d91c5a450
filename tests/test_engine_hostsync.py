"""The engine step issues device work only: no synchronisation and no read-back to the host at any
entry, and host-scheduled copies only at the fork and snapshot entries it planned (CPU; on a GPU
the same code path is one stream of graph launches and the forks' and snapshots' copy launches)."""

from __future__ import annotations

import pytest
import warp as wp

import magslam_warp.engine.engine as engine_module
from magslam_warp.engine import Engine
from test_engine import SNAPS
from test_engine_widths import CONFIG, DESIGNS, specs_for
from test_engine_support import make_recording


@pytest.mark.parametrize("design", DESIGNS)
def test_a_step_never_synchronises_or_reads_back_and_copies_only_where_planned(monkeypatch, design):
    recording = make_recording(60, seed=1, hijack_at=36)
    engine = Engine(recording, CONFIG.replace(**design), specs_for(recording), device="cpu",
                    snapshot_iterations=SNAPS, keep_maps=True)
    calls = {"sync": 0, "numpy": 0}
    copies: dict[int, int] = {}

    def counting(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
        return wrapper

    for name in ("synchronize", "synchronize_device", "synchronize_stream"):
        monkeypatch.setattr(wp, name, counting("sync", getattr(wp, name)))
    monkeypatch.setattr(wp.array, "numpy", counting("numpy", wp.array.numpy))
    real_copy = wp.copy

    def copy(*args, **kwargs):
        copies[engine.entry_index] = copies.get(engine.entry_index, 0) + 1
        return real_copy(*args, **kwargs)

    monkeypatch.setattr(wp, "copy", copy)
    real_slabs = engine_module.launch_copy_slabs

    def slabs(*args, **kwargs):     # an entry's fork and snapshot copies: launches over its planned pairs
        copies[engine.entry_index] = copies.get(engine.entry_index, 0) + 1
        return real_slabs(*args, **kwargs)

    monkeypatch.setattr(engine_module, "launch_copy_slabs", slabs)
    while engine.entry_index < engine.entries:
        engine.step()
    assert calls == {"sync": 0, "numpy": 0}
    planned = set(engine.forks_at) | {e for e, _ in engine.snapshots_at}
    assert copies and set(copies) <= planned
    assert 20 in copies and 36 in copies              # the fork entry and the marked hijack's snapshots
    results = engine.results()                        # the one read-back, after the last entry
    assert calls["numpy"] > 0 and len(results) == len(specs_for(recording))
