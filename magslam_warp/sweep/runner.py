"""run_sweep: plan a sweep, run its batches, evaluate them and fill the results store.

Records are written as each batch finishes (its curve files first, then its record lines in one
write and one fsync), so a sweep
that stops part-way (a crash, Ctrl-C, a killed job) loses at most the batch in flight;
``resume=True`` skips every run that has a record and runs only the others. The engine makes a
run's random numbers depend only on its seed (not on its batch), so a resumed sweep gives the
same records as an uninterrupted one (up to ``elapsed_s``).

With an executor that overlaps (:meth:`LocalExecutor.overlaps`: on a CUDA device by default,
``--overlap``), batch k's evaluation and writes run in one background thread
(:class:`BatchWriter`) while batch k + 1 runs on the device; the store gets the same files and
lines in the same order as in turn, and a failure of that thread ends the sweep with its own
exception, in the calling thread, once the batch that ran meanwhile is back (no further batch
starts). The last batch, which no batch hides, is evaluated over the idle cores in forked processes
(:func:`evaluate_forked`), and the recordings are planned in forked processes on a CUDA device
(:func:`plan_recordings`).
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import sys
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import warp as wp

import magslam_warp
from magslam_warp.devices import cuda_device_count, device_class, device_name, resolve_device
from magslam_warp.engine import FilterConfig
from magslam_warp.engine import odometry_sign
from magslam_warp.engine.odometry_sign import motion_recording
from magslam_warp.errors import MagslamError
from magslam_warp.io import load_recording
from magslam_warp.io.reference import with_reference
from magslam_warp.recording import Recording
from magslam_warp.report.tables import relocalization_curve
from magslam_warp.sweep import tasks as tasks_mod
from magslam_warp.sweep.executors import LocalExecutor
from magslam_warp.sweep.tasks import SweepTask, TaskOutput, make_tasks, reference_path
from magslam_warp.sweep.plan import (RecordingPlan, RecordingSource, SweepConfig, discover_recordings,
                                     plan_recording)
from magslam_warp.sweep.schedule import batch_size, worker_shares
from magslam_warp.sweep.store import STORE_FORMAT, ResultsStore

# progress(runs done, runs planned, tasks=(tasks done, tasks planned)); tasks count this call's batches
Progress = Callable[..., None]


@dataclass(frozen=True)
class SummaryRow:
    """Per recording and mode: runs, loop-closure rate, median iterations to relocalize.

    ``median_iterations`` is the report's: the Kaplan-Meier median with never-relocalized runs
    censored at their budget (:func:`magslam_warp.report.tables.relocalization_curve`); None when
    fewer than half of the runs relocalized (or none had a reference).
    """

    recording: str
    mode: str
    runs: int
    evaluated: int
    closed: int
    median_iterations: float | None

    @property
    def closure_rate(self) -> float | None:
        return self.closed / self.evaluated if self.evaluated else None


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes:
        out_dir: The results store.
        records: Every record in the store (resumed ones included), in write order.
        new_runs: Records written by this call.
        skipped_runs: Planned runs that already had a record (resume).
        plans: The plan per recording.
        recordings: name -> the recording as the sweep read it (the report takes them from
            here instead of reading every file again).
    """

    out_dir: Path
    records: list[dict]
    new_runs: int
    skipped_runs: int
    plans: list[RecordingPlan]
    recordings: dict[str, Recording] = field(default_factory=dict)

    def summary(self) -> list[SummaryRow]:
        """One row per (recording, mode), in plan order."""
        rows = []
        for plan in self.plans:
            for mode in dict.fromkeys(f.mode for f in plan.families):
                recs = [r for r in self.records if r["recording"] == plan.source.name and r["mode"] == mode]
                evald = [r for r in recs if r.get("loop_closed") is not None]
                closed = [r for r in evald if r["loop_closed"]]
                med = relocalization_curve(evald).median
                rows.append(SummaryRow(plan.source.name, mode, len(recs), len(evald), len(closed),
                                       med if np.isfinite(med) else None))
        return rows


