"""Loop closure on return: a correlative search where a scan stopped fitting its map, batched over runs.

GMapping's climb (:mod:`magslam_warp.kernels.scanmatch`) is local: steps of 0.05 m and 0.05 rad
from the motion model's sample. When a robot comes back, after a long loop, to ground it mapped
long ago, its pose has drifted against that old part of its map by more than the climb can bridge;
the climb then fits the scan to the walls it wrote a few scans before (they carry the same drift)
and the old walls are written a second time beside themselves (freiburg-079: the main corridor
twice, 23 deg apart; BENCHMARKS.md, issue 11). A grid filter closes such a loop only where some
particle already sits on the old map's pose; with 30 particles drawn from the odometry model,
after hundreds of scans, none does. Graph SLAM systems close it with a correlative search against
the old map: Karto's loop-closure scan match over a coarse-to-fine window around the chain of
nearby old scans, Cartographer's branch-and-bound scan-to-submap match accepted above a
``min_score``. This module does the grid filter's equivalent, with the odometry gap search's
window (:mod:`magslam_warp.kernels.gapsearch`, reused: centre, grid, scores):

* **When** (the trigger): right after the climb, where the run's scan fits its map poorly: its
  *misfit*, ``1 - max_p score_p / n``, with ``score_p`` particle p's GMapping score at its climbed
  pose (a sum over the ``n`` scored beams of ``exp(-d^2 / score_sigma)``: 1 for an end point on a
  wall cell, 0 far from any), exceeds ``trigger``. A scan whose end points mostly fall on walls of
  the map fits; one that sees walls the map holds somewhere else (or new ground) does not. Not while
  relocalising, not at an odometry gap's own search.
* **Where**: every pose of the grid ``x, y in [-shift, shift]``, ``yaw in [-turn, turn]`` around
  the run's best-scoring particle, against that particle's map *as it stood before the last scans*:
  the walls that became walls within the last ``settle`` processed scans of the run are taken out
  (:func:`settled_value`, into a scratch map per run), and the rest is scored with the climb's
  score (the gap search's kernel, with a constant window). After a right closure the map still
  holds the copy of the walls written from the drifted poses before it, beside the old walls; a
  pose turned off the true one can fit both (freiburg-079 seed 1, scan 1391: 26 deg, 1.29x the
  climbed score). Loop closers match against the old part of the map only for this reason: Karto
  (``FindPossibleLoopClosure``) leaves out the scans linked to the current one through the recent
  chain and matches the chain of old scans, Cartographer matches a node against finished submaps
  only, never the active ones. Each map cell keeps the run's scan clock (modulo 2^16) at which its
  log-odds last crossed the occupied threshold upwards (:mod:`magslam_warp.kernels.mapping`): an old
  wall seen again keeps its age, a wall written into free or unknown space is young.
* **Whether** (the acceptance test): the window's best pose is taken only when it lies outside the
  centre's grid neighbours (one step in x, y or yaw), and both the old part of the map and the whole
  map prefer it clearly: its score against the old walls is at least ``margin`` times the centre's
  score against them, its score against the whole map at least ``margin`` times the climbed score,
  and the scan fits there (whole-map misfit at most ``trigger``). The climbed pose is a local
  optimum and a grid pose scores below the peak it lies next to, so a grid pose that beats the
  climbed peak clearly lies in a better basin; in a corridor (the scan fits equally well anywhere
  along it) or between two look-alike rooms the two score alike and nothing moves. It is
  Cartographer's ``min_score`` in relative form: the absolute score of a scan depends on how much of
  it sees walls at all, the ratio does not. With ``settle`` 0 (no ages kept) both maps are the same
  and the test is the one score ratio.
* **What**: every particle of the run moves by the rigid correction (centre -> best pose), as at an
  odometry gap. Its weight at this scan is the climb's (the move is rigid, the same for every
  particle of the run); the map is written from the moved poses, and the next scan's climb refines
  each particle on its own map as always. With ``forget`` the young walls (those the search left
  out) are taken out of every map of the run (:func:`loop_forget_kernel`): they were written from
  the poses the closure corrects, and left in, the next scans' climb fits them again and drags the
  pose back (freiburg-079 seed 1: 1.5 m off one scan after a right closure). A pose graph moves the
  recent scans with the correction; a grid map cannot tell how much of it each young wall carries
  (moving them all by the whole correction turned 20 m of walls by a heading error a few scans old,
  BENCHMARKS.md), so they are dropped and mapped again from the corrected poses.
* **The clock**: each run counts its processed laser scans (``clock``, advanced here before the
  search, so the walls of the scan before carry age 1). Every :data:`AGE_REFRESH_SCANS` entries
  the engine brings the old walls' stamps forward (:func:`launch_age_refresh`), so that a wall
  older than 2^16 scans is not read as young again.

Nothing is validated here: the engine checks its inputs once.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.gapsearch import (GapSearchParams, largest_index, launch_window_search, move_cloud,
                                            scan_score, scored_beam_count, window_best)
from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.scanmatch import ScanMatchParams


@wp.kernel(enable_backward=False)
def loop_center_kernel(matching: wp.array(dtype=wp.int32), reloc_left: wp.array(dtype=wp.int32),
                       gap: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                       score: wp.array2d(dtype=wp.float32), particles: wp.array2d(dtype=wp.vec3),
                       map_index: wp.array2d(dtype=wp.int32), maps_per_run: int,
                       schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                       ranges: wp.array2d(dtype=wp.float32), prm: ScanMatchParams, trigger: float,
                       search: wp.array(dtype=wp.int32), center: wp.array(dtype=wp.vec3),
                       center_row: wp.array(dtype=wp.int32), near: wp.array(dtype=wp.vec2),
                       misfit: wp.array(dtype=wp.float32), clock: wp.array(dtype=wp.int32)):
    run = wp.tid()
    search[run] = 0
    if matching[run] == 0:
        return
    clock[run] = clock[run] + 1
    if reloc_left[run] > 0 or n_active[run] == 0:
        return
    step = schedule[run, entry[0]]
    used = scored_beam_count(ranges, step, prm)
    best = largest_index(score, run, n_active[run])
    m = float(0.0)
    if used > 0:
        m = wp.max(0.0, 1.0 - score[run, best] / float(used))
    misfit[run] = m
    if gap[run] != 0 or m <= trigger:
        return
    search[run] = 1
    center[run] = particles[run, best]
    center_row[run] = run * maps_per_run + map_index[run, best]
    near[run] = wp.vec2(score[run, best], float(used))


@wp.func
def young_wall(occupancy: wp.array2d(dtype=wp.float32), since: wp.array2d(dtype=wp.uint16), row: int, c: int,
               now: int, settle: int, threshold: float) -> bool:
    """Whether cell ``c`` of map ``row`` is a wall (log-odds above ``threshold``) that became one within
    the last ``settle`` scans of clock ``now``. A ``since`` narrower than ``occupancy`` keeps no ages:
    no wall is young."""
    if occupancy[row, c] > threshold and since.shape[1] == occupancy.shape[1]:
        return ((now - int(since[row, c])) & 65535) <= settle
    return False


@wp.func
def settled_value(occupancy: wp.array2d(dtype=wp.float32), since: wp.array2d(dtype=wp.uint16), row: int, c: int,
                  now: int, settle: int, threshold: float) -> float:
    """Cell ``c`` of map ``row`` as the age test sees it: a :func:`young_wall` reads as ``threshold``
    (not a wall); anything else as it is."""
    if young_wall(occupancy, since, row, c, now, settle, threshold):
        return threshold
    return occupancy[row, c]


@wp.kernel(enable_backward=False)
def loop_settle_kernel(search: wp.array(dtype=wp.int32), center_row: wp.array(dtype=wp.int32),
                       occupancy: wp.array2d(dtype=wp.float32), since: wp.array2d(dtype=wp.uint16),
                       clock: wp.array(dtype=wp.int32), settle: int, threshold: float, width: int,
                       settled: wp.array2d(dtype=wp.float32)):
    run, y = wp.tid()
    if search[run] == 0:
        return
    row = center_row[run]
    now = clock[run]
    for x in range(width):
        c = y * width + x
        settled[run, c] = settled_value(occupancy, since, row, c, now, settle, threshold)


@wp.kernel(enable_backward=False)
def loop_apply_kernel(search: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                      center: wp.array(dtype=wp.vec3), center_row: wp.array(dtype=wp.int32),
                      near: wp.array(dtype=wp.vec2), score: wp.array3d(dtype=wp.float32),
                      pose: wp.array3d(dtype=wp.vec3), occupancy: wp.array2d(dtype=wp.float32),
                      settled: wp.array2d(dtype=wp.float32), schedule: wp.array2d(dtype=wp.int32),
                      entry: wp.array(dtype=wp.int32), ranges: wp.array2d(dtype=wp.float32),
                      beam_angles: wp.array(dtype=wp.float32), grid: GridGeometry, prm: ScanMatchParams,
                      gprm: GapSearchParams, trigger: float, margin: float, particles: wp.array2d(dtype=wp.vec3),
                      found: wp.array(dtype=wp.vec3), closures: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if search[run] == 0:
        return
    c = center[run]
    window = window_best(score, pose, run, c)
    target = wp.vec3(window[0], window[1], window[2])
    best_old = window[3]
    found[run] = wp.vec3(target[0], target[1], wrap_angle(target[2]))
    far = (wp.abs(target[0] - c[0]) > 1.5 * gprm.linear_step or wp.abs(target[1] - c[1]) > 1.5 * gprm.linear_step
           or wp.abs(target[2] - c[2]) > 1.5 * gprm.angular_step)
    if not far:
        return
    climbed = near[run]
    step = schedule[run, entry[0]]
    old_here = scan_score(settled, run, grid, prm, ranges, step, beam_angles, c)
    best_all = scan_score(occupancy, center_row[run], grid, prm, ranges, step, beam_angles, target)
    if not (best_old > 0.0 and best_old >= margin * old_here and best_all >= margin * climbed[0]
            and best_all >= (1.0 - trigger) * climbed[1]):
        return
    closures[run] = closures[run] + 1
    search[run] = 2
    move_cloud(particles, run, n_active[run], c, target)


@wp.kernel(enable_backward=False)
def loop_forget_kernel(search: wp.array(dtype=wp.int32), maps_per_run: int, occupancy: wp.array2d(dtype=wp.float32),
                       since: wp.array2d(dtype=wp.uint16), cast: wp.array2d(dtype=wp.uint8),
                       bbox: wp.array2d(dtype=wp.int32), clock: wp.array(dtype=wp.int32), settle: int,
                       threshold: float, width: int):
    run, m = wp.tid()
    if search[run] != 2 or since.shape[1] != occupancy.shape[1]:
        return
    row = run * maps_per_run + m
    now = clock[run]
    blank = wp.min(0.0, threshold)
    with_cast = cast.shape[1] == occupancy.shape[1]
    for y in range(bbox[row, 1], bbox[row, 3] + 1):
        for x in range(bbox[row, 0], bbox[row, 2] + 1):
            i = y * width + x
            if young_wall(occupancy, since, row, i, now, settle, threshold):
                occupancy[row, i] = blank
                if with_cast:
                    cast[row, i] = wp.uint8(0)


def launch_loop_search(matching, reloc_left, gap, n_active, score, particles, map_index, occupancy, window,
                       schedule, entry, ranges, beam_angles, search, center, center_row, near, misfit, grid_score,
                       grid_pose, found, closures, clock, since, settled, settled_rows, cast, bbox, *,
                       grid: GridGeometry, params: ScanMatchParams, search_params: GapSearchParams, trigger: float,
                       margin: float, settle: int, forget: bool, maps_per_run: int, device) -> None:
    """After the climb: search the window of each run whose scan fits poorly; move its cloud where the test passes.

    Args:
        matching: 1 where the run matched a scan at this entry, (run_count,) int32.
        reloc_left: Relocalisation entries left per run (a relocalising run never searches).
        gap: 1 where the run searched an odometry gap at this entry (that search was its window).
        n_active: Active particle count per run, (run_count,).
        score: The climb's GMapping score per particle, (run_count, particle_count).
        particles: The climbed poses (x [m], y [m], yaw [rad]), (run_count, particle_count), moved in place.
        map_index: Map slot of each particle within its run, (run_count, particle_count).
        occupancy: Log-odds maps, (run_count * maps_per_run, height * width).
        window: (shift [m], turn [rad]) per recording step, (steps,) vec2 (the gap search reads its
            window per step; here every step holds the same).
        schedule, entry, ranges, beam_angles: The current scan of each run.
        search: (run_count,) int32, written: 1 where the run searches at this entry.
        center, center_row, near: (run_count,), written where it searches: the best-scoring
            particle's pose, its map row and its score.
        misfit: (run_count,) float32, written for every matching run: 1 - best score / scored beams.
        grid_score, grid_pose: Scratch, (run_count, yaw_slots, row_slots): each thread's best candidate.
        found: The window's best pose per searching run, (run_count,) vec3 (taken or not).
        closures: Per run, the count of moves taken so far, (run_count,) int32.
        clock: Per run, its processed laser scans so far, (run_count,) int32, advanced here (the
            map update stamps new walls with it, :func:`magslam_warp.kernels.mapping.launch_scan_update`).
        since: Per map cell the clock (modulo 2^16) at which it last became a wall, (maps, cells)
            uint16; (1, 1): no ages kept (every wall counts).
        settled: Scratch, (run_count, cells) float32: the centre's map with its walls younger than
            ``settle`` scans taken out, which the window is scored against.
        settled_rows: ``arange(run_count)`` int32 (run r's row of ``settled``).
        cast, bbox: The maps' ray-cast bytes ((maps, cells), or (1, 1) where nothing ray-casts) and
            known boxes (maps, 4): the cells the forget visits, and a centre map never written (a
            run's first scan) is not scanned (:func:`magslam_warp.kernels.gapsearch.launch_window_search`).
        grid, params: The maps' geometry and the matcher's parameters.
        search_params: The grid (:func:`magslam_warp.kernels.gapsearch.gap_search_params`).
        trigger: Misfit above which a run searches.
        margin: The window's best pose must score ``margin`` times the climb's best.
        settle: A wall counts in the window's score only once it is older than this many of the
            run's processed scans (0: every wall).
        forget: Where a run's cloud moves, take the walls younger than ``settle`` scans out of each
            of its maps (log-odds to min(0, threshold): unknown, not a wall).
        maps_per_run: Maps each run owns.
        device: Warp device.
    """
    runs = matching.shape[0]
    wp.launch(loop_center_kernel, dim=runs, device=device,
              inputs=[matching, reloc_left, gap, n_active, score, particles, map_index, int(maps_per_run), schedule,
                      entry, ranges, params, float(trigger), search, center, center_row, near, misfit, clock])
    wp.launch(loop_settle_kernel, dim=(runs, grid.height), device=device,
              inputs=[search, center_row, occupancy, since, clock, int(settle), float(params.occupied_threshold),
                      int(grid.width), settled])
    launch_window_search(search, center, settled_rows, window, schedule, entry, settled, ranges, beam_angles,
                         grid_score, grid_pose, grid=grid, params=params, search_params=search_params,
                         known_box=bbox, box_row=center_row, device=device)
    wp.launch(loop_apply_kernel, dim=runs, device=device,
              inputs=[search, n_active, center, center_row, near, grid_score, grid_pose, occupancy, settled,
                      schedule, entry, ranges, beam_angles, grid, params, search_params, float(trigger),
                      float(margin), particles, found, closures])
    if forget:
        wp.launch(loop_forget_kernel, dim=(runs, int(maps_per_run)), device=device,
                  inputs=[search, int(maps_per_run), occupancy, since, cast, bbox, clock, int(settle),
                          float(params.occupied_threshold), int(grid.width)])


AGE_REFRESH_SCANS = 16384
"""Entries between two :func:`launch_age_refresh` passes. A stamp holds the clock modulo 2^16, so
a wall older than 65536 scans would read as young again (for ``settle`` + 1 scans every 65536,
and a closure then would forget it); each pass sets every old wall's stamp to ``settle`` + 1
scans ago, so the age read stays the true age up to ``settle`` + 1 + this many scans, under
2^16 for every allowed ``loop_settle`` (at most 30000). A run's clock advances at most once an
entry."""


@wp.kernel(enable_backward=False)
def age_refresh_kernel(occupancy: wp.array2d(dtype=wp.float32), since: wp.array2d(dtype=wp.uint16),
                       bbox: wp.array2d(dtype=wp.int32), clock: wp.array(dtype=wp.int32), maps_per_run: int,
                       settle: int, threshold: float, width: int):
    row, y = wp.tid()
    if y < bbox[row, 1] or y > bbox[row, 3]:
        return
    now = clock[row // maps_per_run]
    aged = wp.uint16((now - settle - 1) & 65535)
    for x in range(bbox[row, 0], bbox[row, 2] + 1):
        c = y * width + x
        if occupancy[row, c] > threshold and not young_wall(occupancy, since, row, c, now, settle, threshold):
            since[row, c] = aged


def launch_age_refresh(occupancy, since, bbox, clock, *, settle: int, threshold: float, maps_per_run: int,
                       width: int, height: int, device) -> None:
    """Keep the wall ages exact past 2^16 scans: every wall older than ``settle`` scans of its run's
    clock takes the stamp of one ``settle`` + 1 scans old (still old; :func:`young_wall` judges
    every cell as before). Called at least every :data:`AGE_REFRESH_SCANS` entries.

    Args:
        occupancy: Log-odds maps, (maps, cells).
        since: Wall stamps, (maps, cells) uint16, updated in place; (1, 1): no ages kept (nothing done).
        bbox: Known-cell boxes (maps, 4): every wall lies inside its map's box.
        clock: Per run its processed laser scans, (runs,) int32.
        settle, threshold: The age test's (``FilterConfig.loop_settle``, the occupied threshold).
        maps_per_run: Maps each run owns (map row ``i`` is run ``i // maps_per_run``'s).
        width, height: The grid's size in cells.
        device: Warp device.
    """
    if since.shape[1] != occupancy.shape[1]:
        return
    wp.launch(age_refresh_kernel, dim=(occupancy.shape[0], int(height)), device=device,
              inputs=[occupancy, since, bbox, clock, int(maps_per_run), int(settle), float(threshold), int(width)])
