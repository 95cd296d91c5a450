"""kernels/particle_maps.py: map assignment and copies after resampling, best-particle tracking,
map poses and history, against plain NumPy references (CPU, and CUDA when present)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from magslam_warp.kernels.particle_maps import (launch_assign_maps, launch_copy_maps, launch_fork_maps, launch_map_poses,
                                                launch_select_best, launch_track_best)

W, H = 9, 7          # occupancy grid
MW, MH = 5, 4        # magnetic grid (cell ratio 0.5, reach 1 covers it)


def i32(a, device):
    return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)


def f32(a, device):
    return wp.array(np.asarray(a, np.float32), dtype=wp.float32, device=device)


def reference_assignment(parents, old_index, maps):
    """Ancestor's map to its first descendant in place, further descendants to the unselected slots."""
    nxt = [old_index[p] for p in parents]
    used = np.zeros(maps, bool)
    dup = []
    for j, s in enumerate(nxt):
        if used[s]:
            dup.append(j)
        else:
            used[s] = True
    copies = {}
    free = iter([s for s in range(maps) if not used[s]])
    for j in dup:
        f = next(free)
        copies[f] = nxt[j]
        nxt[j] = f
    return np.array(nxt), copies


def resample_maps(device, parents, old_index, maps, runs=2, resampling=None):
    rng = np.random.default_rng(3)
    occ = rng.normal(size=(runs * maps, H * W)).astype(np.float32)
    cast = (occ > 0).astype(np.uint8)
    msum = rng.normal(size=(runs * maps, MH, MW)).astype(np.float32)
    mcount = rng.integers(0, 5, size=(runs * maps, MH, MW)).astype(np.int32)
    mfill = rng.normal(size=(runs * maps, MH, MW)).astype(np.float32)
    # every map has seen the whole grid except map 1 of each run, which has seen a corner
    bbox = np.tile(np.array([[0, 0, W - 1, H - 1]], np.int32), (runs * maps, 1))
    for r in range(runs):
        bbox[r * maps + 1] = [1, 1, 3, 2]
    n = len(parents)
    slots = max(n, maps)
    par = np.zeros((runs, slots), np.int32)
    par[:, :n] = parents
    idx = np.zeros((runs, slots), np.int32)
    idx[:, :len(old_index)] = old_index
    arrays = dict(occ=wp.array(occ, dtype=wp.float32, device=device),
                  cast=wp.array(cast, dtype=wp.uint8, device=device),
                  bbox=wp.array(bbox, dtype=wp.int32, device=device),
                  msum=wp.array(msum, dtype=wp.float32, device=device),
                  mcount=wp.array(mcount, dtype=wp.int32, device=device),
                  mfill=wp.array(mfill, dtype=wp.float32, device=device))
    index = i32(idx, device)
    copy_src = i32(np.full((runs, maps), -1), device)
    flags = np.ones(runs, np.int32) if resampling is None else np.asarray(resampling, np.int32)
    launch_assign_maps(i32(flags, device), i32(par, device), i32(np.full(runs, n), device), index,
                       wp.zeros((runs, slots), dtype=wp.int32, device=device),
                       wp.zeros((runs, maps), dtype=wp.int32, device=device), copy_src, maps_per_run=maps,
                       device=device)
    launch_copy_maps(copy_src, arrays["occ"], arrays["cast"], arrays["bbox"], arrays["msum"], arrays["mcount"],
                     arrays["mfill"], maps_per_run=maps, width=W, height=H, mag_ratio=0.5, mag_reach=1,
                     device=device)
    before = dict(occ=occ.reshape(runs, maps, -1), cast=cast.reshape(runs, maps, -1), bbox=bbox.reshape(runs, maps, 4),
                  msum=msum.reshape(runs, maps, -1), mcount=mcount.reshape(runs, maps, -1),
                  mfill=mfill.reshape(runs, maps, -1))
    after = {k: a.numpy().reshape(runs, maps, -1) for k, a in arrays.items()}
    return index.numpy(), copy_src.numpy(), before, after


