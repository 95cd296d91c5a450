"""The motion model's own support, for the scan-matched proposal: mean and covariance since the last scan.

Grisetti, Stachniss & Burgard (2007) draw a particle from the improved proposal
``p(x | m, x', z, u) ∝ p(z | m, x) p(x | x', u)``: the scan likelihood times the motion model,
with ``x'`` the particle's pose at its last processed scan and ``u`` the odometry since. Because
the likelihood is far more peaked than the motion model, they take the motion model as locally
constant over the likelihood's peak and find that peak by scan matching *inside the motion
model's meaningful area* (their interval around the matched mode; Cartographer's
``RealTimeCorrelativeScanMatcher`` bounds its search the same way, by a linear and an angular
window around the odometry's prediction). GMapping's ``ScanMatcher::optimize`` climbs the scan
score alone, without that bound; on a corridor that looks alike along its axis, or a room that
looks alike turned, it walks as long as the score grows, far outside the motion model's support
(single steps of 16-27 deg where the odometry turned < 1.5 deg on freiburg-079 and fhw).

This module keeps what the bound needs, per run and per particle:

* ``anchor[run, p]``: the particle's pose after its last processed scan (after resampling, so it
  follows its particle; :func:`launch_prior_anchor`);
* ``delta[run]``: the odometry increment since then in the anchor's robot frame (x [m], y [m],
  yaw [rad]), the composition of every entry's increment (:func:`launch_prior_accumulate`);
* ``cov[run]``: its covariance, first-order propagation of the motion model's per-entry noise
  through the composition: ``C <- J1 C J1^T + J2 N J2^T`` with ``J1``, ``J2`` the Jacobians of
  ``delta ⊕ increment`` with respect to ``delta`` and to the increment, and ``N`` the noise the
  motion kernel (:mod:`magslam_warp.kernels.motion`) draws for that increment: GMapping's odometry
  model's standard deviations (``srr |dx| + str |dyaw| + 0.3 srr |dy|`` and so on, independent per
  axis), or the velocity model's uniform speed and turn-rate errors (variance ``e^2 / 3``) through the
  arc's Jacobian at the arc's midpoint heading (first order in ``turn_rate * dt``). Both scale by
  ``reloc_noise_scale`` while relocalising, as the draw does. Noise added at every entry adds up as
  variances (the sum of independent draws), not as standard deviations.

The prior mean of a particle is ``anchor ⊕ delta``, its covariance ``cov`` turned into the world
frame by the anchor's yaw. :func:`prior_distance2` is the squared Mahalanobis distance of a
candidate pose to it (of the whole pose, or of the heading alone against its marginal variance,
:data:`MOTION_BOUND_AXES`), with the covariance floored by one finest climb step per axis (the matcher
cannot resolve less; it also keeps a robot that stood still invertible). ``on[run]`` says whether
the bound applies this entry: not at entry 0 and not while relocalising (the poses are not drawn
from the odometry then), and not at an odometry-gap search step (its window is the support there).
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.motion import integrate_arc, odometry_increment, wrap_angle
from magslam_warp.kernels.tiles import slot_dim

MOTION_BOUND_AXES = {"pose": 0, "heading": 1}
"""What the bound constrains (``FilterConfig.match_motion_bound_axes``) and the kernel codes."""


@wp.func
def compose(a: wp.vec3, b: wp.vec3) -> wp.vec3:
    """``a ⊕ b``: the pose ``b`` given in the frame of ``a``, in ``a``'s parent frame."""
    c = wp.cos(a[2])
    s = wp.sin(a[2])
    return wp.vec3(a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2]))


@wp.func
def odometry_noise(delta: wp.vec3, srr: float, srt: float, str_: float, stt: float) -> wp.mat33:
    """Covariance of the increment GMapping's ``drawFromMotion`` perturbs (diagonal, robot frame)."""
    dx = wp.abs(delta[0])
    dy = wp.abs(delta[1])
    dth = wp.abs(wrap_angle(delta[2]))
    sxy = 0.3 * srr
    sx = srr * dx + str_ * dth + sxy * dy
    sy = srr * dy + str_ * dth + sxy * dx
    st = stt * dth + srt * wp.sqrt(delta[0] * delta[0] + delta[1] * delta[1])
    return wp.mat33(sx * sx, 0.0, 0.0, 0.0, sy * sy, 0.0, 0.0, 0.0, st * st)


