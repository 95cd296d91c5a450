"""The odometry model's heading noise, learned per run from the run's own scan matches.

GMapping draws each particle's heading from the odometry with standard deviation
``stt |dyaw| + srt |d|`` (``srt`` = ``stt`` = 0.2: 11.5 deg per metre driven, one sigma) and the
scan matcher's motion bound (:mod:`magslam_warp.kernels.motion_prior`) lets the climb turn within
three of those. Those are one robot's coefficients, not every robot's: replayed against the
reference poses (``benchmarks/motion_support.py``, BENCHMARKS.md) the true heading error of a
processed step is, in units of that sigma, 0.20 (rms) on fhw, 0.03 on seattle, 0.53 on csail and
0.99 on freiburg-079. Where the model is five times too wide the cloud spreads over +-30 deg
between two scans and the climb of a scan that barely overlaps the map can settle on a look-alike
turned 25 deg (fhw seed 6, scan 110: odometry and reference both turn -4.7 deg, the winning
particle -31 deg; the building is then mapped turned, 5.35 m ATE).

Eliazar & Parr (2004, *Learning probabilistic motion models for mobile robots*) learn the motion
model's noise from the SLAM filter's own corrections: the scan-matched pose is the measurement of
where the robot went, its difference from the odometry's prediction the odometry's error. This
module does that online, per run, for the heading: at every processed scan where the bound applied
(not at the first, an odometry gap, a loop closure's move or while relocalising) it takes the
highest-weight particle's matched heading ``h``, its prediction ``anchor ⊕ delta`` and the variance
``v`` the motion prior propagated for it at GMapping's coefficients (``cov[2, 2]``), and keeps

    scale^2 = (prior_count + sum (h - mean)^2 / v) / (prior_count + n)

the mean of the squared normalised errors with ``prior_count`` pseudo-observations of GMapping's
own coefficients (scale 1): the posterior mean of a variance under a conjugate prior worth that
many scans. The motion kernel then draws each particle's heading noise with ``scale * srt`` and
``scale * stt`` (:mod:`magslam_warp.kernels.motion`): the proposal's spread follows the robot's
odometry. The motion bound keeps GMapping's coefficients: a bound is a support, it must hold the
tails of the true error, and those are heavy (the largest normalised error is 4.5-9 times the rms on
csail and freiburg-079); bounding at the learned rms cut true corrections (measured: csail's median
0.157 -> 0.178 m, four of freiburg-079's first seven seeds lost; BENCHMARKS.md). The translation
terms keep GMapping's too (the laser pins translation). While a run relocalises the draw keeps
GMapping's coefficients times ``reloc_noise_scale``: that noise spreads a search, it is not a model
of the odometry's error. The squared error is the mean, not a robust statistic: a wrong turn the
filter took (a large error) widens the model, the safe direction.

The engine launches it only with ``FilterConfig.odom_noise_prior`` > 0: the particle design sets 10
(``PARTICLE_DESIGN``, since session 8), the paper's shared-map filter keeps the FilterConfig default 0
(GMapping's fixed model). Learned, fhw seed 6 holds (0.136 m instead of 5.35 m); session 7 kept it
off because freiburg-079 then lost its return loop in 5 of 10 seeds, which its odometry's lost
reversing decided, not the heading noise: with the scans' signs (``odometry_sign``) every seed of
the four CARMEN logs ends below 0.25 m (BENCHMARKS.md, *The learned heading noise with the scans'
signs*).
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.motion_prior import prior_mean
from magslam_warp.kernels.weights import best_weight


@wp.kernel(enable_backward=False)
def odometry_noise_update_kernel(
    process: wp.array(dtype=wp.int32),
    laser_on: wp.array(dtype=wp.int32),
    prior_on: wp.array(dtype=wp.int32),
    search: wp.array(dtype=wp.int32),
    loop: wp.array(dtype=wp.int32),
    reloc_left: wp.array(dtype=wp.int32),
    n_active: wp.array(dtype=wp.int32),
    logw: wp.array2d(dtype=wp.float32),
    particles: wp.array2d(dtype=wp.vec3),
    anchor: wp.array2d(dtype=wp.vec3),
    delta: wp.array(dtype=wp.vec3),
    cov: wp.array(dtype=wp.mat33),
    prior_count: float,
    scale: wp.array(dtype=wp.float32),
    error_sum: wp.array(dtype=wp.float32),
    count: wp.array(dtype=wp.int32),
):
    run = wp.tid()
    n = n_active[run]
    if (process[run] == 0 or laser_on[run] == 0 or prior_on[run] == 0 or search[run] != 0
            or loop[run] == 2 or reloc_left[run] != 0 or n <= 0):
        return
    best = best_weight(logw, run, n)
    variance = cov[run][2, 2]
    if not (variance > 0.0):
        return
    mean = prior_mean(anchor[run, best], delta[run])
    e = wrap_angle(particles[run, best][2] - mean[2])
    total = error_sum[run] + e * e / variance
    seen = count[run] + 1
    error_sum[run] = total
    count[run] = seen
    scale[run] = wp.sqrt((prior_count + total) / (prior_count + float(seen)))


def launch_odometry_noise_update(process, laser_on, prior_on, search, loop, reloc_left, n_active, logw, particles,
                                 anchor, delta, cov, scale, error_sum, count, *, prior_count: float, device) -> None:
    """Fold this entry's heading error of each run's highest-weight particle into its noise scale.

    Launch after the weights (``logw``) and before resampling, while ``particles`` are the matched
    poses and ``anchor``, ``delta``, ``cov`` the motion prior they were matched under.

    Args:
        process, laser_on, prior_on, search, loop, reloc_left, n_active: Per-run flags and counts,
            (runs,): a run learns where it processes a laser scan, the motion bound applied, it
            searched no odometry gap (``search`` 0), no loop closure moved its cloud (``loop`` not
            2, :func:`magslam_warp.kernels.loopsearch.launch_loop_search`; the move is no odometry
            error) and it is not relocalising.
        logw: Log-weights, (runs, particles); the largest picks the particle.
        particles: Matched poses (x [m], y [m], yaw [rad]), (runs, particles) vec3.
        anchor, delta, cov: The motion prior (:mod:`magslam_warp.kernels.motion_prior`).
        scale: Heading noise scale per run, (runs,) float32, updated (starts at 1).
        error_sum: Sum of the squared normalised heading errors, (runs,) float32, updated.
        count: Errors summed, (runs,) int32, updated.
        prior_count: Pseudo-observations of scale 1 (GMapping's coefficients), > 0.
    """
    wp.launch(odometry_noise_update_kernel, dim=process.shape[0], device=device,
              inputs=[process, laser_on, prior_on, search, loop, reloc_left, n_active, logw, particles, anchor,
                      delta, cov, float(prior_count), scale, error_sum, count])
