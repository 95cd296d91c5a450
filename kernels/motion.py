"""Motion model (paper II.A.2): speed and turn rate drawn uniformly around the logged control.

Each particle draws ``speed + U(-e_v, e_v)`` and ``turn_rate + U(-e_w, e_w)`` with
``e_v = speed_error + speed_error_ratio * |speed|`` [m/s] and
``e_w = turn_rate_error + turn_rate_error_ratio * |turn_rate|`` [rad/s], and integrates the
exact constant-speed, constant-turn-rate arc over ``dt`` (a straight line when the turn rate is
below 1e-6 rad/s). An optional compass constraint clamps the yaw to within ``compass_error``
[rad] of the compass heading (moved into the SLAM frame by a per-run offset).
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.rng import PURPOSE_MOTION, stream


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
    if relocalizing[run] != 0:
        scale = reloc_noise_scale
    ev = scale * (speed_error + speed_error_ratio * wp.abs(v))
    ew = scale * (turn_rate_error + turn_rate_error_ratio * wp.abs(w))
    state = stream(seeds[run], e, PURPOSE_MOTION, p)
    v_s = v + ev * (2.0 * wp.randf(state) - 1.0)
    w_s = w + ew * (2.0 * wp.randf(state) - 1.0)
    pose = integrate_arc(particles[run, p], v_s, w_s, dt)
    heading = compass[step]
    offset = compass_offset[run]
    if compass_error > 0.0 and heading == heading and offset == offset:
        target = wrap_angle(heading - offset)
        d = wrap_angle(pose[2] - target)
        if d > compass_error:
            pose = wp.vec3(pose[0], pose[1], wrap_angle(target + compass_error))
        elif d < -compass_error:
            pose = wp.vec3(pose[0], pose[1], wrap_angle(target - compass_error))
    particles[run, p] = pose


def launch_motion(particles, n_active, moving, relocalizing, seeds, schedule, entry, control, compass,
                  compass_offset, *, speed_error: float, speed_error_ratio: float, turn_rate_error: float,
                  turn_rate_error_ratio: float, reloc_noise_scale: float, compass_error: float, device) -> None:
    """Move every active particle of every moving run by the control of the current entry.

    Args:
        particles: Poses (x [m], y [m], yaw [rad]), shape (runs, particles), updated in place.
        n_active: Active particle count per run, shape (runs,).
        moving: 1 where the run applies motion at this entry, shape (runs,).
        relocalizing: 1 where the run is relocalizing (noise scaled by ``reloc_noise_scale``).
        seeds: Run seeds, shape (runs,).
        schedule: Recording step per (run, entry), shape (runs, entries).
        entry: Current schedule entry, shape (1,), on the device.
        control: (dt [s], speed [m/s], turn rate [rad/s]) per recording step.
        compass: Compass heading [rad] per recording step, NaN where absent.
        compass_offset: Compass heading of the SLAM frame's yaw 0 per run [rad], NaN: no compass.
        compass_error: Allowed yaw deviation from the compass [rad]; 0 disables the constraint.
    """
    wp.launch(motion_kernel, dim=particles.shape, device=device,
              inputs=[particles, n_active, moving, relocalizing, seeds, schedule, entry, control, compass,
                      compass_offset, float(speed_error), float(speed_error_ratio), float(turn_rate_error),
                      float(turn_rate_error_ratio), float(reloc_noise_scale), float(compass_error)])
