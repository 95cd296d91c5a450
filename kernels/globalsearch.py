"""Global search at a hijack's reappearance: seed the relocalising cloud from the sensor model.

After a hijack the paper spreads ``hijack_count`` particles uniformly over the mapped free space.
Over a whole building (CARMEN's csail: about 3000 m^2 of free cells, every heading possible
without a compass) 3000 particles leave about one per square metre and 6 degrees, while the
filter's laser likelihood is narrow (the likelihood field matches within one 0.1 m cell, a degree
of yaw moves an 8 m beam by 0.14 m): hardly a particle lands where the first scans could pick it
out. Sensor-resetting localisation (Lenser & Veloso 2000) and Mixture MCL (Thrun, Fox, Burgard &
Dellaert 2001) draw particles from the sensor model instead; Cartographer's global localisation
finds them with a branch and bound over a multi-resolution grid (``FastCorrelativeScanMatcher2D``:
a candidate box is scored by an upper bound of every pose in it, the best boxes are split).

This module does that at the reset entry, batched over runs, on the map the relocalising cloud
shares (the best particle's, ``map_slot``):

1. **Distance field** (:func:`launch_distance_field`): per cell of the grid inside the map's
   known box, the squared distance [cells^2] from its centre to the nearest occupied cell centre
   within ``field_radius`` cells (:data:`FAR` beyond it).
2. **Level 1, bounds** (:func:`launch_box_bounds`): boxes of ``stride`` x ``stride`` cells around
   positions every ``stride`` cells whose centre cell is known free (log-odds below
   ``free_threshold``, the uniform reset's rule), times yaw boxes of ``yaw_step`` (over the full
   circle, or over the compass band the uniform reset draws from). A box's score bounds the laser
   log-weight of every pose in it: each scored beam's end point moves by at most ``slack_xy``
   (half the box's diagonal) + the end point's cell (half a cell diagonal) + ``z sin(yaw_step /
   2)`` within the box, so its distance to the map is taken as ``max(0, d - slack)``, then scored
   with the filter's own per-beam term (below). The magnetic term (laser + magnetic mode) is added
   at the box centre. Each position keeps its best yaw box (a position is one candidate).
3. **Frontier** (:func:`launch_select_frontier`): the ``frontier`` boxes with the largest bounds
   per run (ties: the lower position index), a bounded branch and bound (a beam search).
4. **Level 2, exact** (:func:`launch_refine_frontier`): each frontier box is split into 3 x 3
   positions x 3 yaws (its sub-box centres) and each sub-pose is scored with the filter's own
   relocalising weight (the exact laser term below plus the magnetic term); the box keeps its best.
5. **Candidates** (:func:`launch_select_candidates`): the frontier by exact score, best first,
   skipping any within one box (``stride`` cells in x and y, ``yaw_step`` in yaw) of a better one
   already taken, up to ``candidate_count``. Look-alike places score alike and are all kept: the
   filter's following scans (and the magnetic term) choose between them, not this search.
6. **Seeding** (:func:`launch_seed_cloud`): the first ``seeded`` particles of the run (the rest
   keep their uniform draws, so a wrong set of candidates can still be recovered from) go to the
   candidates in turn (particle p to candidate p mod count), each uniform within a sub-box
   (+-stride / 6 in x and y, +-yaw_step / 6) around it.

The per-beam terms are the filter's relocalising ones, tempered as the filter tempers them:

* ``model`` 0, the scan matcher's likelihood field (:mod:`magslam_warp.kernels.scanmatch`): a
  beam whose end point lies within ``match_radius`` of an occupied cell adds ``-d^2 /
  likelihood_sigma``, else ``-0.5 / likelihood_sigma``; level 2 uses the scan matcher's own beam
  terms (nearest matching cell of the 3 x 3 window, facing test, usable range) bit for bit.
* ``model`` 1, the paper's count model (:mod:`magslam_warp.kernels.laser`): level 2 ray-casts every
  ``beam_stride``-th beam and counts ``|expected - z| < tolerance`` (the relocalising tolerance);
  level 1 counts end points within ``tolerance`` + slack of an occupied cell (the end-point
  analogue; no-return beams are not counted there).

The laser sum is divided by ``laser_temperature`` (the relocalising temperature); at level 1 only
every ``level1_stride``-th usable beam within ``max_range`` is scored and the sum is multiplied by
``level1_weight`` so it stands for the filter's beam count. The magnetic term is the filter's
``-0.5 ((b - m) / sigma)^2`` (``unknown_score`` where the map is unknown) divided by
``mag_temperature``, 0 where the run's mode does not score the field.

Poses are the robot's; the laser sees from ``laser_offset`` ahead. Every output is a function of
the run's map, scan, seed and entry alone (batch-independent, deterministic).
"""

