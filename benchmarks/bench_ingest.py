"""Ingest speed: scans/s for reading each format (CPU, one process), and the MCAP reader's peak memory.

    python benchmarks/bench_ingest.py                       # datasets/, 5 repeats, a 100,000-scan MCAP
    python benchmarks/bench_ingest.py --big 0 --repeats 3   # shipped files only

Rows: every recording in the datasets folder as shipped (text log, MCAP), the same recordings
converted to the other formats (in a temporary folder), and a large 181-beam MCAP made by
repeating ``hallway.mcap`` (``--big`` scans) for the streaming target of issue 2 (>= 20,000
scans/s; peak memory <= about twice the decoded arrays). Each time is the best of ``--repeats``
reads after one warm-up read (imports, page cache), in wall time and in CPU time of this process
(the fairer number on a shared machine). Peak memory is what ``tracemalloc`` sees
(Python and NumPy allocations) during one read, beside the bytes of the arrays the Recording holds.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

from magslam_warp.io import load_recording, save_recording
from magslam_warp.recording import Recording

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import cpu_model, format_table  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATASETS = ROOT / "datasets"
EXTENSIONS = {"text": ".txt", "mcap": ".mcap", "carmen": ".clf"}


@dataclasses.dataclass
class Row:
    name: str
    format: str
    scans: int
    beams: int
    size_mb: float
    seconds: float
    cpu_seconds: float
    peak_mb: float | None = None
    arrays_mb: float | None = None

    @property
    def scans_per_s(self) -> float:
        return self.scans / self.seconds

    @property
    def scans_per_cpu_s(self) -> float:
        return self.scans / self.cpu_seconds


def arrays_bytes(rec: Recording) -> int:
    """Bytes of the arrays a Recording holds."""
    arrays = [rec.time, rec.ranges, rec.beam_angles, rec.control, rec.compass, rec.mag, rec.hijack]
    return sum(a.nbytes for a in arrays) + (rec.pose.nbytes if rec.pose is not None else 0)


def time_read(path: Path, fmt: str, repeats: int) -> tuple[Recording, float, float]:
    """Best-of-``repeats`` wall and CPU (process) time [s] of ``load_recording`` after one warm-up read.

    The CPU time is the fairer number on a shared machine: the reader is single-threaded.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(path, format=fmt)
        best = best_cpu = float("inf")
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            rec = load_recording(path, format=fmt)
            best = min(best, time.perf_counter() - start)
            best_cpu = min(best_cpu, time.process_time() - start_cpu)
    return rec, best, best_cpu


def peak_read(path: Path, fmt: str) -> float:
    """Peak traced allocation [MB] during one read."""
    tracemalloc.start()
    try:
        load_recording(path, format=fmt)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 1e6


def repeated(rec: Recording, steps: int) -> Recording:
    """``rec`` repeated to ``steps`` scans with time running on (a long recording for streaming)."""
    idx = np.arange(steps) % rec.step_count
    laps = np.arange(steps) // rec.step_count
    span = float(rec.time[-1] - rec.time[0]) + 0.08
    return dataclasses.replace(
        rec, time=rec.time[idx] + laps * span, ranges=rec.ranges[idx], control=rec.control[idx],
        compass=rec.compass[idx], mag=rec.mag[idx], hijack=rec.hijack[idx],
        pose=None if rec.pose is None else rec.pose[idx], metadata=dict(rec.metadata))


def run_ingest(datasets: Path = DEFAULT_DATASETS, *, repeats: int = 5, big: int = 100_000,
               work_dir: Path | None = None) -> list[Row]:
    """Time reading every recording of ``datasets`` in all three formats, plus a ``big``-scan MCAP."""
    files = sorted(p for p in Path(datasets).iterdir() if p.suffix in (".txt", ".mcap", ".clf", ".log"))
    if not files:
        raise SystemExit(f"{datasets}: no recordings (.txt, .mcap, .clf, .log)")
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(dir=work_dir) as tmp:
        seen = set()
        for path in files:
            fmt = {".txt": "text", ".mcap": "mcap", ".clf": "carmen", ".log": "carmen"}[path.suffix]
            rec, seconds, cpu = time_read(path, fmt, repeats)
            rows.append(Row(path.name, fmt, rec.step_count, rec.beam_count, path.stat().st_size / 1e6, seconds, cpu))
            if path.stem in seen:
                continue
            seen.add(path.stem)
            for other, ext in EXTENSIONS.items():
                if other == fmt or (Path(datasets) / f"{path.stem}{ext}").exists():
                    continue
                copy = Path(tmp) / f"{path.stem}{ext}"
                save_recording(rec, copy)
                back, seconds, cpu = time_read(copy, other, repeats)
                rows.append(Row(f"{copy.name} (converted)", other, back.step_count, back.beam_count,
                                copy.stat().st_size / 1e6, seconds, cpu))
        if big > 0:
            source = Path(datasets) / "hallway.mcap"
            if not source.exists():
                source = next(p for p in files if p.suffix == ".mcap")
            long_rec = repeated(load_recording(source), big)
            path = Path(tmp) / f"long-{big}.mcap"
            save_recording(long_rec, path)
            rec, seconds, cpu = time_read(path, "mcap", max(1, min(repeats, 3)))
            rows.append(Row(f"{path.name} ({source.name} repeated)", "mcap", rec.step_count, rec.beam_count,
                            path.stat().st_size / 1e6, seconds, cpu, peak_read(path, "mcap"),
                            arrays_bytes(rec) / 1e6))
    return rows


def table(rows: list[Row]) -> str:
    header = ["file", "format", "scans", "beams", "MB", "read s (wall)", "scans/s (wall)", "scans/s (CPU)",
              "peak MB / arrays MB"]
    body = [[r.name, r.format, str(r.scans), str(r.beams), f"{r.size_mb:.1f}", f"{r.seconds:.3f}",
             f"{r.scans_per_s:,.0f}", f"{r.scans_per_cpu_s:,.0f}",
             "" if r.peak_mb is None else f"{r.peak_mb:.0f} / {r.arrays_mb:.0f} = {r.peak_mb / r.arrays_mb:.2f}"]
            for r in rows]
    return format_table(header, body)


def machine() -> str:
    return f"CPU {cpu_model()} ({os.cpu_count()} cores), Python {platform.python_version()}, one process"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--datasets", type=Path, default=DEFAULT_DATASETS, help="folder of recordings")
    parser.add_argument("--repeats", type=int, default=5, help="timed reads per file (best is kept)")
    parser.add_argument("--big", type=int, default=100_000, help="scans of the long MCAP (0: skip)")
    args = parser.parse_args(argv)
    rows = run_ingest(args.datasets, repeats=args.repeats, big=args.big)
    print(machine())
    print(table(rows))
    mcap = [r for r in rows if r.format == "mcap" and r.beams == 181]
    if mcap:
        print(f"\n181-beam MCAP: {min(r.scans_per_s for r in mcap):,.0f} to {max(r.scans_per_s for r in mcap):,.0f} "
              f"scans/s wall, {min(r.scans_per_cpu_s for r in mcap):,.0f} to "
              f"{max(r.scans_per_cpu_s for r in mcap):,.0f} per CPU second (issue 2 target: >= 20,000)")


if __name__ == "__main__":
    sys.exit(main())
