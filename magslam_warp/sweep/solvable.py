"""Solvable hijack points: where the robot reappears on ground it mapped before the hijack.

An injected hijack at schedule entry ``h`` with a gap of ``G`` steps lets the filter consume
steps ``[0, h)``, drops ``[h, h + G)`` and makes the robot reappear at step ``r = h + G``. The
filter can only relocalize against what it mapped in ``[0, h)``: a point that drops the robot
where it has never been fails for every weighting by construction and says nothing about the
method. This module replays the map of the *reference* poses (ground truth or the recording's
reference) with NumPy and scores every candidate ``h``:

* **pose**: the reference position at ``r`` lies in a cell crossed by a beam (observed free)
  before ``h``. The replay clears cells along each return up to ``FREE_REACH_M`` before the end
  point (no-returns clear nothing: they say nothing was seen).
* **first scan**: the fraction of the returns of scan ``r`` (valid, shorter than the filter's
  ray-cast range, the only beams it scores) whose end point falls within one cell
  (:data:`HIT_TOLERANCE_CELLS`) of a cell hit by an end point before ``h`` is at least
  ``min_mapped_fraction`` (default 0.8).
* **window**: the same fraction, pooled over the scans ``[r, r + window)`` (default: the
  filter's ``reloc_min_iterations``, the fewest entries it relocalizes without mapping, or
  :data:`DEFAULT_WINDOW` where the filter's minimum is in metres), is also
  at least ``min_mapped_fraction``: a robot that reappears at the frontier and drives on into new
  ground while the map is frozen has nothing to match.

For each point the module also reports what decides whether the laser alone can solve it:

* ``mag_coverage``: the fraction of the window's reference positions that lie within the
  magnetic map's fill radius of a position visited before ``h`` (where the magnetic term has a
  value to compare with; elsewhere it scores ``mag_unknown_score``);
* ``ambiguity``: the scan-to-map match of the reappearance scan placed at every cell observed free
  before ``h`` (every other cell) with the true heading +- ``AMBIGUITY_YAW_DEG`` (the yaws the
  compass band lets the reset draw, in steps of ``AMBIGUITY_YAW_STEP_DEG``): ``ambiguity_ratio`` is
  the best match at least ``AMBIGUITY_MIN_SHIFT_M`` from the true place over the match at the true
  place, ``period_m`` the distance of that look-alike place (the nearest among equal matches: in a
  corridor, the furniture period). A ratio at or above ``ambiguous_ratio`` (default 0.9) marks the
  place *ambiguous for the laser*. :meth:`PointScorer.match_profile` gives the same match along the
  heading only (the autocorrelation along the corridor).

Everything here is pure NumPy on the recording's reference poses: a recording without poses has
no solvable points (the plan says so in one line).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording

HIT_TOLERANCE_CELLS = 1
"""An end point counts as mapped when a cell within this many cells (3 x 3) was hit before."""
FREE_REACH_M = 4.0
"""The replay clears cells along a return up to this far behind its end point [m]."""
AMBIGUITY_REACH_M = 10.0
"""Shifts along the heading tried by :meth:`PointScorer.match_profile` [m], each way."""
AMBIGUITY_YAW_DEG = 20.0
"""Yaws tried around the true heading by the ambiguity search [deg], each way."""
AMBIGUITY_YAW_STEP_DEG = 5.0
"""Yaw step of the ambiguity search [deg]."""
AMBIGUITY_CELL_STRIDE = 2
"""The ambiguity search places the scan at every n-th free cell along x and y."""
AMBIGUITY_MIN_SHIFT_M = 1.0
"""A look-alike place must lie at least this far from the true one [m]."""
NEVER = np.iinfo(np.int64).max
DEFAULT_WINDOW = 60
"""The window [scans] where the filter's minimum is not a count of entries (``reloc_min_iterations``
0: the particle design's is in metres): the paper's filter's 60."""


