"""The `sweep` command: every recording x seed x hijack point x mode, into a results store."""

from __future__ import annotations

import dataclasses
import importlib
import json
import sys
import threading
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import (DEFAULT_MAP_DESIGN, MAP_HELP, PROPOSAL_HELP, SET_HELP, error_boundary,
                                     parse_config_overrides, progress_bar)
from magslam_warp.devices import parse_devices, resolve_device
from magslam_warp.engine.config import design_config
from magslam_warp.errors import MagslamError
from magslam_warp.evaluation.metrics import HOLD_STEPS, POSITION_THRESHOLD_M, YAW_THRESHOLD_DEG
from magslam_warp.modes import PAPER_MODES
from magslam_warp.sweep import SweepConfig, run_sweep
from magslam_warp.sweep.executors import make_executor
from magslam_warp.sweep.solvable import SolvableRule
from magslam_warp.sweep.viz import parse_selector, write_sweep_viz


class ProgressBar:
    """Runs done of total, tasks (engine batches) done of total, rate and ETA on stderr: a rich
    progress bar on a terminal, plain lines otherwise."""

    def __init__(self, stream=None, min_interval_s: float = 0.2):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s
        self.start: tuple[float, int] | None = None
        self.last_draw = 0.0
        self._bar, self._task = None, None

    def __call__(self, done: int, total: int, tasks: tuple[int, int] | None = None) -> None:
        now = time.monotonic()
        if self.tty:
            fields = {"tasks": f"{tasks[0]}/{tasks[1]} tasks" if tasks else ""}
            if self._bar is None:
                self._bar = progress_bar(self.stream, "runs", "{task.fields[tasks]}")
                self._bar.start()
                self._task = self._bar.add_task("sweep", total=total, **fields)
            self._bar.update(self._task, completed=done, total=total, **fields)
            if done >= total:
                self.close()
            elif now - self.last_draw >= self.min_interval_s:
                self._bar.refresh()
                self.last_draw = now
            return
        if self.start is None:
            self.start = (now, done)
        t0, d0 = self.start
        rate = (done - d0) / (now - t0) if now > t0 and done > d0 else None
        eta = (total - done) / rate if rate else None
        text = (f"{done}/{total} runs"
                + (f"  {tasks[0]}/{tasks[1]} tasks" if tasks else "")
                + (f"  {rate:.2f} runs/s" if rate else "")
                + (f"  ETA {_duration(eta)}" if eta is not None and done < total else ""))
        self.stream.write(f"sweep: {text}\n")
        self.stream.flush()
        self.last_draw = now

    def close(self) -> None:
        """End the bar (its last state stays on the terminal)."""
        if self._bar is not None:
            self._bar.refresh()
            self._bar.stop()
            self._bar = None


REPORT_MODULES = ("magslam_warp.report.writers", "matplotlib.backends.backend_agg", "matplotlib.backends.backend_pdf")
"""What the report imports before it draws (Matplotlib and its PNG and PDF writers: ~0.5 s of CPU)."""


class ReportPrefetch:
    """Imports :data:`REPORT_MODULES` in a thread once the first batch is written, so that a sweep
    whose batches run on a device (the host mostly waits for it then) does not import them after
    the last batch, on its critical path. Called like the progress callback; a no-op unless
    ``enabled``. Started only after a batch, never during planning: the planner forks processes
    only while no other thread runs. Imports change nothing the sweep or the report writes.

    Args:
        enabled: Prefetch at all (a report will be written and batches overlap with the host).
    """

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.thread: threading.Thread | None = None

    def __call__(self, done: int, total: int, tasks: tuple[int, int] | None = None) -> None:
        if self.enabled and self.thread is None and tasks is not None and tasks[0] >= 1:
            self.thread = threading.Thread(target=self._imports, name="magslam-report-imports", daemon=True)
            self.thread.start()

    @staticmethod
    def _imports() -> None:
        for name in REPORT_MODULES:
            try:
                importlib.import_module(name)
            except Exception:            # the report imports it again, and raises there
                return

    def join(self) -> None:
        """Wait for the imports (before the report, or before the process forks)."""
        if self.thread is not None:
            self.thread.join()


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def _hijacks(text: str) -> str | int:
    text = text.strip().lower()
    if text in ("auto", "marked"):
        return text
    try:
        return int(text)
    except ValueError:
        raise MagslamError(f"sweep: --hijacks must be auto, marked or a number, got {text!r}") from None


def _steps(text: str | None) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        return tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise MagslamError(f"sweep: --hijack-at must be comma-separated step numbers, got {text!r}") from None


