"""Plain NumPy references of the Warp kernels in ``kernels/`` (float64 unless stated otherwise).

Each function restates what a kernel documents, written the obvious way (loops, sorting,
``np.searchsorted``) rather than the way the kernel does it, so that a test comparing the two
checks the kernel and not a copy of it. The random streams are reproduced bit for bit, which
lets the tests compare sampled motion, resampling and hijack resets exactly.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

MASK32 = 0xFFFFFFFF


# --- random streams (kernels/rng.py and Warp's rand.h) -------------------------------------
def pcg_hash(v) -> np.ndarray:
    """PCG-RXS-M-XS hash of uint32 values (as uint64 arrays holding 32-bit values)."""
    v = np.asarray(v, dtype=np.int64).astype(np.uint64) & np.uint64(MASK32)
    b = (v * np.uint64(747796405) + np.uint64(2891336453)) & np.uint64(MASK32)
    c = (((b >> ((b >> np.uint64(28)) + np.uint64(4))) ^ b) * np.uint64(277803737)) & np.uint64(MASK32)
    return (c >> np.uint64(22)) ^ c


def stream_state(seed, entry, purpose, index) -> np.ndarray:
    """State of ``kernels.rng.stream(seed, entry, purpose, index)`` (broadcast over the inputs)."""
    m = np.uint64(MASK32)
    h = pcg_hash(seed)
    h = pcg_hash((h + np.asarray(entry, np.uint64)) & m)
    h = pcg_hash((h + np.asarray(purpose, np.uint64)) & m)
    return pcg_hash((h + pcg_hash(index)) & m)   # wp.rand_init(seed=h, offset=index)


def uniforms(seed, entry, purpose, index, count: int) -> np.ndarray:
    """The first ``count`` ``wp.randf`` draws of each stream, shape (..., count), exact float32 values."""
    state = stream_state(seed, entry, purpose, index)
    out = []
    for _ in range(count):
        state = pcg_hash(state)
        out.append((state >> np.uint64(8)).astype(np.float64) * 2.0**-24)
    return np.stack(out, axis=-1)


PURPOSE_MOTION, PURPOSE_HIJACK, PURPOSE_RESAMPLE = 1, 2, 3


# --- statistics helpers --------------------------------------------------------------------
def chi2_upper(dof: int, alpha: float) -> float:
    """Upper ``alpha`` quantile of the chi-square distribution (Wilson-Hilferty; good for dof >= 10)."""
    z = NormalDist().inv_cdf(1.0 - alpha)
    k = float(dof)
    return k * (1.0 - 2.0 / (9.0 * k) + z * math.sqrt(2.0 / (9.0 * k))) ** 3


def chi2_lower(dof: int, alpha: float) -> float:
    """Lower ``alpha`` quantile of the chi-square distribution (Wilson-Hilferty)."""
    z = NormalDist().inv_cdf(alpha)
    k = float(dof)
    return k * (1.0 - 2.0 / (9.0 * k) + z * math.sqrt(2.0 / (9.0 * k))) ** 3


def ks_uniform(samples, lo: float, hi: float) -> float:
    """Kolmogorov-Smirnov statistic D of samples against U(lo, hi)."""
    u = np.sort((np.asarray(samples, np.float64) - lo) / (hi - lo))
    n = u.size
    i = np.arange(1, n + 1)
    return float(max(np.max(i / n - u), np.max(u - (i - 1) / n)))


def ks_critical(n: int, alpha: float) -> float:
    """Asymptotic KS critical value sqrt(-ln(alpha / 2) / 2) / sqrt(n)."""
    return math.sqrt(-0.5 * math.log(alpha / 2.0)) / math.sqrt(n)


# --- motion (kernels/motion.py) -------------------------------------------------------------
def wrap_angle(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a, np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def arc(pose: np.ndarray, speed, turn_rate, dt) -> np.ndarray:
    """Constant-speed, constant-turn-rate motion of poses (n, 3) over dt (straight below 1e-6 rad/s)."""
    x, y, yaw = pose[..., 0], pose[..., 1], pose[..., 2]
    speed = np.broadcast_to(np.asarray(speed, np.float64), x.shape)
    turn_rate = np.broadcast_to(np.asarray(turn_rate, np.float64), x.shape)
    straight = np.abs(turn_rate) < 1e-6
    safe = np.where(straight, 1.0, turn_rate)
    r = speed / safe
    yaw2 = yaw + turn_rate * dt
    xs = np.where(straight, x + speed * dt * np.cos(yaw), x + r * (np.sin(yaw2) - np.sin(yaw)))
    ys = np.where(straight, y + speed * dt * np.sin(yaw), y - r * (np.cos(yaw2) - np.cos(yaw)))
    return np.stack([xs, ys, wrap_angle(np.where(straight, yaw, yaw2))], axis=-1)


def motion(pose, control, seed, entry, *, speed_error, speed_error_ratio, turn_rate_error,
           turn_rate_error_ratio, scale=1.0, compass=None, compass_error=0.0) -> np.ndarray:
    """The motion kernel for one run: poses (n, 3), control (dt, v, w), the run's seed and entry."""
    dt, v, w = (float(c) for c in control)
    n = pose.shape[0]
    u = uniforms(seed, entry, PURPOSE_MOTION, np.arange(n), 2)
    ev = scale * (speed_error + speed_error_ratio * abs(v))
    ew = scale * (turn_rate_error + turn_rate_error_ratio * abs(w))
    out = arc(pose, v + ev * (2.0 * u[:, 0] - 1.0), w + ew * (2.0 * u[:, 1] - 1.0), dt)
    if compass is not None and compass_error > 0:
        d = wrap_angle(out[:, 2] - compass)
        out[:, 2] = np.where(d > compass_error, wrap_angle(compass + compass_error),
                             np.where(d < -compass_error, wrap_angle(compass - compass_error), out[:, 2]))
    return out


