"""Absolute trajectory error of filter runs against reference poses, over seeds.

The measure is the usual one for 2-D laser SLAM logs (and what ``evo_ape tum REF EST -a`` computes
in 3-D): the estimate is moved onto the reference by the least-squares rigid SE(2) fit over the
whole run (no scale), and the position residuals give the RMSE, the median and the maximum. Raw
odometry (the recording's dead-reckoned control) is measured the same way beside it, so a filter
that does not beat its own odometry shows at once.

:func:`evaluate_accuracy` runs one filter run per (recording, seed), each in a fresh child
process, so that the wall time and the peak resident memory reported for a run are that run's
own (a process's peak RSS never goes down, so runs sharing one process would inherit the largest
earlier peak). On CUDA the device memory high-water mark of Warp's memory pool is reported too.
"""

from __future__ import annotations

import multiprocessing
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np
import warp as wp

from magslam_warp.devices import resolve_device
from magslam_warp.engine import FilterConfig, run_batch
from magslam_warp.engine.runs import RunSpec
from magslam_warp.errors import MagslamError
from magslam_warp.evaluation.metrics import rigid_fit
from magslam_warp.modes import check_mode
from magslam_warp.recording import Recording
from magslam_warp.warp_setup import quiet_warp


@dataclass(frozen=True)
class TrajectoryError:
    """Position error after the SE(2) alignment of an estimate onto the reference.

    Attributes:
        rmse_m: Root mean square position error [m].
        median_m: Median position error [m].
        max_m: Largest position error [m].
        poses: Poses that entered the fit (both estimate and reference finite).
    """

    rmse_m: float
    median_m: float
    max_m: float
    poses: int


def absolute_trajectory_error(estimate: np.ndarray, reference: np.ndarray) -> TrajectoryError:
    """ATE of ``estimate`` against ``reference``, both (T, 2+) with x, y [m] first, row-aligned.

    Rows where either is non-finite are left out; the rigid fit (rotation + translation, no
    scale) of the remaining estimate positions onto the reference is applied before measuring.

    Raises:
        MagslamError: Fewer than two rows with both poses.
    """
    est = np.asarray(estimate, dtype=np.float64)[:, :2]
    ref = np.asarray(reference, dtype=np.float64)[:, :2]
    if est.shape != ref.shape:
        raise MagslamError(f"ATE: estimate {est.shape} and reference {ref.shape} differ in shape")
    ok = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(ref), axis=1)
    if ok.sum() < 2:
        raise MagslamError(f"ATE: need at least 2 poses with a reference, got {int(ok.sum())}")
    fit = rigid_fit(est[ok], ref[ok])
    err = np.hypot(*(fit.apply_xy(est[ok]) - ref[ok]).T)
    return TrajectoryError(float(np.sqrt(np.mean(err * err))), float(np.median(err)), float(err.max()), int(ok.sum()))


def odometry_error(recording: Recording, reference: np.ndarray) -> TrajectoryError:
    """ATE of the recording's dead-reckoned odometry (no restart at hijacks) against ``reference``."""
    return absolute_trajectory_error(recording.dead_reckoning(restart_at_hijack=False), reference)


@dataclass(frozen=True)
class AccuracyRun:
    """One filter run's accuracy and cost.

    Attributes:
        name: The recording's name.
        seed: The run's seed.
        mode: Filter mode.
        steps: Scans the run consumed.
        ate: The run's trajectory error.
        wall_s: Wall time of the filter run [s] (in a fresh process: includes loading the
            compiled kernels from Warp's cache, not reading the recording).
        peak_rss_mb: Peak resident memory of the process that ran it [MB], interpreter included.
        device_peak_mb: Peak of Warp's CUDA memory pool [MB], None on the CPU.
        device: The Warp device.
        outside_grid: Estimated poses that lie outside the run's occupancy grid (where nothing
            is mapped and nothing can be matched); 0 when the grid held the whole run.
        trajectory: Estimated poses (x, y, yaw) per step in the SLAM frame, shape (steps, 3).
    """

    name: str
    seed: int
    mode: str
    steps: int
    ate: TrajectoryError
    wall_s: float
    peak_rss_mb: float
    device_peak_mb: float | None
    device: str
    outside_grid: int
    trajectory: np.ndarray = field(repr=False, compare=False)

    def to_json(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k not in ("trajectory", "ate")}
        out.update({f"ate_{k}": v for k, v in asdict(self.ate).items()})
        return out