def summary_table(result) -> str:
    """Per recording and mode: runs, loop-closure rate, median iterations to relocalize."""
    rows = [("recording", "mode", "runs", "loop closed", "median iters")]
    for row in result.summary():
        rate = (f"{row.closed}/{row.evaluated} ({100 * row.closure_rate:.0f}%)"
                if row.closure_rate is not None else "n/a")
        med = f"{row.median_iterations:g}" if row.median_iterations is not None else "-"
        rows.append((row.recording, row.mode, str(row.runs), rate, med))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


@error_boundary
def sweep(
    paths: Annotated[list[Path], typer.Argument(help="Recording files, or folders searched for "
                                                     ".txt .mslog .mcap .log .clf files.")],
    seeds: Annotated[int, typer.Option(help="Seeds per recording, hijack point and mode (0..N-1).")] = 10,
    hijacks: Annotated[str, typer.Option(help="'marked' (the recordings' own hijacks), K (inject K hijacks "
                                              "spread along each recording) or 'auto' (marked where a "
                                              "recording has hijacks, else 3 injected).")] = "auto",
    hijack_gap: Annotated[int, typer.Option(help="Steps dropped after each injected hijack.")] = 100,
    hijack_at: Annotated[Optional[str], typer.Option(help="Inject hijacks where the robot reappears at these "
                                                          "steps (comma-separated), instead of choosing them.")] = None,
    hijack_rule: Annotated[str, typer.Option(help="How injected points are chosen: solvable (the robot reappears "
                                                  "on ground mapped before the hijack) or even (evenly spaced).")]
    = "solvable",
    hijack_min_mapped: Annotated[float, typer.Option(help="Solvable rule: least fraction of the reappearance "
                                                          "scan's end points (and the window's) on cells mapped "
                                                          "before the hijack.")] = 0.8,
    hijack_window: Annotated[Optional[int], typer.Option(help="Solvable rule: scans after the reappearance that "
                                                              "must be mapped too (default: the filter's "
                                                              "reloc_min_iterations, or 60 where that is "
                                                              "0).")] = None,
    hijack_min_mag_coverage: Annotated[float, typer.Option(help="Solvable rule: least fraction of the window's "
                                                                "positions with a magnetic map value (0: not "
                                                                "required).")] = 0.0,
    modes: Annotated[str, typer.Option(help="Comma-separated filter modes: laser, laser+mag, mag.")] = ",".join(PAPER_MODES),
    map_design: Annotated[str, typer.Option("--map", help=MAP_HELP)] = DEFAULT_MAP_DESIGN,
    proposal: Annotated[Optional[str], typer.Option(help=PROPOSAL_HELP)] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help=SET_HELP)] = None,
    particles: Annotated[Optional[int], typer.Option(help="Particles per run while mapping "
                                                          "(default: the engine's).")] = None,
    hijack_particles: Annotated[Optional[int], typer.Option(help="Particles after a hijack (default: the engine's).")] = None,
    reloc_iterations: Annotated[Optional[int], typer.Option(help="Iterations without map updates after a "
                                                                 "hijack (default: the engine's).")] = None,
    position_threshold: Annotated[float, typer.Option(help="D: relocalized when the position error is <= D m ...")] = POSITION_THRESHOLD_M,
    yaw_threshold: Annotated[float, typer.Option(help="A: ... and the yaw error <= A degrees ...")] = YAW_THRESHOLD_DEG,
    hold_steps: Annotated[int, typer.Option(help="H: ... for H consecutive steps.")] = HOLD_STEPS,
    device: Annotated[str, typer.Option(help="Engine device: auto (every GPU, else the CPU), cpu, cuda:0, "
                                              "or a list cuda:0,cuda:1 (one worker process each).")] = "auto",
    executor: Annotated[str, typer.Option(help="Where the tasks run: local (this machine) or ray (a Ray "
                                                "cluster, see docs/CLUSTER.md).")] = "local",
    address: Annotated[Optional[str], typer.Option(help="Ray cluster address for --executor ray (default: "
                                                         "RAY_ADDRESS, a cluster on this machine, or a new "
                                                         "local one).")] = None,
    workers: Annotated[Optional[int], typer.Option(help="Worker processes for --executor local: N single-threaded "
                                                        "CPU workers, or N spread over the GPUs (default: one per "
                                                        "GPU where there are several, else this process).")] = None,
    batch_runs: Annotated[Optional[int], typer.Option(help="Most engine runs per batch (default: as many as the "
                                                           "device and host memory hold).")] = None,
    overlap: Annotated[str, typer.Option(help="In-process sweeps: evaluate and write each batch while the next one "
                                               "runs: auto (on a GPU), on, off. The records are the same.")] = "auto",
    out: Annotated[Path, typer.Option(help="Results folder.")] = Path("sweep-out"),
    resume: Annotated[bool, typer.Option("--resume", help="Continue the sweep in --out, skipping finished runs.")] = False,
    no_report: Annotated[bool, typer.Option("--no-report", help="Do not write the report at the end.")] = False,
    viz_runs: Annotated[Optional[str], typer.Option(help="Also write a Foxglove MCAP (OUT/viz/) of these runs: "
                                                         "comma-separated run ids, glob patterns or first:N.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as one JSON object on stdout instead "
                                                         "of the table (progress stays on stderr).")] = False,
) -> None:
    """Run every recording x seed x hijack point x mode, evaluate each run and store the results."""
    changes = {"particle_count": particles, "hijack_particle_count": hijack_particles,
               "reloc_iterations": reloc_iterations}
    changes = {**parse_config_overrides(set_ or []), **{k: v for k, v in changes.items() if v is not None}}
    flt = design_config(map_design, proposal).replace(**changes)
    from magslam_warp.sweep.plan import MAX_SEEDS

    if not 1 <= seeds <= MAX_SEEDS:           # before range(seeds) is materialised
        raise MagslamError(f"sweep: --seeds must be between 1 and {MAX_SEEDS}, got {seeds}")
    rule = SolvableRule(min_mapped_fraction=hijack_min_mapped, window=hijack_window,
                        min_mag_coverage=hijack_min_mag_coverage)
    config = SweepConfig(seeds=tuple(range(seeds)), hijacks=_hijacks(hijacks), hijack_gap=hijack_gap,
                         hijack_rule=hijack_rule, hijack_at=_steps(hijack_at), solvable=rule,
                         modes=tuple(m.strip() for m in modes.split(",") if m.strip()), filter=flt,
                         position_threshold_m=position_threshold, yaw_threshold_deg=yaw_threshold,
                         hold_steps=hold_steps, device=device, out_dir=out, batch_runs=batch_runs)
    if viz_runs is not None:
        parse_selector(viz_runs)          # a typo fails now, not after the sweep
    runner = make_executor(executor, device=device, workers=workers, address=address, overlap=overlap)
    if executor == "local":               # a device this machine lacks fails now, before the store is made
        for name in parse_devices(device):
            if name != "auto":
                resolve_device(name)
    bar = ProgressBar()
    overlaps = getattr(runner, "overlaps", None)
    prefetch = ReportPrefetch(not no_report and overlaps is not None and overlaps(config))

    def progress(done: int, total: int, tasks: tuple[int, int] | None = None) -> None:
        bar(done, total, tasks=tasks)
        prefetch(done, total, tasks=tasks)

    try:
        result = run_sweep(config, paths, resume=resume, progress=progress, executor=runner)
    finally:
        bar.close()
        prefetch.join()
    say = (lambda text: None) if as_json else typer.echo
    for plan in result.plans:
        if plan.note:
            typer.echo(f"sweep: {plan.source.path}: {plan.note}", err=True)
    say(f"{result.new_runs} runs done, {result.skipped_runs} already in {result.out_dir}")
    say(summary_table(result))
    files = []
    if viz_runs is not None:
        files = write_sweep_viz(result, config, viz_runs,
                                progress=lambda d, t: typer.echo(f"viz: {d}/{t} files", err=True))
        say(f"viz: {len(files)} Foxglove file(s) in {result.out_dir / 'viz'}")
    report = None
    if not no_report:
        from magslam_warp.report import write_report   # deferred: Matplotlib only once the sweep is done

        written = write_report(result.out_dir, recordings=result.recordings or None)
        report = getattr(written, "out_dir", written)
        say(f"report: {report}")
    if as_json:
        typer.echo(json.dumps(summary_json(result, files, report), indent=2))


def summary_json(result, viz_files, report) -> dict:
    """The sweep's outcome as JSON: the store, run counts, the table's rows, files written."""
    rows = [{**dataclasses.asdict(row), "closure_rate": row.closure_rate} for row in result.summary()]
    return {"out_dir": str(Path(result.out_dir).resolve()), "new_runs": result.new_runs,
            "skipped_runs": result.skipped_runs, "summary": rows,
            "viz": [str(Path(p).resolve()) for p in viz_files],
            "report": None if report is None else str(Path(report).resolve())}


def register(app: typer.Typer) -> None:
    """Add the `sweep` command to the app."""
    app.command("sweep")(sweep)