# --- ray casting (kernels/raycast.py) -------------------------------------------------------
def ray_cells(width: int, height: int, gx: float, gy: float, angle: float, t_stop: float):
    """Cells (ix, iy, t_enter [cells]) crossed by the ray from (gx, gy) [cells] inside the grid box,
    in order, for t_enter < t_stop.

    Found by sorting every crossing of a grid line and taking the cell of each piece's midpoint,
    not by stepping like the kernel does.
    """
    dx, dy = math.cos(angle), math.sin(angle)
    t_min, t_max = 0.0, float(t_stop)
    for g, d, size in ((gx, dx, width), (gy, dy, height)):
        if abs(d) < 1e-300:
            if g < 0 or g >= size:
                return []
            continue
        t0, t1 = (0.0 - g) / d, (size - g) / d
        t_min, t_max = max(t_min, min(t0, t1)), min(t_max, max(t0, t1))
    if t_min >= t_max:
        return []
    cuts = [t_min]
    for g, d in ((gx, dx), (gy, dy)):
        if abs(d) < 1e-300:
            continue
        k = np.arange(math.floor(min(g + t_min * d, g + t_max * d)), math.ceil(max(g + t_min * d, g + t_max * d)) + 1)
        t = (k - g) / d
        cuts.extend(t[(t > t_min) & (t < t_max)].tolist())
    cuts = np.unique(np.array(cuts))
    ends = np.append(cuts[1:], t_max)
    mid = (cuts + ends) / 2
    ix = np.floor(gx + mid * dx).astype(int)
    iy = np.floor(gy + mid * dy).astype(int)
    keep = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
    return [(int(a), int(b), float(t)) for a, b, t in zip(ix[keep], iy[keep], cuts[keep])]


def cast(occupied: np.ndarray, gx: float, gy: float, angle: float, max_cells: float) -> float:
    """Distance [cells] to the entry of the first occupied cell (0 inside one), else ``max_cells``."""
    height, width = occupied.shape
    for ix, iy, t in ray_cells(width, height, gx, gy, angle, max_cells):
        if occupied[iy, ix]:
            return t
    return float(max_cells)


