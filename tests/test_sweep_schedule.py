"""sweep/schedule.py and the overlapped LocalExecutor: batch sizes from measured bytes per run,
and evaluation beside the next batch giving the same store as evaluation in turn."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from magslam_warp.engine import FilterConfig, RunSpec, bytes_per_run, run_batch
from magslam_warp.sweep import SweepConfig, run_sources
from magslam_warp.sweep import tasks as ex
from magslam_warp.sweep.executors import LocalExecutor
from magslam_warp.sweep import schedule
from magslam_warp.sweep.plan import RecordingSource, plan_recording
from magslam_warp.sweep.worker_task import execute
from sweep_compare import assert_same_store, npz_folder, records
from test_sweep_fakes import FAKE_ENGINE, FakeFilterConfig, hallway

SMALL = FilterConfig(particle_count=16, hijack_particle_count=64)
# the sizing on a GPU this machine may lack: the odometry sign test would score the scans on it
SMALL_GPU = SMALL.replace(odometry_sign="logged")


def test_an_explicit_batch_size_wins_without_asking_the_engine():
    size = schedule.batch_size(hallway(50), SweepConfig(batch_runs=7, filter=FakeFilterConfig()))
    assert (size.runs, size.limit) == (7, "option")


def test_a_stand_in_filter_configuration_gets_the_fixed_size():
    size = schedule.batch_size(hallway(50), SweepConfig(filter=FakeFilterConfig()), devices=["cpu"])
    assert (size.runs, size.limit) == (schedule.STAND_IN_BATCH_RUNS, "stand-in")


def test_host_budget_on_the_cpu_is_shared_by_live_batches_and_workers():
    rec = hallway(200)
    cfg = SweepConfig(device="cpu", filter=SMALL)
    per = schedule.host_bytes_per_run(rec, SMALL)
    host = 3 * 1024**3
    one = schedule.batch_size(rec, cfg, devices=["cpu"], host_bytes=host)
    assert one.limit == "host" and one.host_bytes_per_run == per
    assert one.runs == int(host * schedule.HOST_FRACTION) // (schedule.LIVE_BATCHES * per)
    three = schedule.batch_size(rec, cfg, devices=["cpu"] * 3, workers=3, host_bytes=host)
    assert three.runs == int(host * schedule.HOST_FRACTION) // (schedule.LIVE_BATCHES * 3 * per)
    assert schedule.batch_size(rec, cfg, devices=["cpu"], host_bytes=1).runs == 1     # never 0


def test_device_budget_is_the_engine_bytes_per_run_against_the_free_memory(monkeypatch):
    import magslam_warp.engine.batch as batch

    rec = hallway(200)
    cfg = SweepConfig(device="cuda:0", filter=SMALL_GPU)
    per = bytes_per_run(rec, SMALL_GPU)
    monkeypatch.setattr(batch, "default_max_bytes", lambda device: 10 * per + per // 2)
    size = schedule.batch_size(rec, cfg, devices=["cuda:0"], host_bytes=64 * 1024**3)
    assert (size.runs, size.limit, size.device_bytes_per_run) == (10, "device", per)
    # two workers on one GPU share it; two GPUs with one worker each do not
    assert schedule.batch_size(rec, cfg, devices=["cuda:0", "cuda:0"], workers=2, host_bytes=64 * 1024**3).runs == 5
    assert schedule.batch_size(rec, cfg, devices=["cuda:0", "cuda:1"], workers=2, host_bytes=64 * 1024**3).runs == 10
    # four workers on four GPUs: each gets a batch of a 20-run recording
    four = schedule.batch_size(rec, cfg, devices=[f"cuda:{i}" for i in range(4)], workers=4,
                               host_bytes=64 * 1024**3, plan_runs=20)
    assert (four.runs, four.limit) == (5, "workers")
    # a small host caps it
    small = schedule.batch_size(rec, cfg, devices=["cuda:0"],
                                host_bytes=schedule.host_bytes_per_run(rec, SMALL_GPU) * 16)
    assert (small.runs, small.limit) == (2, "host")


def test_a_100_seed_sweep_fits_an_80_gb_card_and_a_24_gb_host(monkeypatch):
    """The default filter on a 45 m hallway: the batch that the sizing picks, times the bytes per
    run, stays inside the device share run_batch allows and inside the host share, for every
    batch make_tasks builds."""
    import magslam_warp.engine.batch as batch

    rec = hallway(450)
    cfg = SweepConfig(seeds=tuple(range(100)), hijacks=3, hijack_rule="even", device="cuda:0",
                      filter=FilterConfig(odometry_sign="logged"))
    free = 80 * 10**9
    monkeypatch.setattr(batch, "default_max_bytes", lambda device: int(free * batch.CUDA_FREE_FRACTION))
    for host in (24 * 1024**3, 128 * 1024**3):
        size = schedule.batch_size(rec, cfg, devices=["cuda:0"], host_bytes=host)
        tasks = ex.make_tasks(plan_recording(RecordingSource("h", "h.txt", "text", "0" * 64), rec, cfg), cfg, set(),
                              size.runs)
        assert sum(len(t.wanted) for t in tasks) == 100 * 2 * 3
        for t in tasks:
            assert t.engine_runs <= size.runs
            assert t.engine_runs * size.device_bytes_per_run <= free * batch.CUDA_FREE_FRACTION
            assert schedule.LIVE_BATCHES * t.engine_runs * size.host_bytes_per_run <= host * schedule.HOST_FRACTION
        if host >= 128 * 1024**3:
            assert len(tasks) == 1      # everything fits: both modes in one batch of 800 runs
        else:
            assert size.limit == "host" and len(tasks) > 1


def test_host_bytes_per_run_covers_what_the_engine_returns():
    """A real CPU batch with maps kept: the arrays of each result are within the estimate, and the
    estimate is not more than twice them plus the batch-wide copies it counts."""
    rec = hallway(120, hijack_at=(60,))
    runs = [RunSpec(seed=s, mode="laser+mag") for s in range(2)]
    results = run_batch(rec, SMALL, runs, device="cpu", keep_maps=True)
    per = schedule.host_bytes_per_run(rec, SMALL)
    for res in results:
        held = (res.occupancy.nbytes + res.mag_map.nbytes + res.trajectory.nbytes + res.ess.nbytes + res.spread.nbytes
                + res.relocalizing.nbytes + sum(a.nbytes for h in res.snapshots.values() for a in h.values()))
        assert held <= per <= 2 * held + res.occupancy.nbytes + 2 * res.mag_map.nbytes + 4 * res.trajectory.nbytes


def _sweep(out, executor, **kw):
    recs = {"hall-txt": hallway(200), "marked-txt": hallway(200, hijack_at=(100, 160))}
    sources = [RecordingSource(n, f"{n}.txt", "text", f"{i:064d}") for i, n in enumerate(recs)]
    cfg = SweepConfig(out_dir=out, seeds=(0, 1, 2), hijacks="auto", hijack_rule="even", hijack_gap=20, hold_steps=10,
                      filter=FakeFilterConfig(), **kw)
    return run_sources(cfg, sources, executor=executor, load=lambda s: recs[s.name])


def test_overlapped_evaluation_gives_the_store_of_evaluation_in_turn(tmp_path, monkeypatch):
    threads = []
    evaluate = ex.evaluate_task

    def spy(*args, **kw):
        threads.append(threading.current_thread().name)
        return evaluate(*args, **kw)

    monkeypatch.setattr(ex, "evaluate_task", spy)
    serial = _sweep(tmp_path / "serial", LocalExecutor(FAKE_ENGINE, overlap=False), batch_runs=3)
    assert threads and all(t == threading.main_thread().name for t in threads)
    threads.clear()
    overlapped = _sweep(tmp_path / "overlap", LocalExecutor(FAKE_ENGINE, overlap=True), batch_runs=3)
    assert threads
    assert len(threads) >= 2 and all(t.startswith("magslam-evaluate") for t in threads[:-1])
    assert threads[-1] == threading.main_thread().name       # the last batch: nothing left to overlap
    assert [r["run_id"] for r in serial.records] == [r["run_id"] for r in overlapped.records]
    assert_same_store(tmp_path / "serial", tmp_path / "overlap")


def test_make_tasks_packs_families_up_to_the_given_size():
    rec = hallway(300)
    cfg = SweepConfig(seeds=tuple(range(5)), hijacks=3, hijack_rule="even", hijack_gap=10, filter=FakeFilterConfig())
    plan = plan_recording(RecordingSource("h", "h.txt", "text", "0" * 64), rec, cfg)
    for limit, per_task in ((4, 1), (9, 2), (1000, 10)):     # 5 seeds x 2 modes, families of 4 runs
        tasks = ex.make_tasks(plan, cfg, set(), limit)
        assert all(t.engine_runs <= max(limit, 4) for t in tasks)
        assert [len(t.families) for t in tasks][:1] == [per_task]
        assert sorted(i for t in tasks for i in t.wanted) == sorted(plan.run_ids)


def test_the_default_batch_size_is_sized_from_memory():
    assert SweepConfig().batch_runs is None and SweepConfig().to_json()["batch_runs"] is None
    assert SweepConfig(batch_runs=5).to_json()["batch_runs"] == 5
    with pytest.raises(Exception, match="batch runs"):
        SweepConfig(batch_runs=0)


def test_modes_mixed_in_one_engine_batch_give_the_records_of_one_mode_per_batch(tmp_path):
    """The real engine on the CPU: both modes of a recording in one batch (the default packing)
    against batches of one family each, which never mix modes; records equal field by field."""
    rec = hallway(140)
    sources = [RecordingSource("hall-txt", "hall.txt", "text", "0" * 64)]
    base = dict(seeds=(3,), hijacks=1, hijack_rule="even", hijack_gap=10, hold_steps=5, device="cpu", filter=SMALL)
    mixed = run_sources(SweepConfig(out_dir=tmp_path / "mixed", **base), sources,
                        executor=LocalExecutor(), load=lambda s: rec)
    single = run_sources(SweepConfig(out_dir=tmp_path / "single", batch_runs=2, **base), sources,
                         executor=LocalExecutor(), load=lambda s: rec)
    assert len(mixed.records) == 2
    assert_same_store(tmp_path / "mixed", tmp_path / "single")


class GpuWorkersElsewhere(LocalExecutor):
    """A stand-in of a Ray executor whose tasks go to GPU workers from a process without a GPU: it
    describes CUDA tasks over two GPUs (as RayExecutor does) and runs each task as a worker would
    (worker_task.execute on the worker's device), here in this process and on the CPU; ``where``
    says which side is running (config.json then names the CUDA class: the records are compared,
    not the store's description)."""

    def __init__(self, gpus_per_node=None):
        super().__init__(overlap=False)
        self.where = "driver"
        self.gpus_per_node = gpus_per_node

    def describe(self, config):
        out = {"kind": "stand-in", "gpus": 2.0, "device_class": "cuda"}
        return out if self.gpus_per_node is None else {**out, "gpus_per_node": self.gpus_per_node}

    def map(self, tasks, load):
        for task in tasks:
            assert task.sized_by_worker
            self.where = "worker"
            yield execute(task, load(task.source), device="cpu")
            self.where = "driver"


@pytest.mark.parametrize("gpus_per_node, cut", [(None, [2, 1, 2, 1]), (1.0, [2, 1, 2, 1]), (2.0, [1] * 6)])
def test_a_driver_without_the_tasks_device_leaves_the_sizing_and_the_sign_scoring_to_the_workers(
        tmp_path, monkeypatch, gpus_per_node, cut):
    """The odometry never moves backwards (the sign test scores every scan pair): a sweep whose
    tasks go to GPU workers from a process without a GPU never scores here; each worker cuts its
    share (half the runs: two GPUs) into the batches its host holds (here 2 runs; 1 where both
    GPUs are on one node, whose two tasks at once share its host memory), scores the signs on its
    device, and the store equals a local CPU sweep's."""
    import magslam_warp.engine as engine_mod
    from magslam_warp.engine import odometry_sign

    rec = hallway(60, hijack_at=(30,))
    assert odometry_sign.needs_scores(rec, SMALL)
    per = schedule.host_bytes_per_run(dataclasses.replace(rec), SMALL)      # on a copy: nothing kept on rec
    cfg = dict(seeds=(0, 1, 2), hijacks="marked", modes=("laser", "laser+mag"), filter=SMALL)
    source = [RecordingSource("hall", "hall.txt", "text", "0" * 64)]
    local = tmp_path / "local"
    run_sources(SweepConfig(out_dir=local, device="cpu", **cfg), source, executor=LocalExecutor(),
                load=lambda s: dataclasses.replace(rec))
    executor = GpuWorkersElsewhere(gpus_per_node)
    scored, batches = [], []
    launch, real_batch = odometry_sign.launch_sign_scores, engine_mod.run_batch
    monkeypatch.setattr(odometry_sign, "launch_sign_scores",
                        lambda *a, **kw: (scored.append(executor.where), launch(*a, **kw))[1])
    monkeypatch.setattr(engine_mod, "run_batch", lambda r, c, specs, **kw: (batches.append(len(specs)),
                                                                             real_batch(r, c, specs, **kw))[1])
    monkeypatch.setattr(schedule, "available_host_memory",
                        lambda: int(2 * schedule.LIVE_BATCHES * per / schedule.HOST_FRACTION) + 64)
    remote = tmp_path / "remote"
    run_sources(SweepConfig(out_dir=remote, device="auto", **cfg), source, executor=executor, load=lambda s: rec)
    assert scored and set(scored) == {"worker"}
    assert batches == cut                        # two shares of 3 runs, each cut into batches of 2 (or 1)
    # the same records, curves and figure data (config.json says where each ran: its device class too)
    assert records(local) == records(remote) and len(records(local)) == 6
    for sub in ("curves", "figdata"):
        a, b = npz_folder(local / sub), npz_folder(remote / sub)
        assert sorted(a) == sorted(b) and a
        for name in a:
            assert sorted(a[name]) == sorted(b[name])
            for key in a[name]:
                np.testing.assert_array_equal(a[name][key], b[name][key], err_msg=f"{name}:{key}")


def test_worker_shares_split_a_recordings_runs_over_the_devices_that_run_at_once():
    assert schedule.worker_shares(10, 2.0) == schedule.BatchSize(5, 0, 0, "worker")
    assert schedule.worker_shares(11, 4).runs == 3 and schedule.worker_shares(3, 8).runs == 1
    assert schedule.worker_shares(10, None).runs == 10 and schedule.worker_shares(10, 0.5).runs == 10


def test_pack_families_repeats_the_parent_in_every_piece_of_a_family_over_the_limit():
    rec = hallway(200)
    cfg = SweepConfig(seeds=(0, 1), hijacks=3, hijack_rule="even", modes=("laser",), batch_runs=64,
                      filter=FakeFilterConfig())
    plan = plan_recording(RecordingSource("h", "h.txt", "text", "0" * 64), rec, cfg)
    fams = list(plan.families)
    assert [len(f.runs) for f in fams] == [4, 4]                 # a parent and three forks each
    batches = ex.pack_families(fams, 3)
    assert [[len(f.runs) for f in b] for b in batches] == [[3], [2], [3], [2]]
    for b in batches:
        assert not b[0].runs[0].points and all(r.points for r in b[0].runs[1:])
    assert [r.key for b in batches[:2] for r in b[0].runs[1:]] == [r.key for r in fams[0].runs[1:]]
    assert [[len(f.runs) for f in b] for b in ex.pack_families(fams, 8)] == [[4, 4]]
