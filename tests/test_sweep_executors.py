"""Executors: worker processes (one per GPU, or N CPU workers) give the store of an in-process sweep;
failed or dead workers are retried; an input error stops the sweep with its one line."""

from __future__ import annotations

import builtins
import json

import pytest
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from magslam_warp.errors import MagslamError, MagslamRuntimeError
from magslam_warp.sweep import SweepConfig, run_sources
from magslam_warp.sweep import executors
from magslam_warp.sweep.executors import LocalExecutor, make_executor
from magslam_warp.sweep.plan import RecordingSource
from magslam_warp.devices import parse_devices
from magslam_warp.sweep.process_executor import ProcessExecutor
from magslam_warp.sweep.worker_task import INJECT_ENV, injection_from_env
from sweep_compare import assert_same_store, records, report_of
from test_sweep_fakes import BROKEN_ENGINE, FAKE_ENGINE, FakeFilterConfig, hallway

RECS = {"hall-txt": hallway(200), "nopose-txt": hallway(200, with_pose=False),
        "marked-txt": hallway(200, hijack_at=(100, 160))}
SOURCES = [RecordingSource(n, f"{n}.txt", "text", f"{i:064d}") for i, n in enumerate(RECS)]


def fake_sweep(out, executor, *, resume=False, progress=None, sources=SOURCES, **kw):
    kw = {"seeds": (0, 1, 2), "hijacks": "auto", "hijack_rule": "even", "hijack_gap": 20, "hold_steps": 10, "batch_runs": 4,
          "filter": FakeFilterConfig(), **kw}
    return run_sources(SweepConfig(out_dir=out, **kw), sources, resume=resume, progress=progress,
                       executor=executor, load=lambda s: RECS[s.name])


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("in-process")
    fake_sweep(out, LocalExecutor(FAKE_ENGINE))
    return out


def test_two_cpu_workers_fill_the_store_of_an_in_process_sweep(in_process, tmp_path):
    seen = []
    ex = ProcessExecutor(["cpu", "cpu"], engine=FAKE_ENGINE, inject=None)
    # other batches too: records do not depend on what else is in a batch
    result = fake_sweep(tmp_path, ex, batch_runs=3, progress=lambda d, t, tasks: seen.append((d, t, tasks)))
    assert_same_store(in_process, tmp_path)
    assert ex.retries == 0 and result.new_runs == len(records(in_process))
    assert seen[0] == (0, result.new_runs, (0, seen[0][2][1])) and seen[-1][2] == (seen[0][2][1],) * 2
    assert [s[2][0] for s in seen] == list(range(len(seen)))
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["executor"] == {"kind": "local-processes", "workers": 2, "devices": ["cpu", "cpu"]}


def _sweep_workers() -> list:
    import multiprocessing as mp

    return [p for p in mp.active_children() if p.name.startswith("magslam-sweep")]


def test_workers_started_before_the_planning_are_used_then_stopped_or_stopped_on_an_error(tmp_path):
    """run_sources starts the worker processes before it reads and plans (their start-up overlaps
    it): the store is the in-process one, workers beyond the task count and all workers of a
    sweep that fails before its first task are stopped; none is left."""
    ex = ProcessExecutor(["cpu"] * 3, engine=FAKE_ENGINE, inject=None)
    ex.start()
    assert len(_sweep_workers()) == 3
    one_task = dict(sources=SOURCES[:1], seeds=(0,), hijacks=1, batch_runs=100)
    fake_sweep(tmp_path / "local", LocalExecutor(FAKE_ENGINE), **one_task)
    fake_sweep(tmp_path / "workers", ex, **one_task)
    assert_same_store(tmp_path / "local", tmp_path / "workers")
    assert _sweep_workers() == []
    with pytest.raises(MagslamError, match="no runs planned"):
        fake_sweep(tmp_path / "none", ProcessExecutor(["cpu", "cpu"], engine=FAKE_ENGINE, inject=None), sources=[])
    assert _sweep_workers() == []


