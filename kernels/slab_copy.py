"""Row-block ("slab") copies between runs and slots, every copy of an entry in one launch per group.

The engine's host-scheduled copies are slabs: a fork (``RunSpec.fork_of``) takes its parent's
slab of every per-run array of the filter state at its fork entry (a particle cloud, a trajectory,
a map: the run's rows), and a particle snapshot copies a run's cloud and count into a snapshot
slot. One copy call per array and copy costs tens of microseconds of Python each (a fork: 34
arrays, 1.8 ms), and both come in crowds: every seed's fork of every recording starts at the same
injected hijack (about 200 forks at one entry of an 800-run batch), and their snapshots are taken
at the same iterations after it. Here every slab copy of an entry is one launch per group: a
:class:`SlabPair` describes a source array and a destination array by their base addresses and the
bytes from one slab to the next (:func:`slab_groups`), and a launch takes the (source index,
destination index) pairs of the entry. Slabs are moved in the widest unit (16, 8, 4, 2 or 1 bytes)
that divides every slab's address and size, so an array is copied by aligned loads of its unit, one
launch per unit that occurs.

Each slab is cut into chunks of at most :data:`CHUNK_UNITS` units; a launch runs over (copy, chunk,
lane): on a GPU the :data:`~magslam_warp.kernels.particle_maps.COPY_LANES` lanes of a chunk take
every lanes-th unit (neighbouring threads, neighbouring addresses), on the CPU one lane copies a
chunk in order. No destination slab may be a source slab of the same launch (the engine resolves a
fork of a fork at the same entry to the first run not forked there), so the order of the threads
is free. Addresses are 64-bit (no index ever spans the whole array), each slab's unit index int32 (a slab at most :data:`MAX_SLAB_UNITS` units).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import warp as wp

from magslam_warp.kernels.particle_maps import COPY_LANES, copy_lanes

UNIT_TYPES = {16: wp.vec4i, 8: wp.int64, 4: wp.int32, 2: wp.uint16, 1: wp.uint8}
"""The Warp type a slab is copied in, by its size in bytes (widest first)."""

CHUNK_UNITS = 4096
"""Units of a slab one chunk holds (one lane of a GPU's COPY_LANES copies 16 of them)."""

MAX_THREADS = 2**30
"""Most threads of one launch: wider chunks where many copies times many chunks would pass it."""

MAX_SLAB_UNITS = 2**31 - 1 - COPY_LANES
"""Most units of one slab: a lane's int32 unit index steps by the lanes past the slab's last unit
before its loop ends, so the slab must end that far below 2^31 (a step past it would wrap the index
negative and the loop would go on writing before the slab)."""


def _slab_kernel(size: int):
    """The slab copy kernel for one unit size (a kernel per type, each its own key: the array
    built inside the kernel needs its type at compile time)."""
    unit_type = UNIT_TYPES[size]

    @wp.kernel(enable_backward=False, name=f"copy_slabs_{size}_kernel")
    def copy_slabs_kernel(sources: wp.array(dtype=wp.int32), destinations: wp.array(dtype=wp.int32),
                          source_bases: wp.array(dtype=wp.uint64), source_strides: wp.array(dtype=wp.uint64),
                          destination_bases: wp.array(dtype=wp.uint64),
                          destination_strides: wp.array(dtype=wp.uint64), chunk_pair: wp.array(dtype=wp.int32),
                          chunk_start: wp.array(dtype=wp.int32), chunk_count: wp.array(dtype=wp.int32), lanes: int):
        k, c, lane = wp.tid()
        a = chunk_pair[c]
        start = chunk_start[c]
        n = start + chunk_count[c]
        fr = wp.array(ptr=source_bases[a] + wp.uint64(sources[k]) * source_strides[a], shape=(n,), dtype=unit_type)
        to = wp.array(ptr=destination_bases[a] + wp.uint64(destinations[k]) * destination_strides[a], shape=(n,),
                      dtype=unit_type)
        for i in range(start + lane, n, lanes):
            to[i] = fr[i]

    return copy_slabs_kernel


SLAB_KERNELS = {size: _slab_kernel(size) for size in UNIT_TYPES}
"""The slab copy kernel of each unit size."""


class SlabPair(NamedTuple):
    """Slabs of ``source`` copied into slabs of ``destination``: slab ``i`` of an array is the
    ``size`` bytes from its base address plus ``i`` times its stride [bytes]."""

    source: wp.array
    destination: wp.array
    source_stride: int
    destination_stride: int
    size: int


@dataclass(frozen=True)
class SlabGroup:
    """The slab pairs copied in one unit, as a launch reads them.

    Attributes:
        unit: Bytes a thread moves at once (a key of :data:`UNIT_TYPES`).
        source_bases, destination_bases: Base address of each pair's arrays, shape (pairs,), uint64.
        source_strides, destination_strides: Bytes from one slab to the next, shape (pairs,), uint64.
        chunk_pair: The pair of each chunk, shape (chunks,).
        chunk_start: First unit of each chunk within its slab, shape (chunks,).
        chunk_count: Units of each chunk, shape (chunks,).
        arrays: The arrays themselves (kept alive while their addresses are used).
    """

    unit: int
    source_bases: wp.array
    source_strides: wp.array
    destination_bases: wp.array
    destination_strides: wp.array
    chunk_pair: wp.array
    chunk_start: wp.array
    chunk_count: wp.array
    arrays: tuple


def slab_unit(*sizes: int) -> int:
    """The widest unit of :data:`UNIT_TYPES` that divides every one of ``sizes`` (addresses, strides, sizes)."""
    for unit in UNIT_TYPES:
        if all(int(n) % unit == 0 for n in sizes):
            return unit
    raise AssertionError("unreachable: every size is a multiple of one byte")


def run_slabs(arrays, run_count: int) -> list[SlabPair]:
    """Each array's run slab onto itself (a fork): the array's first axis holds ``run_count``
    equal slabs, a run's rows; an array of fewer rows than runs is a placeholder and left out.

    Raises:
        ValueError: An array is not contiguous.
    """
    pairs = []
    for a in arrays:
        rows = a.shape[0] // run_count
        if rows == 0:
            continue
        if not a.is_contiguous:
            raise ValueError("run_slabs: a forked array must be contiguous")
        stride = a.strides[0] * rows
        pairs.append(SlabPair(a, a, stride, stride, stride))
    return pairs


def slab_groups(pairs: list[SlabPair], *, max_copies: int = 1, device) -> list[SlabGroup]:
    """Describe slab pairs for :func:`launch_copy_slabs`, grouped by unit.

    Args:
        pairs: The slab pairs, each array contiguous.
        max_copies: The most copies any launch will take (wider chunks keep a launch's threads
            under :data:`MAX_THREADS`).
        device: Where the arrays live.

    Returns:
        One group per unit size that occurs, widest first.

    Raises:
        ValueError: An array is not contiguous, or a slab passes :data:`MAX_SLAB_UNITS` units.
    """
    lanes = copy_lanes(device)
    found: dict[int, list[SlabPair]] = {}
    for p in pairs:
        if not (p.source.is_contiguous and p.destination.is_contiguous):
            raise ValueError("slab_groups: a copied array must be contiguous")
        unit = slab_unit(p.source.ptr, p.destination.ptr, p.source_stride, p.destination_stride, p.size)
        if p.size // unit > MAX_SLAB_UNITS:
            raise ValueError(f"slab_groups: a slab of {p.size} bytes passes {MAX_SLAB_UNITS} units of {unit} bytes")
        found.setdefault(unit, []).append(p)
    groups = []
    for unit, members in sorted(found.items(), reverse=True):
        total = sum(p.size // unit for p in members)
        width = CHUNK_UNITS * max(1, -(-max(1, max_copies) * lanes * (-(-total // CHUNK_UNITS)) // MAX_THREADS))
        owner, start, count = [], [], []
        for k, p in enumerate(members):
            units = p.size // unit
            for s in range(0, units, width):
                owner.append(k)
                start.append(s)
                count.append(min(width, units - s))
        groups.append(SlabGroup(unit, _u64([p.source.ptr for p in members], device),
                                _u64([p.source_stride for p in members], device),
                                _u64([p.destination.ptr for p in members], device),
                                _u64([p.destination_stride for p in members], device),
                                _i32(owner, device), _i32(start, device), _i32(count, device),
                                tuple(a for p in members for a in (p.source, p.destination))))
    return groups


def _i32(values, device) -> wp.array:
    return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=device)


def _u64(values, device) -> wp.array:
    return wp.array(np.asarray(values, np.uint64), dtype=wp.uint64, device=device)


def launch_copy_slabs(groups: list[SlabGroup], sources, destinations, *, device) -> None:
    """Copy slab ``sources[k]`` of every pair's source over slab ``destinations[k]`` of its destination.

    Args:
        groups: From :func:`slab_groups`.
        sources: Source slab (a run) per copy, shape (copies,), int32.
        destinations: Destination slab (a run, a snapshot slot) per copy, shape (copies,), int32;
            no destination slab may also be a source slab of the same launch (the copies run in
            any order).
    """
    lanes = copy_lanes(device)
    for g in groups:
        wp.launch(SLAB_KERNELS[g.unit], dim=(sources.shape[0], g.chunk_pair.shape[0], lanes), device=device,
                  inputs=[sources, destinations, g.source_bases, g.source_strides, g.destination_bases,
                          g.destination_strides, g.chunk_pair, g.chunk_start, g.chunk_count, lanes])
