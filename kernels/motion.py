"""Motion model (paper II.A.2): speed and turn rate drawn uniformly around the logged control.

Each particle draws ``speed + U(-e_v, e_v)`` and ``turn_rate + U(-e_w, e_w)`` with
``e_v = speed_error + speed_error_ratio * |speed|`` [m/s] and
``e_w = turn_rate_error + turn_rate_error_ratio * |turn_rate|`` [rad/s], and integrates the
exact constant-speed, constant-turn-rate arc over ``dt`` (a straight line when the turn rate is
below 1e-6 rad/s). An optional compass constraint clamps the yaw to within ``compass_error``
[rad] of the compass heading (moved into the SLAM frame by a per-run offset).

The odometry model (``model`` 1, GMapping's ``MotionModel::drawFromMotion``) takes the odometry
increment (dx, dy, dyaw) in the robot frame: columns 3-5 of ``control`` where the engine uploads the
recording's exact increments (``Recording.odometry``, with ``FilterConfig.exact_odometry``), else the
control's arc over ``dt`` from the origin (:func:`odometry_increment`); each particle adds Gaussian
noise of standard deviations ``srr |dx| + str |dyaw| + 0.3 srr |dy|`` to dx,
``srr |dy| + str |dyaw| + 0.3 srr |dx|`` to dy and ``stt |dyaw| + srt sqrt(dx^2 + dy^2)`` to dyaw,
and composes the noisy increment onto its pose; ``srt`` and ``stt`` times a per-run heading scale
(learned from the run's scan matches, :mod:`magslam_warp.kernels.odometry_noise`; 1 where none
is). While relocalising both models scale their noise by ``reloc_noise_scale`` instead.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.rng import PURPOSE_MOTION, stream
from magslam_warp.kernels.tiles import slot_dim

MOTION_MODELS = {"velocity": 0, "odometry": 1}
"""Motion model names and their kernel codes."""


@wp.func
def wrap_angle(a: float) -> float:
    """Wrap an angle [rad] to [-pi, pi)."""
    two_pi = 2.0 * wp.pi
    return a - two_pi * wp.floor((a + wp.pi) / two_pi)


@wp.func
def integrate_arc(pose: wp.vec3, speed: float, turn_rate: float, dt: float) -> wp.vec3:
    """Exact arc motion of pose (x [m], y [m], yaw [rad]) over dt [s]."""
    yaw = pose[2]
    if wp.abs(turn_rate) < 1.0e-6:
        return wp.vec3(pose[0] + speed * dt * wp.cos(yaw), pose[1] + speed * dt * wp.sin(yaw), wrap_angle(yaw))
    r = speed / turn_rate
    yaw2 = yaw + turn_rate * dt
    return wp.vec3(pose[0] + r * (wp.sin(yaw2) - wp.sin(yaw)), pose[1] - r * (wp.cos(yaw2) - wp.cos(yaw)),
                   wrap_angle(yaw2))


@wp.func
def odometry_increment(control: wp.array2d(dtype=wp.float32), step: int) -> wp.vec3:
    """The odometry increment (dx, dy, dyaw) of ``step`` in the robot frame: ``control`` columns 3-5
    where it has them (the recording's own increments), else the arc of its (dt, speed, turn rate)."""
    if control.shape[1] >= 6:
        return wp.vec3(control[step, 3], control[step, 4], control[step, 5])
    return integrate_arc(wp.vec3(0.0, 0.0, 0.0), control[step, 1], control[step, 2], control[step, 0])


@wp.func
def draw_from_odometry(pose: wp.vec3, delta: wp.vec3, srr: float, srt: float, str_: float, stt: float,
                       state: wp.uint32) -> wp.vec3:
    """``pose`` composed with the robot-frame increment ``delta`` perturbed by GMapping's Gaussians."""
    dx = delta[0]
    dy = delta[1]
    dth = wrap_angle(delta[2])
    sxy = 0.3 * srr
    nx = dx + wp.randn(state) * (srr * wp.abs(dx) + str_ * wp.abs(dth) + sxy * wp.abs(dy))
    ny = dy + wp.randn(state) * (srr * wp.abs(dy) + str_ * wp.abs(dth) + sxy * wp.abs(dx))
    nth = dth + wp.randn(state) * (stt * wp.abs(dth) + srt * wp.sqrt(dx * dx + dy * dy))
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    return wp.vec3(pose[0] + c * nx - s * ny, pose[1] + s * nx + c * ny, wrap_angle(pose[2] + nth))


@wp.kernel(enable_backward=False)
def motion_kernel(
    particles: wp.array2d(dtype=wp.vec3),
    n_active: wp.array(dtype=wp.int32),
    moving: wp.array(dtype=wp.int32),
    relocalizing: wp.array(dtype=wp.int32),
    seeds: wp.array(dtype=wp.int32),
    schedule: wp.array2d(dtype=wp.int32),
    entry: wp.array(dtype=wp.int32),
    control: wp.array2d(dtype=wp.float32),
    compass: wp.array(dtype=wp.float32),
    compass_offset: wp.array(dtype=wp.float32),
    speed_error: float,
    speed_error_ratio: float,
    turn_rate_error: float,
    turn_rate_error_ratio: float,
    reloc_noise_scale: float,
    compass_error: float,
    model: int,
    srr: float,
    srt: float,
    str_: float,
    stt: float,
    heading_scale: wp.array(dtype=wp.float32),
):
    run, p = wp.tid()
    if moving[run] == 0 or p >= n_active[run]:
        return
    e = entry[0]
    step = schedule[run, e]
    dt = control[step, 0]
    v = control[step, 1]
    w = control[step, 2]
    scale = float(1.0)
    heading = float(1.0)
    if relocalizing[run] != 0:
        scale = reloc_noise_scale
    elif heading_scale.shape[0] == moving.shape[0]:
        heading = heading_scale[run]
    state = stream(seeds[run], e, PURPOSE_MOTION, p)
    pose = particles[run, p]
    if model == 0:
        ev = scale * (speed_error + speed_error_ratio * wp.abs(v))
        ew = scale * (turn_rate_error + turn_rate_error_ratio * wp.abs(w))
        v_s = v + ev * (2.0 * wp.randf(state) - 1.0)
        w_s = w + ew * (2.0 * wp.randf(state) - 1.0)
        pose = integrate_arc(pose, v_s, w_s, dt)
    else:
        pose = draw_from_odometry(pose, odometry_increment(control, step), scale * srr,
                                  scale * heading * srt, scale * str_, scale * heading * stt, state)
    bearing = compass[step]
    offset = compass_offset[run]
    if compass_error > 0.0 and bearing == bearing and offset == offset:
        target = wrap_angle(bearing - offset)
        d = wrap_angle(pose[2] - target)
        if d > compass_error:
            pose = wp.vec3(pose[0], pose[1], wrap_angle(target + compass_error))
        elif d < -compass_error:
            pose = wp.vec3(pose[0], pose[1], wrap_angle(target - compass_error))
    particles[run, p] = pose


def launch_motion(particles, n_active, moving, relocalizing, seeds, schedule, entry, control, compass,
                  compass_offset, *, speed_error: float, speed_error_ratio: float, turn_rate_error: float,
                  turn_rate_error_ratio: float, reloc_noise_scale: float, compass_error: float, model: int = 0,
                  srr: float = 0.1, srt: float = 0.2, str_: float = 0.1, stt: float = 0.2, slots: int | None = None,
                  heading_scale=None, device) -> None:
    """Move every active particle of every moving run by the control of the current entry.

    Args:
        particles: Poses (x [m], y [m], yaw [rad]), shape (runs, particles), updated in place.
        n_active: Active particle count per run, shape (runs,).
        moving: 1 where the run applies motion at this entry, shape (runs,).
        relocalizing: 1 where the run is relocalizing (noise scaled by ``reloc_noise_scale``).
        seeds: Run seeds, shape (runs,).
        schedule: Recording step per (run, entry), shape (runs, entries).
        entry: Current schedule entry, shape (1,), on the device.
        control: (dt [s], speed [m/s], turn rate [rad/s]) per recording step, optionally followed by
            the odometry increment (dx [m], dy [m], dyaw [rad]) the odometry model takes.
        compass: Compass heading [rad] per recording step, NaN where absent.
        compass_offset: Compass heading of the SLAM frame's yaw 0 per run [rad], NaN: no compass.
        compass_error: Allowed yaw deviation from the compass [rad]; 0 disables the constraint.
        model: A code of :data:`MOTION_MODELS` (0 velocity, 1 odometry).
        srr, srt, str_, stt: Odometry model error coefficients (GMapping's srr, srt, str, stt).
        slots: Launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`).
        heading_scale: Per run, the factor on ``srt`` and ``stt`` (the odometry model's heading noise,
            learned by :mod:`magslam_warp.kernels.odometry_noise`), (runs,) float32; not applied
            while a run relocalises; None: 1.
    """
    if heading_scale is None:
        heading_scale = wp.ones(1, dtype=wp.float32, device=device)
    wp.launch(motion_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[particles, n_active, moving, relocalizing, seeds, schedule, entry, control, compass,
                      compass_offset, float(speed_error), float(speed_error_ratio), float(turn_rate_error),
                      float(turn_rate_error_ratio), float(reloc_noise_scale), float(compass_error), int(model),
                      float(srr), float(srt), float(str_), float(stt), heading_scale])


@wp.kernel(enable_backward=False)
def shift_along_heading_kernel(poses: wp.array(dtype=wp.vec3), distance: float, out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    p = poses[i]
    out[i] = wp.vec3(p[0] + distance * wp.cos(p[2]), p[1] + distance * wp.sin(p[2]), p[2])


@wp.kernel(enable_backward=False)
def shift_rows_along_heading_kernel(poses: wp.array2d(dtype=wp.vec3), distance: float,
                                    out: wp.array2d(dtype=wp.vec3)):
    run, p = wp.tid()
    q = poses[run, p]
    out[run, p] = wp.vec3(q[0] + distance * wp.cos(q[2]), q[1] + distance * wp.sin(q[2]), q[2])


def launch_shift_along_heading(poses, out, *, distance: float, slots: int | None = None, device) -> None:
    """``out = poses`` moved ``distance`` [m] along their own heading (robot centre <-> laser).

    Args:
        poses: Poses (x [m], y [m], yaw [rad]), any shape (flattened); ``out`` the same shape, may
            be ``poses`` itself.
        distance: How far ahead [m] (the laser offset to go from the robot to the laser; its
            negative to come back).
        slots: With (runs, particles) poses, move the first ``slots`` of each run only
            (:func:`~magslam_warp.kernels.tiles.slot_dim`); the same arithmetic.
    """
    if slots is not None and poses.ndim == 2:
        wp.launch(shift_rows_along_heading_kernel, dim=slot_dim(poses.shape, slots), device=device,
                  inputs=[poses, float(distance), out])
        return
    flat_in = poses.flatten() if poses.ndim > 1 else poses
    flat_out = out.flatten() if out.ndim > 1 else out
    wp.launch(shift_along_heading_kernel, dim=flat_in.shape[0], device=device,
              inputs=[flat_in, float(distance), flat_out])
