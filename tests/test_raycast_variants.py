"""benchmarks/raycast_variants.py: the benchmark's distance-field ray casts against exact traversal.

Each variant is checked against the float64 NumPy traversal of ``bench_raycast.reference_cast`` and
the brute-force crossing-sort reference of ``kernel_refs``, and the many-rays-per-thread variants
against the one-ray-per-thread march bit for bit.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import warp as wp

import kernel_refs as ref
from bench_support import BENCH, load_benchmark
from magslam_warp.kernels.raycast import launch_cast_rays

sys.path.insert(0, str(BENCH))
import raycast_variants as rv  # noqa: E402


br = load_benchmark("bench_raycast", prefix="test_variants_")
ORIGIN = (-1.3, 0.7)
CELL = 0.1


def _random_map(rng, h=37, w=53, density=0.08):
    occ = rng.random((h, w)) < density
    occ[10:12, 5:40] = True          # a wall
    occ[20:30, w - 8] = True
    return occ


def test_quadrant_fields_match_brute_force_and_bound_the_symmetric_field():
    rng = np.random.default_rng(5)
    for density in (0.0, 0.03, 0.15, 0.5):
        occ = rng.random((19, 27)) < density
        got = br.quadrant_fields(occ)
        assert got.shape == (4, 19, 27) and got.dtype == np.uint8
        for layer, (sx, sy) in enumerate([(1, 1), (-1, 1), (1, -1), (-1, -1)]):
            np.testing.assert_array_equal(got[layer], ref.quadrant_field(occ, sx, sy))
        assert (got >= br.chessboard_distance(occ)[None]).all()
    assert br.quadrant_fields(np.zeros((3, 4), bool), cap=9).max() == 9


def _cast_dda(occupied, q, max_range, device):
    height, width = occupied.shape
    out = wp.zeros(len(q), dtype=wp.float32, device=device)
    launch_cast_rays(wp.array(occupied.astype(np.uint8).ravel(), dtype=wp.uint8, device=device),
                     wp.array(q, dtype=wp.vec3, device=device), out, width=width, height=height,
                     origin_x=ORIGIN[0], origin_y=ORIGIN[1], cell_size=CELL, max_range=max_range, device=device)
    return out.numpy().astype(np.float64)


@pytest.mark.parametrize("tiled,square,quadrants", [(False, True, False), (True, True, False), (False, False, False),
                                                    (False, True, True), (True, False, True)])
def test_march_matches_the_crossing_sort_reference_from_inside_and_outside_the_grid(tiled, square, quadrants, device):
    """The marched cast on brute-force fields (row-major or 8 x 8 tiled, square or d - 1 jumps, one
    symmetric field or four quadrant fields) over a sparse 45 x 37 grid, with origins up to 3 cells
    outside it: every range within one cell of the reference and at least 99 % equal to 1e-4 m."""
    rng = np.random.default_rng(11)
    occupied = rng.random((37, 45)) < 0.02
    occupied[0, :] = occupied[-1, :] = True
    h, w = occupied.shape
    if quadrants:
        layers = [ref.quadrant_field(occupied, sx, sy) for sx, sy in [(1, 1), (-1, 1), (1, -1), (-1, -1)]]
    else:
        layers = [ref.chessboard_field(occupied)]
    flat = np.concatenate([ref.tiled(f) if tiled else f.ravel() for f in layers])
    x = ORIGIN[0] + rng.uniform(-3.0, w + 3.0, 800) * CELL
    y = ORIGIN[1] + rng.uniform(-3.0, h + 3.0, 800) * CELL
    q = np.stack([x, y, rng.uniform(-np.pi, np.pi, 800)], -1).astype(np.float32)
    out = wp.zeros(len(q), dtype=wp.float32, device=device)
    rv.launch_cast_rays_marched(wp.array(flat, dtype=wp.uint8, device=device),
                                wp.array(q, dtype=wp.vec3, device=device), out, width=w, height=h, tiled=tiled, origin_x=ORIGIN[0], origin_y=ORIGIN[1],
                                cell_size=CELL, max_range=4.0, device=device, square=square, quadrants=quadrants)
    got = out.numpy().astype(np.float64)
    max_cells = float(np.float32(4.0) / np.float32(CELL))
    want = np.array([ref.cast(occupied, (a - ORIGIN[0]) / CELL, (b - ORIGIN[1]) / CELL, t, max_cells) * CELL
                     for a, b, t in q.astype(np.float64)])
    d = np.abs(got - want)
    assert d.max() <= CELL + 1e-5
    assert np.mean(d < 1e-4) >= 0.99
    np.testing.assert_allclose(got, _cast_dda(occupied, q, 4.0, device), atol=CELL + 1e-5)


@pytest.mark.parametrize("method", ["march", "march-exit", "march-exit-tiled", "two-level", "persistent", "interleave4",
                                    "march-quad", "persistent-quad"])
def test_variants_agree_with_the_float64_traversal(device, method):
    rng = np.random.default_rng(7)
    occ = _random_map(rng)
    cell, max_cells = 0.05, 40.0
    q = br.random_free_queries(occ, 3000, cell, rng)
    want = br.reference_cast(occ, q, cell, max_cells * cell)
    h, w = occ.shape
    if method.endswith("-quad"):
        field = br.quadrant_fields(occ).ravel()
    else:
        field = br.chessboard_distance(occ)
        field = br.tile_field(field) if method.endswith("tiled") else field.ravel()
    grid = wp.array(field, dtype=wp.uint8, device=device)
    qd = wp.array(q, dtype=wp.vec3, device=device)
    out = wp.full(len(q), np.nan, dtype=wp.float32, device=device)
    common = dict(width=w, height=h, origin_x=0.0, origin_y=0.0, cell_size=cell, max_range=max_cells * cell,
                  device=device)
    if method == "two-level":
        coarse = wp.array(br.block_field(occ).ravel(), dtype=wp.uint8, device=device)
        rv.launch_cast_rays_two_level(coarse, grid, qd, out, **common)
    elif method.startswith("persistent"):
        rv.launch_cast_rays_persistent(grid, qd, out, threads=37, quadrants=method.endswith("-quad"),
                                       **common)   # ~81 rays per thread
    elif method == "interleave4":
        rv.launch_cast_rays_interleaved(grid, qd, out, **common)
    else:
        rv.launch_cast_rays_marched(grid, qd, out, tiled=method.endswith("tiled"), square=method != "march",
                                    quadrants=method.endswith("-quad"), **common)
    got = out.numpy()
    assert not np.isnan(got).any()
    err = np.abs(got - want) / cell
    assert err.max() <= 1.0                      # every ray within one cell of exact traversal
    assert np.mean(err <= br.EXACT_CELLS) >= 0.99
    assert (want < max_cells * cell - 1e-6).mean() > 0.5   # the map is not all open space


@pytest.mark.parametrize("quadrants", [False, True])
def test_persistent_and_interleaved_give_the_one_ray_per_thread_results_bit_for_bit(device, quadrants):
    rng = np.random.default_rng(11)
    occ = _random_map(rng, 50, 70)
    flat = br.quadrant_fields(occ).ravel() if quadrants else br.chessboard_distance(occ).ravel()
    field = wp.array(flat, dtype=wp.uint8, device=device)
    q = br.random_free_queries(occ, 1000, 0.1, rng)
    q[:5, :2] = [[-1.0, 2.0], [8.0, -3.0], [100.0, 2.0], [3.0, 60.0], [-0.5, -0.5]]   # origins off the grid
    q[5:8, 2] = [0.0, np.pi / 2, np.float32(-np.pi)]                                 # axis-aligned rays
    qd = wp.array(q, dtype=wp.vec3, device=device)
    common = dict(width=70, height=50, origin_x=0.0, origin_y=0.0, cell_size=0.1, max_range=4.0, device=device)
    one = wp.full(len(q), np.nan, dtype=wp.float32, device=device)
    rv.launch_cast_rays_marched(field, qd, one, tiled=False, square=True, quadrants=quadrants, **common)
    for threads in (1, 13, 1000, 5000):
        many = wp.full(len(q), np.nan, dtype=wp.float32, device=device)
        rv.launch_cast_rays_persistent(field, qd, many, threads=threads, quadrants=quadrants, **common)
        np.testing.assert_array_equal(many.numpy(), one.numpy())
    if quadrants:
        return                                               # interleave4 reads one symmetric field
    for count in (len(q), len(q) - 1, len(q) - 3):          # a last thread with 4, 3 or 1 rays
        four = wp.full(count, np.nan, dtype=wp.float32, device=device)
        rv.launch_cast_rays_interleaved(field, qd[:count], four, **common)
        np.testing.assert_array_equal(four.numpy(), one.numpy()[:count])


def test_quadrant_fields_jump_farther_than_the_symmetric_field():
    """In a corridor the symmetric field is limited by the side walls, the quadrant fields only by
    the walls a ray moves towards: a ray along a 9-cell-wide corridor away from its end wall reads
    a larger distance in its quadrant layer."""
    occ = np.zeros((11, 60), bool)
    occ[0, :] = occ[-1, :] = True        # side walls
    occ[:, 0] = True                     # end wall behind the ray
    sym = br.chessboard_distance(occ)
    quad = br.quadrant_fields(occ)
    assert sym[5, 3] == 3                # the end wall 3 cells behind
    assert quad[0, 5, 3] == 5            # +x +y: only the upper wall, 5 cells up
    assert (quad[0] >= sym).all() and (quad[0] > sym).any()
