"""run_batch: split runs into chunks that fit the device, run each chunk, gather the results.

Every run's state is independent of the others (its own slot of every array, random numbers
from its own seed), the grid depends only on the recording and the configuration, and kernels
never mix runs, so a run gives bit-identical results alone or inside any batch. Forks share a
chunk with their parents (the whole fork tree moves together).

Chunks that together fit the memory budget run at the same time (a *wave*): on a GPU each
chunk's engine has its own CUDA stream and the engines are stepped in turn, entry by entry, so
the device overlaps their graphs. This mattered where a chunk was capped by int32 indices over
all its maps' cells rather than by memory (the per-particle-map design: 17-33 runs of a real log a
chunk, a few percent of an H100's threads); every map array now holds a map a row
(:func:`max_runs_per_chunk`), so a chunk is as large as the memory budget allows in both designs
and waves form only where a fork tree or the runs' count splits the budget.
On the CPU a wave is one chunk (one thread runs every kernel; more engines alive would only
take memory).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections import defaultdict

import warp as wp

from magslam_warp.devices import available_host_memory, resolve_device
from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.engine import DEFAULT_SNAPSHOT_ITERATIONS, Engine, bytes_per_run, storage_grids
from magslam_warp.engine.runs import RunResult, RunSpec, fork_root, resolve_runs
from magslam_warp.engine.state import check_row_bytes
from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording

CPU_MEMORY_FRACTION = 0.25
"""Fraction of the host memory available now (``MemAvailable``) a chunk may use on the CPU, where the
engine's arrays are host memory (a fork tree of a real log with per-particle maps takes several GB)."""

CUDA_FREE_FRACTION = 0.6
"""Fraction of the free device memory a chunk may use on CUDA."""


def default_max_bytes(device: str) -> int:
    """Chunk budget: a fraction of the free memory of the device (on the CPU: of the host's available memory)."""
    d = wp.get_device(device)
    if d.is_cuda:
        return int(d.free_memory * CUDA_FREE_FRACTION)
    return int(available_host_memory() * CPU_MEMORY_FRACTION)


MAX_ELEMENTS = 2**31 - 1
"""Most elements along one axis of a Warp array (Warp's shapes and kernel indices are int32; the
byte offset of an element is 64-bit): here, most map rows of one engine."""


