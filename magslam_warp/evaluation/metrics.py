"""Evaluation of one run against its reference trajectory (pure NumPy).

**Reference.** When the recording has poses (``pose_kind`` ``"ground_truth"`` or ``"reference"``)
they are the reference, per recording step. Otherwise, for injected hijacks, the reference is the
un-hijacked parent run of the *same seed and mode* (it consumed every step, so it has a pose for
the step where the fork reappears); this measures whether the hijacked filter rejoins the map it
would have built without the hijack. Marked hijacks without poses have no reference
(``"none"``): their metrics are null.

**Alignment.** The estimate (SLAM frame, starting at (0, 0, 0)) is mapped into the reference
frame by the rigid 2-D fit (Kabsch/Umeyama without scale, no reflection) of its positions on the
pre-hijack segment: schedule entries before the first hijack of the run. Yaw is rotated by the
same angle. The same transform is used for the whole run: the map frame is fixed before the
first hijack, and a relocalized filter continues in it.

**Post-hijack curve.** Iteration ``i`` is schedule entry ``entry + i`` (``i = 0`` is the first
step after the hijack), up to the next hijack of the run or its end; entries whose reference
pose is missing (NaN) are left out of the curve (``iteration`` keeps the true numbers).
Position error [m] is the distance between aligned and reference positions; yaw error [deg] the
absolute wrapped difference.

**Loop closed.** The run relocalized at the first curve sample ``i <= reloc_budget`` from which
the next ``H`` samples (all remaining ones when fewer are left) all have position error ``<= D``
and yaw error ``<= A`` (thresholds are inclusive). ``reloc_budget`` is
``FilterConfig.reloc_iterations`` plus a grace (default ``H``). Without such a sample the run is
censored: ``iterations_to_relocalize`` is None.

**Map consistency.** The reference map holds the cells hit by a laser endpoint (valid returns,
``range_min <= r < range_max``) seen from the reference poses of the steps the run consumed,
on a grid of the estimate's cell size. The estimated final map's occupied cells (log-odds
> :data:`OCCUPIED_LOGODDS`) are moved into the reference frame by the alignment; the score is the
fraction of them whose centre lies within :data:`CONSISTENCY_RADIUS_CELLS` cells of a reference
endpoint cell. A place mapped twice (the post-hijack segment displaced) puts walls where the
reference has none and lowers the score; None when the estimated map has no occupied cell.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from magslam_warp.recording import wrap_angle

POSITION_THRESHOLD_M = 0.5
"""D: a run is relocalized while its position error is <= D [m] (default of run and sweep)."""
YAW_THRESHOLD_DEG = 15.0
"""A: ... and its yaw error is <= A [deg]."""
HOLD_STEPS = 50
"""H: ... for H consecutive post-hijack iterations [steps]."""
OCCUPIED_LOGODDS = float(np.log(0.65 / 0.35))
CONSISTENCY_RADIUS_CELLS = 2


# --- alignment ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rigid2D:
    """A rotation by ``theta`` [rad] followed by a translation ``(tx, ty)`` [m]."""

    theta: float = 0.0
    tx: float = 0.0
    ty: float = 0.0

    @property
    def matrix(self) -> np.ndarray:
        c, s = np.cos(self.theta), np.sin(self.theta)
        return np.array([[c, -s], [s, c]])

    def apply_xy(self, xy: np.ndarray) -> np.ndarray:
        """Transform points, shape (N, 2)."""
        return np.asarray(xy, float) @ self.matrix.T + np.array([self.tx, self.ty])

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """Transform poses (x, y, yaw), shape (N, 3); yaw wrapped to [-pi, pi)."""
        poses = np.asarray(poses, float)
        out = np.empty_like(poses)
        out[:, :2] = self.apply_xy(poses[:, :2])
        out[:, 2] = wrap_angle(poses[:, 2] + self.theta)
        return out


def rigid_fit(src_xy: np.ndarray, dst_xy: np.ndarray, src_yaw: np.ndarray | None = None,
              dst_yaw: np.ndarray | None = None) -> Rigid2D:
    """Least-squares rigid transform with ``dst ~ R src + t`` (Kabsch in 2-D, no scale).

    With fewer than two points, or points that barely spread (RMS < 1 mm, a robot standing
    still), the rotation comes from the circular mean yaw difference when yaws are given
    (else 0), and the translation matches the centroids. With no points: identity.
    """
    src = np.asarray(src_xy, float).reshape(-1, 2)
    dst = np.asarray(dst_xy, float).reshape(-1, 2)
    if src.shape[0] == 0:
        return Rigid2D()
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    if src.shape[0] >= 2 and np.sqrt(np.mean(np.sum(a * a, axis=1))) >= 1e-3:
        # argmax_theta sum b . R a: tan(theta) = sum(a x b) / sum(a . b)
        theta = float(np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b)))
    elif src_yaw is not None and dst_yaw is not None and len(src_yaw):
        d = np.asarray(dst_yaw, float) - np.asarray(src_yaw, float)
        theta = float(np.arctan2(np.mean(np.sin(d)), np.mean(np.cos(d))))
    else:
        theta = 0.0
    c, s = np.cos(theta), np.sin(theta)
    t = mu_d - np.array([[c, -s], [s, c]]) @ mu_s
    return Rigid2D(theta, float(t[0]), float(t[1]))


# --- relocalization -----------------------------------------------------------------------
def relocalization_iteration(iteration: np.ndarray, position_error_m: np.ndarray,
                             yaw_error_deg: np.ndarray, *, position_threshold_m: float,
                             yaw_threshold_deg: float, hold_steps: int, budget: int) -> int | None:
    """First iteration ``i <= budget`` from which the errors hold under the thresholds.

    Args:
        iteration: Post-hijack iteration per curve sample, increasing.
        position_error_m: Position error per sample [m].
        yaw_error_deg: Yaw error per sample [deg].
        position_threshold_m: D [m], inclusive.
        yaw_threshold_deg: A [deg], inclusive.
        hold_steps: H: samples that must all be within the thresholds (all remaining samples
            when fewer than H are left).
        budget: Last iteration at which the hold may start.

    Returns:
        The iteration, or None when the run never relocalized within the budget.
    """
    it = np.asarray(iteration)
    ok = (np.asarray(position_error_m) <= position_threshold_m) & (np.asarray(yaw_error_deg) <= yaw_threshold_deg)
    n = ok.size
    # bad_after[j]: number of failing samples in [j, n)
    bad_after = np.concatenate([np.cumsum((~ok)[::-1])[::-1], [0]])
    for j in range(n):
        if it[j] > budget:
            break
        end = min(j + int(hold_steps), n)
        if ok[j] and bad_after[j] - bad_after[end] == 0:
            return int(it[j])
    return None


def relocalized_on_map(trajectory: np.ndarray, steps: np.ndarray, entry: int, end: int,
                       parent_trajectory: np.ndarray, parent_steps: np.ndarray,
                       thresholds: "Thresholds") -> tuple[bool, int | None]:
    """Did a fork rejoin its own map: the verdict against the un-hijacked parent run.

    A fork shares the parent's SLAM frame and map up to the hijack, so the parent's estimate at the
    same recording step is where the map places the robot; comparing with it directly (no
    alignment) separates relocalization from mapping error (the parent itself may be metres from
    the reference after a long drive). Samples are the fork's entries ``[entry, end)``; the same
    D, A, H and budget as :func:`relocalization_iteration`.

    Returns:
        (closed, iteration or None).
    """
    lookup = {int(s): i for i, s in enumerate(np.asarray(parent_steps, np.int64))}
    rows = [e for e in range(int(entry), int(end)) if int(steps[e]) in lookup]
    if not rows:
        return False, None
    fork = np.asarray(trajectory, float)[rows]
    par = np.asarray(parent_trajectory, float)[[lookup[int(steps[e])] for e in rows]]
    pos = np.hypot(fork[:, 0] - par[:, 0], fork[:, 1] - par[:, 1])
    yaw = np.degrees(np.abs(wrap_angle(fork[:, 2] - par[:, 2])))
    it = relocalization_iteration(np.asarray(rows) - int(entry), pos, yaw, position_threshold_m=thresholds.position_m,
                                  yaw_threshold_deg=thresholds.yaw_deg, hold_steps=thresholds.hold_steps,
                                  budget=thresholds.budget)
    return it is not None, it


# --- maps -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Grid:
    """Cell (0, 0) has its corner at (origin_x, origin_y) [m]; rows go along y, columns along x."""

    origin_x: float
    origin_y: float
    cell_size: float
    width: int
    height: int

    @classmethod
    def of(cls, spec) -> "Grid":
        """From the engine's GridSpec (or anything with the same attributes)."""
        return cls(float(spec.origin_x), float(spec.origin_y), float(spec.cell_size),
                   int(spec.width), int(spec.height))

    def to_json(self) -> dict:
        return {"origin_x": self.origin_x, "origin_y": self.origin_y, "cell_size": self.cell_size,
                "width": self.width, "height": self.height}

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of points (N, 2)."""
        col = np.floor((xy[:, 0] - self.origin_x) / self.cell_size).astype(np.int64)
        row = np.floor((xy[:, 1] - self.origin_y) / self.cell_size).astype(np.int64)
        inside = (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)
        return row, col, inside

    def centers(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.stack([self.origin_x + (cols + 0.5) * self.cell_size,
                         self.origin_y + (rows + 0.5) * self.cell_size], axis=1)


def laser_endpoints(recording, steps: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """World endpoints (N, 2) [m] of the valid returns of ``steps`` seen from ``poses`` (len(steps), 3)."""
    steps = np.asarray(steps, np.int64)
    poses = np.asarray(poses, float)
    keep = np.all(np.isfinite(poses), axis=1)
    steps, poses = steps[keep], poses[keep]
    r = recording.ranges[steps].astype(float)
    valid = np.isfinite(r) & (r >= recording.range_min) & (r < recording.range_max)
    ang = poses[:, 2:3] + recording.beam_angles.astype(float)[None, :]
    x = poses[:, 0:1] + r * np.cos(ang)
    y = poses[:, 1:2] + r * np.sin(ang)
    return np.stack([x[valid], y[valid]], axis=1)


def endpoint_map(endpoints: np.ndarray, cell_size: float, margin_cells: int = 4) -> tuple[np.ndarray, Grid]:
    """Boolean map of the cells holding at least one endpoint, on a grid that covers them all."""
    if endpoints.shape[0] == 0:
        return np.zeros((1, 1), bool), Grid(0.0, 0.0, cell_size, 1, 1)
    lo = np.floor(endpoints.min(axis=0) / cell_size) - margin_cells
    hi = np.floor(endpoints.max(axis=0) / cell_size) + margin_cells + 1
    grid = Grid(float(lo[0] * cell_size), float(lo[1] * cell_size), float(cell_size),
                int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    occ = np.zeros((grid.height, grid.width), bool)
    row, col, inside = grid.cell_of(endpoints)
    occ[row[inside], col[inside]] = True
    return occ, grid


def dilate(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """Cells within ``radius_cells`` (Euclidean, in cells) of a True cell."""
    r = int(radius_cells)
    h, w = mask.shape
    padded = np.pad(mask, r)
    out = np.zeros_like(mask)
    for dr in range(-r, r + 1):
        for dc in range(-r, r + 1):
            if dr * dr + dc * dc <= r * r:
                out |= padded[r + dr:r + dr + h, r + dc:r + dc + w]
    return out


def map_consistency(occupancy_logodds: np.ndarray, grid: Grid, to_reference: Rigid2D,
                    reference_occupied: np.ndarray, reference_grid: Grid,
                    radius_cells: int = CONSISTENCY_RADIUS_CELLS) -> float | None:
    """Fraction of the estimate's occupied cells that land near an occupied reference cell.

    Args:
        occupancy_logodds: Estimated map, log-odds, shape (grid.height, grid.width).
        grid: Its grid.
        to_reference: Transform from the estimate's frame into the reference frame.
        reference_occupied: Reference map, bool, shape (reference_grid.height, reference_grid.width).
        reference_grid: Its grid.
        radius_cells: Tolerance, in reference cells.

    Returns:
        The fraction in [0, 1], or None when the estimate has no occupied cell.
    """
    return consistency_with_near(occupancy_logodds, grid, to_reference,
                                 dilate(np.asarray(reference_occupied, bool), radius_cells), reference_grid)


def consistency_with_near(occupancy_logodds: np.ndarray, grid: Grid, to_reference: Rigid2D,
                          near: np.ndarray, reference_grid: Grid,
                          box: tuple[int, int, int, int] | None = None) -> float | None:
    """:func:`map_consistency` with the reference map already dilated (``near``, bool): the
    :func:`consistency_of_cells` of the map's :func:`occupied_cells`."""
    return consistency_of_cells(occupied_cells(occupancy_logodds, box), grid, to_reference, near, reference_grid)


