"""Plain NumPy reference of kernels/scanmatch.py: GMapping's beam terms and hill climb, in float64.

Written from GMapping's ``ScanMatcher::likelihoodAndScore`` and ``optimize`` (openslam_gmapping),
with the deviations the kernel module documents (cell centres, the two back neighbours,
half-open usable range, a round cap). Vectorised over beams, looping over the window offsets;
``fragile`` flags evaluations that float32 could decide differently (an end point within
``EDGE`` cells of a cell edge, a direction component within ``EDGE`` of 0, where the back
neighbour switches side).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EDGE = 1e-4


@dataclass
class Params:
    """The kernel's ScanMatchParams, with the same defaults as ``scan_match_params``."""

    occupied_threshold: float
    usable_range: float
    range_min: float
    range_max: float
    kernel_size: int = 1
    score_sigma: float = 0.05
    likelihood_sigma: float = 0.075
    beam_skip: int = 0
    linear_step: float = 0.05
    angular_step: float = 0.05
    iterations: int = 5
    max_rounds: int = 100
    minimum_score: float = 0.0
    facing_test: bool = True
    window_reuse: bool = True          # kernel only (the same result either way)
    motion_bound: float = 0.0
    bound_axes: int = 0
    degeneracy: bool = False
    laser_offset: float = 0.0

    def kwargs(self) -> dict:
        return dict(self.__dict__)


def wrap_angle(a):
    return a - 2 * np.pi * np.floor((a + np.pi) / (2 * np.pi))


def used_beams(ranges: np.ndarray, prm: Params) -> np.ndarray:
    """Indices of the beams scored: every (skip + 1)-th from ``beam_skip``, inside the usable interval."""
    idx = np.arange(prm.beam_skip, ranges.shape[0], prm.beam_skip + 1)
    z = ranges[idx].astype(np.float64)
    with np.errstate(invalid="ignore"):
        ok = (z >= np.float32(prm.range_min)) & (z < np.float32(prm.usable_range)) & (z < np.float32(prm.range_max))
    return idx[ok]