@wp.func
def velocity_noise(speed: float, turn_rate: float, dt: float, ev: float, ew: float) -> wp.mat33:
    """Covariance of the arc increment under uniform speed and turn-rate errors ``+-ev``, ``+-ew``.

    First order: d(increment)/d(speed) = dt (cos h, sin h, 0) and d/d(turn rate) =
    (0, speed dt^2 / 2, dt) turned by the midpoint heading h = turn_rate dt / 2.
    """
    h = 0.5 * turn_rate * dt
    c = wp.cos(h)
    s = wp.sin(h)
    jv = wp.vec3(dt * c, dt * s, 0.0)
    lever = 0.5 * speed * dt * dt
    jw = wp.vec3(-s * lever, c * lever, dt)
    return wp.outer(jv, jv) * (ev * ev / 3.0) + wp.outer(jw, jw) * (ew * ew / 3.0)


@wp.func
def propagate(delta: wp.vec3, cov: wp.mat33, inc: wp.vec3, noise: wp.mat33) -> wp.mat33:
    """Covariance of ``delta ⊕ inc`` from that of ``delta`` and the increment's noise (first order)."""
    c = wp.cos(delta[2])
    s = wp.sin(delta[2])
    j1 = wp.mat33(1.0, 0.0, -s * inc[0] - c * inc[1],
                  0.0, 1.0, c * inc[0] - s * inc[1],
                  0.0, 0.0, 1.0)
    j2 = wp.mat33(c, -s, 0.0,
                  s, c, 0.0,
                  0.0, 0.0, 1.0)
    return j1 * cov * wp.transpose(j1) + j2 * noise * wp.transpose(j2)


@wp.kernel(enable_backward=False)
def prior_accumulate_kernel(
    entry: wp.array(dtype=wp.int32),
    moving: wp.array(dtype=wp.int32),
    reloc_left: wp.array(dtype=wp.int32),
    search: wp.array(dtype=wp.int32),
    schedule: wp.array2d(dtype=wp.int32),
    control: wp.array2d(dtype=wp.float32),
    model: int,
    speed_error: float,
    speed_error_ratio: float,
    turn_rate_error: float,
    turn_rate_error_ratio: float,
    reloc_noise_scale: float,
    srr: float,
    srt: float,
    str_: float,
    stt: float,
    delta: wp.array(dtype=wp.vec3),
    cov: wp.array(dtype=wp.mat33),
    on: wp.array(dtype=wp.int32),
):
    run = wp.tid()
    e = entry[0]
    if moving[run] != 0:
        step = schedule[run, e]
        dt = control[step, 0]
        v = control[step, 1]
        w = control[step, 2]
        scale = float(1.0)
        if reloc_left[run] != 0:
            scale = reloc_noise_scale
        inc = integrate_arc(wp.vec3(0.0, 0.0, 0.0), v, w, dt)
        if model != 0:
            inc = odometry_increment(control, step)
        noise = wp.mat33()
        if model == 0:
            ev = scale * (speed_error + speed_error_ratio * wp.abs(v))
            ew = scale * (turn_rate_error + turn_rate_error_ratio * wp.abs(w))
            noise = velocity_noise(v, w, dt, ev, ew)
        else:
            noise = odometry_noise(inc, scale * srr, scale * srt, scale * str_, scale * stt)
        d = delta[run]
        cov[run] = propagate(d, cov[run], inc, noise)
        delta[run] = compose(d, inc)
    flag = int(1)
    if e == 0 or reloc_left[run] != 0 or search[run] != 0:
        flag = 0
    on[run] = flag


@wp.kernel(enable_backward=False)
def prior_anchor_kernel(
    process: wp.array(dtype=wp.int32),
    particles: wp.array2d(dtype=wp.vec3),
    n_active: wp.array(dtype=wp.int32),
    anchor: wp.array2d(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3),
    cov: wp.array(dtype=wp.mat33),
):
    run, p = wp.tid()
    if process[run] == 0 or p >= n_active[run]:
        return
    anchor[run, p] = particles[run, p]
    if p == 0:
        delta[run] = wp.vec3(0.0, 0.0, 0.0)
        cov[run] = wp.mat33()


@wp.func
def prior_mean(anchor: wp.vec3, delta: wp.vec3) -> wp.vec3:
    """The motion model's mean pose: the anchor composed with the odometry since."""
    return compose(anchor, delta)


