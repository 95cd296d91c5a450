"""The `info` command: what a recording holds (steps, sensors, hijacks, extent)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import error_boundary, input_path, shown_name
from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.odometry_sign import decide_signs
from magslam_warp.io import detect_format, load_recording, parse_reader_options, summarize


def _text(summary: dict, path: str) -> str:
    s = summary
    sensors = ", ".join(name.replace("_", " ") for name, present in s["sensors"].items() if present)
    hijacks = f"{s['hijacks']}" + (f" (before steps {', '.join(map(str, s['hijack_steps'][:20]))}"
                                   + (", ..." if s["hijacks"] > 20 else "") + ")" if s["hijacks"] else "")
    e = s["extent_m"]
    rows = [
        ("file", path),
        ("format", s["format"]),
        ("steps", f"{s['steps']}"),
        ("duration", f"{s['duration_s']:.3f} s"),
        ("beams", f"{s['beams']} over [{s['angle_min_deg']:.2f}, {s['angle_max_deg']:.2f}] deg"
                  if s["beams"] else "0 (no laser)"),
        ("range", f"{s['range_min_m']:g} .. {s['range_max_m']:g} m (no return {s['no_return_m']:g} m, "
                  f"{100 * s['no_return_fraction']:.1f}% of readings)" if s["beams"] else "-"),
        ("sensors", sensors + (f" (magnetometer in {s['mag_unit']})" if s["mag_unit"] else "")),
        ("hijacks", hijacks),
        ("segments", f"{s['segments']}"),
        ("path length", f"{s['path_length_m']:.2f} m ({s['path_source']})"),
        ("extent", f"x {e['x_min']:.2f} .. {e['x_max']:.2f} m, y {e['y_min']:.2f} .. {e['y_max']:.2f} m "
                   f"({s['path_source']})"),
    ]
    if s.get("time_source"):
        rows.append(("time", s["time_source"]))
    if s.get("no_return_source"):
        rows.append(("no return from", s["no_return_source"]))
    if s.get("pose_source"):
        rows.append(("poses", s["pose_source"]))
    if s.get("laser_offset_m"):
        side = "ahead of" if s["laser_offset_m"] > 0 else "behind"
        rows.append(("laser offset", f"{abs(s['laser_offset_m']):g} m {side} the robot centre (each scan is cast "
                                     "from the laser's position)"))
    if (s.get("metadata") or {}).get("laser_mount"):
        rows.append(("laser mount", s["metadata"]["laser_mount"]))
    if s.get("odometry_gaps"):
        rows.append(("odometry gaps", s["odometry_gaps"]))
    if s.get("odometry_sign"):
        rows.append(("odometry sign", s["odometry_sign"]))
    for k, line in enumerate(s.get("repairs") or []):
        rows.append(("repaired" if k == 0 else "", line))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def register(app: typer.Typer) -> None:
    """Add the `info` command to the app."""

    @app.command("info")
    @error_boundary
    def info(
        file: Annotated[Path, typer.Argument(help="Recording: .txt/.mslog text log, .mcap, .log/.clf CARMEN; "
                                                  "- reads standard input (format from --format or the bytes).")],
        format: Annotated[Optional[str], typer.Option("--format", help="Input format (text, mcap, carmen); "
                                                      "default: from the extension or the content.")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
        option: Annotated[Optional[list[str]], typer.Option(
            "--option", "-o", help="Reader option KEY=VALUE, repeatable: scan_topic, odom_topic, mag_topic, "
                                   "truth_topic, hijack_topic, motion, mag_max_gap (MCAP); short_scans=pad "
                                   "(text); laser, motion, time=repair|strict, clock_period (CARMEN).")] = None,
    ) -> None:
        """Show what a recording holds: steps, duration, beams, sensors, hijacks, path length, extent."""

        with input_path(file) as path:
            fmt = format or detect_format(path)
            options = parse_reader_options(fmt, option or [])
            rec = load_recording(path, format=fmt, **options)     # warnings: one line each, via error_boundary
        summary = summarize(rec, format=fmt)
        if rec.has_laser:      # what the filter does with the odometry's sign (FilterConfig.odometry_sign "auto")
            summary["odometry_sign"] = decide_signs(rec, FilterConfig().odometry_sign_margin).summary()
        if as_json:
            typer.echo(json.dumps({"file": shown_name(file), **summary}, indent=2, sort_keys=True))
        else:
            typer.echo(_text(summary, shown_name(file)))
