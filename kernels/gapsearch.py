"""A correlative search over the window an odometry gap leaves open, batched over runs.

Where a step's odometry fell silent (``Recording.unobserved_motion``: the robot may have moved up to
``d`` metres and turned up to ``a`` radians unseen), the motion model's sample can be that far off,
beyond what the scan matcher's hill climb (steps of 0.05 m and 0.05 rad, a local method) can
bridge: a climb that starts 80 degrees off stays in a wrong basin and the map is written wrongly
from then on. Before the climb, each searching run scores the scan at every pose of a grid over the
window ``x, y in [-d, d]`` (``d`` capped at ``max_shift``), ``yaw in [-a, a]`` (capped at pi)
around one particle, against that particle's map, and moves every particle of the run by the rigid
correction of the best pose; the per-particle climb then refines each particle on its own map as
always. This is Cartographer's ``RealTimeCorrelativeScanMatcher`` (brute force over a window, Olson
2009) with the window set by the robot's velocity limits over the silence instead of a constant,
and GMapping's score (:mod:`magslam_warp.kernels.scanmatch`).

* The centre is the run's particle with the largest accumulated log-weight (``carry``; the first on
  a tie); its map row is ``run * maps_per_run + map_index[run, p]``.
* The grid: x and y every ``linear_step``, yaw every ``angular_step``, each axis from the centre
  out (0, -1, +1, -2, +2, ... steps), so the window's every pose lies within half a step of a
  candidate. The engine uses twice the climb's first linear step and the climb's first angular
  step: every pose then lies within one first climb step in x, y and half of one in yaw (a yaw
  error moves far end points by range x error, so yaw is sampled more finely).
* The score is GMapping's (sum over the scored beams of exp(-d^2 / score_sigma), the climb's
  beams, window and facing test); the best candidate wins, ties go to the first in the order yaw
  (centre out), then y, then x, i.e. to a pose nearer the odometry's.
* The search is work proportional to the window: ``(2 na + 1) (2 nx + 1)^2`` scans for ``na``
  yaw and ``nx`` linear half-steps; one thread per (run, yaw, y row), each looping over x.

Nothing is validated here: the engine checks its inputs once.
"""

from __future__ import annotations

import math

import warp as wp

from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.scanmatch import ScanMatchParams, beam_terms, window_offset

NO_SCORE = wp.constant(-1.0)
"""Score of a grid slot outside this entry's window (a real score is >= 0)."""


@wp.struct
class GapSearchParams:
    """The search grid.

    Attributes:
        linear_step: Spacing of the x and y candidates [m].
        angular_step: Spacing of the yaw candidates [rad].
        max_shift: Largest x, y half-width searched [m] (a compute bound).
        yaw_slots: Yaw slots of the launch (2 na + 1 for the largest na of the recording).
        row_slots: y rows of the launch (2 nx + 1 for the largest nx).
    """

    linear_step: float
    angular_step: float
    max_shift: float
    yaw_slots: int
    row_slots: int


def half_steps(bound: float, step: float, cap: float) -> int:
    """Candidates on each side of the centre for a window half-width ``bound`` (capped at ``cap``)."""
    return int(math.ceil(min(bound, cap) / step - 1e-6)) if bound > 0 else 0


def gap_search_params(*, linear_step: float, angular_step: float, max_shift: float, max_distance: float,
                      max_turn: float) -> GapSearchParams:
    """A :class:`GapSearchParams` whose launch covers windows up to ``max_distance`` [m], ``max_turn`` [rad]."""
    p = GapSearchParams()
    p.linear_step = float(linear_step)
    p.angular_step = float(angular_step)
    p.max_shift = float(max_shift)
    p.yaw_slots = 2 * half_steps(max_turn, angular_step, math.pi) + 1
    p.row_slots = 2 * half_steps(max_distance, linear_step, max_shift) + 1
    return p


@wp.func
def window_half_steps(bound: float, step: float, cap: float) -> int:
    """Device twin of :func:`half_steps`."""
    if bound <= 0.0:
        return 0
    return int(wp.ceil(wp.min(bound, cap) / step - 1.0e-6))


@wp.func
def scan_score(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
               ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
               pose: wp.vec3) -> float:
    """GMapping's score of one scan at one pose against map ``row`` (the climb's beam terms, one thread)."""
    return beam_terms(occupancy, row, g, prm, ranges, step, beam_angles, pose, prm.beam_skip, prm.beam_skip + 1)[0]


