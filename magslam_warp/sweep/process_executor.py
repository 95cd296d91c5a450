"""Running sweep tasks in worker processes: one per GPU, or N single-threaded CPU workers.

:class:`ProcessExecutor` starts one worker process per device (``"cuda:1"``, ``"cpu"``, ...) with
the ``spawn`` start method, hands each idle worker the next task and yields every
:class:`~magslam_warp.sweep.tasks.TaskOutput` as it comes back, so the process that owns the
results store writes it. A CUDA worker sees only its own GPU (``CUDA_VISIBLE_DEVICES``) and runs
the engine on ``cuda:0`` there; every worker runs its maths on one CPU thread (Warp's CPU
kernels are serial; the BLAS/OpenMP thread variables are set to 1), so ``N`` CPU workers use
``N`` cores. A recording is sent to a worker once, the first time one of its tasks goes there.

Failures (see :mod:`.worker_task`): a :class:`MagslamError` in a task is a deterministic error
of the input and stops the sweep at once with its own message; any other exception of a
:data:`~magslam_warp.sweep.worker_task.RETRYABLE` type, or a worker that dies, retries the task
(up to ``max_retries`` times, in a fresh process when it died).
"""

from __future__ import annotations

import collections
import dataclasses
import multiprocessing as mp
import multiprocessing.connection
import os
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator

from magslam_warp.errors import MagslamError, MagslamRuntimeError
from magslam_warp.recording import Recording
from magslam_warp.sweep.worker_task import (DEFAULT_MAX_RETRIES, RETRYABLE, execute, injection_from_env,
                                            task_label)
from magslam_warp.warp_setup import init_warp, quiet_warp

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


# --- the worker process ----------------------------------------------------------------------
def _worker_main(conn, device: str, engine: Any) -> None:
    """Serve tasks from ``conn`` until it sends None: ``(key, recording | None, task, inject)``."""
    quiet_warp()
    init_warp()                                      # while the driver still plans (ProcessExecutor.start)
    cache: dict[str, Recording] = {}
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        key, recording, task, inject = msg
        if recording is not None:
            cache[key] = recording
        try:
            out = execute(task, cache[key], engine=engine, device=device, inject=inject)
            conn.send(("ok", out))
        except BaseException as exc:                 # sent back whole: the driver decides
            conn.send(("error", {"type": type(exc).__name__, "message": str(exc),
                                 "input_error": isinstance(exc, MagslamError),
                                 "exit_code": getattr(exc, "exit_code", None),
                                 "retryable": isinstance(exc, RETRYABLE),
                                 "traceback": traceback.format_exc()}))


@dataclass
class _Slot:
    """One worker process and what the driver knows about it."""

    device: str
    process: Any = None
    conn: Any = None
    sent: set = dataclasses.field(default_factory=set)
    busy: int | None = None                          # index of the task it runs


