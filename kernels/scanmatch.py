"""GMapping's scan matcher, batched: one thread per (run, particle), a map row per particle.

The improved proposal of GMapping (Grisetti, Stachniss & Burgard 2007; openslam_gmapping
``ScanMatcher::score``, ``likelihoodAndScore`` and ``optimize``), for many particles at once:

* **Beam terms.** A beam of range z is used when ``range_min <= z < usable_range`` and
  ``z < range_max`` (so a no-return reading is never scored as a hit; NaN dropouts fail every
  comparison and are skipped), and only every ``(beam_skip + 1)``-th beam, starting at beam
  ``beam_skip`` (GMapping's ``lskip`` counter). Its end point falls in a cell; in the
  ``(2 k + 1)^2`` window around that cell (``k = kernel_size``) a cell *matches* when it is
  occupied (log-odds above ``occupied_threshold``) and faces the sensor: of its two neighbours
  back along the beam (one step against the beam's x direction, one against its y direction), at
  least one is not occupied (GMapping's ``fullnessThreshold`` tests on ``cell`` and ``fcell``;
  see below for why two neighbours). With d the distance [m] from the end point to the nearest
  matching cell's centre, the beam adds
  ``exp(-d^2 / score_sigma)`` to the score and ``-d^2 / likelihood_sigma`` to the log-likelihood,
  or ``-0.5 / likelihood_sigma`` (GMapping's ``nullLikelihood / lsigma``) to the log-likelihood
  when nothing in the window matches. As in GMapping the two "sigmas" divide d^2 directly, so
  they are variances [m^2] in all but name (ROS defaults ``sigma`` 0.05, ``lsigma`` 0.075).
* **Hill climbing** (``optimize``): from the particle's pose, try the six moves +x, -x, -y, +y
  (world frame), +yaw, -yaw with the current steps and keep the best if it beats the current
  score; when no move improves, halve both steps; stop when no move improves after
  ``iterations`` halvings. The refined pose is kept when its score exceeds ``minimum_score``
  (GMapping's ``minimumScore``), otherwise the particle keeps its pose; the outputs are the kept
  pose, its score, its log-likelihood and its count of matched beams.

Where this differs from GMapping, and why:

* GMapping measures d to the mean of the hits recorded in a cell; the maps here store log-odds
  only, so d is measured to the cell's centre.
* GMapping's free-side cell is ``pr + world2map(pfree - phit)`` with ``pfree`` sqrt(2) cells
  back along the beam (in ``score``, which the climb uses, only sqrt(2) * delta^2 back):
  ``world2map`` of a difference vector adds the map's own offset (half the map's size in cells
  for slam_gmapping's map centred on 0), so in practice the test reads a cell far away (usually
  unallocated, hence unknown) and passes, and any occupied cell in the window matches. The
  intended test, one cell back along the beam (the offset rounded), fails on straight walls hit
  at grazing incidence, the common case in a corridor: a beam at 10 deg onto a wall along x
  steps back to (-1, 0), which is the wall itself, so the wall never matches.
  Here a window cell matches when either of its back neighbours along x and along y (against the
  signs of the beam direction) is not occupied, i.e. the cell has a face the beam could have
  entered through; a cell deep inside a thick wall, or seen from behind a thick wall, has none.
  Unknown cells and cells outside the grid are "not occupied", as GMapping's unknown cell
  (fullness -1) is. ``facing_test`` 0 drops the test (GMapping's code in effect). Measured on
  the four shared CARMEN logs (benchmarks/bench_scanmatch.py, ``--local 50``, 12 scans x 30
  particles each, log-odds maps drawn at the published poses): the climb's median distance to
  the published pose is 0.017 / 0.029 / 0.027 / 0.018 m with the test and 0.019 / 0.021 / 0.027 /
  0.021 m without (90th percentiles 0.049 / 0.084 / 0.054 / 0.038 against 0.073 / 0.103 / 0.046 /
  0.035 m), for 25 % less time without: no clear winner on accuracy, so the default keeps
  GMapping's stated intent.
* GMapping scores a beam when ``z <= maxUrange`` (and ``score`` drops z == 0); here a beam at or
  beyond ``usable_range`` is never scored, nor one under ``range_min``, nor a no-return.
* GMapping's climb has no cap on the number of improving rounds; ``max_rounds`` bounds the
  rounds (each six score evaluations) so one particle cannot stall a GPU warp.
* GMapping's climb is not bounded by the motion model: it walks as long as the score grows, and on
  a corridor that looks alike along its axis (or a room that looks alike turned) it leaves the
  motion model's support (single-step heading jumps of 16-27 deg where the odometry turned
  < 1.5 deg, measured on freiburg-079 and fhw). With ``motion_bound`` k > 0 a move is taken only
  when the robot pose under it stays within Mahalanobis distance k of the particle's motion
  prediction (:mod:`magslam_warp.kernels.motion_prior`; a particle drawn beyond it may only move
  inwards), on the whole pose or, ``bound_axes`` 1, on the heading alone (the engine's default:
  the axis on which GMapping's odometry model holds the true motion, ``FilterConfig``): the mode of Grisetti et al.'s improved proposal ``p(z | m, x) p(x | x', u)`` with
  the motion model taken as flat over its k-sigma support, as their paper does around the
  likelihood's peak, and the window Cartographer's real-time correlative matcher searches. The
  output ``prior_distance`` (the output pose's squared distance) lets the weight take the motion
  density at the matched pose (``launch_tempered``). k = 0 is GMapping's climb bit for bit.
* Along a corridor the climb's objective is flat along the axis but for one bias: the map behind
  the robot is denser than ahead (grazing beams mark a far wall sparsely), so moving back along the
  axis matches more beams and GMapping's climb, which takes any gain, drives short. With
  ``degeneracy`` 1 (off by default, measured in ``FilterConfig.match_degeneracy``), after the climb
  the translation along the scan's weakest direction is the Gaussian product of the climbed pose
  and the particle's motion draw (:func:`degeneracy_remap`: Grisetti et al.'s proposal, scan
  likelihood times motion model, along that direction; Zhang, Kaess & Singh 2016's remapping keeps
  the prediction where the scan is degenerate). The particle moves to the remapped pose but keeps
  the climbed pose's terms (score, log-likelihood, matched beams): the improved proposal's weight is
  the likelihood around its mode (Grisetti et al.: ``eta``, the normaliser of likelihood times motion
  model), whatever sample is then drawn from it, and the loop search reads the same score as the fit.
  Taken at the remapped pose (session 7), the terms marked a sample that the weakest direction moved
  off the scan's mode as a misfit, so in open halls the loop search fired at most scans and the
  weights spread (BENCHMARKS.md, *The degeneracy remap on session 9's default*).
* The output yaw is wrapped to [-pi, pi).

``launch_scan_likelihood`` evaluates the same terms at given poses without climbing: the
likelihood-field ("nearest hit") laser model, also usable as the weight of the paper's filter.

Maps are log-odds rows ``occupancy[run * maps_per_run + map_index[run, p]]``: either global
rows (``maps_per_run`` 0; per-particle maps ``r * particle_count + p``, the paper's one map per
run ``r``) or slots within the run's ``maps_per_run`` maps (run-major storage); the kernels do
not care which design it is.

On a GPU each particle is a block of ``CUDA_LANES`` threads that share its beams (the sums are
block reductions, so every lane takes the same climbing decisions); 3000 particles as 3000
threads would leave an H100 nearly idle. On the CPU a block is one thread. Sums in a different
order differ in the last bits, so a GPU and the CPU may settle near-ties differently.

Nothing is validated here: the engine checks its inputs once.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.motion_prior import (prior_distance2, prior_information, prior_mean,
                                               prior_translation_information)

CUDA_LANES = 32
"""Threads per particle on a GPU (one warp): they share the beams and reduce the sums, so a batch
of a few thousand particles still fills the card; on the CPU a particle is one thread."""

NO_MATCH = wp.constant(1.0e30)
"""Squared distance standing for "no matching cell in the window"."""


@wp.struct
class ScanMatchParams:
    """Parameters of the matcher (GMapping's names in brackets; ROS slam_gmapping defaults).

    Attributes:
        occupied_threshold: A cell is occupied when its log-odds exceed this.
        kernel_size: Half-size k of the search window in cells [kernelSize, 1].
        score_sigma: Score term exp(-d^2 / score_sigma) [m^2] [sigma, 0.05].
        likelihood_sigma: Log-likelihood term -d^2 / likelihood_sigma [m^2] [lsigma, 0.075].
        usable_range: Beams at or beyond this range [m] are not scored [maxUrange].
        range_min: Beams under this range [m] are not scored.
        range_max: The sensor's no-return threshold [m]: such readings are never scored.
        beam_skip: Score every (beam_skip + 1)-th beam, from beam beam_skip [lskip, 0].
        linear_step: Initial x and y step [m] [lstep, 0.05].
        angular_step: Initial yaw step [rad] [astep, 0.05].
        iterations: Step halvings before the climb stops [iterations, 5].
        max_rounds: Most rounds of six moves (a guard GMapping lacks).
        minimum_score: The refined pose is kept only when its score exceeds this [minimumScore, 0].
        facing_test: 1: a window cell matches only when it faces the beam (a back neighbour not
            occupied); 0: any occupied cell matches (what GMapping's code does in effect).
        window_reuse: 1: in a round of the climb, moves whose end point stays in the unmoved end
            point's cell (most of them once the steps are halved) take their nearest match from
            that cell's window mask, read once (:func:`window_mask`), instead of searching the
            window again: the same minimum; 0: every move searches (tests compare the two).
        motion_bound: The climb stays within this many standard deviations (Mahalanobis distance)
            of the motion model's prediction where the run's prior is on; 0: unbounded (GMapping).
        bound_axes: 0: the bound is on the whole pose (x, y, yaw); 1: on the heading alone.
        degeneracy: 1: after the climb, along the direction the scan constrains least the
            translation is the information-weighted mean of the climbed pose's and the particle's
            motion-model draw (:func:`degeneracy_remap`), where the run's prior is on; 0: off.
        laser_offset: The laser's distance ahead of the robot centre [m] (poses climbed are the
            laser's; the prior is the robot's).
    """

    occupied_threshold: float
    kernel_size: int
    score_sigma: float
    likelihood_sigma: float
    usable_range: float
    range_min: float
    range_max: float
    beam_skip: int
    linear_step: float
    angular_step: float
    iterations: int
    max_rounds: int
    minimum_score: float
    facing_test: int
    window_reuse: int
    motion_bound: float
    bound_axes: int
    degeneracy: int
    laser_offset: float


def scan_match_params(*, occupied_threshold: float, usable_range: float, range_min: float, range_max: float,
                      kernel_size: int = 1, score_sigma: float = 0.05, likelihood_sigma: float = 0.075,
                      beam_skip: int = 0, linear_step: float = 0.05, angular_step: float = 0.05,
                      iterations: int = 5, max_rounds: int = 100, minimum_score: float = 0.0,
                      facing_test: bool = True, window_reuse: bool = True, motion_bound: float = 0.0,
                      bound_axes: int = 0, degeneracy: bool = False, laser_offset: float = 0.0) -> ScanMatchParams:
    """A :class:`ScanMatchParams` (host side); the defaults are ROS slam_gmapping's."""
    p = ScanMatchParams()
    p.occupied_threshold = float(occupied_threshold)
    p.kernel_size = int(kernel_size)
    p.score_sigma = float(score_sigma)
    p.likelihood_sigma = float(likelihood_sigma)
    p.usable_range = float(usable_range)
    p.range_min = float(range_min)
    p.range_max = float(range_max)
    p.beam_skip = int(beam_skip)
    p.linear_step = float(linear_step)
    p.angular_step = float(angular_step)
    p.iterations = int(iterations)
    p.max_rounds = int(max_rounds)
    p.minimum_score = float(minimum_score)
    p.facing_test = 1 if facing_test else 0
    p.window_reuse = 1 if window_reuse else 0
    p.motion_bound = float(motion_bound)
    p.bound_axes = int(bound_axes)
    p.degeneracy = 1 if degeneracy else 0
    p.laser_offset = float(laser_offset)
    return p


@wp.func
def back_step(c: float) -> int:
    """Cell step against a direction component c: -1 for c > 0, else +1."""
    if c > 0.0:
        return -1
    return 1


@wp.func
def occupied_at(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, cx: int, cy: int,
                threshold: float) -> bool:
    """Whether cell (cx, cy) of map ``row`` is occupied; outside the grid it is not."""
    if cx < 0 or cy < 0 or cx >= g.width or cy >= g.height:
        return False
    return occupancy[row, cy * g.width + cx] > threshold


@wp.func
def window_offset(j: int) -> int:
    """The j-th window offset from the centre out: 0, -1, 1, -2, 2, ..."""
    half = (j + 1) >> 1
    if (j & 1) == 1:
        return -half
    return half


@wp.func
def nearest_match(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, threshold: float, k: int,
                  facing: int, u: float, v: float, ca: float, sa: float) -> float:
    """Squared distance [cells^2] from end point (u, v) [cells] to the nearest matching cell centre
    of its window, or NO_MATCH; (ca, sa) is the beam direction; ``facing`` 1 applies the facing test.

    The window is scanned from the centre out and a cell is read only when it could beat the best
    distance so far, so the common case (a match in the end point's own cell) reads few cells;
    the result is the plain minimum over the window.
    """
    ix = int(wp.floor(u))
    iy = int(wp.floor(v))
    fu = u - float(ix) - 0.5
    fv = v - float(iy) - 0.5
    sx = back_step(ca)
    sy = back_step(sa)
    best = float(NO_MATCH)
    span = 2 * k + 1
    for jy in range(span):
        dy = window_offset(jy)
        ey = fv - float(dy)
        ey2 = ey * ey
        cy = iy + dy
        if ey2 < best and cy >= 0 and cy < g.height:
            for jx in range(span):
                dx = window_offset(jx)
                ex = fu - float(dx)
                d2 = ex * ex + ey2
                cx = ix + dx
                if d2 < best and cx >= 0 and cx < g.width:
                    if occupancy[row, cy * g.width + cx] > threshold:
                        if facing == 0 or not occupied_at(occupancy, row, g, cx + sx, cy, threshold) or not occupied_at(
                                occupancy, row, g, cx, cy + sy, threshold):
                            best = d2
    return best


TABLE_KERNEL_SIZE = 1
"""The window half-size the match table serves: 3 x 3 offsets, 9 bits of a uint16 per quadrant."""


@wp.func
def matches_facing(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, threshold: float,
                   facing: int, cx: int, cy: int, sx: int, sy: int) -> bool:
    """Whether in-grid cell (cx, cy) matches a beam whose back steps are (sx, sy): occupied and,
    with ``facing``, a back neighbour along x or along y not occupied (see :func:`nearest_match`)."""
    if occupancy[row, cy * g.width + cx] > threshold:
        if facing == 0 or not occupied_at(occupancy, row, g, cx + sx, cy, threshold) or not occupied_at(
                occupancy, row, g, cx, cy + sy, threshold):
            return True
    return False


@wp.func
def quadrant(ca: float, sa: float) -> int:
    """Beam quadrant: bit 0 set when the beam points to +x, bit 1 when to +y (the facing test's
    back steps are -1 along those axes)."""
    q = int(0)
    if ca > 0.0:
        q = q | 1
    if sa > 0.0:
        q = q | 2
    return q


@wp.func
def window_mask(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, threshold: float, facing: int,
                ix: int, iy: int, q: int) -> int:
    """9-bit mask (bit 3 (dy + 1) + dx + 1) of the in-grid cells of the 3 x 3 window around cell
    (ix, iy) that match a beam of quadrant ``q`` (:func:`quadrant`)."""
    sx = 1 - 2 * (q & 1)
    sy = 1 - (q & 2)
    mask = int(0)
    for jy in range(3):
        y = iy + jy - 1
        if y >= 0 and y < g.height:
            for jx in range(3):
                x = ix + jx - 1
                if x >= 0 and x < g.width:
                    if matches_facing(occupancy, row, g, threshold, facing, x, y, sx, sy):
                        mask = mask | (1 << (jy * 3 + jx))
    return mask


@wp.func
def mask_nearest(mask: int, fu: float, fv: float) -> float:
    """Squared distance [cells^2] from an end point at (fu, fv) from its cell's centre to the nearest
    cell set in its window's ``mask``, or NO_MATCH: the minimum :func:`nearest_match` finds, from
    the same expression per cell."""
    best = float(NO_MATCH)
    if mask == 0:
        return best
    for jy in range(3):
        if (mask >> (jy * 3)) & 7 != 0:
            ey = fv - float(jy - 1)
            ey2 = ey * ey
            for jx in range(3):
                if (mask >> (jy * 3 + jx)) & 1 != 0:
                    ex = fu - float(jx - 1)
                    d2 = ex * ex + ey2
                    if d2 < best:
                        best = d2
    return best


@wp.kernel(enable_backward=False)
def match_table_kernel(build: wp.array(dtype=wp.int32), map_index: wp.array2d(dtype=wp.int32), maps_per_run: int,
                       occupancy: wp.array2d(dtype=wp.float32), bbox: wp.array2d(dtype=wp.int32), grid: GridGeometry,
                       threshold: float, facing: int, table: wp.array3d(dtype=wp.uint16)):
    run, c = wp.tid()
    if build[run] == 0:
        return
    row = run * maps_per_run + map_index[run, 0]
    cx = c % grid.width
    cy = c // grid.width
    # a window reaches one cell past the known box; outside that every mask is 0
    inside = cx >= bbox[row, 0] - 1 and cx <= bbox[row, 2] + 1 and cy >= bbox[row, 1] - 1 and cy <= bbox[row, 3] + 1
    for q in range(4):
        mask = int(0)
        if inside:
            mask = window_mask(occupancy, row, grid, threshold, facing, cx, cy, q)
        if inside or table[run, c, q] != wp.uint16(0):
            table[run, c, q] = wp.uint16(mask)


@wp.func
def table_nearest(table: wp.array3d(dtype=wp.uint16), run: int, g: GridGeometry, u: float, v: float, ca: float,
                  sa: float) -> float:
    """:func:`nearest_match` (window half-size 1) from run ``run``'s match table: the same minimum
    of the same squared distances over the matching cells of the end point's window, or NO_MATCH.
    An end point outside the grid returns -1 (the caller then searches the map itself)."""
    ix = int(wp.floor(u))
    iy = int(wp.floor(v))
    if ix < 0 or iy < 0 or ix >= g.width or iy >= g.height:
        return -1.0
    mask = int(table[run, iy * g.width + ix, quadrant(ca, sa)])
    return mask_nearest(mask, u - float(ix) - 0.5, v - float(iy) - 0.5)


@wp.func
def beam_used(z: float, prm: ScanMatchParams) -> bool:
    """Whether a reading is scored: in [range_min, usable_range) and not a no-return (NaN: no)."""
    return z >= prm.range_min and z < prm.usable_range and z < prm.range_max


@wp.func
def add_beam(terms: wp.vec3, best: float, cell2: float, prm: ScanMatchParams) -> wp.vec3:
    """``terms`` (score, log-likelihood, count) plus one beam whose nearest match is ``best`` [cells^2]."""
    if best < NO_MATCH:
        d2 = best * cell2
        return wp.vec3(terms[0] + wp.exp(-d2 / prm.score_sigma), terms[1] - d2 / prm.likelihood_sigma,
                       terms[2] + 1.0)
    return wp.vec3(terms[0], terms[1] - 0.5 / prm.likelihood_sigma, terms[2])


@wp.func
def add_beam_sign(terms: wp.vec3, best: float, cell2: float, prm: ScanMatchParams) -> wp.vec3:
    """:func:`add_beam` with the score replaced by its sign: 1 once a beam's term is positive, else 0
    (the log-likelihood and the count are :func:`add_beam`'s, the same operations in the same order;
    only the first positive term's exponential is evaluated)."""
    if best < NO_MATCH:
        d2 = best * cell2
        sign = terms[0]
        if sign == 0.0:
            if wp.exp(-d2 / prm.score_sigma) > 0.0:
                sign = 1.0
        return wp.vec3(sign, terms[1] - d2 / prm.likelihood_sigma, terms[2] + 1.0)
    return wp.vec3(terms[0], terms[1] - 0.5 / prm.likelihood_sigma, terms[2])


@wp.func
def beam_end(gx: float, gy: float, inv: float, yaw: float, z: float, angle: float) -> wp.vec4:
    """End point (u, v) [cells] and direction (cos, sin) of one beam (range ``z`` [m] at ``angle``
    [rad]) from a pose at grid coordinates (``gx``, ``gy``) [cells] with heading ``yaw``; ``inv``
    is 1 / cell size. The one place the end point is computed, so that the match table's lookup
    and the map's window search (:func:`beam_match`) read the same point."""
    a = yaw + angle
    ca = wp.cos(a)
    sa = wp.sin(a)
    zc = z * inv
    return wp.vec4(gx + zc * ca, gy + zc * sa, ca, sa)


@wp.func
def beam_match(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
               gx: float, gy: float, inv: float, yaw: float, z: float, angle: float) -> float:
    """:func:`nearest_match` of one beam (range ``z`` [m] at ``angle`` [rad]) from a pose at grid
    coordinates (``gx``, ``gy``) [cells] with heading ``yaw``; ``inv`` is 1 / cell size."""
    e = beam_end(gx, gy, inv, yaw, z, angle)
    return nearest_match(occupancy, row, g, prm.occupied_threshold, prm.kernel_size, prm.facing_test,
                         e[0], e[1], e[2], e[3])


@wp.func
def beam_terms(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
               ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
               pose: wp.vec3, first: int, stride: int) -> wp.vec3:
    """(score, log-likelihood, matched beam count) of the scored beams ``first``, ``first + stride``, ...
    of one scan at one pose against map ``row``, summed by one thread."""
    inv = 1.0 / g.cell_size
    cell2 = g.cell_size * g.cell_size
    gx = (pose[0] - g.origin_x) * inv
    gy = (pose[1] - g.origin_y) * inv
    terms = wp.vec3(0.0, 0.0, 0.0)
    for b in range(first, beam_angles.shape[0], stride):
        z = ranges[step, b]
        if beam_used(z, prm):
            best = beam_match(occupancy, row, g, prm, gx, gy, inv, pose[2], z, beam_angles[b])
            terms = add_beam(terms, best, cell2, prm)
    return terms


@wp.func
def match_terms(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
                ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
                pose: wp.vec3, lane: int, lanes: int) -> wp.vec3:
    """(score, log-likelihood, matched beam count) of one scan at one pose against map ``row``.

    The ``lanes`` threads of a block share the beams (lane l takes every ``lanes``-th scored beam
    from the l-th) and every lane gets the block's total.
    """
    stride = prm.beam_skip + 1
    terms = beam_terms(occupancy, row, g, prm, ranges, step, beam_angles, pose, prm.beam_skip + lane * stride,
                       stride * lanes)
    return wp.tile_sum(wp.tile(terms, preserve_type=True))[0]


@wp.func
def table_terms(table: wp.array3d(dtype=wp.uint16), run: int, occupancy: wp.array2d(dtype=wp.float32), row: int,
                g: GridGeometry, prm: ScanMatchParams, ranges: wp.array2d(dtype=wp.float32), step: int,
                beam_angles: wp.array(dtype=wp.float32), pose: wp.vec3, lane: int, lanes: int,
                score_sign: int) -> wp.vec3:
    """:func:`match_terms` with each beam's nearest match read from the run's match table (map
    ``row`` is the one the table was built from); bit for bit the same terms, or with ``score_sign``
    1 the same log-likelihood and count with the score's sign in place of the score
    (:func:`add_beam_sign`: per lane 1 where a term is positive, summed over the lanes)."""
    inv = 1.0 / g.cell_size
    cell2 = g.cell_size * g.cell_size
    gx = (pose[0] - g.origin_x) * inv
    gy = (pose[1] - g.origin_y) * inv
    terms = wp.vec3(0.0, 0.0, 0.0)
    stride = prm.beam_skip + 1
    for b in range(prm.beam_skip + lane * stride, beam_angles.shape[0], stride * lanes):
        z = ranges[step, b]
        if beam_used(z, prm):
            e = beam_end(gx, gy, inv, pose[2], z, beam_angles[b])
            best = table_nearest(table, run, g, e[0], e[1], e[2], e[3])
            if best < 0.0:
                best = nearest_match(occupancy, row, g, prm.occupied_threshold, prm.kernel_size, prm.facing_test,
                                     e[0], e[1], e[2], e[3])
            if score_sign != 0:
                terms = add_beam_sign(terms, best, cell2, prm)
            else:
                terms = add_beam(terms, best, cell2, prm)
    return wp.tile_sum(wp.tile(terms, preserve_type=True))[0]


@wp.func
def laser_end_point(ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
                    b: int) -> wp.vec2:
    """End point [m] of beam ``b`` in the laser frame."""
    z = ranges[step, b]
    a = beam_angles[b]
    return wp.vec2(z * wp.cos(a), z * wp.sin(a))


@wp.func
def scan_information(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
                     ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
                     pose: wp.vec3, lane: int, lanes: int) -> wp.vec3:
    """(xx, xy, yy) of ``sum n n^T`` [1] over the scored beams that match map ``row`` at ``pose`` and
    whose two neighbouring beams are scored too, ``n`` the world-frame unit normal of the surface
    the beam hit (perpendicular to the chord between its neighbours' end points): the Gauss-Newton
    information of the point-to-line fit per unit of per-beam information (Censi 2007; Zhang, Kaess
    & Singh 2016 take its eigenvalues as the degeneracy measure). Along a bare corridor every normal
    is across it, so the along-axis entry is 0. Shared among lanes as :func:`match_terms`."""
    inv = 1.0 / g.cell_size
    gx = (pose[0] - g.origin_x) * inv
    gy = (pose[1] - g.origin_y) * inv
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    total = wp.vec3(0.0, 0.0, 0.0)
    stride = prm.beam_skip + 1
    n_beams = beam_angles.shape[0]
    for b in range(prm.beam_skip + lane * stride, n_beams, stride * lanes):
        z = ranges[step, b]
        if b > 0 and b + 1 < n_beams and beam_used(z, prm):
            if beam_used(ranges[step, b - 1], prm) and beam_used(ranges[step, b + 1], prm):
                if beam_match(occupancy, row, g, prm, gx, gy, inv, pose[2], z, beam_angles[b]) < NO_MATCH:
                    chord = laser_end_point(ranges, step, beam_angles, b + 1) - laser_end_point(
                        ranges, step, beam_angles, b - 1)
                    length = wp.length(chord)
                    if length > 0.0:
                        tx = (c * chord[0] - s * chord[1]) / length
                        ty = (s * chord[0] + c * chord[1]) / length
                        # the normal (-ty, tx): n n^T = (ty^2, -tx ty, tx^2)
                        total = total + wp.vec3(ty * ty, -tx * ty, tx * tx)
    return wp.tile_sum(wp.tile(total, preserve_type=True))[0]


@wp.func
def degeneracy_remap(climbed: wp.vec3, start: wp.vec3, info: wp.vec3, beam_information: float,
                     prior_xy: wp.vec3) -> wp.vec3:
    """The climbed pose with its translation along the scan's least-constrained direction moved
    toward the motion model's draw ``start`` by the information-weighted mean (heading kept).

    ``info`` (xx, xy, yy): :func:`scan_information`, times ``beam_information`` [1/m^2] (the matched
    log-likelihood's curvature per beam along its normal, 2 / likelihood_sigma). ``prior_xy``
    (xx, xy, yy) [1/m^2]: the motion model's information on the translation (its marginal). With
    ``v`` the eigenvector of the smaller eigenvalue ``l`` of the scan's 2 x 2 information and ``p``
    the prior's along ``v``, the output is ``climbed - v (v . (climbed - start)) p / (l + p)``: the
    one-dimensional product of the two Gaussians along ``v`` (Grisetti et al. 2007's proposal, scan
    likelihood times motion model), so along a flat direction (``l`` 0) the draw is kept, as Zhang
    et al.'s solution remapping keeps the prediction there; along a well-seen one the climb wins.
    """
    a = info[0] * beam_information
    b = info[1] * beam_information
    d = info[2] * beam_information
    half = 0.5 * (a - d)
    low = 0.5 * (a + d) - wp.sqrt(half * half + b * b)
    # eigenvector of the smaller eigenvalue: the longer of the two null-space candidates
    v1 = wp.vec2(b, low - a)
    v2 = wp.vec2(low - d, b)
    v = v1
    if wp.length_sq(v2) > wp.length_sq(v1):
        v = v2
    if wp.length_sq(v) <= 0.0:
        v = wp.vec2(1.0, 0.0)      # isotropic (or no information at all): any direction is the weakest
        if a > d:
            v = wp.vec2(0.0, 1.0)
    v = wp.normalize(v)
    p = v[0] * v[0] * prior_xy[0] + 2.0 * v[0] * v[1] * prior_xy[1] + v[1] * v[1] * prior_xy[2]
    if low < 0.0:
        low = 0.0
    if p <= 0.0:
        return climbed
    shift = (v[0] * (climbed[0] - start[0]) + v[1] * (climbed[1] - start[1])) * p / (low + p)
    return wp.vec3(climbed[0] - v[0] * shift, climbed[1] - v[1] * shift, climbed[2])


@wp.func
def moved(pose: wp.vec3, move: int, linear: float, angular: float) -> wp.vec3:
    """GMapping's six moves in order: +x, -x, -y, +y (world frame), +yaw, -yaw."""
    if move == 0:
        return wp.vec3(pose[0] + linear, pose[1], pose[2])
    if move == 1:
        return wp.vec3(pose[0] - linear, pose[1], pose[2])
    if move == 2:
        return wp.vec3(pose[0], pose[1] - linear, pose[2])
    if move == 3:
        return wp.vec3(pose[0], pose[1] + linear, pose[2])
    if move == 4:
        return wp.vec3(pose[0], pose[1], pose[2] + angular)
    return wp.vec3(pose[0], pose[1], pose[2] - angular)


MoveTerms = wp.types.matrix(shape=(6, 3), dtype=wp.float32)
"""(score, log-likelihood, count) of each of the six moves of a round, one row per move."""


@wp.func
def round_terms(occupancy: wp.array2d(dtype=wp.float32), row: int, g: GridGeometry, prm: ScanMatchParams,
                ranges: wp.array2d(dtype=wp.float32), step: int, beam_angles: wp.array(dtype=wp.float32),
                pose: wp.vec3, linear: float, angular: float, lane: int, lanes: int) -> MoveTerms:
    """The terms of all six moves of :func:`moved` from ``pose``, in one pass over the beams.

    The four translations share the beam direction of ``pose``; the two turns rotate it by
    +-``angular``; so a beam costs one sine and cosine per round instead of six. Beams are shared
    among the block's lanes as in :func:`match_terms`; every lane gets the block's totals.
    """
    inv = 1.0 / g.cell_size
    cell2 = g.cell_size * g.cell_size
    gx = (pose[0] - g.origin_x) * inv
    gy = (pose[1] - g.origin_y) * inv
    step_cells = linear * inv
    ct = wp.cos(angular)
    st = wp.sin(angular)
    thr = prm.occupied_threshold
    k = prm.kernel_size
    out = MoveTerms()
    stride = prm.beam_skip + 1
    for b in range(prm.beam_skip + lane * stride, beam_angles.shape[0], stride * lanes):
        z = ranges[step, b]
        if beam_used(z, prm):
            a = pose[2] + beam_angles[b]
            ca = wp.cos(a)
            sa = wp.sin(a)
            zc = z * inv
            u = gx + zc * ca
            v = gy + zc * sa
            cx = int(wp.floor(u))
            cy = int(wp.floor(v))
            cq = quadrant(ca, sa)
            mask = int(-1)             # the centre cell's window, read once for the moves that end in it
            for move in range(6):
                mu = u
                mv = v
                mc = ca
                ms = sa
                if move == 0:
                    mu = u + step_cells
                elif move == 1:
                    mu = u - step_cells
                elif move == 2:
                    mv = v - step_cells
                elif move == 3:
                    mv = v + step_cells
                else:
                    turn = st
                    if move == 5:
                        turn = -st
                    mc = ca * ct - sa * turn
                    ms = sa * ct + ca * turn
                    mu = gx + zc * mc
                    mv = gy + zc * ms
                mx = int(wp.floor(mu))
                my = int(wp.floor(mv))
                best = float(0.0)
                if prm.window_reuse != 0 and k == TABLE_KERNEL_SIZE and mx == cx and my == cy and quadrant(
                        mc, ms) == cq:
                    if mask < 0:
                        mask = window_mask(occupancy, row, g, thr, prm.facing_test, cx, cy, cq)
                    best = mask_nearest(mask, mu - float(mx) - 0.5, mv - float(my) - 0.5)
                else:
                    best = nearest_match(occupancy, row, g, thr, k, prm.facing_test, mu, mv, mc, ms)
                t = add_beam(wp.vec3(out[move, 0], out[move, 1], out[move, 2]), best, cell2, prm)
                out[move, 0] = t[0]
                out[move, 1] = t[1]
                out[move, 2] = t[2]
    return wp.tile_sum(wp.tile(out, preserve_type=True))[0]


@wp.kernel(enable_backward=False)
def scan_match_kernel(
    poses: wp.array2d(dtype=wp.vec3),
    n_active: wp.array(dtype=wp.int32),
    matching: wp.array(dtype=wp.int32),
    map_index: wp.array2d(dtype=wp.int32),
    maps_per_run: int,
    occupancy: wp.array2d(dtype=wp.float32),
    grid: GridGeometry,
    prm: ScanMatchParams,
    ranges: wp.array2d(dtype=wp.float32),
    beam_angles: wp.array(dtype=wp.float32),
    schedule: wp.array2d(dtype=wp.int32),
    entry: wp.array(dtype=wp.int32),
    poses_out: wp.array2d(dtype=wp.vec3),
    score: wp.array2d(dtype=wp.float32),
    log_likelihood: wp.array2d(dtype=wp.float32),
    matched: wp.array2d(dtype=wp.int32),
    reloc_left: wp.array(dtype=wp.int32),
    climb_relocalizing: int,
    table: wp.array3d(dtype=wp.uint16),
    use_table: int,
    prior_on: wp.array(dtype=wp.int32),
    prior_anchor: wp.array2d(dtype=wp.vec3),
    prior_delta: wp.array(dtype=wp.vec3),
    prior_cov: wp.array(dtype=wp.mat33),
    prior_distance: wp.array2d(dtype=wp.float32),
    score_sign: int,
    lanes: int,
):
    run, p, lane = wp.tid()
    start = poses[run, p]
    if matching[run] == 0 or p >= n_active[run]:
        if lane == 0:
            poses_out[run, p] = start
            score[run, p] = 0.0
            log_likelihood[run, p] = 0.0
            matched[run, p] = 0
            prior_distance[run, p] = 0.0
        return
    step = schedule[run, entry[0]]
    row = run * maps_per_run + map_index[run, p]
    scored_only = reloc_left[run] > 0 and climb_relocalizing == 0
    start_terms = wp.vec3(0.0, 0.0, 0.0)
    if scored_only and use_table != 0:
        start_terms = table_terms(table, run, occupancy, row, grid, prm, ranges, step, beam_angles, start, lane,
                                  lanes, score_sign)
    else:
        start_terms = match_terms(occupancy, row, grid, prm, ranges, step, beam_angles, start, lane, lanes)
    current = start
    current_terms = start_terms
    best_score = float(-1.0)
    linear = prm.linear_step
    angular = prm.angular_step
    refinement = int(0)
    rounds = int(0)
    climbing = int(1)
    if scored_only:
        climbing = 0               # a relocalising run is scored at its sampled poses
    bounded = int(0)
    mean = wp.vec3(0.0, 0.0, 0.0)
    information = wp.mat33()
    limit2 = prm.motion_bound * prm.motion_bound
    current_d2 = float(0.0)
    if prm.motion_bound > 0.0 and prior_on[run] != 0:
        bounded = 1
        anchor = prior_anchor[run, p]
        mean = prior_mean(anchor, prior_delta[run])
        finest = wp.pow(0.5, float(prm.iterations))
        information = prior_information(anchor, prior_cov[run], prm.linear_step * finest,
                                        prm.angular_step * finest, prm.bound_axes)
        current_d2 = prior_distance2(start, prm.laser_offset, mean, information)
    while climbing == 1:
        if best_score >= current_terms[0]:
            refinement = refinement + 1
            linear = linear * 0.5
            angular = angular * 0.5
        best_score = current_terms[0]
        best_pose = current
        best_terms = current_terms
        best_d2 = current_d2
        moves = round_terms(occupancy, row, grid, prm, ranges, step, beam_angles, current, linear, angular, lane,
                            lanes)
        for move in range(6):
            if moves[move, 0] > best_terms[0]:
                candidate = moved(current, move, linear, angular)
                inside = int(1)
                d2 = float(0.0)
                if bounded == 1:
                    # the motion model's support: within the bound, or (from a draw beyond it)
                    # no farther out than the current pose
                    d2 = prior_distance2(candidate, prm.laser_offset, mean, information)
                    if d2 > limit2 and d2 > current_d2:
                        inside = 0
                if inside == 1:
                    best_terms = wp.vec3(moves[move, 0], moves[move, 1], moves[move, 2])
                    best_pose = candidate
                    best_d2 = d2
        current = best_pose
        current_terms = best_terms
        current_d2 = best_d2
        rounds = rounds + 1
        climbing = 0
        if (current_terms[0] > best_score or refinement < prm.iterations) and rounds < prm.max_rounds:
            climbing = 1
    if prm.degeneracy != 0 and prior_on[run] != 0 and not scored_only and current_terms[0] > prm.minimum_score:
        anchor = prior_anchor[run, p]
        prior_xy = prior_translation_information(anchor, prior_cov[run],
                                                 prm.linear_step * wp.pow(0.5, float(prm.iterations)))
        info = scan_information(occupancy, row, grid, prm, ranges, step, beam_angles, current, lane, lanes)
        remapped = degeneracy_remap(current, start, info, 2.0 / prm.likelihood_sigma, prior_xy)
        if remapped[0] != current[0] or remapped[1] != current[1]:
            # the particle moves to the remapped sample; its terms (the weight, the fit the loop
            # search reads) stay the climbed mode's: the improved proposal's weight is the
            # likelihood around the mode, the same wherever along the flat direction the sample lies
            current = remapped
            if bounded == 1:
                current_d2 = prior_distance2(current, prm.laser_offset, mean, information)
    if lane != 0:
        return
    if current_terms[0] > prm.minimum_score:
        poses_out[run, p] = wp.vec3(current[0], current[1], wrap_angle(current[2]))
        score[run, p] = current_terms[0]
        log_likelihood[run, p] = current_terms[1]
        matched[run, p] = int(current_terms[2])
        prior_distance[run, p] = current_d2
    else:
        poses_out[run, p] = start
        score[run, p] = start_terms[0]
        log_likelihood[run, p] = start_terms[1]
        matched[run, p] = int(start_terms[2])
        if bounded == 1:
            prior_distance[run, p] = prior_distance2(start, prm.laser_offset, mean, information)
        else:
            prior_distance[run, p] = 0.0


@wp.kernel(enable_backward=False)
def scan_likelihood_kernel(
    poses: wp.array2d(dtype=wp.vec3),
    n_active: wp.array(dtype=wp.int32),
    matching: wp.array(dtype=wp.int32),
    map_index: wp.array2d(dtype=wp.int32),
    maps_per_run: int,
    occupancy: wp.array2d(dtype=wp.float32),
    grid: GridGeometry,
    prm: ScanMatchParams,
    ranges: wp.array2d(dtype=wp.float32),
    beam_angles: wp.array(dtype=wp.float32),
    schedule: wp.array2d(dtype=wp.int32),
    entry: wp.array(dtype=wp.int32),
    score: wp.array2d(dtype=wp.float32),
    log_likelihood: wp.array2d(dtype=wp.float32),
    matched: wp.array2d(dtype=wp.int32),
    lanes: int,
):
    run, p, lane = wp.tid()
    if matching[run] == 0 or p >= n_active[run]:
        if lane == 0:
            score[run, p] = 0.0
            log_likelihood[run, p] = 0.0
            matched[run, p] = 0
        return
    t = match_terms(occupancy, run * maps_per_run + map_index[run, p], grid, prm, ranges, schedule[run, entry[0]],
                    beam_angles, poses[run, p], lane, lanes)
    if lane != 0:
        return
    score[run, p] = t[0]
    log_likelihood[run, p] = t[1]
    matched[run, p] = int(t[2])


def lanes_for(device) -> int:
    """Threads per particle: :data:`CUDA_LANES` on a GPU, 1 on the CPU (which runs a block as one thread)."""
    return CUDA_LANES if wp.get_device(device).is_cuda else 1


def launch_scan_match(poses, n_active, matching, map_index, occupancy, ranges, beam_angles, schedule, entry,
                      poses_out, score, log_likelihood, matched, *, grid: GridGeometry, params: ScanMatchParams,
                      device, maps_per_run: int = 0, reloc_left=None, climb_relocalizing: bool = True,
                      table=None, slots: int | None = None, prior=None, prior_distance=None,
                      relocalizing_scores: bool = True) -> None:
    """Refine every active particle of every matching run against its map by hill climbing.

    With ``params.motion_bound`` k > 0 and ``prior`` given, a run whose ``prior_on`` is 1 climbs
    only through poses within Mahalanobis distance k of its particle's motion prediction
    (:mod:`magslam_warp.kernels.motion_prior`): a move that would leave that support is not taken
    (a particle drawn beyond it may only move inwards); the rest of the climb, the minimum-score
    fallback and the outputs are GMapping's.

    Args:
        poses: Particle poses (x [m], y [m], yaw [rad]), shape (run_count, particle_count).
        n_active: Active particle count per run, shape (run_count,); slots beyond it are passed through.
        matching: 1 where the run matches at this entry, shape (run_count,); other runs are passed through.
        map_index: Map of each particle, shape (run_count, particle_count): its row of ``occupancy``
            is ``run * maps_per_run + map_index[run, p]``.
        occupancy: Log-odds maps, shape (map_count, height * width), row-major cells.
        ranges: Measured ranges [m], shape (steps, beams).
        beam_angles: Beam angles in the laser frame [rad], shape (beams,).
        schedule: Recording step per (run, entry); the scan of run r is row ``schedule[r, entry[0]]``.
        entry: Current schedule entry, shape (1,), on the device.
        poses_out: Refined poses, shape (run_count, particle_count); may be ``poses`` itself.
        score: GMapping score of the output pose, shape (run_count, particle_count); 0 where passed through.
        log_likelihood: Log-likelihood of the output pose, same shape; 0 where passed through.
        matched: Beams with a matching cell at the output pose, int32, same shape.
        grid: The maps' geometry.
        params: Matcher parameters (:func:`scan_match_params`).
        device: Warp device.
        maps_per_run: 0 when ``map_index`` holds global rows (``r * P + p`` per particle, ``r``
            shared), else the maps each run owns, ``map_index`` then holding slots within the run.
        reloc_left: Relocalisation entries left per run, int32 (run_count,), or None (no run
            relocalises).
        climb_relocalizing: False: a run with ``reloc_left > 0`` is not climbed; its particles
            keep their poses and get the terms at them (as :func:`launch_scan_likelihood`).
        table: The runs' match tables (:func:`launch_match_table`) for those relocalising runs, or None.
        slots: Launch over the first ``slots`` particle slots only (the caller knows no run holds
            more active particles); the outputs of the slots past them are left as they were.
        prior: None (no bound), or ``(on, anchor, delta, cov)``: 1 where the run's bound applies
            (runs,) int32; each particle's pose at its last processed scan (runs, particles) vec3
            (robot centre); the odometry since in the anchor's frame (runs,) vec3 and its
            covariance (runs,) mat33 (:func:`magslam_warp.kernels.motion_prior.launch_prior_accumulate`).
        prior_distance: None, or (runs, particles) float32: the output pose's squared Mahalanobis
            distance to its motion prediction (0 where the bound does not apply), for the weight.
        relocalizing_scores: False: where a relocalising run is scored from ``table`` and
            ``params.minimum_score`` is 0, its ``score`` output is only positive (where the GMapping
            score is) or 0, and one exponential a particle is evaluated instead of one a beam; the
            log-likelihood, the count and the output pose (which the minimum-score test picks from
            the score's sign) are bit for bit those of the full score. For a caller that reads no
            relocalising run's score (the engine: only the loop search reads scores, and it skips
            relocalising runs).
    """
    lanes = lanes_for(device)
    runs = poses.shape[0]
    if reloc_left is None:
        reloc_left = wp.zeros(runs, dtype=wp.int32, device=device)
    if prior is None:
        prior = (wp.zeros(runs, dtype=wp.int32, device=device), wp.zeros((1, 1), dtype=wp.vec3, device=device),
                 wp.zeros(1, dtype=wp.vec3, device=device), wp.zeros(1, dtype=wp.mat33, device=device))
    if prior_distance is None:
        prior_distance = wp.zeros(poses.shape, dtype=wp.float32, device=device)
    use_table = table is not None
    # the score's sign decides the minimum-score test exactly only where that minimum is 0
    sign_only = use_table and not relocalizing_scores and float(params.minimum_score) == 0.0
    if table is None:
        table = wp.zeros((1, 1, 4), dtype=wp.uint16, device=device)
    dim = poses.shape if slots is None else (runs, min(int(slots), poses.shape[1]))
    wp.launch_tiled(scan_match_kernel, dim=dim, block_dim=lanes, device=device,
                    inputs=[poses, n_active, matching, map_index, int(maps_per_run), occupancy, grid, params, ranges,
                            beam_angles, schedule, entry, poses_out, score, log_likelihood, matched, reloc_left,
                            int(bool(climb_relocalizing)), table, int(use_table), *prior, prior_distance,
                            int(sign_only), lanes])


def launch_match_table(build, map_index, occupancy, bbox, table, *, grid: GridGeometry, params: ScanMatchParams,
                       maps_per_run: int, device) -> None:
    """Build the match table of every run flagged in ``build`` from the map its particle 0 uses.

    The table holds, per cell of the grid and per beam quadrant (the signs of the beam's x and y
    direction, which fix the facing test's back neighbours), the 9-bit mask of the cells of the
    3 x 3 window around it that match (:func:`nearest_match` with window half-size 1): the
    window search of a beam ending in that cell becomes one read and the distances to the set
    bits, with the same minimum. It is valid while the map does not change: a relocalising run
    (every particle on one map that nobody writes) scored at its sampled poses. Cells farther
    than one cell from the map's known box get 0 (they were 0 or are cleared).

    Args:
        build: 1 where the run's table is (re)built, (runs,) int32.
        map_index: Map slot per particle, (runs, particles); the table is of slot ``map_index[run, 0]``.
        occupancy: Log-odds maps, (maps, cells); bbox: their known boxes, (maps, 4).
        table: (runs, cells, 4) uint16, rewritten for the flagged runs.
        params: The matcher's parameters (threshold, facing test; kernel_size must be 1).
    """
    if int(params.kernel_size) != TABLE_KERNEL_SIZE:
        raise ValueError(f"a match table serves window half-size {TABLE_KERNEL_SIZE}, not {params.kernel_size}")
    wp.launch(match_table_kernel, dim=(table.shape[0], table.shape[1]), device=device,
              inputs=[build, map_index, int(maps_per_run), occupancy, bbox, grid, float(params.occupied_threshold),
                      int(params.facing_test), table])


def launch_scan_likelihood(poses, n_active, matching, map_index, occupancy, ranges, beam_angles, schedule, entry,
                           score, log_likelihood, matched, *, grid: GridGeometry, params: ScanMatchParams,
                           device, maps_per_run: int = 0) -> None:
    """Score, log-likelihood and matched-beam count of every active particle at its pose (no climbing).

    The likelihood-field ("nearest hit") laser model. Arguments as :func:`launch_scan_match`.
    """
    lanes = lanes_for(device)
    wp.launch_tiled(scan_likelihood_kernel, dim=poses.shape, block_dim=lanes, device=device,
                    inputs=[poses, n_active, matching, map_index, int(maps_per_run), occupancy, grid, params, ranges,
                            beam_angles, schedule, entry, score, log_likelihood, matched, lanes])
