"""Map arrays over 2^31 cells: every kernel that reads or writes a map addresses it by (map row,
cell), so a batch whose maps hold more cells than an int32 reaches (the particle design's 30 maps a
run: 29 runs of hallway-elevator) is indexed right. Six maps of 23170 x 23170 cells (a float32 row
of 2.1 GB, just within the int32 byte stride of a Warp array; row 5 starts at cell 2.68e9), in
memory the OS maps page by page as the kernels touch it (a few pages; the rest stays
unallocated): each kernel on row 5 gives what it gives on a lone map of the same grid, and the
other rows stay untouched. On the CPU (the GPU's kernels are the same code: the byte offset of
an element is 64-bit in Warp's arrays on both)."""

from __future__ import annotations

import mmap
import sys

import numpy as np
import pytest
import warp as wp

from magslam_warp.engine.engine import host_rows
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.laser import LASER_MODELS, launch_laser_score
from magslam_warp.kernels.map_readback import bit_words, launch_occupied_bits
from magslam_warp.kernels.mapping import launch_scan_update, mark_words
from magslam_warp.kernels.particle_maps import fork_maps_kernel, map_rows

SIDE = 23170                 # cells a side: a row of float32 log-odds within an int32 stride (2^31 - 1 bytes)
ROWS = 6
ROW = 5                      # begins at cell 5 * 23170^2 = 2.68e9 > 2^31
NORESERVE = getattr(mmap, "MAP_NORESERVE", 0x4000 if sys.platform.startswith("linux") else 0)


def sparse_zeros(shape, dtype):
    """Zeros over anonymous memory that is neither reserved nor allocated until a page is written
    (tens of GB of address space, a few pages of memory)."""
    np_dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * np_dtype.itemsize
    try:
        memory = mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE | NORESERVE)
    except (OSError, ValueError, OverflowError) as exc:
        pytest.skip(f"cannot map {size / 2**30:.0f} GiB of address space here: {exc}")
    return np.frombuffer(memory, dtype=np_dtype).reshape(shape)


def arrays(rows: int):
    occ = sparse_zeros((rows, SIDE * SIDE), np.float32)
    cast = sparse_zeros((rows, SIDE * SIDE), np.uint8)
    mark = sparse_zeros((rows, mark_words(SIDE * SIDE)), np.int32)
    return occ, cast, mark


def wrap(a, dtype):
    return wp.array(a, dtype=dtype, device="cpu", copy=False)


GEOMETRY = grid_geometry(SIDE, SIDE, 0.0, 0.0, 1.0)
POSE = (SIDE - 20.5, SIDE - 30.5, 0.3)           # near the far corner: the last cells of each map
ANGLES = np.linspace(-1.2, 1.2, 25).astype(np.float32)
RANGES = np.linspace(3.0, 9.0, 25).astype(np.float32)[None]


def update(occ, cast, mark, row):
    """The map update of one scan into map ``row`` only (the others do not map), from POSE."""
    rows = occ.shape[0]
    poses = np.zeros((rows, 3), np.float32)
    poses[row] = POSE
    mapping = np.zeros(rows, np.int32)
    mapping[row] = 1
    bbox = np.tile(np.array([[2**30, 2**30, -1, -1]], np.int32), (rows, 1))
    box = wp.array(bbox, dtype=wp.int32, device="cpu")
    launch_scan_update(wp.array(poses, dtype=wp.vec3, device="cpu"), wp.array(mapping, dtype=wp.int32, device="cpu"),
                       wp.zeros((rows, 1), dtype=wp.int32, device="cpu"), wp.zeros(1, dtype=wp.int32, device="cpu"),
                       wp.array(RANGES, dtype=wp.float32, device="cpu"), wp.array(ANGLES, dtype=wp.float32, device="cpu"),
                       wrap(mark, wp.int32), wrap(occ, wp.float32), wrap(cast, wp.uint8), box, beam_stride=1,
                       geometry=GEOMETRY, range_min=0.1, range_max=20.0, free_clear_limit=4.0, log_odds_occupied=0.85,
                       log_odds_free=-0.4, log_odds_min=-4.0, log_odds_max=4.0, threshold=0.0, device="cpu")
    return box.numpy()[row]


def window(a, row):
    """The far corner of map ``row`` where the scan lands, (40, 40) cells."""
    return a[row].reshape(SIDE, SIDE)[SIDE - 50:SIDE - 10, SIDE - 40:]


