"""Recording.odometry: the odometry's exact increments where a control arc cannot hold them.

A (dt, speed, turn rate) arc has two degrees of freedom for the three of a planar move; a robot
that drives and then turns between two scans (a log that scans every metre, or at half the rate)
ends off the arc. The CARMEN reader keeps the laser lines' odometry increments, the odometry
motion model and its prior compose them, and logs whose moves are arcs read as before.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
import warp as wp

from magslam_warp.errors import MagslamError
from magslam_warp.io.carmen import read_carmen, write_carmen
from magslam_warp.kernels.motion import launch_motion
from magslam_warp.kernels.motion_prior import launch_prior_accumulate
from magslam_warp.recording import Recording, arc_increments, integrate_arc, pose_increments

ZERO = dict(speed_error=0.0, speed_error_ratio=0.0, turn_rate_error=0.0, turn_rate_error_ratio=0.0,
            srr=0.0, srt=0.0, str_=0.0, stt=0.0)


def _log(tmp_path, poses, name="run.log"):
    lines = [f"FLASER 4 2.0 2.0 2.0 2.0 {x} {y} {th} {x} {y} {th} {k + 1.0} nohost {k + 1.0}"
             for k, (x, y, th) in enumerate(poses)]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_carmen(path)


def test_drive_then_turn_keeps_the_exact_increment_that_the_arc_loses(tmp_path):
    # 1 m straight ahead, then a quarter turn in place, between two scans
    rec = _log(tmp_path, [(0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2), (1.0, 1.0, math.pi / 2)])
    assert rec.odometry is not None
    np.testing.assert_allclose(rec.odometry, [[0, 0, 0], [1.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0]], atol=1e-6)
    # the arc keeps the turn and the chord (1 m) but points it along the mid heading, 45 deg
    arc = arc_increments(rec.control)[1]
    np.testing.assert_allclose(arc[:2], [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-5)
    np.testing.assert_allclose(rec.dead_reckoning(), [[0, 0, 0], [1, 0, math.pi / 2], [1, 1, math.pi / 2]],
                               atol=1e-6)


def test_arc_moves_read_as_before_without_increments(tmp_path):
    # poses on one arc of the control (and straight lines) are what the control already says
    poses = [(0.0, 0.0, 0.0)]
    for _ in range(4):
        poses.append(integrate_arc(*poses[-1], 0.5, 0.3, 1.0))
    rounded = [tuple(round(float(v), 6) for v in p) for p in poses]
    rec = _log(tmp_path, rounded)
    assert rec.odometry is None
    # the arcs alone hold the odometry: dead reckoning them gives the logged poses back
    np.testing.assert_allclose(rec.dead_reckoning(), rounded, atol=1e-5)


def test_pose_increments_invert_dead_reckoning():
    rng = np.random.default_rng(4)
    inc = np.column_stack([rng.uniform(-1, 1, 30), rng.uniform(-0.5, 0.5, 30), rng.uniform(-3, 3, 30)])
    inc[0] = 0
    rec = Recording(time=np.arange(30.0), ranges=np.ones((30, 2)), beam_angles=[-0.1, 0.1], range_min=0.0,
                    range_max=5.0, no_return=5.0, control=np.column_stack([np.ones(30), np.zeros((30, 2))]),
                    odometry=inc)
    np.testing.assert_allclose(pose_increments(rec.dead_reckoning()), rec.odometry, atol=1e-5)
    assert rec.select(np.arange(3, 9)).odometry.shape == (6, 3)
    assert rec.equals(dataclasses.replace(rec)) and not rec.equals(dataclasses.replace(rec, odometry=None))


def test_non_finite_increments_are_refused_at_their_step():
    with pytest.raises(MagslamError, match="odometry .* not finite at step 1"):
        Recording(time=[0.0, 1.0], ranges=np.ones((2, 2)), beam_angles=[-0.1, 0.1], range_min=0.0, range_max=5.0,
                  no_return=5.0, control=np.zeros((2, 3)), odometry=[[0, 0, 0], [np.nan, 0, 0]])


def test_the_carmen_writer_carries_the_increments(tmp_path):
    rec = _log(tmp_path, [(0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2), (1.5, 1.0, 2.0)])
    write_carmen(rec, tmp_path / "back.log")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        back = read_carmen(tmp_path / "back.log")
    np.testing.assert_allclose(back.odometry, rec.odometry, atol=1e-6)
    np.testing.assert_array_equal(back.control, rec.control)


def _i32(values):
    return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device="cpu")


@pytest.mark.parametrize("columns", [3, 6])
def test_the_odometry_model_composes_the_increment_columns_else_the_arc(columns):
    control = np.array([[1.0, 1.0, math.pi / 2, 1.0, 0.0, math.pi / 2]], np.float32)[:, :columns]
    poses = np.array([[[0.0, 0.0, 0.0], [2.0, -1.0, math.pi / 2]]], np.float32)
    particles = wp.array(poses, dtype=wp.vec3, device="cpu")
    launch_motion(particles, _i32([2]), _i32([1]), _i32([0]), _i32([5]), _i32([[0]]), _i32([0]),
                  wp.array(control, dtype=wp.float32, device="cpu"), wp.array([np.nan], dtype=wp.float32),
                  wp.array([np.nan], dtype=wp.float32), reloc_noise_scale=1.0, compass_error=0.0, model=1,
                  device="cpu", **ZERO)
    got = particles.numpy()[0]
    inc = (1.0, 0.0, math.pi / 2) if columns == 6 else arc_increments(control[:, :3])[0]
    for start, end in zip(poses[0], got):
        c, s = math.cos(start[2]), math.sin(start[2])
        want = (start[0] + c * inc[0] - s * inc[1], start[1] + s * inc[0] + c * inc[1])
        np.testing.assert_allclose(end[:2], want, atol=1e-5)
    # the motion prior's mean is the same increment, composed over entries
    delta = wp.zeros(1, dtype=wp.vec3, device="cpu")
    cov = wp.zeros(1, dtype=wp.mat33, device="cpu")
    on = wp.zeros(1, dtype=wp.int32, device="cpu")
    launch_prior_accumulate(_i32([1]), _i32([1]), _i32([0]), _i32([0]), _i32([[0, 0]]),
                            wp.array(control, dtype=wp.float32, device="cpu"), delta, cov, on, model=1,
                            reloc_noise_scale=1.0, device="cpu", **ZERO)
    np.testing.assert_allclose(delta.numpy()[0], inc, atol=1e-5)


def _drive_then_turn(steps: int = 12, beams: int = 31) -> Recording:
    """0.5 m straight ahead then 0.5 rad in place between consecutive scans, in a room: the arc of each
    step (length, turn) ends 0.12 m off the odometry's own move."""
    from magslam_warp.io._common import motion_from_poses
    from test_engine_support import laser, room_world
    angles = np.linspace(-np.pi / 2, np.pi / 2, beams)
    poses = [np.array([-1.0, -1.0, 0.0])]
    for _ in range(steps - 1):
        x, y, th = poses[-1]
        poses.append(np.array([x + 0.5 * math.cos(th), y + 0.5 * math.sin(th), th + 0.5]))
    poses = np.array(poses)
    time = np.arange(steps, dtype=float)
    speed_turn = motion_from_poses(time, poses)
    ranges = [laser(room_world(), p, angles, 8.0) for p in poses]
    return Recording(time=time, ranges=np.array(ranges), beam_angles=angles, range_min=0.05, range_max=8.0,
                     no_return=9.0, control=np.column_stack([np.r_[0.0, np.ones(steps - 1)], speed_turn]),
                     odometry=pose_increments(poses), pose=poses, pose_kind="ground_truth")