def test_report_does_not_depend_on_the_order_of_the_records(tmp_path):
    import shutil

    from magslam_warp.report import write_report

    fake_sweep(tmp_path / "a", LocalExecutor(FAKE_ENGINE), sources=SOURCES[:1], seeds=(0, 1), hijacks=1)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    runs = tmp_path / "b" / "runs.jsonl"
    runs.write_text("".join(reversed(runs.read_text().splitlines(True))))   # as a parallel sweep may
    write_report(tmp_path / "a")
    write_report(tmp_path / "b")
    assert report_of(tmp_path / "a") == report_of(tmp_path / "b")


@pytest.mark.parametrize("action", ["raise", "exit"])
def test_a_task_that_fails_once_is_retried(in_process, tmp_path, action):
    marker = tmp_path / "failed-once"
    ex = ProcessExecutor(["cpu", "cpu"], engine=FAKE_ENGINE, inject=(action, str(marker)))
    fake_sweep(tmp_path / "out", ex)
    assert marker.read_text().startswith(action) and ex.retries == 1
    assert_same_store(in_process, tmp_path / "out")


def test_retries_run_out(tmp_path, monkeypatch):
    ex = ProcessExecutor(["cpu"], engine=FAKE_ENGINE, inject=("raise", str(tmp_path / "m")), max_retries=0)
    with pytest.raises(MagslamRuntimeError, match=r"failed 1 times \(InjectedFailure: injected failure.*--resume"):
        fake_sweep(tmp_path / "out", ex)       # a runtime failure (exit code 1), not bad input (2)


def test_input_error_in_a_task_fails_fast_without_retry(tmp_path):
    ex = ProcessExecutor(["cpu", "cpu"], engine=BROKEN_ENGINE, inject=None)
    with pytest.raises(MagslamError, match=r"^engine returned \d+ results for \d+ runs$"):
        fake_sweep(tmp_path, ex)
    assert ex.retries == 0 and not (tmp_path / "runs.jsonl").exists()


def test_make_executor_choices(monkeypatch):
    assert isinstance(make_executor("local", device="cpu"), LocalExecutor)
    assert isinstance(make_executor("local", device="cuda:1"), LocalExecutor)
    two = make_executor("local", device="cpu", workers=2)
    assert isinstance(two, ProcessExecutor) and two.devices == ["cpu", "cpu"]
    gpus = make_executor("local", device="cuda:0, cuda:1")
    assert isinstance(gpus, ProcessExecutor) and gpus.devices == ["cuda:0", "cuda:1"]
    monkeypatch.setattr(executors, "cuda_device_count", lambda: 3)
    auto = make_executor("local", device="auto")
    assert isinstance(auto, ProcessExecutor) and auto.devices == ["cuda:0", "cuda:1", "cuda:2"]
    assert make_executor("local", device="auto", workers=4).devices == ["cuda:0", "cuda:1", "cuda:2", "cuda:0"]
    assert make_executor("local", device="cpu", workers=3).devices == ["cpu"] * 3
    monkeypatch.setattr(executors, "cuda_device_count", lambda: 1)
    assert isinstance(make_executor("local", device="auto"), LocalExecutor)
    assert make_executor("local", device="auto", workers=2).devices == ["cuda:0", "cuda:0"]
    monkeypatch.setattr(executors, "cuda_device_count", lambda: 0)
    assert make_executor("local", device="auto", workers=2).devices == ["cpu", "cpu"]
    for kwargs, message in [({"device": "cuda:0,cuda:0"}, "--device"), ({"device": "cpu,cuda:0"}, "CUDA devices only"),
                            ({"device": "cpu", "address": "auto"}, "--address is for --executor ray"),
                            ({"device": "cpu", "workers": -1}, "--workers must be >= 0")]:
        with pytest.raises(MagslamError, match=message):
            make_executor("local", **kwargs)
    with pytest.raises(MagslamError, match="--executor must be local or ray"):
        make_executor("dask")
    assert parse_devices("auto") == ["auto"]


