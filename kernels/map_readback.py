"""A final map's occupied cells, one bit a cell, for the copy back to the host.

What a sweep's records need of a run's final map is which cells are occupied (the map consistency
score of :mod:`magslam_warp.evaluation.metrics`), not the float32 log-odds: packing ``log-odds >
threshold`` 32 cells to a uint32 word on the device makes the copy back 1/32 of the map's bytes
(a 1052 x 1052 map: 139 KB instead of 4.4 MB). Line ``y`` of a run's bits holds :func:`bit_words`
words; bit ``x % 32`` of word ``x // 32`` is cell (x, y), and the bits past the width are 0.
:func:`unpack_occupied` is the host's side. Outside the rows of a map's known box its log-odds are
0 (nothing has written there), so those lines are the one word ``0 > threshold`` gives and are not
read: the kernel reads the known rows only (5-21 % of a shipped recording's grid).
"""

from __future__ import annotations

import numpy as np
import warp as wp

BITS_PER_WORD = 32
"""Cells a uint32 word of the packed map holds."""


def bit_words(width: int) -> int:
    """Words of one packed map line of ``width`` cells."""
    return -(-int(width) // BITS_PER_WORD)


@wp.kernel(enable_backward=False)
def occupied_bits_kernel(
    occupancy: wp.array2d(dtype=wp.float32),
    rows: wp.array(dtype=wp.int32),
    threshold: wp.array(dtype=wp.float32),
    bands: wp.array2d(dtype=wp.int32),
    width: int,
    height: int,
    words: int,
    bits: wp.array2d(dtype=wp.uint32),
):
    """One word: 32 cells of line ``y`` of map row ``rows[k]``, bit b set where the log-odds exceed
    ``threshold[k]``; outside lines ``bands[k, 0]..bands[k, 1]`` the log-odds are 0 and not read."""
    k, y, w = wp.tid()
    row = rows[k]
    base = y * width
    x0 = w * BITS_PER_WORD
    n = wp.min(BITS_PER_WORD, width - x0)
    limit = threshold[k]
    word = wp.uint32(0)
    if y < bands[k, 0] or y > bands[k, 1]:
        # every cell of the line is 0: all n bits are 0 > limit
        if float(0.0) > limit:
            word = wp.uint32(0xFFFFFFFF) >> wp.uint32(BITS_PER_WORD - n)
        bits[k, y * words + w] = word
        return
    for b in range(n):
        if occupancy[row, base + x0 + b] > limit:
            word = word | (wp.uint32(1) << wp.uint32(b))
    bits[k, y * words + w] = word


def launch_occupied_bits(occupancy, rows, threshold, *, width: int, height: int, bands=None, device) -> wp.array:
    """The packed occupied cells of map rows ``rows`` (see the module docstring).

    Args:
        occupancy: Log-odds of every map, a map a row (maps, height * width), float32.
        rows: Map row of each wanted map, int32 (k,).
        threshold: Occupied threshold of each wanted map's log-odds, float32 (k,): a cell is
            occupied where its log-odds exceed it, compared in float32 (as NumPy compares a
            float32 map with a Python float: the float rounded to float32).
        width, height: Grid size [cells].
        bands: Per wanted map the (first, last) line of its known box, int32 (k, 2) (last < first:
            nothing known), outside which its log-odds are 0 and are not read; None: every line.
        device: Warp device of ``occupancy``.

    Returns:
        uint32 array (k, height * bit_words(width)) on ``device``: a wanted map a row.
    """
    words = bit_words(width)
    bits = wp.empty((rows.shape[0], height * words), dtype=wp.uint32, device=device)
    if bands is None:
        bands = wp.array(np.tile(np.array([[0, int(height) - 1]], np.int32), (max(1, rows.shape[0]), 1)),
                         dtype=wp.int32, device=device)
    if rows.shape[0]:
        wp.launch(occupied_bits_kernel, dim=(rows.shape[0], height, words), device=device,
                  inputs=[occupancy, rows, threshold, bands, int(width), int(height), words, bits])
    return bits


def unpack_occupied(bits: np.ndarray, width: int) -> np.ndarray:
    """Bool (H, width) of one map's packed occupied cells, uint32 (H, bit_words(width))."""
    lines = np.ascontiguousarray(bits, dtype="<u4").view(np.uint8)
    return np.unpackbits(lines, axis=1, bitorder="little")[:, :width].astype(bool)