@dataclass(frozen=True)
class AccuracyCase:
    """A recording to measure, with its reference poses (one row per step, NaN where none).

    Attributes:
        name: Short name for the tables (``csail`` for ``csail_raw.log.gz``).
        recording: The recording.
        reference: Reference poses (x, y, yaw) per step, shape (steps, 3), NaN where none.
        association: How the references were matched to the scans (shown in the table).
        source: The recording's file, named in errors.
    """

    name: str
    recording: Recording
    reference: np.ndarray
    association: str = "index"
    source: str = ""


@dataclass
class AccuracyResult:
    """Every run of :func:`evaluate_accuracy`, with the odometry baseline per recording.

    Attributes:
        runs: One entry per (recording, seed), in order.
        odometry: ATE of each recording's dead-reckoned odometry.
        cases: Per recording: steps, how references were associated, reference poses.
        config: The FilterConfig as a dict.
        times: Each recording's scan time stamps [s] (for writing the estimates as TUM).
    """

    runs: list[AccuracyRun]
    odometry: dict[str, TrajectoryError]
    cases: dict[str, dict]
    config: dict
    times: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def median_over_seeds(self, name: str, mode: str) -> float:
        """Median over seeds of the runs' ATE RMSE [m] for one recording and mode."""
        values = [r.ate.rmse_m for r in self.runs if r.name == name and r.mode == mode]
        return float(np.median(values)) if values else float("nan")


def _one_run(recording: Recording, reference: np.ndarray, config: FilterConfig, seed: int, mode: str,
             device: str) -> tuple:
    """Child-process body: one filter run; returns its trajectory, wall time and memory peaks."""
    quiet_warp()
    dev = resolve_device(device)
    t0 = time.perf_counter()
    (result,) = run_batch(recording, config, [RunSpec(seed=seed, mode=mode)], device=dev)
    wp.synchronize_device(dev)
    wall = time.perf_counter() - t0
    device_peak = None
    if wp.get_device(dev).is_cuda and wp.is_mempool_enabled(dev):
        device_peak = wp.get_mempool_used_mem_high(dev) / 1e6
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # Linux: kilobytes
    traj = np.full((recording.step_count, 3), np.nan)
    traj[np.asarray(result.steps)] = result.trajectory
    return traj, wall, rss_mb, device_peak, dev, poses_outside(result.trajectory, result.grid)


def poses_outside(trajectory: np.ndarray, grid) -> int:
    """Poses (x, y first) that lie outside ``grid`` (a GridSpec)."""
    xy = np.asarray(trajectory, dtype=np.float64)[:, :2]
    ix = np.floor((xy[:, 0] - grid.origin_x) / grid.cell_size)
    iy = np.floor((xy[:, 1] - grid.origin_y) / grid.cell_size)
    return int(np.sum(~((ix >= 0) & (ix < grid.width) & (iy >= 0) & (iy < grid.height))))


