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
* Work that cannot change the best pose is skipped (``GapSearchParams.bounded``; the window's
  best pose and score, hence every move, are bit for bit those of the full search, which tests
  compare): a beam adds a term in [0, 1], so a candidate whose score so far plus its beams still
  to score falls clearly (:data:`BOUND_SLACK`) below a score the window is known to reach (the
  centre's, which every thread scores first, or the thread's best so far) cannot be the best and
  is dropped mid-scan (branch and bound as in Cartographer's correlative matcher, on the beams
  instead of a map pyramid); and against a map with an empty known box (nothing ever written:
  a run's first scan) every candidate scores 0, so none is scanned. Only the scratch of the
  threads that do not hold the best differs from the full search's.

Nothing is validated here: the engine checks its inputs once.
"""

from __future__ import annotations

import math

import warp as wp

from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.scanmatch import (ScanMatchParams, add_beam, beam_match, beam_terms, beam_used,
                                            window_offset)

NO_SCORE = wp.constant(-1.0)
"""Score of a grid slot outside this entry's window (a real score is >= 0)."""

BOUND_SLACK = wp.constant(0.5)
"""How far [beam terms] below the known score a candidate's bound must fall before it is dropped.
Rounding is monotone, so a float32 addition of a term t <= 1 gives at most what adding 1 would:
the final float score is at most the partial sum with each beam left added as 1, which is the
bound's own sum but for the rounding where a power of two is crossed (at most 2^-6 for sums below
2^17, far under the slack). A dropped candidate's full score is therefore certainly below the known one."""


@wp.struct
class GapSearchParams:
    """The search grid.

    Attributes:
        linear_step: Spacing of the x and y candidates [m].
        angular_step: Spacing of the yaw candidates [rad].
        max_shift: Largest x, y half-width searched [m] (a compute bound).
        yaw_slots: Yaw slots of the launch (2 na + 1 for the largest na of the recording).
        row_slots: y rows of the launch (2 nx + 1 for the largest nx).
        bounded: 1: skip the candidates that cannot be the best (module docstring; the same best
            pose and score); 0: score every candidate in full (tests compare the two).
    """

    linear_step: float
    angular_step: float
    max_shift: float
    yaw_slots: int
    row_slots: int
    bounded: int


def half_steps(bound: float, step: float, cap: float) -> int:
    """Candidates on each side of the centre for a window half-width ``bound`` (capped at ``cap``)."""
    return int(math.ceil(min(bound, cap) / step - 1e-6)) if bound > 0 else 0


def gap_search_params(*, linear_step: float, angular_step: float, max_shift: float, max_distance: float,
                      max_turn: float, bounded: bool = True) -> GapSearchParams:
    """A :class:`GapSearchParams` whose launch covers windows up to ``max_distance`` [m], ``max_turn`` [rad]."""
    p = GapSearchParams()
    p.bounded = 1 if bounded else 0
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


@wp.func
def largest_index(values: wp.array2d(dtype=wp.float32), run: int, n: int) -> int:
    """Index of the largest of run ``run``'s first ``n`` values (scores or log-weights): the first of
    equal ones, compared with particle 0's as the start (0 where ``n`` <= 1, or where particle 0's is
    NaN; :func:`magslam_warp.kernels.weights.best_weight` starts from -inf instead)."""
    best = int(0)
    for p in range(1, n):
        if values[run, p] > values[run, best]:
            best = p
    return best


@wp.func
def scored_beam_count(ranges: wp.array2d(dtype=wp.float32), step: int, prm: ScanMatchParams) -> int:
    """How many beams of scan ``step`` :func:`scan_score` scores (every ``beam_skip + 1``-th, used)."""
    used = int(0)
    for b in range(prm.beam_skip, ranges.shape[1], prm.beam_skip + 1):
        if beam_used(ranges[step, b], prm):
            used += 1
    return used


@wp.func
def bounded_scan_score(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
                       ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
                       pose: wp.vec3, used: int, known: float) -> float:
    """:func:`scan_score` bit for bit, or NO_SCORE as soon as the score cannot reach ``known``.

    ``used`` is :func:`scored_beam_count` of the scan; every beam's term is in [0, 1], so after
    ``k`` scored beams the final score is at most the sum so far plus ``used - k``; once that
    falls :data:`BOUND_SLACK` below ``known`` the candidate is dropped. The sums are those of
    :func:`beam_terms` (the same terms added in the same order)."""
    inv = 1.0 / g.cell_size
    cell2 = g.cell_size * g.cell_size
    gx = (pose[0] - g.origin_x) * inv
    gy = (pose[1] - g.origin_y) * inv
    terms = wp.vec3(0.0, 0.0, 0.0)
    left = used
    floor = known - BOUND_SLACK
    for b in range(prm.beam_skip, beam_angles.shape[0], prm.beam_skip + 1):
        z = ranges[step, b]
        if beam_used(z, prm):
            best = beam_match(occupancy, row, g, prm, gx, gy, inv, pose[2], z, beam_angles[b])
            terms = add_beam(terms, best, cell2, prm)
            left -= 1
            if terms[0] + float(left) < floor:
                return NO_SCORE
    return terms[0]


@wp.kernel(enable_backward=False)
def gap_center_kernel(search: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                      carry: wp.array2d(dtype=wp.float32), particles: wp.array2d(dtype=wp.vec3),
                      map_index: wp.array2d(dtype=wp.int32), maps_per_run: int,
                      center: wp.array(dtype=wp.vec3), center_row: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if search[run] == 0:
        return
    best = largest_index(carry, run, n_active[run])
    center[run] = particles[run, best]
    center_row[run] = run * maps_per_run + map_index[run, best]


@wp.kernel(enable_backward=False)
def gap_search_kernel(search: wp.array(dtype=wp.int32), center: wp.array(dtype=wp.vec3),
                      center_row: wp.array(dtype=wp.int32), unobserved: wp.array(dtype=wp.vec2),
                      schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                      occupancy: wp.array2d(dtype=wp.float32), grid: GridGeometry, prm: ScanMatchParams,
                      gprm: GapSearchParams, ranges: wp.array2d(dtype=wp.float32),
                      beam_angles: wp.array(dtype=wp.float32), known_box: wp.array2d(dtype=wp.int32),
                      box_row: wp.array(dtype=wp.int32), use_box: int, per_run: int,
                      score: wp.array3d(dtype=wp.float32), pose: wp.array3d(dtype=wp.vec3)):
    run, a, j = wp.tid()
    score[run, a, j] = NO_SCORE
    if search[run] == 0:
        return
    step = schedule[run, entry[0]]
    bound = unobserved[step]
    if per_run != 0:
        bound = unobserved[run]
    na = window_half_steps(bound[1], gprm.angular_step, wp.pi)
    nx = window_half_steps(bound[0], gprm.linear_step, gprm.max_shift)
    if a > 2 * na or j > 2 * nx:
        return
    c = center[run]
    yaw = c[2] + float(window_offset(a)) * gprm.angular_step
    y = c[1] + float(window_offset(j)) * gprm.linear_step
    row = center_row[run]
    if (gprm.bounded != 0 and use_box != 0 and prm.occupied_threshold >= 0.0
            and known_box[box_row[run], 2] < known_box[box_row[run], 0]):
        # nothing ever written in the map (log-odds 0, not occupied): every beam misses, every
        # candidate scores 0 and the thread's first one is its best
        score[run, a, j] = 0.0
        pose[run, a, j] = wp.vec3(c[0] + float(window_offset(0)) * gprm.linear_step, y, yaw)
        return
    best = float(NO_SCORE)
    best_pose = c
    used = int(0)
    known = float(NO_SCORE)
    if gprm.bounded != 0:
        used = scored_beam_count(ranges, step, prm)
        known = scan_score(occupancy, row, grid, prm, ranges, step, beam_angles, c)   # a candidate of every window
    for i in range(2 * nx + 1):
        cand = wp.vec3(c[0] + float(window_offset(i)) * gprm.linear_step, y, yaw)
        s = float(0.0)
        if gprm.bounded != 0:
            s = bounded_scan_score(occupancy, row, grid, prm, ranges, step, beam_angles, cand, used,
                                   wp.max(known, best))
        else:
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
                      params: ScanMatchParams, search_params: GapSearchParams, maps_per_run: int, device,
                      known_box=None) -> None:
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
        known_box: The maps' known-cell boxes (min_ix, min_iy, max_ix, max_iy), (maps, 4) int32, or
            None: with them a map never written is not scanned (:func:`launch_window_search`).
    """
    runs = search.shape[0]
    wp.launch(gap_center_kernel, dim=runs, device=device,
              inputs=[search, n_active, carry, particles, map_index, int(maps_per_run), center, center_row])
    launch_window_search(search, center, center_row, unobserved, schedule, entry, occupancy, ranges, beam_angles,
                         score, pose, grid=grid, params=params, search_params=search_params, known_box=known_box,
                         device=device)
    wp.launch(gap_apply_kernel, dim=runs, device=device,
              inputs=[search, n_active, center, score, pose, particles, found])


def launch_window_search(search, center, center_row, window, schedule, entry, occupancy, ranges, beam_angles, score,
                         pose, *, grid: GridGeometry, params: ScanMatchParams, search_params: GapSearchParams,
                         known_box=None, box_row=None, per_run: bool = False, device) -> None:
    """Score the window around each searching run's centre: each (yaw, y row) thread's best candidate.

    The gap search's, the loop search's and the motion search's grid (:func:`gap_search_kernel`). With
    ``search_params.bounded`` the candidates that cannot be the window's best are dropped mid-scan,
    and with ``known_box`` a map whose box is empty (never written) is not scanned (every candidate
    scores 0); the window's best pose and score are then those of the full search bit for bit.

    Args:
        search: 1 where the run searches, (run_count,) int32; other runs get NO_SCORE everywhere.
        center, center_row: The centre pose and its map row per run, (run_count,).
        window: (shift [m], turn [rad]) per recording step, (steps,) vec2; with ``per_run`` per run,
            (run_count,) vec2 (:mod:`magslam_warp.kernels.motionsearch`).
        schedule, entry, occupancy, ranges, beam_angles: As :func:`launch_gap_search`.
        score, pose: (run_count, yaw_slots, row_slots), written: each thread's best candidate.
        grid, params, search_params: The maps' geometry, the matcher's parameters, the grid.
        known_box: The maps' known-cell boxes, (maps, 4) int32, or None.
        box_row: Each run's row of ``known_box``, (run_count,) int32; None: ``center_row`` (the
            loop search scores a scratch copy of the centre's map, whose box is the centre map's).
        device: Warp device.
    """
    use_box = known_box is not None
    if known_box is None:
        known_box = wp.zeros((1, 4), dtype=wp.int32, device=device)
    wp.launch(gap_search_kernel, dim=(search.shape[0], search_params.yaw_slots, search_params.row_slots),
              device=device, inputs=[search, center, center_row, window, schedule, entry, occupancy, grid, params,
                                     search_params, ranges, beam_angles, known_box,
                                     center_row if box_row is None else box_row, int(use_box), int(bool(per_run)),
                                     score, pose])
