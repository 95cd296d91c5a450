"""The sweep's overlap (runner.BatchWriter): batch k evaluated and written in a background thread
while batch k + 1 runs gives the store of everything in turn; at most one batch waits; a failure
of the background thread ends the sweep with its own error and leaves a store that reads and
resumes."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import signal
import threading
import time

import pytest
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from magslam_warp.errors import MagslamError
from magslam_warp.sweep import SweepConfig, run_sources
from magslam_warp.sweep import tasks as tasks_mod
from magslam_warp.sweep.executors import LocalExecutor, make_executor, overlap_flag
from magslam_warp.sweep.plan import RecordingSource
from magslam_warp.sweep.solvable import SolvableRule
from magslam_warp.sweep.runner import BatchWriter
from magslam_warp.sweep.store import ResultsStore, load_store
from sweep_compare import assert_same_store, records
from test_sweep_fakes import FAKE_ENGINE, FakeFilterConfig, fake_run_batch, hallway

RECS = {"hall-txt": hallway(200), "marked-txt": hallway(200, hijack_at=(100, 160))}
SOURCES = [RecordingSource(n, f"{n}.txt", "text", f"{i:064d}") for i, n in enumerate(RECS)]


def _config(out, **kw):
    return SweepConfig(out_dir=out, seeds=(0, 1, 2), hijacks="auto", hijack_rule="even", hijack_gap=20,
                       hold_steps=10, filter=FakeFilterConfig(), batch_runs=3, **kw)


def _sweep(out, executor, resume=False, progress=None):
    return run_sources(_config(out), SOURCES, executor=executor, load=lambda s: RECS[s.name], resume=resume,
                       progress=progress)


def _no_temporaries(root):
    return [p for p in root.rglob("*") if p.is_file() and (".tmp" in p.name or p.name.startswith("."))
            and p.name != ".lock"]


def test_auto_overlaps_on_cuda_only_and_the_option_is_checked():
    auto = LocalExecutor(FAKE_ENGINE)
    assert auto.overlaps(SweepConfig(device="cuda:0")) and not auto.overlaps(SweepConfig(device="cpu"))
    assert LocalExecutor(FAKE_ENGINE, overlap=True).overlaps(SweepConfig(device="cpu"))
    assert not LocalExecutor(FAKE_ENGINE, overlap=False).overlaps(SweepConfig(device="cuda:0"))
    assert [overlap_flag(v) for v in ("auto", "on", "off")] == [None, True, False]
    assert make_executor(device="cpu", overlap="on").overlap is True
    with pytest.raises(MagslamError, match="--overlap must be one of auto, on, off"):
        make_executor(device="cpu", overlap="sometimes")


def test_overlap_writes_the_store_of_in_turn_and_runs_the_next_batch_meanwhile(tmp_path, monkeypatch):
    """Same records (order included), curves, figure data; the evaluation and the writes run in
    the background thread, the next engine batch starts before the previous one is written, and
    no engine batch starts while two are unwritten."""
    events = []                                   # (what, batch number), in time order
    lock = threading.Lock()

    def log(what, n):
        with lock:
            events.append((what, n))

    engine_calls = []
    before = len(fake_run_batch.calls)
    serial = _sweep(tmp_path / "serial", LocalExecutor(FAKE_ENGINE, overlap=False))
    expected = len(fake_run_batch.calls) - before
    started = [threading.Event() for _ in range(expected + 1)]

    def run_batch(*args, **kw):
        n = len(engine_calls)
        engine_calls.append(n)
        log("engine", n)
        started[n].set()
        return fake_run_batch(*args, **kw)

    evaluate = tasks_mod.evaluate_task
    order = {}

    def slow_evaluate(task, recording, batch):
        n = order.setdefault(id(batch), len(order))
        log("evaluate", n)
        if n + 1 < expected:                      # in turn, the next batch would never start: time out
            started[n + 1].wait(timeout=5.0)
        return evaluate(task, recording, batch)

    writers = []
    append_many = ResultsStore.append_many

    def spy_append(self, recs):
        writers.append(threading.current_thread().name)
        log("written", len([e for e in events if e[0] == "written"]))
        return append_many(self, recs)

    engine = type(FAKE_ENGINE)(**{**vars(FAKE_ENGINE), "run_batch": run_batch})
    monkeypatch.setattr(tasks_mod, "evaluate_task", slow_evaluate)
    monkeypatch.setattr(ResultsStore, "append_many", spy_append)
    progress = []
    overlapped = _sweep(tmp_path / "overlap", LocalExecutor(engine, overlap=True),
                        progress=lambda d, t, tasks: progress.append((d, tasks, threading.current_thread().name)))
    assert [r["run_id"] for r in serial.records] == [r["run_id"] for r in overlapped.records]
    assert_same_store(tmp_path / "serial", tmp_path / "overlap")
    batches = len(engine_calls)
    assert batches == expected >= 4
    assert set(writers[:-1]) == {"magslam-evaluate"}            # the last batch: in the caller's thread,
    assert writers[-1] == threading.main_thread().name            # which no later batch keeps busy
    assert [p[0] for p in progress] == sorted(p[0] for p in progress) and progress[-1][0] == len(serial.records)
    at = {e: i for i, e in enumerate(events)}
    for k in range(batches - 1):
        assert at[("engine", k + 1)] < at[("written", k)]      # batch k + 1 ran while k was being written
    for k in range(batches - 2):
        assert at[("written", k)] < at[("engine", k + 2)]      # at most one batch waits to be written


def test_a_failure_in_the_background_ends_the_sweep_before_another_batch(tmp_path, monkeypatch):
    """The evaluation of the second batch raises: the same exception reaches the caller once the
    third batch (which ran meanwhile) is back, no fourth batch starts, the first batch's records are whole lines, and a resume completes the
    store of an uninterrupted sweep."""
    evaluate = tasks_mod.evaluate_task
    calls = []

    def failing(task, recording, batch):
        calls.append(1)
        if len(calls) == 2:
            raise MagslamError("hall-txt.txt: evaluation failed on purpose")
        return evaluate(task, recording, batch)

    before = len(fake_run_batch.calls)
    monkeypatch.setattr(tasks_mod, "evaluate_task", failing)
    with pytest.raises(MagslamError, match="evaluation failed on purpose"):
        _sweep(tmp_path / "o", LocalExecutor(FAKE_ENGINE, overlap=True))
    assert len(fake_run_batch.calls) - before == 3 and len(calls) == 2
    lines = (tmp_path / "o" / "runs.jsonl").read_text().splitlines()
    assert lines and all(json.loads(line)["run_id"] for line in lines)     # whole lines only
    _, stored = load_store(tmp_path / "o")
    assert len(stored) == len(lines)
    assert not _no_temporaries(tmp_path / "o")
    monkeypatch.setattr(tasks_mod, "evaluate_task", evaluate)
    resumed = _sweep(tmp_path / "o", LocalExecutor(FAKE_ENGINE, overlap=True), resume=True)
    assert resumed.skipped_runs == len(lines) and resumed.new_runs > 0
    before = len(fake_run_batch.calls)
    full = _sweep(tmp_path / "full", LocalExecutor(FAKE_ENGINE, overlap=False))
    assert len(fake_run_batch.calls) - before >= 4                         # a fourth batch was left out
    assert sorted(r["run_id"] for r in records(tmp_path / "o")) == sorted(r["run_id"] for r in full.records)
    a = {r["run_id"]: r for r in records(tmp_path / "o")}
    b = {r["run_id"]: r for r in records(tmp_path / "full")}
    assert a == b


def test_an_engine_failure_lets_the_batch_being_written_finish(tmp_path, monkeypatch):
    """The third engine batch raises while the second is being written: the error is the
    engine's, and the second batch is in the store whole (curves and lines)."""
    calls = []

    def run_batch(*args, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("CUDA error: an illegal memory access (on purpose)")
        return fake_run_batch(*args, **kw)

    evaluate = tasks_mod.evaluate_task

    def slow(task, recording, batch):
        time.sleep(0.1)
        return evaluate(task, recording, batch)

    monkeypatch.setattr(tasks_mod, "evaluate_task", slow)
    engine = type(FAKE_ENGINE)(**{**vars(FAKE_ENGINE), "run_batch": run_batch})
    with pytest.raises(RuntimeError, match="illegal memory access"):
        _sweep(tmp_path / "o", LocalExecutor(engine, overlap=True))
    monkeypatch.setattr(tasks_mod, "evaluate_task", evaluate)
    full = _sweep(tmp_path / "full", LocalExecutor(FAKE_ENGINE, overlap=False))
    stored = [json.loads(line) for line in (tmp_path / "o" / "runs.jsonl").read_text().splitlines()]
    assert [r["run_id"] for r in stored] == [r["run_id"] for r in full.records][:len(stored)]   # write order
    assert len(stored) >= 2 and all((tmp_path / "o" / r["curve"]).is_file() for r in stored)
    assert not _no_temporaries(tmp_path / "o")


def test_the_writer_inline_and_in_the_background_raises_the_jobs_own_error():
    for background in (False, True):
        written = []
        with pytest.raises(OSError) as info:
            with BatchWriter(written.append, background=background) as writer:
                for job in [lambda: 1, lambda: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full", "x")),
                            lambda: 3]:
                    writer.put(job)
        assert info.value.errno == errno.ENOSPC and info.value.filename == "x"
        assert written == [1]



def test_ctrl_c_before_the_next_writer_thread_starts_does_not_hang(monkeypatch):
    """Ctrl-C (a KeyboardInterrupt) arriving in put after the previous batch is written but before
    the next batch's thread has started: the sweep ends with it at once (the batch written stays
    written) instead of waiting for a thread that never ran."""
    real = threading.Thread
    made = []

    class InterruptedSecond(real):
        def __init__(self, *args, **kwargs):
            made.append(1)
            if len(made) == 2:
                raise KeyboardInterrupt
            super().__init__(*args, **kwargs)

    written = []
    TIMED_OUT.clear()
    with _hang_alarm(20), monkeypatch.context() as m:
        m.setattr(threading, "Thread", InterruptedSecond)
        with pytest.raises(KeyboardInterrupt):
            with BatchWriter(written.append, background=True) as writer:
                for job in [lambda: 1, lambda: 2, lambda: 3]:
                    writer.put(job)
    assert not TIMED_OUT and written == [1]


# --- the CLI, real engine on the CPU -------------------------------------------------------------
ARGS = ["--seeds", "2", "--hijacks", "1", "--hijack-gap", "30", "--particles", "20", "--hijack-particles", "150",
        "--reloc-iterations", "10", "--hold-steps", "10", "--device", "cpu", "--no-report", "--batch-runs", "2"]


@pytest.fixture(scope="module")
def recording_dir(tmp_path_factory):
    from magslam_warp.io import save_recording
    from magslam_warp.sim import simulate

    folder = tmp_path_factory.mktemp("recs")
    save_recording(simulate("hallway", 0, length=12.0, return_trip=False), folder / "short.txt")
    return folder


@pytest.mark.slow
def test_cli_overlap_on_and_off_give_the_same_store_and_a_disk_error_is_one_line(recording_dir, tmp_path,
                                                                                 monkeypatch):
    """The real engine on the CPU, 4 batches: --overlap on and off write the same store; a full
    disk while the background thread writes the second batch's curves is one error line with
    the runtime exit code, the store keeps the first batch's whole records, and --resume
    completes it to the same store."""
    runner = CliRunner()
    off = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--overlap", "off", "--out", str(tmp_path / "off")])
    assert off.exit_code == 0, off.output
    on = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--overlap", "on", "--out", str(tmp_path / "on")])
    assert on.exit_code == 0, on.output
    assert len(records(tmp_path / "off")) == 4
    assert_same_store(tmp_path / "off", tmp_path / "on")

    write_curve = ResultsStore.write_curve
    seen = []

    def full_disk(self, run_id, arrays):
        seen.append(threading.current_thread().name)
        if len(seen) == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(self.root / "curves" / "x.npz"))
        return write_curve(self, run_id, arrays)

    monkeypatch.setattr(ResultsStore, "write_curve", full_disk)
    out = tmp_path / "broken"
    res = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--overlap", "on", "--out", str(out)])
    assert res.exit_code == 1 and seen == ["magslam-evaluate"] * 2
    lines = [line for line in res.stderr.strip().splitlines() if not line.startswith("sweep: ")]   # progress
    assert lines == [f"magslam-warp: error: {out / 'curves' / 'x.npz'}: No space left on device"]
    assert len(records(out)) == 1 and not _no_temporaries(out)
    monkeypatch.setattr(ResultsStore, "write_curve", write_curve)
    again = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--overlap", "on", "--out", str(out), "--resume"])
    assert again.exit_code == 0, again.output
    stored = {r["run_id"]: r for r in records(out)}
    assert stored == {r["run_id"]: r for r in records(tmp_path / "off")}


