"""Finding the two traversals of one place in a recording with poses (for the paper's Fig. 2).

The paper shows the planar magnetic magnitude sqrt(Bx^2 + By^2) along a hallway for two runs
through it and notes that the anomaly pattern repeats. Here both passes come from one recording:
steps whose (ground-truth or reference) position comes within ``radius_m`` of an earlier position
that is at least ``min_separation_m`` of path away (or in another segment, across a hijack) are
revisits; the longest contiguous stretch of revisits is the second pass and the earlier steps
they match form the first. Both are projected on the principal axis of the second pass (the
hallway axis) so that the two profiles share one position coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.recording import path_distance


@dataclass(frozen=True)
class RepeatPasses:
    """Two traversals of the same place.

    Attributes:
        first: Step indices of the first pass, increasing, shape (k1,).
        second: Step indices of the second pass, increasing, shape (k2,).
        axis_origin: A point on the hallway axis (x, y) [m].
        axis_direction: Unit vector of the axis.
        position_first: Coordinate of each first-pass step along the axis [m], shape (k1,).
        position_second: The same for the second pass [m], shape (k2,).
    """

    first: np.ndarray
    second: np.ndarray
    axis_origin: np.ndarray
    axis_direction: np.ndarray
    position_first: np.ndarray
    position_second: np.ndarray


def _longest_run(mask: np.ndarray) -> tuple[int, int] | None:
    best, start = None, None
    for i, v in enumerate(np.append(mask, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if best is None or i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    return best


def find_repeat_passes(pose: np.ndarray, hijack: np.ndarray | None = None, *, radius_m: float = 0.5,
                       min_separation_m: float = 5.0, min_length_m: float = 3.0,
                       max_points: int = 3000) -> RepeatPasses | None:
    """Find the longest stretch of the path that revisits an earlier place.

    Args:
        pose: Poses (x [m], y [m], yaw [rad]) per step, shape (n, 3); NaN rows are ignored.
        hijack: Hijack flag per step, shape (n,) (a revisit across a hijack always counts).
        radius_m: Two positions closer than this are the same place [m].
        min_separation_m: Positions closer than this along the path are the same pass [m].
        min_length_m: The second pass must cover at least this much path [m].
        max_points: Steps are subsampled evenly to at most this many for the pairwise search.

    Returns:
        The two passes, or None when the path never revisits a place for ``min_length_m``.
    """
    pose = np.asarray(pose, dtype=np.float64)
    n = pose.shape[0]
    hij = np.zeros(n, bool) if hijack is None else np.asarray(hijack, dtype=bool)
    valid = np.flatnonzero(np.all(np.isfinite(pose[:, :2]), axis=1))
    if valid.size < 4:
        return None
    sample = valid[:: max(1, int(np.ceil(valid.size / max_points)))]
    s_full = path_distance(pose[:, :2], hij)
    seg_full = np.cumsum(hij)
    xy, s, seg = pose[sample, :2], s_full[sample], seg_full[sample]
    match = np.full(sample.size, -1)
    for lo in range(0, sample.size, 512):
        hi = min(lo + 512, sample.size)
        d = np.hypot(xy[lo:hi, None, 0] - xy[None, :, 0], xy[lo:hi, None, 1] - xy[None, :, 1])
        idx = np.arange(sample.size)
        earlier = idx[None, :] < idx[lo:hi, None]
        apart = (np.abs(s[lo:hi, None] - s[None, :]) >= min_separation_m) | (seg[lo:hi, None] != seg[None, :])
        d = np.where(earlier & apart, d, np.inf)
        best = np.argmin(d, axis=1)
        match[lo:hi] = np.where(d[np.arange(hi - lo), best] <= radius_m, best, -1)
    run = _longest_run(match >= 0)
    if run is None or s[run[1] - 1] - s[run[0]] < min_length_m:
        return None
    a, b = run
    second = valid[(valid >= sample[a]) & (valid <= sample[b - 1])]
    matched = sample[match[a:b]]
    first = valid[(valid >= matched.min()) & (valid <= matched.max())]
    if s_full[first[-1]] - s_full[first[0]] > 3.0 * (s_full[second[-1]] - s_full[second[0]]) + 2 * radius_m:
        first = np.unique(matched)     # the matches are scattered in time: keep just them
    pts = pose[second, :2]
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    direction = vt[0] / np.linalg.norm(vt[0])
    pos1 = (pose[first, :2] - centre) @ direction
    if pos1.size > 1 and pos1[-1] < pos1[0]:
        direction = -direction
        pos1 = -pos1
    pos2 = (pose[second, :2] - centre) @ direction
    return RepeatPasses(first=first, second=second, axis_origin=centre, axis_direction=direction,
                        position_first=pos1, position_second=pos2)
