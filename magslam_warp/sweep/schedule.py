"""How many engine runs go into one sweep batch: as many as the device and the host hold.

A batch is one :func:`magslam_warp.engine.run_batch` call (one recording; its modes and seeds).
Bigger batches fill the GPU: a step of 64 runs x 200 particles is latency, not work (the filter
step costs about the same from 1 to 100 runs, BENCHMARKS.md), so the sweep packs as many runs as
memory allows instead of a fixed count. Two budgets bound a batch:

* **device**: :func:`magslam_warp.engine.bytes_per_run` (the engine's own count of its arrays for
  one run of this recording) against the fraction of the device's free memory that ``run_batch``
  allows a chunk (``engine.batch.default_max_bytes``). On the CPU the engine's state is host
  memory, chunked by ``run_batch`` itself, so only the host budget applies.
* **host**: a finished batch's results are host arrays (the final occupancy and magnetic maps of
  every run, its trajectory and particle snapshots; :func:`host_bytes_per_run`) until the batch
  is evaluated, and with evaluation overlapped with the next batch two batches are alive at once
  (:data:`LIVE_BATCHES`). They may take :data:`HOST_FRACTION` of the memory available now
  (``MemAvailable``), shared among the worker processes of this machine.

With several workers, a recording's runs are also split into at least one batch per worker, so
that every worker gets a share (on the CPU the batch size does not change the speed, but idle
workers do).

Where the sweep's process has no device of the class the batches run on (a Ray driver without a
GPU whose tasks go to GPU workers), it does not size them: a batch's grid depends on the
odometry's signs as the batches' device class decides them (:mod:`magslam_warp.engine.odometry_sign`;
for a log without signs, a scoring of every scan pair), its memory on the worker's device and host.
The sweep then gives each task a share of a recording's runs (:func:`worker_shares`), and the
worker cuts its share into the batches that its own device and host hold, with :func:`batch_size`
there (:func:`magslam_warp.sweep.tasks.run_task`), scoring the signs once on its device, as its
engine does anyway.

Whatever the batch size, a run's numbers are the same (the engine makes every run independent of
its batch), so the size changes the speed and the memory, never a record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.devices import available_host_memory
from magslam_warp.recording import Recording

HOST_FRACTION = 0.25
"""Share of the host's available memory that the live batches' results may take."""

LIVE_BATCHES = 2
"""Batches whose results are on the host at once: one being evaluated, one just finished."""

STAND_IN_BATCH_RUNS = 64
"""Runs per batch when the filter configuration is not the engine's ``FilterConfig`` (a stand-in
engine's, in tests): there is no memory model to size from."""


def host_bytes_per_run(recording: Recording, flt, snapshot_iterations=None, device=None) -> int:
    """Host memory [bytes] one run's results take from the end of its batch to its evaluation.

    Mirrors ``Engine.results`` with ``keep_maps``: the batch-wide copies it makes first (occupancy
    float32, magnetic sums and counts, per-entry logs, snapshots), then the run's own occupancy and
    magnetic map (float32), trajectory (float64 x 3), ESS and spread (float64) and relocalisation
    flags, and its snapshots (float32 x 3 per particle slot). The run's maps are views of the
    batch-wide copies since 2026-12-15, and a sweep's non-figure runs get back only their maps'
    occupied cells (1 bit a cell: ``RunSpec.occupied_above``); both are still counted, so the
    estimate is an upper bound and the batch sizes (and with them the schedule) stay as they were.
    ``device``: the engine's (its grid; None: the CPU's).
    """
    from magslam_warp.engine import grids_for
    from magslam_warp.engine.engine import DEFAULT_SNAPSHOT_ITERATIONS
    from magslam_warp.kernels.tiles import padded

    grid, mag_grid = grids_for(recording, flt, device)
    iterations = DEFAULT_SNAPSHOT_ITERATIONS if snapshot_iterations is None else tuple(snapshot_iterations)
    entries = int(recording.step_count)
    hijacks = int(np.count_nonzero(recording.hijack[1:])) + 1
    snapshot_bytes = hijacks * len(iterations) * padded(flt.hijack_particle_count) * 12
    batch_copies = grid.cells * 4 + mag_grid.cells * 8 + entries * (12 + 4 + 4 + 4) + snapshot_bytes
    own = grid.cells * 4 + mag_grid.cells * 4 + entries * (24 + 8 + 8 + 1) + snapshot_bytes
    return int(batch_copies + own)