@pytest.mark.parametrize("parents, old_index", [
    ([0, 0, 2, 3], [0, 1, 2, 3]),        # particle 1 unselected, 0 duplicated
    ([3, 3, 3, 3], [0, 1, 2, 3]),        # one survivor
    ([1, 2, 2, 0], [2, 0, 3, 1]),        # particles do not sit on their own slot
    ([0, 1, 2, 3], [0, 1, 2, 3]),        # identity: nothing moves
])
def test_a_copied_particle_carries_an_identical_map_and_an_unselected_ones_map_is_gone(device, parents, old_index):
    maps = 4
    index, copy_src, before, after = resample_maps(device, parents, old_index, maps)
    want, copies = reference_assignment(parents, old_index, maps)
    for r in range(2):
        np.testing.assert_array_equal(index[r, :4], want)
        assert sorted(index[r, :4]) == list(range(maps))   # every particle owns a map of its own
        for j, p in enumerate(parents):
            src = old_index[p]
            for k in before:
                np.testing.assert_array_equal(after[k][r, index[r, j]], before[k][r, src], err_msg=f"{k} particle {j}")
        # maps of ancestors nobody selected exist nowhere any more (their slots were overwritten)
        gone = set(range(maps)) - {old_index[p] for p in parents}
        for g in gone:
            for m in range(maps):
                assert not np.array_equal(after["occ"][r, m], before["occ"][r, g])
        # a map is copied only where resampling duplicated a particle
        assert int((copy_src[r] >= 0).sum()) == 0   # cleared after the copies
        assert len(copies) == len(parents) - len({old_index[p] for p in parents})


def test_a_run_that_does_not_resample_keeps_its_maps_and_indices(device):
    index, _, before, after = resample_maps(device, [3, 3, 3, 3], [0, 1, 2, 3], 4, resampling=[0, 1])
    np.testing.assert_array_equal(index[0, :4], [0, 1, 2, 3])
    for k in before:
        np.testing.assert_array_equal(after[k][0], before[k][0])
    np.testing.assert_array_equal(index[1, :4], [3, 0, 1, 2])


def test_more_particles_than_maps_share_the_ancestors_map_without_copies(device):
    """Relocalising: 6 particles, 2 maps; every particle points at its ancestor's map."""
    parents = [0, 0, 1, 1, 1, 0]
    index, _, before, after = resample_maps(device, parents, [1, 1, 1, 1, 1, 1], 2)
    np.testing.assert_array_equal(index[:, :6], 1)
    for k in before:
        np.testing.assert_array_equal(after[k], before[k])


def test_the_best_particle_is_followed_through_resampling_and_maps_get_their_particles_poses(device):
    logw = np.array([[-3.0, -1.0, -2.0, -9.0], [-1.0, -1.0, 0.0, -np.inf]], np.float32)
    best = wp.zeros(2, dtype=wp.int32, device=device)
    launch_select_best(f32(logw, device), i32([4, 3], device), i32([1, 1], device), best, device=device)
    np.testing.assert_array_equal(best.numpy(), [1, 2])
    parents = np.array([[0, 0, 1, 1], [2, 2, 2, 0]], np.int32)
    launch_track_best(i32([1, 0], device), i32(parents, device), i32([4, 4], device), best, device=device)
    np.testing.assert_array_equal(best.numpy(), [2, 2])   # run 0: first child of old particle 1

    poses = np.arange(24, dtype=np.float32).reshape(2, 4, 3)
    index = np.array([[2, 0, 3, 1], [0, 1, 2, 3]], np.int32)
    map_pose = wp.zeros(8, dtype=wp.vec3, device=device)
    row_on = i32(np.ones(8), device)
    launch_map_poses(wp.array(poses, dtype=wp.vec3, device=device), i32([4, 4], device), i32(index, device),
                     i32([1, 0], device), map_pose, row_on, maps_per_run=4, device=device)
    got = map_pose.numpy()
    for j in range(4):
        np.testing.assert_array_equal(got[index[0, j]], poses[0, j])
    np.testing.assert_array_equal(row_on.numpy(), [1, 1, 1, 1, 0, 0, 0, 0])


def test_a_copy_with_a_one_cell_magnetic_grid_stays_inside_it(device):
    """Recordings without a magnetometer get a 1 x 1 magnetic grid; a known box far from its one
    cell copies the occupancy and touches no magnetic cell but that one."""
    maps = 2
    occ = wp.array(np.r_[np.ones(H * W), np.zeros(H * W)].astype(np.float32).reshape(2, -1), dtype=wp.float32,
                   device=device)
    cast = wp.zeros((2, H * W), dtype=wp.uint8, device=device)
    bbox = wp.array(np.array([[5, 4, 8, 6], [2**30, 2**30, -1, -1]], np.int32), dtype=wp.int32, device=device)
    msum = wp.array(np.array([7.0, 3.0], np.float32).reshape(2, 1, 1), dtype=wp.float32, device=device)
    mcount = wp.zeros((2, 1, 1), dtype=wp.int32, device=device)
    mfill = wp.zeros((2, 1, 1), dtype=wp.float32, device=device)
    copy_src = i32([[-1, 0]], device)
    launch_copy_maps(copy_src, occ, cast, bbox, msum, mcount, mfill, maps_per_run=maps, width=W, height=H,
                     mag_ratio=0.5, mag_reach=1, device=device)
    got = occ.numpy().reshape(2, H, W)
    np.testing.assert_array_equal(got[1, 4:7, 5:9], 1.0)
    assert got[1].sum() == 12.0
    np.testing.assert_array_equal(bbox.numpy()[1], [5, 4, 8, 6])
    np.testing.assert_array_equal(msum.numpy().ravel(), [7.0, 3.0])   # the one cell lies outside the box