def test_kernels_address_map_rows_past_two_to_the_31_cells():
    lone = arrays(1)
    big = arrays(ROWS)
    lone_box = update(*lone, 0)
    big_box = update(*big, ROW)
    np.testing.assert_array_equal(big_box, lone_box)
    assert lone_box[2] >= SIDE - 25                       # the scan reached the last columns
    for a, b in zip(big, lone):
        if a.shape[1] == SIDE * SIDE:
            np.testing.assert_array_equal(window(a, ROW), window(b, 0))
            for other in range(ROW):
                assert not window(a, other).any()
    assert window(lone[0], 0).min() < 0 < window(lone[0], 0).max()      # free and occupied cells both written
    assert not big[2].any() and not lone[2].any()                           # the marks are claimed again

    # the laser score of particles on map ROW against its byte grid = the same on the lone map
    occ, cast, _ = big
    particles = np.tile(np.array(POSE, np.float32), (1, 8, 1)) + np.float32(0.2) * np.arange(8, dtype=np.float32)[None, :, None]
    scores = []
    for grid, slot in ((cast, ROW), (lone[1], 0)):
        logw = wp.zeros((1, 8), dtype=wp.float32, device="cpu")
        launch_laser_score(wp.array(particles, dtype=wp.vec3, device="cpu"), wp.array([8], dtype=wp.int32, device="cpu"),
                           wp.array([1], dtype=wp.int32, device="cpu"), wrap(grid, wp.uint8),
                           wp.full((1, 8), slot, dtype=wp.int32, device="cpu"),
                           wp.array(RANGES, dtype=wp.float32, device="cpu"), wp.array(ANGLES, dtype=wp.float32, device="cpu"),
                           wp.zeros((1, 1), dtype=wp.int32, device="cpu"), wp.zeros(1, dtype=wp.int32, device="cpu"),
                           wp.zeros(1, dtype=wp.int32, device="cpu"), logw, reloc_temperature_scale=1.0,
                           reloc_tolerance=0.3, geometry=GEOMETRY, beam_stride=1, max_range=10.0, range_max=20.0,
                           model=LASER_MODELS["count"], tolerance=0.3, temperature=1.0, sigma_hit=0.1,
                           lambda_short=0.5, z_hit=0.8, z_short=0.05, z_max=0.05, z_rand=0.1, maps_per_run=ROWS,
                           device="cpu")
        scores.append(logw.numpy())
    np.testing.assert_array_equal(scores[0], scores[1])
    assert scores[0].max() >= 10                          # the beams find the walls they mapped

    # the packed occupied cells and the host copy of map ROW = the lone map's
    bits = [launch_occupied_bits(wrap(o, wp.float32), wp.array([r], dtype=wp.int32, device="cpu"),
                                 wp.array([0.0], dtype=wp.float32, device="cpu"), width=SIDE, height=SIDE,
                                 device="cpu").numpy().reshape(SIDE, bit_words(SIDE))[SIDE - 50:SIDE - 10]
            for o, r in ((occ, ROW), (lone[0], 0))]
    np.testing.assert_array_equal(bits[0], bits[1])
    assert bits[0].any()
    band = (SIDE - 50, SIDE - 10)
    got = host_rows(wrap(occ, wp.float32), np.array([ROW]), (SIDE, SIDE), bands=[band])[0]
    np.testing.assert_array_equal(got[band[0]:band[1] + 1], lone[0][0].reshape(SIDE, SIDE)[band[0]:band[1] + 1])


@pytest.mark.parametrize("lanes", [1, 5])
def test_a_fork_copies_a_map_into_a_row_past_two_to_the_31_cells(lanes):
    """Map 0 into map ROW inside its known box, in the CPU's one lane and the GPU's interleaved lanes."""
    occ = sparse_zeros((ROWS, SIDE * SIDE), np.float32)
    box = (SIDE - 9, SIDE - 7, SIDE - 1, SIDE - 1)
    patch = np.arange(7 * 9, dtype=np.float32).reshape(7, 9) - 20.0
    occ[0].reshape(SIDE, SIDE)[box[1]:, box[0]:] = patch
    since = sparse_zeros((ROWS, SIDE * SIDE), np.uint16)
    since[0].reshape(SIDE, SIDE)[box[1]:, box[0]:] = 7
    bbox = np.array([box] + [[2**30, 2**30, -1, -1]] * (ROWS - 1), np.int32)
    mag = [wp.zeros((ROWS, 4, 4), dtype=t, device="cpu") for t in (wp.float32, wp.int32, wp.float32)]
    wp.launch(fork_maps_kernel, dim=(1, lanes), device="cpu",
              inputs=[0, ROW, 1, SIDE, SIDE, 4, 4, 2.0**-13, 0, lanes, wrap(occ, wp.float32),
                      wp.zeros((1, 1), dtype=wp.uint8, device="cpu"), wp.array(bbox, dtype=wp.int32, device="cpu"),
                      map_rows(mag[0]), map_rows(mag[1]), map_rows(mag[2]), wrap(since, wp.uint16)])
    np.testing.assert_array_equal(occ[ROW].reshape(SIDE, SIDE)[box[1]:, box[0]:], patch)
    np.testing.assert_array_equal(since[ROW].reshape(SIDE, SIDE)[box[1]:, box[0]:], 7)
    for other in range(1, ROW):
        assert not occ[other].reshape(SIDE, SIDE)[box[1]:, box[0]:].any()