@dataclass(frozen=True)
class BatchSize:
    """A batch size and where it came from.

    Attributes:
        runs: Engine runs per batch (>= 1).
        device_bytes_per_run: The engine's device bytes per run (0 when not asked).
        host_bytes_per_run: Host bytes per run (:func:`host_bytes_per_run`).
        limit: ``"option"`` (``--batch-runs``), ``"device"``, ``"host"`` or ``"workers"``: what
            set ``runs`` (``"stand-in"``: :data:`STAND_IN_BATCH_RUNS`, no memory model to size from;
            ``"worker"``: a share of the runs that the worker sizes, :func:`worker_shares`).
    """

    runs: int
    device_bytes_per_run: int
    host_bytes_per_run: int
    limit: str


def worker_shares(plan_runs: int, slots: float | None = None) -> BatchSize:
    """Runs per task where the workers size the engine batches themselves
    (:attr:`~magslam_warp.sweep.tasks.SweepTask.sized_by_worker`): a recording's runs split
    evenly over the ``slots`` devices that run tasks at once (a Ray cluster's GPUs; None or
    fewer than one: one), with no memory model here: each worker cuts its share into the batches
    its device and host hold (:func:`batch_size` there)."""
    shares = max(1, int(slots or 1))
    return BatchSize(max(1, -(-int(plan_runs) // shares)), 0, 0, "worker")


def batch_size(recording: Recording, config, *, devices: list[str] | None = None, workers: int = 1,
               host_bytes: int | None = None, plan_runs: int | None = None) -> BatchSize:
    """The runs per batch for ``recording`` under ``config`` (see the module docstring).

    Args:
        recording: The recording of the batch.
        config: The sweep configuration; an explicit ``config.batch_runs`` wins.
        devices: Warp devices the batches run on (default: ``config.device`` resolved here); a
            batch must fit the one with the least free memory.
        workers: Worker processes on this machine that hold batches at the same time.
        host_bytes: Available host memory [bytes] (default :func:`available_host_memory`).
        plan_runs: Engine runs planned for the recording; with ``workers`` > 1 a batch holds at
            most ``ceil(plan_runs / workers)`` of them.
    """
    if config.batch_runs is not None:
        return BatchSize(int(config.batch_runs), 0, 0, "option")
    from magslam_warp.devices import resolve_device
    from magslam_warp.engine import FilterConfig, bytes_per_run
    from magslam_warp.engine.batch import default_max_bytes

    if not isinstance(config.filter, FilterConfig):
        return BatchSize(STAND_IN_BATCH_RUNS, 0, 0, "stand-in")

    workers = max(1, int(workers))
    names = devices if devices is not None else [resolve_device(config.device)]
    per_host = host_bytes_per_run(recording, config.filter, device=names[0])
    host = available_host_memory() if host_bytes is None else int(host_bytes)
    runs_host = max(1, int(host * HOST_FRACTION) // (LIVE_BATCHES * workers * per_host))
    cuda = [d for d in names if str(d).startswith("cuda")]
    size = BatchSize(runs_host, 0, per_host, "host")
    if cuda:
        per_device = bytes_per_run(recording, config.filter, device=cuda[0])
        sharing = max(1, -(-workers // len(set(cuda))))       # workers on the busiest GPU
        budget = min(default_max_bytes(d) for d in set(cuda)) // sharing
        runs_device = max(1, budget // per_device)
        size = BatchSize(min(runs_device, runs_host), per_device, per_host,
                         "device" if runs_device <= runs_host else "host")
    share = worker_shares(plan_runs, workers).runs if plan_runs else size.runs
    if workers > 1 and share < size.runs:
        size = BatchSize(share, size.device_bytes_per_run, per_host, "workers")
    return size
