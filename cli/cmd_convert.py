"""The `convert` command: read a recording in one format and write it in another."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import error_boundary, input_path, is_stdio, output_path, shown_name
from magslam_warp.io import convert_file, refuse_same_file
from magslam_warp.writers.foxglove import convert_to_foxglove


def register(app: typer.Typer) -> None:
    """Add the `convert` command to the app."""

    @app.command("convert")
    @error_boundary
    def convert(
        src: Annotated[Path, typer.Argument(help="Input recording (.txt/.mslog, .mcap, .log/.clf); - reads "
                                                 "standard input (format from --src-format or the bytes).")],
        dst: Annotated[Path, typer.Argument(help="Output file; its extension picks the format unless --format; "
                                                 "- writes standard output (needs --format).")],
        format: Annotated[Optional[str], typer.Option("--format", help="Output format: text, mcap or carmen.")] = None,
        src_format: Annotated[Optional[str], typer.Option("--src-format", help="Input format; default: detected.")] = None,
        foxglove: Annotated[bool, typer.Option("--foxglove", help="Write DST (.mcap) for viewing in Foxglove: the raw "
                                               "scan, odometry, magnetic field, ground truth and tf.")] = False,
    ) -> None:
        """Convert a recording between the text log, MCAP (ROS 2) and CARMEN formats (written atomically)."""

        if not (is_stdio(src) or is_stdio(dst)):
            refuse_same_file(src, dst)  # before anything is read or written (both branches)
        # Warnings (dropped fields, a padded scan) print as they come, via error_boundary.
        with input_path(src) as src_path, output_path(dst, "mcap" if foxglove else format) as dst_path:
            if foxglove:
                rec, written = convert_to_foxglove(src_path, dst_path, src_format=src_format, format=format)
            else:
                rec = convert_file(src_path, dst_path, format=format, src_format=src_format)
        # with the recording on standard output, the report goes to standard error
        typer.echo(f"{shown_name(src)} -> {'<stdout>' if is_stdio(dst) else dst}: {rec.step_count} steps, "
                   f"{rec.beam_count} beams" + (f"; Foxglove topics {', '.join(written.messages)}" if foxglove else ""),
                   err=is_stdio(dst))