class ProcessExecutor:
    """One worker process per entry of ``devices``; tasks go to whichever worker is free.

    Args:
        devices: Warp devices, one worker each (``["cuda:0", "cuda:1"]``, or ``["cpu"] * N``).
        engine: Engine module stand-in (picklable; default :mod:`magslam_warp.engine`).
        max_retries: Extra tries of a task after a retryable error or a dead worker.
        inject: Failure injection (default: read :data:`INJECT_ENV`).
    """

    def __init__(self, devices: list[str], *, engine: Any = None, max_retries: int = DEFAULT_MAX_RETRIES,
                 inject: tuple[str, str] | None | str = "env"):
        if not devices:
            raise MagslamError("sweep: a process executor needs at least one device")
        self.devices = list(devices)
        self.engine = engine
        self.max_retries = int(max_retries)
        self.inject = injection_from_env() if inject == "env" else inject
        self.retries = 0                             # tasks re-run (for reports and tests)
        self._early: list[_Slot] = []                # workers started by start(), not yet mapped

    def start(self) -> None:
        """Start every worker process now, before the tasks are known: a worker's start-up
        (interpreter, imports, Warp) then overlaps the driver's reading and planning instead of
        following it. :meth:`map` uses them (stopping any beyond its task count);
        :meth:`close` stops those never used."""
        if self._early:
            return
        slots = [_Slot(d) for d in self.devices]
        try:
            for slot in slots:
                self._start(slot)
        except BaseException:
            for slot in slots:
                self._stop(slot, kill=True)
            raise
        self._early = slots

    def close(self) -> None:
        """Stop the workers that :meth:`start` started and no :meth:`map` took."""
        slots, self._early = self._early, []
        for slot in slots:
            self._stop(slot)

    def describe(self, config=None) -> dict:
        """What config.json records about the executor."""
        return {"kind": "local-processes", "workers": len(self.devices), "devices": self.devices,
                "device_class": "cuda" if self.devices[0].startswith("cuda") else "cpu"}

    def _start(self, slot: _Slot) -> None:
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        env = {v: "1" for v in THREAD_VARS}
        if slot.device.startswith("cuda:"):
            env["CUDA_VISIBLE_DEVICES"] = slot.device[5:]
            device = "cuda:0"
        else:
            env["CUDA_VISIBLE_DEVICES"] = ""
            device = slot.device
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)                       # a spawned child starts with this environment
        try:
            proc = ctx.Process(target=_worker_main, args=(child, device, self.engine), daemon=True,
                               name=f"magslam-sweep-{slot.device}")
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        slot.process, slot.conn, slot.sent, slot.busy = proc, parent, set(), None

    @staticmethod
    def _stop(slot: _Slot, *, kill: bool = False) -> None:
        if slot.process is None:
            return
        if not kill:
            try:
                slot.conn.send(None)
            except (OSError, ValueError):
                pass
            slot.process.join(timeout=5)
        if slot.process.is_alive():
            slot.process.terminate()
            slot.process.join(timeout=5)
        slot.conn.close()
        slot.process = slot.conn = None

    def map(self, tasks: Iterable, load: Callable[[Any], Recording]) -> Iterator:
        tasks = list(tasks)
        if not tasks:
            return
        queue = collections.deque(range(len(tasks)))
        tries = [0] * len(tasks)
        early, self._early = self._early, []
        keep = max(1, len(tasks))
        for slot in early[keep:]:                    # more workers started than there are tasks
            self._stop(slot)
        slots = early[:keep] or [_Slot(d) for d in self.devices[:keep]]
        recordings: dict[str, Recording] = {}

        def send(slot: _Slot, i: int) -> None:
            task = tasks[i]
            key = task.source.path
            if key not in recordings:
                recordings[key] = load(task.source)
            first = key not in slot.sent
            slot.conn.send((key, recordings[key] if first else None, task, self.inject))
            slot.sent.add(key)
            slot.busy = i

        def retry(i: int, why: str) -> None:
            tries[i] += 1
            if tries[i] > self.max_retries:
                raise MagslamRuntimeError(f"sweep: task {task_label(tasks[i])} failed {tries[i]} times ({why}); "
                                   "finished runs are in the store, continue with --resume")
            self.retries += 1
            queue.appendleft(i)

        try:
            for slot in slots:
                if slot.process is None:
                    self._start(slot)
            while queue or any(s.busy is not None for s in slots):
                for slot in slots:
                    if slot.busy is None and queue:
                        send(slot, queue.popleft())
                busy = [s for s in slots if s.busy is not None]
                ready = mp.connection.wait([s.conn for s in busy] + [s.process.sentinel for s in busy])
                for slot in busy:
                    if slot.conn not in ready and slot.process.sentinel not in ready:
                        continue
                    i = slot.busy
                    try:
                        status, payload = slot.conn.recv() if slot.conn.poll() else (None, None)
                    except (EOFError, OSError):
                        status, payload = None, None
                    if status is None:               # the process died with the task
                        code = slot.process.exitcode
                        self._stop(slot, kill=True)
                        self._start(slot)
                        retry(i, f"worker on {slot.device} died with exit code {code}")
                        continue
                    slot.busy = None
                    if status == "ok":
                        yield payload
                    elif payload["input_error"]:
                        kind = MagslamRuntimeError if payload.get("exit_code") == 1 else MagslamError
                        raise kind(payload["message"])
                    elif payload["retryable"]:
                        retry(i, f"{payload['type']}: {payload['message']}")
                    else:
                        raise RuntimeError(f"sweep task {task_label(tasks[i])} failed in its worker on "
                                           f"{slot.device}:\n{payload['traceback']}")
        finally:
            for slot in slots:                       # a busy worker is stopped, not waited for
                self._stop(slot, kill=slot.busy is not None)