def max_runs_per_chunk(recording: Recording, config: FilterConfig, device=None) -> int:
    """Most runs one engine may hold.

    Every map array holds a map a row ((runs x maps per run, cells); the magnetic maps (maps, Hm,
    Wm)), and every kernel indexes a row and a cell within it, never one index over all maps (which
    wrapped at 2^31 cells: 17-33 real-log runs a chunk with a map per particle, 873 of
    hallway-elevator in the paper's design, before 2026-12-15's session 9). What stays int32 is the
    number of rows, so a chunk holds up to :data:`MAX_ELEMENTS` maps: the memory budget binds
    first on any device.

    Raises:
        MagslamError: Where one map row of the grid is over what an int32 stride reaches
            (:func:`~magslam_warp.engine.state.check_row_bytes`).
    """
    grid, _ = storage_grids(recording, config, device)
    check_row_bytes(grid)
    return max(1, MAX_ELEMENTS // config.maps_per_run)


def plan_chunks(groups: list[list[int]], per_run: int, max_bytes: int,
                max_runs: int | None = None) -> list[list[int]]:
    """Pack fork trees (lists of run indices) into chunks of at most ``max_bytes`` (and
    ``max_runs`` runs), in order."""
    chunks: list[list[int]] = []
    current: list[int] = []
    limit = len(sum(groups, [])) if max_runs is None else int(max_runs)
    for group in groups:
        if len(group) * per_run > max_bytes:
            raise MagslamError(f"a fork tree of {len(group)} run(s) needs {len(group) * per_run} bytes, "
                               f"over the chunk budget of {max_bytes} bytes")
        if len(group) > limit:
            raise MagslamError(f"a fork tree of {len(group)} run(s) holds more maps than one engine can index "
                               f"(at most {limit} runs of this grid)")
        if current and ((len(current) + len(group)) * per_run > max_bytes or len(current) + len(group) > limit):
            chunks.append(current)
            current = []
        current = current + group
    if current:
        chunks.append(current)
    return chunks


def plan_waves(chunks: list[list[int]], per_run: int, max_bytes: int, concurrent: bool) -> list[list[list[int]]]:
    """Group consecutive chunks into waves whose runs together take at most ``max_bytes``
    (``concurrent`` False: one chunk a wave)."""
    waves: list[list[list[int]]] = []
    for chunk in chunks:
        if (concurrent and waves
                and (sum(len(c) for c in waves[-1]) + len(chunk)) * per_run <= max_bytes):
            waves[-1].append(chunk)
        else:
            waves.append([chunk])
    return waves


def run_batch(recording: Recording, config: FilterConfig, runs: list[RunSpec], *, device: str = "auto",
              max_bytes: int | None = None, progress=None, keep_maps: bool = False,
              snapshot_iterations=DEFAULT_SNAPSHOT_ITERATIONS, concurrent: bool | None = None) -> list[RunResult]:
    """Run every RunSpec on ``recording`` and return one RunResult per run, in order.

    Args:
        recording: The recording.
        config: Filter configuration.
        runs: The runs; ``fork_of`` indexes this list.
        device: ``"auto"``, ``"cpu"`` or ``"cuda:N"``.
        max_bytes: Device memory per chunk [bytes]; default :func:`default_max_bytes`.
        progress: Called as ``progress(done, total)`` in units of run-entries (schedule entries
            times runs) as chunks advance; never reads device values.
        keep_maps: Return the final occupancy and magnetic maps.
        snapshot_iterations: Iterations after each hijack whose particles are returned.
        concurrent: Run chunks that fit the budget together at the same time (see the module
            docstring); default: on CUDA devices. The results are the same either way.

    Raises:
        MagslamError: For a bad run, device or configuration, or a fork tree over the budget.
    """
    runs = list(runs)
    if not runs:
        return []
    resolved = resolve_runs(recording, runs)
    dev = resolve_device(device)
    budget = default_max_bytes(dev) if max_bytes is None else int(max_bytes)
    entries = max(r.schedule.size for r in resolved)
    per_run = bytes_per_run(recording, config, entries, snapshot_iterations, device=dev)
    trees: dict[int, list[int]] = defaultdict(list)
    for i in range(len(resolved)):
        trees[fork_root(resolved, i)].append(i)
    groups = [sorted(g) for _, g in sorted(trees.items(), key=lambda kv: min(kv[1]))]
    total = sum(r.schedule.size for r in resolved)
    done = 0
    results: list[RunResult | None] = [None] * len(runs)
    chunks = plan_chunks(groups, per_run, budget, max_runs_per_chunk(recording, config, dev))
    cuda = wp.get_device(dev).is_cuda
    for wave in plan_waves(chunks, per_run, budget, cuda if concurrent is None else bool(concurrent)):
        # one stream per engine where several run at once on a GPU (none needed alone or on the CPU)
        streams = [wp.Stream(dev) if cuda and len(wave) > 1 else None for _ in wave]
        engines = []
        for chunk, stream in zip(wave, streams):
            local = {g: n for n, g in enumerate(chunk)}
            specs = []
            for g in chunk:
                spec = resolved[g].spec
                if spec.fork_of is not None:
                    spec = _with_parent(spec, local[spec.fork_of])
                specs.append(spec)
            with _on(stream):
                engines.append(Engine(recording, config, specs, device=dev, snapshot_iterations=snapshot_iterations,
                                      keep_maps=keep_maps))
        wave_entries = sum(resolved[g].schedule.size for chunk in wave for g in chunk)

        def report(step, steps, base=done, n=wave_entries):
            if progress is not None:
                progress(base + int(round(n * step / steps)), total)

        if len(engines) == 1:
            outputs = [engines[0].run(report)]
        else:
            steps = max(e.entries for e in engines)
            every = max(1, steps // 100)
            for step in range(steps):          # entry by entry, every engine in turn
                for engine, stream in zip(engines, streams):
                    if engine.entry_index < engine.entries:
                        with _on(stream):
                            engine.step()
                if (step + 1) % every == 0 or step + 1 == steps:
                    report(step + 1, steps)
            outputs = []
            for engine, stream in zip(engines, streams):
                with _on(stream):
                    outputs.append(engine.results())
        for chunk, out in zip(wave, outputs):
            for g, result in zip(chunk, out):
                result.spec = runs[g]
                results[g] = result
        done += wave_entries
        del engines
    return results  # type: ignore[return-value]


def _on(stream):
    """The stream's scope (None: the device's current stream)."""
    return contextlib.nullcontext() if stream is None else wp.ScopedStream(stream)


def _with_parent(spec: RunSpec, parent: int) -> RunSpec:
    return dataclasses.replace(spec, fork_of=parent)
