"""Shared pieces of the commands: the error boundary and small presentation helpers.

Exit codes, as click and evo use them: 0 success; 1 a runtime failure (good input, but the work
failed where it ran: a worker died, a full disk, no memory); 2 bad input or usage (a malformed
file, a missing file, a bad option); 130 interrupted.
"""

from __future__ import annotations

import functools
import sys
import warnings
from typing import Callable, TypeVar

import typer

from magslam_warp.errors import RUNTIME_ERRNOS, MagslamError

F = TypeVar("F", bound=Callable)


EXIT_RUNTIME = 1
EXIT_INPUT = 2


def fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    """Print one error line on stderr and return the exit (code 2: bad input; 1: runtime) to raise."""
    typer.echo(f"magslam-warp: error: {message}", err=True)
    return typer.Exit(code=code)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (a padded scan, a truncated MCAP tail read up to its last whole message) as one line."""
    typer.echo(f"magslam-warp: warning: {message}", err=True)


def error_boundary(func: F) -> F:
    """Wrap a command so that a MagslamError prints one line on stderr and exits with its code
    (2 bad input, 1 a runtime failure), as do OS errors and running out of memory."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            with warnings.catch_warnings():              # restores the filters and showwarning afterwards
                warnings.simplefilter("always")           # each warning names its own file and place
                warnings.showwarning = _show_warning
                return func(*args, **kwargs)
        except MagslamError as exc:
            raise fail(str(exc), exc.exit_code) from None
        except OSError as exc:
            # A file that cannot be read or written (missing, permissions, disk full) is the
            # user's to fix: one line naming it, not a traceback.
            where = exc.filename if exc.filename is not None else "I/O"
            code = EXIT_RUNTIME if exc.errno in RUNTIME_ERRNOS else EXIT_INPUT
            raise fail(f"{where}: {exc.strerror or exc}", code) from None
        except MemoryError:
            raise fail("out of memory", EXIT_RUNTIME) from None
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
