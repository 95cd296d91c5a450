"""Sweep benchmark: end-to-end wall time of the README main job and of the 100-seed sweep.

Each job runs the real command line in a fresh Python process (``python -m
magslam_warp.cli.main sweep ...``), so the time includes start-up, kernel loading, reading the
recordings, every engine batch, evaluation and the report. The jobs:

* ``main``: ``sweep DATASETS --seeds MAIN_SEEDS`` (the README main job, 2 seeds);
* ``sweep``: ``sweep DATASETS --seeds SEEDS`` (100 by default: the issue's 60 s target on one GPU).

``--device`` and any ``--extra`` arguments (e.g. ``--executor local``) are passed to both. The
records (one per run and hijack point) are counted in the results store's ``runs.jsonl``.

Run as ``python benchmarks/bench_sweep.py [DATASETS] [options]`` or ``magslam-warp bench sweep``.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

from magslam_warp.errors import MagslamError  # noqa: E402

DEFAULT_DATASETS = Path(__file__).resolve().parents[1] / "datasets"
JOBS = ("main", "sweep")


@dataclass
class SweepRow:
    job: str
    command: str
    seconds: float
    runs: int
    exit_code: int | str      # "timeout" when stopped at the time limit
    report: bool
    tail: str = ""

    @property
    def runs_per_s(self) -> float:
        return self.runs / self.seconds if self.seconds > 0 else float("nan")


@dataclass
class SweepResult:
    device: str
    rows: list[SweepRow] = field(default_factory=list)

    def table(self) -> str:
        header = ["job", "command", "wall [s]", "records", "records/s", "report", "exit"]
        rows = [[r.job, f"`{r.command}`", f"{r.seconds:.1f}", r.runs, f"{r.runs_per_s:.2f}",
                 "yes" if r.report else "no", r.exit_code] for r in self.rows]
        return format_table(header, rows)


def run_sweep_bench(datasets: str | Path = DEFAULT_DATASETS, *, device: str = "auto", jobs=JOBS, main_seeds: int = 2,
                    seeds: int = 100, extra: str = "", out_dir: str | Path | None = None,
                    timeout: float | None = None) -> SweepResult:
    """Run the jobs one after the other and time each (see the module docstring)."""
    from magslam_warp.engine import resolve_device

    bad = [j for j in jobs if j not in JOBS]
    if bad or not jobs:
        raise MagslamError(f"unknown sweep job(s) {', '.join(bad) or '(none)'}; choose from {', '.join(JOBS)}")
    if not Path(datasets).exists():
        raise MagslamError(f"{datasets}: no such file or folder")
    dev = resolve_device(device)
    base = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="magslam-bench-sweep-"))
    result = SweepResult(dev)
    for job in jobs:
        n = main_seeds if job == "main" else seeds
        out = base / f"{job}-{n}"
        args = ["sweep", str(datasets), "--seeds", str(n), "--device", dev, "--out", str(out), *shlex.split(extra)]
        cmd = [sys.executable, "-m", "magslam_warp.cli.main", *args]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            code, output = proc.returncode, proc.stdout + proc.stderr
        except subprocess.TimeoutExpired as exc:   # record how far it got
            code = "timeout"
            output = "".join(x.decode() if isinstance(x, bytes) else (x or "") for x in (exc.stdout, exc.stderr))
        seconds = time.perf_counter() - t0
        runs_file = out / "runs.jsonl"
        runs = sum(1 for line in runs_file.read_text().splitlines() if line.strip()) if runs_file.exists() else 0
        report = (out / "report").is_dir() and any((out / "report").iterdir())
        tail = "\n".join(output.strip().splitlines()[-3:])
        shown = " ".join(["magslam-warp", "sweep", str(datasets), "--seeds", str(n), "--device", dev, *shlex.split(extra)])
        result.rows.append(SweepRow(job, shown, seconds, runs, code, report, tail))
    return result


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Wall time of the README main job and the 100-seed sweep.")
    p.add_argument("datasets", nargs="?", default=str(DEFAULT_DATASETS))
    p.add_argument("--device", default="auto")
    p.add_argument("--jobs", default=",".join(JOBS))
    p.add_argument("--main-seeds", type=int, default=2)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--extra", default="", help="more sweep arguments, e.g. '--executor local'")
    p.add_argument("--out-dir", default=None)
    p.add_argument("--timeout", type=float, default=None, help="stop a job after this many seconds")
    p.add_argument("--append", default=None)
    return p


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        res = run_sweep_bench(args.datasets, device=args.device, jobs=tuple(j for j in args.jobs.split(",") if j),
                              main_seeds=args.main_seeds, seeds=args.seeds, extra=args.extra, out_dir=args.out_dir,
                              timeout=args.timeout)
    except MagslamError as exc:
        print(f"bench_sweep: error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(res.table())
    for r in res.rows:
        if r.exit_code:
            print(f"{r.job} exited with {r.exit_code}: {r.tail}", file=sys.stderr)
    if args.append:
        append_markdown(args.append, "Sweep wall time", res.device, res.table())


if __name__ == "__main__":
    main()
