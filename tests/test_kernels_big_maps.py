"""Map arrays over 2^31 cells: every kernel that reads or writes a map addresses it by (map row,
cell), so a batch whose maps hold more cells than an int32 reaches (the particle design's 30 maps a
run: 29 runs of hallway-elevator) is indexed right. Six maps of 23170 x 23170 cells (a float32 row
of 2.1 GB, just within the int32 byte stride of a Warp array; row 5 starts at cell 2.68e9): each
kernel on row 5 gives what it gives on a lone map of the same grid, and the other rows stay
untouched. On the CPU the maps lie in memory the OS maps page by page as the kernels touch it (a
few pages; the rest stays unallocated); on a GPU with 24 GB free they are device arrays (17 GB).
"""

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
LINES = (SIDE - 50, SIDE - 10)     # the lines of the far corner where the scan lands
CUDA_BYTES = 24 * 2**30


def devices():
    out = ["cpu"]
    for d in wp.get_cuda_devices():
        if d.free_memory >= CUDA_BYTES:
            out.append(d.alias)
    return out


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


def zeros(shape, dtype, device):
    if wp.get_device(device).is_cpu:
        return wp.array(sparse_zeros(shape, wp.dtype_to_numpy(dtype)), dtype=dtype, device="cpu", copy=False)
    return wp.zeros(shape, dtype=dtype, device=device)


def arrays(rows: int, device):
    return (zeros((rows, SIDE * SIDE), wp.float32, device), zeros((rows, SIDE * SIDE), wp.uint8, device),
            zeros((rows, mark_words(SIDE * SIDE)), wp.int32, device))


def lines(a: wp.array, row: int, first: int = LINES[0], last: int = LINES[1]) -> np.ndarray:
    """Lines ``first..last - 1`` of map ``row`` on the host (a slice of the row: no whole-map copy)."""
    return a[row][first * SIDE:last * SIDE].numpy().reshape(last - first, SIDE)


def window(a: wp.array, row: int) -> np.ndarray:
    """The far corner of map ``row`` where the scan lands, (40, 40) cells."""
    return lines(a, row)[:, SIDE - 40:]


GEOMETRY = grid_geometry(SIDE, SIDE, 0.0, 0.0, 1.0)
POSE = (SIDE - 20.5, SIDE - 30.5, 0.3)           # near the far corner: the last cells of each map
ANGLES = np.linspace(-1.2, 1.2, 25).astype(np.float32)
RANGES = np.linspace(3.0, 9.0, 25).astype(np.float32)[None]


def update(occ, cast, mark, row, device):
    """The map update of one scan into map ``row`` only (the others do not map), from POSE."""
    rows = occ.shape[0]
    poses = np.zeros((rows, 3), np.float32)
    poses[row] = POSE
    mapping = np.zeros(rows, np.int32)
    mapping[row] = 1
    bbox = np.tile(np.array([[2**30, 2**30, -1, -1]], np.int32), (rows, 1))
    box = wp.array(bbox, dtype=wp.int32, device=device)
    launch_scan_update(wp.array(poses, dtype=wp.vec3, device=device), wp.array(mapping, dtype=wp.int32, device=device),
                       wp.zeros((rows, 1), dtype=wp.int32, device=device), wp.zeros(1, dtype=wp.int32, device=device),
                       wp.array(RANGES, dtype=wp.float32, device=device),
                       wp.array(ANGLES, dtype=wp.float32, device=device), mark, occ, cast, box, beam_stride=1,
                       geometry=GEOMETRY, range_min=0.1, range_max=20.0, free_clear_limit=4.0, log_odds_occupied=0.85,
                       log_odds_free=-0.4, log_odds_min=-4.0, log_odds_max=4.0, threshold=0.0, device=device)
    return box.numpy()[row]