def occupied_cells(occupancy_logodds: np.ndarray,
                   box: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cells whose log-odds exceed :data:`OCCUPIED_LOGODDS`, in row-major order.

    ``box`` (min_ix, min_iy, max_ix, max_iy): the cells outside it are known to be unoccupied (the
    engine's known-cell box, ``RunResult.occupancy_box``), so only the box is searched; the cells
    and their order are the same.
    """
    occupancy_logodds = np.asarray(occupancy_logodds)
    if box is None:
        return np.nonzero(occupancy_logodds > OCCUPIED_LOGODDS)
    x0, y0, x1, y1 = (max(0, int(box[0])), max(0, int(box[1])), int(box[2]), int(box[3]))
    rows, cols = np.nonzero(occupancy_logodds[y0:y1 + 1, x0:x1 + 1] > OCCUPIED_LOGODDS)
    return rows + y0, cols + x0


def consistency_of_cells(cells: tuple[np.ndarray, np.ndarray], grid: Grid, to_reference: Rigid2D,
                         near: np.ndarray, reference_grid: Grid) -> float | None:
    """Share of the occupied ``cells`` ((rows, cols) of ``grid``) that fall near a reference wall
    once moved into the reference frame (``near``: the dilated reference map on
    ``reference_grid``); None without occupied cells."""
    rows, cols = cells
    if rows.size == 0:
        return None
    pts = to_reference.apply_xy(grid.centers(rows, cols))
    r, c, inside = reference_grid.cell_of(pts)
    hit = np.zeros(rows.size, bool)
    hit[inside] = near[r[inside], c[inside]]
    return float(hit.mean())


@dataclass(frozen=True)
class ReferenceMap:
    """The reference map of a run: endpoint cells, the same dilated, and their grid."""

    occupied: np.ndarray
    near: np.ndarray
    grid: Grid
    radius_cells: int


REFERENCE_MAP_CACHE_ENTRIES = 64       # a sweep needs 1 + (hijack points) per recording
_reference_maps: "OrderedDict[tuple, ReferenceMap]" = OrderedDict()
_fingerprints: "weakref.WeakKeyDictionary[object, bytes]" = weakref.WeakKeyDictionary()
_reference_lock = threading.Lock()
_reference_stats = {"hits": 0, "misses": 0}


def _digest(*arrays: np.ndarray) -> bytes:
    h = hashlib.blake2b(digest_size=20)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.digest()


def _recording_fingerprint(recording) -> bytes:
    """Digest of what :func:`laser_endpoints` reads of a recording (once per recording object)."""
    try:
        return _fingerprints[recording]
    except (KeyError, TypeError):
        pass
    fp = _digest(np.asarray(recording.ranges), np.asarray(recording.beam_angles),
                 np.array([recording.range_min, recording.range_max], float))
    try:
        _fingerprints[recording] = fp
    except TypeError:                     # not weakly referenceable: digest it every time
        pass
    return fp


def reference_map(recording, steps: np.ndarray, poses: np.ndarray, cell_size: float,
                  radius_cells: int = CONSISTENCY_RADIUS_CELLS) -> ReferenceMap:
    """The reference map of :func:`laser_endpoints` + :func:`endpoint_map`, dilated, memoised.

    Keeps the last :data:`REFERENCE_MAP_CACHE_ENTRIES` distinct maps of this process, keyed by
    the exact bytes of what they are computed from: the recording's ranges, beam angles and range
    limits (digested once per recording object, so a recording loaded again, e.g. in every Ray
    task, still hits), ``steps``, ``poses``, the cell size and the radius. A hit is the map a
    fresh computation gives. A recording's arrays must not be changed in place after the first
    call (no code does). The maps are shared: read-only.
    """
    steps = np.asarray(steps, np.int64)
    poses = np.asarray(poses, float)
    key = (_recording_fingerprint(recording), _digest(steps, poses), float(cell_size), int(radius_cells))
    with _reference_lock:
        found = _reference_maps.get(key)
        if found is not None:
            _reference_maps.move_to_end(key)
            _reference_stats["hits"] += 1
            return found
    occupied, grid = endpoint_map(laser_endpoints(recording, steps, poses), float(cell_size))
    occupied.setflags(write=False)
    near = dilate(occupied, radius_cells)
    near.setflags(write=False)
    out = ReferenceMap(occupied, near, grid, int(radius_cells))
    with _reference_lock:
        _reference_maps[key] = out
        _reference_stats["misses"] += 1
        while len(_reference_maps) > REFERENCE_MAP_CACHE_ENTRIES:
            _reference_maps.popitem(last=False)
    return out


def reference_map_stats() -> dict:
    """Hits and misses of :func:`reference_map` in this process (for benchmarks and tests)."""
    with _reference_lock:
        return dict(_reference_stats)


# --- one run ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Thresholds:
    """D [m], A [deg], H [steps] and the relocalization budget [iterations]."""

    position_m: float
    yaw_deg: float
    hold_steps: int
    budget: int


@dataclass(frozen=True)
class HijackEvaluation:
    """Metrics at one hijack of a run (the record fields computed here) and its curve."""

    metrics: dict
    curve: dict[str, np.ndarray]


def evaluate_hijacks(trajectory: np.ndarray, steps: np.ndarray, entries: list[int],
                     reference_poses: np.ndarray | None, thresholds: Thresholds) -> tuple[Rigid2D | None, list[HijackEvaluation], float | None]:
    """Align a run to its reference and evaluate it at each hijack.

    Args:
        trajectory: Estimated poses per schedule entry, (T, 3), SLAM frame.
        steps: Recording step per schedule entry, (T,).
        entries: Schedule entries of the run's hijacks, increasing (the first one bounds the
            pre-hijack segment used for the alignment).
        reference_poses: Reference pose per schedule entry, (T, 3), NaN where unknown; None when
            there is no reference (every metric is None).
        thresholds: D, A, H and the budget.

    Returns:
        (alignment or None, one evaluation per hijack, ATE [m] or None).
    """
    traj = np.asarray(trajectory, float)
    T = traj.shape[0]
    bounds = [*entries, T]
    if reference_poses is None:
        empty = {"iteration": np.zeros(0, np.int64), "step": np.zeros(0, np.int64),
                 "position_error_m": np.zeros(0), "yaw_error_deg": np.zeros(0)}
        none = dict.fromkeys(("loop_closed", "iterations_to_relocalize", "post_hijack_median_error_m",
                              "final_position_error_m", "final_yaw_error_deg"))
        none["post_hijack_iterations"] = 0
        return None, [HijackEvaluation(dict(none), dict(empty)) for _ in entries], None
    ref = np.asarray(reference_poses, float)
    have = np.all(np.isfinite(ref), axis=1) & np.all(np.isfinite(traj), axis=1)
    pre = np.zeros(T, bool)
    pre[:entries[0] if entries else T] = True
    fit_rows = pre & have
    align = rigid_fit(traj[fit_rows, :2], ref[fit_rows, :2], traj[fit_rows, 2], ref[fit_rows, 2])
    est = align.apply_poses(traj)
    pos_err = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
    yaw_err = np.degrees(np.abs(wrap_angle(est[:, 2] - ref[:, 2])))
    ate = float(np.sqrt(np.mean(pos_err[have] ** 2))) if have.any() else None
    out = []
    for k, entry in enumerate(entries):
        rows = np.arange(entry, bounds[k + 1])
        rows = rows[have[rows]]
        curve = {"iteration": (rows - entry).astype(np.int64), "step": np.asarray(steps)[rows].astype(np.int64),
                 "position_error_m": pos_err[rows], "yaw_error_deg": yaw_err[rows]}
        it = relocalization_iteration(curve["iteration"], curve["position_error_m"], curve["yaw_error_deg"],
                                      position_threshold_m=thresholds.position_m,
                                      yaw_threshold_deg=thresholds.yaw_deg,
                                      hold_steps=thresholds.hold_steps, budget=thresholds.budget)
        n = rows.size
        metrics = {
            "loop_closed": it is not None,
            "iterations_to_relocalize": it,
            "post_hijack_median_error_m": float(np.median(curve["position_error_m"])) if n else None,
            "final_position_error_m": float(curve["position_error_m"][-1]) if n else None,
            "final_yaw_error_deg": float(curve["yaw_error_deg"][-1]) if n else None,
            "post_hijack_iterations": int(bounds[k + 1] - entry),
        }
        out.append(HijackEvaluation(metrics, curve))
    return align, out, ate