from __future__ import annotations

import math

import warp as wp

from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.hijack import compass_heading
from magslam_warp.kernels.magnetic import lookup_bilinear, mag_log_weight
from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.raycast import cast_ray
from magslam_warp.kernels.rng import PURPOSE_GLOBAL_SEED, stream
from magslam_warp.kernels.scanmatch import ScanMatchParams, beam_terms

FAR = wp.constant(255)
"""Distance-field value (a uint8) of a cell with no occupied cell within the field radius."""

NO_BOX = wp.constant(-1.0e30)
"""Score of a position that is not a candidate (not free, outside the known box)."""

SUB = wp.constant(3)
"""Level 2 splits a box into SUB x SUB positions x SUB yaws."""


@wp.struct
class GlobalSearchParams:
    """Parameters of the search (host side: :func:`global_search_params`).

    Attributes:
        stride: Box edge and position spacing [cells].
        yaw_step: Yaw box width [rad].
        yaw_half_width: Compass band half-width [rad] (0: the full circle).
        field_radius: Distance-field reach [cells].
        max_range: Level 1 scores beams shorter than this [m].
        range_min: Beams shorter than this [m] are not scored.
        range_max: The sensor's no-return threshold [m].
        level1_stride: Level 1 scores every n-th beam.
        level1_weight: Multiplier of the level 1 laser sum (the filter's beams per scored one).
        beam_stride: The count model's beam stride (level 2).
        model: 0: likelihood field (scan matcher); 1: count model (ray cast).
        match_radius: Likelihood field: the largest matched distance [m]; count model: the tolerance [m].
        likelihood_sigma: Likelihood field ``lsigma`` [m^2].
        laser_temperature: Divisor of the laser sum (the relocalising temperature).
        cast_range: The count model's cast range R [m].
        free_threshold: A position's cell is free below this log-odds.
        mag_sigma: Magnetic likelihood sigma [sensor units].
        mag_unknown_score: Magnetic log-weight where the map is unknown.
        mag_temperature: Divisor of the magnetic term while relocalising.
        laser_offset: The laser's distance ahead of the robot centre [m].
    """

    stride: int
    yaw_step: float
    yaw_half_width: float
    field_radius: int
    max_range: float
    range_min: float
    range_max: float
    level1_stride: int
    level1_weight: float
    beam_stride: int
    model: int
    match_radius: float
    likelihood_sigma: float
    laser_temperature: float
    cast_range: float
    free_threshold: float
    mag_sigma: float
    mag_unknown_score: float
    mag_temperature: float
    laser_offset: float


LEVEL1_BEAMS = 64
"""Level 1 scores about this many beams of a scan (every ``ceil(beams / 64)``-th)."""


