"""Small synthetic worlds for the engine tests (a box world with a NumPy laser), plus their checks.

The simulator package builds the real worlds; these tiny ones keep the engine tests independent
of it and fast.
"""

from __future__ import annotations

import numpy as np

from magslam_warp.recording import Recording, integrate_arc


def box_segments(xmin, ymin, xmax, ymax) -> np.ndarray:
    return np.array([[xmin, ymin, xmax, ymin], [xmax, ymin, xmax, ymax], [xmax, ymax, xmin, ymax],
                     [xmin, ymax, xmin, ymin]], float)


def room_world() -> np.ndarray:
    """A 12 m x 6 m room with two pillars and a box (segments x0, y0, x1, y1 [m])."""
    return np.concatenate([box_segments(-2, -3, 10, 3), box_segments(2, 1.8, 2.6, 2.4),
                           box_segments(6, -2.4, 6.5, -1.8), box_segments(4, -3, 5, -2.2)])


LOOP = ((70, 0.0), (32, np.pi / 6.4), (70, 0.0), (32, np.pi / 6.4))
"""The driven loop: (steps, turn rate [rad/s]) pieces at 0.5 m/s and 0.2 s per step."""


def loop_turn_rate(i: int) -> float:
    i = i % sum(n for n, _ in LOOP)
    for n, w in LOOP:
        if i < n:
            return w
        i -= n
    return 0.0


def laser(segments: np.ndarray, pose, angles: np.ndarray, range_max: float) -> np.ndarray:
    """Exact ranges from pose to the nearest segment, ``range_max + 1`` for no return."""
    x, y, th = pose
    d = np.stack([np.cos(th + angles), np.sin(th + angles)], 1)
    p = segments[:, :2]
    s = segments[:, 2:] - p
    denom = d[:, None, 0] * s[None, :, 1] - d[:, None, 1] * s[None, :, 0]
    qx, qy = p[None, :, 0] - x, p[None, :, 1] - y
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * s[None, :, 1] - qy * s[None, :, 0]) / denom
        u = (qx * d[:, None, 1] - qy * d[:, None, 0]) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(ok, t, np.inf).min(axis=1)
    return np.where(r < range_max, r, range_max + 1.0)


def mag_field(x, y) -> float:
    """A smooth synthetic anomaly [uT]."""
    return 30.0 + 8.0 * np.sin(0.9 * x) * np.cos(0.7 * y) + 5.0 * np.exp(-((x - 5) ** 2 + y**2) / 2)


def make_recording(steps: int = 204, seed: int = 0, hijack_at: int | None = None, beams: int = 61,
                   speed: float = 0.5, dt: float = 0.2) -> Recording:
    """Drive an oval loop in the room world (start (0, -1, 0)) with noisy odometry; optional hijack
    (the robot reappears at (1, -1, 0) on the first straight)."""
    rng = np.random.default_rng(seed)
    segs = room_world()
    angles = np.linspace(-np.pi / 2, np.pi / 2, beams).astype(np.float32)
    start = np.array([0.0, -1.0, 0.0])
    pose = start.copy()
    poses, ranges, control, mag = [], [], [], []
    hijack = np.zeros(steps, bool)
    for i in range(steps):
        if hijack_at is not None and i == hijack_at:
            pose = np.array([1.0, -1.0, 0.0])
            hijack[i] = True
        w = loop_turn_rate(i if hijack_at is None or i < hijack_at else i - hijack_at + 2)
        pose = np.array(integrate_arc(*pose, speed, w, dt))
        poses.append(pose)
        ranges.append(laser(segs, pose, angles.astype(float), 8.0) + rng.normal(0, 0.01, beams))
        control.append((dt, speed + rng.normal(0, 0.01), w + rng.normal(0, 0.01)))
        b = mag_field(pose[0], pose[1]) + rng.normal(0, 0.3)
        mag.append((b * np.cos(-pose[2]), b * np.sin(-pose[2]), -40.0))
    return Recording(time=np.arange(steps) * dt, ranges=np.array(ranges), beam_angles=angles, range_min=0.05,
                     range_max=8.0, no_return=8.0, control=np.array(control), mag=np.array(mag), hijack=hijack,
                     pose=np.array(poses), pose_kind="ground_truth", metadata={"source": "test-room", "mag_unit": "uT"})


def test_laser_helper_hits_the_room_walls():
    segs = box_segments(-1, -1, 1, 1)
    r = laser(segs, (0.0, 0.0, 0.0), np.array([0.0, np.pi / 2, np.pi / 4]), 8.0)
    np.testing.assert_allclose(r, [1.0, 1.0, np.sqrt(2)], rtol=1e-12)


def test_make_recording_is_valid_and_seeded():
    a, b = make_recording(30, seed=3), make_recording(30, seed=3)
    assert a.equals(b) and a.step_count == 30 and a.has_mag