class BatchWriter:
    """Turns each finished batch into records and writes them, batch after batch, in order.

    A job is a callable that returns a batch's :class:`TaskOutput` (its evaluation, or an output
    a worker process already evaluated); ``write`` puts one output into the store. Inline
    (``background=False``) :meth:`put` runs both at once. In the background one thread runs them
    while the caller goes on to the next batch: :meth:`put` first waits for the previous job, so
    at most one batch is being evaluated and written while the next one runs (with the batch just
    finished, two batches' results are on the host at once:
    :data:`magslam_warp.sweep.schedule.LIVE_BATCHES` sizes the batches for that), and the store
    gets the same writes in the same order as inline. An exception of a job is raised again, the
    same object, by the next :meth:`put` (once the batch that ran meanwhile is back: no other
    batch starts) or by :meth:`close`; a job that is running when the caller fails (an engine
    error, Ctrl-C) is let finish first, so a batch is never half-written when the store is closed.

    Args:
        write: Puts one output into the store.
        background: Run the jobs in a background thread.
    """

    def __init__(self, write: Callable[[TaskOutput], None], background: bool):
        self._write = write
        self._background = background
        self._pending: Future | None = None
        self._thread: threading.Thread | None = None

    def _run(self, job: Callable[[], TaskOutput], future: Future) -> None:
        try:
            self._write(job())
        except BaseException as exc:           # handed to the caller's thread
            future.set_exception(exc)
        else:
            future.set_result(None)

    def _wait(self) -> None:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()                    # the job's own exception, re-raised here

    def _start(self, job: Callable[[], TaskOutput]) -> None:
        """Run ``job`` in a new thread, tracked only once it runs: an interrupt before that (Ctrl-C
        in this call) leaves nothing to wait for, where a future with no thread would be waited
        for for ever."""
        future = Future()
        thread = threading.Thread(target=self._run, args=(job, future), name="magslam-evaluate", daemon=True)
        try:
            thread.start()
        finally:
            if thread.ident is not None:        # started (even if interrupted right after)
                self._pending, self._thread = future, thread

    def put(self, job: Callable[[], TaskOutput]) -> None:
        """Evaluate and write one batch (in the background: once the previous one is written)."""
        if not self._background:
            self._write(job())
            return
        self._wait()
        self._start(job)

    def put_last(self, job: Callable[[], TaskOutput]) -> None:
        """Evaluate and write the last batch in the caller's thread, once the previous one is
        written: no batch runs beside it to hide it behind, and the caller's thread, alone then,
        may fork (:func:`evaluate_forked`)."""
        self._wait()
        self._write(job())

    def close(self, raise_errors: bool = True) -> None:
        """Wait for the last job; raise its exception when ``raise_errors``."""
        try:
            self._wait()
        except BaseException:
            if raise_errors:
                raise

    def __enter__(self) -> "BatchWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(raise_errors=exc_type is None)   # an exception already on its way wins


def default_loader(source: RecordingSource) -> Recording:
    """Load a recording with :func:`magslam_warp.io.load_recording`; a log without poses of its own
    takes the reference poses kept beside it (:func:`magslam_warp.io.reference.with_reference`)."""
    return with_reference(load_recording(source.path, format=source.format), source.path)


def software_versions() -> dict:
    """Versions of magslam-warp, warp, numpy and python, and the platform."""
    warp_version = getattr(wp.config, "version", None) or getattr(wp, "__version__", None)
    return {"magslam_warp": magslam_warp.__version__, "warp": warp_version, "numpy": np.__version__,
            "python": sys.version.split()[0], "platform": platform.platform()}


