"""Start-up before a sweep's first batch: the CLI's imports, Warp's initialisation, the kernels' load.

Each repetition runs in a fresh Python process and times, one after the other: importing the CLI
(``magslam_warp.cli.main``, as ``magslam-warp`` does), importing the engine (its kernels are
registered then), ``init_warp()`` (``wp.init``: the CUDA driver and contexts on a GPU), and
``wp.force_load(device)`` (every registered kernel module hashed and loaded from the kernel cache;
a cold cache compiles, so run a warm-up first). It also reports whether Matplotlib was imported
before the report needs it (it should not be).

Run as ``python benchmarks/bench_startup.py --device cuda:0 --repeat 3``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

CHILD = r"""
import json, sys, time
def now():
    return time.perf_counter(), time.process_time()
t = [now()]
import magslam_warp.cli.main
t.append(now())
import magslam_warp.engine.engine
t.append(now())
from magslam_warp.warp_setup import init_warp, quiet_warp
quiet_warp(); init_warp()
t.append(now())
import warp as wp
wp.force_load(device=sys.argv[1])
t.append(now())
names = ["cli import", "engine import", "wp.init", "kernel load"]
print(json.dumps({"phases": {n: [b[0] - a[0], b[1] - a[1]] for n, a, b in zip(names, t, t[1:])},
                  "matplotlib": any(m.split(".")[0] == "matplotlib" for m in sys.modules)}))
"""


def one_run(device: str) -> dict:
    """The phases of one fresh process: name -> (wall s, CPU s), and whether Matplotlib was imported."""
    out = subprocess.run([sys.executable, "-c", CHILD, device], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--append", type=Path, help="append the table to this Markdown file")
    args = ap.parse_args(argv)
    rows = []
    for i in range(args.repeat):
        r = one_run(args.device)
        ph = r["phases"]
        rows.append([str(i + 1)] + [f"{ph[n][0]:.2f} / {ph[n][1]:.2f}" for n in ph]
                    + [f"{sum(v[0] for v in ph.values()):.2f}", "yes" if r["matplotlib"] else "no"])
        print(f"run {i + 1}: " + ", ".join(f"{n} {v[0]:.2f} s wall {v[1]:.2f} s CPU" for n, v in ph.items()),
              flush=True)
    table = format_table(["run", "cli import [s wall / CPU]", "engine import", "wp.init", "kernel load",
                          "total wall [s]", "matplotlib imported"], rows)
    print(table)
    if args.append:
        append_markdown(args.append, f"bench_startup.py --device {args.device}", args.device, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
