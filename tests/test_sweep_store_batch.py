"""ResultsStore.append_many: a batch's records in one write and one fsync, nothing written when one
of them cannot be."""

from __future__ import annotations

import os

import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.sweep.store import ResultsStore, load_store
from test_sweep_store import config


def test_a_batch_is_one_write_and_one_fsync_and_reads_back_in_order(tmp_path, monkeypatch):
    store = ResultsStore.open(tmp_path, config(), resume=False)
    store.append({"run_id": "r0"})
    calls = {"write": 0, "fsync": 0}
    real_write, real_fsync = os.write, os.fsync

    def write(fd, data):
        calls["write"] += 1
        return real_write(fd, data)

    def fsync(fd):
        calls["fsync"] += 1
        return real_fsync(fd)

    monkeypatch.setattr(os, "write", write)
    monkeypatch.setattr(os, "fsync", fsync)
    batch = [{"run_id": f"r{i}", "x": i / 3} for i in range(1, 40)]
    store.append_many(batch)
    assert calls == {"write": 1, "fsync": 1}
    store.append_many([])                      # nothing to write: no write, no fsync
    assert calls == {"write": 1, "fsync": 1}
    monkeypatch.undo()
    assert store.done == {f"r{i}" for i in range(40)}
    store.close()
    _, recs = load_store(tmp_path)
    assert recs == [{"run_id": "r0"}] + batch


@pytest.mark.parametrize("bad", [[{"run_id": "r1"}, {"run_id": "r0"}],            # already recorded
                                 [{"run_id": "r1"}, {"run_id": "r1"}],            # twice in the batch
                                 [{"run_id": "r1"}, {"run_id": "r2", "x": float("nan")}]])   # not JSON
def test_a_batch_with_a_record_that_cannot_be_written_writes_none(tmp_path, bad):
    store = ResultsStore.open(tmp_path, config(), resume=False)
    store.append({"run_id": "r0"})
    size = (tmp_path / "runs.jsonl").stat().st_size
    with pytest.raises((MagslamError, ValueError)):
        store.append_many(bad)
    assert (tmp_path / "runs.jsonl").stat().st_size == size and store.done == {"r0"}