def global_search_params(*, cell_size: float, step: float, yaw_step: float, yaw_half_width: float,
                         max_range: float, range_min: float, range_max: float, beams: int, beam_stride: int,
                         model: int, match_radius: float, likelihood_sigma: float, laser_temperature: float,
                         cast_range: float, free_threshold: float, mag_sigma: float, mag_unknown_score: float,
                         mag_temperature: float, laser_offset: float) -> GlobalSearchParams:
    """A :class:`GlobalSearchParams`; the field reaches the largest slack plus the match radius.

    ``beam_stride`` is the filter's own stride over the beams (1 for the likelihood field, the
    count model's ``beam_stride``): level 1 takes every ``beam_stride * k``-th beam, ``k`` so that
    about :data:`LEVEL1_BEAMS` are scored, and weighs each k times.
    """
    p = GlobalSearchParams()
    p.stride = max(1, int(round(step / cell_size)))
    p.yaw_step = float(yaw_step)
    p.yaw_half_width = float(yaw_half_width)
    slack = slack_xy(p.stride, cell_size) + 0.5 * math.sqrt(2.0) * cell_size + max_range * math.sin(0.5 * yaw_step)
    p.field_radius = min(15, int(math.ceil((slack + match_radius) / cell_size)) + 1)
    p.max_range = float(max_range)
    p.range_min = float(range_min)
    p.range_max = float(range_max)
    k = max(1, int(math.ceil(beams / (beam_stride * LEVEL1_BEAMS))))
    p.level1_stride = int(beam_stride * k)
    p.level1_weight = float(k)
    p.beam_stride = int(beam_stride)
    p.model = int(model)
    p.match_radius = float(match_radius)
    p.likelihood_sigma = float(likelihood_sigma)
    p.laser_temperature = float(laser_temperature)
    p.cast_range = float(cast_range)
    p.free_threshold = float(free_threshold)
    p.mag_sigma = float(mag_sigma)
    p.mag_unknown_score = float(mag_unknown_score)
    p.mag_temperature = float(mag_temperature)
    p.laser_offset = float(laser_offset)
    return p


def slack_xy(stride: int, cell_size: float) -> float:
    """Half the diagonal of a position box [m]: how far a translation within it moves an end point."""
    return 0.5 * math.sqrt(2.0) * stride * cell_size


def position_slots(width: int, height: int, stride: int) -> tuple[int, int]:
    """Positions along x and y of a ``width`` x ``height`` grid at ``stride`` cells."""
    return (width + stride - 1) // stride, (height + stride - 1) // stride


def yaw_slots(prm: GlobalSearchParams, banded: bool) -> int:
    """Yaw boxes searched: the full circle, or the compass band (``banded``)."""
    if banded:
        return 2 * int(math.ceil(prm.yaw_half_width / prm.yaw_step - 1e-9)) + 1
    return int(math.ceil(2.0 * math.pi / prm.yaw_step - 1e-9))


@wp.func
def yaw_box(k: int, banded: int, center: float, prm: GlobalSearchParams) -> float:
    """Centre of yaw box ``k``: around the compass yaw (``banded``), else from -pi in steps."""
    if banded == 1:
        n = int(wp.ceil(prm.yaw_half_width / prm.yaw_step - 1.0e-6))
        return wrap_angle(center + float(k - n) * prm.yaw_step)
    return wrap_angle(-wp.pi + (float(k) + 0.5) * prm.yaw_step)


@wp.func
def yaw_box_count(banded: int, prm: GlobalSearchParams) -> int:
    """Device twin of :func:`yaw_slots`."""
    if banded == 1:
        return 2 * int(wp.ceil(prm.yaw_half_width / prm.yaw_step - 1.0e-6)) + 1
    return int(wp.ceil(2.0 * wp.pi / prm.yaw_step - 1.0e-6))


@wp.func
def compass_band(compass: wp.array(dtype=wp.float32), compass_offset: wp.array(dtype=wp.float32),
                 schedule: wp.array2d(dtype=wp.int32), entry: int, run: int, prm: GlobalSearchParams) -> wp.vec2:
    """(1, compass yaw) where the run has a compass reading and a band, else (0, 0): the uniform
    reset's rule (:func:`magslam_warp.kernels.hijack.compass_heading`), the yaw wrapped."""
    band = compass_heading(compass, compass_offset, schedule, entry, run, prm.yaw_half_width)
    return wp.vec2(band[0], wrap_angle(band[1]))