def evaluate_accuracy(cases: list[AccuracyCase], config: FilterConfig, seeds: list[int], *, mode: str = "laser",
                      device: str = "auto", isolate: bool = True, progress=None) -> AccuracyResult:
    """Run the filter on every case for every seed and measure each run's ATE.

    Args:
        cases: Recordings with their reference poses.
        config: Filter configuration.
        seeds: Seeds, one run each per case.
        mode: Filter mode (``laser``, ``laser+mag``, ``mag``).
        device: Warp device for the runs.
        isolate: Run each in a fresh child process (true peak memory per run); False runs them in
            this process (tests), where ``peak_rss_mb`` is this process's peak so far.
        progress: Called as ``progress(run)`` with each finished :class:`AccuracyRun`.

    Raises:
        MagslamError: A bad mode, device or configuration, or a case without references.
    """
    check_mode(mode)
    resolve_device(device)
    odometry = {c.name: odometry_error(c.recording, c.reference) for c in cases}
    runs: list[AccuracyRun] = []
    context = multiprocessing.get_context("spawn")
    for case in cases:
        for seed in seeds:
            try:
                if isolate:
                    with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
                        out = pool.submit(_one_run, case.recording, case.reference, config, seed, mode,
                                          device).result()
                else:
                    out = _one_run(case.recording, case.reference, config, seed, mode, device)
            except MagslamError as exc:
                raise MagslamError(f"{case.source or case.name}: {exc}") from None
            traj, wall, rss, dev_peak, dev, outside = out
            run = AccuracyRun(case.name, seed, mode, case.recording.step_count,
                              absolute_trajectory_error(traj, case.reference), wall, rss, dev_peak, dev, outside,
                              traj)
            runs.append(run)
            if progress is not None:
                progress(run)
    cases_info = {c.name: {"steps": c.recording.step_count, "association": c.association,
                           "reference_poses": int(np.all(np.isfinite(c.reference), axis=1).sum())} for c in cases}
    return AccuracyResult(runs, odometry, cases_info, asdict(config), {c.name: c.recording.time for c in cases})


def markdown_table(result: AccuracyResult) -> str:
    """The per-run table and the per-recording summary (median over seeds), as Markdown."""
    lines = ["| recording | seed | mode | steps | ATE RMSE [m] | median [m] | max [m] | wall [s] | peak RSS [MB] "
             "| device peak [MB] | poses outside the grid |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in result.runs:
        dev = "n/a" if r.device_peak_mb is None else f"{r.device_peak_mb:.0f}"
        lines.append(f"| {r.name} | {r.seed} | {r.mode} | {r.steps} | {r.ate.rmse_m:.3f} | {r.ate.median_m:.3f} | "
                     f"{r.ate.max_m:.3f} | {r.wall_s:.1f} | {r.peak_rss_mb:.0f} | {dev} | {r.outside_grid} |")
    lines += ["", "| recording | steps | reference | odometry ATE RMSE [m] | filter ATE RMSE per seed [m] "
                  "| median over seeds [m] | wall per run [s] | device |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, odo in result.odometry.items():
        mine = [r for r in result.runs if r.name == name]
        modes = sorted({r.mode for r in mine}) or [""]
        for mode in modes:
            runs = [r for r in mine if r.mode == mode]
            per_seed = ", ".join(f"{r.ate.rmse_m:.3f}" for r in runs)
            walls = ", ".join(f"{r.wall_s:.0f}" for r in runs)
            info = result.cases[name]
            lines.append(f"| {name} | {info['steps']} | {info['association']} ({info['reference_poses']} poses) | "
                         f"{odo.rmse_m:.3f} | {per_seed} | {result.median_over_seeds(name, mode):.3f} | {walls} | "
                         f"{runs[0].device if runs else ''} |")
    return "\n".join(lines) + "\n"


def csv_rows(result: AccuracyResult) -> list[dict]:
    """One flat row per run (the odometry ATE of its recording beside it)."""
    rows = []
    for r in result.runs:
        row = r.to_json()
        row["odometry_ate_rmse_m"] = result.odometry[r.name].rmse_m
        rows.append(row)
    return rows


def to_json(result: AccuracyResult) -> dict:
    """Everything as JSON-ready values (runs, odometry, medians, recordings, configuration)."""
    medians = {}
    for r in result.runs:
        medians.setdefault(r.name, {})[r.mode] = result.median_over_seeds(r.name, r.mode)
    return {"runs": csv_rows(result), "odometry": {k: asdict(v) for k, v in result.odometry.items()},
            "median_ate_rmse_m": medians, "recordings": result.cases, "config": result.config}
