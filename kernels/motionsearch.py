"""A correlative search over the odometry's learned support where a climbed scan does not fit, batched over runs.

GMapping's climb (:mod:`magslam_warp.kernels.scanmatch`) is local: from each particle's draw it
walks in steps of 0.05 m and 0.05 rad, and a beam scores only within one cell of a wall, so its
basin is about 0.15 m wide. The particles are drawn from GMapping's odometry model (``srr`` 0.1 m/m,
a lateral 0.03 m/m), one robot's coefficients. Where a robot's odometry is worse than that, say
twice the error of the shared logs' own (``benchmarks/sensor_variants.py``, ``odom2x``: csail's
step errors then fall beyond three model sigmas in translation on 10-16 % of the processed steps),
no particle is drawn into the basin, every climb settles in a wrong one, and the map is written
from there: csail fails on every seed (10 m against 0.16 m). Drawing wider does not help (the model
at twice GMapping's coefficients: 3.7, 22.6, 12.9 m on seeds 0-2: 30 particles spread thinner), nor
climbing unbounded (21.6, 20.4, 9.4 m), and the loop search (:mod:`magslam_warp.kernels.loopsearch`)
scores only walls older than ``loop_settle`` scans, so it cannot correct the error a step just made.

This module is Cartographer's real-time correlative scan matcher (Olson 2009: a brute-force window
search before the local refinement) with the window set by the motion model's own covariance, its
scale learned per run:

* **When**: right after the climb, where the run's scan fits its map poorly: the best-scoring
  particle's misfit ``1 - score / scored beams`` exceeds ``trigger`` (the loop search's; a scan that
  fits is left alone, so a log whose odometry the model covers runs as before wherever every scan
  fits). Only where the motion prior applies (not at entry 0, an odometry gap's own search, or while
  relocalising).
* **Where**: around that particle's motion prediction (``anchor ⊕ delta``, moved to the laser),
  x and y within ``k`` standard deviations of the prediction's translation (the square around the
  covariance's largest axis, ``k`` the motion bound's), yaw within ``k`` of its heading's: the larger
  of the motion prior's propagated covariance (GMapping's coefficients) and the run's learned model
  (below) for the move since the anchor, floored by one first climb step and capped at
  ``max_shift`` [m] and :data:`MAX_TURN`; scored against that particle's whole map with the climb's
  score on the gap search's grid (:func:`magslam_warp.kernels.gapsearch.launch_window_search`).
* **Whether**: the window's best pose is taken where it lies more than one grid step from the climbed
  pose and scores at least ``margin`` (the loop search's) times the climbed score: the climbed pose is
  a local optimum and a grid pose scores below the peak it lies next to, so a grid pose that beats
  the climbed peak clearly lies in a better basin.
* **What**: every particle of the run moves by the rigid correction (climbed best -> window best)
  and climbs again, unbounded (the window was the support), on its own map; those runs' score,
  log-likelihood and matched beams are the second climb's.
* **The learned model** (Eliazar & Parr 2004 learn the motion model's variances as functions of the
  move from the filter's own corrections; :mod:`magslam_warp.kernels.odometry_noise` learns one
  factor on the draw's heading noise): GMapping's structure, a translation variance
  ``str^2 r^2 + srr^2 d^2`` (x and y pooled) and a heading variance ``stt^2 r^2 + srt^2 d^2`` (``d``,
  ``r`` the move's translation and rotation since the anchor; in quadrature rather than GMapping's
  sum of sigmas, so that it is linear in the coefficients), fitted at every scan where the prior
  applies by least squares of the best-scoring particle's squared errors against its prediction (as
  ``benchmarks/sensor_variants.py`` fits a log's own odometry error against the reference), with
  ``prior_count`` observations at the run's own moves of GMapping's variances (so the fit shrinks
  towards GMapping's coefficients by ``prior_count`` against the scans seen) and the coefficients
  kept >= 0. One factor cannot learn it: doubled, csail's heading error grows with the turn twice as
  fast as GMapping's ``stt`` and with the distance a little slower than ``srt``. It sizes the window
  only; the draw and the climb's bound keep GMapping's coefficients.

Nothing is validated here: the engine checks its inputs once.
"""

from __future__ import annotations

import math

