"""The executors that run sweep tasks, and the choice among them.

An executor has one method, ``map(tasks, load) -> iterator of TaskOutput`` (in any order, as they
finish). :class:`LocalExecutor` runs tasks one after another in this process;
:class:`~magslam_warp.sweep.process_executor.ProcessExecutor` runs them in one worker process per
GPU (or per CPU worker) and :class:`~magslam_warp.sweep.ray_executor.RayExecutor` on a Ray
cluster. :func:`make_executor` picks one from the CLI's ``--executor``, ``--device`` and
``--workers``. Because a run's numbers depend only on its seed and schedule (not on its batch or
device placement), every executor fills the store with the same records (up to ``elapsed_s``).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Iterable, Iterator, Protocol

from magslam_warp.devices import cuda_device_count, device_class, parse_devices
from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording
from magslam_warp.sweep.plan import RecordingSource, SweepConfig
from magslam_warp.sweep.process_executor import ProcessExecutor
from magslam_warp.sweep.ray_executor import RayExecutor
from magslam_warp.sweep import tasks as tasks_mod
from magslam_warp.sweep.tasks import SweepTask, TaskOutput, run_task


class Executor(Protocol):
    def map(self, tasks: Iterable[SweepTask], load: Callable[[RecordingSource], Recording]) -> Iterator[TaskOutput]:
        """Run tasks, yielding each output as it finishes."""


class LocalExecutor:
    """Runs tasks in this process, in order; caches the last recording loaded.

    With ``overlap`` (the default) a batch's evaluation runs in a worker thread while the next
    batch runs on the device: the engine spends most of that time waiting on the device with the
    GIL released (launches, copies and the final synchronisation are calls into Warp's native
    library), so the host work of one batch hides behind the device work of the next. Outputs
    come out in task order either way.

    Args:
        engine: Module-like object with ``RunSpec`` and ``run_batch`` (default
            :mod:`magslam_warp.engine`); tests pass a stand-in.
        overlap: Evaluate each batch while the next one runs.
    """

    def __init__(self, engine: Any = None, overlap: bool = True):
        self.engine = engine
        self.overlap = overlap

    def describe(self, config: SweepConfig) -> dict:
        """What config.json records about the executor (``device_class``: see :func:`device_class`)."""
        return {"kind": "local", "workers": 0, "device_class": device_class(config.device)}

    def map(self, tasks: Iterable[SweepTask], load: Callable[[RecordingSource], Recording]) -> Iterator[TaskOutput]:
        cached: tuple[str, Recording] | None = None
        if not self.overlap:
            for task in tasks:
                if cached is None or cached[0] != task.source.path:
                    cached = (task.source.path, load(task.source))
                yield run_task(task, cached[1], engine=self.engine)
            return
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="magslam-evaluate") as pool:
            pending = None
            for task in tasks:
                if cached is None or cached[0] != task.source.path:
                    cached = (task.source.path, load(task.source))
                batch = tasks_mod.run_engine(task, cached[1], engine=self.engine)
                if pending is not None:
                    yield pending.result()
                pending = pool.submit(tasks_mod.evaluate_task, task, cached[1], batch)
            if pending is not None:
                yield pending.result()


WORKERS_PER_CORE = 4
"""Most worker processes per CPU core: each holds its own Warp runtime and recording copy, so more
only adds memory (a huge --workers was an out-of-memory failure while the device list was built)."""


def max_workers() -> int:
    """The largest ``--workers`` this host takes."""
    return WORKERS_PER_CORE * (os.cpu_count() or 1)


def make_executor(kind: str = "local", *, device: str = "auto", workers: int | None = None,
                  address: str | None = None, engine: Any = None):
    """The executor for ``--executor kind`` with ``--device`` and ``--workers``.

    ``local``: the GPUs are those of a device list (``cuda:0,cuda:1``), or every GPU for ``auto``.
    With several GPUs, one worker process each; ``--workers N`` gives N worker processes instead,
    spread over the GPUs in turn (several per GPU can keep a GPU busier when batches are small),
    or N single-threaded CPU workers on a machine without GPUs or with ``--device cpu``. Without
    ``--workers`` and with one device (one GPU, ``cuda:N``, ``cpu``), the tasks run in this
    process. ``ray``: a :class:`~magslam_warp.sweep.ray_executor.RayExecutor`.

    Raises:
        MagslamError: an unknown kind, a bad device list, ``--workers`` with Ray, ``--address``
            without it, or ``ray`` without Ray installed.
    """
    if kind not in ("local", "ray"):
        raise MagslamError(f"sweep: --executor must be local or ray, got {kind!r}")
    devices = parse_devices(device)
    if workers is not None and workers < 0:
        raise MagslamError(f"sweep: --workers must be >= 0, got {workers}")
    if workers is not None and workers > max_workers():
        raise MagslamError(f"sweep: --workers must be at most {max_workers()} ({WORKERS_PER_CORE} per CPU core of this "
                           f"host), got {workers}")
    if kind == "ray":
        if workers:
            raise MagslamError("sweep: --workers is for --executor local; Ray places the tasks itself")
        return RayExecutor(address, device=device, engine=engine)
    if address is not None:
        raise MagslamError("sweep: --address is for --executor ray")
    if devices == ["auto"]:
        count = cuda_device_count()
        devices = [f"cuda:{i}" for i in range(count)] if count else ["cpu"]
    if workers:
        return ProcessExecutor([devices[i % len(devices)] for i in range(workers)], engine=engine)
    if len(devices) > 1:
        return ProcessExecutor(devices, engine=engine)
    return LocalExecutor(engine)