# --- distance fields of the benchmark ray casts (benchmarks/raycast_variants.py) ---------------
def chessboard_field(occupied: np.ndarray, cap: int = 255) -> np.ndarray:
    """uint8 (H, W): L-infinity distance [cells] to the nearest occupied cell (0 on one), by brute force."""
    height, width = occupied.shape
    oy, ox = np.nonzero(occupied)
    iy, ix = np.mgrid[0:height, 0:width]
    if oy.size == 0:
        return np.full((height, width), cap, np.uint8)
    d = np.max(np.abs(np.stack([ix[..., None] - ox, iy[..., None] - oy])), axis=0).min(axis=-1)
    return np.minimum(d, cap).astype(np.uint8)


def quadrant_field(occupied: np.ndarray, sx: int, sy: int, cap: int = 255) -> np.ndarray:
    """uint8 (H, W): L-infinity distance [cells] to the nearest occupied cell (ox, oy) with
    (ox - ix) * sx >= 0 and (oy - iy) * sy >= 0 (the quadrant a ray moving by (sx, sy) can reach),
    by brute force; ``cap`` where there is none."""
    height, width = occupied.shape
    oy, ox = np.nonzero(occupied)
    out = np.full((height, width), cap, np.int64)
    for y in range(height):
        for x in range(width):
            m = ((ox - x) * sx >= 0) & ((oy - y) * sy >= 0)
            if m.any():
                out[y, x] = np.maximum(np.abs(ox[m] - x), np.abs(oy[m] - y)).min()
    return np.minimum(out, cap).astype(np.uint8)