@dataclass(frozen=True)
class SolvableRule:
    """The thresholds of the solvable-point rule (see the module doc).

    Attributes:
        min_mapped_fraction: Least fraction of scored returns whose end points were mapped
            before the hijack, for the first scan and for the window [1].
        window: Scans after the reappearance pooled for the window test [steps]; None: the
            filter's ``reloc_min_iterations``, or :data:`DEFAULT_WINDOW` where that is 0.
        ambiguous_ratio: A place is ambiguous for the laser when a shifted match scores at least
            this fraction of the true one [1].
        min_mag_coverage: Least magnetic coverage of the window [1] (default 0: not required;
            0.8 keeps the points where the magnetic term has a map to compare with).
    """

    min_mapped_fraction: float = 0.8
    window: int | None = None
    ambiguous_ratio: float = 0.9
    min_mag_coverage: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 < float(self.min_mapped_fraction) <= 1.0):
            raise MagslamError(f"sweep: hijack mapped fraction must lie in (0, 1], got {self.min_mapped_fraction}")
        if self.window is not None and int(self.window) < 1:
            raise MagslamError(f"sweep: hijack window must be >= 1 step, got {self.window}")
        if not (0.0 < float(self.ambiguous_ratio) <= 1.0):
            raise MagslamError(f"sweep: ambiguous ratio must lie in (0, 1], got {self.ambiguous_ratio}")
        if not (0.0 <= float(self.min_mag_coverage) <= 1.0):
            raise MagslamError(f"sweep: magnetic coverage must lie in [0, 1], got {self.min_mag_coverage}")

    def to_json(self) -> dict:
        return {"min_mapped_fraction": float(self.min_mapped_fraction), "window": self.window,
                "ambiguous_ratio": float(self.ambiguous_ratio), "min_mag_coverage": float(self.min_mag_coverage)}


@dataclass
class ReplayMap:
    """First step at which each cell of the reference replay was hit / crossed.

    Attributes:
        origin: (x, y) of the corner of cell (0, 0) [m].
        cell_size: Cell edge [m].
        first_hit: First step whose end point lies within :data:`HIT_TOLERANCE_CELLS` of the
            cell, (H, W) int64, :data:`NEVER` where none.
        first_free: First step whose beam crossed the cell, (H, W) int64.
        endpoint_first_hit: ``first_hit`` at each scored end point, (steps, beams) int64,
            :data:`NEVER` for beams that are not scored.
        scored: The scored beams (valid returns shorter than the cast range), (steps, beams) bool.
    """

    origin: np.ndarray
    cell_size: float
    first_hit: np.ndarray
    first_free: np.ndarray
    endpoint_first_hit: np.ndarray
    scored: np.ndarray

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of points (..., 2)."""
        col = np.floor((xy[..., 0] - self.origin[0]) / self.cell_size).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.cell_size).astype(np.int64)
        h, w = self.first_hit.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        return np.clip(row, 0, h - 1), np.clip(col, 0, w - 1), inside

    def hit_before(self, xy: np.ndarray, step: int) -> np.ndarray:
        """True where a point's cell was hit (within tolerance) before ``step``."""
        row, col, inside = self.cells(xy)
        return inside & (self.first_hit[row, col] < step)


def _min_filter(a: np.ndarray, radius: int) -> np.ndarray:
    """Minimum over the (2r+1)^2 square around each cell."""
    out = a.copy()
    h, w = a.shape
    pad = np.pad(a, radius, constant_values=NEVER)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            np.minimum(out, pad[radius + dy:radius + dy + h, radius + dx:radius + dx + w], out=out)
    return out


def _first_at(shape, flat_idx: np.ndarray, steps: np.ndarray, out: np.ndarray) -> None:
    """out[cell] = min(out[cell], step) for parallel arrays of flat cell indices and steps."""
    if flat_idx.size == 0:
        return
    # an unbuffered minimum per index: exact, and a third of the time of sorting the pairs
    np.minimum.at(out.reshape(-1), flat_idx, steps)


