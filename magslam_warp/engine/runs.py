"""RunSpec (what one filter run consumes) and RunResult (what it gives back)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.engine.grid import GridSpec
from magslam_warp.errors import MagslamError
from magslam_warp.kernels.map_readback import unpack_occupied
from magslam_warp.modes import check_mode
from magslam_warp.recording import Recording


@dataclass(frozen=True)
class RunSpec:
    """One filter run of a batch.

    Attributes:
        seed: Random seed, 0 <= seed < 2**31; the run's random numbers depend only on
            (seed, schedule entry, particle index, purpose).
        mode: ``"laser"``, ``"laser+mag"`` or ``"mag"``: which terms weight the particles.
        schedule: Recording step indices the run consumes, in order; None: all steps.
        hijack: Bool per schedule entry, hijack before it; None: ``recording.hijack[schedule]``.
        fork_of: Index (in the same batch) of the parent run whose state is copied after the
            parent processed schedule entries [0, fork_at); None: not a fork. The fork's schedule
            and hijack flags over [:fork_at] must equal the parent's. With the parent's seed and
            mode, a fork gives exactly what a replay from entry 0 gives.
        fork_at: See ``fork_of``.
        label: Free text carried into the result.
        occupied_above: With the engine's ``keep_maps``: the run's final map comes back as its
            occupied cells only, those whose log-odds exceed this (``RunResult.occupied``, one bit a
            cell, packed on the device), without the log-odds and the magnetic map (what a sweep's
            records need of a map: 1/32 of its bytes to copy back); None: the whole maps.
    """

    seed: int
    mode: str
    schedule: np.ndarray | None = None
    hijack: np.ndarray | None = None
    fork_of: int | None = None
    fork_at: int = 0
    label: str = ""
    occupied_above: float | None = None


@dataclass
class RunResult:
    """What one run gives back (see docs/CONTRACTS.md).

    Attributes:
        spec: The run's RunSpec.
        steps: Recording step index per schedule entry, shape (T,).
        trajectory: Estimated (x [m], y [m], yaw [rad]) in the SLAM frame, shape (T, 3), float64:
            the weighted mean pose at each entry (map design ``shared``), or the path of the
            particle that is best at the end, through its ancestors (``particle``: the trajectory
            its map was built along; see :func:`magslam_warp.engine.engine.best_ancestry`).
        ess: Effective sample size after weighting, shape (T,).
        spread: Weighted RMS particle distance from the estimate [m], shape (T,).
        relocalizing: True where the entry was processed without map updates, shape (T,).
        snapshots: Schedule entry of the hijack -> iteration -> particles (n, 3); iteration 0 is
            the reset (uniform, or seeded by the global search: ``FilterConfig.reloc_global_search``), iteration
            k >= 1 the set after the k-th resampling.
        occupancy: Final log-odds, shape (H, W), row = y index, or None without keep_maps.
        mag_map: Final mean planar magnitude per magnetic cell, NaN unknown, or None.
        grid: Occupancy grid geometry.
        mag_grid: Magnetic grid geometry.
        online_trajectory: Map design ``particle`` only: the weighted mean pose at each entry
            (what the filter knew at that time), shape (T, 3); None for ``shared``.
        occupancy_box: With ``occupancy``: (min_ix, min_iy, max_ix, max_iy) of the cells its map
            ever updated (the engine's known-cell box): every cell outside it is 0 (unknown);
            None where not known (or nothing was mapped).
        occupied: With ``keep_maps`` and ``spec.occupied_above`` (then ``occupancy`` and ``mag_map``
            are None): the final map's cells whose log-odds exceed it, packed 32 a uint32 word,
            shape (H, ceil(W / 32)) (:mod:`magslam_warp.kernels.map_readback`;
            :meth:`occupied_mask` unpacks it).
    """

    spec: RunSpec
    steps: np.ndarray
    trajectory: np.ndarray
    ess: np.ndarray
    spread: np.ndarray
    relocalizing: np.ndarray
    snapshots: dict[int, dict[int, np.ndarray]]
    occupancy: np.ndarray | None
    mag_map: np.ndarray | None
    grid: GridSpec
    mag_grid: GridSpec
    online_trajectory: np.ndarray | None = None
    occupancy_box: tuple[int, int, int, int] | None = None
    occupied: np.ndarray | None = None

    def occupied_mask(self) -> np.ndarray | None:
        """Bool (H, W): the cells of ``occupied`` (None without it)."""
        return None if self.occupied is None else unpack_occupied(self.occupied, self.grid.width)


@dataclass(frozen=True)
class ResolvedRun:
    """A RunSpec with its schedule and hijack flags filled in and checked."""

    spec: RunSpec
    schedule: np.ndarray   # int32 (T,)
    hijack: np.ndarray     # bool (T,)


def resolve_runs(recording: Recording, runs: list[RunSpec]) -> list[ResolvedRun]:
    """Fill in defaults and check every run (and its fork link) against the recording."""
    out = []
    for i, spec in enumerate(runs):
        where = f"run {i}" + (f" ({spec.label})" if spec.label else "")
        if not isinstance(spec, RunSpec):
            raise MagslamError(f"{where}: expected a RunSpec, got {type(spec).__name__}")
        try:
            check_mode(spec.mode)
        except MagslamError as exc:
            raise MagslamError(f"{where}: {exc}") from None
        if not (isinstance(spec.seed, (int, np.integer)) and 0 <= int(spec.seed) < 2**31):
            raise MagslamError(f"{where}: seed must be an integer in [0, 2**31), got {spec.seed!r}")
        if spec.occupied_above is not None and not (isinstance(spec.occupied_above, (int, float, np.number))
                                                    and np.isfinite(spec.occupied_above)):
            raise MagslamError(f"{where}: occupied_above must be a finite number or None, "
                               f"got {spec.occupied_above!r}")
        schedule = (np.arange(recording.step_count) if spec.schedule is None
                    else np.asarray(spec.schedule))
        if schedule.ndim != 1 or schedule.size == 0 or schedule.dtype.kind not in "iu":
            raise MagslamError(f"{where}: schedule must be a non-empty 1-D array of step indices")
        if schedule.min() < 0 or schedule.max() >= recording.step_count:
            raise MagslamError(f"{where}: schedule holds steps outside 0..{recording.step_count - 1}")
        hijack = (recording.hijack[schedule] if spec.hijack is None else np.asarray(spec.hijack, dtype=bool))
        if hijack.shape != schedule.shape:
            raise MagslamError(f"{where}: hijack has {hijack.size} flags for {schedule.size} schedule entries")
        out.append(ResolvedRun(spec, schedule.astype(np.int32), hijack.copy()))
    for i, r in enumerate(out):
        spec = r.spec
        if spec.fork_of is None:
            continue
        where = f"run {i}"
        p = spec.fork_of
        if not (isinstance(p, (int, np.integer)) and 0 <= p < len(out)) or p == i:
            raise MagslamError(f"{where}: fork_of must index another run of the batch, got {p!r}")
        parent = out[p]
        if not (0 <= spec.fork_at <= min(r.schedule.size, parent.schedule.size)):
            raise MagslamError(f"{where}: fork_at {spec.fork_at} outside both schedules")
        k = spec.fork_at
        if not (np.array_equal(r.schedule[:k], parent.schedule[:k]) and np.array_equal(r.hijack[:k], parent.hijack[:k])):
            raise MagslamError(f"{where}: schedule[:fork_at] and hijack[:fork_at] must equal those of run {p}")
        if parent.spec.fork_of is not None and parent.spec.fork_at > k:
            raise MagslamError(f"{where}: its parent run {p} forks later (at {parent.spec.fork_at}) than it does")
    # reject cycles
    for i in range(len(out)):
        seen, j = set(), i
        while out[j].spec.fork_of is not None:
            if j in seen:
                raise MagslamError(f"run {i}: fork_of links form a cycle")
            seen.add(j)
            j = out[j].spec.fork_of
    return out


def fork_root(runs: list[ResolvedRun], i: int) -> int:
    """Index of the run at the top of i's fork chain."""
    while runs[i].spec.fork_of is not None:
        i = runs[i].spec.fork_of
    return i


def fork_depth(runs: list[ResolvedRun], i: int) -> int:
    d = 0
    while runs[i].spec.fork_of is not None:
        i = runs[i].spec.fork_of
        d += 1
    return d
