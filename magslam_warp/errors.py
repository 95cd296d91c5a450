"""The one error type that the library raises for bad input, and how it names a place in a file.

:class:`MagslamError` is bad input or an impossible request (the CLI exits with code 2, as click
does for a usage error); its subclass :class:`MagslamRuntimeError` is good input whose work failed
where it ran: a worker process, the cluster, a full disk (exit code 1, as click and evo use for a
failed command).
"""

from __future__ import annotations

import errno
import os


class MagslamError(Exception):
    """Bad input or an impossible request.

    The message is one line that names the file and the place in it (line, record or byte
    offset) and says what was expected. The CLI prints it and exits with code 2.
    """

    exit_code = 2


class MagslamRuntimeError(MagslamError):
    """The input was good, but the work failed where it ran (a worker process died, the cluster
    could not be reached, the disk is full). The CLI prints it and exits with code 1."""

    exit_code = 1


RUNTIME_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.ENOMEM})
"""OS errors that say the machine failed, not the file named: full disk or quota, I/O error, no memory."""


def os_failure(path: str | os.PathLike, exc: OSError, doing: str = "cannot write") -> MagslamError:
    """``<path>: <doing> (<reason>)``, a :class:`MagslamRuntimeError` when the machine failed."""
    kind = MagslamRuntimeError if exc.errno in RUNTIME_ERRNOS else MagslamError
    return kind(f"{os.fspath(path)}: {doing} ({exc.strerror or exc})")


def where(path: str | os.PathLike | None, *, line: int | None = None, record: int | None = None,
          offset: int | None = None) -> str:
    """Format a location prefix such as ``log.txt:12`` or ``run.mcap: record 7 at byte 1024``."""
    text = os.fspath(path) if path is not None else "<input>"
    if line is not None:
        text += f":{line}"
    parts = []
    if record is not None:
        parts.append(f"record {record}")
    if offset is not None:
        parts.append(f"at byte {offset}")
    if parts:
        text += ": " + " ".join(parts)
    return text


def input_error(path: str | os.PathLike | None, message: str, **place: int | None) -> MagslamError:
    """Build a :class:`MagslamError` whose message is ``<file>:<place>: <message>``."""
    return MagslamError(f"{where(path, **place)}: {message}")


def in_file(path: str | os.PathLike, exc: MagslamError) -> MagslamError:
    """``exc`` with its message prefixed by ``<file>: `` unless it already names that file."""
    name = os.fspath(path)
    text = str(exc)
    return exc if text.startswith(name) else type(exc)(f"{name}: {text}")
