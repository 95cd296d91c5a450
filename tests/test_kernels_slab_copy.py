"""Slab copies (kernels.slab_copy) against NumPy: forks (every array's run slab copied from its
source run, other runs untouched) and snapshots (rows of one array into slots of another), every
unit width, chunked slabs, the GPU's interleaved lanes."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import magslam_warp.kernels.slab_copy as sc
from magslam_warp.kernels.slab_copy import SLAB_KERNELS, SlabPair, launch_copy_slabs, run_slabs, slab_groups, slab_unit

RUNS = 6


def host_arrays(rng):
    """Per-run arrays of every kind the filter state holds: vectors, matrices, 3-D, odd byte rows
    (a unit of 1 or 2 bytes), slabs over one chunk, and a (1, 1) placeholder."""
    return {
        "vec3": (rng.normal(size=(RUNS, 7, 3)).astype(np.float32), wp.vec3),
        "mat33": (rng.normal(size=(RUNS, 3, 3)).astype(np.float32), wp.mat33),
        "int": (rng.integers(-9, 9, size=RUNS).astype(np.int32), wp.int32),
        "hist": (rng.integers(0, 99, size=(RUNS, 5, 3)).astype(np.int32), wp.int32),
        "bytes": (rng.integers(0, 255, size=(RUNS, 2 * 13)).astype(np.uint8).reshape(RUNS * 2, 13), wp.uint8),
        "ages": (rng.integers(0, 65535, size=(RUNS, 9)).astype(np.uint16), wp.uint16),
        "wide": (rng.normal(size=(RUNS, 3 * 4096 + 5)).astype(np.float32), wp.float32),
        "int64": (rng.integers(-2**40, 2**40, size=(RUNS, 3)).astype(np.int64), wp.int64),
        "placeholder": (np.full((1, 1), 7, np.uint8), wp.uint8),
    }


def device_arrays(host, device):
    return {k: wp.array(v, dtype=t, device=device) for k, (v, t) in host.items()}


def reference(host, sources, destinations):
    """Each destination run's rows become its source's; sequential, as the engine did per fork."""
    want = {k: v.copy() for k, (v, _) in host.items()}
    for k, v in want.items():
        rows = v.shape[0] // RUNS
        if rows == 0:
            continue
        for s, d in zip(sources, destinations):
            v[d * rows:(d + 1) * rows] = v[s * rows:(s + 1) * rows]
    return want


@pytest.mark.parametrize("forks", [([0], [3]), ([0, 0, 4, 0], [2, 3, 5, 1])])   # no destination is a source
def test_every_slab_of_every_fork_is_its_sources(device, forks):
    host = host_arrays(np.random.default_rng(3))
    dev = device_arrays(host, device)
    sources, destinations = forks
    groups = slab_groups(run_slabs(list(dev.values()), RUNS), max_copies=len(sources), device=device)
    assert [g.unit for g in groups] == sorted({g.unit for g in groups}, reverse=True)
    launch_copy_slabs(groups, wp.array(sources, dtype=wp.int32, device=device),
                      wp.array(destinations, dtype=wp.int32, device=device), device=device)
    want = reference(host, sources, destinations)
    for k, a in dev.items():
        np.testing.assert_array_equal(a.numpy().reshape(want[k].shape), want[k], err_msg=k)
    assert sum(len(g.arrays) for g in groups) == 2 * (len(dev) - 1)       # the placeholder is left alone


def test_units_are_the_widest_that_divide_address_and_slab():
    assert slab_unit(4096, 48) == 16 and slab_unit(4096, 40) == 8 and slab_unit(4096, 12) == 4
    assert slab_unit(4096, 26) == 2 and slab_unit(4096, 13) == 1 and slab_unit(4100, 48) == 4
    assert slab_unit(4096, 8192, 48, 32, 48) == 16 and slab_unit(4096, 8200, 48, 48, 48) == 8
    host = host_arrays(np.random.default_rng(0))
    dev = device_arrays(host, "cpu")
    units = {id(a): g.unit for g in slab_groups(run_slabs(list(dev.values()), RUNS), device="cpu") for a in g.arrays}
    assert units[id(dev["bytes"])] == 2 and units[id(dev["ages"])] == 2     # 26 and 18 bytes a run
    assert units[id(dev["mat33"])] == 4 and units[id(dev["int64"])] == 8     # 36 and 24 bytes
    assert units[id(dev["hist"])] == 4 and units[id(dev["vec3"])] == 4       # 60 and 84 bytes
    assert units[id(dev["int"])] == 4


def test_wide_slabs_are_cut_into_chunks_and_wider_chunks_keep_the_thread_cap(monkeypatch):
    """A 12293-unit slab is 4 chunks of at most CHUNK_UNITS; with a lower thread cap the chunks
    widen (fewer of them) and the copy is the same."""
    host = host_arrays(np.random.default_rng(4))
    out = []
    for cap in (sc.MAX_THREADS, 8):
        monkeypatch.setattr(sc, "MAX_THREADS", cap)
        dev = device_arrays(host, "cpu")
        groups = slab_groups(run_slabs([dev["wide"]], RUNS), max_copies=3, device="cpu")
        counts = groups[0].chunk_count.numpy()
        assert groups[0].unit == 4 and counts.sum() == 3 * 4096 + 5
        out.append((len(counts), counts.max()))
        launch_copy_slabs(groups, wp.array([1, 1, 2], dtype=wp.int32), wp.array([0, 4, 5], dtype=wp.int32),
                          device="cpu")
        np.testing.assert_array_equal(dev["wide"].numpy(), reference(host, [1, 1, 2], [0, 4, 5])["wide"])
    assert out == [(4, 4096), (2, 8192)]


def test_the_gpus_interleaved_lanes_copy_what_the_cpus_single_lane_copies():
    """On a GPU the COPY_LANES lanes of a chunk take every lanes-th unit; run here on the CPU with
    5 lanes, the copy equals the reference (and so the one-lane copy)."""
    host = host_arrays(np.random.default_rng(6))
    dev = device_arrays(host, "cpu")
    sources, destinations = [2, 5], [1, 4]
    src, dst = wp.array(sources, dtype=wp.int32), wp.array(destinations, dtype=wp.int32)
    for g in slab_groups(run_slabs(list(dev.values()), RUNS), device="cpu"):
        wp.launch(SLAB_KERNELS[g.unit], dim=(2, g.chunk_pair.shape[0], 5), device="cpu",
                  inputs=[src, dst, g.source_bases, g.source_strides, g.destination_bases, g.destination_strides,
                          g.chunk_pair, g.chunk_start, g.chunk_count, 5])
    want = reference(host, sources, destinations)
    for k, a in dev.items():
        np.testing.assert_array_equal(a.numpy().reshape(want[k].shape), want[k], err_msg=k)


def test_a_strided_view_is_refused():
    a = wp.zeros((RUNS, 8), dtype=wp.float32)
    with pytest.raises(ValueError, match="contiguous"):
        run_slabs([a[:, ::2]], RUNS)
    with pytest.raises(ValueError, match="contiguous"):
        slab_groups([SlabPair(a[:, ::2], a, 16, 16, 16)], device="cpu")


def test_snapshots_copy_rows_of_one_array_into_slots_of_another(device):
    """A cloud of 7 vec3 per run into snapshot slots, and each run's count into the slots' counts:
    rows of two different arrays of different row counts, as Engine._take_snapshots copies them."""
    rng = np.random.default_rng(8)
    clouds = rng.normal(size=(RUNS, 7, 3)).astype(np.float32)
    counts = rng.integers(1, 7, size=RUNS).astype(np.int32)
    particles = wp.array(clouds, dtype=wp.vec3, device=device)
    n_active = wp.array(counts, dtype=wp.int32, device=device)
    snaps = wp.zeros((9, 7), dtype=wp.vec3, device=device)
    snap_counts = wp.full(9, -1, dtype=wp.int32, device=device)
    groups = slab_groups([SlabPair(particles, snaps, particles.strides[0], snaps.strides[0], particles.strides[0]),
                          SlabPair(n_active, snap_counts, 4, 4, 4)], max_copies=3, device=device)
    runs, slots = [4, 0, 4], [8, 2, 5]
    launch_copy_slabs(groups, wp.array(runs, dtype=wp.int32, device=device),
                      wp.array(slots, dtype=wp.int32, device=device), device=device)
    want, want_counts = np.zeros((9, 7, 3), np.float32), np.full(9, -1, np.int32)
    want[slots], want_counts[slots] = clouds[runs], counts[runs]
    np.testing.assert_array_equal(snaps.numpy(), want)
    np.testing.assert_array_equal(snap_counts.numpy(), want_counts)
    np.testing.assert_array_equal(particles.numpy(), clouds)


def test_a_slab_whose_last_lane_step_would_pass_int32_is_refused(monkeypatch):
    """A lane's int32 unit index steps by the lanes (COPY_LANES on a GPU) past the slab's end before
    its loop stops: a slab within that of 2^31 units would wrap the index negative on a GPU, so it is
    refused whatever the device; one at the limit is described (chunks made wide here: few of them).
    The sizes are only described, never launched."""
    a = wp.zeros(16, dtype=wp.uint8)
    monkeypatch.setattr(sc, "CHUNK_UNITS", 2**30)
    for units in (2**31 - 1, 2**31 - 101, 2**31 - 255):     # odd sizes: 1-byte units
        with pytest.raises(ValueError, match="units of 1 bytes"):
            slab_groups([SlabPair(a, a, units, units, units)], device="cpu")
    units = sc.MAX_SLAB_UNITS - (sc.MAX_SLAB_UNITS + 1) % 2                # the largest odd size accepted
    group, = slab_groups([SlabPair(a, a, units, units, units)], device="cpu")
    assert group.unit == 1 and group.chunk_count.numpy().sum() == units
