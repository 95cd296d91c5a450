"""Sweep tasks: one engine batch each (or a share of runs its worker cuts into batches), and the
pure function that runs and evaluates one.

A :class:`SweepTask` is one engine batch: one recording, a chunk of its (mode, seed) run families
(an injected-hijack parent with its forks, or one marked-hijack run), modes mixed where they fit;
a task :attr:`~SweepTask.sized_by_worker` is instead a share of the recording's runs that
:func:`run_task` cuts into the batches its own device and host hold.
:func:`run_task` turns a task into a :class:`TaskOutput` (records, curves, figure data) and is a pure
function of the task and the recording: it writes nothing, so any executor can run it anywhere and
hand the output back to the process that owns the results store. It is :func:`run_engine` (the
batch on the device) followed by :func:`evaluate_task` (the host), which the local executor runs
apart so that a batch's evaluation overlaps the next batch.

The executors that run tasks are in :mod:`.executors`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

import magslam_warp.engine as default_engine
from magslam_warp.errors import MagslamError, in_file
from magslam_warp.evaluation import metrics as ev
from magslam_warp.modes import PAPER_MODES
from magslam_warp.recording import Recording, path_distance
from magslam_warp.sweep.plan import (Family, PlannedRun, RecordingPlan, RecordingSource, SweepConfig,
                                     filter_hijack_particles, filter_particles)
from magslam_warp.sweep import schedule
from magslam_warp.sweep.store import safe_name
from magslam_warp.writers.replay import ReplayConfig, map_before

@dataclass(frozen=True)
class SweepTask:
    """One engine batch (or, :attr:`sized_by_worker`, a share of runs cut into batches by its worker).

    Attributes:
        source: The recording file.
        hijack_kind: ``"marked"`` or ``"injected"``.
        modes: Filter modes of the runs in the batch, in plan order (the engine runs each with its own).
        families: Run families to run (a family's parent is always included with its forks).
        wanted: Run ids to produce records for (others in the batch are already recorded).
        config: The sweep configuration.
        figures: Produce figure data (first seed, first hijack) in this task.
        sized_by_worker: The task is a share of its recording's runs, not a batch sized for a
            device: the process that planned it has no device of the class the batches run on (a
            Ray driver without a GPU), and sizing there would mean deciding the odometry's signs
            (the grid's extent depends on them) on that process's CPU, for another device class.
            The worker that runs it sizes its engine batches for its own device and host
            (:func:`run_task`).
        node_tasks: Tasks that run at once on the node of the worker that sizes this one (a Ray
            node's GPUs): their batches share its host memory, so a worker sizes against its share
            (only read where :attr:`sized_by_worker`).
    """

    source: RecordingSource
    hijack_kind: str
    modes: tuple[str, ...]
    families: tuple[Family, ...]
    wanted: frozenset[str]
    config: SweepConfig
    figures: bool = False
    sized_by_worker: bool = False
    node_tasks: int = 1

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(sorted({f.seed for f in self.families}))

    @property
    def engine_runs(self) -> int:
        return sum(len(f.runs) for f in self.families)


@dataclass
class TaskOutput:
    """What a task produced.

    Attributes:
        task: The task.
        records: Run records (CONTRACTS.md), without ``curve`` and ``elapsed_s`` filled in... see
            :func:`run_task`: both are filled; ``curve`` is the store-relative path to write.
        curves: run_id -> curve arrays (``iteration``, ``step``, ``position_error_m``, ``yaw_error_deg``).
        figdata: name -> (arrays, meta) for ``figdata/``.
        elapsed_s: Wall time of the engine batch [s].
        evaluate_s: Wall time of its evaluation [s].
    """

    task: SweepTask
    records: list[dict]
    curves: dict[str, dict[str, np.ndarray]]
    figdata: dict[str, tuple[dict[str, np.ndarray], dict]] = field(default_factory=dict)
    elapsed_s: float = 0.0
    evaluate_s: float = 0.0


def make_tasks(plan: RecordingPlan, config: SweepConfig, done: set[str],
               batch_runs: int | None = None, *, sized_by_worker: bool = False,
               node_tasks: int = 1) -> list[SweepTask]:
    """Engine batches for the runs of ``plan`` that are not ``done``.

    Runs of one recording are packed mode after mode, seed after seed, into batches of at most
    ``batch_runs`` engine runs (default ``config.batch_runs``; the sweep sizes them with
    :func:`magslam_warp.sweep.schedule.batch_size`): a batch holds several modes when they fit,
    since the engine runs every run with its own mode (:func:`pack_families`). Forks whose records
    are all done are left out; a family with nothing left is skipped whole. The figure tasks are
    those holding the first seed of a figure mode. ``sized_by_worker``: the tasks are shares of the
    recording's runs that the worker cuts into the batches its device holds
    (:attr:`SweepTask.sized_by_worker`), beside ``node_tasks`` tasks at once on its node
    (:attr:`SweepTask.node_tasks`).
    """
    limit = int(batch_runs if batch_runs is not None else config.batch_runs)
    first_seed = config.seeds[0]
    left: list[Family] = []
    for mode in config.modes:
        for fam in plan.families:
            if fam.mode != mode:
                continue
            todo = [r for r in fam.runs if r.points and any(i not in done for i in r.run_ids(fam.recording))]
            if not todo:
                continue
            parent = [r for r in fam.runs if not r.points]
            left.append(Family(fam.recording, fam.seed, fam.mode, tuple(parent + todo)))
    return [_task(plan, config, batch, done, first_seed, sized_by_worker, node_tasks)
            for batch in pack_families(left, limit)]


def pack_families(families: Sequence[Family], limit: int) -> list[list[Family]]:
    """``families`` in order, packed into batches of at most ``limit`` engine runs.

    A family larger than a batch is split into pieces that each repeat the parent (its runs
    without hijack points); a piece goes into the current batch while the batch has room, else it
    starts the next. A run's result does not depend on its batch, so every packing gives the same
    records.
    """
    pieces: list[Family] = []
    for fam in families:
        parent = [r for r in fam.runs if not r.points]
        rest = [r for r in fam.runs if r.points]
        room = max(1, int(limit) - len(parent))
        for i in range(0, len(rest), room):
            pieces.append(Family(fam.recording, fam.seed, fam.mode, tuple(parent + rest[i:i + room])))
    batches: list[list[Family]] = []
    batch: list[Family] = []
    for piece in pieces:
        if batch and sum(len(f.runs) for f in batch) + len(piece.runs) > limit:
            batches.append(batch)
            batch = []
        batch.append(piece)
    if batch:
        batches.append(batch)
    return batches


def _task(plan, config, families, done, first_seed, sized_by_worker: bool = False, node_tasks: int = 1) -> SweepTask:
    wanted = frozenset(i for f in families for i in f.run_ids if i not in done)
    figures = any(f.mode in PAPER_MODES and f.seed == first_seed
                  and any(r.points and r.points[0].index == 0 for r in f.runs) for f in families)
    modes = tuple(dict.fromkeys(f.mode for f in families))
    return SweepTask(plan.source, plan.hijack_kind, modes, tuple(families), wanted, config, figures, sized_by_worker,
                     max(1, int(node_tasks)))


def reference_poses(recording: Recording, steps: np.ndarray) -> np.ndarray | None:
    """Recording poses of ``steps`` as float64 (None when the recording has no poses)."""
    if recording.pose is None:
        return None
    return recording.pose[np.asarray(steps, np.int64)].astype(np.float64)


@dataclass
class EngineBatch:
    """A task's engine batch, run and copied back, waiting for :func:`evaluate_task`.

    Attributes:
        results: One engine result per run, in the order of ``index``.
        index: (id of the family, run key) -> position in ``results``.
        elapsed_s: Wall time of the engine batch [s].
    """

    results: list
    index: dict
    elapsed_s: float


def run_task(task: SweepTask, recording: Recording, *, engine: Any = None) -> TaskOutput:
    """Run one engine batch and evaluate it (writes nothing): :func:`evaluate_task` of
    :func:`run_engine`.

    Records get ``elapsed_s`` = the batch's wall time divided evenly among the records it
    produced, and ``curve`` = the store path their curve goes to. A task
    :attr:`~SweepTask.sized_by_worker` is first cut into the batches this process's device and
    host hold (:func:`~magslam_warp.sweep.schedule.batch_size` on the task's device, which scores
    the odometry's signs here, on that device, as its engine then does; against this node's
    available host memory divided among its :attr:`~SweepTask.node_tasks` tasks at once), each run
    and evaluated in turn (its results gone before the next); the records are those of one batch.
    """
    if not task.sized_by_worker:
        return evaluate_task(task, recording, run_engine(task, recording, engine=engine))
    host = schedule.available_host_memory() // max(1, int(task.node_tasks))
    limit = schedule.batch_size(recording, task.config, host_bytes=host).runs
    parts = []
    for families in pack_families(task.families, limit):
        part = replace(task, modes=tuple(dict.fromkeys(f.mode for f in families)), families=tuple(families),
                       sized_by_worker=False)
        parts.append(evaluate_task(part, recording, run_engine(part, recording, engine=engine)))
    out = TaskOutput(task, [], {})
    for part in parts:
        out.records.extend(part.records)
        out.curves.update(part.curves)
        out.figdata.update(part.figdata)
        out.elapsed_s += part.elapsed_s
        out.evaluate_s += part.evaluate_s
    return out


def run_engine(task: SweepTask, recording: Recording, *, engine: Any = None) -> EngineBatch:
    """Run the engine batch of a task (every run of its families, forks with their parents).

    Raises:
        MagslamError: The engine returned a result count other than the run count.
    """
    engine = engine or default_engine
    cfg = task.config
    specs, index = [], {}
    for fam in task.families:
        for run in fam.runs:
            index[(id(fam), run.key)] = len(specs)
            fork_of = index[(id(fam), run.parent)] if run.parent else None
            specs.append(engine.RunSpec(seed=run.seed, mode=run.mode, schedule=run.schedule,
                                        hijack=run.hijack, fork_of=fork_of, fork_at=run.fork_at,
                                        label=run.key, occupied_above=_occupied_above(task, fam, run)))
    t0 = time.perf_counter()
    try:
        results = engine.run_batch(recording, cfg.filter, specs, device=cfg.device, max_bytes=cfg.max_bytes,
                                   keep_maps=True)
    except MagslamError as exc:
        raise in_file(task.source.path, exc) from None   # "run.txt: the map would need ..."
    elapsed = time.perf_counter() - t0
    if len(results) != len(specs):
        raise MagslamError(f"engine returned {len(results)} results for {len(specs)} runs")
    return EngineBatch(results, index, elapsed)


def evaluate_task(task: SweepTask, recording: Recording, batch: EngineBatch) -> TaskOutput:
    """Records, curves and figure data of a task's finished engine batch (see :func:`run_task`)."""
    t0 = time.perf_counter()
    part = evaluate_families(task, recording, batch, range(len(task.families)))
    return join_outputs(task, [part], batch, time.perf_counter() - t0)


def evaluate_families(task: SweepTask, recording: Recording, batch: EngineBatch,
                      which: Sequence[int]) -> TaskOutput:
    """The part of :func:`evaluate_task` that comes from the families ``which`` (indices into
    ``task.families``, in order), with ``elapsed_s`` left 0: each family's records depend only on
    the family's own runs, so the parts of any split, joined in family order
    (:func:`join_outputs`), are the whole task's output."""
    cfg = task.config
    results, index = batch.results, batch.index
    thresholds = ev.Thresholds(cfg.position_threshold_m, cfg.yaw_threshold_deg, int(cfg.hold_steps),
                               cfg.reloc_budget)
    full_s, full_xy = reference_path(recording)
    out = TaskOutput(task, [], {})
    for fam in (task.families[i] for i in which):
        parent_result = next((results[index[(id(fam), r.key)]] for r in fam.runs if not r.points), None)
        for run in fam.runs:
            if not run.points:
                continue
            ids = run.run_ids(fam.recording)
            if not any(i in task.wanted for i in ids):
                continue
            res = results[index[(id(fam), run.key)]]
            steps = np.asarray(res.steps, np.int64)
            ref, ref_kind = reference_poses(recording, steps), recording.pose_kind
            path_s, path_xy = full_s, full_xy
            if ref is None and parent_result is not None:
                ptraj = np.asarray(parent_result.trajectory, float)
                pstep = np.asarray(parent_result.steps, np.int64)
                lookup = np.full((recording.step_count, 3), np.nan)
                lookup[pstep] = ptraj
                ref, ref_kind = lookup[steps], "parent_run"
                path_xy = lookup[:, :2]
                path_s = path_distance(path_xy)
            if ref is None:
                ref_kind = "none"
            entries = [p.entry for p in run.points]
            align, evals, ate = ev.evaluate_hijacks(res.trajectory, steps, entries, ref, thresholds)
            consistency = None
            cells = occupied_cells(res)
            if align is not None and cells is not None:
                ref_map = ev.reference_map(recording, steps, ref, float(res.grid.cell_size))
                consistency = ev.consistency_of_cells(cells, ev.Grid.of(res.grid), align, ref_map.near, ref_map.grid)
            bounds = [*entries, len(steps)]
            for k, (point, rid, evaluation) in enumerate(zip(run.points, ids, evals)):
                if rid not in task.wanted:
                    continue
                xy = path_xy[point.step] if path_xy is not None else None
                on_map, on_map_it, parent_err = None, None, None
                if parent_result is not None and ref_kind in ("ground_truth", "reference"):
                    on_map, on_map_it = ev.relocalized_on_map(res.trajectory, steps, point.entry, bounds[k + 1],
                                                              parent_result.trajectory, parent_result.steps,
                                                              thresholds)
                    prow = np.flatnonzero(np.asarray(parent_result.steps) == point.step)
                    if align is not None and prow.size and np.all(np.isfinite(recording.pose[point.step, :2])):
                        pxy = align.apply_xy(np.asarray(parent_result.trajectory, float)[prow[:1], :2])[0]
                        parent_err = float(np.hypot(*(pxy - recording.pose[point.step, :2].astype(float))))
                rec = {
                    "run_id": rid, "recording": fam.recording, "recording_path": task.source.path,
                    "seed": run.seed, "mode": run.mode, "hijack_index": point.index,
                    "hijack_kind": point.kind, "hijack_step": point.step, "hijack_gap": point.gap,
                    "hijack_s_m": float(path_s[point.step]),
                    "hijack_xy": None if xy is None or not np.all(np.isfinite(xy)) else [float(xy[0]), float(xy[1])],
                    **{k: evaluation.metrics[k] for k in ("loop_closed", "iterations_to_relocalize")},
                    "reloc_budget": thresholds.budget,
                    **{k: evaluation.metrics[k] for k in ("post_hijack_median_error_m", "final_position_error_m",
                                                          "final_yaw_error_deg")},
                    "ate_m": ate, "map_consistency": consistency, "reference": ref_kind,
                    "curve": f"curves/{safe_name(rid)}.npz", "thresholds": cfg.thresholds(),
                    "particles": filter_particles(cfg.filter), "hijack_particles": filter_hijack_particles(cfg.filter),
                    "elapsed_s": 0.0,
                    "hijack_entry": point.entry, "post_hijack_iterations": evaluation.metrics["post_hijack_iterations"],
                    "loop_closed_on_map": on_map, "iterations_to_relocalize_on_map": on_map_it,
                    "parent_error_at_hijack_m": parent_err,
                }
                out.records.append(rec)
                out.curves[rid] = evaluation.curve
            if _figure_run(task, fam, run):
                out.figdata.update(_figdata(task, recording, fam.recording, run, res, align, ref, ids[0]))
    return out


def join_outputs(task: SweepTask, parts: Sequence[TaskOutput], batch: EngineBatch,
                 evaluate_s: float) -> TaskOutput:
    """One output of the parts of a task's evaluation (:func:`evaluate_families` of consecutive
    family ranges, in order): records and figure data in the parts' order, and every record's
    ``elapsed_s`` the batch's wall time divided evenly among all of them."""
    out = TaskOutput(task, [], {})
    for part in parts:
        out.records.extend(part.records)
        out.curves.update(part.curves)
        out.figdata.update(part.figdata)
    share = batch.elapsed_s / max(1, len(out.records))
    for rec in out.records:
        rec["elapsed_s"] = share
    out.elapsed_s = batch.elapsed_s
    out.evaluate_s = evaluate_s
    return out


def _figure_run(task: SweepTask, fam, run: PlannedRun) -> bool:
    """Whether a run's result makes figure data: a figure task's first seed of a paper mode, at its
    first hijack point."""
    return bool(task.figures and fam.mode in PAPER_MODES and fam.seed == task.config.seeds[0]
                and run.points and run.points[0].index == 0)


def _occupied_above(task: SweepTask, fam, run: PlannedRun) -> float | None:
    """What of a run's final map the engine sends back (``RunSpec.occupied_above``): a record needs
    only the occupied cells (the map consistency), so only those; a figure run the whole maps."""
    return None if _figure_run(task, fam, run) else ev.OCCUPIED_LOGODDS


def occupied_cells(res) -> tuple[np.ndarray, np.ndarray] | None:
    """(rows, cols) of a result's occupied final-map cells, row-major: from the engine's packed
    cells (``RunResult.occupied``) or from the log-odds; None without a map."""
    if getattr(res, "occupied", None) is not None:
        return np.nonzero(res.occupied_mask())
    if res.occupancy is not None:
        return ev.occupied_cells(res.occupancy, getattr(res, "occupancy_box", None))
    return None


def reference_path(recording: Recording) -> tuple[np.ndarray, np.ndarray | None]:
    """Distance along the recording's reference path per step [m], and its positions.

    With poses: along the poses, hijack jumps not counted. Without: |speed| * dt summed (no
    positions).
    """
    xy = recording.pose[:, :2].astype(float) if recording.pose is not None else None
    return recording.distance_along(), xy


def _grid_array(grid) -> np.ndarray:
    g = ev.Grid.of(grid)
    return np.array([g.origin_x, g.origin_y, g.cell_size, g.width, g.height], float)


def _figdata(task: SweepTask, recording: Recording, recording_name: str, run: PlannedRun, res, align, ref,
             rid: str) -> dict:
    """Figure data of a first-seed, first-hijack run: Fig. 6 particle snapshots, Fig. 7 final map.

    One file per run, every pose in the run's map (SLAM) frame: ``occupancy`` (H, W) final
    log-odds, ``occupancy_at_hijack`` (H, W) the map when the hijack came (replayed with the
    run's map update, :func:`magslam_warp.writers.replay.map_before`), ``grid`` (origin_x, origin_y, cell_size, width, height), ``snapshot_iterations``
    (k,) with ``snapshots`` (k, n, 3) (or ``particles_<it>`` (n, 3) each when the counts differ),
    ``truth_poses`` / ``estimates`` (k, 3) at those iterations, ``trajectory`` / ``reference``
    (T, 3), ``to_reference`` (theta, tx, ty) of the alignment, ``mag_map`` / ``mag_grid``, and
    the 0-d ``run_id``, ``recording``, ``mode``, ``seed``, ``hijack_index``, ``hijack_entry``.
    """
    entry = run.points[0].entry
    traj = np.asarray(res.trajectory, float)
    if align is not None and ref is not None:
        inv = ev.Rigid2D(-align.theta, 0.0, 0.0)
        shifted = np.asarray(ref, float) - np.array([align.tx, align.ty, align.theta])
        ref_map = inv.apply_poses(np.column_stack([shifted[:, :2], np.asarray(ref, float)[:, 2]]))
    else:
        ref_map = np.full_like(traj, np.nan)
    snaps = (res.snapshots or {}).get(entry, {})
    iters = sorted(int(i) for i in snaps)
    rows = [min(entry + i, traj.shape[0] - 1) for i in iters]
    arrays = {
        "run_id": np.array(rid), "recording": np.array(recording_name), "mode": np.array(run.mode),
        "seed": np.array(run.seed), "hijack_index": np.array(run.points[0].index),
        "hijack_entry": np.array(entry),
        "occupancy": np.asarray(res.occupancy, float) if res.occupancy is not None else np.zeros((0, 0)),
        "occupancy_at_hijack": np.asarray(map_before(recording, res, entry, ReplayConfig.from_filter_config(
            task.config.filter)), float),
        "grid": _grid_array(res.grid), "trajectory": traj, "reference": ref_map,
        "steps": np.asarray(res.steps, np.int64),
        "to_reference": (np.array([align.theta, align.tx, align.ty]) if align is not None
                         else np.full(3, np.nan)),
        "snapshot_iterations": np.array(iters, np.int64),
        "truth_poses": ref_map[rows].reshape(-1, 3), "estimates": traj[rows].reshape(-1, 3),
    }
    parts = [np.asarray(snaps[i], float) for i in iters]
    if parts and len({p.shape for p in parts}) == 1:
        arrays["snapshots"] = np.stack(parts)
    else:
        arrays.update({f"particles_{i}": p for i, p in zip(iters, parts)})
    if res.mag_map is not None:
        arrays["mag_map"] = np.asarray(res.mag_map, float)
        arrays["mag_grid"] = _grid_array(res.mag_grid)
    meta = {"run_id": rid, "recording": recording_name, "mode": run.mode, "seed": run.seed,
            "hijack_index": run.points[0].index, "kind": "run", "frame": "map"}
    return {rid: (arrays, meta)}