def store_config(config: SweepConfig, plans: list[RecordingPlan], recordings: dict[str, Recording],
                 executor: dict | None = None) -> dict:
    """The config.json object of a sweep (``executor``: what the executor says of itself, its
    ``device_class`` moved to the top level, where ``--resume`` compares it)."""
    recs = []
    for plan in plans:
        rec = recordings[plan.source.name]
        recs.append({"name": plan.source.name, "path": plan.source.path, "format": plan.source.format,
                     "sha256": plan.source.sha256, "steps": rec.step_count, "pose_kind": rec.pose_kind,
                     "hijack_kind": plan.hijack_kind, "note": plan.note,
                     "hijack_points": [{"index": p.index, "kind": p.kind, "step": p.step, "entry": p.entry,
                                        "gap": p.gap, **({"score": p.score} if p.score else {})}
                                       for p in plan.points]})
    sweep = config.to_json()
    # top-level copies of the keys a reader wants first (the report reads these)
    mirrors = {k: sweep[k] for k in ("filter", "thresholds", "hijack_gap", "reloc_budget", "modes", "seeds")}
    executor = dict(executor or {"kind": "local", "workers": 0})
    dev_class = executor.pop("device_class", None) or device_class(config.device)
    return {"format": STORE_FORMAT, "sweep": sweep, **mirrors, "recordings": recs, "device_class": dev_class,
            "software": software_versions(),
            "device": {"requested": config.device, "name": device_name(config.device)},
            "executor": executor,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def run_sweep(config: SweepConfig, paths: Sequence[str | os.PathLike], *, resume: bool = False,
              progress: Progress | None = None, executor: Any = None,
              load: Callable[[RecordingSource], Recording] | None = None) -> SweepResult:
    """Run every planned run of the recordings in ``paths`` that has no record yet.

    Args:
        config: The sweep configuration (``config.out_dir`` is the results store).
        paths: Recording files or folders (see :func:`discover_recordings`).
        resume: Continue the sweep already in ``out_dir`` (its config must match).
        progress: Called with (records done, records planned, tasks=(batches done, batches to run))
            at the start and after each batch is written (from the background thread of
            :class:`BatchWriter` when the executor overlaps batches).
        executor: Runs the tasks (default :class:`LocalExecutor`; see :func:`make_executor`).
        load: Reads a recording (default :func:`default_loader`).

    Raises:
        MagslamError: bad input, a store that refuses (see :meth:`ResultsStore.open`), or a
            sweep with no runs at all.
    """
    sources = discover_recordings(paths)
    return run_sources(config, sources, resume=resume, progress=progress, executor=executor, load=load)


def run_sources(config: SweepConfig, sources: Sequence[RecordingSource], *, resume: bool = False,
                progress: Progress | None = None, executor: Any = None,
                load: Callable[[RecordingSource], Recording] | None = None) -> SweepResult:
    """:func:`run_sweep` for already discovered recordings."""
    load = load or default_loader
    executor = executor or LocalExecutor()
    start = getattr(executor, "start", None)
    if start is not None:                # worker processes start up while the recordings are read and planned
        start()
    try:
        return _run_started(config, sources, resume, progress, executor, load)
    finally:
        close = getattr(executor, "close", None)
        if close is not None:
            close()


def _run_started(config, sources, resume, progress, executor, load) -> SweepResult:
    """:func:`run_sources` once the executor has started (its arguments, in order)."""
    recordings = {s.name: load(s) for s in sources}
    plans = plan_recordings(sources, recordings, config)
    total = sum(len(p.run_ids) for p in plans)
    if total == 0:
        raise MagslamError("sweep: no runs planned (" + "; ".join(
            f"{p.source.path}: {p.note}" for p in plans if p.note) + ")")
    describe = getattr(executor, "describe", None)
    described = describe(config) if describe else None
    store = ResultsStore.open(config.out_dir, store_config(config, plans, recordings, described), resume=resume)
    try:
        planned = {i for p in plans for i in p.run_ids}
        done = store.done & planned
        skipped = len(done)
        for plan in plans:
            name = f"mag_profile/{plan.source.name}"
            if not (store.root / "figdata" / f"{name}.npz").exists():
                arrays, meta = magnetic_profile(recordings[plan.source.name])
                store.write_figdata(name, arrays, {**meta, "recording": plan.source.name})
        described = described or {}
        scorer = signs_device(config, described)
        if scorer is not None and isinstance(config.filter, FilterConfig):
            wanted = [recordings[p.source.name] for p in plans if p.families]
            if scorer == "cpu":         # the cores are idle until the first batch: score in pieces on all of them
                score_signs_forked(wanted, config.filter, os.cpu_count() or 1)
            for recording in wanted:    # once here, not in every worker: the scores travel with the recording
                motion_recording(recording, config.filter, scorer)
        # where this process has no device of the batches' class, the workers size them (sizing here
        # would decide every recording's odometry signs on this CPU, for another device class)
        deferred = scorer is None and isinstance(config.filter, FilterConfig) and config.batch_runs is None
        sizes = {p.source.name: (worker_shares(sum(len(f.runs) for f in p.families), described.get("gpus"))
                                 if deferred else
                                 batch_size(recordings[p.source.name], config, devices=described.get("devices"),
                                            workers=described.get("workers") or 1,
                                            plan_runs=sum(len(f.runs) for f in p.families)))
                 for p in plans if p.families}
        tasks = [t for p in plans if p.families
                 for t in make_tasks(p, config, done, sizes[p.source.name].runs, sized_by_worker=deferred,
                                     node_tasks=int(described.get("gpus_per_node") or 1))]
        if progress:
            progress(len(done), total, tasks=(0, len(tasks)))
        counts = {"new": 0, "finished": 0}

        def write(output: TaskOutput) -> None:
            """A finished batch into the store: figure data, every curve file, then its record
            lines in one write (:meth:`ResultsStore.append_many`); progress after it."""
            for name, (arrays, meta) in output.figdata.items():
                store.write_figdata(name, arrays, meta)
            known = store.done
            fresh = [rec for rec in output.records if rec["run_id"] not in known]
            for rec in fresh:
                store.write_curve(rec["run_id"], output.curves[rec["run_id"]])
            store.append_many(fresh)
            done.update(rec["run_id"] for rec in fresh)
            counts["new"] += len(fresh)
            counts["finished"] += 1
            if progress:
                progress(len(done), total, tasks=(counts["finished"], len(tasks)))

        by_path = {s.path: recordings[s.name] for s in sources}
        overlaps = getattr(executor, "overlaps", None)
        background = bool(overlaps is not None and overlaps(config))
        with BatchWriter(write, background=background) as writer:
            if background:      # engine batches here, each one's evaluation and writes beside the next
                batches = executor.batches(tasks, lambda s: by_path[s.path])
                for k, (t, r, b) in enumerate(batches):      # each next item runs the next engine batch
                    if k < len(tasks) - 1:
                        writer.put(lambda t=t, r=r, b=b: tasks_mod.evaluate_task(t, r, b))
                    else:       # the last: nothing left to hide it behind, so over the idle cores
                        writer.put_last(lambda t=t, r=r, b=b: evaluate_forked(t, r, b))
            else:               # evaluated outputs (in this process or in the executor's workers)
                for output in executor.map(tasks, lambda s: by_path[s.path]):
                    writer.put(lambda o=output: o)
        new = counts["new"]
        return SweepResult(store.root, store.records, new, skipped, plans, recordings)
    except BaseException:
        store.discard()     # a store this call made that got no record is removed again
        raise
    finally:
        store.close()


def signs_device(config: SweepConfig, described: dict) -> str | None:
    """The device on which the sweep scores its recordings' odometry signs before the first batch
    (:mod:`magslam_warp.engine.odometry_sign`), or None where this process has no device of the
    class its batches run on (a Ray driver without a GPU; each GPU task then scores on its own).

    The scores are kept with each recording and travel with it to the worker processes and Ray
    tasks, so a CPU sweep of many workers scores a recording once instead of once per worker, and a
    GPU sweep scores on the GPU.
    """
    if (described.get("device_class") or device_class(config.device)) == "cpu":
        return "cpu"
    devices = described.get("devices") or [config.device]
    try:
        device = resolve_device(str(devices[0]))
    except MagslamError:
        return None
    return device if device.startswith("cuda") and cuda_device_count() else None


def score_signs_forked(recordings: Sequence[Recording], flt: FilterConfig, workers: int) -> bool:
    """Score the odometry signs of every recording that needs it (:func:`odometry_sign.needs_scores`)
    on the CPU, its steps in pieces spread over up to ``workers`` processes forked from this one
    (:func:`forked_map`), and keep the scores with each recording: the same scores as one process
    computes (each piece's threads do the same arithmetic), in a 1/``workers`` of its time (2.8 s
    of one core for freiburg-079; minutes for a long 40 Hz log). Returns False where nothing was
    forked (nothing to score, one core, or :func:`forked_map` cannot fork): the caller's
    :func:`motion_recording` then scores in turn."""
    todo = [r for r in recordings if odometry_sign.needs_scores(r, flt)]
    if not todo or workers < 2:
        return False
    increments = [np.ascontiguousarray(r.odometry_increments(), np.float32) for r in todo]
    items = [(k, a, b) for k, r in enumerate(todo) for a, b in odometry_sign.step_pieces(r, workers)]
    odometry_sign.piece_scores(todo[0], 1, 2, "cpu", increments[0])      # the kernel loaded before the fork
    pieces = forked_map(lambda shared, item: odometry_sign.piece_scores(shared[0][item[0]], item[1], item[2], "cpu",
                                                                        shared[1][item[0]]),
                        (todo, increments), items, workers)
    if pieces is None:
        return False
    best = [np.zeros((r.step_count, 2), np.float64) for r in todo]
    for (k, a, b), piece in zip(items, pieces):
        best[k][a:b] = piece
    for r, scores in zip(todo, best):
        odometry_sign.keep_scores(r, scores, "cpu")
    return True


_FORKED: tuple | None = None        # (function, shared) that the processes of forked_map read


def _forked_call(item):
    fn, shared = _FORKED
    try:
        return True, fn(shared, item)
    except Exception as exc:              # handed back: the parent raises the first in item order
        return False, exc


def forked_map(fn: Callable[[Any, Any], Any], shared: Any, items: Sequence, workers: int) -> list | None:
    """``[fn(shared, item) for item in items]`` in up to ``workers`` processes forked from this one,
    or None where the caller must work in turn instead.

    The processes read ``fn`` and ``shared`` from this process's memory (only the items go out and
    the values come back). None where fewer than two processes would run, fork is not available,
    another thread of this process is running (a fork copies only the calling thread, and with it
    any lock another thread holds), or a process died (killed for memory, a crash): the pool used
    notices a dead worker, where ``multiprocessing.Pool`` replaces it and waits for ever for the
    task it held, and with the fork context it starts every worker before its manager thread, so
    no fork happens beside a thread. An error of ``fn`` is raised as in turn: the first in item order.
    """
    global _FORKED
    import multiprocessing as mp

    workers = min(len(items), int(workers))
    if workers < 2 or "fork" not in mp.get_all_start_methods() or threading.active_count() > 1:
        return None
    _FORKED = (fn, shared)
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"))
    try:
        outcomes = list(pool.map(_forked_call, items))
    except BrokenProcessPool:
        outcomes = None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _FORKED = None
    if outcomes is None:
        return None
    for ok, value in outcomes:
        if not ok:
            raise value
    return [value for _, value in outcomes]


def _read_only(plan: RecordingPlan) -> RecordingPlan:
    """The plan's shared schedules and flags read-only again, as :func:`plan_recording` leaves
    them (an unpickled array is writeable)."""
    for fam in plan.families:
        for run in fam.runs:
            for a in (run.schedule, run.hijack):
                if isinstance(a, np.ndarray):
                    a.flags.writeable = False
    return plan


def plan_recordings(sources: Sequence[RecordingSource], recordings: dict[str, Recording],
                    config: SweepConfig, workers: int | None = None) -> list[RecordingPlan]:
    """:func:`plan_recording` of every source, in order; several at once in forked processes.

    The solvable rule's replay and scoring (about a second of NumPy a recording) is the host's
    work before the first batch can start; with more than one recording the recordings are
    planned in up to ``workers`` processes forked from this one (they read the recordings from its
    memory; nothing is sent but the plans back, ~0.2 MB a recording at 100 seeds, and a pool
    starts in ~50 ms). Default: the CPU cores for a sweep on a CUDA device, whose cores are
    otherwise idle then; in turn on the CPU device, whose cores are the engine's (and its worker
    processes start up meanwhile).
    A plan is a pure function of the recording and the configuration, so the plans are the same
    either way (``tests/test_sweep_overlap.py``). In turn where :func:`forked_map` cannot fork or a
    planning process died. An error of a plan is raised as in turn: the first in source order.
    """
    if workers is None:
        workers = (os.cpu_count() or 1) if device_class(config.device) == "cuda" else 1
    plans = forked_map(lambda config_, s: plan_recording(s, recordings[s.name], config_), config,
                       list(sources), workers)
    if plans is None:
        return [plan_recording(s, recordings[s.name], config) for s in sources]
    return [_read_only(plan) for plan in plans]


FORK_MIN_RECORDS = 64
"""Fewest records of a batch worth evaluating in forked processes: a pool starts in ~50 ms, about
what 15 records take to evaluate in turn (3.9 ms a record, BENCHMARKS.md)."""


def family_parts(task: SweepTask, parts: int) -> list[range]:
    """``task.families`` cut into at most ``parts`` consecutive ranges of about equal run counts
    (a family's evaluation costs about its run count), none empty."""
    weights = np.array([max(1, len(f.runs)) for f in task.families], float)
    parts = max(1, min(int(parts), len(weights)))
    if parts == 1:
        return [range(len(weights))]
    cuts = np.searchsorted(np.cumsum(weights), weights.sum() * np.arange(1, parts) / parts, side="left") + 1
    edges = np.unique(np.clip(np.concatenate(([0], cuts, [len(weights)])), 0, len(weights)))
    return [range(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def evaluate_forked(task: SweepTask, recording: Recording, batch: tasks_mod.EngineBatch,
                    workers: int | None = None) -> TaskOutput:
    """:func:`tasks.evaluate_task` of one batch, its families split over ``workers`` processes
    forked from this one (default: the CPU cores).

    For the sweep's last batch, which no later batch hides (BENCHMARKS.md: ~2 s of an H100
    sweep's critical path in turn, 3.9 ms a record): the forked processes read the batch's results
    from this process's memory (nothing is sent but the records, curves and figure data back), and
    each family's records depend only on its own runs, so the output is the one in turn, record
    for record (``tests/test_sweep_overlap.py``). In turn where the batch has fewer than
    :data:`FORK_MIN_RECORDS` runs, :func:`forked_map` cannot fork, or an evaluating process died.
    An error is raised as in turn: the first in family order.
    """
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    parts = family_parts(task, workers)
    t0 = time.perf_counter()
    outputs = None
    if len(batch.results) >= FORK_MIN_RECORDS:
        outputs = forked_map(lambda shared, which: tasks_mod.evaluate_families(*shared, which),
                             (task, recording, batch), parts, len(parts))
    if outputs is None:
        return tasks_mod.evaluate_task(task, recording, batch)
    return tasks_mod.join_outputs(task, outputs, batch, time.perf_counter() - t0)


def magnetic_profile(recording: Recording) -> tuple[dict[str, np.ndarray], dict]:
    """Fig. 2 data: planar magnitude sqrt(Bx^2 + By^2) [sensor units] along the reference path.

    ``s_m`` is the distance along the poses (hijack jumps not counted), or |speed| * dt summed
    when the recording has no poses; ``xy`` holds the poses (NaN without).
    """
    s, xy = reference_path(recording)
    arrays = {"step": np.arange(recording.step_count, dtype=np.int64), "s_m": s,
              "mag_planar": recording.mag_planar.astype(float),
              "xy": xy if xy is not None else np.full((recording.step_count, 2), np.nan),
              "hijack": recording.hijack.copy()}
    meta = {"kind": "mag_profile", "mag_unit": recording.metadata.get("mag_unit", ""),
            "path_from": "poses" if xy is not None else "odometry"}
    return arrays, meta
