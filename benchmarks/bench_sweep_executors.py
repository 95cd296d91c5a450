"""Sweep executors: wall time of one sweep with the tasks in this process or in N worker processes,
and whether every executor and device gives the same records.

Each configuration is a fresh ``python -m magslam_warp.cli.main sweep ...`` process (start-up, kernel
loading and worker start-up included), so the times are what a user waits for. The stores are then
compared record by record with the timing field ``elapsed_s`` left out (docs/CONTRACTS.md).

    python benchmarks/bench_sweep_executors.py DATASETS --seeds 20 --configs "cuda:0;auto@1;auto@2;auto@4"

A configuration is ``DEVICE[@WORKERS]``: ``cuda:0`` (in-process), ``auto@2`` (2 worker processes over
the GPUs, or CPUs where there is none), ``cuda:0,cuda:1`` (one worker per listed GPU), ``cpu@4``.
``--check`` also runs a tiny simulated sweep on ``cpu`` and on every configuration's device and
says whether the records match across devices.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def records(out: Path) -> list[dict]:
    lines = (out / "runs.jsonl").read_text().splitlines()
    return sorted(({k: v for k, v in json.loads(l).items() if k != "elapsed_s"} for l in lines),
                  key=lambda r: r["run_id"])


def sweep(paths: list[str], out: Path, config: str, args: list[str], timeout: float) -> tuple[float, int, str]:
    device, _, workers = config.partition("@")
    cmd = [sys.executable, "-m", "magslam_warp.cli.main", "sweep", *paths, "--device", device, "--out", str(out),
           "--no-report", "--map", "shared", *args] + (["--workers", workers] if workers else [])
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    return wall, proc.returncode, (proc.stdout + proc.stderr)[-1500:]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("paths", nargs="+")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--configs", default="cuda:0;auto@1;auto@2;auto@4")
    p.add_argument("--extra", default="", help="more sweep arguments")
    p.add_argument("--budget-s", type=float, default=420, help="skip configurations once this much time is spent")
    p.add_argument("--check", action="store_true", help="tiny cross-device record check first")
    p.add_argument("--out", default=os.environ.get("OUT", "."))
    a = p.parse_args()
    base = Path(tempfile.mkdtemp(prefix="bench-exec-"))
    results: dict = {"seeds": a.seeds, "paths": a.paths, "extra": a.extra, "runs": [], "check": None}
    start = time.perf_counter()
    configs = [c for c in a.configs.split(";") if c]
    if a.check:
        from magslam_warp.io import save_recording
        from magslam_warp.sim import simulate

        rec = base / "short.txt"
        save_recording(simulate("hallway", 0, length=12.0, return_trip=False), rec)
        tiny = ["--seeds", "2", "--hijacks", "1", "--hijack-gap", "30", "--particles", "64", "--hijack-particles",
                "512", "--reloc-iterations", "10", "--hold-steps", "10", "--batch-runs", "2"]
        check = {}
        tiny_configs = list(dict.fromkeys(["cpu", *configs]))
        for i, config in enumerate(tiny_configs):
            wall, rc, tail = sweep([str(rec)], base / f"tiny-{i}", config, tiny, 300)
            check[config] = {"wall_s": round(wall, 2), "rc": rc}
            if rc != 0:
                check[config]["tail"] = tail
        ref = base / "tiny-0"
        for i, config in enumerate(tiny_configs):
            if check[config]["rc"] == 0 and check["cpu"]["rc"] == 0:
                mine = records(base / f"tiny-{i}")
                check[config]["equal_to_cpu"] = mine == records(ref)
                if not check[config]["equal_to_cpu"]:
                    first = next((x, y) for x, y in zip(mine, records(ref)) if x != y)
                    check[config]["first_difference"] = {k: (first[0][k], first[1][k]) for k in first[0]
                                                         if first[0][k] != first[1].get(k)}
        results["check"] = check
        print(json.dumps(check, indent=1), flush=True)
    args = ["--seeds", str(a.seeds), *a.extra.split()]
    for i, config in enumerate(configs):
        if time.perf_counter() - start > a.budget_s:
            results["runs"].append({"config": config, "skipped": "time budget"})
            continue
        out = base / f"run-{i}"
        wall, rc, tail = sweep(a.paths, out, config, args, max(60.0, a.budget_s - (time.perf_counter() - start)))
        row = {"config": config, "wall_s": round(wall, 2), "rc": rc}
        if rc == 0:
            recs = records(out)
            row["runs"] = len(recs)
            row["runs_per_s"] = round(len(recs) / wall, 2)
            first = next((r for r in results["runs"] if r.get("rc") == 0), None)
            if first is not None:
                row["records_equal_to_first"] = recs == records(base / f"run-{configs.index(first['config'])}")
        else:
            row["tail"] = tail
        results["runs"].append(row)
        print(json.dumps(row), flush=True)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "bench_sweep_executors.json").write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