def terms(log_odds: np.ndarray, origin, cell: float, prm: Params, ranges, angles, pose):
    """(score, log-likelihood, matched count, fragile) of one scan at one pose.

    Args:
        log_odds: One map, shape (height, width).
        origin: Corner (x, y) [m] of cell (0, 0).
        cell: Cell edge [m].
        ranges: One scan [m], shape (beams,).
        angles: Beam angles [rad], shape (beams,).
        pose: (x [m], y [m], yaw [rad]).
    """
    height, width = log_odds.shape
    thr = np.float32(prm.occupied_threshold)
    b = used_beams(np.asarray(ranges), prm)
    if b.size == 0:
        return 0.0, 0.0, 0, False
    z = np.asarray(ranges, np.float64)[b]
    a = float(pose[2]) + np.asarray(angles, np.float64)[b]
    ca, sa = np.cos(a), np.sin(a)
    u = (float(pose[0]) - origin[0]) / cell + z / cell * ca
    v = (float(pose[1]) - origin[1]) / cell + z / cell * sa
    k = prm.kernel_size

    def occupied(cx, cy):
        inside = (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
        out = np.zeros(cx.shape, bool)
        out[inside] = log_odds[cy[inside], cx[inside]] > thr
        return out

    def nearest(ix, iy, sx, sy):
        """Squared distance [cells^2] to the nearest matching cell of each window (inf: none)."""
        fu, fv = u - ix - 0.5, v - iy - 0.5
        best = np.full(b.size, np.inf)
        for dy in range(-k, k + 1):
            for dx in range(-k, k + 1):
                cx, cy = ix + dx, iy + dy
                match = occupied(cx, cy)
                if prm.facing_test:
                    match &= ~(occupied(cx + sx, cy) & occupied(cx, cy + sy))
                best = np.where(match, np.minimum(best, (fu - dx) ** 2 + (fv - dy) ** 2), best)
        return best

    def side(c):
        return np.where(c > 0, -1, 1)

    ix, iy = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    best = nearest(ix, iy, side(ca), side(sa))
    # float32 may put an end point near a cell edge in the next cell, or a direction near the
    # free-side switch on its other side: fragile where any such alternative changes the result
    fragile = False
    near = (np.abs(u - np.round(u)) < EDGE) | (np.abs(v - np.round(v)) < EDGE) \
        | (np.abs(ca) < EDGE) | (np.abs(sa) < EDGE)
    if near.any():
        for eu, ev, ec, es in np.ndindex(2, 2, 2, 2):
            e = np.array([-EDGE, EDGE])
            alt = nearest(np.floor(u + e[eu]).astype(np.int64), np.floor(v + e[ev]).astype(np.int64),
                          side(ca + e[ec]), side(sa + e[es]))
            with np.errstate(invalid="ignore"):
                fragile |= not bool(np.all((alt == best) | (np.abs(alt - best) < 1e-9)))
    found = np.isfinite(best)
    d2 = best[found] * cell * cell
    score = float(np.sum(np.exp(-d2 / prm.score_sigma)))
    like = float(-np.sum(d2) / prm.likelihood_sigma + (b.size - found.sum()) * (-0.5 / prm.likelihood_sigma))
    return score, like, int(found.sum()), fragile


def moves(pose, linear, angular):
    """GMapping's six moves in order: +x, -x, -y, +y, +yaw, -yaw."""
    x, y, t = pose
    return [np.array(p) for p in ((x + linear, y, t), (x - linear, y, t), (x, y - linear, t), (x, y + linear, t),
                                  (x, y, t + angular), (x, y, t - angular))]


# --- the motion prior (kernels/motion_prior.py) ------------------------------------------------
def compose(a, b):
    """``a ⊕ b``: pose ``b`` given in the frame of ``a``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2]))])


def arc(speed, turn_rate, dt):
    """The exact constant-speed, constant-turn arc from the origin (motion.integrate_arc)."""
    if abs(turn_rate) < 1e-6:
        return np.array([speed * dt, 0.0, 0.0])
    r = speed / turn_rate
    t = turn_rate * dt
    return np.array([r * math.sin(t), -r * (math.cos(t) - 1.0), float(wrap_angle(t))])


def odometry_noise(inc, srr, srt, str_, stt):
    """GMapping's drawFromMotion standard deviations, as a diagonal covariance."""
    dx, dy, dth = abs(inc[0]), abs(inc[1]), abs(float(wrap_angle(inc[2])))
    sx = srr * dx + str_ * dth + 0.3 * srr * dy
    sy = srr * dy + str_ * dth + 0.3 * srr * dx
    st = stt * dth + srt * math.hypot(inc[0], inc[1])
    return np.diag([sx * sx, sy * sy, st * st])


def velocity_noise(speed, turn_rate, dt, ev, ew):
    """Uniform speed / turn-rate errors through the arc's first-order Jacobian at the midpoint heading."""
    h = 0.5 * turn_rate * dt
    jv = np.array([dt * math.cos(h), dt * math.sin(h), 0.0])
    lever = 0.5 * speed * dt * dt
    jw = np.array([-math.sin(h) * lever, math.cos(h) * lever, dt])
    return np.outer(jv, jv) * ev * ev / 3.0 + np.outer(jw, jw) * ew * ew / 3.0


def propagate(delta, cov, inc, noise):
    """First-order covariance of ``delta ⊕ inc``."""
    c, s = math.cos(delta[2]), math.sin(delta[2])
    j1 = np.array([[1.0, 0.0, -s * inc[0] - c * inc[1]], [0.0, 1.0, c * inc[0] - s * inc[1]], [0.0, 0.0, 1.0]])
    j2 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return j1 @ cov @ j1.T + j2 @ noise @ j2.T


def prior_information(anchor, cov, floor_linear, floor_angular, axes: int = 0):
    """Inverse of the world-frame covariance (turned by the anchor's yaw, plus the floor); ``axes``
    1: of the heading's marginal alone."""
    c, s = math.cos(anchor[2]), math.sin(anchor[2])
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = r @ cov @ r.T + np.diag([floor_linear ** 2, floor_linear ** 2, floor_angular ** 2])
    if axes == 1:
        return np.diag([0.0, 0.0, 1.0 / world[2, 2]])
    return np.linalg.inv(world)


def prior_distance2(pose, offset, mean, information):
    """Squared Mahalanobis distance of the robot pose under laser pose ``pose`` to the prior mean."""
    e = np.array([pose[0] - offset * math.cos(pose[2]) - mean[0], pose[1] - offset * math.sin(pose[2]) - mean[1],
                  float(wrap_angle(pose[2] - mean[2]))])
    return float(e @ information @ e)


def motion_prior(prm: Params, anchor, delta, cov):
    """(mean, information) of the prior the kernel climbs within, for ``climb(prior=...)``."""
    finest = 0.5 ** prm.iterations
    anchor = np.asarray(anchor, np.float64)
    return compose(anchor, delta), prior_information(anchor, np.asarray(cov, np.float64), prm.linear_step * finest,
                                                     prm.angular_step * finest, prm.bound_axes)


def climb(log_odds, origin, cell, prm: Params, ranges, angles, pose, tie: float = 1e-6, prior=None,
          bound_tie: float = 1e-3):
    """GMapping's ``optimize`` from ``pose``: (pose, score, log-likelihood, matched, fragile).

    ``fragile`` is also set when a comparison the climb made was closer than ``tie`` times the
    score (float32 sums, good to about 3e-7 of the score, could order it the other way), unless
    both sides were exactly 0 (no beam matched). With ``prior`` (mean, information) from
    :func:`motion_prior` and ``prm.motion_bound`` k > 0, a move is taken only when its squared
    Mahalanobis distance is within k^2 or within the current pose's; a bound test closer than
    ``bound_tie`` relative (float32 inverse and sums) is fragile too.
    """
    start = np.asarray(pose, np.float64)
    start_t = terms(log_odds, origin, cell, prm, ranges, angles, start)
    fragile = start_t[3]
    bounded = prior is not None and prm.motion_bound > 0
    limit2 = prm.motion_bound ** 2

    def distance2(p):
        return prior_distance2(p, prm.laser_offset, prior[0], prior[1]) if bounded else 0.0

    current_d2 = distance2(start)
    current, current_t = start, start_t
    best_score = -1.0
    linear, angular = prm.linear_step, prm.angular_step
    refinement = rounds = 0
    while True:
        if best_score >= current_t[0]:
            refinement += 1
            linear *= 0.5
            angular *= 0.5
        best_score = current_t[0]
        best_pose, best_t, best_d2 = current, current_t, current_d2
        for cand in moves(current, linear, angular):
            t = terms(log_odds, origin, cell, prm, ranges, angles, cand)
            close = abs(t[0] - best_t[0]) <= tie * max(abs(best_t[0]), 1.0)
            fragile |= t[3] or (close and not (t[0] == 0.0 and best_t[0] == 0.0))
            if t[0] > best_t[0]:
                d2 = distance2(cand)
                if bounded:
                    fragile |= abs(d2 - limit2) <= bound_tie * limit2 or abs(d2 - current_d2) <= bound_tie * max(
                        current_d2, 1e-6)
                if not bounded or d2 <= limit2 or d2 <= current_d2:
                    best_pose, best_t, best_d2 = cand, t, d2
        current, current_t, current_d2 = best_pose, best_t, best_d2
        rounds += 1
        if not ((current_t[0] > best_score or refinement < prm.iterations) and rounds < prm.max_rounds):
            break
    if current_t[0] > prm.minimum_score:
        out, out_t = np.array([current[0], current[1], wrap_angle(current[2])]), current_t
    else:
        out, out_t = start, start_t
    fragile |= abs(current_t[0] - prm.minimum_score) <= tie * max(abs(current_t[0]), 1.0) and current_t[0] != 0.0
    return out, out_t[0], out_t[1], out_t[2], bool(fragile)


def matched_beams(log_odds, origin, cell, prm: Params, ranges, angles, pose) -> np.ndarray:
    """Indices of the scored beams with a matching cell in their window at ``pose``."""
    out = []
    for b in used_beams(np.asarray(ranges), prm):
        one = np.full_like(np.asarray(ranges, np.float32), np.float32(prm.range_max))
        one[b] = ranges[b]
        if terms(log_odds, origin, cell, prm, one, angles, pose)[2] == 1:
            out.append(int(b))
    return np.array(out, np.int64)


def scan_information(log_odds, origin, cell, prm: Params, ranges, angles, pose) -> np.ndarray:
    """2 x 2 ``sum n n^T`` over the matched scored beams whose neighbours are scored, ``n`` the world
    normal of the chord between the neighbours' laser-frame end points (kernel ``scan_information``)."""
    ranges = np.asarray(ranges, np.float32)
    used = set(used_beams(ranges, prm).tolist())
    # a neighbour counts when it is in the usable interval, whether or not the skip scores it
    every = Params(**{**prm.kwargs(), "beam_skip": 0})
    inside = set(used_beams(ranges, every).tolist())
    total = np.zeros((2, 2))
    z = ranges.astype(np.float64)
    a = np.asarray(angles, np.float64)
    for b in matched_beams(log_odds, origin, cell, prm, ranges, angles, pose):
        if b == 0 or b + 1 >= len(z) or b not in used or b - 1 not in inside or b + 1 not in inside:
            continue
        chord = z[b + 1] * np.array([math.cos(a[b + 1]), math.sin(a[b + 1])]) \
            - z[b - 1] * np.array([math.cos(a[b - 1]), math.sin(a[b - 1])])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        t = np.array([c * chord[0] - s * chord[1], s * chord[0] + c * chord[1]]) / np.linalg.norm(chord)
        n = np.array([-t[1], t[0]])
        total += np.outer(n, n)
    return total


def translation_information(anchor, cov, floor_linear) -> np.ndarray:
    """Inverse of the world-frame x, y block of ``cov`` plus the floor (kernel ``prior_translation_information``)."""
    c, s = math.cos(anchor[2]), math.sin(anchor[2])
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world = (r @ np.asarray(cov, np.float64) @ r.T)[:2, :2] + np.eye(2) * floor_linear ** 2
    return np.linalg.inv(world)


def degeneracy_remap(climbed, start, information: np.ndarray, beam_information: float, prior_xy: np.ndarray):
    """The kernel's ``degeneracy_remap``: the Gaussian product along the scan's weakest direction."""
    values, vectors = np.linalg.eigh(information * beam_information)
    low, v = max(values[0], 0.0), vectors[:, 0]
    p = float(v @ prior_xy @ v)
    shift = float(v @ (np.asarray(climbed[:2]) - np.asarray(start[:2]))) * p / (low + p)
    return np.array([climbed[0] - v[0] * shift, climbed[1] - v[1] * shift, climbed[2]])


def remapped_climb(log_odds, origin, cell, prm: Params, ranges, angles, pose, anchor, cov, prior=None):
    """:func:`climb`, then (``prm.degeneracy``) the remap, the terms kept the climbed pose's:
    (pose, score, log-likelihood, matched, fragile)."""
    out, score, like, matched, fragile = climb(log_odds, origin, cell, prm, ranges, angles, pose, prior=prior)
    if not prm.degeneracy or score <= prm.minimum_score:
        return out, score, like, matched, fragile
    start = np.asarray(pose, np.float64)
    info = scan_information(log_odds, origin, cell, prm, ranges, angles, out)
    prior_xy = translation_information(anchor, cov, prm.linear_step * 0.5 ** prm.iterations)
    moved = degeneracy_remap(out, start, info, 2.0 / prm.likelihood_sigma, prior_xy)
    return moved, score, like, matched, fragile


def log_odds_of(occupied: np.ndarray, hit: float = 2.0, free: float = -2.0) -> np.ndarray:
    """float32 log-odds of a known map: ``hit`` on occupied cells, ``free`` elsewhere."""
    return np.where(occupied, hit, free).astype(np.float32)


def angle_diff(a, b):
    return (np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi


# --- a continuous synthetic room: walls as segments, the scan cast analytically -----------------
def box(x0, y0, x1, y1):
    """The four segments ((xa, ya), (xb, yb)) of an axis-aligned box."""
    return [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]


def segment_scan(segments, pose, angles, max_range: float) -> np.ndarray:
    """float32 ranges [m] from ``pose`` to the nearest segment along each beam (``max_range`` if none)."""
    seg = np.asarray(segments, np.float64)                       # (S, 2, 2)
    a = float(pose[2]) + np.asarray(angles, np.float64)
    d = np.stack([np.cos(a), np.sin(a)], -1)[:, None, :]          # (B, 1, 2)
    p0, e = seg[None, :, 0, :], (seg[:, 1, :] - seg[:, 0, :])[None]
    w = p0 - np.asarray(pose[:2], np.float64)[None, None, :]
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]  # noqa: E731
    den = cross(d, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(w, e) / den                                     # along the beam [m]
        s = cross(w, d) / den                                     # along the segment [0, 1]
    hit = (np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf).min(axis=1)
    return np.where(np.isfinite(t) & (t < max_range), t, max_range).astype(np.float32)


def rasterize(segments, width: int, height: int, origin, cell: float) -> np.ndarray:
    """bool (height, width): the cells a segment passes through (sampled every cell / 20), as a
    map built from the scans' end points marks the cells that hold them."""
    occ = np.zeros((height, width), bool)
    for (xa, ya), (xb, yb) in segments:
        n = int(np.ceil(np.hypot(xb - xa, yb - ya) / cell * 20)) + 1
        x, y = np.linspace(xa, xb, n), np.linspace(ya, yb, n)
        ix, iy = np.floor((x - origin[0]) / cell).astype(int), np.floor((y - origin[1]) / cell).astype(int)
        ok = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
        occ[iy[ok], ix[ok]] = True
    return occ
