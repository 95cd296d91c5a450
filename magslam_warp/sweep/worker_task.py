"""What a worker does with a sweep task, in a local process or on a Ray cluster.

:func:`execute` runs :func:`~magslam_warp.sweep.tasks.run_task` on the worker's device, after
the failure injection of :data:`INJECT_ENV` (for testing the retries). :data:`RETRYABLE` says
which errors are worth another try; a :class:`MagslamError` is an error of the input and never
is. Both executors (:mod:`.process_executor`, :mod:`.ray_executor`) share this module.

Testing the retries: with ``MAGSLAM_SWEEP_INJECT_FAILURE=raise:<file>`` (or ``exit:<file>``)
in the environment of the sweep, the first task to start creates ``<file>`` and then raises a
:class:`InjectedFailure` (or its process exits with status 3); later tasks see the file and run
normally. The variable is read by the process that builds the executor and passed to the
workers, so it works on a cluster too (the file must be on a shared path there).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording
from magslam_warp.sweep.tasks import run_task

INJECT_ENV = "MAGSLAM_SWEEP_INJECT_FAILURE"
# worker errors worth another try: CUDA/driver errors (Warp raises RuntimeError), I/O and memory
RETRYABLE = (RuntimeError, OSError, MemoryError)
DEFAULT_MAX_RETRIES = 3


class InjectedFailure(RuntimeError):
    """The failure that :data:`INJECT_ENV` asks for (a retryable worker error)."""


def injection_from_env(environ: dict | None = None) -> tuple[str, str] | None:
    """``(action, marker file)`` from :data:`INJECT_ENV`, or None when unset.

    Raises:
        MagslamError: the variable is set but is not ``raise:<file>`` or ``exit:<file>``.
    """
    text = (environ if environ is not None else os.environ).get(INJECT_ENV, "")
    if not text:
        return None
    action, _, marker = text.partition(":")
    if action not in ("raise", "exit") or not marker:
        raise MagslamError(f"{INJECT_ENV}={text!r}: expected raise:<file> or exit:<file>")
    return action, marker


def _maybe_fail(inject: tuple[str, str] | None) -> None:
    if inject is None:
        return
    action, marker = inject
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return                                        # already failed once
    os.write(fd, f"{action} in pid {os.getpid()}\n".encode())
    os.close(fd)
    if action == "exit":
        os._exit(3)
    raise InjectedFailure(f"injected failure ({INJECT_ENV}, marker {marker})")


def execute(task, recording: Recording, *, engine: Any = None, device: str | None = None,
            inject: tuple[str, str] | None = None):
    """Run one task where a worker runs it: :func:`run_task` on ``device`` (None: the task's own).

    The device is an execution detail: it is swapped into the task's configuration here and
    never reaches a record.
    """
    _maybe_fail(inject)
    if device is not None and device != task.config.device:
        task = dataclasses.replace(task, config=dataclasses.replace(task.config, device=device))
    return run_task(task, recording, engine=engine)


def task_label(task) -> str:
    """A short name of a task for messages: recording, mode and seeds."""
    seeds = task.seeds
    span = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}..{seeds[-1]}"
    return f"{task.source.name} {task.mode} seeds {span}"