import warp as wp

from magslam_warp.kernels.gapsearch import (GapSearchParams, largest_index, launch_window_search, move_cloud,
                                            scored_beam_count, window_best)
from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.motion_prior import prior_mean
from magslam_warp.kernels.scanmatch import ScanMatchParams

RIDGE = wp.constant(1.0e-6)
"""Weight [m^4, rad^4] of the pseudo-observations of a unit motion at GMapping's variances that keep the
learned coefficients defined where the run's moves do not inform one (far below any real move's
moments: a 0.1 m step adds 1e-4)."""

MAX_TURN = math.pi / 2.0
"""Largest yaw half-width of the window [rad]: beyond a quarter turn unseen in one step the robot
was kidnapped, for the hijack recipe, not moved."""


@wp.func
def laser_prediction(anchor: wp.vec3, delta: wp.vec3, offset: float) -> wp.vec3:
    """The motion model's mean pose of the laser (``offset`` [m] ahead of the robot centre)."""
    m = prior_mean(anchor, delta)
    return wp.vec3(m[0] + offset * wp.cos(m[2]), m[1] + offset * wp.sin(m[2]), m[2])


@wp.func
def translation_variance(cov: wp.mat33, floor: float) -> wp.vec3:
    """The translation block of ``cov`` plus ``floor`` [m^2] on its diagonal: (xx, yy, xy)."""
    return wp.vec3(cov[0, 0] + floor, cov[1, 1] + floor, cov[0, 1])


@wp.func
def largest_axis(v: wp.vec3) -> float:
    """The larger eigenvalue of the 2 x 2 symmetric matrix (xx, yy, xy)."""
    half = 0.5 * (v[0] - v[1])
    return 0.5 * (v[0] + v[1]) + wp.sqrt(half * half + v[2] * v[2])


@wp.kernel(enable_backward=False)
def motion_center_kernel(matching: wp.array(dtype=wp.int32), prior_on: wp.array(dtype=wp.int32),
                         reloc_left: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                         score: wp.array2d(dtype=wp.float32), particles: wp.array2d(dtype=wp.vec3),
                         map_index: wp.array2d(dtype=wp.int32), maps_per_run: int,
                         schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                         ranges: wp.array2d(dtype=wp.float32), prm: ScanMatchParams,
                         anchor: wp.array2d(dtype=wp.vec3), delta: wp.array(dtype=wp.vec3),
                         cov: wp.array(dtype=wp.mat33), noise: wp.array(dtype=wp.vec4), k: float, trigger: float,
                         max_shift: float, max_turn: float,
                         search: wp.array(dtype=wp.int32), center: wp.array(dtype=wp.vec3),
                         climbed: wp.array(dtype=wp.vec3), center_row: wp.array(dtype=wp.int32),
                         near: wp.array(dtype=wp.vec3), window: wp.array(dtype=wp.vec2)):
    run = wp.tid()
    search[run] = 0
    n = n_active[run]
    if matching[run] == 0 or prior_on[run] == 0 or reloc_left[run] > 0 or n == 0:
        return
    step = schedule[run, entry[0]]
    used = scored_beam_count(ranges, step, prm)
    if used == 0:
        return
    best = largest_index(score, run, n)
    if 1.0 - score[run, best] / float(used) <= trigger:
        return
    c = cov[run]
    f = noise[run]
    dl = delta[run]
    d2 = dl[0] * dl[0] + dl[1] * dl[1]
    r2 = wrap_angle(dl[2]) * wrap_angle(dl[2])
    floor_lin = prm.linear_step * prm.linear_step
    floor_ang = prm.angular_step * prm.angular_step
    lin = wp.max(largest_axis(translation_variance(c, floor_lin)), f[0] * r2 + f[1] * d2 + floor_lin)
    ang = wp.max(c[2, 2], f[2] * r2 + f[3] * d2) + floor_ang
    search[run] = 1
    center[run] = laser_prediction(anchor[run, best], delta[run], prm.laser_offset)
    climbed[run] = particles[run, best]
    center_row[run] = run * maps_per_run + map_index[run, best]
    near[run] = wp.vec3(score[run, best], float(used), 0.0)
    window[run] = wp.vec2(wp.min(k * wp.sqrt(lin), max_shift), wp.min(k * wp.sqrt(ang), max_turn))


