"""Filter-step benchmark: steps/s and particle-beam evaluations/s of the full engine step.

For each (runs x particles) the engine (magslam_warp.engine.Engine, the same object run_batch uses)
is built on a recording (default ``datasets/hallway-elevator.txt``) with ``particle_count =
hijack_particle_count = particles`` and every run in ``laser+mag`` mode on the same stretch of
pre-hijack steps (each run its own seed), so every entry runs the whole step: motion, ray cast +
beam score, magnetic lookup, weights, estimate, resampling, occupancy and magnetic map update.
``warmup`` entries are stepped first (kernel loading, CUDA graph capture, a map to cast against),
then ``entries`` entries are timed end to end (device synchronised before and after). With
``profile`` a second engine steps the same entries uncaptured with a device synchronisation around
every stage (Engine.step(timings)), which gives each kernel's share of the time (the
synchronisations make that mode slower than the timed one). On CUDA, ``graph_compare`` also times
the smallest batches with CUDA graphs off, to show what the captured step saves.

Particle-beam evaluations per entry = runs x particles x ceil(beams / beam_stride): each is one
ray cast through the run's own map plus its beam score.

Run as ``python benchmarks/bench_step.py [options]`` or ``magslam-warp bench step``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

from magslam_warp.errors import MagslamError  # noqa: E402

DEFAULT_RECORDING = Path(__file__).resolve().parents[1] / "datasets" / "hallway-elevator.txt"
CPU_SIZES = ((1, 100), (4, 100), (16, 100), (1, 1000), (16, 300))
CUDA_SIZES = ((1, 100), (10, 100), (100, 100), (1000, 100), (4000, 100), (1, 1000), (10, 1000), (100, 1000),
              (1000, 1000), (4000, 1000), (100, 3000), (1000, 3000))
STAGES = ("begin", "hijack", "motion", "laser", "mag", "weights", "estimate", "resample", "mapping", "mag_map",
          "record")


@dataclass
class StepRow:
    runs: int
    particles: int
    graph: bool
    seconds_per_step: float
    beams_scored: int
    bytes_per_run: int
    shares: dict[str, float] = field(default_factory=dict)

    @property
    def steps_per_s(self) -> float:
        return 1.0 / self.seconds_per_step

    @property
    def run_steps_per_s(self) -> float:
        return self.runs / self.seconds_per_step

    @property
    def beam_evals_per_s(self) -> float:
        return self.runs * self.particles * self.beams_scored / self.seconds_per_step


@dataclass
class StepResult:
    recording: str
    device: str
    entries: int
    start: int
    rows: list[StepRow] = field(default_factory=list)

    def table(self) -> str:
        header = ["runs", "particles", "graph", "ms/step", "steps/s", "run-steps/s", "beam evals/s", "MB/run",
                  "shares (profiled)"]
        rows = []
        for r in self.rows:
            top = sorted(r.shares.items(), key=lambda kv: -kv[1])
            shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in top if v >= 0.02) if top else "-"
            rows.append([r.runs, r.particles, "on" if r.graph else "off", f"{1e3 * r.seconds_per_step:.3f}",
                         f"{r.steps_per_s:.1f}", f"{r.run_steps_per_s:.3g}", f"{r.beam_evals_per_s:.3e}",
                         f"{r.bytes_per_run / 1e6:.2f}", shares])
        return format_table(header, rows)

    def summary(self) -> str:
        return (f"recording {self.recording}: entries {self.start}..{self.start + self.entries - 1} timed, mode "
                f"laser+mag, particle_count = hijack_particle_count; beam evals = runs x particles x scored beams")


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """``"1x100,100x1000"`` -> [(1, 100), (100, 1000)]."""
    sizes = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            runs, particles = (int(v) for v in part.lower().split("x"))
        except ValueError:
            raise MagslamError(f"size {part!r}: expected RUNSxPARTICLES, e.g. 100x1000") from None
        if runs < 1 or particles < 1:
            raise MagslamError(f"size {part!r}: runs and particles must be >= 1")
        sizes.append((runs, particles))
    if not sizes:
        raise MagslamError("no sizes given")
    return sizes


def _engine(recording, runs: int, particles: int, start: int, length: int, device: str, graph: bool, **config):
    from magslam_warp.engine import Engine, FilterConfig, RunSpec

    cfg = FilterConfig(particle_count=particles, hijack_particle_count=particles, graph=graph, **config)
    schedule = np.arange(start, start + length)
    specs = [RunSpec(seed=i, mode="laser+mag", schedule=schedule, hijack=np.zeros(length, bool)) for i in range(runs)]
    return Engine(recording, cfg, specs, device=device, snapshot_iterations=())


def run_step(recording: str | Path = DEFAULT_RECORDING, *, device: str = "auto", sizes=None, entries: int = 30,
             warmup: int = 10, start: int = 200, profile: bool = True, graph_compare: bool = True,
             profile_entries: int | None = None) -> StepResult:
    """Time the full step for every (runs, particles) in ``sizes`` (see the module docstring)."""
    import warp as wp

    from magslam_warp.engine import resolve_device
    from magslam_warp.io import load_recording

    dev = resolve_device(device)
    cuda = wp.get_device(dev).is_cuda
    sizes = list(sizes) if sizes is not None else list(CUDA_SIZES if cuda else CPU_SIZES)
    if entries < 1 or warmup < 0:
        raise MagslamError("entries must be >= 1 and warmup >= 0")
    rec = load_recording(recording)
    hijacks = np.flatnonzero(rec.hijack[1:]) + 1
    last = int(hijacks[0]) if hijacks.size else rec.step_count
    if start < 0 or start + warmup + entries > last:
        raise MagslamError(f"{recording}: steps {start}..{start + warmup + entries - 1} do not fit before step {last} "
                           f"(the first hijack or the end)")
    length = warmup + entries
    result = StepResult(str(recording), dev, entries, start + warmup)
    graph_modes = [True] if not cuda else [True, False]
    for runs, particles in sizes:
        modes = graph_modes if (graph_compare and runs * particles <= 100_000) else [True]
        for graph in modes:
            eng = _engine(rec, runs, particles, start, length, dev, graph)
            beams = len(range(0, rec.beam_angles.size, eng.config.beam_stride))
            for _ in range(warmup):
                eng.step()
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            for _ in range(entries):
                eng.step()
            wp.synchronize_device(dev)
            seconds = (time.perf_counter() - t0) / entries
            row = StepRow(runs, particles, graph and cuda, seconds, beams, eng.bytes_per_run())
            del eng
            if profile and graph:
                n = profile_entries if profile_entries is not None else max(3, entries // 3)
                eng = _engine(rec, runs, particles, start, warmup + n, dev, graph=False)
                for _ in range(warmup):
                    eng.step()
                timings: dict[str, float] = {}
                for _ in range(n):
                    eng.step(timings)
                total = sum(timings.values())
                row.shares = {k: v / total for k, v in timings.items()} if total > 0 else {}
                del eng
            result.rows.append(row)
    return result


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Full filter step: steps/s and particle-beam evaluations/s.")
    p.add_argument("recording", nargs="?", default=str(DEFAULT_RECORDING))
    p.add_argument("--device", default="auto")
    p.add_argument("--sizes", default=None, help="RUNSxPARTICLES,... (default depends on the device)")
    p.add_argument("--entries", type=int, default=30)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--start", type=int, default=200)
    p.add_argument("--no-profile", action="store_true")
    p.add_argument("--no-graph-compare", action="store_true")
    p.add_argument("--append", default=None)
    return p


def main(argv: list[str] | None = None) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING   # Warp 1.19 dropped config.quiet
    args = build_parser().parse_args(argv)
    try:
        res = run_step(args.recording, device=args.device,
                       sizes=parse_sizes(args.sizes) if args.sizes else None, entries=args.entries,
                       warmup=args.warmup, start=args.start, profile=not args.no_profile,
                       graph_compare=not args.no_graph_compare)
    except MagslamError as exc:
        print(f"bench_step: error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(res.summary())
    print(res.table())
    if args.append:
        append_markdown(args.append, "Filter step", res.device, res.table(), res.summary())


if __name__ == "__main__":
    main()
