"""Thread or process for the sweep's overlap: what each costs the step loop of the next batch.

The sweep overlaps batch k's evaluation and store writes with batch k + 1 on the device
(``runner.BatchWriter``). A thread shares the GIL with the step loop; a worker process would not,
but it has to receive the batch's results. This measures both on one real engine batch:

* **process**: the bytes and the time to pickle the batch (``tasks.EngineBatch``: every run's
  final maps, trajectory, snapshots) and to unpickle it, the least a worker process must pay
  before it can evaluate (a pipe or shared memory adds its own copy);
* **thread**: an emulated CUDA step loop, each step ``--host-us`` of Python (the host's enqueue
  work, 5 us a step on the H100 host: BENCHMARKS.md, issue 15) then a ``--step-ms`` wait with the
  GIL released (``time.sleep``, as a launch blocks in Warp's native library when the device queue
  is full), run alone and while a second thread evaluates the batch over and over
  (``tasks.evaluate_task``, the real work), at the interpreter's switch interval and at
  ``--switch-ms``. The loop's time per step with the evaluation against alone is the slowdown the
  device would see while the host evaluates. Each step waits on its own (no queue of launches
  that could absorb a late one), so it is an upper bound.

Run as ``python benchmarks/bench_overlap.py datasets/office-loop.mcap --map shared --runs 4``.
"""

from __future__ import annotations

import argparse
import json
import pickle
import statistics
import sys
import threading
import time
from pathlib import Path


def engine_batch(path: str, map_design: str | None, runs: int, device: str):
    """(task, recording, EngineBatch) of the first task of ``runs`` engine runs of ``path``."""
    from magslam_warp.engine.config import design_config
    from magslam_warp.sweep import SweepConfig
    from magslam_warp.sweep import tasks as tasks_mod
    from magslam_warp.sweep.plan import discover_recordings, plan_recording
    from magslam_warp.sweep.runner import default_loader
    from magslam_warp.warp_setup import quiet_warp

    quiet_warp()
    source = discover_recordings([path])[0]
    recording = default_loader(source)
    config = SweepConfig(seeds=(0,), device=device, out_dir=Path("/tmp/bench-overlap"),
                         filter=design_config(map_design, None), batch_runs=runs)
    plan = plan_recording(source, recording, config)
    task = tasks_mod.make_tasks(plan, config, set(), runs)[0]
    t0 = time.perf_counter()
    batch = tasks_mod.run_engine(task, recording)
    return task, recording, batch, time.perf_counter() - t0


def step_loop(steps: int, host_us: float, step_ms: float) -> float:
    """Mean seconds a step of the emulated loop."""
    t0 = time.perf_counter()
    for _ in range(steps):
        end = time.perf_counter() + host_us * 1e-6
        while time.perf_counter() < end:          # Python work holding the GIL
            pass
        time.sleep(step_ms * 1e-3)                 # blocked in native code, GIL released
    return (time.perf_counter() - t0) / steps


def against_evaluation(task, recording, batch, steps, host_us, step_ms) -> tuple[float, list[float]]:
    """(mean step time, evaluation times) with the evaluation looping in a second thread."""
    from magslam_warp.sweep import tasks as tasks_mod

    stop = threading.Event()
    times: list[float] = []

    def evaluate():
        while not stop.is_set():
            t0 = time.perf_counter()
            tasks_mod.evaluate_task(task, recording, batch)
            times.append(time.perf_counter() - t0)

    worker = threading.Thread(target=evaluate)
    worker.start()
    time.sleep(0.05)
    try:
        per = step_loop(steps, host_us, step_ms)
    finally:
        stop.set()
        worker.join()
    return per, times


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Thread or process for the sweep's overlap (module doc).")
    p.add_argument("recording")
    p.add_argument("--map", dest="map_design", default="shared")
    p.add_argument("--runs", type=int, default=4, help="engine runs in the batch")
    p.add_argument("--device", default="cpu")
    p.add_argument("--steps", type=int, default=1500, help="steps of the emulated loop a measurement")
    p.add_argument("--host-us", type=float, default=5.0)
    p.add_argument("--step-ms", type=float, default=1.5)
    p.add_argument("--switch-ms", type=float, default=0.5, help="a shorter switch interval to try")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    from magslam_warp.sweep import tasks as tasks_mod

    task, recording, batch, engine_s = engine_batch(a.recording, a.map_design, a.runs, a.device)
    n = len(batch.results)
    t0 = time.perf_counter()
    blob = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
    dump_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pickle.loads(blob)
    load_s = time.perf_counter() - t0
    alone = []
    for _ in range(3):
        t0 = time.perf_counter()
        out = tasks_mod.evaluate_task(task, recording, batch)
        alone.append(time.perf_counter() - t0)
    res = {"recording": a.recording, "runs": n, "records": len(out.records), "engine_s": engine_s,
           "pickle_bytes": len(blob), "pickle_bytes_per_run": len(blob) / n, "pickle_s": dump_s, "unpickle_s": load_s,
           "evaluate_alone_s": statistics.median(alone), "host_us": a.host_us, "step_ms": a.step_ms,
           "switch_interval_ms": sys.getswitchinterval() * 1e3}
    res["step_alone_ms"] = 1e3 * step_loop(a.steps, a.host_us, a.step_ms)
    per, times = against_evaluation(task, recording, batch, a.steps, a.host_us, a.step_ms)
    res["step_with_evaluation_ms"] = 1e3 * per
    res["evaluate_concurrent_s"] = statistics.median(times) if times else None
    default = sys.getswitchinterval()
    sys.setswitchinterval(a.switch_ms * 1e-3)
    try:
        per, times = against_evaluation(task, recording, batch, a.steps, a.host_us, a.step_ms)
    finally:
        sys.setswitchinterval(default)
    res["short_switch_ms"] = a.switch_ms
    res["step_with_evaluation_short_switch_ms"] = 1e3 * per
    res["evaluate_concurrent_short_switch_s"] = statistics.median(times) if times else None
    print(f"{a.recording}: {n} runs ({res['records']} records), engine {engine_s:.1f} s on {a.device}")
    print(f"  process: the batch pickles to {len(blob) / 1e6:.1f} MB ({len(blob) / n / 1e6:.2f} MB a run) in "
          f"{dump_s * 1e3:.0f} ms, unpickles in {load_s * 1e3:.0f} ms; its evaluation alone "
          f"{res['evaluate_alone_s'] * 1e3:.0f} ms")
    print(f"  thread: emulated step ({a.host_us:g} us Python + {a.step_ms:g} ms GIL released) alone "
          f"{res['step_alone_ms']:.3f} ms; with the evaluation in a thread {res['step_with_evaluation_ms']:.3f} ms "
          f"(switch interval {res['switch_interval_ms']:g} ms; evaluation {res['evaluate_concurrent_s'] * 1e3:.0f} ms), "
          f"{res['step_with_evaluation_short_switch_ms']:.3f} ms at {a.switch_ms:g} ms "
          f"(evaluation {res['evaluate_concurrent_short_switch_s'] * 1e3:.0f} ms)")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    sys.exit(main())