# --- planning several recordings at once ----------------------------------------------------------
def _plans_as_data(plans, recordings, config):
    from magslam_warp.sweep.runner import store_config

    runs = [[(r.key, r.seed, r.mode, r.parent, r.fork_at, r.schedule.tolist(), r.hijack.tolist(),
              r.schedule.flags.writeable, r.hijack.flags.writeable, [pt.entry for pt in r.points])
             for f in p.families for r in f.runs] for p in plans]
    return json.dumps(store_config(config, plans, recordings)["recordings"], sort_keys=True), runs, [p.note for p in plans]


def _planning_case():
    from test_sweep_solvable import out_and_back

    recs = {"loop-txt": out_and_back(), "marked-txt": hallway(200, hijack_at=(100, 160)), "back-txt": out_and_back(0.2)}
    sources = [RecordingSource(n, f"{n}.txt", "text", f"{i:064d}") for i, n in enumerate(recs)]
    cfg = SweepConfig(seeds=(0, 1), hijacks="auto", hijack_gap=20, hold_steps=10, filter=FakeFilterConfig(),
                      solvable=SolvableRule(window=10))
    return recs, sources, cfg


def test_recordings_planned_in_forked_processes_get_the_plans_made_in_turn(monkeypatch):
    from magslam_warp.sweep import runner

    recs, sources, cfg = _planning_case()
    in_turn = runner.plan_recordings(sources, recs, cfg, workers=1)
    forked = runner.plan_recordings(sources, recs, cfg, workers=3)
    assert _plans_as_data(in_turn, recs, cfg) == _plans_as_data(forked, recs, cfg)
    assert [len(p.points) for p in forked] == [3, 2, 3] and forked[0].hijack_kind == "injected"
    plan = runner.plan_recording
    monkeypatch.setattr(runner, "plan_recording", lambda *a: dataclasses.replace(plan(*a), note=str(os.getpid())))
    pids = {int(p.note) for p in runner.plan_recordings(sources, recs, cfg, workers=3)}
    assert os.getpid() not in pids and len(pids) >= 2             # made in other processes
    assert {int(p.note) for p in runner.plan_recordings(sources, recs, cfg, workers=1)} == {os.getpid()}