@pytest.mark.parametrize("device", devices())
def test_kernels_address_map_rows_past_two_to_the_31_cells(device):
    lone = arrays(1, device)
    lone_box = update(*lone, 0, device)
    big = arrays(ROWS, device)
    big_box = update(*big, ROW, device)
    np.testing.assert_array_equal(big_box, lone_box)
    assert lone_box[2] >= SIDE - 25 and lone_box[1] >= LINES[0]       # the scan reached the last cells
    for a, b in zip(big[:2], lone[:2]):
        np.testing.assert_array_equal(window(a, ROW), window(b, 0))
        for other in range(ROW):
            assert not window(a, other).any()
    assert window(lone[0], 0).min() < 0 < window(lone[0], 0).max()      # free and occupied cells both written
    words = (LINES[0] * SIDE // 16, LINES[1] * SIDE // 16)
    assert not big[2][ROW][words[0]:words[1]].numpy().any()              # the marks are claimed again

    # the laser score of particles on map ROW against its byte grid = the same on the lone map
    occ, cast, _ = big
    particles = (np.tile(np.array(POSE, np.float32), (1, 8, 1))
                 + np.float32(0.2) * np.arange(8, dtype=np.float32)[None, :, None])
    scores = []
    for grid, slot in ((cast, ROW), (lone[1], 0)):
        logw = wp.zeros((1, 8), dtype=wp.float32, device=device)
        launch_laser_score(wp.array(particles, dtype=wp.vec3, device=device),
                           wp.array([8], dtype=wp.int32, device=device), wp.array([1], dtype=wp.int32, device=device),
                           grid, wp.full((1, 8), slot, dtype=wp.int32, device=device),
                           wp.array(RANGES, dtype=wp.float32, device=device),
                           wp.array(ANGLES, dtype=wp.float32, device=device),
                           wp.zeros((1, 1), dtype=wp.int32, device=device), wp.zeros(1, dtype=wp.int32, device=device),
                           wp.zeros(1, dtype=wp.int32, device=device), logw, reloc_temperature_scale=1.0,
                           reloc_tolerance=0.3, geometry=GEOMETRY, beam_stride=1, max_range=10.0, range_max=20.0,
                           model=LASER_MODELS["count"], tolerance=0.3, temperature=1.0, sigma_hit=0.1,
                           lambda_short=0.5, z_hit=0.8, z_short=0.05, z_max=0.05, z_rand=0.1, maps_per_run=ROWS,
                           device=device)
        scores.append(logw.numpy())
    np.testing.assert_array_equal(scores[0], scores[1])
    assert scores[0].max() >= 10                          # the beams find the walls they mapped

    # the packed occupied cells and the host copy of map ROW = the lone map's
    band = wp.array([[lone_box[1], lone_box[3]]], dtype=wp.int32, device=device)
    bits = [launch_occupied_bits(o, wp.array([r], dtype=wp.int32, device=device),
                                 wp.array([0.0], dtype=wp.float32, device=device), width=SIDE, height=SIDE,
                                 bands=band, device=device).numpy().reshape(SIDE, bit_words(SIDE))[LINES[0]:LINES[1]]
            for o, r in ((occ, ROW), (lone[0], 0))]
    np.testing.assert_array_equal(bits[0], bits[1])
    assert bits[0].any()
    got = host_rows(occ, np.array([ROW]), (SIDE, SIDE), bands=[LINES])[0]
    np.testing.assert_array_equal(got[LINES[0]:LINES[1] + 1], lines(lone[0], 0, LINES[0], LINES[1] + 1))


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
    wp.launch(fork_maps_kernel, dim=(1, 1, lanes), device="cpu",
              inputs=[wp.array([0], dtype=wp.int32), wp.array([ROW], dtype=wp.int32), 1, SIDE, SIDE, 4, 4, 2.0**-13, 0, lanes, wp.array(occ, dtype=wp.float32, copy=False),
                      wp.zeros((1, 1), dtype=wp.uint8, device="cpu"), wp.array(bbox, dtype=wp.int32, device="cpu"),
                      map_rows(mag[0]), map_rows(mag[1]), map_rows(mag[2]),
                      wp.array(since, dtype=wp.uint16, copy=False)])
    np.testing.assert_array_equal(occ[ROW].reshape(SIDE, SIDE)[box[1]:, box[0]:], patch)
    np.testing.assert_array_equal(since[ROW].reshape(SIDE, SIDE)[box[1]:, box[0]:], 7)
    for other in range(1, ROW):
        assert not occ[other].reshape(SIDE, SIDE)[box[1]:, box[0]:].any()
