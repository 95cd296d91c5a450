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


def padded(count: int) -> int:
    """Smallest multiple of the tile size that holds ``count`` elements (at least one tile)."""
    return max(1, -(-int(count) // TILE_SIZE)) * TILE_SIZE