def test_the_engine_composes_the_exact_increments_only_when_asked():
    from magslam_warp.engine import FilterConfig, RunSpec, run_batch
    rec = _drive_then_turn()
    cfg = FilterConfig(particle_count=4, hijack_particle_count=4, motion_model="odometry", odom_srr=0.0,
                       odom_srt=0.0, odom_str=0.0, odom_stt=0.0, compass_error=0.0)

    def path(config, recording=rec):
        result, = run_batch(recording, config, [RunSpec(seed=3, mode="laser")], device="cpu")
        return result.trajectory.astype(np.float64)

    arcs = dataclasses.replace(rec, odometry=None)
    # the default is the control's arc, bit for bit as a recording without increments
    np.testing.assert_array_equal(path(cfg), path(cfg, arcs))
    exact = path(cfg.replace(exact_odometry=True))
    np.testing.assert_array_equal(exact, path(cfg.replace(exact_odometry=True)))        # same seed, same result
    # without noise every particle follows the odometry: exactly, or along the arcs
    np.testing.assert_allclose(exact[:, :2], rec.dead_reckoning(start=exact[0])[:, :2], atol=1e-4)
    np.testing.assert_allclose(path(cfg)[:, :2], arcs.dead_reckoning(start=exact[0])[:, :2], atol=1e-4)
    assert np.abs(path(cfg)[:, :2] - exact[:, :2]).max() > 0.1