def test_a_forked_planning_error_is_the_first_in_source_order():
    from magslam_warp.sweep import runner

    recs, sources, cfg = _planning_case()
    bad = dataclasses.replace(cfg, hijack_at=(5000,), hijacks=1)
    with pytest.raises(MagslamError) as in_turn:
        runner.plan_recordings(sources, recs, bad, workers=1)
    with pytest.raises(MagslamError) as forked:
        runner.plan_recordings(sources, recs, bad, workers=3)
    assert str(forked.value) == str(in_turn.value) and str(in_turn.value).startswith("loop-txt.txt: --hijack-at")


TIMED_OUT = []
"""Alarms that went off (a hang: the call waited for something that could never come)."""


def _timed_out(signum, frame):
    TIMED_OUT.append(signum)
    raise TimeoutError("the call did not return")


@contextlib.contextmanager
def _hang_alarm(seconds):
    """Raise TimeoutError in the block after ``seconds`` (a hang fails the test instead of the run)."""
    saved = signal.signal(signal.SIGALRM, _timed_out)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, saved)


def test_a_forked_planner_that_dies_is_planned_again_in_turn(monkeypatch):
    """A planning process killed mid-plan (here it exits at once; the OOM killer, a crash in a native
    library) must not hang the sweep: the plans it owed are made in turn, the same plans."""
    from magslam_warp.sweep import runner

    recs, sources, cfg = _planning_case()
    in_turn = runner.plan_recordings(sources, recs, cfg, workers=1)
    parent, plan = os.getpid(), runner.plan_recording

    def dies_in_a_child(source, recording, config):
        if os.getpid() != parent and source.name == "marked-txt":
            os._exit(9)
        return plan(source, recording, config)

    monkeypatch.setattr(runner, "plan_recording", dies_in_a_child)
    with _hang_alarm(30):
        forked = runner.plan_recordings(sources, recs, cfg, workers=3)
    assert _plans_as_data(forked, recs, cfg) == _plans_as_data(in_turn, recs, cfg)
    assert threading.active_count() == 1                          # nothing of the pool left running


