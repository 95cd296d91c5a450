"""Shared pieces of the commands: the error boundary and small presentation helpers.

Exit codes, as click and evo use them: 0 success; 1 a runtime failure (good input, but the work
failed where it ran: a worker died, a full disk, no memory); 2 bad input or usage (a malformed
file, a missing file, a bad option); 130 interrupted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import shutil
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Callable, Iterator, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.text import Text

from magslam_warp.engine import FilterConfig
from magslam_warp.errors import RUNTIME_ERRNOS, MagslamError
from magslam_warp.io import EXTENSIONS, split_option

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


STDIO = "-"
"""A file argument that means standard input (read) or standard output (write)."""
STDIN_NAME = "<stdin>"


def is_stdio(path) -> bool:
    """Whether a file argument is ``-``."""
    return str(path) == STDIO


@contextlib.contextmanager
def _named(tmp: Path, name: str) -> Iterator[None]:
    """Errors and warnings that name the temporary file ``tmp`` name ``name`` instead."""
    shown = warnings.showwarning

    def rename(message, category, filename, lineno, file=None, line=None):
        shown(str(message).replace(str(tmp), name), category, filename, lineno, file, line)

    warnings.showwarning = rename
    try:
        yield
    except MagslamError as exc:
        raise type(exc)(str(exc).replace(str(tmp), name)) from None
    except OSError as exc:
        if exc.filename is not None and os.fspath(exc.filename) == str(tmp):
            exc.filename = name
        raise
    finally:
        warnings.showwarning = shown


@contextlib.contextmanager
def input_path(path: Path) -> Iterator[Path]:
    """The file to read: ``path``, or for ``-`` standard input spooled to a temporary file (the
    readers seek and sniff the format from the bytes; messages name it ``<stdin>``)."""
    if not is_stdio(path):
        yield path
        return
    stream = sys.stdin.buffer
    if stream.isatty():
        raise MagslamError("-: standard input is a terminal; pipe a recording into it or name a file")
    with tempfile.TemporaryDirectory(prefix="magslam-warp-") as folder:
        tmp = Path(folder) / "stdin"
        with open(tmp, "wb") as fh:
            shutil.copyfileobj(stream, fh, 1 << 20)
        with _named(tmp, STDIN_NAME):
            yield tmp


@contextlib.contextmanager
def output_path(path: Path, format: str | None) -> Iterator[Path]:
    """The file to write: ``path``, or for ``-`` a temporary file copied to standard output once
    it is complete (``format`` must be given: there is no extension to take it from)."""
    if not is_stdio(path):
        yield path
        return
    if format is None:
        raise MagslamError("-: writing to standard output needs --format (text, mcap or carmen)")
    suffix = next((ext for ext, name in EXTENSIONS.items() if name == format), "")
    with tempfile.TemporaryDirectory(prefix="magslam-warp-") as folder:
        tmp = Path(folder) / f"stdout{suffix}"
        with _named(tmp, "<stdout>"):
            yield tmp
        with open(tmp, "rb") as fh:
            out = sys.stdout.buffer
            try:
                shutil.copyfileobj(fh, out, 1 << 20)
                out.flush()
            except BrokenPipeError:
                # the reader stopped early (`| head`): not a failure; keep Python's exit flush quiet
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def shown_name(path) -> str:
    """How messages name a file argument (``<stdin>`` for ``-``)."""
    return STDIN_NAME if is_stdio(path) else str(path)


def is_tty() -> bool:
    return sys.stderr.isatty()


class _Rate(ProgressColumn):
    """Items per second (blank until rich has timed a few updates)."""

    def __init__(self, unit: str) -> None:
        super().__init__()
        self.unit = unit

    def render(self, task) -> Text:
        speed = task.speed
        return Text(f"{speed:.3g} {self.unit}/s" if speed else "", style="progress.data.speed")


def progress_bar(stream, unit: str, extra: str | None = None) -> Progress:
    """A rich progress bar for a terminal ``stream``: label, bar, done/total, rate, [extra,] time left.

    It redraws only when the caller calls ``refresh()`` (``auto_refresh`` off: no thread to
    outlive the command); ``stop()`` ends its line. ``extra`` is a column template reading the
    task's fields (``"{task.fields[tasks]}"``).
    """
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), _Rate(unit)]
    if extra:
        columns.append(TextColumn(extra))
    columns.append(TimeRemainingColumn())
    return Progress(*columns, console=Console(file=stream, force_terminal=True), auto_refresh=False)


DEFAULT_MAP_DESIGN = "particle"
"""The commands' map design when --map is not given: the one that measures best on real logs
(BENCHMARKS.md, issue 11: its median ATE beats GMapping's on all four CARMEN logs since session 10's
degeneracy remap, csail's by 2.5 cm; the paper's design is metres off on three). ``FilterConfig()`` itself stays the paper's filter; ``--map shared``
selects it."""

MAP_HELP = ("Map design: 'particle' (the default: GMapping's Rao-Blackwellized filter, a map per particle, "
            "scan-matched proposal, 30 particles, odometry motion model (the odometry's own pose differences) with its heading noise learned per run, "
            "the motion draw kept along the direction a scan constrains least, selective resampling, a scan every 0.5 m or 0.5 rad; the best measured on real logs) or 'shared' (the paper's filter: one map per run, "
            "written from the mean pose; what reproduces the paper).")
PROPOSAL_HELP = ("Proposal: 'none' (motion model, weighted by the laser model) or 'scanmatch' (each particle "
                 "hill-climbed against its map, weighted by the matched likelihood); default: the design's.")

SET_HELP = ("FilterConfig override FIELD=VALUE, repeatable (e.g. --set max_range=20 --set laser_model=beam), applied "
            "after --map and --proposal; see FilterConfig for the fields.")


def parse_config_overrides(pairs: list[str]) -> dict[str, object]:
    """``["particle_count=30", "laser_model=beam"]`` -> FilterConfig changes, typed like the defaults.

    Raises:
        MagslamError: A pair without ``=``, an unknown field or a value that is not of the field's type.
    """
    defaults = {f.name: f.default for f in dataclasses.fields(FilterConfig)}
    changes: dict[str, object] = {}
    for pair in pairs:
        key, value = split_option(pair) or ("", "")
        if not key:
            raise MagslamError(f"--set {pair!r}: expected FIELD=VALUE")
        if key not in defaults:
            raise MagslamError(f"--set {key}: not a FilterConfig field (see FilterConfig in magslam_warp/engine/config.py)")
        kind = type(defaults[key])
        try:
            if kind is bool:
                if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                changes[key] = value.lower() in ("true", "1", "yes")
            elif kind is int:
                changes[key] = int(value.replace("_", ""))
            elif kind is float:
                changes[key] = float(value)
            else:
                changes[key] = value
        except ValueError:
            raise MagslamError(f"--set {key}={value!r}: expected a {kind.__name__}") from None
    return changes
