"""kernels/raycast.py: exact grid traversal against the NumPy crossing-sort reference."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.raycast import launch_cast_rays

ORIGIN = (-1.3, 0.7)
CELL = 0.1


def cast(occupied: np.ndarray, queries, max_range: float, device="cpu") -> np.ndarray:
    height, width = occupied.shape
    q = np.asarray(queries, np.float32).reshape(-1, 3)
    out = wp.zeros(q.shape[0], dtype=wp.float32, device=device)
    launch_cast_rays(wp.array(occupied.astype(np.uint8).ravel(), dtype=wp.uint8, device=device),
                     wp.array(q, dtype=wp.vec3, device=device), out, width=width, height=height,
                     origin_x=ORIGIN[0], origin_y=ORIGIN[1], cell_size=CELL, max_range=max_range, device=device)
    return out.numpy().astype(np.float64)


def reference(occupied, queries, max_range) -> np.ndarray:
    q = np.asarray(queries, np.float32).astype(np.float64).reshape(-1, 3)
    max_cells = float(np.float32(max_range) / np.float32(CELL))
    return np.array([ref.cast(occupied, (x - ORIGIN[0]) / CELL, (y - ORIGIN[1]) / CELL, a, max_cells) * CELL
                     for x, y, a in q])


def random_queries(rng, occupied, n, outside=0.0):
    height, width = occupied.shape
    x = ORIGIN[0] + rng.uniform(-outside, width + outside, n) * CELL
    y = ORIGIN[1] + rng.uniform(-outside, height + outside, n) * CELL
    return np.stack([x, y, rng.uniform(-np.pi, np.pi, n)], -1)


def test_random_grids_and_rays_match_the_reference_within_one_cell(device):
    """1800 rays over three random 31 x 23 grids (10 % occupied), origins also up to 4 cells outside:
    every range within one cell of the reference and at least 99 % equal to 1e-4 m."""
    rng = np.random.default_rng(7)
    diffs = []
    for _ in range(3):
        occupied = rng.random((23, 31)) < 0.1
        q = random_queries(rng, occupied, 600, outside=4.0)
        got, want = cast(occupied, q, 2.0, device), reference(occupied, q, 2.0)
        diffs.append(np.abs(got - want))
    d = np.concatenate(diffs)
    assert d.max() <= CELL + 1e-5
    assert np.mean(d < 1e-4) >= 0.99


def test_nothing_in_reach_gives_the_maximum_range():
    rng = np.random.default_rng(2)
    empty = np.zeros((20, 30), bool)
    q = random_queries(rng, empty, 200, outside=3.0)
    np.testing.assert_allclose(cast(empty, q, 1.7), 1.7, rtol=1e-6)
    # a wall at column 25, rays from column 2.5 heading +x: it is 2.25 m away, beyond a 2 m range
    wall = empty.copy()
    wall[:, 25] = True
    east = [[ORIGIN[0] + 2.5 * CELL, ORIGIN[1] + (i + 0.5) * CELL, 0.0] for i in range(20)]
    np.testing.assert_allclose(cast(wall, east, 2.0), 2.0, rtol=1e-6)
    np.testing.assert_allclose(cast(wall, east, 3.0), 2.25, atol=1e-5)


def test_a_ray_starting_in_an_occupied_cell_returns_zero():
    occupied = np.zeros((10, 10), bool)
    occupied[4, 6] = True
    angles = np.linspace(-np.pi, np.pi, 16, endpoint=False)
    q = [[ORIGIN[0] + 6.3 * CELL, ORIGIN[1] + 4.8 * CELL, a] for a in angles]
    assert np.all(cast(occupied, q, 5.0) == 0.0)


def test_rays_from_outside_the_grid_and_along_its_edges():
    occupied = np.zeros((12, 16), bool)
    occupied[5, 0] = True      # on the west edge
    occupied[:, 15] = True     # the east column
    x_west = ORIGIN[0] - 2.0 * CELL
    q = [
        [x_west, ORIGIN[1] + 5.5 * CELL, 0.0],            # from outside, into the edge cell: enters after 2 cells
        [x_west, ORIGIN[1] + 6.5 * CELL, 0.0],            # from outside, a free row: reaches the east column
        [x_west, ORIGIN[1] + 6.5 * CELL, np.pi],          # from outside, heading away
        [ORIGIN[0] + 3.5 * CELL, ORIGIN[1] - 0.5 * CELL, 0.0],   # axis-parallel just below the grid: never enters
        [ORIGIN[0] + 3.5 * CELL, ORIGIN[1] + 12.5 * CELL, 0.0],  # axis-parallel just above the grid
        [ORIGIN[0] + 3.5 * CELL, ORIGIN[1] + 2.5 * CELL, np.pi / 2],   # leaves through the north edge
    ]
    got = cast(occupied, q, 3.0)
    np.testing.assert_allclose(got, [0.2, 1.7, 3.0, 3.0, 3.0, 3.0], atol=1e-5)
    np.testing.assert_allclose(got, reference(occupied, q, 3.0), atol=1e-5)


def test_the_entry_distance_is_exact_along_diagonals():
    """A 45-degree ray from a cell centre crosses the corner-adjacent cells; a wall column at
    ix = 8 is entered after (8 - 2.5) / cos(45 deg) cells."""
    occupied = np.zeros((20, 20), bool)
    occupied[:, 8] = True
    q = [[ORIGIN[0] + 2.5 * CELL, ORIGIN[1] + 2.5 * CELL, np.pi / 4]]
    np.testing.assert_allclose(cast(occupied, q, 5.0), [5.5 * np.sqrt(2) * CELL], atol=1e-5)
