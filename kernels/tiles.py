"""Tile size shared by the per-run reductions and scans (weights, estimate, resampling).

Particle arrays are allocated with a length that is a multiple of ``TILE`` so that every
``wp.tile_load`` stays inside the array; slots past a run's active count hold weight 0.
"""

from __future__ import annotations

import warp as wp

TILE_SIZE = 64
TILE = wp.constant(TILE_SIZE)
TILE_BLOCK = 64
"""Threads per block of the tiled per-run kernels."""


def slot_dim(shape, slots: int | None = None) -> tuple[int, int]:
    """Launch shape (runs, slots) over the first ``slots`` particle slots of a (runs, slots) array.

    ``slots`` None: every slot. The engine passes the slots of ``particle_count`` at entries where
    no run can hold more particles (outside every relocalisation window): a kernel that does
    nothing, or writes the same constant, past a run's active count gives the same results over
    them, and the idle hijack slots (3000 of them a run) are not visited.
    """
    rows, cols = int(shape[0]), int(shape[1])
    return (rows, cols) if slots is None else (rows, min(int(slots), cols))


def padded(count: int) -> int:
    """Smallest multiple of the tile size that holds ``count`` elements (at least one tile)."""
    return max(1, -(-int(count) // TILE_SIZE)) * TILE_SIZE