@wp.kernel(enable_backward=False)
def motion_apply_kernel(search: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                        center: wp.array(dtype=wp.vec3), climbed: wp.array(dtype=wp.vec3),
                        near: wp.array(dtype=wp.vec3), score: wp.array3d(dtype=wp.float32),
                        pose: wp.array3d(dtype=wp.vec3), gprm: GapSearchParams, margin: float,
                        particles: wp.array2d(dtype=wp.vec3), found: wp.array(dtype=wp.vec3),
                        moved: wp.array(dtype=wp.int32), moves: wp.array(dtype=wp.int32)):
    run = wp.tid()
    moved[run] = 0
    if search[run] == 0:
        return
    best = window_best(score, pose, run, center[run])
    target = wp.vec3(best[0], best[1], best[2])
    found[run] = wp.vec3(target[0], target[1], wrap_angle(target[2]))
    climb = near[run]
    near[run] = wp.vec3(climb[0], climb[1], best[3])
    c = climbed[run]
    far = (wp.abs(target[0] - c[0]) > 1.5 * gprm.linear_step or wp.abs(target[1] - c[1]) > 1.5 * gprm.linear_step
           or wp.abs(wrap_angle(target[2] - c[2])) > 1.5 * gprm.angular_step)
    if not far or not (best[3] >= margin * climb[0]):
        return
    moved[run] = 1
    search[run] = 2
    moves[run] = moves[run] + 1
    move_cloud(particles, run, n_active[run], c, wp.vec3(target[0], target[1], c[2] + wrap_angle(target[2] - c[2])))


@wp.kernel(enable_backward=False)
def motion_merge_kernel(moved: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                        score_in: wp.array2d(dtype=wp.float32), loglik_in: wp.array2d(dtype=wp.float32),
                        beams_in: wp.array2d(dtype=wp.int32), score: wp.array2d(dtype=wp.float32),
                        loglik: wp.array2d(dtype=wp.float32), beams: wp.array2d(dtype=wp.int32),
                        prior_distance: wp.array2d(dtype=wp.float32)):
    run, p = wp.tid()
    if moved[run] == 0 or p >= n_active[run]:
        return
    score[run, p] = score_in[run, p]
    loglik[run, p] = loglik_in[run, p]
    beams[run, p] = beams_in[run, p]
    prior_distance[run, p] = 0.0


@wp.func
def solve_pair(s: wp.vec3, t: wp.vec2) -> wp.vec2:
    """The least-squares (a, b) >= 0 of the normal equations ``[[s0, s1], [s1, s2]] (a, b) = t``
    (the unconstrained solution, else the better of the two one-term fits)."""
    det = s[0] * s[2] - s[1] * s[1]
    if det > 0.0:
        a = (s[2] * t[0] - s[1] * t[1]) / det
        b = (s[0] * t[1] - s[1] * t[0]) / det
        if a >= 0.0 and b >= 0.0:
            return wp.vec2(a, b)
    a_only = wp.max(t[0], 0.0) / wp.max(s[0], 1.0e-30)
    b_only = wp.max(t[1], 0.0) / wp.max(s[2], 1.0e-30)
    # residual reduction of each one-term fit: t0 a (a only) against t1 b (b only)
    if t[0] * a_only >= t[1] * b_only:
        return wp.vec2(a_only, 0.0)
    return wp.vec2(0.0, b_only)


