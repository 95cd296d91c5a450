"""Atomic file output: write to a temporary file beside the target, fsync, then rename.

A failure (bad input discovered half-way, a crash, Ctrl-C) therefore never leaves a half-written
output behind: the target is either the old file, or absent, or complete; folders that were made
for it are removed again. The temporary file is named ``.<name>.<host>.<pid>.<random>.tmp``, so
one left by a process that was killed outright (SIGKILL, a power cut) is recognised and removed
by the next write of the same target on that host. An I/O error while writing (a full disk)
names the target.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import socket
import stat
import tempfile
from pathlib import Path
from typing import IO, Iterator


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", *, clean: bool = True) -> Iterator[IO]:
    """Open a temporary file for writing; on success it replaces ``path`` atomically.

    ``clean`` removes this target's temporaries left by dead processes first (it lists the folder:
    a writer of many files into one folder passes False and calls :func:`remove_stale_temporaries`
    once for the folder instead).
    """
    if "r" in mode or "a" in mode:
        raise ValueError("atomic_write only writes new files")
    target = Path(path)
    _refuse_non_regular(target)
    made = []
    try:
        parent = target.parent
        while not parent.exists():
            made.append(parent)
            parent = parent.parent
        target.parent.mkdir(parents=True, exist_ok=True)
        if clean:
            remove_stale_temporaries(target.parent, target.name)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{_host()}.{os.getpid()}.", suffix=".tmp",
                                   dir=target.parent)
    except OSError as exc:
        _remove_empty(made)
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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        _remove_empty(made)
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(target)) from None  # "out.mcap: No space left ..."
        raise


def _refuse_non_regular(target: Path) -> None:
    """An existing target (or what its link points to) must be a regular file: renaming over a FIFO
    or a device node would replace it (as root: /dev/null, /dev/full), over a folder it fails."""
    try:
        mode = os.stat(target).st_mode
    except OSError:
        return                                        # absent (or unreachable: the write says why)
    if stat.S_ISREG(mode):
        return
    kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
            else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket")
    code = errno.EISDIR if stat.S_ISDIR(mode) else errno.EINVAL
    raise OSError(code, f"not a regular file ({kind}); outputs are written to regular files", str(target))


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname()) or "host"


def remove_stale_temporaries(folder: str | os.PathLike, name: str | None = None) -> None:
    """Remove the temporaries in ``folder`` (of target ``name``, or of any target) that processes
    on this host left behind and that no longer exist."""
    target = re.escape(name) if name is not None else ".+"
    pattern = re.compile(rf"^\.{target}\.{re.escape(_host())}\.(\d+)\.[^.]+\.tmp$")
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for entry in names:
        m = pattern.match(entry)
        if m is None or _alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            os.unlink(Path(folder) / entry)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, owned by someone else
    return True


def _remove_empty(folders: list[Path]) -> None:
    """Remove folders made for an output that failed, innermost first, where they are empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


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
