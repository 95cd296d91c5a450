"""Shared pieces of the commands: the error boundary and small presentation helpers."""

from __future__ import annotations

import functools
import sys
import warnings
from typing import Callable, TypeVar

import typer

from magslam_warp.errors import MagslamError

F = TypeVar("F", bound=Callable)


def fail(message: str) -> typer.Exit:
    """Print one error line on stderr and return the exit (code 2) to raise."""
    typer.echo(f"magslam-warp: error: {message}", err=True)
    return typer.Exit(code=2)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (a padded scan, a truncated MCAP tail read up to its last whole message) as one line."""
    typer.echo(f"magslam-warp: warning: {message}", err=True)


def error_boundary(func: F) -> F:
    """Wrap a command so that a MagslamError prints one line on stderr and exits with code 2."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            with warnings.catch_warnings():              # restores the filters and showwarning afterwards
                warnings.simplefilter("always")           # each warning names its own file and place
                warnings.showwarning = _show_warning
                return func(*args, **kwargs)
        except MagslamError as exc:
            raise fail(str(exc)) from None
        except OSError as exc:
            # A file that cannot be read or written (missing, permissions, disk full) is the
            # user's to fix: one line naming it, not a traceback.
            where = exc.filename if exc.filename is not None else "I/O"
            raise fail(f"{where}: {exc.strerror or exc}") from None
        except KeyboardInterrupt:
            typer.echo("magslam-warp: interrupted", err=True)
            raise typer.Exit(code=130) from None
    return wrapper  # type: ignore[return-value]


def is_tty() -> bool:
    return sys.stderr.isatty()


def draw_bar(stream, width: int, done: int, total: int, text: str) -> None:
    """Redraw a tty progress bar ``[###...] text`` in place; end the line when done."""
    filled = int(width * done / total) if total else width
    stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}\033[K")
    if done >= total:
        stream.write("\n")


MAP_HELP = ("Map design: 'shared' (the paper: one map per run, from the mean pose) or 'particle' (GMapping's "
            "Rao-Blackwellized filter: a map per particle, scan-matched proposal, 30 particles, odometry motion "
            "model, selective resampling, a scan every 0.5 m or 0.5 rad); default: the engine's.")
PROPOSAL_HELP = ("Proposal: 'none' (motion model, weighted by the laser model) or 'scanmatch' (each particle "
                 "hill-climbed against its map, weighted by the matched likelihood); default: the design's.")