@wp.func
def prior_world_covariance(anchor: wp.vec3, cov: wp.mat33, floor_linear: float, floor_angular: float) -> wp.mat33:
    """``cov`` (in the anchor's frame) turned by the anchor's yaw into the world frame, plus the floor
    (``floor_linear^2`` on x and y, ``floor_angular^2`` on the yaw)."""
    c = wp.cos(anchor[2])
    s = wp.sin(anchor[2])
    r = wp.mat33(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    lin = floor_linear * floor_linear
    ang = floor_angular * floor_angular
    return r * cov * wp.transpose(r) + wp.mat33(lin, 0.0, 0.0, 0.0, lin, 0.0, 0.0, 0.0, ang)


@wp.func
def prior_translation_information(anchor: wp.vec3, cov: wp.mat33, floor_linear: float) -> wp.vec3:
    """(xx, xy, yy) [1/m^2]: the inverse of the world-frame translation block of ``cov``
    (:func:`prior_world_covariance`), the motion model's information on x, y with the heading
    marginalised out."""
    world = prior_world_covariance(anchor, cov, floor_linear, 0.0)
    xx = world[0, 0]
    xy = world[0, 1]
    yy = world[1, 1]
    det = xx * yy - xy * xy
    return wp.vec3(yy / det, -xy / det, xx / det)


@wp.func
def prior_information(anchor: wp.vec3, cov: wp.mat33, floor_linear: float, floor_angular: float,
                      axes: int) -> wp.mat33:
    """Inverse of the world-frame covariance (:func:`prior_world_covariance`); ``axes`` 1: of the
    heading's marginal only (x and y rows and columns 0)."""
    world = prior_world_covariance(anchor, cov, floor_linear, floor_angular)
    if axes == 1:
        return wp.mat33(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0 / world[2, 2])
    return wp.inverse(world)


@wp.func
def prior_distance2(pose: wp.vec3, offset: float, mean: wp.vec3, information: wp.mat33) -> float:
    """Squared Mahalanobis distance of the robot pose under laser pose ``pose`` to the prior.

    ``offset`` [m]: the laser's distance ahead of the robot centre (the candidate is a laser pose).
    """
    rx = pose[0] - offset * wp.cos(pose[2])
    ry = pose[1] - offset * wp.sin(pose[2])
    e = wp.vec3(rx - mean[0], ry - mean[1], wrap_angle(pose[2] - mean[2]))
    return wp.dot(e, information * e)


def launch_prior_accumulate(entry, moving, reloc_left, search, schedule, control, delta, cov, on, *, model: int,
                            speed_error: float, speed_error_ratio: float, turn_rate_error: float,
                            turn_rate_error_ratio: float, reloc_noise_scale: float, srr: float, srt: float,
                            str_: float, stt: float, device) -> None:
    """Compose this entry's odometry increment into ``delta`` and its noise into ``cov``; set ``on``.

    Args:
        entry: Current schedule entry, shape (1,), on the device.
        moving: 1 where the run applies motion at this entry, shape (runs,).
        reloc_left: Relocalisation entries left per run (non-zero: noise scaled, bound off).
        search: 1 where the odometry gap search runs this entry (bound off).
        schedule: Recording step per (run, entry).
        control: (dt [s], speed [m/s], turn rate [rad/s]) per recording step, optionally followed by
            the odometry increment (dx [m], dy [m], dyaw [rad]) the odometry model takes.
        delta: Odometry since the anchor, (runs,) vec3, updated.
        cov: Its covariance, (runs,) mat33, updated.
        on: 1 where the bound applies at this entry, (runs,) int32, written.
        model: A code of :data:`magslam_warp.kernels.motion.MOTION_MODELS`; the other arguments are
            the motion kernel's noise parameters.
    """
    wp.launch(prior_accumulate_kernel, dim=moving.shape[0], device=device,
              inputs=[entry, moving, reloc_left, search, schedule, control, int(model), float(speed_error),
                      float(speed_error_ratio), float(turn_rate_error), float(turn_rate_error_ratio),
                      float(reloc_noise_scale), float(srr), float(srt), float(str_), float(stt), delta, cov, on])


def launch_prior_anchor(process, particles, n_active, anchor, delta, cov, *, slots: int | None = None,
                        device) -> None:
    """After a processed scan (resampled): each particle's pose becomes its anchor; delta and cov restart.
    ``slots``: launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`)."""
    wp.launch(prior_anchor_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[process, particles, n_active, anchor, delta, cov])