def replay_map(recording: Recording, cell_size: float, cast_range: float, chunk: int = 16) -> ReplayMap:
    """Replay the occupancy of the reference poses: first hit and first free step per cell.

    Args:
        recording: A recording with poses.
        cell_size: Cell edge [m] (the filter's ``cell_size``).
        cast_range: Returns at or beyond this [m] are not scored (the filter's ray-cast range).
        chunk: Steps processed at once (memory and speed only: 16 steps of 181 beams keep the
            free-space samples, ~2 MB an array, in the CPU's cache; 256 took 1.7x the time).

    The free-space samples (every cell size along the last :data:`FREE_REACH_M` of each valid
    return, ~80 a beam at 5 cm) are made for the valid returns only, and a sample whose cell an
    earlier chunk already crossed is dropped before the per-cell minimum (its step is later than
    that chunk's); every coordinate is the same float64 expression as in a sample-by-sample
    replay, so the maps are identical to it (``tests/test_sweep_solvable.py`` checks them against
    a plain reference).

    Raises:
        MagslamError: the recording has no poses.
    """
    if recording.pose is None:
        raise MagslamError("no reference poses")
    pose = recording.pose.astype(np.float64)
    have = np.all(np.isfinite(pose), axis=1)
    reach = min(float(cast_range), recording.range_max) + 2 * cell_size
    xy = pose[have, :2]
    lo = (xy.min(axis=0) if xy.size else np.zeros(2)) - reach
    hi = (xy.max(axis=0) if xy.size else np.zeros(2)) + reach
    origin = np.floor(lo / cell_size) * cell_size
    w = int(np.ceil((hi[0] - origin[0]) / cell_size)) + 1
    h = int(np.ceil((hi[1] - origin[1]) / cell_size)) + 1
    first_hit = np.full((h, w), NEVER, np.int64)
    first_free = np.full((h, w), NEVER, np.int64)
    free_flat = first_free.reshape(-1)
    angles = recording.beam_angles.astype(np.float64)
    steps_n, beams = recording.ranges.shape
    r_all = recording.ranges
    scored = np.zeros((steps_n, beams), bool)
    ends = np.full((steps_n, beams, 2), np.nan)
    ds = np.arange(cell_size, FREE_REACH_M + 1e-9, cell_size)
    for a in range(0, steps_n, chunk):
        b = min(steps_n, a + chunk)
        idx = np.arange(a, b)
        r = r_all[a:b].astype(np.float64)
        valid = (np.isfinite(r) & (r >= recording.range_min) & (r < recording.range_max) & have[a:b, None])
        th = pose[a:b, 2:3] + angles[None, :]
        c, s = np.cos(th), np.sin(th)
        ex = pose[a:b, 0:1] + r * c
        ey = pose[a:b, 1:2] + r * s
        sc = valid & (r < cast_range)
        scored[a:b] = sc
        ends[a:b, :, 0] = np.where(sc, ex, np.nan)
        ends[a:b, :, 1] = np.where(sc, ey, np.nan)
        # hits: every valid return (the filter maps returns up to range_max)
        hx, hy = ex[valid], ey[valid]
        hs = np.broadcast_to(idx[:, None], valid.shape)[valid]
        col = np.floor((hx - origin[0]) / cell_size).astype(np.int64)
        row = np.floor((hy - origin[1]) / cell_size).astype(np.int64)
        ins = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        _first_at((h, w), row[ins] * w + col[ins], hs[ins], first_hit)
        # free: samples along each valid return, up to FREE_REACH_M behind its end point
        rv, cv, sv = r[valid], c[valid], s[valid]
        px = np.broadcast_to(pose[a:b, 0:1], valid.shape)[valid]
        py = np.broadcast_to(pose[a:b, 1:2], valid.shape)[valid]
        back = rv[:, None] - ds[None, :]                             # distance from the robot
        keep = (back > 0) & (back >= rv[:, None] - FREE_REACH_M)
        fx = px[:, None] + back * cv[:, None]
        fy = py[:, None] + back * sv[:, None]
        fs = np.broadcast_to(hs[:, None], keep.shape)[keep]
        col = np.floor((fx[keep] - origin[0]) / cell_size).astype(np.int64)
        row = np.floor((fy[keep] - origin[1]) / cell_size).astype(np.int64)
        ins = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        flat, fs = row[ins] * w + col[ins], fs[ins]
        new = free_flat[flat] == NEVER          # a cell an earlier chunk crossed keeps its earlier step
        _first_at((h, w), flat[new], fs[new], first_free)
    first_hit = _min_filter(first_hit, HIT_TOLERANCE_CELLS)
    col = np.floor((ends[..., 0] - origin[0]) / cell_size)
    row = np.floor((ends[..., 1] - origin[1]) / cell_size)
    ok = scored & (row >= 0) & (row < h) & (col >= 0) & (col < w)
    ep = np.full((steps_n, beams), NEVER, np.int64)
    ep[ok] = first_hit[row[ok].astype(np.int64), col[ok].astype(np.int64)]
    return ReplayMap(origin, float(cell_size), first_hit, first_free, ep, scored)


