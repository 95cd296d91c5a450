"""The `run` command: the filter on one recording, with maps, trajectories, figures and Foxglove file."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import MAP_HELP, PROPOSAL_HELP, draw_bar, error_boundary
from magslam_warp.devices import resolve_device
from magslam_warp.engine.config import design_config
from magslam_warp.errors import MagslamError
from magslam_warp.io import load_recording
from magslam_warp.run.runner import RunRequest, resolve_modes, run_recording
from magslam_warp.warp_setup import quiet_warp


class PhaseProgress:
    """Steps done of total per phase on stderr: a redrawn bar on a tty, a few plain lines otherwise."""

    LABELS = {"filter": "filter steps", "viz": "foxglove steps"}

    def __init__(self, stream=None, width: int = 30, min_interval_s: float = 0.2) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.width, self.min_interval_s = width, min_interval_s
        self.phase, self.t0, self.last, self.last_tenth = None, 0.0, 0.0, -1

    def __call__(self, phase: str, done: int, total: int) -> None:
        now = time.monotonic()
        if phase != self.phase:
            self.phase, self.t0, self.last, self.last_tenth = phase, now, 0.0, -1
        label = self.LABELS.get(phase, phase)
        rate = done / (now - self.t0) if now > self.t0 and done else 0.0
        text = f"{label} {done}/{total}" + (f"  {rate:.0f}/s" if rate else "")
        if self.tty:
            if done < total and now - self.last < self.min_interval_s:
                return
            draw_bar(self.stream, self.width, done, total, text)
        else:
            tenth = int(10 * done / total) if total else 10
            if tenth == self.last_tenth:
                return
            self.last_tenth = tenth
            self.stream.write(f"run: {text}\n")
        self.stream.flush()
        self.last = now


def _check_writable(path: Path) -> None:
    """Raise MagslamError unless a file can be created beside ``path`` (tried, not guessed)."""
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise MagslamError(f"{path}: cannot write the Foxglove file there ({exc.strerror or exc})") from None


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
    log: Annotated[Path, typer.Argument(help="Recording (text log, MCAP or CARMEN).")],
    mode: Annotated[str, typer.Option(help="laser, laser+mag, mag, or both (laser and laser+mag).")] = "both",
    map_design: Annotated[Optional[str], typer.Option("--map", help=MAP_HELP)] = None,
    proposal: Annotated[Optional[str], typer.Option(help=PROPOSAL_HELP)] = None,
    particles: Annotated[Optional[int], typer.Option(help="Particles while mapping (default: the engine's).")] = None,
    hijack_particles: Annotated[Optional[int], typer.Option(help="Particles after a hijack (default: the engine's).")] = None,
    reloc_iterations: Annotated[Optional[int], typer.Option(help="Iterations without map updates after a "
                                                                 "hijack (default: the engine's).")] = None,
    seed: Annotated[int, typer.Option(help="Random seed of the runs.")] = 0,
    device: Annotated[str, typer.Option(help="Engine device: auto, cpu, cuda:0, ...")] = "auto",
    out: Annotated[Optional[Path], typer.Option(help="Output folder (default: run-<LOG name>).")] = None,
    viz: Annotated[Optional[Path], typer.Option(help="Also write a Foxglove MCAP of the runs over time.")] = None,
    viz_map_every: Annotated[int, typer.Option(help="Maps in the Foxglove file every N steps.")] = 1,
    segments: Annotated[bool, typer.Option(help="Also map each segment between hijacks on its own (Fig. 5).")] = True,
    figures: Annotated[bool, typer.Option(help="Write the PNG figures.")] = True,
) -> None:
    """Run the SLAM filter on a recording and write maps (PNG, ROS PGM + YAML), trajectories (TUM),
    the paper's figures and, with --viz, a Foxglove MCAP; print the pose error after relocalization."""

    quiet_warp()   # no "Warp initialized" / "Module ... load" lines

    modes = resolve_modes(mode)
    if viz is not None and viz.suffix.lower() != ".mcap":
        raise MagslamError(f"{viz}: the Foxglove file must end in .mcap")
    if viz is not None:                    # fail before the filter runs, not after it
        _check_writable(viz)
    resolve_device(device)                 # a device this machine lacks fails before --out is made
    changes = {"particle_count": particles, "hijack_particle_count": hijack_particles,
               "reloc_iterations": reloc_iterations}
    config = design_config(map_design, proposal).replace(**{k: v for k, v in changes.items() if v is not None})
    recording = load_recording(log)
    request = RunRequest(modes=modes, seed=seed, device=device, segments=segments, figures=figures,
                         viz=viz, viz_map_every=viz_map_every)
    report = run_recording(recording, config, out or Path(f"run-{log.stem}"), request, source=str(log),
                           progress=PhaseProgress())
    typer.echo(present(report))


def register(app: typer.Typer) -> None:
    """Add the `run` command to the app."""
    app.command("run")(run)