@wp.kernel(enable_backward=False)
def motion_noise_kernel(matching: wp.array(dtype=wp.int32), prior_on: wp.array(dtype=wp.int32),
                        reloc_left: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                        score: wp.array2d(dtype=wp.float32), particles: wp.array2d(dtype=wp.vec3),
                        anchor: wp.array2d(dtype=wp.vec3), delta: wp.array(dtype=wp.vec3),
                        prm: ScanMatchParams, prior_count: float, srr: float, srt: float, str_: float, stt: float,
                        moments: wp.array2d(dtype=wp.float32), noise: wp.array(dtype=wp.vec4),
                        count: wp.array(dtype=wp.int32)):
    run = wp.tid()
    n = n_active[run]
    if matching[run] == 0 or prior_on[run] == 0 or reloc_left[run] > 0 or n == 0:
        return
    best = largest_index(score, run, n)
    a = anchor[run, best]
    dl = delta[run]
    mean = laser_prediction(a, dl, prm.laser_offset)
    q = particles[run, best]
    ca = wp.cos(a[2])
    sa = wp.sin(a[2])
    ex = ca * (q[0] - mean[0]) + sa * (q[1] - mean[1])     # in the anchor's frame, as delta
    ey = -sa * (q[0] - mean[0]) + ca * (q[1] - mean[1])
    eh = wrap_angle(q[2] - mean[2])
    d2 = dl[0] * dl[0] + dl[1] * dl[1]                      # squared translation [m^2]
    r2 = wrap_angle(dl[2]) * wrap_angle(dl[2])              # squared rotation [rad^2]
    m = moments[run]
    # the normal equations' moments of the regressors (r^2, d^2) and their products with the
    # squared errors: translation per axis (x and y pooled), heading
    m0 = m[0] + r2 * r2
    m1 = m[1] + r2 * d2
    m2 = m[2] + d2 * d2
    m3 = m[3] + 0.5 * (ex * ex + ey * ey) * r2
    m4 = m[4] + 0.5 * (ex * ex + ey * ey) * d2
    m5 = m[5] + eh * eh * r2
    m6 = m[6] + eh * eh * d2
    moments[run, 0] = m0
    moments[run, 1] = m1
    moments[run, 2] = m2
    moments[run, 3] = m3
    moments[run, 4] = m4
    moments[run, 5] = m5
    moments[run, 6] = m6
    seen = count[run] + 1
    count[run] = seen
    # the prior: prior_count observations with the run's own regressors and GMapping's variances for
    # them (the least-squares fit then shrinks towards GMapping's coefficients as a posterior mean
    # does, by prior_count against the scans seen), and a vanishing ridge that keeps a coefficient no
    # motion has informed (a robot that never turned) at GMapping's
    rho = prior_count / float(seen)
    s = wp.vec3((1.0 + rho) * m0 + RIDGE, (1.0 + rho) * m1, (1.0 + rho) * m2 + RIDGE)
    lin0 = wp.vec2(str_ * str_, srr * srr)
    ang0 = wp.vec2(stt * stt, srt * srt)
    lin = solve_pair(s, wp.vec2(m3 + rho * (m0 * lin0[0] + m1 * lin0[1]) + RIDGE * lin0[0],
                                m4 + rho * (m1 * lin0[0] + m2 * lin0[1]) + RIDGE * lin0[1]))
    ang = solve_pair(s, wp.vec2(m5 + rho * (m0 * ang0[0] + m1 * ang0[1]) + RIDGE * ang0[0],
                                m6 + rho * (m1 * ang0[0] + m2 * ang0[1]) + RIDGE * ang0[1]))
    noise[run] = wp.vec4(lin[0], lin[1], ang[0], ang[1])


