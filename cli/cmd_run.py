"""The `run` command: the filter on one recording, with maps, trajectories, figures and Foxglove file."""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import (DEFAULT_MAP_DESIGN, MAP_HELP, PROPOSAL_HELP, error_boundary, input_path, is_stdio,
                                     progress_bar, shown_name)
from magslam_warp.devices import resolve_device
from magslam_warp.engine.config import design_config
from magslam_warp.errors import MagslamError, os_failure
from magslam_warp.io import load_recording
from magslam_warp.io.reference import with_reference
from magslam_warp.warp_setup import quiet_warp


class PhaseProgress:
    """Steps done of total per phase on stderr: a rich progress bar per phase on a terminal, a few
    plain lines otherwise (a log file gets one line per tenth)."""

    LABELS = {"filter": "filter steps", "viz": "foxglove steps"}

    def __init__(self, stream=None, min_interval_s: float = 0.2) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s
        self.phase, self.t0, self.last, self.last_tenth = None, 0.0, 0.0, -1
        self._bar, self._task = None, None

    def __call__(self, phase: str, done: int, total: int) -> None:
        now = time.monotonic()
        if phase != self.phase:
            self.close()
            self.phase, self.t0, self.last, self.last_tenth = phase, now, 0.0, -1
        label = self.LABELS.get(phase, phase)
        if self.tty:
            if self._bar is None:
                self._bar = progress_bar(self.stream, "steps")
                self._bar.start()
                self._task = self._bar.add_task(label, total=total)
            self._bar.update(self._task, completed=done, total=total)
            if done >= total:
                self.close()
            elif now - self.last >= self.min_interval_s:
                self._bar.refresh()
                self.last = now
            return
        rate = done / (now - self.t0) if now > self.t0 and done else 0.0
        text = f"{label} {done}/{total}" + (f"  {rate:.0f}/s" if rate else "")
        tenth = int(10 * done / total) if total else 10
        if tenth == self.last_tenth:
            return
        self.last_tenth = tenth
        self.stream.write(f"run: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar of the current phase (its last state stays on the terminal)."""
        if self._bar is not None:
            self._bar.refresh()
            self._bar.stop()
            self._bar = None


def _check_writable(path: Path) -> None:
    """Raise MagslamError unless a file can be created beside ``path`` (tried, not guessed)."""
    folder = path.parent
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise os_failure(path, exc, "cannot write the Foxglove file there") from None
    finally:
        for p in made:                 # the file's writer makes them when it writes: none left if the run fails
            with contextlib.suppress(OSError):
                p.rmdir()


def _fmt(value, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def present(report) -> str:
    """Text summary of a RunReport: per mode and hijack the pose error after relocalization."""
    runs = len(report.modes) + len(report.segments)
    steps = sum(len(m.result.steps) for m in report.modes) + sum(len(s.steps) for s in report.segments)
    lines = [f"filter: {runs} runs, {steps} steps in {report.filter_s:.1f} s"
             + (f" ({len(report.segments)} of them the segments between hijacks)" if report.segments else "")]
    for m in report.modes:
        head = f"{m.mode}:"
        if m.ate_m is not None:
            head += f" ATE {m.ate_m:.3f} m"
        lines.append(head)
        for h in m.hijacks:
            closed = ("loop closed after " + str(h["iterations_to_relocalize"]) + " iterations"
                      if h["loop_closed"] else "loop NOT closed")
            lines.append(f"  hijack at step {h['step']}: error after relocalization "
                         f"{_fmt(h['error_after_reloc_m'], '.2f', ' m')} / "
                         f"{_fmt(h['yaw_error_after_reloc_deg'], '.1f', ' deg')}, final "
                         f"{_fmt(h['final_position_error_m'], '.2f', ' m')} / "
                         f"{_fmt(h['final_yaw_error_deg'], '.1f', ' deg')}, median "
                         f"{_fmt(h['post_hijack_median_error_m'], '.2f', ' m')}; {closed}")
    lines.append(f"wrote {len(report.files)} files to {report.out_dir}")
    return "\n".join(lines)


@error_boundary
def run(
    log: Annotated[Path, typer.Argument(help="Recording (text log, MCAP or CARMEN); - reads standard input.")],
    mode: Annotated[str, typer.Option(help="laser, laser+mag, mag, or both (laser and laser+mag).")] = "both",
    map_design: Annotated[str, typer.Option("--map", help=MAP_HELP)] = DEFAULT_MAP_DESIGN,
    proposal: Annotated[Optional[str], typer.Option(help=PROPOSAL_HELP)] = None,
    particles: Annotated[Optional[int], typer.Option(help="Particles while mapping (default: the engine's).")] = None,
    hijack_particles: Annotated[Optional[int], typer.Option(help="Particles after a hijack (default: the engine's).")] = None,
    reloc_iterations: Annotated[Optional[int], typer.Option(help="Iterations without map updates after a "
                                                                 "hijack (default: the engine's).")] = None,
    seed: Annotated[int, typer.Option(help="Random seed of the runs.")] = 0,
    device: Annotated[str, typer.Option(help="Engine device: auto, cpu, cuda:0, ...")] = "auto",
    out: Annotated[Optional[Path], typer.Option(help="Output folder (default: run-<LOG name>).")] = None,
    viz: Annotated[Optional[Path], typer.Option(help="Also write a Foxglove MCAP of the runs over time.")] = None,
    viz_map_every: Annotated[Optional[int], typer.Option(
        help="Maps and paths in the Foxglove file every N steps (default: about one per second of the "
             "recording, the period at which Cartographer publishes its map).")] = None,
    segments: Annotated[bool, typer.Option(help="Also map each segment between hijacks on its own (Fig. 5).")] = True,
    figures: Annotated[bool, typer.Option(help="Write the PNG figures.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary (summary.json) as JSON on stdout "
                                                         "instead of the text report.")] = False,
) -> None:
    """Run the SLAM filter on a recording and write maps (PNG, ROS PGM + YAML), trajectories (TUM),
    the paper's figures and, with --viz, a Foxglove MCAP; print the pose error after relocalization."""

    quiet_warp()   # no "Warp initialized" / "Module ... load" lines
    # deferred: the run's figures import Matplotlib, which no other command needs at start-up
    from magslam_warp.run.runner import RunRequest, resolve_modes, run_recording


    modes = resolve_modes(mode)
    if viz is not None and viz.suffix.lower() != ".mcap":
        raise MagslamError(f"{viz}: the Foxglove file must end in .mcap")
    if viz is not None:                    # fail before the filter runs, not after it
        from magslam_warp.io import refuse_same_file

        refuse_same_file(log, viz)         # the Foxglove file must not replace the recording it shows
        _check_writable(viz)
    resolve_device(device)                 # a device this machine lacks fails before --out is made
    changes = {"particle_count": particles, "hijack_particle_count": hijack_particles,
               "reloc_iterations": reloc_iterations}
    config = design_config(map_design, proposal).replace(**{k: v for k, v in changes.items() if v is not None})
    with input_path(log) as path:
        recording = load_recording(path)
    if not is_stdio(log):
        recording = with_reference(recording, log)   # a real log's published poses, for its error figures
    request = RunRequest(modes=modes, seed=seed, device=device, segments=segments, figures=figures,
                         viz=viz, viz_map_every=viz_map_every)
    progress = PhaseProgress()
    try:
        report = run_recording(recording, config, out or Path(f"run-{'stdin' if is_stdio(log) else log.stem}"),
                               request, source=shown_name(log), progress=progress)
    finally:
        progress.close()
    typer.echo(json.dumps(report.summary(), indent=2) if as_json else present(report))


def register(app: typer.Typer) -> None:
    """Add the `run` command to the app."""
    app.command("run")(run)
