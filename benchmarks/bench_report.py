"""Report profile: the time of ``write_report`` on a store of many records, and where it goes.

A CPU sweep of 100 seeds takes hours, so the store is made from a small one: every record of
``SOURCE`` (a finished sweep, e.g. ``sweep datasets/ --seeds 4``) is copied to seeds
``0..N-1`` (seed ``s`` takes the record of seed ``s mod k`` of the ``k`` seeds there), each copy
with its own run id and its own copy of the curve file; ``config.json``, ``figdata/`` and the
recordings stay the same. The report then reads as many records and curve files as a real
``N``-seed sweep of the same recordings writes (its numbers are of course not a real sweep's).

Each repetition writes the report in a fresh Python process (imports included, as in
``magslam-warp report``); ``--profile FILE`` writes a cProfile of one more run.

``--figure-parts W`` also times the figure processes one at a time: ``make_figures`` as with
``W`` workers (``W`` > 6 splits the dearest figures into a PNG and a PDF process), each process
forked and waited for alone, its CPU seconds reported. On a host with at least as many free
cores as processes, the figures take about the dearest process's time (the critical path); a
2-core machine cannot show that wall time itself.

Run as ``python benchmarks/bench_report.py SOURCE --seeds 100 --store /tmp/report-100 --repeat 3``.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402


def replicate_store(source: Path, target: Path, seeds: int) -> int:
    """Write ``target``: the store ``source`` with its records copied to seeds 0..seeds-1.

    Returns:
        The number of records written.
    """
    records = [json.loads(line) for line in (source / "runs.jsonl").read_text().splitlines() if line.strip()]
    have = sorted({int(r["seed"]) for r in records})
    if target.exists():
        shutil.rmtree(target)
    (target / "curves").mkdir(parents=True)
    config = json.loads((source / "config.json").read_text())
    config["seeds"] = list(range(seeds))
    if isinstance(config.get("sweep"), dict):
        config["sweep"]["seeds"] = list(range(seeds))
    (target / "config.json").write_text(json.dumps(config, indent=2))
    if (source / "figdata").is_dir():
        shutil.copytree(source / "figdata", target / "figdata")
    by_seed: dict[int, list[dict]] = {}
    for r in records:
        by_seed.setdefault(int(r["seed"]), []).append(r)
    lines = []
    for s in range(seeds):
        for r in by_seed[have[s % len(have)]]:
            rec = dict(r)
            old = f":s{r['seed']}:"
            rec["run_id"] = r["run_id"].replace(old, f":s{s}:")
            rec["seed"] = s
            curve = f"curves/{rec['run_id'].replace(':', '_')}.npz"
            if r.get("curve"):
                shutil.copyfile(source / r["curve"], target / curve)
                rec["curve"] = curve
            lines.append(json.dumps(rec))
    (target / "runs.jsonl").write_text("\n".join(lines) + "\n")
    return len(lines)


def time_report(store: Path, cwd: Path) -> dict:
    """Write the report of ``store`` in a fresh process: wall and CPU seconds (children's)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "magslam_warp.cli.main", "report", str(store)], check=True,
                   cwd=cwd, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"wall_s": wall, "user_s": after.ru_utime - before.ru_utime, "sys_s": after.ru_stime - before.ru_stime}


def time_figure_parts(store_dir: Path, workers: int) -> list[tuple[str, float, float]]:
    """(job and formats, CPU seconds, wall seconds) of each figure process, forked one at a time."""
    import functools
    import os

    from magslam_warp.report import figures
    from magslam_warp.report.load import load_store, load_store_recordings, same_data
    from magslam_warp.report.tables import summarize

    store = load_store(store_dir)
    recordings, _ = load_store_recordings(store)
    summary = summarize(store, same_as=same_data(recordings))
    rows = []

    def one_at_a_time(jobs, _workers, order):
        out = [None] * len(jobs)
        for i in order:
            job = jobs[i]
            name = f"{job.func.__name__} {'+'.join(job.args[0])}" if isinstance(job, functools.partial) else str(i)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            pid = os.fork()
            if pid == 0:
                try:
                    job()
                finally:
                    os._exit(0)
            os.waitpid(pid, 0)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            rows.append((name, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, wall))
            out[i] = ([], [])
        return out

    figures._run_jobs = one_at_a_time
    figures.make_figures(store, summary, store_dir / "report-parts" / "figures", recordings=recordings,
                         workers=workers)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("source", type=Path, help="a finished sweep's results store")
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--store", type=Path, default=Path("/tmp/report-bench"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", type=Path, help="also write a cProfile of one report to this file")
    ap.add_argument("--append", type=Path, help="append the table to this Markdown file")
    ap.add_argument("--figure-parts", type=int, metavar="W",
                    help="also time each figure process alone, as make_figures with W workers makes them")
    args = ap.parse_args(argv)
    # the recordings' paths in config.json are relative to where the sweep ran: run from there
    cwd = Path.cwd()
    n = replicate_store(args.source, args.store, args.seeds)
    rows = []
    for i in range(args.repeat):
        t = time_report(args.store, cwd)
        rows.append([str(i + 1), str(n), f"{t['wall_s']:.2f}", f"{t['user_s']:.2f}", f"{t['sys_s']:.2f}"])
        print(f"report {i + 1}: {n} records, {t['wall_s']:.2f} s wall, {t['user_s']:.2f} s user, "
              f"{t['sys_s']:.2f} s sys", flush=True)
    if args.profile:
        subprocess.run([sys.executable, "-m", "cProfile", "-o", str(args.profile), "-m", "magslam_warp.cli.main",
                        "report", str(args.store)], check=True, cwd=cwd, stdout=subprocess.DEVNULL)
    table = format_table(["run", "records", "wall [s]", "user [s]", "sys [s]"], rows)
    print(table)
    if args.figure_parts:
        parts = time_figure_parts(args.store, args.figure_parts)
        print(format_table(["figure process", "CPU [s]", "wall [s]"],
                           [[n, f"{c:.2f}", f"{w:.2f}"] for n, c, w in parts]))
        print(f"dearest process: {max(c for _, c, _ in parts):.2f} s CPU; all: {sum(c for _, c, _ in parts):.2f} s")
    if args.append:
        append_markdown(args.append, f"bench_report.py {args.source} --seeds {args.seeds}", "cpu", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