def test_the_particle_design_composes_the_exact_increments():
    """``--map particle`` is GMapping's filter, whose motion model takes the odometry's pose difference
    (``drawFromMotion(p, pnew, pold)``): without noise its path is the exact odometry's, where the
    FilterConfig default (the paper's filter's) still composes the arcs."""
    from magslam_warp.engine import RunSpec, run_batch
    from magslam_warp.engine.config import FilterConfig, design_config
    rec = _drive_then_turn()
    quiet = dict(particle_count=4, hijack_particle_count=4, odom_srr=0.0, odom_srt=0.0, odom_str=0.0,
                 odom_stt=0.0, odom_noise_prior=0.0, compass_error=0.0)

    def path(config):
        result, = run_batch(rec, config, [RunSpec(seed=1, mode="laser")], device="cpu")
        return result.trajectory.astype(np.float64)

    particle = path(design_config("particle", proposal="none").replace(**quiet))
    np.testing.assert_allclose(particle[:, :2], rec.dead_reckoning(start=particle[0])[:, :2], atol=1e-4)
    arcs = path(FilterConfig(motion_model="odometry", **quiet))
    np.testing.assert_allclose(arcs[:, :2], dataclasses.replace(rec, odometry=None)
                               .dead_reckoning(start=arcs[0])[:, :2], atol=1e-4)


@pytest.mark.parametrize("poses, stamps, line, what", [
    # each number fits float32, the odometry's move between two scans does not (the increment)
    ([(0.0, 0.0, 0.0), (3e38, 0.0, 0.0), (-3e38, 0.0, 1.0)], [0.0, 1e9, 2e9], 3, "odometry increment"),
    # ... nor its speed over the time between them (the control)
    ([(0.0, 0.0, 0.0), (3e38, 0.0, 0.0), (-3e38, 0.0, 0.0)], [0.0, 1.0, 2.0], 3, "speed"),
    # ... nor the time between two stamps (dt)
    ([(0.0, 0.0, 0.0)] * 3, [-3e38, 3e38, 3.1e38], 2, "time from the previous scan"),
])
def test_moves_and_times_beyond_float32_are_refused_at_their_line(tmp_path, poses, stamps, line, what):
    """The reader refuses a value of the file beyond float32 at its line; a difference of two such
    values (a step's dt, speed or odometry increment) can be beyond it too, and is refused the same
    way: one error naming the file and the scan's line, no NumPy overflow warning and no
    'not finite at step' of the cast value."""
    text = "\n".join(f"FLASER 4 2.0 2.0 2.0 2.0 {x} {y} {th} {x} {y} {th} {t} nohost {t}"
                     for (x, y, th), t in zip(poses, stamps))
    path = tmp_path / "run.log"
    path.write_text(text + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(MagslamError, match=rf"run\.log:{line}: .*{what}.* beyond float32"):
            read_carmen(path)
