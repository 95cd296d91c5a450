"""The Ray executor on a local Ray cluster started here (2 CPUs): its store and report equal a local
sweep's, failed and lost tasks are retried, an input error fails fast, --resume crosses executors."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

ray = pytest.importorskip("ray")

import test_sweep_fakes  # noqa: E402
from magslam_warp.cli.main import app  # noqa: E402
from magslam_warp.errors import MagslamError  # noqa: E402
from magslam_warp.sweep.executors import LocalExecutor  # noqa: E402
from magslam_warp.sweep.ray_executor import RayExecutor, gpus_per_node  # noqa: E402
from magslam_warp.sweep.worker_task import INJECT_ENV  # noqa: E402
from sweep_compare import assert_same_store, records, report_of  # noqa: E402
from test_sweep_executors import ARGS, fake_sweep  # noqa: E402
from test_sweep_fakes import BROKEN_ENGINE, FAKE_ENGINE  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    # Ray workers do not have tests/ on their path: ship the stand-in engine by value
    ray.cloudpickle.register_pickle_by_value(test_sweep_fakes)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield
    ray.shutdown()
    ray.cloudpickle.unregister_pickle_by_value(test_sweep_fakes)


@pytest.fixture(scope="module")
def local_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    fake_sweep(out, LocalExecutor(FAKE_ENGINE))
    return out


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory):
    from magslam_warp.io import save_recording
    from magslam_warp.sim import simulate

    path = tmp_path_factory.mktemp("recs") / "short.txt"
    save_recording(simulate("hallway", 0, length=12.0, return_trip=False), path)
    return path


def test_ray_sweep_equals_local_with_a_failed_task_retried(cluster, short_recording, tmp_path, monkeypatch):
    runner = CliRunner()
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    args = [a for a in ARGS if a != "--no-report"]
    res = runner.invoke(app, ["sweep", str(short_recording), *args, "--out", str(local)])
    assert res.exit_code == 0, res.output
    marker = tmp_path / "failed-once"
    monkeypatch.setenv(INJECT_ENV, f"raise:{marker}")
    res = runner.invoke(app, ["sweep", str(short_recording), *args, "--executor", "ray", "--out", str(on_ray)])
    assert res.exit_code == 0, res.output
    assert marker.exists()                              # one task failed, was retried, the sweep completed
    assert "4/4 runs  4/4 tasks" in res.stderr
    assert_same_store(local, on_ray)
    assert report_of(local) == report_of(on_ray)
    executor = json.loads((on_ray / "config.json").read_text())["executor"]
    assert executor["kind"] == "ray" and executor["cpus"] == 2 and executor["task_resources"] == {"num_cpus": 1}


def test_lost_worker_is_retried(cluster, local_store, tmp_path):
    marker = tmp_path / "died-once"
    fake_sweep(tmp_path / "out", RayExecutor(engine=FAKE_ENGINE, inject=("exit", str(marker))))
    assert marker.read_text().startswith("exit")
    assert_same_store(local_store, tmp_path / "out")


def test_input_error_fails_fast_with_its_line(cluster, tmp_path):
    with pytest.raises(MagslamError, match=r"^engine returned \d+ results for \d+ runs$"):
        fake_sweep(tmp_path, RayExecutor(engine=BROKEN_ENGINE, inject=None, max_retries=50))
    assert not (tmp_path / "runs.jsonl").exists()
    assert ray.is_initialized()                         # the cluster we did not start is left running


def test_resume_a_local_sweep_on_ray(cluster, local_store, tmp_path):
    def stop_after_two(done, total, tasks):
        if tasks[0] == 2:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        fake_sweep(tmp_path, LocalExecutor(FAKE_ENGINE), progress=stop_after_two)
    part = len(records(tmp_path))
    resumed = fake_sweep(tmp_path, RayExecutor(engine=FAKE_ENGINE, inject=None), resume=True)
    assert 0 < part == resumed.skipped_runs and resumed.new_runs == len(records(local_store)) - part
    assert_same_store(local_store, tmp_path)


def test_ray_device_choices(cluster):
    with pytest.raises(MagslamError, match="Ray assigns the GPUs"):
        RayExecutor(device="cuda:0,cuda:1")
    with pytest.raises(MagslamError, match="the Ray cluster has no GPUs"):
        RayExecutor(device="cuda").describe()
    described = RayExecutor(device="auto").describe()
    assert described["task_resources"] == {"num_cpus": 1} and described["gpus_per_node"] == 0.0


def test_gpus_per_node_is_the_most_gpus_of_one_live_node():
    nodes = [{"Alive": True, "Resources": {"CPU": 64.0, "GPU": 8.0}}, {"Alive": True, "Resources": {"GPU": 2.0}},
             {"Alive": False, "Resources": {"GPU": 16.0}}, {"Alive": True, "Resources": {"CPU": 4.0}}]
    assert gpus_per_node(nodes) == 8.0 and gpus_per_node(nodes[1:]) == 2.0 and gpus_per_node(nodes[3:]) == 0.0
    assert gpus_per_node([]) == 0.0
