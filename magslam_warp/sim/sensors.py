"""Sensor models: a SICK LMS200-like laser, a 3-axis magnetometer with compass, wheel odometry.

All models are vectorised NumPy over steps and take an explicit ``np.random.Generator``.

Laser: 181 beams from -90 deg (right) to +90 deg (left) in 1 deg steps, mounted at the robot's
origin. Ranges are exact ray/segment intersections plus Gaussian noise, rounded to the sensor's
1 cm resolution. The LMS200 reaches 81.87 m in its cm mode, but returns off grazing or dark
surfaces far away are unreliable, so the simulator applies a practical ``max_range`` (default
20 m): anything farther, and beams that hit nothing, read ``NO_RETURN`` (81.87 m, the value the
paper's logs hold). A dropout (probability ``dropout_rate`` per beam) also reads ``NO_RETURN``,
like the isolated 81.87 values in the paper's Fig. 3.
"""

from __future__ import annotations

import numpy as np

from magslam_warp.sim.magnetic import MagneticField, SENSOR_HEIGHT, body_frame, compass_heading

BEAM_COUNT = 181
"""Beams per scan."""
BEAM_ANGLES = np.radians(np.linspace(-90.0, 90.0, BEAM_COUNT)).astype(np.float32)
"""Beam angles in the body frame [rad], right to left."""
NO_RETURN = 81.87
"""Value [m] a beam reads when nothing returned (SICK LMS200 in cm mode)."""
RANGE_MIN = 0.05
"""Smallest range [m] the laser reports."""


def cast_rays(poses: np.ndarray, angles: np.ndarray, segments: np.ndarray, max_range: float,
              chunk: int = 32) -> np.ndarray:
    """Exact ranges [m] from poses along beams to the nearest segment, ``inf`` where none is hit.

    Args:
        poses: Sensor poses (x [m], y [m], yaw [rad]), shape (N, 3).
        angles: Beam angles in the body frame [rad], shape (B,).
        segments: Obstacles (x0, y0, x1, y1) [m], shape (S, 4).
        max_range: Segments farther than this from every pose of a chunk are skipped [m]; hits
            beyond it are reported as ``inf``.
        chunk: Poses processed together; segments are prefiltered per chunk to those within
            ``max_range`` of the chunk's poses.

    Returns:
        Ranges, shape (N, B), float64.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    out = np.full((len(poses), len(angles)), np.inf)
    a, e = segments[:, :2], segments[:, 2:] - segments[:, :2]
    for start in range(0, len(poses), chunk):
        p = poses[start:start + chunk]
        keep = _near_segments(p[:, :2], segments, max_range)
        if not np.any(keep):
            continue
        ak, ek = a[keep], e[keep]
        theta = p[:, 2:3] + np.asarray(angles, dtype=np.float64)[None, :]
        dx, dy = np.cos(theta)[:, :, None], np.sin(theta)[:, :, None]           # (n, B, 1)
        wx = (ak[None, :, 0] - p[:, 0:1])[:, None, :]                              # (n, 1, S)
        wy = (ak[None, :, 1] - p[:, 1:2])[:, None, :]
        ex, ey = ek[None, None, :, 0], ek[None, None, :, 1]
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * ey - wy * ex) / denom
            u = (wx * dy - wy * dx) / denom
        hit = (np.abs(denom) > 1e-12) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
        r = np.where(hit, t, np.inf).min(axis=2)
        r[r > max_range] = np.inf
        out[start:start + chunk] = r
    return out


def _near_segments(xy: np.ndarray, segments: np.ndarray, reach: float) -> np.ndarray:
    """Segments whose closest point lies within ``reach`` of the box around ``xy``."""
    lo, hi = xy.min(axis=0) - reach, xy.max(axis=0) + reach
    smin = np.minimum(segments[:, :2], segments[:, 2:])
    smax = np.maximum(segments[:, :2], segments[:, 2:])
    return np.all((smax >= lo) & (smin <= hi), axis=1)


def laser_scans(poses: np.ndarray, segments: np.ndarray, rng: np.random.Generator, *, max_range: float,
                noise: float, dropout_rate: float, resolution: float) -> np.ndarray:
    """Simulated scans [m], shape (N, BEAM_COUNT), float32, ``NO_RETURN`` for no return.

    Args:
        poses: True robot poses (x [m], y [m], yaw [rad]), shape (N, 3).
        segments: World obstacles (x0, y0, x1, y1) [m], shape (S, 4).
        rng: Random generator (noise, then dropouts).
        max_range: Practical maximum range [m]; farther hits read ``NO_RETURN``.
        noise: Standard deviation of the Gaussian range noise [m].
        dropout_rate: Probability that a beam reads ``NO_RETURN`` regardless of the scene.
        resolution: Range quantum [m] (0 keeps full precision).
    """
    exact = cast_rays(poses, BEAM_ANGLES, segments, max_range)
    measured = exact + rng.normal(0.0, noise, exact.shape) if noise > 0 else exact.copy()
    if resolution > 0:
        measured = np.round(measured / resolution) * resolution
    measured = np.maximum(measured, RANGE_MIN)
    no_return = ~np.isfinite(exact) | (measured >= max_range) | (rng.random(exact.shape) < dropout_rate)
    measured[no_return] = NO_RETURN
    return measured.astype(np.float32)


def magnetometer(field: MagneticField, poses: np.ndarray, rng: np.random.Generator, *,
                 noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame 3-axis readings [uT] and compass headings [rad] at ``poses``.

    Returns:
        ``(mag, compass)``: mag (Bx, By, Bz) in the body frame (x forward, y left, z up) with
        Gaussian noise of ``noise`` uT per axis, shape (N, 3); compass = atan2(By, Bx) of the
        noisy reading (clockwise from magnetic north, see :func:`compass_heading`), shape (N,).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    world = field.at(np.column_stack([poses[:, :2], np.full(len(poses), SENSOR_HEIGHT)]))
    body = body_frame(world, poses[:, 2]) + rng.normal(0.0, noise, world.shape)
    return body, compass_heading(body)


def odometry(true_control: np.ndarray, rng: np.random.Generator, *, speed_noise: float, speed_bias: float,
             turn_noise: float, turn_scale: float, turn_bias: float) -> np.ndarray:
    """Logged odometry (dt, speed, turn rate) from the true control, shape (N, 3) -> (N, 3).

    The logged speed is ``v * (1 + b_v + n)`` and the logged turn rate ``w * (1 + b_s) + b_w + m``,
    with per-recording constants b_v ~ N(0, speed_bias), b_s ~ N(0, turn_scale),
    b_w ~ N(0, turn_bias) [rad/s] and per-step noise n ~ N(0, speed_noise),
    m ~ N(0, turn_noise) [rad/s]. dt (from the clock) is exact.
    """
    c = np.asarray(true_control, dtype=np.float64)
    n = len(c)
    b_v, b_s, b_w = rng.normal(0.0, speed_bias), rng.normal(0.0, turn_scale), rng.normal(0.0, turn_bias)
    speed = c[:, 1] * (1.0 + b_v + rng.normal(0.0, speed_noise, n))
    turn = c[:, 2] * (1.0 + b_s) + b_w + rng.normal(0.0, turn_noise, n)
    return np.column_stack([c[:, 0], speed, turn])
