"""The `report` command: statistics, tables and figures of a sweep results store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import error_boundary


def report(
    store: Annotated[Path, typer.Argument(help="Sweep results store (the sweep's --out directory).")],
    formats: Annotated[str, typer.Option("--formats", help="Comma-separated outputs: md, html, tex, json, csv.")]
    = "md,html,tex,json,csv",
    out: Annotated[Optional[Path], typer.Option("--out", help="Output directory (default: STORE/report).")] = None,
) -> None:
    """Write the report of a sweep: success rates with Wilson intervals, the paired McNemar comparison
    of laser vs laser + magnetic, Kaplan-Meier relocalization times, and the paper's figures."""
    with_boundary(store, formats, out)


@error_boundary
def with_boundary(store: Path, formats: str, out: Optional[Path]) -> None:

    from magslam_warp.report import write_report   # deferred: Matplotlib is heavy (start-up)

    paths = write_report(store, out, formats)
    summary = paths.summary
    for p in summary.paired if summary is not None else []:
        c = p.comparison
        if c.n:
            typer.echo(f"{p.recording}: {p.mode} {100 * p.mode_rate:.1f}% vs {p.baseline} "
                       f"{100 * p.baseline_rate:.1f}% over {c.n} pairs, difference {100 * c.difference:+.1f} pp "
                       f"(95% CI {100 * c.low:+.1f} to {100 * c.high:+.1f}), McNemar p = {c.p_value:.4g}, "
                       f"log-rank p = {p.logrank_p:.4g}")
    for note in paths.notes:
        typer.echo(f"note: {note}", err=True)
    typer.echo(f"wrote {len(paths.written())} files to {paths.out_dir}")


def register(app: typer.Typer) -> None:
    """Add the `report` command to the app."""
    app.command("report")(report)