@wp.kernel(enable_backward=False)
def gap_center_kernel(search: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                      carry: wp.array2d(dtype=wp.float32), particles: wp.array2d(dtype=wp.vec3),
                      map_index: wp.array2d(dtype=wp.int32), maps_per_run: int,
                      center: wp.array(dtype=wp.vec3), center_row: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if search[run] == 0:
        return
    best = int(0)
    for p in range(1, n_active[run]):
        if carry[run, p] > carry[run, best]:
            best = p
    center[run] = particles[run, best]
    center_row[run] = run * maps_per_run + map_index[run, best]


@wp.kernel(enable_backward=False)
def gap_search_kernel(search: wp.array(dtype=wp.int32), center: wp.array(dtype=wp.vec3),
                      center_row: wp.array(dtype=wp.int32), unobserved: wp.array(dtype=wp.vec2),
                      schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                      occupancy: wp.array2d(dtype=wp.float32), grid: GridGeometry, prm: ScanMatchParams,
                      gprm: GapSearchParams, ranges: wp.array2d(dtype=wp.float32),
                      beam_angles: wp.array(dtype=wp.float32), score: wp.array3d(dtype=wp.float32),
                      pose: wp.array3d(dtype=wp.vec3)):
    run, a, j = wp.tid()
    score[run, a, j] = NO_SCORE
    if search[run] == 0:
        return
    step = schedule[run, entry[0]]
    bound = unobserved[step]
    na = window_half_steps(bound[1], gprm.angular_step, wp.pi)
    nx = window_half_steps(bound[0], gprm.linear_step, gprm.max_shift)
    if a > 2 * na or j > 2 * nx:
        return
    c = center[run]
    yaw = c[2] + float(window_offset(a)) * gprm.angular_step
    y = c[1] + float(window_offset(j)) * gprm.linear_step
    row = center_row[run]
    best = float(NO_SCORE)
    best_pose = c
    for i in range(2 * nx + 1):
        cand = wp.vec3(c[0] + float(window_offset(i)) * gprm.linear_step, y, yaw)
        s = scan_score(occupancy, row, grid, prm, ranges, step, beam_angles, cand)
        if s > best:
            best = s
            best_pose = cand
    score[run, a, j] = best
    pose[run, a, j] = best_pose


@wp.func
def window_best(score: wp.array3d(dtype=wp.float32), pose: wp.array3d(dtype=wp.vec3), run: int,
                center: wp.vec3) -> wp.vec4:
    """The best cell of run ``run``'s searched window: (x, y, yaw, score); ``center`` with NO_SCORE
    where no cell scored."""
    best = float(NO_SCORE)
    target = center
    for a in range(score.shape[1]):
        for j in range(score.shape[2]):
            if score[run, a, j] > best:
                best = score[run, a, j]
                target = pose[run, a, j]
    return wp.vec4(target[0], target[1], target[2], best)


@wp.func
def move_cloud(particles: wp.array2d(dtype=wp.vec3), run: int, count: int, center: wp.vec3, target: wp.vec3):
    """Move the first ``count`` particles of run ``run`` rigidly by the correction that takes
    ``center`` to ``target`` (distances to the centre and yaw offsets kept)."""
    turn = target[2] - center[2]
    ct = wp.cos(turn)
    st = wp.sin(turn)
    for p in range(count):
        q = particles[run, p]
        dx = q[0] - center[0]
        dy = q[1] - center[1]
        particles[run, p] = wp.vec3(target[0] + ct * dx - st * dy, target[1] + st * dx + ct * dy,
                                    wrap_angle(q[2] + turn))


@wp.kernel(enable_backward=False)
def gap_apply_kernel(search: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                     center: wp.array(dtype=wp.vec3), score: wp.array3d(dtype=wp.float32),
                     pose: wp.array3d(dtype=wp.vec3), particles: wp.array2d(dtype=wp.vec3),
                     found: wp.array(dtype=wp.vec3)):
    run = wp.tid()
    if search[run] == 0:
        return
    c = center[run]
    best = window_best(score, pose, run, c)
    target = wp.vec3(best[0], best[1], best[2])
    found[run] = wp.vec3(target[0], target[1], wrap_angle(target[2]))
    move_cloud(particles, run, n_active[run], c, target)


def launch_gap_search(search, n_active, carry, particles, map_index, occupancy, unobserved, schedule, entry, ranges,
                      beam_angles, center, center_row, score, pose, found, *, grid: GridGeometry,
                      params: ScanMatchParams, search_params: GapSearchParams, maps_per_run: int, device) -> None:
    """Search each flagged run's odometry-gap window and move its particles by the best correction.

    Args:
        search: 1 where the run searches at this entry, (run_count,) int32; other runs are untouched.
        n_active: Active particle count per run, (run_count,).
        carry: Accumulated log-weights, (run_count, particle_count): the centre is their argmax.
        particles: Poses (x [m], y [m], yaw [rad]), (run_count, particle_count) vec3, moved in place.
        map_index: Map slot of each particle within its run, (run_count, particle_count).
        occupancy: Log-odds maps, (run_count * maps_per_run, height * width).
        unobserved: The recording's unobserved motion per step (distance [m], turn [rad]), (steps,) vec2.
        schedule, entry: Recording step of each run's current entry (``schedule[r, entry[0]]``).
        ranges, beam_angles: The scans [m], (steps, beams), and their angles [rad], (beams,).
        center, center_row: Scratch, (run_count,): the centre pose and its map row.
        score, pose: Scratch, (run_count, yaw_slots, row_slots): each thread's best candidate.
        found: The best pose of each searching run, (run_count,) vec3 (yaw wrapped).
        grid, params: The maps' geometry and the matcher's parameters (beams, window, score).
        search_params: The grid (:func:`gap_search_params`).
        maps_per_run: Maps each run owns.
        device: Warp device.
    """
    runs = search.shape[0]
    wp.launch(gap_center_kernel, dim=runs, device=device,
              inputs=[search, n_active, carry, particles, map_index, int(maps_per_run), center, center_row])
    wp.launch(gap_search_kernel, dim=(runs, search_params.yaw_slots, search_params.row_slots), device=device,
              inputs=[search, center, center_row, unobserved, schedule, entry, occupancy, grid, params,
                      search_params, ranges, beam_angles, score, pose])
    wp.launch(gap_apply_kernel, dim=runs, device=device,
              inputs=[search, n_active, center, score, pose, particles, found])