@dataclass(frozen=True)
class PointScore:
    """How solvable one hijack point is (see the module doc).

    Attributes:
        entry: Hijack entry h (steps [0, h) were consumed).
        step: Reappearance step r = h + gap.
        pose_free: The reference position at r lies in a cell observed free before h.
        mapped_fraction: Fraction of scan r's scored returns on cells mapped before h.
        window_fraction: The same over scans [r, r + window).
        mag_coverage: Fraction of the window's positions within the magnetic fill radius of a
            position visited before h.
        ambiguity_ratio: Best shifted match / match at the true place (NaN: no scored return).
        period_m: Shift of that best match along the heading [m] (NaN: none).
        solvable: pose_free, both fractions at least the rule's threshold and the coverage at
            least ``min_mag_coverage``.
        ambiguous: ambiguity_ratio at least the rule's ``ambiguous_ratio``.
    """

    entry: int
    step: int
    pose_free: bool
    mapped_fraction: float
    window_fraction: float
    mag_coverage: float
    ambiguity_ratio: float
    period_m: float
    solvable: bool
    ambiguous: bool

    def to_json(self) -> dict:
        def num(v):
            return None if not np.isfinite(v) else round(float(v), 4)

        return {"pose_free": bool(self.pose_free), "mapped_fraction": num(self.mapped_fraction),
                "window_fraction": num(self.window_fraction), "mag_coverage": num(self.mag_coverage),
                "ambiguity_ratio": num(self.ambiguity_ratio), "period_m": num(self.period_m),
                "solvable": bool(self.solvable), "ambiguous": bool(self.ambiguous)}