def tiled(values: np.ndarray, tile: int = 8) -> np.ndarray:
    """Flat layout of (H, W) values in tile x tile tiles (tiles row-major, cells row-major inside),
    padded with the cap value 255."""
    height, width = values.shape
    th, tw = -(-height // tile), -(-width // tile)
    out = np.full(th * tw * tile * tile, 255, values.dtype)
    for y in range(height):
        for x in range(width):
            out[((y // tile) * tw + x // tile) * tile * tile + (y % tile) * tile + x % tile] = values[y, x]
    return out


# --- laser score (kernels/laser.py) ---------------------------------------------------------
def laser_terms(occupied, origin, cell, pose, ranges, angles, *, beam_stride, max_range, range_max):
    """(measured z, expected range) [m] of each scored beam of one particle, NaN dropouts removed.

    Beam angles are added in float32 as the kernel does, so both cast the same direction.
    """
    max_cells = float(np.float32(max_range) / np.float32(cell))
    gx, gy = (pose[0] - origin[0]) / cell, (pose[1] - origin[1]) / cell
    zs, es = [], []
    for b in range(0, len(angles), beam_stride):
        z = float(ranges[b])
        if math.isnan(z):
            continue
        if z >= range_max or z > max_range:
            z = max_range
        a = float(np.float32(pose[2]) + np.float32(angles[b]))
        e = min(cast(occupied, gx, gy, a, max_cells) * cell, max_range)
        zs.append(z)
        es.append(e)
    return np.array(zs), np.array(es)


def count_score(z, e, tolerance, temperature) -> float:
    """The paper's matching-beam count over the temperature."""
    return float(np.count_nonzero(np.abs(e - z) < tolerance)) / temperature


def beam_score(z, e, *, max_range, temperature, sigma_hit, lambda_short, z_hit, z_short, z_max, z_rand) -> float:
    """Sum of the log beam-mixture probabilities (hit, short, max, random) over the temperature."""
    p = z_hit * np.exp(-0.5 * ((z - e) / sigma_hit) ** 2) / (sigma_hit * math.sqrt(2 * math.pi)) + z_rand / max_range
    short = z_short * lambda_short * np.exp(-lambda_short * z) / (1.0 - np.exp(-lambda_short * e) + 1e-12)
    p = p + np.where(z < e, short, 0.0) + np.where(z >= max_range, z_max, 0.0)
    return float(np.sum(np.log(p))) / temperature


# --- magnetic map (kernels/magnetic.py) -----------------------------------------------------
def mag_fill(total: np.ndarray, count: np.ndarray, radius_cells: float) -> np.ndarray:
    """Known cells: their mean; unknown ones: the 1/d^2-weighted mean of the known cells with
    centre distance d <= radius [cells]; NaN when none. Arrays (H, W)."""
    height, width = count.shape
    mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    out = mean.copy()
    ky, kx = np.nonzero(count > 0)
    for iy in range(height):
        for ix in range(width):
            if count[iy, ix] > 0:
                continue
            d2 = (kx - ix) ** 2 + (ky - iy) ** 2
            near = d2 <= radius_cells**2
            if np.any(near):
                w = 1.0 / d2[near]
                out[iy, ix] = np.sum(w * mean[ky[near], kx[near]]) / np.sum(w)
    return out


def bilinear(values: np.ndarray, u: float, v: float) -> float:
    """Bilinear value at (u, v) [cells] between the four surrounding cell centres (i + 0.5);
    unknown (NaN) or outside corners are dropped and the rest renormalised; NaN when none is left."""
    height, width = values.shape
    i0, j0 = math.floor(u - 0.5), math.floor(v - 0.5)
    au, av = (u - 0.5) - i0, (v - 0.5) - j0
    num = den = 0.0
    for i, wu in ((i0, 1 - au), (i0 + 1, au)):
        for j, wv in ((j0, 1 - av), (j0 + 1, av)):
            if 0 <= i < width and 0 <= j < height and wu * wv > 0 and not math.isnan(values[j, i]):
                num += wu * wv * values[j, i]
                den += wu * wv
    return num / den if den > 0 else math.nan


# --- occupancy map update (kernels/mapping.py) ----------------------------------------------
def scan_marks(width, height, origin, cell, pose, ranges, angles, *, beam_stride, range_min, range_max,
               free_clear_limit, log_odds, occupied_threshold) -> np.ndarray:
    """Marks (H, W) of one scan: 1 free, 2 occupied (occupied beats free), 0 untouched.

    A return in [range_min, range_max) frees the cells the beam enters before its end point and
    occupies the cell holding the end point (when that lies inside the grid); a no-return reading
    frees the cells entered before ``free_clear_limit`` up to, not including, the first cell whose
    log-odds in ``log_odds`` (H, W), the map before this scan, exceed ``occupied_threshold``; NaN
    and short readings are skipped. Beam directions are formed in float32 as the kernel does.
    """
    marks = np.zeros((height, width), np.int8)
    gx, gy = (pose[0] - origin[0]) / cell, (pose[1] - origin[1]) / cell
    for b in range(0, len(angles), beam_stride):
        z = float(ranges[b])
        if math.isnan(z) or z < range_min:
            continue
        hit = z < range_max
        d_end = (z if hit else free_clear_limit) / cell
        a = float(np.float32(pose[2]) + np.float32(angles[b]))
        cells = ray_cells(width, height, gx, gy, a, d_end)
        ex, ey = gx + d_end * math.cos(a), gy + d_end * math.sin(a)
        end_inside = 0 <= ex < width and 0 <= ey < height
        for n, (ix, iy, _) in enumerate(cells):
            if not hit and log_odds[iy, ix] > occupied_threshold:
                break
            occupied = hit and end_inside and n == len(cells) - 1
            marks[iy, ix] = max(marks[iy, ix], 2 if occupied else 1)
    return marks


def apply_marks(log_odds: np.ndarray, marks: np.ndarray, *, occupied, free, lo, hi) -> np.ndarray:
    """Each marked cell once: clamp(l + occupied or free, lo, hi)."""
    delta = np.where(marks == 2, occupied, np.where(marks == 1, free, 0.0))
    return np.where(marks > 0, np.clip(log_odds + delta, lo, hi), log_odds)
