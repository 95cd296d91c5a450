"""Per-particle maps (a Rao-Blackwellized filter): which map each particle owns, and map copies.

With ``maps_per_run`` = M maps per run, particle ``p`` of run ``r`` uses map row
``r * M + map_index[r, p]`` of every map array (occupancy, ray-cast bytes, marks, magnetic sums,
counts and fill, known-cell box). While a run maps, its M particles own one map each. After a
resampling, particle ``j`` descends from old particle ``parents[j]`` and must carry that
ancestor's map. :func:`launch_assign_maps` gives each ancestor's map to the *first* of its
descendants in place (no copy), and every further descendant a free slot (the map of an
ancestor nobody selected, which is thereby gone) into which :func:`launch_copy_maps` copies the
ancestor's map: a map is copied only where resampling duplicates a particle, and no second
buffer is needed, because copy sources (selected maps) and destinations (unselected ones) are
disjoint. A run with more particles than maps (relocalising after a hijack, where every
particle shares the best particle's map and no map is written) only passes the shared index on;
when it shrinks back to M particles the assignment above gives each its own copy.

The best particle (largest weight, :func:`launch_select_best`) is followed through resampling
(:func:`launch_track_best`): the hijack reset spreads its particles over that particle's map.
The history kernels keep, per entry, the first M particles' poses and their parents, from which
the host rebuilds the best particle's whole trajectory (its ancestry), the trajectory its map
was built along.
"""

from __future__ import annotations

import warp as wp

from magslam_warp.kernels.tiles import slot_dim
from magslam_warp.kernels.weights import best_weight

COPY_LANES = 256
"""Threads per map copy on a GPU, each copying every COPY_LANES-th cell (coalesced); on the CPU one
thread copies a map, row after row of the box (no index division per cell, and no idle threads:
the copy kernels are launched at every entry, mostly with nothing to copy)."""


def no_since(device) -> wp.array:
    """A (1, 1) wall-age placeholder: the copies leave ages alone (no loop search keeps them)."""
    return wp.zeros((1, 1), dtype=wp.uint16, device=device)


def map_rows(maps: wp.array) -> wp.array:
    """A (maps, Hm, Wm) array as its (maps, Hm * Wm) view: a map a row."""
    return maps.reshape((maps.shape[0], maps.shape[1] * maps.shape[2]))


def copy_lanes(device) -> int:
    """Threads per map copy on ``device`` (:data:`COPY_LANES` on a GPU, 1 on the CPU)."""
    return COPY_LANES if wp.get_device(device).is_cuda else 1


