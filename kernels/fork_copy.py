"""Forks' copies of their parents' per-run state, every fork of an entry in one launch per group.

A fork (``RunSpec.fork_of``) takes over its parent's state at its fork entry: every per-run array
of the filter state has its run's slab (the run's rows: a particle cloud, a trajectory, a map)
copied from the parent's. One copy call per array and fork costs tens of microseconds of Python
each (34 arrays, 1.8 ms a fork), and forks come in crowds: at an injected hijack every seed's fork
of every recording starts at the same entry (about 200 in a batch of 800 runs). Here every slab
copy of an entry is one thread block's work in one kernel: the arrays are described once by their
base address and the bytes between two runs' slabs (:func:`slab_groups`), and a launch takes the
entry's (source run, destination run) pairs. Slabs are moved in the widest unit (16, 8, 4, 2 or 1
bytes) that divides every slab's address, so an array is copied by aligned loads of its unit, one
launch per unit that occurs (a handful a step, whatever the number of forks).

Each slab is cut into chunks of at most ``chunk_units`` units; a launch runs over (fork, chunk,
lane): on a GPU the :data:`~magslam_warp.kernels.particle_maps.COPY_LANES` lanes of a chunk take
every lanes-th unit (neighbouring threads, neighbouring addresses), on the CPU one lane copies a
chunk in order. No destination is a source in the same launch (the engine resolves a fork of a
fork at the same entry to the first run not forked there), so the order of the threads is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from magslam_warp.kernels.particle_maps import copy_lanes

UNIT_TYPES = {16: wp.vec4i, 8: wp.int64, 4: wp.int32, 2: wp.uint16, 1: wp.uint8}
"""The Warp type a slab is copied in, by its size in bytes (widest first)."""

CHUNK_UNITS = 4096
"""Units of a slab one chunk holds (one lane of a GPU's COPY_LANES copies 16 of them)."""

MAX_THREADS = 2**30
"""Most threads of one launch: wider chunks where many forks times many chunks would pass it."""


def _slab_kernel(size: int):
    """The slab copy kernel for one unit size (a kernel per type, each its own key: the array
    built inside the kernel needs its type at compile time)."""
    unit_type = UNIT_TYPES[size]

    @wp.kernel(enable_backward=False, name=f"copy_slabs_{size}_kernel")
    def copy_slabs_kernel(sources: wp.array(dtype=wp.int32), destinations: wp.array(dtype=wp.int32),
                          bases: wp.array(dtype=wp.uint64), strides: wp.array(dtype=wp.uint64),
                          chunk_array: wp.array(dtype=wp.int32), chunk_start: wp.array(dtype=wp.int32),
                          chunk_count: wp.array(dtype=wp.int32), lanes: int):
        f, c, lane = wp.tid()
        a = chunk_array[c]
        start = chunk_start[c]
        n = start + chunk_count[c]
        # 64-bit byte addresses of the two runs' slabs: no index ever spans the whole array
        fr = wp.array(ptr=bases[a] + wp.uint64(sources[f]) * strides[a], shape=(n,), dtype=unit_type)
        to = wp.array(ptr=bases[a] + wp.uint64(destinations[f]) * strides[a], shape=(n,), dtype=unit_type)
        for i in range(start + lane, n, lanes):
            to[i] = fr[i]

    return copy_slabs_kernel


SLAB_KERNELS = {size: _slab_kernel(size) for size in UNIT_TYPES}
"""The slab copy kernel of each unit size."""


@dataclass(frozen=True)
class SlabGroup:
    """The arrays whose slabs are copied in one unit, as a launch reads them.

    Attributes:
        unit: Bytes a thread moves at once (a key of :data:`UNIT_TYPES`).
        bases: Base address of each array, shape (arrays,), uint64.
        strides: Bytes from one run's slab to the next's (= a slab's bytes), shape (arrays,), uint64.
        chunk_array: The array of each chunk, shape (chunks,).
        chunk_start: First unit of each chunk within its slab, shape (chunks,).
        chunk_count: Units of each chunk, shape (chunks,).
        arrays: The arrays themselves (kept alive while their addresses are used).
    """

    unit: int
    bases: wp.array
    strides: wp.array
    chunk_array: wp.array
    chunk_start: wp.array
    chunk_count: wp.array
    arrays: tuple


def slab_unit(address: int, stride: int) -> int:
    """The widest unit of :data:`UNIT_TYPES` that divides an array's base address and slab bytes."""
    for unit in UNIT_TYPES:
        if address % unit == 0 and stride % unit == 0:
            return unit
    raise AssertionError("unreachable: every address is a multiple of one byte")


def slab_groups(arrays, run_count: int, *, max_forks: int = 1, device) -> list[SlabGroup]:
    """Describe the per-run slabs of ``arrays`` for :func:`launch_copy_slabs`, grouped by unit.

    Args:
        arrays: Contiguous Warp arrays whose first axis holds ``run_count`` equal slabs (a run's
            rows; an array of fewer than ``run_count`` rows is a placeholder and left out).
        run_count: Runs of the batch.
        max_forks: The most forks any launch will copy (wider chunks keep a launch's threads
            under :data:`MAX_THREADS`).
        device: Where the arrays live.

    Returns:
        One group per unit size that occurs, widest first.

    Raises:
        ValueError: An array is not contiguous, or a slab passes 2^31 units.
    """
    lanes = copy_lanes(device)
    found: dict[int, list] = {}
    for a in arrays:
        rows = a.shape[0] // run_count
        if rows == 0:
            continue
        if not a.is_contiguous:
            raise ValueError("slab_groups: a forked array must be contiguous")
        stride = a.strides[0] * rows
        unit = slab_unit(a.ptr, stride)
        if stride // unit >= 2**31:
            raise ValueError(f"slab_groups: a run's slab of {stride} bytes passes 2^31 units of {unit} bytes")
        found.setdefault(unit, []).append((a, stride))
    groups = []
    for unit, members in sorted(found.items(), reverse=True):
        total = sum(stride // unit for _, stride in members)
        width = CHUNK_UNITS * max(1, -(-max(1, max_forks) * lanes * (-(-total // CHUNK_UNITS)) // MAX_THREADS))
        owner, start, count = [], [], []
        for k, (_, stride) in enumerate(members):
            units = stride // unit
            for s in range(0, units, width):
                owner.append(k)
                start.append(s)
                count.append(min(width, units - s))
        groups.append(SlabGroup(unit, _u64([a.ptr for a, _ in members], device), _u64([s for _, s in members], device),
                                _i32(owner, device), _i32(start, device), _i32(count, device),
                                tuple(a for a, _ in members)))
    return groups


def _i32(values, device) -> wp.array:
    return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=device)


def _u64(values, device) -> wp.array:
    return wp.array(np.asarray(values, np.uint64), dtype=wp.uint64, device=device)


def launch_copy_slabs(groups: list[SlabGroup], sources, destinations, *, device) -> None:
    """Copy run ``sources[f]``'s slab of every array in ``groups`` over run ``destinations[f]``'s.

    Args:
        groups: From :func:`slab_groups` over the arrays.
        sources: Run copied from, per fork, shape (forks,), int32.
        destinations: Run copied to, per fork, shape (forks,), int32; no destination may also be
            a source (the copies run in any order).
    """
    lanes = copy_lanes(device)
    for g in groups:
        wp.launch(SLAB_KERNELS[g.unit], dim=(sources.shape[0], g.chunk_array.shape[0], lanes), device=device,
                  inputs=[sources, destinations, g.bases, g.strides, g.chunk_array, g.chunk_start, g.chunk_count,
                          lanes])