def reference_row_copy(arrays, fr, to, mag_ratio, mag_reach):
    """NumPy reference of one map-row copy: inside the union of both known boxes (magnetic maps:
    the union widened by ``mag_reach`` magnetic cells), then the box."""
    bbox = arrays["bbox"]
    x0, y0 = min(bbox[fr, 0], bbox[to, 0]), min(bbox[fr, 1], bbox[to, 1])
    x1, y1 = max(bbox[fr, 2], bbox[to, 2]), max(bbox[fr, 3], bbox[to, 3])
    if x0 <= x1 and y0 <= y1:
        for k in ("occ", "cast"):
            arrays[k][to, y0:y1 + 1, x0:x1 + 1] = arrays[k][fr, y0:y1 + 1, x0:x1 + 1]
        mh, mw = arrays["msum"].shape[1:]
        mx0, my0 = max(0, int(x0 * mag_ratio) - mag_reach), max(0, int(y0 * mag_ratio) - mag_reach)
        mx1, my1 = min(mw - 1, int((x1 + 1) * mag_ratio) + mag_reach), min(mh - 1, int((y1 + 1) * mag_ratio) + mag_reach)
        for k in ("msum", "mcount", "mfill"):
            arrays[k][to, my0:my1 + 1, mx0:mx1 + 1] = arrays[k][fr, my0:my1 + 1, mx0:mx1 + 1]
    arrays["bbox"][to] = bbox[fr]