@wp.kernel(enable_backward=False)
def select_best_kernel(logw: wp.array2d(dtype=wp.float32), n_active: wp.array(dtype=wp.int32),
                       active: wp.array(dtype=wp.int32), best: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if active[run] == 0:
        return
    best[run] = best_weight(logw, run, n_active[run])


@wp.kernel(enable_backward=False)
def track_best_kernel(resampling: wp.array(dtype=wp.int32), parents: wp.array2d(dtype=wp.int32),
                      n_out: wp.array(dtype=wp.int32), best: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if resampling[run] == 0:
        return
    b = best[run]
    found = int(-1)
    for j in range(n_out[run]):
        if found < 0 and parents[run, j] == b:
            found = j
    if found < 0:
        found = 0
    best[run] = found


@wp.kernel(enable_backward=False)
def assign_maps_kernel(resampling: wp.array(dtype=wp.int32), parents: wp.array2d(dtype=wp.int32),
                       n_out: wp.array(dtype=wp.int32), maps_per_run: int,
                       map_index: wp.array2d(dtype=wp.int32), next_index: wp.array2d(dtype=wp.int32),
                       slot_used: wp.array2d(dtype=wp.int32), copy_src: wp.array2d(dtype=wp.int32)):
    run = wp.tid()
    if resampling[run] == 0:
        return
    n = n_out[run]
    for j in range(n):
        next_index[run, j] = map_index[run, parents[run, j]]
    if n <= maps_per_run:
        for s in range(maps_per_run):
            slot_used[run, s] = 0
        for j in range(n):
            s = next_index[run, j]
            if slot_used[run, s] == 0:
                slot_used[run, s] = 1
            else:
                next_index[run, j] = -1 - s
        free = int(0)
        for j in range(n):
            v = next_index[run, j]
            if v < 0:
                while slot_used[run, free] != 0:
                    free = free + 1
                slot_used[run, free] = 1
                copy_src[run, free] = -1 - v
                next_index[run, j] = free
    for j in range(n):
        map_index[run, j] = next_index[run, j]


@wp.func
def copy_map_row(fr: int, to: int, lane: int, width: int, height: int, mag_width: int, mag_height: int,
                 mag_ratio: float, mag_reach: int, lanes: int, occupancy: wp.array2d(dtype=wp.float32),
                 cast: wp.array2d(dtype=wp.uint8), bbox: wp.array2d(dtype=wp.int32),
                 mag_sum: wp.array2d(dtype=wp.float32), mag_count: wp.array2d(dtype=wp.int32),
                 mag_fill: wp.array2d(dtype=wp.float32), since: wp.array2d(dtype=wp.uint16)):
    """Copy lane ``lane``'s share of map row ``fr`` into row ``to`` (every array a map a row),
    inside the union of both rows' known boxes (outside it both maps are blank); the boxes
    themselves are not copied. A ``cast`` of another shape than ``occupancy`` (a placeholder:
    nothing ray-casts) is left alone, and so is such a ``since`` (the loop search keeps no wall ages)."""
    x0 = wp.min(bbox[fr, 0], bbox[to, 0])
    y0 = wp.min(bbox[fr, 1], bbox[to, 1])
    x1 = wp.max(bbox[fr, 2], bbox[to, 2])
    y1 = wp.max(bbox[fr, 3], bbox[to, 3])
    if x0 > x1 or y0 > y1:
        return
    bw = x1 - x0 + 1
    with_cast = cast.shape[0] == occupancy.shape[0] and cast.shape[1] == occupancy.shape[1]
    with_since = since.shape[0] == occupancy.shape[0] and since.shape[1] == occupancy.shape[1]
    if lanes == 1:
        # CPU: one lane copies the box row after row, each a run of neighbouring cells
        for y in range(y0, y1 + 1):
            a = y * width + x0
            for x in range(bw):
                occupancy[to, a + x] = occupancy[fr, a + x]
            if with_cast:
                for x in range(bw):
                    cast[to, a + x] = cast[fr, a + x]
            if with_since:
                for x in range(bw):
                    since[to, a + x] = since[fr, a + x]
    else:
        # GPU: lane l takes every lanes-th cell of the box (neighbouring threads, neighbouring addresses)
        for i in range(lane, bw * (y1 - y0 + 1), lanes):
            c = (y0 + i // bw) * width + x0 + i % bw
            occupancy[to, c] = occupancy[fr, c]
            if with_cast:
                cast[to, c] = cast[fr, c]
            if with_since:
                since[to, c] = since[fr, c]
    # the magnetic map lies inside the same box (its samples are taken at poses inside the
    # scanned area), widened by the fill radius
    mx0 = wp.max(0, int(float(x0) * mag_ratio) - mag_reach)
    my0 = wp.max(0, int(float(y0) * mag_ratio) - mag_reach)
    mx1 = wp.min(mag_width - 1, int(float(x1 + 1) * mag_ratio) + mag_reach)
    my1 = wp.min(mag_height - 1, int(float(y1 + 1) * mag_ratio) + mag_reach)
    if mx0 > mx1 or my0 > my1:
        return
    mw = mx1 - mx0 + 1
    if lanes == 1:
        for y in range(my0, my1 + 1):
            a = y * mag_width + mx0
            for x in range(mw):
                mag_sum[to, a + x] = mag_sum[fr, a + x]
                mag_count[to, a + x] = mag_count[fr, a + x]
                mag_fill[to, a + x] = mag_fill[fr, a + x]
    else:
        for i in range(lane, mw * (my1 - my0 + 1), lanes):
            c = (my0 + i // mw) * mag_width + mx0 + i % mw
            mag_sum[to, c] = mag_sum[fr, c]
            mag_count[to, c] = mag_count[fr, c]
            mag_fill[to, c] = mag_fill[fr, c]


@wp.kernel(enable_backward=False)
def copy_maps_kernel(copy_src: wp.array2d(dtype=wp.int32), maps_per_run: int, width: int, height: int,
                     mag_width: int, mag_height: int, mag_ratio: float, mag_reach: int, lanes: int,
                     occupancy: wp.array2d(dtype=wp.float32), cast: wp.array2d(dtype=wp.uint8),
                     bbox: wp.array2d(dtype=wp.int32), mag_sum: wp.array2d(dtype=wp.float32),
                     mag_count: wp.array2d(dtype=wp.int32), mag_fill: wp.array2d(dtype=wp.float32),
                     since: wp.array2d(dtype=wp.uint16)):
    run, dst, lane = wp.tid()
    src = copy_src[run, dst]
    if src < 0:
        return
    copy_map_row(run * maps_per_run + src, run * maps_per_run + dst, lane, width, height, mag_width, mag_height,
                 mag_ratio, mag_reach, lanes, occupancy, cast, bbox, mag_sum, mag_count, mag_fill, since)


@wp.kernel(enable_backward=False)
def fork_maps_kernel(parents: wp.array(dtype=wp.int32), children: wp.array(dtype=wp.int32), maps_per_run: int,
                     width: int, height: int, mag_width: int, mag_height: int, mag_ratio: float, mag_reach: int,
                     lanes: int, occupancy: wp.array2d(dtype=wp.float32), cast: wp.array2d(dtype=wp.uint8),
                     bbox: wp.array2d(dtype=wp.int32), mag_sum: wp.array2d(dtype=wp.float32),
                     mag_count: wp.array2d(dtype=wp.int32), mag_fill: wp.array2d(dtype=wp.float32),
                     since: wp.array2d(dtype=wp.uint16)):
    f, m, lane = wp.tid()
    copy_map_row(parents[f] * maps_per_run + m, children[f] * maps_per_run + m, lane, width, height, mag_width,
                 mag_height, mag_ratio, mag_reach, lanes, occupancy, cast, bbox, mag_sum, mag_count, mag_fill, since)


@wp.kernel(enable_backward=False)
def fork_boxes_kernel(parents: wp.array(dtype=wp.int32), children: wp.array(dtype=wp.int32), maps_per_run: int,
                      bbox: wp.array2d(dtype=wp.int32)):
    f, m = wp.tid()
    for k in range(4):
        bbox[children[f] * maps_per_run + m, k] = bbox[parents[f] * maps_per_run + m, k]


@wp.kernel(enable_backward=False)
def copy_boxes_kernel(copy_src: wp.array2d(dtype=wp.int32), maps_per_run: int, bbox: wp.array2d(dtype=wp.int32)):
    run, dst = wp.tid()
    src = copy_src[run, dst]
    if src < 0:
        return
    for k in range(4):
        bbox[run * maps_per_run + dst, k] = bbox[run * maps_per_run + src, k]
    copy_src[run, dst] = -1


@wp.kernel(enable_backward=False)
def clear_copies_kernel(copy_src: wp.array2d(dtype=wp.int32)):
    run, m = wp.tid()
    copy_src[run, m] = -1


@wp.kernel(enable_backward=False)
def clear_map_poses_kernel(row_mapping: wp.array(dtype=wp.int32)):
    row = wp.tid()
    row_mapping[row] = 0


@wp.kernel(enable_backward=False)
def scatter_map_poses_kernel(particles: wp.array2d(dtype=wp.vec3), n_active: wp.array(dtype=wp.int32),
                             map_index: wp.array2d(dtype=wp.int32), mapping: wp.array(dtype=wp.int32),
                             maps_per_run: int, map_pose: wp.array(dtype=wp.vec3),
                             row_mapping: wp.array(dtype=wp.int32)):
    run, p = wp.tid()
    if mapping[run] == 0 or p >= n_active[run] or n_active[run] > maps_per_run:
        return
    row = run * maps_per_run + map_index[run, p]
    map_pose[row] = particles[run, p]
    row_mapping[row] = 1


@wp.kernel(enable_backward=False)
def record_poses_kernel(entry: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                        particles: wp.array2d(dtype=wp.vec3), n_active: wp.array(dtype=wp.int32),
                        estimate: wp.array(dtype=wp.vec3), best: wp.array(dtype=wp.int32), maps_per_run: int,
                        hist_pose: wp.array3d(dtype=wp.vec3), best_log: wp.array2d(dtype=wp.int32)):
    run, j = wp.tid()
    if active[run] == 0:
        return
    e = entry[0]
    wide = n_active[run] > maps_per_run
    if wide or j >= n_active[run]:
        hist_pose[run, e, j] = estimate[run]
    else:
        hist_pose[run, e, j] = particles[run, j]
    if j == 0:
        if wide:
            best_log[run, e] = -1
        else:
            best_log[run, e] = best[run]


@wp.kernel(enable_backward=False)
def record_parents_kernel(entry: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                          resampling: wp.array(dtype=wp.int32), n_active: wp.array(dtype=wp.int32),
                          n_out: wp.array(dtype=wp.int32), parents: wp.array2d(dtype=wp.int32), maps_per_run: int,
                          hist_parent: wp.array3d(dtype=wp.int32)):
    run, j = wp.tid()
    if active[run] == 0:
        return
    e = entry[0]
    a = j
    if resampling[run] != 0 and n_active[run] <= maps_per_run and j < n_out[run]:
        a = parents[run, j]
    hist_parent[run, e, j] = a


def launch_select_best(logw, n_active, active, best, *, device) -> None:
    """Index of the largest log-weight among each active run's particles into ``best`` (runs,)."""
    wp.launch(select_best_kernel, dim=logw.shape[0], device=device, inputs=[logw, n_active, active, best])


def launch_track_best(resampling, parents, n_out, best, *, device) -> None:
    """After a resampling, ``best`` becomes the first new particle descending from the old best."""
    wp.launch(track_best_kernel, dim=best.shape[0], device=device, inputs=[resampling, parents, n_out, best])


def launch_assign_maps(resampling, parents, n_out, map_index, next_index, slot_used, copy_src, *, maps_per_run: int,
                       device) -> None:
    """New map index of every resampled particle, and the copies that duplicated particles need.

    Args:
        resampling: 1 where the run resampled at this entry, shape (runs,).
        parents: Old particle index of each new particle, shape (runs, particles).
        n_out: New particle count per run, shape (runs,).
        map_index: Map slot per particle, shape (runs, particles), rewritten for resampling runs.
        next_index: Scratch, shape (runs, particles).
        slot_used: Scratch, shape (runs, maps_per_run).
        copy_src: Per destination slot the slot to copy from, -1 none, shape (runs, maps_per_run);
            all -1 on entry (see :func:`launch_copy_maps`).
    """
    wp.launch(assign_maps_kernel, dim=map_index.shape[0], device=device,
              inputs=[resampling, parents, n_out, int(maps_per_run), map_index, next_index, slot_used, copy_src])


def launch_copy_maps(copy_src, occupancy, cast, bbox, mag_sum, mag_count, mag_fill, *, maps_per_run: int,
                     width: int, height: int, mag_ratio: float, mag_reach: int, since=None, device) -> None:
    """Copy every map named in ``copy_src`` (runs, maps_per_run) into its slot, then clear ``copy_src``.

    Copies, inside the union of the source's and the destination's known-cell boxes (outside
    it both maps are blank), the occupancy log-odds and ray-cast bytes (maps, cells), the
    magnetic sums, counts and fill (maps, Hm, Wm) within the box widened by ``mag_reach``
    magnetic cells (``mag_ratio`` = occupancy cell size / magnetic cell size), then the box itself;
    with ``since`` (uint16, of ``occupancy``'s shape) the cells' wall ages too (kernels.mapping).
    Every array is indexed a map a row (no index over all maps together).
    """
    since = no_since(device) if since is None else since
    runs = copy_src.shape[0]
    lanes = copy_lanes(device)
    wp.launch(copy_maps_kernel, dim=(runs, maps_per_run, lanes), device=device,
              inputs=[copy_src, int(maps_per_run), int(width), int(height), int(mag_sum.shape[2]),
                      int(mag_sum.shape[1]), float(mag_ratio), int(mag_reach), lanes, occupancy, cast,
                      bbox, map_rows(mag_sum), map_rows(mag_count), map_rows(mag_fill), since])
    wp.launch(copy_boxes_kernel, dim=copy_src.shape, device=device, inputs=[copy_src, int(maps_per_run), bbox])


def launch_fork_maps(parents, children, occupancy, cast, bbox, mag_sum, mag_count, mag_fill, *,
                     maps_per_run: int, width: int, height: int, mag_ratio: float, mag_reach: int, since=None,
                     device) -> None:
    """Copy every map of run ``parents[f]`` over the same map of run ``children[f]`` (the forks of
    an entry, all in one launch), then the boxes.

    The same copy as :func:`launch_copy_maps`, between runs: map ``m`` of the parent goes to map
    ``m`` of the child inside the union of their known boxes (a fork's maps are blank before its
    fork entry, so that is the parent's box), instead of a copy of every cell of all of them.
    ``parents`` and ``children`` are int32 arrays of the forks, shape (forks,); no child may also
    be a parent of the same launch (the copies run in any order). Other arrays as in
    :func:`launch_copy_maps`.
    """
    since = no_since(device) if since is None else since
    m = int(maps_per_run)
    lanes = copy_lanes(device)
    forks = parents.shape[0]
    wp.launch(fork_maps_kernel, dim=(forks, m, lanes), device=device,
              inputs=[parents, children, m, int(width), int(height), int(mag_sum.shape[2]),
                      int(mag_sum.shape[1]), float(mag_ratio), int(mag_reach), lanes, occupancy, cast,
                      bbox, map_rows(mag_sum), map_rows(mag_count), map_rows(mag_fill), since])
    wp.launch(fork_boxes_kernel, dim=(forks, m), device=device, inputs=[parents, children, m, bbox])


def launch_map_poses(particles, n_active, map_index, mapping, map_pose, row_mapping, *, maps_per_run: int,
                     slots: int | None = None, device) -> None:
    """Pose and mapping flag of every map row: each mapping particle's pose goes to the map it owns.
    ``slots``: launch over the first ``slots`` particle slots only (:func:`~magslam_warp.kernels.tiles.slot_dim`)."""
    wp.launch(clear_map_poses_kernel, dim=row_mapping.shape[0], device=device, inputs=[row_mapping])
    wp.launch(scatter_map_poses_kernel, dim=slot_dim(particles.shape, slots), device=device,
              inputs=[particles, n_active, map_index, mapping, int(maps_per_run), map_pose, row_mapping])


def launch_record_poses(entry, active, particles, n_active, estimate, best, hist_pose, best_log, *,
                        maps_per_run: int, device) -> None:
    """Keep the first ``maps_per_run`` particle poses (before resampling) and the best index of the entry.

    While a run holds more particles than maps (relocalising) it keeps the estimate for every
    slot and best -1: its trajectory there is the estimate.
    """
    wp.launch(record_poses_kernel, dim=(particles.shape[0], maps_per_run), device=device,
              inputs=[entry, active, particles, n_active, estimate, best, int(maps_per_run), hist_pose, best_log])


def launch_record_parents(entry, active, resampling, n_active, n_out, parents, hist_parent, *, maps_per_run: int,
                          device) -> None:
    """Keep each slot's parent of the entry's resampling (itself when not resampled or relocalising)."""
    wp.launch(record_parents_kernel, dim=(parents.shape[0], maps_per_run), device=device,
              inputs=[entry, active, resampling, n_active, n_out, parents, int(maps_per_run), hist_parent])


@wp.kernel(enable_backward=False)
def best_map_kernel(best: wp.array(dtype=wp.int32), map_index: wp.array2d(dtype=wp.int32),
                    map_slot: wp.array(dtype=wp.int32)):
    run = wp.tid()
    map_slot[run] = map_index[run, best[run]]


def launch_best_map(best, map_index, map_slot, *, device) -> None:
    """The map slot of each run's best particle into ``map_slot`` (runs,)."""
    wp.launch(best_map_kernel, dim=best.shape[0], device=device, inputs=[best, map_index, map_slot])
