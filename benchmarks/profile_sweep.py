"""Where a CPU sweep's time goes: engine stages, engine set-up and copy-back, evaluation, report.

Runs ``sweep DATASETS --seeds N [--map DESIGN]`` in this process (``LocalExecutor``, everything in
turn unless ``--overlap``), with the batches the CLI's ``--workers W`` would make (the same tasks, run
one after the other), and reports per part the wall time of this single-threaded process, which
on an otherwise idle core is its CPU time (with ``--overlap`` the evaluation and store parts are
those of the background thread, beside the steps):

* ``engine:<stage>``: every engine step runs uncaptured with the engine's own stage timer
  (``Engine.step(timings)``: a device synchronisation around each named stage; on the CPU a
  stage's time is its kernels' plus the Python launch overhead, which the captured step of a
  real sweep does not pay: ``--captured`` runs the captured step instead and reports the steps
  as one part);
* ``engine:setup`` (``Engine.__init__``: allocation, upload, capture), ``engine:results``
  (``Engine.results``: copy-back, the per-particle ancestry);
* ``evaluate`` (``tasks.evaluate_task``), ``store:<write>`` (the results store's curve, record and figure-data
  writes, fsync included), ``report`` (the report of the store, figures drawn in
  turn), ``read`` and ``plan`` (the recordings read, their hijack points planned), ``other`` (the rest of
  the wall time: imports are before it; magnetic profiles, batch sizing, progress).

With ``--split`` the scan matcher's seconds are split by a least-squares fit over the steps
(reading the engine's flags after every step) into relocalising particles scored, mapping particles
climbed and runs stepped (the idle slots). With ``--cprofile FILE`` the whole sweep also runs under
cProfile (its overhead inflates the Python-heavy parts) and the top functions by cumulative time are
printed.

The host between batches (where the device idles): from one engine batch's end to the next one's
start, before the first batch (start-up, reading, planning) and after the last (its evaluation and
writes). With ``--overlap`` the sweep evaluates and writes each batch in the background while the
next one runs (``sweep --overlap on``); without it, in turn (the CPU default). ``--batch-runs``
sets the batch size (several batches of a small sweep).

With ``--device cuda:0`` the same on a GPU (``benchmarks/gpu_run.sh gprofile``): each stage's time is
then its kernels' device time plus the launch latency of an uncaptured step (the captured sweep pays
neither the syncs nor the launches), and chunks run one at a time (no waves). Every engine chunk is
listed with its runs, entries, relocalisation-wide entries and milliseconds a step. A SIGTERM (the
``timeout`` of gpu_run.sh) ends the sweep and prints the parts measured so far.

Run as ``python benchmarks/profile_sweep.py datasets --seeds 4 --map particle --workers 2 --split``
(BENCHMARKS.md, *The per-particle-map design on the CPU*).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import signal
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

DEFAULT_DATASETS = Path(__file__).resolve().parents[1] / "datasets"


class Stopped(Exception):
    """Raised by SIGTERM (``timeout``): the profile reports the parts measured until then."""


def _stop(signum, frame):
    raise Stopped()


def profile(datasets: str, seeds: int, map_design: str | None, workers: int, out: str, captured: bool,
            report: bool, split: bool = False, device: str = "cpu", overlap: bool = False,
            batch_runs: int | None = None) -> dict:
    """Run the sweep in this process and return the seconds per part (see the module docstring)."""
    from magslam_warp.engine import batch as batch_mod
    from magslam_warp.engine import engine as engine_mod
    from magslam_warp.engine.config import design_config
    from magslam_warp.sweep import SweepConfig, run_sweep
    from magslam_warp.sweep import tasks as tasks_mod
    from magslam_warp.sweep import runner as runner_mod
    from magslam_warp.sweep.store import ResultsStore
    from magslam_warp.sweep.executors import LocalExecutor
    from magslam_warp.warp_setup import quiet_warp

    quiet_warp()
    from warp import synchronize_device as wp_sync

    parts: dict[str, float] = defaultdict(float)
    stages: dict[str, float] = {}
    chunks: list[dict] = []
    samples: list[tuple[float, float, float, float]] = []
    counts: dict[str, int] = defaultdict(int)
    stopped = False
    Engine = engine_mod.Engine
    original = {"init": Engine.__init__, "run": Engine.run, "results": Engine.results,
                "evaluate": tasks_mod.evaluate_task, "waves": batch_mod.plan_waves,
                "store": {k: getattr(ResultsStore, k) for k in ("write_curve", "append", "append_many", "write_figdata")},
                "plan": runner_mod.plan_recordings, "read": runner_mod.default_loader,
                "run_engine": tasks_mod.run_engine}
    spans: list[tuple[float, float]] = []      # (start, end) of every engine batch, main thread

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                parts[name] += time.perf_counter() - t0
                counts[name] += 1
        return wrapper

    def run(self, progress=None):
        timings = stages        # every engine's stages add up here as they run (a stopped profile keeps them)
        t0 = time.perf_counter()
        chunk = {"recording": f"{self.recording.step_count} steps, grid {self.grid.width}x{self.grid.height}",
                 "runs": self.run_count,
                 "entries": self.entries, "wide_entries": len(getattr(self, "wide_entries", ())), "done": 0, "steps_s": 0.0}
        chunks.append(chunk)
        while self.entry_index < self.entries:
            before = timings.get("scanmatch", 0.0)
            n_before = self.state.n_active.numpy().copy() if split else None
            t1 = time.perf_counter()
            self.step(None if captured else timings)
            dt = time.perf_counter() - t1
            parts["engine:steps"] += dt
            chunk["steps_s"] += dt
            chunk["done"] += 1
            counts["engine:steps"] += 1
            if split:
                s = self.state
                on = s.laser_on.numpy() != 0
                reloc = s.relocalizing.numpy() != 0
                n = np.maximum(n_before, s.n_active.numpy())
                samples.append((timings.get("scanmatch", 0.0) - before, float(n[on & reloc].sum()),
                                float(n_before[on & ~reloc].sum()), float(self.run_count)))
        if captured:
            wp_sync(self.device)
            parts["engine:steps"] += time.perf_counter() - t0 - chunk["steps_s"]
            chunk["steps_s"] = time.perf_counter() - t0
        return self.results()

    class Sized(LocalExecutor):
        def describe(self, config):
            return {**super().describe(config), "workers": workers}

    def run_engine(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original["run_engine"](*args, **kwargs)
        finally:
            spans.append((t0, time.perf_counter()))

    Engine.__init__ = timed("engine:setup", original["init"])
    tasks_mod.run_engine = run_engine
    # one chunk at a time (the stage timer synchronises the device around every stage anyway)
    batch_mod.plan_waves = lambda chunks, per_run, max_bytes, concurrent: original["waves"](chunks, per_run,
                                                                                         max_bytes, False)
    Engine.run = run
    Engine.results = timed("engine:results", original["results"])
    tasks_mod.evaluate_task = timed("evaluate", original["evaluate"])
    for k, fn in original["store"].items():          # the store's writes (files, fsync) between batches
        setattr(ResultsStore, k, timed("store:" + k, fn))
    runner_mod.plan_recordings = timed("plan", original["plan"])
    runner_mod.default_loader = timed("read", original["read"])
    try:
        flt = design_config(map_design, None)
        config = SweepConfig(seeds=tuple(range(seeds)), device=device, out_dir=Path(out), filter=flt,
                             batch_runs=batch_runs)
        t0 = time.perf_counter()
        c0 = time.process_time()
        result = None
        try:
            result = run_sweep(config, [datasets], executor=Sized(overlap=overlap))
        except Stopped:                  # the time limit's SIGTERM: report what ran so far
            stopped = True
        t_sweep = time.perf_counter() - t0
        if report and result is not None:
            from magslam_warp.report import write_report
            os.environ["MAGSLAM_REPORT_WORKERS"] = "1"
            t1 = time.perf_counter()
            write_report(Path(out), recordings=result.recordings)
            parts["report"] = time.perf_counter() - t1
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
    finally:
        Engine.__init__, Engine.run, Engine.results = original["init"], original["run"], original["results"]
        tasks_mod.evaluate_task = original["evaluate"]
        batch_mod.plan_waves = original["waves"]
        for k, fn in original["store"].items():
            setattr(ResultsStore, k, fn)
        runner_mod.plan_recordings, runner_mod.default_loader = original["plan"], original["read"]
        tasks_mod.run_engine = original["run_engine"]
    for k, v in stages.items():
        parts["engine:" + k] += v
    steps = parts["engine:steps"]
    named = steps + sum(parts[k] for k in ("engine:setup", "engine:results", "evaluate", "report")) + sum(
        v for k, v in parts.items() if k.startswith("store:") or k in ("plan", "read"))
    stage_sum = sum(v for k, v in parts.items() if k.startswith("engine:") and k not in
                    ("engine:steps", "engine:setup", "engine:results"))
    parts["engine:unstaged"] = max(0.0, steps - stage_sum) if not captured else 0.0
    parts["other"] = max(0.0, wall - named)
    fit = None
    if split and samples:
        # scanmatch seconds per step ~ a * relocalising particles scored + b * mapping particles
        # climbed + c * runs in the batch (the passes over idle slots)
        a = np.array(samples, np.float64)
        coef = np.linalg.lstsq(a[:, 1:], a[:, 0], rcond=None)[0]
        fit = {"s_per_reloc_particle": coef[0], "s_per_climbing_particle": coef[1], "s_per_run_step": coef[2],
               "reloc_particles": a[:, 1].sum(), "climbing_particles": a[:, 2].sum(), "run_steps": a[:, 3].sum(),
               "reloc_s": coef[0] * a[:, 1].sum(), "climb_s": coef[1] * a[:, 2].sum(),
               "idle_s": coef[2] * a[:, 3].sum(), "scanmatch_s": a[:, 0].sum()}
    # the host between batches: from one engine batch's end to the next one's start (the device idles
    # there), before the first (start-up, reading, planning, store) and after the last (its evaluation)
    between = [b[0] - a[1] for a, b in zip(spans, spans[1:])]
    host = {"batches": len(spans), "between_s": between,
            "before_first_s": spans[0][0] - t0 if spans else None,
            "after_last_s": t0 + t_sweep - spans[-1][1] if spans else None}
    return {"wall_s": wall, "scanmatch_split": fit, "host": host, "overlap": overlap, "process_cpu_s": cpu, "sweep_s": t_sweep,
            "records": None if result is None else result.new_runs, "stopped": stopped, "device": device,
            "chunks": chunks,
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
            "parts": dict(parts), "counts": dict(counts)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Where a CPU sweep's time goes (see the module docstring).")
    p.add_argument("datasets", nargs="?", default=str(DEFAULT_DATASETS))
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--map", dest="map_design", default=None)
    p.add_argument("--workers", type=int, default=2, help="size the batches as the CLI's --workers would")
    p.add_argument("--device", default="cpu", help="Warp device of the engine (cuda:0: every stage synchronised)")
    p.add_argument("--overlap", action="store_true",
                   help="evaluate and write each batch in the background while the next one runs (the sweep's "
                        "--overlap on; default off: everything in turn)")
    p.add_argument("--batch-runs", type=int, default=None, help="most engine runs a batch (default: sized as the CLI)")
    p.add_argument("--out", default="/tmp/profile-sweep")
    p.add_argument("--captured", action="store_true", help="captured steps (no per-stage split)")
    p.add_argument("--no-report", action="store_true")
    p.add_argument("--split", action="store_true",
                   help="split the scan matcher's time between relocalising and mapping particles (a fit over steps)")
    p.add_argument("--cprofile", default=None, help="write cProfile stats here and print the top functions")
    p.add_argument("--json", default=None, help="write the result here")
    a = p.parse_args(argv)
    signal.signal(signal.SIGTERM, _stop)
    prof = cProfile.Profile() if a.cprofile else None
    if prof:
        prof.enable()
    res = profile(a.datasets, a.seeds, a.map_design, a.workers, a.out, a.captured, not a.no_report, a.split,
                  a.device, a.overlap, a.batch_runs)
    if prof:
        prof.disable()
        prof.dump_stats(a.cprofile)
        pstats.Stats(a.cprofile).sort_stats("cumulative").print_stats(40)
    total = res["wall_s"]
    print(f"{res['device']}: wall {total:.1f} s, process CPU {res['process_cpu_s']:.1f} s, {res['records']} records"
          f"{' (STOPPED at the time limit: the parts so far)' if res['stopped'] else ''}, "
          f"peak RSS {res['peak_rss_gb']:.2f} GB")
    h = res["host"]
    if h["batches"]:
        gaps = h["between_s"]
        print(f"  host between batches ({'overlapped' if res['overlap'] else 'in turn'}): {h['batches']} batches, "
              f"before the first {h['before_first_s']:.2f} s, between them {sum(gaps):.2f} s "
              f"({', '.join(f'{g:.2f}' for g in gaps)}), after the last {h['after_last_s']:.2f} s")
    for c in res["chunks"]:
        steps = max(1, c["done"])
        print(f"  chunk {c['recording']}: {c['runs']} runs x {c['entries']} entries ({c['wide_entries']} wide, "
              f"{c['done']} stepped), "
              f"steps {c['steps_s']:.2f} s = {1e3 * c['steps_s'] / steps:.3f} ms a step")
    for k, v in sorted(res["parts"].items(), key=lambda kv: -kv[1]):
        if k != "engine:steps":
            print(f"  {k:24s} {v:8.2f} s  {100 * v / total:5.1f} %  ({res['counts'].get(k, '')})")
    print(f"  {'(engine:steps total)':24s} {res['parts'].get('engine:steps', 0.0):8.2f} s")
    if res["scanmatch_split"]:
        f = res["scanmatch_split"]
        print(f"  scanmatch split (fit): relocalising {f['reloc_s']:.1f} s ({f['reloc_particles']:.3g} particle-scans, "
              f"{1e6 * f['s_per_reloc_particle']:.2f} us each), mapping {f['climb_s']:.1f} s "
              f"({f['climbing_particles']:.3g} climbs, {1e6 * f['s_per_climbing_particle']:.1f} us each), "
              f"idle slots {f['idle_s']:.1f} s; measured {f['scanmatch_s']:.1f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    sys.exit(main())
