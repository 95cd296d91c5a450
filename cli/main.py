"""Entry point: builds the typer app from the command modules (each wraps itself in error_boundary).

Each command lives in its own module with a ``register(app)`` function; commands parse options,
call the library and present the result, nothing more.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from magslam_warp import __version__
from magslam_warp.cli import (cmd_bench, cmd_convert, cmd_eval, cmd_info, cmd_localize, cmd_report, cmd_run,
                              cmd_simulate, cmd_sweep)
from magslam_warp.errors import MagslamError
from magslam_warp.warp_setup import quiet_warp

app = typer.Typer(
    name="magslam-warp",
    help="Batched magnetic-anomaly-assisted particle-filter SLAM on NVIDIA Warp. Exit codes: 0 done; "
         "1 a runtime failure (a worker died, a full disk); 2 bad input or usage.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"magslam-warp {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option("--version", callback=_show_version, is_eager=True,
                                                help="Print the version and exit.")] = False) -> None:
    """The options before the command (``--version``)."""


for _module in (cmd_info, cmd_convert, cmd_simulate, cmd_run, cmd_sweep, cmd_localize, cmd_eval, cmd_report,
                cmd_bench):
    _module.register(app)


def main(argv: list[str] | None = None) -> None:
    """Run the CLI. Commands wrap their bodies in :func:`error_boundary`; this is the last net."""
    quiet_warp()
    try:
        app(args=argv)
    except MagslamError as exc:
        print(f"magslam-warp: error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
