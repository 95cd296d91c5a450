"""Atomic file output: write to a temporary file beside the target, fsync, then rename.

A failure (bad input discovered half-way, a crash, Ctrl-C) therefore never leaves a half-written
output behind: the target is either the old file, or absent, or complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file for writing; on success it replaces ``path`` atomically."""
    if "r" in mode or "a" in mode:
        raise ValueError("atomic_write only writes new files")
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        # Name the output the user asked for, not the temporary file or a parent that is a file.
        raise OSError(exc.errno, exc.strerror, str(target)) from None
    try:
        # mkstemp makes the file 0600; outputs get the permissions an ordinary open() would give.
        os.chmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8", "newline": "\n"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_write(path, "w") as fh:
        fh.write(text)


def atomic_savefig(fig, path: str | os.PathLike, **kwargs) -> None:
    """Save a matplotlib figure atomically (format from the suffix)."""
    target = Path(path)
    with atomic_write(target, "wb") as fh:
        fig.savefig(fh, format=target.suffix.lstrip(".") or "png", **kwargs)
