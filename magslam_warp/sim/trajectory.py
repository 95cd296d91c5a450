"""Robot paths: routes with rounded corners, followed by a pure-pursuit controller.

The true motion is generated as controls (dt, speed, turn rate) per step and integrated with the
same exact arc model the filter uses (:func:`magslam_warp.recording.integrate_arc`), so dead
reckoning of the true controls reproduces the ground-truth poses exactly.
"""

from __future__ import annotations

import numpy as np

from magslam_warp.recording import integrate_arc, wrap_angle
from magslam_warp.sim.worlds import Route

_SAMPLE = 0.02  # [m] spacing of the densified reference path
LOOKAHEAD = 0.6
"""Pure-pursuit lookahead distance [m]. A step longer than it jumps past the point being steered
for, so the robot leaves the route (and the corridor) instead of following it."""
DT_QUANTUM = 2.0 ** -20
"""Step durations are whole multiples of this [s] (~0.95 us): float32 holds them exactly, their
float64 running sums are exact, and integer-nanosecond stamps (MCAP) round back to the same
float32 differences."""


def densify(route: Route) -> np.ndarray:
    """Reference path (x, y) [m] every ~2 cm along ``route`` with arcs at the corners, shape (n, 2)."""
    w = np.asarray(route.waypoints, dtype=np.float64)
    lengths = np.hypot(*np.diff(w, axis=0).T)
    dirs = np.diff(w, axis=0) / lengths[:, None]
    out = [w[:1]]
    cursor = w[0]
    for i in range(1, len(w) - 1):
        u_in, u_out = dirs[i - 1], dirs[i]
        cross = u_in[0] * u_out[1] - u_in[1] * u_out[0]
        phi = np.arccos(np.clip(np.dot(u_in, u_out), -1.0, 1.0))
        if phi < 1e-6:
            continue
        tan_half = np.tan(phi / 2.0)
        t = min(route.corner_radius * tan_half, 0.5 * lengths[i - 1], 0.5 * lengths[i])
        radius = t / tan_half
        a = w[i] - t * u_in
        out.append(_line(cursor, a))
        normal = np.array([-u_in[1], u_in[0]]) * np.sign(cross)
        centre = a + radius * normal
        start = np.arctan2(a[1] - centre[1], a[0] - centre[0])
        n = max(int(np.ceil(radius * phi / _SAMPLE)), 2)
        ang = start + np.sign(cross) * phi * np.arange(1, n + 1) / n
        out.append(centre + radius * np.column_stack([np.cos(ang), np.sin(ang)]))
        cursor = out[-1][-1]
    out.append(_line(cursor, w[-1]))
    return np.concatenate(out)


def _line(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(int(np.ceil(np.hypot(*(b - a)) / _SAMPLE)), 1)
    return a + (b - a) * (np.arange(1, n + 1) / n)[:, None]


def drive(route: Route, rng: np.random.Generator, *, speed: float, dt: float, dt_jitter: float,
          lookahead: float = LOOKAHEAD, max_turn_rate: float = 0.8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Follow ``route`` with pure pursuit and return the true motion.

    Args:
        route: The segment to drive.
        rng: Random generator (step durations, slow speed variation).
        speed: Cruise speed [m/s]; the robot slows to half of it in the tightest turns.
        dt: Nominal time between scans [s].
        dt_jitter: Relative jitter of dt (uniform in +-dt_jitter).
        lookahead: Pure-pursuit lookahead distance [m].
        max_turn_rate: Turn-rate limit [rad/s].

    Returns:
        ``(start, control, poses)``: start pose (x, y, yaw), shape (3,); true controls
        (dt [s], speed [m/s], turn rate [rad/s]) per step, shape (T, 3); poses after each step,
        shape (T, 3). ``poses[i]`` is ``control[i]`` applied to ``poses[i - 1]`` (to ``start``
        for i = 0).
    """
    path = densify(route)
    goal = path[-1]
    d0 = path[min(5, len(path) - 1)] - path[0]
    x, y, yaw = float(path[0, 0]), float(path[0, 1]), float(np.arctan2(d0[1], d0[0]))
    start = np.array([x, y, yaw])
    controls, poses = [], []
    idx, wobble = 0, 0.0
    max_steps = int(10 * len(path) * _SAMPLE / (speed * dt)) + 100
    for _ in range(max_steps):
        window = path[idx:idx + 100]
        idx += int(np.argmin(np.hypot(window[:, 0] - x, window[:, 1] - y)))
        dist_goal = np.hypot(goal[0] - x, goal[1] - y)
        ahead = path[idx:]
        far = np.flatnonzero(np.hypot(ahead[:, 0] - x, ahead[:, 1] - y) >= lookahead)
        target = ahead[far[0]] if far.size else goal
        alpha = wrap_angle(np.arctan2(target[1] - y, target[0] - x) - yaw)
        if idx >= len(path) - 2 or (not far.size and (dist_goal < 0.03 or abs(alpha) > np.pi / 2)):
            break
        wobble = 0.98 * wobble + rng.normal(0.0, 0.004)
        # On a 2^-20 s (~1 us) grid: exact in float32 and in float64 running sums, so every format
        # gives back the same dt and stamps (see DT_QUANTUM).
        step_dt = round(dt * (1.0 + rng.uniform(-dt_jitter, dt_jitter)) / DT_QUANTUM) * DT_QUANTUM
        v = speed * (1.0 + wobble)
        reach = max(np.hypot(target[0] - x, target[1] - y), 1e-6)
        w = float(np.clip(2.0 * v * np.sin(alpha) / reach, -max_turn_rate, max_turn_rate))
        v *= 1.0 - 0.5 * abs(w) / max_turn_rate
        if not far.size:
            v = min(v, dist_goal / step_dt)
        x, y, yaw = integrate_arc(x, y, yaw, v, w, step_dt)
        controls.append((step_dt, v, w))
        poses.append((x, y, yaw))
    return start, np.asarray(controls, dtype=np.float64), np.asarray(poses, dtype=np.float64)