@wp.func
def mag_term(mag_on: int, b: float, mag_fill: wp.array3d(dtype=wp.float32), row: int, mg: GridGeometry,
             x: float, y: float, prm: GlobalSearchParams) -> float:
    """The filter's relocalising magnetic log-weight at robot position (x, y) (0 when not scored)."""
    if mag_on == 0 or b != b:
        return 0.0
    m = lookup_bilinear(mag_fill, row, (x - mg.origin_x) / mg.cell_size, (y - mg.origin_y) / mg.cell_size)
    return mag_log_weight(b, m, prm.mag_sigma, prm.mag_unknown_score, prm.mag_temperature)


@wp.kernel(enable_backward=False)
def distance_field_kernel(search: wp.array(dtype=wp.int32), map_slot: wp.array(dtype=wp.int32), maps_per_run: int,
                          occupancy: wp.array2d(dtype=wp.float32), bbox: wp.array2d(dtype=wp.int32),
                          grid: GridGeometry, threshold: float, radius: int, field: wp.array2d(dtype=wp.uint8)):
    run, c = wp.tid()
    if search[run] == 0:
        return
    row = run * maps_per_run + map_slot[run]
    cx = c % grid.width
    cy = c // grid.width
    best = int(FAR)
    if (cx >= bbox[row, 0] - radius and cx <= bbox[row, 2] + radius and cy >= bbox[row, 1] - radius
            and cy <= bbox[row, 3] + radius):
        r2 = radius * radius
        for dy in range(-radius, radius + 1):
            y = cy + dy
            if y >= 0 and y < grid.height and dy * dy < best:
                for dx in range(-radius, radius + 1):
                    x = cx + dx
                    d2 = dx * dx + dy * dy
                    if d2 <= r2 and d2 < best and x >= 0 and x < grid.width:
                        if occupancy[row, y * grid.width + x] > threshold:
                            best = d2
    field[run, c] = wp.uint8(best)


@wp.func
def field_distance(field: wp.array2d(dtype=wp.uint8), run: int, g: GridGeometry, x: float, y: float) -> float:
    """Distance [m] from the cell holding (x, y) [m] to the nearest occupied cell (1e30: none in reach)."""
    ix = int(wp.floor((x - g.origin_x) / g.cell_size))
    iy = int(wp.floor((y - g.origin_y) / g.cell_size))
    if ix < 0 or iy < 0 or ix >= g.width or iy >= g.height:
        return 1.0e30
    v = int(field[run, iy * g.width + ix])
    if v == FAR:
        return 1.0e30
    return wp.sqrt(float(v)) * g.cell_size


@wp.func
def bound_beam(d: float, slack: float, prm: GlobalSearchParams) -> float:
    """The per-beam term of the best pose a box could hold, from the end point's distance ``d`` [m]."""
    e = wp.max(0.0, d - slack)
    if prm.model == 0:
        if e <= prm.match_radius:
            return -e * e / prm.likelihood_sigma
        return -0.5 / prm.likelihood_sigma
    if e < prm.match_radius:
        return 1.0
    return 0.0