def _last_batch(seeds=(0, 1, 2, 3)):
    """A task of the fake sweep with several families, its recording and its finished engine batch."""
    from magslam_warp.sweep import runner
    from magslam_warp.sweep.tasks import make_tasks

    cfg = dataclasses.replace(_config("unused"), seeds=seeds, batch_runs=100)
    plan = runner.plan_recordings(SOURCES[:1], RECS, cfg, workers=1)[0]
    task = make_tasks(plan, cfg, set(), 100)[0]
    recording = RECS[SOURCES[0].name]
    return task, recording, tasks_mod.run_engine(task, recording, engine=FAKE_ENGINE)


def _as_data(output):
    return ([json.dumps(r, sort_keys=True) for r in output.records],
            {k: {a: v.tobytes() for a, v in c.items()} for k, c in output.curves.items()},
            sorted(output.figdata), output.elapsed_s)


def test_the_last_batch_evaluated_in_forked_processes_is_the_one_in_turn(monkeypatch):
    """Record for record (order, curves, figure data, elapsed shares) the output in turn, made in
    other processes; and the family split covers every family once, in order."""
    from magslam_warp.sweep import runner

    task, recording, batch = _last_batch()
    assert len(task.families) >= 4
    monkeypatch.setattr(runner, "FORK_MIN_RECORDS", 0)
    in_turn = tasks_mod.evaluate_task(task, recording, batch)
    forked = runner.evaluate_forked(task, recording, batch, workers=3)
    assert _as_data(forked) == _as_data(in_turn) and len(in_turn.records) >= 4
    for parts in (1, 2, 3, 7, 100):
        split = runner.family_parts(task, parts)
        assert [i for r in split for i in r] == list(range(len(task.families)))
        assert len(split) == min(parts, len(task.families)) and all(len(r) for r in split)
    evaluate = tasks_mod.evaluate_families
    pids = set()

    def tagged(*a):
        out = evaluate(*a)
        return dataclasses.replace(out, records=[{**r, "pid": os.getpid()} for r in out.records])

    monkeypatch.setattr(tasks_mod, "evaluate_families", tagged)
    pids = {r["pid"] for r in runner.evaluate_forked(task, recording, batch, workers=3).records}
    assert os.getpid() not in pids and len(pids) >= 2
    monkeypatch.setattr(runner, "FORK_MIN_RECORDS", len(batch.results) + 1)     # a small batch: in turn
    assert {r["pid"] for r in runner.evaluate_forked(task, recording, batch, workers=3).records} == {os.getpid()}


