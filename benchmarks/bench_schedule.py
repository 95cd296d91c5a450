"""Sweep schedule profile: where a sweep's wall time goes, per batch size and evaluation overlap.

Each configuration runs ``sweep DATASETS --seeds N`` (SweepConfig's ``FilterConfig()``: the paper's
design, ``--map shared``) in a fresh Python process, in that process (``LocalExecutor``), and sums
what every batch reports: the engine batch's wall time (``TaskOutput.elapsed_s``: set-up, every step, the copy back) and its
evaluation's (``TaskOutput.evaluate_s``). With ``--overlap on`` the evaluation and the store
writes run in the sweep's background thread (``runner.BatchWriter``) while the next batch runs,
so ``wall - engine`` is what the host adds on the critical path
(start-up, recordings, planning, the store, and any evaluation not hidden). No report is written
(``bench sweep`` times the whole command). Records are compared field by field (all but
``elapsed_s``) between the configurations.

Run as ``python benchmarks/bench_schedule.py [DATASETS] --seeds 100 --device cuda:0
--batch-runs 64,auto --overlap off,on``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

DEFAULT_DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def profile_one(datasets: str, seeds: int, device: str, batch_runs: int | None, overlap: bool, out: str) -> dict:
    """Run the sweep in this process and return its timings (see the module docstring)."""
    from magslam_warp.sweep import SweepConfig, run_sweep
    from magslam_warp.sweep.executors import LocalExecutor
    from magslam_warp.warp_setup import quiet_warp

    quiet_warp()
    stats = []

    from magslam_warp.sweep import tasks as tasks_mod

    evaluate = tasks_mod.evaluate_task
    batches = []                # (engine s, engine runs) a batch, in the order they ran
    evaluations = []            # (evaluation s, records) a batch, from the thread that evaluated it

    def timed_evaluate(task, recording, batch):
        out = evaluate(task, recording, batch)
        evaluations.append((out.evaluate_s, len(out.records)))
        return out

    class Timed(LocalExecutor):
        def batches(self, tasks, load):             # overlap on: engine batches, evaluated by the runner
            for task, recording, batch in super().batches(tasks, load):
                batches.append((batch.elapsed_s, task.engine_runs))
                yield task, recording, batch

        def map(self, tasks, load):                 # overlap off: each task whole
            for output in super().map(tasks, load):
                batches.append((output.elapsed_s, output.task.engine_runs))
                yield output

    tasks_mod.evaluate_task = timed_evaluate
    t0 = time.perf_counter()
    config = SweepConfig(seeds=tuple(range(seeds)), device=device, out_dir=Path(out), batch_runs=batch_runs)
    try:
        result = run_sweep(config, [datasets], executor=Timed(overlap=overlap))
    finally:
        tasks_mod.evaluate_task = evaluate
    wall = time.perf_counter() - t0
    runs = [b[1] for b in batches]
    return {"wall_s": wall, "engine_s": sum(b[0] for b in batches), "evaluate_s": sum(e[0] for e in evaluations),
            "records": result.new_runs, "tasks": len(batches), "runs_min": min(runs, default=0),
            "runs_max": max(runs, default=0)}


def same_records(a: Path, b: Path) -> tuple[int, int]:
    """(records in both stores identical but ``elapsed_s``, records in ``a``)."""
    def load(p):
        out = {}
        for line in (Path(p) / "runs.jsonl").read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                r.pop("elapsed_s", None)
                out[r["run_id"]] = r
        return out
    ra, rb = load(a), load(b)
    return sum(1 for k in ra if rb.get(k) == ra[k]), len(ra)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Where a sweep's wall time goes, per batch size and overlap.")
    p.add_argument("datasets", nargs="?", default=str(DEFAULT_DATASETS))
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--device", default="auto")
    p.add_argument("--batch-runs", default="64,auto", help="comma-separated run counts or 'auto'")
    p.add_argument("--overlap", default="on", help="comma-separated on/off")
    p.add_argument("--out-dir", default="/tmp/bench-schedule")
    p.add_argument("--timeout", type=float, default=None)
    p.add_argument("--append", default=None)
    p.add_argument("--one", default=None, help=argparse.SUPPRESS)   # internal: BATCH:OVERLAP:OUT in this process
    args = p.parse_args(argv)
    if args.one:
        batch, overlap, out = args.one.split(":", 2)
        res = profile_one(args.datasets, args.seeds, args.device, None if batch == "auto" else int(batch),
                          overlap == "on", out)
        print("PROFILE " + json.dumps(res))
        return
    rows, stores = [], []
    for batch in [b.strip() for b in args.batch_runs.split(",") if b.strip()]:
        for overlap in [o.strip() for o in args.overlap.split(",") if o.strip()]:
            out = Path(args.out_dir) / f"b{batch}-{overlap}"
            cmd = [sys.executable, __file__, args.datasets, "--seeds", str(args.seeds), "--device", args.device,
                   "--one", f"{batch}:{overlap}:{out}"]
            t0 = time.perf_counter()
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
                lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("PROFILE ")]
                res = json.loads(lines[-1][8:]) if lines else None
                if res is None:
                    print(proc.stdout[-2000:] + proc.stderr[-2000:], file=sys.stderr)
            except subprocess.TimeoutExpired:
                res = None
            if res is None:
                rows.append([batch, overlap, f"{time.perf_counter() - t0:.1f} (failed or stopped)", "-", "-", "-", "-",
                             "-", "-"])
                continue
            stores.append(out)
            same = "-" if len(stores) == 1 else "{} of {}".format(*same_records(stores[0], out))
            rows.append([batch, overlap, f"{res['wall_s']:.1f}", f"{res['engine_s']:.1f}", f"{res['evaluate_s']:.1f}",
                         f"{res['wall_s'] - res['engine_s']:.1f}",
                         f"{res['tasks']} ({res['runs_min']}-{res['runs_max']} runs)",
                         f"{res['records'] / res['wall_s']:.1f}", same])
    table = format_table(["batch runs", "overlap", "wall [s]", "engine [s]", "evaluation [s]", "wall - engine [s]",
                          "batches (runs each)", "records/s", "records identical to the first"], rows)
    summary = (f"`sweep {args.datasets} --seeds {args.seeds} --device {args.device}` in process (LocalExecutor, "
               "no report), fresh process per row; engine = sum of the batches' wall times, evaluation = sum of "
               "their evaluations (in a thread, beside the next batch, with overlap on)")
    print(summary)
    print(table)
    if args.append:
        from magslam_warp.engine import resolve_device

        append_markdown(args.append, "Sweep schedule", resolve_device(args.device), table, summary)


if __name__ == "__main__":
    main()