def test_failure_injection_variable():
    assert injection_from_env({}) is None
    assert injection_from_env({INJECT_ENV: "exit:/tmp/m"}) == ("exit", "/tmp/m")
    with pytest.raises(MagslamError, match=INJECT_ENV):
        injection_from_env({INJECT_ENV: "boom"})


def test_ray_missing_says_how_to_install(monkeypatch, tmp_path):
    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", no_ray)
    rec = tmp_path / "r.txt"
    rec.write_text("")
    res = CliRunner().invoke(app, ["sweep", str(rec), "--executor", "ray", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "install it with: pip install 'magslam-warp[ray]'" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


# --- the real engine, end to end through the CLI ------------------------------------------------
ARGS = ["--seeds", "2", "--hijacks", "1", "--hijack-gap", "30", "--particles", "20", "--hijack-particles", "150",
        "--reloc-iterations", "10", "--hold-steps", "10", "--device", "cpu", "--no-report", "--batch-runs", "2"]


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory):
    from magslam_warp.io import save_recording
    from magslam_warp.sim import simulate

    path = tmp_path_factory.mktemp("recs") / "short.txt"
    save_recording(simulate("hallway", 0, length=12.0, return_trip=False), path)
    return path


@pytest.fixture(scope="module")
def cli_in_process(short_recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "in-process"
    res = CliRunner().invoke(app, ["sweep", str(short_recording), *ARGS, "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_cli_cpu_workers_equal_in_process(short_recording, cli_in_process, tmp_path):
    out = tmp_path / "workers"
    res = CliRunner().invoke(app, ["sweep", str(short_recording), *ARGS, "--workers", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "4/4 runs  4/4 tasks" in res.stderr
    assert_same_store(cli_in_process, out)
    assert json.loads((out / "config.json").read_text())["executor"]["workers"] == 2


def test_resume_with_other_batches_and_workers(in_process, tmp_path):
    def stop_after_two(done, total, tasks):
        if tasks[0] == 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        fake_sweep(tmp_path, LocalExecutor(FAKE_ENGINE), progress=stop_after_two)
    part = len(records(tmp_path))
    resumed = fake_sweep(tmp_path, ProcessExecutor(["cpu", "cpu"], engine=FAKE_ENGINE, inject=None),
                         resume=True, batch_runs=7)
    assert 0 < part == resumed.skipped_runs and resumed.new_runs == len(records(in_process)) - part
    assert_same_store(in_process, tmp_path)


class _ClaimsCuda(LocalExecutor):
    def describe(self, config):
        return {**super().describe(config), "device_class": "cuda"}


def test_resume_compares_the_device_class_not_the_device_string(tmp_path):
    fake_sweep(tmp_path, LocalExecutor(FAKE_ENGINE), sources=SOURCES[:1], seeds=(0,), device="cpu")
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["device_class"] == "cpu" and config["executor"] == {"kind": "local", "workers": 0}
    # another device string of the same class, other workers: fine (and nothing left to run)
    again = fake_sweep(tmp_path, ProcessExecutor(["cpu"], engine=FAKE_ENGINE, inject=None), resume=True,
                       sources=SOURCES[:1], seeds=(0,), device="auto")
    assert again.new_runs == 0 and again.skipped_runs > 0
    # CUDA rounds differently from the CPU: a store of CPU records is not continued on a GPU
    with pytest.raises(MagslamError, match=r'device_class: "cpu" vs "cuda"'):
        fake_sweep(tmp_path, _ClaimsCuda(FAKE_ENGINE), resume=True, sources=SOURCES[:1], seeds=(0,),
                   device="cuda:0")


def test_make_executor_refuses_more_workers_than_the_host_could_hold():
    # --workers 10**20 built a list of 10**20 device names: "out of memory", exit 1.
    from magslam_warp.sweep.executors import max_workers
    with pytest.raises(MagslamError, match=rf"--workers must be at most {max_workers()} .*got {10**20}"):
        make_executor("local", device="cpu", workers=10**20)
    assert make_executor("local", device="cpu", workers=max_workers()).describe()["workers"] == max_workers()