def test_a_forked_evaluation_error_is_the_first_in_family_order_and_a_dead_one_is_redone(monkeypatch):
    from magslam_warp.sweep import runner

    task, recording, batch = _last_batch()
    monkeypatch.setattr(runner, "FORK_MIN_RECORDS", 0)
    in_turn = tasks_mod.evaluate_task(task, recording, batch)
    parent, evaluate = os.getpid(), tasks_mod.evaluate_families

    def failing(task_, recording_, batch_, which):
        if which[0] > 0:
            raise MagslamError(f"family {which[0]} failed")
        return evaluate(task_, recording_, batch_, which)

    monkeypatch.setattr(tasks_mod, "evaluate_families", failing)
    first = runner.family_parts(task, 3)[1][0]
    with pytest.raises(MagslamError, match=f"^family {first} failed$"):
        runner.evaluate_forked(task, recording, batch, workers=3)

    def dies_in_a_child(task_, recording_, batch_, which):
        if os.getpid() != parent and which[0] > 0:
            os._exit(9)
        return evaluate(task_, recording_, batch_, which)

    monkeypatch.setattr(tasks_mod, "evaluate_families", dies_in_a_child)
    with _hang_alarm(30):
        redone = runner.evaluate_forked(task, recording, batch, workers=3)
    assert _as_data(redone) == _as_data(in_turn)
    assert threading.active_count() == 1                          # nothing of the pool left running


def test_an_overlapped_sweep_whose_last_batch_is_forked_writes_the_store_in_turn(tmp_path, monkeypatch):
    from magslam_warp.sweep import runner

    serial = _sweep(tmp_path / "serial", LocalExecutor(FAKE_ENGINE, overlap=False))
    monkeypatch.setattr(runner, "FORK_MIN_RECORDS", 0)
    forked = []
    evaluate_forked = runner.evaluate_forked
    monkeypatch.setattr(runner, "evaluate_forked", lambda *a: forked.append(1) or evaluate_forked(*a, workers=2))
    overlapped = _sweep(tmp_path / "overlap", LocalExecutor(FAKE_ENGINE, overlap=True))
    assert forked == [1] and [r["run_id"] for r in serial.records] == [r["run_id"] for r in overlapped.records]
    assert_same_store(tmp_path / "serial", tmp_path / "overlap")