class PointScorer:
    """Scores candidate hijack points of one recording piece (steps [0, piece)).

    Args:
        recording: The recording (must have poses).
        piece: Steps of the continuous piece hijacks are cut into.
        gap: Steps dropped after each hijack.
        rule: The thresholds.
        window: Window length [steps] (the rule's, or the filter's reloc_min_iterations).
        cell_size: Occupancy cell size of the replay [m].
        cast_range: The filter's ray-cast range [m].
        mag_cell_size: Magnetic cell size [m]; mag_fill_radius: its fill radius [m].
        min_tail: Steps the piece must still hold from the reappearance on (the sweep's hold test,
            or the window if longer): a point too near the end can never be judged closed.
    """

    def __init__(self, recording: Recording, piece: int, gap: int, rule: SolvableRule, window: int,
                 cell_size: float, cast_range: float, mag_cell_size: float, mag_fill_radius: float,
                 min_tail: int = 0):
        self.recording = recording
        self.piece, self.gap, self.rule, self.window = int(piece), int(gap), rule, int(window)
        self.min_tail = int(min_tail)
        self.map = replay_map(recording.slice(0, self.piece) if self.piece < recording.step_count else recording,
                              cell_size, cast_range)
        pose = recording.pose[:self.piece].astype(np.float64)
        self.pose = pose
        # magnetic coverage: first visit per magnetic cell, spread over the fill radius
        self.mag_first = self._mag_first(pose, mag_cell_size, mag_fill_radius)

    def _mag_first(self, pose, cell, radius):
        xy = pose[:, :2]
        ok = np.all(np.isfinite(xy), axis=1)
        lo = self.map.origin
        hgt = int(np.ceil(self.map.first_hit.shape[0] * self.map.cell_size / cell)) + 1
        wid = int(np.ceil(self.map.first_hit.shape[1] * self.map.cell_size / cell)) + 1
        first = np.full((hgt, wid), NEVER, np.int64)
        col = np.floor((xy[ok, 0] - lo[0]) / cell).astype(np.int64)
        row = np.floor((xy[ok, 1] - lo[1]) / cell).astype(np.int64)
        ins = (row >= 0) & (row < hgt) & (col >= 0) & (col < wid)
        _first_at((hgt, wid), row[ins] * wid + col[ins], np.flatnonzero(ok)[ins], first)
        reach = int(radius / cell)
        out = first.copy()
        pad = np.pad(first, reach, constant_values=NEVER)
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                if dx * dx + dy * dy <= (radius / cell) ** 2 + 1e-9:
                    np.minimum(out, pad[reach + dy:reach + dy + hgt, reach + dx:reach + dx + wid], out=out)
        self._mag_cell = cell
        return out

    def _visit_first(self) -> np.ndarray:
        """First visit step of the magnetic cell under each step's reference position, (piece,)."""
        xy = self.pose[:, :2]
        ok = np.all(np.isfinite(xy), axis=1)
        cell = self._mag_cell
        mc = np.floor((np.where(ok, xy[:, 0], 0) - self.map.origin[0]) / cell).astype(np.int64)
        mr = np.floor((np.where(ok, xy[:, 1], 0) - self.map.origin[1]) / cell).astype(np.int64)
        ins = ok & (mr >= 0) & (mr < self.mag_first.shape[0]) & (mc >= 0) & (mc < self.mag_first.shape[1])
        out = np.full(xy.shape[0], NEVER, np.int64)
        out[ins] = self.mag_first[mr[ins], mc[ins]]
        return out

    def _coverage(self, visit: np.ndarray, r: int, h: int) -> float:
        w = visit[r:min(self.piece, r + self.window)]
        return float(np.mean(w < h)) if w.size else float("nan")

    def _fraction(self, rows: slice, before: int) -> float:
        ep = self.map.endpoint_first_hit[rows]
        sc = self.map.scored[rows]
        n = int(sc.sum())
        return float(np.sum(sc & (ep < before)) / n) if n else 0.0

    def fractions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(first-scan fraction, window fraction, pose free, magnetic coverage) for every entry h
        in 1..piece-gap-1."""
        hs = np.arange(1, self.piece - self.gap)
        first = np.zeros(hs.size)
        window = np.zeros(hs.size)
        cover = np.zeros(hs.size)
        free = np.zeros(hs.size, bool)
        visit = self._visit_first()
        row, col, inside = self.map.cells(self.pose[:, :2])
        ff = np.where(inside & np.all(np.isfinite(self.pose[:, :2]), axis=1), self.map.first_free[row, col], NEVER)
        for i, h in enumerate(hs):
            r = h + self.gap
            first[i] = self._fraction(slice(r, r + 1), h)
            window[i] = self._fraction(slice(r, min(self.piece, r + self.window)), h)
            free[i] = ff[r] < h
            cover[i] = self._coverage(visit, r, h)
        return first, window, free, cover

    def eligible(self) -> np.ndarray:
        """Entries h that pass the rule, increasing."""
        first, window, free, cover = self.fractions()
        f = float(self.rule.min_mapped_fraction)
        hs = np.arange(1, self.piece - self.gap)
        ok = (free & (first >= f) & (window >= f) & (cover >= float(self.rule.min_mag_coverage))
              & (hs + self.gap + self.min_tail <= self.piece))
        return hs[ok]

    def score(self, h: int) -> PointScore:
        """The full score of the hijack at entry ``h``."""
        h = int(h)
        r = h + self.gap
        f = float(self.rule.min_mapped_fraction)
        first = self._fraction(slice(r, r + 1), h)
        window = self._fraction(slice(r, min(self.piece, r + self.window)), h)
        p = self.pose[r]
        row, col, inside = self.map.cells(p[None, :2])
        free = bool(inside[0] and np.all(np.isfinite(p)) and self.map.first_free[row[0], col[0]] < h)
        cov = self._coverage(self._visit_first(), r, h)
        ratio, period = self.ambiguity(h)
        return PointScore(h, r, free, first, window, cov, ratio, period,
                          bool(free and first >= f and window >= f and cov >= float(self.rule.min_mag_coverage)
                               and r + self.min_tail <= self.piece),
                          bool(np.isfinite(ratio) and ratio >= float(self.rule.ambiguous_ratio)))

    def match_profile(self, h: int) -> tuple[np.ndarray, np.ndarray]:
        """(shift [m], match fraction) of scan h + gap moved along its heading against the map of [0, h)."""
        r = int(h) + self.gap
        p = self.pose[r]
        rng = self.recording.ranges[r].astype(np.float64)
        sc = self.map.scored[r]
        shifts = np.arange(-AMBIGUITY_REACH_M, AMBIGUITY_REACH_M + 1e-9, self.map.cell_size)
        if not sc.any() or not np.all(np.isfinite(p)):
            return shifts, np.full(shifts.size, np.nan)
        th = p[2] + self.recording.beam_angles.astype(np.float64)[sc]
        ex = p[0] + rng[sc] * np.cos(th)
        ey = p[1] + rng[sc] * np.sin(th)
        d = np.array([np.cos(p[2]), np.sin(p[2])])
        pts = np.stack([ex[None, :] + shifts[:, None] * d[0], ey[None, :] + shifts[:, None] * d[1]], axis=-1)
        return shifts, self.map.hit_before(pts, int(h)).mean(axis=1)

    def ambiguity(self, h: int) -> tuple[float, float]:
        """(ambiguity ratio, distance of the best look-alike place [m]) of the hijack at entry h."""
        h = int(h)
        r = h + self.gap
        p = self.pose[r]
        sc = self.map.scored[r]
        if not sc.any() or not np.all(np.isfinite(p)):
            return float("nan"), float("nan")
        rng = self.recording.ranges[r].astype(np.float64)[sc]
        ang = self.recording.beam_angles.astype(np.float64)[sc]
        rows, cols = np.nonzero(self.map.first_free[::AMBIGUITY_CELL_STRIDE, ::AMBIGUITY_CELL_STRIDE] < h)
        cs = self.map.cell_size
        cx = self.map.origin[0] + (cols * AMBIGUITY_CELL_STRIDE + 0.5) * cs
        cy = self.map.origin[1] + (rows * AMBIGUITY_CELL_STRIDE + 0.5) * cs
        far = np.hypot(cx - p[0], cy - p[1]) >= AMBIGUITY_MIN_SHIFT_M
        cx, cy = cx[far], cy[far]
        centre = float(self.map.hit_before(np.stack([p[0] + rng * np.cos(p[2] + ang),
                                                     p[1] + rng * np.sin(p[2] + ang)], axis=-1), h).mean())
        if centre <= 0 or cx.size == 0:
            return float("nan"), float("nan")
        best = -1.0
        best_d = float("nan")
        yaws = p[2] + np.radians(np.arange(-AMBIGUITY_YAW_DEG, AMBIGUITY_YAW_DEG + 1e-9, AMBIGUITY_YAW_STEP_DEG))
        chunk = max(1, 200_000 // max(1, rng.size))
        for yaw in yaws:
            dx, dy = rng * np.cos(yaw + ang), rng * np.sin(yaw + ang)
            for a in range(0, cx.size, chunk):
                px, py = cx[a:a + chunk], cy[a:a + chunk]
                pts = np.stack([px[:, None] + dx[None, :], py[:, None] + dy[None, :]], axis=-1)
                match = self.map.hit_before(pts, h).mean(axis=1)
                k = int(np.argmax(match))
                d = np.hypot(px - p[0], py - p[1])
                tie = match >= match[k] - 1e-9
                if match[k] > best + 1e-9:
                    best, best_d = float(match[k]), float(d[tie].min())
                elif match[k] >= best - 1e-9:
                    best_d = min(best_d, float(d[tie].min()))
        return float(best / centre), best_d


def spread_points(eligible: np.ndarray, count: int) -> list[int]:
    """``count`` entries taken evenly by rank from the eligible ones (all of them when fewer)."""
    eligible = np.asarray(eligible, np.int64)
    if eligible.size <= count:
        return [int(v) for v in eligible]
    picks = [int(eligible[int((k + 0.5) * eligible.size / count)]) for k in range(count)]
    return sorted(set(picks))