@pytest.mark.parametrize("child_blank", [True, False])
def test_a_fork_copies_every_map_of_its_parent_inside_the_known_boxes(device, child_blank):
    """launch_fork_maps(parent 0, child 2) against the NumPy reference; run 1 is untouched; a blank
    child (a fork before its fork entry, the engine's case) ends equal to its parent everywhere."""
    runs, maps, wide = 3, 3, 23                     # a wider grid: the boxes leave most of it blank
    rng = np.random.default_rng(5)
    boxes = np.array([[2, 1, 6, 4], [10, 0, 22, 6], [0, 0, -1, -1]], np.int32)   # one map knows nothing
    host = dict(occ=np.zeros((runs * maps, H, wide), np.float32), cast=np.zeros((runs * maps, H, wide), np.uint8),
                msum=np.zeros((runs * maps, MH, 12), np.float32), mcount=np.zeros((runs * maps, MH, 12), np.int32),
                mfill=np.full((runs * maps, MH, 12), np.nan, np.float32),
                bbox=np.tile(np.array([[2**30, 2**30, -1, -1]], np.int32), (runs * maps, 1)))
    for row in range(runs * maps):
        if row // maps == 2 and child_blank:
            continue
        b = boxes[(row + (row // maps == 2)) % maps]
        host["bbox"][row] = b if b[0] <= b[2] else [2**30, 2**30, -1, -1]
        if b[0] > b[2]:
            continue
        host["occ"][row, b[1]:b[3] + 1, b[0]:b[2] + 1] = rng.normal(size=(b[3] - b[1] + 1, b[2] - b[0] + 1))
        host["cast"][row] = host["occ"][row] > 0
        mx0, my0, mx1, my1 = max(0, b[0] // 2 - 1), max(0, b[1] // 2 - 1), min(11, (b[2] + 1) // 2 + 1), min(MH - 1, (b[3] + 1) // 2 + 1)
        host["msum"][row, my0:my1 + 1, mx0:mx1 + 1] = rng.normal(size=(my1 - my0 + 1, mx1 - mx0 + 1))
        host["mcount"][row, my0:my1 + 1, mx0:mx1 + 1] = rng.integers(1, 5, size=(my1 - my0 + 1, mx1 - mx0 + 1))
        host["mfill"][row, my0:my1 + 1, mx0:mx1 + 1] = rng.normal(size=(my1 - my0 + 1, mx1 - mx0 + 1))
    want = {k: v.copy() for k, v in host.items()}
    for m in range(maps):
        reference_row_copy(want, m, 2 * maps + m, 0.5, 1)
    dev = dict(occ=wp.array(host["occ"].reshape(len(host["occ"]), -1), dtype=wp.float32, device=device),
               cast=wp.array(host["cast"].reshape(len(host["cast"]), -1), dtype=wp.uint8, device=device),
               bbox=wp.array(host["bbox"], dtype=wp.int32, device=device),
               msum=wp.array(host["msum"], dtype=wp.float32, device=device),
               mcount=wp.array(host["mcount"], dtype=wp.int32, device=device),
               mfill=wp.array(host["mfill"], dtype=wp.float32, device=device))
    launch_fork_maps(i32([0], device), i32([2], device), dev["occ"], dev["cast"], dev["bbox"], dev["msum"], dev["mcount"], dev["mfill"],
                     maps_per_run=maps, width=wide, height=H, mag_ratio=0.5, mag_reach=1, device=device)
    for k, a in dev.items():
        got = a.numpy().reshape(want[k].shape)
        np.testing.assert_array_equal(got, want[k], err_msg=k)
        np.testing.assert_array_equal(got[:2 * maps], host[k][:2 * maps], err_msg=f"{k}: parent or bystander changed")
        if child_blank:
            np.testing.assert_array_equal(got[2 * maps:], host[k][:maps], err_msg=f"{k}: child differs from parent")


def test_copies_leave_a_placeholder_cast_array_alone(device):
    """Where nothing ray-casts the cast bytes are a (1, 1) placeholder: a resampling copy and a fork
    copy move the log-odds and magnetic maps as with the byte grid and never write the placeholder."""
    occ = wp.array(np.r_[np.arange(H * W), np.zeros(3 * H * W)].astype(np.float32).reshape(4, -1), dtype=wp.float32,
                   device=device)
    cast = wp.zeros((1, 1), dtype=wp.uint8, device=device)
    bbox = wp.array(np.array([[0, 0, W - 1, H - 1]] + [[2**30, 2**30, -1, -1]] * 3, np.int32), dtype=wp.int32,
                    device=device)
    mag = [wp.array(np.full((4, MH, MW), v, np.float32), dtype=wp.float32, device=device) for v in (2.0, np.nan)]
    count = wp.array(np.ones((4, MH, MW), np.int32), dtype=wp.int32, device=device)
    launch_copy_maps(i32([[-1, 0], [-1, -1]], device), occ, cast, bbox, mag[0], count, mag[1], maps_per_run=2,
                     width=W, height=H, mag_ratio=0.5, mag_reach=1, device=device)
    launch_fork_maps(i32([0], device), i32([1], device), occ, cast, bbox, mag[0], count, mag[1], maps_per_run=2, width=W, height=H,
                     mag_ratio=0.5, mag_reach=1, device=device)
    got = occ.numpy().reshape(4, -1)
    for m in range(4):
        np.testing.assert_array_equal(got[m], np.arange(H * W))
    assert cast.numpy()[0, 0] == 0


def test_the_gpus_interleaved_copy_lanes_copy_what_the_cpus_single_lane_copies():
    """On a GPU a map copy is spread over COPY_LANES threads, every lane taking every lanes-th cell;
    on the CPU one thread copies the box row by row. Both orders, run here on the CPU (5 lanes
    against 1), leave the same maps, wall ages included (the child's box holds the parent's)."""
    from magslam_warp.kernels.particle_maps import fork_maps_kernel, map_rows

    rng = np.random.default_rng(2)
    maps, wide = 2, 13
    out = []
    for lanes in (1, 5):
        occ = wp.array(np.r_[rng.normal(size=maps * H * wide), np.zeros(maps * H * wide)].astype(np.float32)
                       .reshape(2 * maps, -1), dtype=wp.float32, device="cpu")
        cast = wp.array((occ.numpy() > 0).astype(np.uint8), dtype=wp.uint8, device="cpu")
        bbox = wp.array(np.array([[1, 2, 11, 5], [0, 0, 12, 6], [2**30, 2**30, -1, -1], [3, 3, 4, 4]], np.int32),
                        dtype=wp.int32, device="cpu")
        mag = [wp.array(rng.normal(size=(2 * maps, MH, 7)).astype(np.float32), dtype=wp.float32, device="cpu")
               for _ in range(2)]
        count = wp.array(rng.integers(0, 9, size=(2 * maps, MH, 7)).astype(np.int32), dtype=wp.int32, device="cpu")
        ages = rng.integers(0, 65536, size=2 * maps * H * wide).astype(np.uint16)
        ages[maps * H * wide:] = 0
        since = wp.array(ages.reshape(2 * maps, -1), dtype=wp.uint16, device="cpu")
        rng = np.random.default_rng(2)           # the same inputs for both lane counts
        wp.launch(fork_maps_kernel, dim=(1, maps, lanes), device="cpu",
                  inputs=[i32([0], "cpu"), i32([1], "cpu"), maps, wide, H, 7, MH, 0.5, 1, lanes, occ, cast, bbox, map_rows(mag[0]),
                          map_rows(count), map_rows(mag[1]), since])
        out.append([a.numpy() for a in (occ, cast, mag[0], count, mag[1], since)])
    child = out[0][5].reshape(2 * maps, H, wide)[maps]
    np.testing.assert_array_equal(child[2:6, 1:12], out[0][5].reshape(2 * maps, H, wide)[0, 2:6, 1:12])
    assert child[0].sum() == 0 and child[6:].sum() == 0
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)
