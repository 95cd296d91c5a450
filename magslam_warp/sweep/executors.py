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
from typing import Any, Callable, Iterable, Iterator, Protocol

from magslam_warp.devices import cuda_device_count, device_class, parse_devices
from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording
from magslam_warp.sweep.plan import RecordingSource, SweepConfig
from magslam_warp.sweep.process_executor import ProcessExecutor
from magslam_warp.sweep.ray_executor import RayExecutor
from magslam_warp.sweep import tasks as tasks_mod
from magslam_warp.sweep.tasks import EngineBatch, SweepTask, TaskOutput, run_task


class Executor(Protocol):
    def map(self, tasks: Iterable[SweepTask], load: Callable[[RecordingSource], Recording]) -> Iterator[TaskOutput]:
        """Run tasks, yielding each output as it finishes."""


OVERLAP_CHOICES = ("auto", "on", "off")
"""``--overlap``: auto (on for a CUDA device, off on the CPU), on, off."""


def overlap_flag(value: str | bool | None) -> bool | None:
    """``--overlap`` as :class:`LocalExecutor` takes it: None for auto, else on/off.

    Raises:
        MagslamError: not one of :data:`OVERLAP_CHOICES`.
    """
    if value is None or isinstance(value, bool):
        return value
    if value not in OVERLAP_CHOICES:
        raise MagslamError(f"sweep: --overlap must be one of {', '.join(OVERLAP_CHOICES)}, got {value!r}")
    return None if value == "auto" else value == "on"


class LocalExecutor:
    """Runs tasks in this process, in order; caches the last recording loaded.

    :meth:`map` runs each task whole (engine batch, then its evaluation). :meth:`batches` runs
    only the engine batches, for a sweep that overlaps each batch's evaluation and store writes
    with the next batch (:func:`magslam_warp.sweep.runner.run_sources` does, in one background
    thread, when :meth:`overlaps` says so): on a CUDA device the step loop spends nearly all of a
    batch waiting on the device inside Warp's native calls, with the GIL released, so the host
    work of batch k hides behind the device work of batch k + 1. On the CPU the kernels run on
    one thread of this process and the evaluation would compete with them for the two cores a
    small machine has, so auto leaves it off there (BENCHMARKS.md, *Issue 15 in session 6*).

    Args:
        engine: Module-like object with ``RunSpec`` and ``run_batch`` (default
            :mod:`magslam_warp.engine`); tests pass a stand-in.
        overlap: True: overlap evaluation and writing with the next batch; False: everything in
            turn; None (auto): on for a CUDA device, off on the CPU.
    """

    def __init__(self, engine: Any = None, overlap: bool | None = None):
        self.engine = engine
        self.overlap = overlap

    def describe(self, config: SweepConfig) -> dict:
        """What config.json records about the executor (``device_class``: see :func:`device_class`)."""
        return {"kind": "local", "workers": 0, "device_class": device_class(config.device)}

    def overlaps(self, config: SweepConfig) -> bool:
        """Whether a sweep with this configuration overlaps evaluation with the next batch."""
        if self.overlap is None:
            return device_class(config.device) == "cuda"
        return bool(self.overlap)

    def _recordings(self, tasks, load):
        cached: tuple[str, Recording] | None = None
        for task in tasks:
            if cached is None or cached[0] != task.source.path:
                cached = (task.source.path, load(task.source))
            yield task, cached[1]

    def map(self, tasks: Iterable[SweepTask], load: Callable[[RecordingSource], Recording]) -> Iterator[TaskOutput]:
        """Run each task whole (:func:`run_task`), in order."""
        for task, recording in self._recordings(tasks, load):
            yield run_task(task, recording, engine=self.engine)

    def batches(self, tasks: Iterable[SweepTask],
                load: Callable[[RecordingSource], Recording]) -> Iterator[tuple[SweepTask, Recording, EngineBatch]]:
        """Run each task's engine batch (:func:`tasks.run_engine`), in order, unevaluated: the
        caller evaluates it (:func:`tasks.evaluate_task`). The next batch starts when the caller
        asks for it."""
        for task, recording in self._recordings(tasks, load):
            yield task, recording, tasks_mod.run_engine(task, recording, engine=self.engine)


WORKERS_PER_CORE = 4
"""Most worker processes per CPU core: each holds its own Warp runtime and recording copy, so more
only adds memory (a huge --workers was an out-of-memory failure while the device list was built)."""


def max_workers() -> int:
    """The largest ``--workers`` this host takes."""
    return WORKERS_PER_CORE * (os.cpu_count() or 1)


def make_executor(kind: str = "local", *, device: str = "auto", workers: int | None = None,
                  address: str | None = None, engine: Any = None, overlap: str | bool | None = None):
    """The executor for ``--executor kind`` with ``--device`` and ``--workers``.

    ``local``: the GPUs are those of a device list (``cuda:0,cuda:1``), or every GPU for ``auto``.
    With several GPUs, one worker process each; ``--workers N`` gives N worker processes instead,
    spread over the GPUs in turn (several per GPU can keep a GPU busier when batches are small),
    or N single-threaded CPU workers on a machine without GPUs or with ``--device cpu``. Without
    ``--workers`` and with one device (one GPU, ``cuda:N``, ``cpu``), the tasks run in this
    process (``overlap``: ``--overlap``, see :class:`LocalExecutor`; worker processes and Ray
    evaluate in the workers, so it is for the in-process case only). ``ray``: a
    :class:`~magslam_warp.sweep.ray_executor.RayExecutor`.

    Raises:
        MagslamError: an unknown kind, a bad device list, ``--workers`` with Ray, ``--address``
            without it, ``ray`` without Ray installed, or an unknown ``--overlap``.
    """
    overlap = overlap_flag(overlap)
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
    return LocalExecutor(engine, overlap)
