"""The odometry sign test's scoring (``odometry_sign=auto``) on each device, and whether the devices decide alike.

For each recording (its odometry's sign is tested only where it never moves backwards; the scores
are timed either way) and each device: :func:`magslam_warp.engine.odometry_sign.sign_scores` of a
fresh copy of the recording (nothing memoised), wall time, warm (the kernel loaded by a first call
on a small copy), and the decision (:func:`decide_signs` at the default margin) against the first
device's: the steps reversed, the typical fit, and the largest score difference. ``--long
STEPS,BEAMS`` adds a synthetic log of that size for timing only (the first recording's scans
resampled to BEAMS beams and repeated to STEPS steps; its decision means nothing): 432000,1081 is
a 3-hour log of a 40 Hz, 1081-beam laser, whose CPU scoring takes minutes (skipped on the CPU
unless ``--long-cpu``). ``--forked N`` also times what a CPU sweep does before its first batch:
every recording scored in pieces over N forked processes (``sweep.runner.score_signs_forked``)
against the same in one process, and checks that the scores are the same.

Run as ``python benchmarks/bench_odometry_sign.py LOG... --devices cpu,cuda:0 [--long 432000,1081]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402


def long_log(recording, steps: int, beams: int):
    """The first recording's scans resampled to ``beams`` beams over its field of view and repeated
    to ``steps`` steps, with its odometry repeated alike (timing only)."""
    angles = np.linspace(float(recording.beam_angles[0]), float(recording.beam_angles[-1]), beams)
    src = recording.beam_angles.astype(np.float64)
    ranges = np.stack([np.interp(angles, src, np.nan_to_num(r, nan=recording.range_max)) for r in recording.ranges])
    index = np.arange(steps) % recording.step_count
    odometry = recording.odometry_increments()[index]
    from magslam_warp.recording import Recording
    return Recording(time=np.arange(steps) * 0.025, ranges=ranges[index].astype(np.float32), beam_angles=angles,
                     range_min=recording.range_min, range_max=recording.range_max, no_return=recording.no_return,
                     control=np.tile([0.025, 0.0, 0.0], (steps, 1)), odometry=odometry,
                     laser_offset=recording.laser_offset)


def time_scores(recording, device: str):
    from magslam_warp.engine.odometry_sign import decide_signs, sign_scores

    fresh = dataclasses.replace(recording)            # a new object: nothing memoised
    t0 = time.perf_counter()
    best, pairs = sign_scores(fresh, device)
    seconds = time.perf_counter() - t0
    return seconds, best, decide_signs(fresh, 0.1, device)


def forked_row(recordings, workers: int) -> list:
    """Every recording scored on the CPU in one process, then (those that need it) in pieces over
    ``workers`` forked processes (fresh copies each time); the scores must be equal."""
    from magslam_warp.engine import FilterConfig
    from magslam_warp.engine.odometry_sign import scores_key, sign_scores
    from magslam_warp.recording import derived_values
    from magslam_warp.sweep.runner import score_signs_forked

    turn = [dataclasses.replace(r) for r in recordings]
    t0 = time.perf_counter()
    for r in turn:
        sign_scores(r)
    one = time.perf_counter() - t0
    forked = [dataclasses.replace(r) for r in recordings]
    t0 = time.perf_counter()
    done = score_signs_forked(forked, FilterConfig(), workers)
    many = time.perf_counter() - t0
    key = scores_key("cpu")
    # a recording whose odometry has a sign is not scored by the sweep (it needs no scores)
    same = all(np.array_equal(derived_values(a)[key][0], derived_values(b)[key][0])
               for a, b in zip(turn, forked) if key in derived_values(b))
    return [f"all {len(recordings)} above, in one process / over {workers} forked", "", "", "cpu",
            f"{one:.3f} / {many:.3f}", "", "", "yes" if same and done else f"NO (forked: {done})", ""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recordings", nargs="+")
    ap.add_argument("--devices", default="cpu")
    ap.add_argument("--long", default="", help="STEPS,BEAMS of a synthetic log for timing")
    ap.add_argument("--long-cpu", action="store_true", help="also score the synthetic log on the CPU")
    ap.add_argument("--forked", type=int, default=0, help="also time the CPU scoring over this many forked processes")
    ap.add_argument("--append", type=Path, help="append the table to this Markdown file")
    args = ap.parse_args(argv)
    from magslam_warp.io import load_recording
    from magslam_warp.warp_setup import init_warp, quiet_warp

    quiet_warp()
    init_warp()
    devices = args.devices.split(",")
    logs = [(Path(p).name, load_recording(p)) for p in args.recordings]
    for device in devices:                            # the kernel loaded (or compiled) before any timing
        time_scores(logs[0][1].slice(0, 3), device)
    if args.long:
        steps, beams = (int(v) for v in args.long.split(","))
        logs.append((f"synthetic {steps} x {beams} (timing only)", long_log(logs[0][1], steps, beams)))
    rows = []
    for name, rec in logs:
        first = None
        for device in devices:
            if name.startswith("synthetic") and device == "cpu" and not args.long_cpu:
                rows.append([name, rec.step_count, rec.beam_count, device, "skipped", "", "", "", ""])
                continue
            seconds, best, decision = time_scores(rec, device)
            if first is None:
                first = (best, decision)
                same, diff = "(first)", ""
            else:
                same = "yes" if np.array_equal(first[1].reversed, decision.reversed) else \
                    f"NO ({int(np.sum(first[1].reversed != decision.reversed))} steps differ)"
                diff = f"{float(np.max(np.abs(first[0] - best))):.2e}"
            rows.append([name, rec.step_count, rec.beam_count, device, f"{seconds:.3f}",
                         int(decision.reversed.sum()), f"{decision.typical_fit:.4f}", same, diff])
            print(rows[-1], flush=True)
    if args.forked:
        rows.append(forked_row([rec for name, rec in logs if not name.startswith("synthetic")], args.forked))
        print(rows[-1], flush=True)
    table = format_table(["recording", "scans", "beams", "device", "scoring s (wall)", "reversed", "typical fit",
                          "same decision as the first device", "max score difference"], rows)
    print(table)
    if args.append:
        append_markdown(args.append, "Odometry sign scoring per device (bench_odometry_sign.py)", devices[-1], table,
                        "A fresh copy of each recording a device (nothing memoised); kernel loaded beforehand.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
