"""Host or device: does the engine's step loop wait on the host at sweep batch sizes?

For each batch size an :class:`~magslam_warp.engine.Engine` of that many runs (default filter,
``laser+mag``, every run its own seed, the recording from step 0) is stepped ``entries`` times
after a warm-up. ``enqueue`` is the host's wall time to issue the steps (``Engine.step`` launches
the captured graphs and the host-scheduled copies without waiting), ``total`` the time until the
device has finished them. ``enqueue`` well under ``total`` means the host runs ahead and the device
is the limit; the two close together mean the loop is bound by the host (Python and launches).

Run as ``python benchmarks/bench_hostsync.py [RECORDING] --device cuda:0 --runs 64,400,800``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

DEFAULT_RECORDING = Path(__file__).resolve().parents[1] / "datasets" / "hallway-elevator.txt"


def measure(recording_path: str, device: str, runs: int, entries: int, warmup: int, start: int) -> dict:
    """Enqueue and total seconds of ``entries`` steps of a batch of ``runs`` runs."""
    import numpy as np
    import warp as wp

    from magslam_warp.engine import Engine, FilterConfig, RunSpec
    from magslam_warp.io import load_recording

    rec = load_recording(recording_path)
    steps = np.arange(start, min(rec.step_count, start + warmup + entries), dtype=np.int64)
    specs = [RunSpec(seed=s, mode="laser+mag", schedule=steps, hijack=np.zeros(steps.size, bool)) for s in range(runs)]
    engine = Engine(rec, FilterConfig(), specs, device=device)
    for _ in range(warmup):
        engine.step()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(steps.size - warmup):
        engine.step()
    enqueue = time.perf_counter() - t0
    wp.synchronize_device(device)
    total = time.perf_counter() - t0
    return {"runs": runs, "entries": steps.size - warmup, "enqueue_s": enqueue, "total_s": total}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Host enqueue time against device time of the engine step loop.")
    p.add_argument("recording", nargs="?", default=str(DEFAULT_RECORDING))
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--runs", default="64,400,800")
    p.add_argument("--entries", type=int, default=300)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--start", type=int, default=100)
    p.add_argument("--append", default=None)
    args = p.parse_args(argv)
    from magslam_warp.warp_setup import quiet_warp

    quiet_warp()
    rows = []
    for n in [int(x) for x in args.runs.split(",") if x.strip()]:
        r = measure(args.recording, args.device, n, args.entries, args.warmup, args.start)
        rows.append([n, r["entries"], f"{1e3 * r['enqueue_s'] / r['entries']:.3f}",
                     f"{1e3 * r['total_s'] / r['entries']:.3f}", f"{100 * r['enqueue_s'] / r['total_s']:.0f}%",
                     f"{n * r['entries'] / r['total_s']:.3g}"])
    table = format_table(["runs", "entries", "host enqueue [ms/step]", "device done [ms/step]", "enqueue / total",
                          "run-steps/s"], rows)
    summary = (f"{args.recording}: default filter (200 particles, slots for 3000), laser+mag, entries "
               f"{args.start}..{args.start + args.warmup + args.entries - 1}, the first {args.warmup} as warm-up")
    print(summary)
    print(table)
    if args.append:
        append_markdown(args.append, "Engine step loop: host or device", args.device, table, summary)


if __name__ == "__main__":
    main()
