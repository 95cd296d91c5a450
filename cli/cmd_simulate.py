"""The `simulate` command: write a simulated recording (ground-truth poses, magnetometer in uT)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import error_boundary, is_stdio, output_path
from magslam_warp.errors import MagslamError
from magslam_warp.io import save_recording
from magslam_warp.sim import simulate as run_simulate


def _parse_set(items: list[str]) -> dict:
    """``KEY=VALUE`` pairs into simulator options (numbers, true/false)."""
    options = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise MagslamError(f"simulate: --set expects KEY=VALUE, got {item!r}")
        key, value = key.strip().replace("-", "_"), value.strip()
        if value.lower() in ("true", "false"):
            options[key] = value.lower() == "true"
            continue
        try:
            options[key] = float(value)
        except ValueError:
            raise MagslamError(f"simulate: --set {key}: {value!r} is not a number or true/false") from None
    return options


@error_boundary
def simulate(
    out: Annotated[Path, typer.Argument(help="Output recording; the format follows the suffix (.txt, .mcap, .log) "
                                             "unless --format is given; - writes standard output (needs --format).")],
    world: Annotated[str, typer.Option(help="World: hallway, hallway-elevator or office-loop.")] = "hallway-elevator",
    seed: Annotated[int, typer.Option(help="Random seed (>= 0); the same seed gives the same recording.")] = 0,
    format: Annotated[Optional[str], typer.Option(help="Output format: text, mcap or carmen.")] = None,
    speed: Annotated[Optional[float], typer.Option(help="Cruise speed in m/s (default 0.3).")] = None,
    dt: Annotated[Optional[float], typer.Option(help="Nominal time between scans in s (default 0.08).")] = None,
    length: Annotated[Optional[float], typer.Option(help="Corridor length in m (default: hallway 40, hallway-elevator 45).")] = None,
    start_x: Annotated[Optional[float], typer.Option(help="hallway-elevator: x in m where segment 2 starts "
                                                          "(default: from the seed).")] = None,
    max_range: Annotated[Optional[float], typer.Option(help="Practical laser range in m (default 20).")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="Any other simulator option as KEY=VALUE "
                                                                    "(e.g. mag_noise=0.5, return_trip=false); repeatable.")] = None,
) -> None:
    """Simulate a robot run (laser, odometry, magnetometer, ground truth) and write it as a recording."""
    options = _parse_set(set_ or [])
    named = {"speed": speed, "dt": dt, "length": length, "start_x": start_x, "max_range": max_range}
    options.update({k: v for k, v in named.items() if v is not None})
    recording = run_simulate(world, seed, **options)
    with output_path(out, format) as path:
        save_recording(recording, path, format=format)
    hijacks = recording.hijack_steps
    typer.echo(f"wrote {'<stdout>' if is_stdio(out) else out}: {world} seed {seed}, {recording.step_count} steps, "
               f"{recording.time[-1] - recording.time[0] + recording.control[0, 0]:.1f} s, "
               f"{recording.path_length():.1f} m driven, "
               f"{len(hijacks)} hijack(s){' at step ' + ', '.join(map(str, hijacks)) if len(hijacks) else ''}",
               err=is_stdio(out))


def register(app: typer.Typer) -> None:
    """Add the `simulate` command to the app."""
    app.command("simulate")(simulate)
