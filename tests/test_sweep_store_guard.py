"""The results store against concurrent sweeps, damaged folders and sweeps that fail early: one sweep
holds a store at a time, a damaged store is refused before anything in it is rewritten, and a
failed sweep leaves no folder or lone config.json behind."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap

import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.sweep import SweepConfig, run_sources
from magslam_warp.sweep.executors import LocalExecutor
from magslam_warp.sweep.plan import RecordingSource
from magslam_warp.sweep.store import STORE_FORMAT, ResultsStore
from test_sweep_fakes import FAKE_ENGINE, FakeFilterConfig, hallway

CONFIG = {"format": STORE_FORMAT, "sweep": {"seeds": [0]}, "recordings": []}
RECORD = {"run_id": "a:s0:h0:laser", "recording": "a", "mode": "laser", "seed": 0, "hijack_index": 0}
RECS = {"hall-txt": hallway(120)}
SOURCES = [RecordingSource("hall-txt", "hall.txt", "text", "0" * 64)]


def _snapshot(root, lock: bool = True):
    """Every file's bytes (the lock file's holder line too unless ``lock`` is false)."""
    return {str(p.relative_to(root)): p.read_bytes() if lock or p.name != "sweep.lock" else b""
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_second_open_of_a_held_store_fails_at_once_naming_the_holder(tmp_path):
    first = ResultsStore.open(tmp_path / "out", CONFIG, resume=False)
    with pytest.raises(MagslamError, match=rf"out: in use by another sweep \(pid {os.getpid()} on "
                                           rf"{socket.gethostname()} since \d{{4}}-.*\); wait for it"):
        ResultsStore.open(tmp_path / "out", CONFIG, resume=True)
    first.close()
    ResultsStore.open(tmp_path / "out", CONFIG, resume=True).close()  # released: open again


def test_the_lock_holds_against_another_process_and_dies_with_it(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys
        from magslam_warp.sweep.store import ResultsStore
        store = ResultsStore.open({str(out)!r}, {CONFIG!r}, resume=False)
        print("held", flush=True)
        sys.stdin.read()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(MagslamError, match=rf"in use by another sweep \(pid {holder.pid} on "):
            ResultsStore.open(out, CONFIG, resume=True)
    finally:
        holder.kill()
        holder.wait()
    ResultsStore.open(out, CONFIG, resume=True).close()  # a killed holder releases the lock


def test_a_second_sweep_on_a_held_out_writes_nothing(tmp_path):
    out = tmp_path / "out"
    config = SweepConfig(out_dir=out, seeds=(0,), hijacks=1, hijack_gap=10, hijack_rule="even", hold_steps=5, modes=("laser",),
                         filter=FakeFilterConfig())
    held = ResultsStore.open(out, CONFIG, resume=False)
    before = _snapshot(out)
    with pytest.raises(MagslamError, match="in use by another sweep"):
        run_sources(config, SOURCES, executor=LocalExecutor(FAKE_ENGINE), load=lambda s: RECS[s.name])
    assert _snapshot(out) == before
    held.close()


@pytest.mark.parametrize("runs, message", [
    ('{"x": 1}\n', r"runs\.jsonl:1: record has no str 'run_id' \(missing\); the store is damaged"),
    (json.dumps(RECORD) + "\n" + json.dumps({**RECORD, "seed": "0"}) + "\n",
     r"runs\.jsonl:2: record has no int 'seed' \(str \"0\"\)"),
    (json.dumps(RECORD) + "\n\n" + json.dumps(RECORD) + "\n", r"runs\.jsonl:3: run 'a:s0:h0:laser' is recorded "
                                                               r"twice \(first at line 1\)"),
])
def test_damaged_records_are_refused_on_resume_before_anything_is_rewritten(tmp_path, runs, message):
    (tmp_path / "config.json").write_text(json.dumps({**CONFIG, "note": "old"}))
    (tmp_path / "runs.jsonl").write_text(runs + '{"run_id": "torn')
    before = _snapshot(tmp_path)
    with pytest.raises(MagslamError, match=message):
        ResultsStore.open(tmp_path, CONFIG, resume=True)
    assert _snapshot(tmp_path) == before  # config.json not rewritten, the torn tail not truncated
    ResultsStore.open(tmp_path / "other", CONFIG, resume=False).close()  # and the lock was released


@pytest.mark.parametrize("config, message", [
    ("[]", r"config\.json: not a sweep configuration \(expected a JSON object with format "
           r"'magslam-warp-sweep/1', got a JSON list\)"),
    ('{"format": "other/2"}', r"config\.json: not a sweep configuration .* got format \"other/2\"\)"),
    ('{"format": ', r"config\.json:1: not valid JSON"),
])
def test_a_config_that_is_not_a_sweep_configuration_is_refused_on_resume(tmp_path, config, message):
    (tmp_path / "config.json").write_text(config)
    (tmp_path / "runs.jsonl").write_text(json.dumps(RECORD) + "\n")
    before = _snapshot(tmp_path)
    with pytest.raises(MagslamError, match=message):
        ResultsStore.open(tmp_path, CONFIG, resume=True)
    assert _snapshot(tmp_path) == before


class _Failing(LocalExecutor):
    def map(self, tasks, load):
        raise MagslamError("device lost")
        yield  # pragma: no cover


@pytest.mark.parametrize("existing", [False, True])
def test_a_sweep_that_fails_before_its_first_record_leaves_nothing(tmp_path, existing):
    out = tmp_path / "a" / "b" / "out"
    if existing:
        out.mkdir(parents=True)
    config = SweepConfig(out_dir=out, seeds=(0,), hijacks=1, hijack_gap=10, hijack_rule="even", hold_steps=5, modes=("laser",),
                         filter=FakeFilterConfig())
    with pytest.raises(MagslamError, match="device lost"):
        run_sources(config, SOURCES, executor=_Failing(FAKE_ENGINE), load=lambda s: RECS[s.name])
    if existing:
        assert list(out.iterdir()) == []    # the folder was the user's: emptied of what the sweep made
    else:
        assert list(tmp_path.iterdir()) == []


def test_a_failed_resume_keeps_the_store_it_found(tmp_path):
    out = tmp_path / "out"
    config = SweepConfig(out_dir=out, seeds=(0,), hijacks=1, hijack_gap=10, hijack_rule="even", hold_steps=5, modes=("laser",),
                         filter=FakeFilterConfig())
    run_sources(config, SOURCES, executor=LocalExecutor(FAKE_ENGINE), load=lambda s: RECS[s.name])
    before = _snapshot(out, lock=False)
    bigger = SweepConfig(**{**config.__dict__, "hold_steps": 6})
    with pytest.raises(MagslamError, match="cannot resume"):
        run_sources(bigger, SOURCES, resume=True, executor=_Failing(FAKE_ENGINE), load=lambda s: RECS[s.name])
    assert _snapshot(out, lock=False) == before
    same = SweepConfig(**{**config.__dict__, "seeds": (0, 1)})
    with pytest.raises(MagslamError):
        run_sources(same, SOURCES, resume=True, executor=_Failing(FAKE_ENGINE), load=lambda s: RECS[s.name])
    assert set(_snapshot(out)) == set(before)  # records were there: the store is kept


def test_a_damaged_figure_index_is_refused_on_resume_before_anything_is_rewritten(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps(CONFIG))
    (tmp_path / "runs.jsonl").write_text(json.dumps(RECORD) + "\n")
    (tmp_path / "figdata").mkdir()
    (tmp_path / "figdata" / "index.json").write_text("[1, 2]")
    before = _snapshot(tmp_path)
    with pytest.raises(MagslamError, match=r"figdata/index\.json: not a figure index \(expected a JSON object"):
        ResultsStore.open(tmp_path, CONFIG, resume=True)
    assert _snapshot(tmp_path) == before


def test_temporaries_of_a_killed_sweep_are_removed_when_the_store_is_opened_again(tmp_path):
    from magslam_warp.atomic import _host

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    ResultsStore.open(tmp_path, CONFIG, resume=False).close()
    (tmp_path / "figdata" / "mag_profile").mkdir()
    stale = [tmp_path / "curves" / f".a_s0_h0_laser.npz.{_host()}.{dead.pid}.x1.tmp",
             tmp_path / "figdata" / "mag_profile" / f".hall-txt.npz.{_host()}.{dead.pid}.x2.tmp"]
    alive = tmp_path / "curves" / f".b.npz.{_host()}.{os.getpid()}.x3.tmp"
    foreign = tmp_path / "curves" / f".c.npz.otherhost.{dead.pid}.x4.tmp"
    for p in (*stale, alive, foreign):
        p.write_bytes(b"half")
    ResultsStore.open(tmp_path, CONFIG, resume=True).close()
    assert not any(p.exists() for p in stale) and alive.exists() and foreign.exists()