def launch_motion_search(matching, prior_on, reloc_left, n_active, score, particles, map_index, occupancy, schedule,
                         entry, ranges, beam_angles, anchor, delta, cov, noise, search, center, climbed, center_row,
                         near, window, grid_score, grid_pose, found, moved, moves, bbox, *, grid: GridGeometry,
                         params: ScanMatchParams, search_params: GapSearchParams, k: float, trigger: float,
                         margin: float, max_shift: float, maps_per_run: int, device) -> None:
    """After the climb: search the learned motion window of each run whose scan fits poorly; move its cloud
    where the window's best clearly beats the climb (the caller then climbs the moved runs again).

    Args:
        matching: 1 where the run matched a scan at this entry, (run_count,) int32.
        prior_on, anchor, delta, cov: The motion prior (:mod:`magslam_warp.kernels.motion_prior`).
        reloc_left: Relocalisation entries left per run (a relocalising run never searches).
        n_active: Active particle count per run, (run_count,).
        score: The climb's GMapping score per particle, (run_count, particle_count).
        particles: The climbed laser poses (x [m], y [m], yaw [rad]), (run_count, particle_count),
            moved in place.
        map_index: Map slot of each particle within its run, (run_count, particle_count).
        occupancy: Log-odds maps, (run_count * maps_per_run, height * width).
        schedule, entry, ranges, beam_angles: The current scan of each run.
        noise: Per run the learned variance factors (translation, heading), (run_count,) vec2
            (:func:`launch_motion_noise`).
        search: (run_count,) int32, written: 1 where the run searched, 2 where it also moved.
        center, climbed, center_row, near, window: Scratch, (run_count,), written where it searches:
            the prediction (window centre), the best-scoring climbed pose, its map row, (its score, the
            scored beams, the window's best score), the window's half-widths (shift [m], turn [rad]).
        grid_score, grid_pose: Scratch, (run_count, yaw_slots, row_slots).
        found: The window's best pose per searching run, (run_count,) vec3 (taken or not).
        moved: (run_count,) int32, written: 1 where the cloud moved (to climb again).
        moves: Per run, the moves taken so far, (run_count,) int32.
        bbox: The maps' known boxes (a map never written is not scanned).
        grid, params: The maps' geometry and the matcher's parameters.
        search_params: The grid (:func:`magslam_warp.kernels.gapsearch.gap_search_params`).
        k: The window's half-width in standard deviations (the motion bound's).
        trigger: Misfit above which a run searches; margin: the window's best must score this many
            times the climbed score (the loop search's).
        max_shift: Largest x, y half-width [m].
        maps_per_run: Maps each run owns.
        device: Warp device.
    """
    runs = matching.shape[0]
    wp.launch(motion_center_kernel, dim=runs, device=device,
              inputs=[matching, prior_on, reloc_left, n_active, score, particles, map_index, int(maps_per_run),
                      schedule, entry, ranges, params, anchor, delta, cov, noise, float(k), float(trigger),
                      float(max_shift), float(MAX_TURN), search, center, climbed, center_row, near, window])
    launch_window_search(search, center, center_row, window, schedule, entry, occupancy, ranges, beam_angles,
                         grid_score, grid_pose, grid=grid, params=params, search_params=search_params,
                         known_box=bbox, per_run=True, device=device)
    wp.launch(motion_apply_kernel, dim=runs, device=device,
              inputs=[search, n_active, center, climbed, near, grid_score, grid_pose, search_params, float(margin),
                      particles, found, moved, moves])


def launch_motion_merge(moved, n_active, score_in, loglik_in, beams_in, score, loglik, beams, prior_distance, *,
                        device) -> None:
    """Where a run's cloud moved and climbed again, its second climb's terms replace the first's.

    Args:
        moved: 1 where the run moved, (run_count,) int32.
        n_active: Active particle count per run.
        score_in, loglik_in, beams_in: The second climb's outputs, (run_count, particle_count).
        score, loglik, beams, prior_distance: The climb's outputs, overwritten for the moved runs
            (the prior distance 0: the window was the support).
    """
    wp.launch(motion_merge_kernel, dim=score.shape, device=device,
              inputs=[moved, n_active, score_in, loglik_in, beams_in, score, loglik, beams, prior_distance])


def launch_motion_noise(matching, prior_on, reloc_left, n_active, score, particles, anchor, delta, moments, noise,
                        count, *, params: ScanMatchParams, prior_count: float, srr: float, srt: float, str_: float,
                        stt: float, device) -> None:
    """Fold this entry's error of each run's best-scoring matched pose against its prediction into its factors.

    Args:
        matching, prior_on, reloc_left, n_active: A run learns where it matched a scan, the motion
            prior applied and it is not relocalising.
        score: The final climb's score per particle (the best picks the particle).
        particles: The matched laser poses, (run_count, particle_count) vec3.
        anchor, delta, cov: The motion prior.
        noise: Per run the variance factors (translation, heading), (run_count,) vec2, updated (start 1).
        error_sum: Their sums of squared normalised errors, (run_count,) vec2, updated.
        count: Errors summed, (run_count,) int32, updated.
        params: The matcher's parameters (the laser offset, the first climb steps as floors).
        prior_count: Pseudo-observations of factor 1, > 0.
    """
    wp.launch(motion_noise_kernel, dim=matching.shape[0], device=device,
              inputs=[matching, prior_on, reloc_left, n_active, score, particles, anchor, delta, params,
                      float(prior_count), float(srr), float(srt), float(str_), float(stt), moments, noise, count])
