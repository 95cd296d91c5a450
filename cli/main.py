"""Entry point: builds the typer app from the command modules (each wraps itself in error_boundary).

Each command lives in its own module with a ``register(app)`` function; commands parse options,
call the library and present the result, nothing more.
"""

from __future__ import annotations

import sys

import typer

from magslam_warp.cli import (cmd_bench, cmd_convert, cmd_eval, cmd_info, cmd_report, cmd_run, cmd_simulate,
                              cmd_sweep)
from magslam_warp.errors import MagslamError
from magslam_warp.warp_setup import quiet_warp

app = typer.Typer(
    name="magslam-warp",
    help="Batched magnetic-anomaly-assisted particle-filter SLAM on NVIDIA Warp.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


for _module in (cmd_info, cmd_convert, cmd_simulate, cmd_run, cmd_sweep, cmd_eval, cmd_report, cmd_bench):
    _module.register(app)


def main(argv: list[str] | None = None) -> None:
    """Run the CLI. Commands wrap their bodies in :func:`error_boundary`; this is the last net."""
    quiet_warp()
    try:
        app(args=argv)
    except MagslamError as exc:
        print(f"magslam-warp: error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
