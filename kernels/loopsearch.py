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
  the run's best-scoring particle, against that particle's map, scored with the climb's score (the
  gap search's kernel, with a constant window).
* **Whether** (the acceptance test): the window's best pose is taken only when it lies outside the
  centre's grid neighbours (one step in x, y or yaw), its score is at least ``margin`` times the
  climbed score, and the scan fits there (misfit at most ``trigger``). The climbed pose is a local
  optimum and a grid pose scores below the peak it lies next to, so a grid pose that beats the
  climbed peak clearly lies in a better basin; in a corridor (the scan fits equally well anywhere
  along it) or between two look-alike rooms the two score alike and nothing moves. It is
  Cartographer's ``min_score`` in relative form: the absolute score of a scan depends on how much of
  it sees walls at all, the ratio does not.
* **What**: every particle of the run moves by the rigid correction (centre -> best pose), as at an
  odometry gap. Its weight at this scan is the climb's (the move is rigid, the same for every
  particle of the run); the map is written from the moved poses, and the next scan's climb refines
  each particle on its own map as always.

Nothing is validated here: the engine checks its inputs once.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.gapsearch import GapSearchParams, launch_window_search, move_cloud, window_best
from magslam_warp.kernels.grid import GridGeometry
from magslam_warp.kernels.motion import wrap_angle
from magslam_warp.kernels.scanmatch import ScanMatchParams, beam_used


@wp.kernel(enable_backward=False)
def loop_center_kernel(matching: wp.array(dtype=wp.int32), reloc_left: wp.array(dtype=wp.int32),
                       gap: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                       score: wp.array2d(dtype=wp.float32), particles: wp.array2d(dtype=wp.vec3),
                       map_index: wp.array2d(dtype=wp.int32), maps_per_run: int,
                       schedule: wp.array2d(dtype=wp.int32), entry: wp.array(dtype=wp.int32),
                       ranges: wp.array2d(dtype=wp.float32), prm: ScanMatchParams, trigger: float,
                       search: wp.array(dtype=wp.int32), center: wp.array(dtype=wp.vec3),
                       center_row: wp.array(dtype=wp.int32), near: wp.array(dtype=wp.vec2),
                       misfit: wp.array(dtype=wp.float32)):
    run = wp.tid()
    search[run] = 0
    if matching[run] == 0 or reloc_left[run] > 0 or n_active[run] == 0:
        return
    step = schedule[run, entry[0]]
    used = int(0)
    for b in range(prm.beam_skip, ranges.shape[1], prm.beam_skip + 1):
        if beam_used(ranges[step, b], prm):
            used += 1
    best = int(0)
    for p in range(1, n_active[run]):
        if score[run, p] > score[run, best]:
            best = p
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


@wp.kernel(enable_backward=False)
def loop_apply_kernel(search: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                      center: wp.array(dtype=wp.vec3), near: wp.array(dtype=wp.vec2),
                      score: wp.array3d(dtype=wp.float32), pose: wp.array3d(dtype=wp.vec3),
                      gprm: GapSearchParams, trigger: float, margin: float, particles: wp.array2d(dtype=wp.vec3),
                      found: wp.array(dtype=wp.vec3), closures: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if search[run] == 0:
        return
    c = center[run]
    window = window_best(score, pose, run, c)
    target = wp.vec3(window[0], window[1], window[2])
    best = window[3]
    found[run] = wp.vec3(target[0], target[1], wrap_angle(target[2]))
    far = (wp.abs(target[0] - c[0]) > 1.5 * gprm.linear_step or wp.abs(target[1] - c[1]) > 1.5 * gprm.linear_step
           or wp.abs(target[2] - c[2]) > 1.5 * gprm.angular_step)
    climbed = near[run]
    if not (far and best >= margin * climbed[0] and best >= (1.0 - trigger) * climbed[1]):
        return
    closures[run] = closures[run] + 1
    move_cloud(particles, run, n_active[run], c, target)


def launch_loop_search(matching, reloc_left, gap, n_active, score, particles, map_index, occupancy, window,
                       schedule, entry, ranges, beam_angles, search, center, center_row, near, misfit, grid_score,
                       grid_pose, found, closures, *, grid: GridGeometry, params: ScanMatchParams,
                       search_params: GapSearchParams, trigger: float, margin: float, maps_per_run: int,
                       device, known_box=None) -> None:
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
        grid, params: The maps' geometry and the matcher's parameters.
        search_params: The grid (:func:`magslam_warp.kernels.gapsearch.gap_search_params`).
        trigger: Misfit above which a run searches.
        margin: The window's best pose must score ``margin`` times the climb's best.
        maps_per_run: Maps each run owns.
        device: Warp device.
        known_box: The maps' known-cell boxes, (maps, 4) int32, or None: with them a map never
            written (a run's first scan) is not scanned
            (:func:`magslam_warp.kernels.gapsearch.launch_window_search`).
    """
    runs = matching.shape[0]
    wp.launch(loop_center_kernel, dim=runs, device=device,
              inputs=[matching, reloc_left, gap, n_active, score, particles, map_index, int(maps_per_run), schedule,
                      entry, ranges, params, float(trigger), search, center, center_row, near, misfit])
    launch_window_search(search, center, center_row, window, schedule, entry, occupancy, ranges, beam_angles,
                         grid_score, grid_pose, grid=grid, params=params, search_params=search_params,
                         known_box=known_box, device=device)
    wp.launch(loop_apply_kernel, dim=runs, device=device,
              inputs=[search, n_active, center, near, grid_score, grid_pose, search_params, float(trigger),
                      float(margin), particles,
                      found, closures])