@wp.kernel(enable_backward=False)
def box_bounds_kernel(search: wp.array(dtype=wp.int32), laser_on: wp.array(dtype=wp.int32),
                      mag_on: wp.array(dtype=wp.int32), map_slot: wp.array(dtype=wp.int32), maps_per_run: int,
                      occupancy: wp.array2d(dtype=wp.float32), bbox: wp.array2d(dtype=wp.int32),
                      field: wp.array2d(dtype=wp.uint8), grid: GridGeometry,
                      mag_fill: wp.array3d(dtype=wp.float32), mag_grid: GridGeometry, prm: GlobalSearchParams,
                      ranges: wp.array2d(dtype=wp.float32), beam_angles: wp.array(dtype=wp.float32),
                      schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                      mag_planar: wp.array(dtype=wp.float32), compass: wp.array(dtype=wp.float32),
                      compass_offset: wp.array(dtype=wp.float32), columns: int,
                      bound: wp.array2d(dtype=wp.float32), bound_yaw: wp.array2d(dtype=wp.float32)):
    run, q = wp.tid()
    bound[run, q] = NO_BOX
    if search[run] == 0 or laser_on[run] == 0:
        return
    row = run * maps_per_run + map_slot[run]
    ix = (q % columns) * prm.stride + prm.stride // 2
    iy = (q // columns) * prm.stride + prm.stride // 2
    if ix >= grid.width or iy >= grid.height:
        return
    if ix < bbox[row, 0] or ix > bbox[row, 2] or iy < bbox[row, 1] or iy > bbox[row, 3]:
        return
    if not (occupancy[row, iy * grid.width + ix] < prm.free_threshold):
        return
    e = entry[0]
    step = schedule[run, e]
    x = grid.origin_x + (float(ix) + 0.5) * grid.cell_size
    y = grid.origin_y + (float(iy) + 0.5) * grid.cell_size
    band = compass_band(compass, compass_offset, schedule, e, run, prm)
    banded = int(band[0])
    base_slack = 0.5 * wp.sqrt(2.0) * (float(prm.stride) + 1.0) * grid.cell_size
    turn_slack = wp.sin(0.5 * prm.yaw_step)
    best = float(NO_BOX)
    best_yaw = float(0.0)
    for k in range(yaw_box_count(banded, prm)):
        yaw = yaw_box(k, banded, band[1], prm)
        lx = x + prm.laser_offset * wp.cos(yaw)
        ly = y + prm.laser_offset * wp.sin(yaw)
        total = float(0.0)
        for b in range(0, beam_angles.shape[0], prm.level1_stride):
            z = ranges[step, b]
            if z >= prm.range_min and z < prm.max_range and z < prm.range_max:
                a = yaw + beam_angles[b]
                d = field_distance(field, run, grid, lx + z * wp.cos(a), ly + z * wp.sin(a))
                total = total + bound_beam(d, base_slack + z * turn_slack, prm)
        score = total * prm.level1_weight / prm.laser_temperature
        if score > best:
            best = score
            best_yaw = yaw
    best = best + mag_term(mag_on[run], mag_planar[step], mag_fill, row, mag_grid, x, y, prm)
    bound[run, q] = best
    bound_yaw[run, q] = best_yaw


@wp.kernel(enable_backward=False)
def select_frontier_kernel(search: wp.array(dtype=wp.int32), bound: wp.array2d(dtype=wp.float32),
                           frontier_index: wp.array2d(dtype=wp.int32), frontier_bound: wp.array2d(dtype=wp.float32),
                           frontier_count: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if search[run] == 0:
        return
    size = frontier_index.shape[1]
    n = int(0)
    for q in range(bound.shape[1]):
        s = bound[run, q]
        take = int(0)
        if s > NO_BOX:
            if n < size:
                take = 1
            elif s > frontier_bound[run, n - 1]:
                take = 1
        if take == 1:
            j = n
            if n == size:
                j = n - 1
            while j > 0 and frontier_bound[run, j - 1] < s:
                frontier_bound[run, j] = frontier_bound[run, j - 1]
                frontier_index[run, j] = frontier_index[run, j - 1]
                j = j - 1
            frontier_bound[run, j] = s
            frontier_index[run, j] = q
            if n < size:
                n = n + 1
    frontier_count[run] = n


@wp.func
def exact_laser(occupancy: wp.array2d(dtype=wp.float32), row: int, cast: wp.array2d(dtype=wp.uint8),
                g: GridGeometry, mprm: ScanMatchParams, prm: GlobalSearchParams, ranges: wp.array2d(dtype=wp.float32),
                step: int, beam_angles: wp.array(dtype=wp.float32), laser: wp.vec3) -> float:
    """The filter's relocalising laser log-weight of the laser pose ``laser``."""
    if prm.model == 0:
        t = beam_terms(occupancy, row, g, mprm, ranges, step, beam_angles, laser, mprm.beam_skip, mprm.beam_skip + 1)
        return t[1] / prm.laser_temperature
    inv = 1.0 / g.cell_size
    gx = (laser[0] - g.origin_x) * inv
    gy = (laser[1] - g.origin_y) * inv
    cells = cast[row]           # the map's ray-cast bytes (the count model keeps them)
    count = float(0.0)
    for b in range(0, beam_angles.shape[0], prm.beam_stride):
        z = ranges[step, b]
        if z != z:
            continue
        if z >= prm.range_max or z > prm.cast_range:
            z = prm.cast_range
        a = laser[2] + beam_angles[b]
        expected = wp.min(cast_ray(cells, g.width, g.height, gx, gy, wp.cos(a), wp.sin(a), prm.cast_range * inv)
                          * g.cell_size, prm.cast_range)
        if wp.abs(expected - z) < prm.match_radius:
            count = count + 1.0
    return count / prm.laser_temperature


@wp.kernel(enable_backward=False)
def refine_frontier_kernel(search: wp.array(dtype=wp.int32), mag_on: wp.array(dtype=wp.int32),
                           map_slot: wp.array(dtype=wp.int32), maps_per_run: int,
                           occupancy: wp.array2d(dtype=wp.float32), cast: wp.array2d(dtype=wp.uint8),
                           grid: GridGeometry,
                           mag_fill: wp.array3d(dtype=wp.float32), mag_grid: GridGeometry, prm: GlobalSearchParams,
                           mprm: ScanMatchParams, ranges: wp.array2d(dtype=wp.float32),
                           beam_angles: wp.array(dtype=wp.float32), schedule: wp.array2d(dtype=wp.int32),
                           entry: wp.array(dtype=wp.int32), mag_planar: wp.array(dtype=wp.float32),
                           columns: int, frontier_index: wp.array2d(dtype=wp.int32),
                           frontier_count: wp.array(dtype=wp.int32), bound_yaw: wp.array2d(dtype=wp.float32),
                           frontier_pose: wp.array2d(dtype=wp.vec3), frontier_score: wp.array2d(dtype=wp.float32)):
    run, f = wp.tid()
    if search[run] == 0 or f >= frontier_count[run]:
        return
    row = run * maps_per_run + map_slot[run]
    step = schedule[run, entry[0]]
    q = frontier_index[run, f]
    ix = (q % columns) * prm.stride + prm.stride // 2
    iy = (q // columns) * prm.stride + prm.stride // 2
    cx = grid.origin_x + (float(ix) + 0.5) * grid.cell_size
    cy = grid.origin_y + (float(iy) + 0.5) * grid.cell_size
    cyaw = bound_yaw[run, q]
    shift = float(prm.stride) * grid.cell_size / float(SUB)
    turn = prm.yaw_step / float(SUB)
    b = mag_planar[step]
    best = float(NO_BOX)
    best_pose = wp.vec3(cx, cy, cyaw)
    for k in range(SUB * SUB * SUB):
        i = k % SUB - SUB // 2
        j = (k // SUB) % SUB - SUB // 2
        t = k // (SUB * SUB) - SUB // 2
        pose = wp.vec3(cx + float(i) * shift, cy + float(j) * shift, wrap_angle(cyaw + float(t) * turn))
        laser = wp.vec3(pose[0] + prm.laser_offset * wp.cos(pose[2]), pose[1] + prm.laser_offset * wp.sin(pose[2]),
                        pose[2])
        s = exact_laser(occupancy, row, cast, grid, mprm, prm, ranges, step, beam_angles, laser)
        s = s + mag_term(mag_on[run], b, mag_fill, row, mag_grid, pose[0], pose[1], prm)
        if s > best:
            best = s
            best_pose = pose
    frontier_pose[run, f] = best_pose
    frontier_score[run, f] = best


@wp.kernel(enable_backward=False)
def select_candidates_kernel(search: wp.array(dtype=wp.int32), frontier_count: wp.array(dtype=wp.int32),
                             frontier_pose: wp.array2d(dtype=wp.vec3), frontier_score: wp.array2d(dtype=wp.float32),
                             frontier_order: wp.array2d(dtype=wp.int32), box_size: float, yaw_step: float,
                             candidate_pose: wp.array2d(dtype=wp.vec3), candidate_score: wp.array2d(dtype=wp.float32),
                             candidate_count: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if search[run] == 0:
        return
    n = frontier_count[run]
    # the frontier by exact score, best first (insertion sort; ties keep the frontier's order)
    for f in range(n):
        s = frontier_score[run, f]
        j = f
        while j > 0 and frontier_score[run, frontier_order[run, j - 1]] < s:
            frontier_order[run, j] = frontier_order[run, j - 1]
            j = j - 1
        frontier_order[run, j] = f
    size = candidate_pose.shape[1]
    m = int(0)
    for r in range(n):
        if m < size:
            f = frontier_order[run, r]
            pose = frontier_pose[run, f]
            near = int(0)
            for c in range(m):
                other = candidate_pose[run, c]
                if (wp.abs(other[0] - pose[0]) < box_size and wp.abs(other[1] - pose[1]) < box_size
                        and wp.abs(wrap_angle(other[2] - pose[2])) < yaw_step):
                    near = 1
            if near == 0:
                candidate_pose[run, m] = pose
                candidate_score[run, m] = frontier_score[run, f]
                m = m + 1
    candidate_count[run] = m


@wp.kernel(enable_backward=False)
def seed_cloud_kernel(search: wp.array(dtype=wp.int32), candidate_pose: wp.array2d(dtype=wp.vec3),
                      candidate_count: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                      seeds: wp.array(dtype=wp.int32), entry: wp.array(dtype=wp.int32), uniform_fraction: float,
                      jitter_xy: float, jitter_yaw: float, particles: wp.array2d(dtype=wp.vec3)):
    run, p = wp.tid()
    if search[run] == 0:
        return
    count = candidate_count[run]
    n = n_active[run]
    seeded = n - int(wp.floor(uniform_fraction * float(n)))
    if count == 0 or p >= seeded:
        return
    c = candidate_pose[run, p % count]
    state = stream(seeds[run], entry[0], PURPOSE_GLOBAL_SEED, p)
    x = c[0] + jitter_xy * (2.0 * wp.randf(state) - 1.0)
    y = c[1] + jitter_xy * (2.0 * wp.randf(state) - 1.0)
    yaw = wrap_angle(c[2] + jitter_yaw * (2.0 * wp.randf(state) - 1.0))
    particles[run, p] = wp.vec3(x, y, wp.min(yaw, wp.pi - 1.0e-6))


@wp.kernel(enable_backward=False)
def candidate_maps_kernel(search: wp.array(dtype=wp.int32), laser_on: wp.array(dtype=wp.int32),
                          map_slot: wp.array(dtype=wp.int32), candidate_map: wp.array2d(dtype=wp.int32),
                          climbing: wp.array(dtype=wp.int32)):
    run, k = wp.tid()
    candidate_map[run, k] = map_slot[run]
    if k == 0:
        climbing[run] = search[run] * laser_on[run]


def launch_candidate_maps(search, laser_on, map_slot, candidate_map, climbing, *, device) -> None:
    """Every candidate of a run on the run's searched map slot, and ``climbing`` = search x laser_on."""
    wp.launch(candidate_maps_kernel, dim=candidate_map.shape, device=device,
              inputs=[search, laser_on, map_slot, candidate_map, climbing])


def launch_distance_field(search, map_slot, occupancy, bbox, field, *, grid: GridGeometry, threshold: float,
                          radius: int, maps_per_run: int, device) -> None:
    """Distance field of map ``map_slot[run]`` of every searching run.

    Args:
        search: 1 where the run searches, (runs,) int32.
        map_slot: The map slot each run searches, (runs,) int32.
        occupancy: Log-odds maps, (runs * maps_per_run, cells); bbox: their known boxes, (maps, 4).
        field: (runs, cells) uint8: squared distance [cells^2] to the nearest cell with log-odds above
            ``threshold`` within ``radius`` cells, :data:`FAR` beyond (and outside the known box
            grown by the radius).
    """
    wp.launch(distance_field_kernel, dim=field.shape, device=device,
              inputs=[search, map_slot, int(maps_per_run), occupancy, bbox, grid, float(threshold), int(radius), field])


def launch_box_bounds(search, laser_on, mag_on, map_slot, occupancy, bbox, field, mag_fill, ranges, beam_angles,
                      schedule, entry, mag_planar, compass, compass_offset, bound, bound_yaw, *, grid: GridGeometry,
                      mag_grid: GridGeometry, params: GlobalSearchParams, columns: int, maps_per_run: int,
                      device) -> None:
    """Level 1: the bound of each position's best yaw box, (runs, positions) (:data:`NO_BOX`: none).

    Positions are numbered ``q = row * columns + column`` (:func:`position_slots`). ``mag_fill``
    is (runs * maps_per_run, Hm, Wm); ``compass`` and ``compass_offset`` as the uniform reset's.
    """
    wp.launch(box_bounds_kernel, dim=bound.shape, device=device,
              inputs=[search, laser_on, mag_on, map_slot, int(maps_per_run), occupancy, bbox, field, grid, mag_fill,
                      mag_grid, params, ranges, beam_angles, schedule, entry, mag_planar, compass, compass_offset,
                      int(columns), bound, bound_yaw])


def launch_select_frontier(search, bound, frontier_index, frontier_bound, frontier_count, *, device) -> None:
    """Per run the ``frontier_index.shape[1]`` positions of largest bound, best first (ties: lower index)."""
    wp.launch(select_frontier_kernel, dim=search.shape[0], device=device,
              inputs=[search, bound, frontier_index, frontier_bound, frontier_count])


def launch_refine_frontier(search, mag_on, map_slot, occupancy, cast, mag_fill, ranges, beam_angles, schedule, entry,
                           mag_planar, frontier_index, frontier_count, bound_yaw, frontier_pose, frontier_score, *,
                           grid: GridGeometry, mag_grid: GridGeometry, params: GlobalSearchParams,
                           match_params: ScanMatchParams, columns: int, maps_per_run: int, device) -> None:
    """Level 2: each frontier box's best sub-pose and its exact relocalising log-weight.

    ``cast`` is the ray cast's byte grids, a map a row (the count model; any (1, 1) array for the likelihood field).
    """
    wp.launch(refine_frontier_kernel, dim=frontier_index.shape, device=device,
              inputs=[search, mag_on, map_slot, int(maps_per_run), occupancy, cast, grid, mag_fill, mag_grid, params,
                      match_params, ranges, beam_angles, schedule, entry, mag_planar, int(columns), frontier_index,
                      frontier_count, bound_yaw, frontier_pose, frontier_score])


def launch_select_candidates(search, frontier_count, frontier_pose, frontier_score, frontier_order, candidate_pose,
                             candidate_score, candidate_count, *, box_size: float, yaw_step: float, device) -> None:
    """The candidates: the frontier by exact score, skipping poses within one box of a better one."""
    wp.launch(select_candidates_kernel, dim=search.shape[0], device=device,
              inputs=[search, frontier_count, frontier_pose, frontier_score, frontier_order, float(box_size),
                      float(yaw_step), candidate_pose, candidate_score, candidate_count])


def launch_seed_cloud(search, candidate_pose, candidate_count, n_active, seeds, entry, particles, *,
                      uniform_fraction: float, jitter_xy: float, jitter_yaw: float, device) -> None:
    """Move the first ``n - floor(uniform_fraction n)`` particles of each searching run onto its candidates.

    Particle p goes to candidate ``p mod count``, uniform within +-``jitter_xy`` [m] and
    +-``jitter_yaw`` [rad] of it; the others keep their poses (the uniform reset's). A run with no
    candidate keeps every particle.
    """
    wp.launch(seed_cloud_kernel, dim=particles.shape, device=device,
              inputs=[search, candidate_pose, candidate_count, n_active, seeds, entry, float(uniform_fraction),
                      float(jitter_xy), float(jitter_yaw), particles])
