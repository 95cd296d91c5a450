"""kernels/magnetic.py: accumulation, neighbour fill, bilinear lookup and the likelihood vs NumPy."""

from __future__ import annotations

import numpy as np
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.magnetic import (launch_mag_accumulate, launch_mag_fill, launch_mag_fill_local,
                                           launch_mag_likelihood, launch_mag_lookup)

ORIGIN = (-1.0, -0.6)
CELL = 0.2
WM, HM = 14, 10
MAG_GEOMETRY = grid_geometry(WM, HM, ORIGIN[0], ORIGIN[1], CELL)


def i32(values, device="cpu"):
    return wp.array(np.asarray(values, np.int32), dtype=wp.int32, device=device)


def f32(values, device="cpu"):
    return wp.array(np.asarray(values, np.float32), dtype=wp.float32, device=device)


class MagMaps:
    """The magnetic state of a few runs on the device, as the engine holds it."""

    def __init__(self, runs, device="cpu"):
        self.device = device
        self.sum = wp.zeros((runs, HM, WM), dtype=wp.float32, device=device)
        self.count = wp.zeros((runs, HM, WM), dtype=wp.int32, device=device)
        self.fill = wp.array(np.full((runs, HM, WM), np.nan, np.float32), device=device)
        self.touched = wp.zeros(runs, dtype=wp.int32, device=device)

    def accumulate(self, estimate, mapping, reading, radius_cells, local=True):
        d = self.device
        launch_mag_accumulate(wp.array(np.asarray(estimate, np.float32), dtype=wp.vec3, device=d), i32(mapping, d),
                              i32(np.zeros((len(mapping), 1)), d), i32([0], d), f32([reading], d), self.sum,
                              self.count, self.touched, geometry=MAG_GEOMETRY, device=d)
        if local:
            launch_mag_fill_local(self.sum, self.count, self.touched, self.fill, fill_radius_cells=radius_cells,
                                  device=d)


def test_accumulation_mean_count_and_local_fill_follow_the_reference(device):
    """60 entries of two runs (one mapping only every other entry), poses partly off the grid and
    some NaN readings: sums, counts and the touched cell match NumPy, and the
    locally refreshed fill equals a full refill (and the NumPy fill) after every entry."""
    rng = np.random.default_rng(3)
    maps = MagMaps(2, device)
    radius = 2.5
    total = np.zeros((2, HM, WM))
    count = np.zeros((2, HM, WM), int)
    for e in range(60):
        est = np.stack([rng.uniform(ORIGIN[0] - 0.3, ORIGIN[0] + WM * CELL + 0.3, 2),
                        rng.uniform(ORIGIN[1] - 0.3, ORIGIN[1] + HM * CELL + 0.3, 2), np.zeros(2)], -1)
        mapping = [1, e % 2]
        b = np.nan if e % 13 == 5 else float(rng.uniform(20, 40))
        maps.accumulate(est, mapping, b, radius)
        touched = maps.touched.numpy()
        for run in range(2):
            ix = int(np.floor((np.float32(est[run, 0]) - np.float32(ORIGIN[0])) / np.float32(CELL)))
            iy = int(np.floor((np.float32(est[run, 1]) - np.float32(ORIGIN[1])) / np.float32(CELL)))
            ok = mapping[run] and not np.isnan(b) and 0 <= ix < WM and 0 <= iy < HM
            if ok:
                total[run, iy, ix] += np.float32(b)
                count[run, iy, ix] += 1
            assert touched[run] == (iy * WM + ix if ok else -1)
        np.testing.assert_array_equal(maps.count.numpy(), count)
        np.testing.assert_allclose(maps.sum.numpy(), total, rtol=1e-6)
        full = wp.empty_like(maps.fill)
        launch_mag_fill(maps.sum, maps.count, full, fill_radius_cells=radius, device=device)
        np.testing.assert_array_equal(maps.fill.numpy(), full.numpy())
    for run in range(2):
        np.testing.assert_allclose(full.numpy()[run], ref.mag_fill(total[run], count[run], radius), rtol=1e-5)
    assert count[1].sum() < count[0].sum()


def test_fill_reaches_exactly_the_cells_within_the_radius():
    """One known cell: unknown cells within the radius take its value, the others stay NaN."""
    maps = MagMaps(1)
    centre = (ORIGIN[0] + 6.5 * CELL, ORIGIN[1] + 4.5 * CELL, 0.0)
    maps.accumulate([centre], [1], 33.0, 2.0)
    fill = maps.fill.numpy()[0]
    iy, ix = np.mgrid[0:HM, 0:WM]
    inside = (ix - 6) ** 2 + (iy - 4) ** 2 <= 4
    np.testing.assert_allclose(fill[inside], 33.0, rtol=1e-6)
    assert np.all(np.isnan(fill[~inside]))
    assert inside.sum() == 13


def lookup(fill: np.ndarray, points: np.ndarray, device="cpu") -> np.ndarray:
    out = wp.zeros(points.shape[:2], dtype=wp.float32, device=device)
    launch_mag_lookup(wp.array(fill.astype(np.float32), device=device),
                      wp.array(points.astype(np.float32), dtype=wp.vec2, device=device), out,
                      geometry=MAG_GEOMETRY, device=device)
    return out.numpy().astype(np.float64)


def test_bilinear_lookup_matches_the_reference_with_unknown_corners(device):
    rng = np.random.default_rng(5)
    fill = rng.uniform(20, 40, (2, HM, WM))
    fill[1][rng.random((HM, WM)) < 0.3] = np.nan
    pts = np.stack([rng.uniform(ORIGIN[0] - 0.1, ORIGIN[0] + WM * CELL + 0.1, (2, 500)),
                    rng.uniform(ORIGIN[1] - 0.1, ORIGIN[1] + HM * CELL + 0.1, (2, 500))], -1)
    got = lookup(fill, pts, device)
    p32 = pts.astype(np.float32).astype(np.float64)
    want = np.array([[ref.bilinear(fill[r], (x - ORIGIN[0]) / CELL, (y - ORIGIN[1]) / CELL) for x, y in p32[r]]
                     for r in range(2)])
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=2e-6)
    assert np.isnan(want[1]).sum() > 0 and not np.isnan(want[0]).any()


def test_bilinear_lookup_reproduces_a_linear_field_between_cell_centres():
    iy, ix = np.mgrid[0:HM, 0:WM]
    xc, yc = ORIGIN[0] + (ix + 0.5) * CELL, ORIGIN[1] + (iy + 0.5) * CELL
    fill = (25.0 + 3.0 * xc - 2.0 * yc)[None]
    rng = np.random.default_rng(6)
    pts = np.stack([rng.uniform(xc.min(), xc.max(), 300), rng.uniform(yc.min(), yc.max(), 300)], -1)[None]
    np.testing.assert_allclose(lookup(fill, pts)[0], 25.0 + 3.0 * pts[0, :, 0] - 2.0 * pts[0, :, 1], atol=2e-5)


def likelihood(fill, unknown_score, particles, reading, *, sigma=1.5, scoring=None, n_active=None, device="cpu",
               relocalizing=None, reloc_temperature_scale=1.0):
    runs, n = particles.shape[:2]
    logw = wp.zeros((runs, n), dtype=wp.float32, device=device)
    extra = {} if relocalizing is None else {"relocalizing": i32(relocalizing, device),
                                             "reloc_temperature_scale": reloc_temperature_scale}
    launch_mag_likelihood(wp.array(particles.astype(np.float32), dtype=wp.vec3, device=device),
                          i32(np.full(runs, n) if n_active is None else n_active, device),
                          i32(np.ones(runs) if scoring is None else scoring, device), i32(np.zeros((runs, 1)), device),
                          i32([0], device), f32([reading], device), wp.array(fill.astype(np.float32), device=device),
                          logw, geometry=MAG_GEOMETRY, sigma=sigma,
                          unknown_score=unknown_score, device=device, **extra)
    return logw.numpy().astype(np.float64)


def test_gaussian_likelihood_where_known_and_a_position_free_score_where_unknown(device):
    rng = np.random.default_rng(8)
    fill = rng.uniform(25, 35, (2, HM, WM))
    fill[:, :, 7:] = np.nan                       # the east half is unknown
    particles = np.stack([rng.uniform(ORIGIN[0], ORIGIN[0] + WM * CELL, (2, 200)),
                          rng.uniform(ORIGIN[1], ORIGIN[1] + HM * CELL, (2, 200)), np.zeros((2, 200))], -1)
    b, sigma = 31.0, 1.5
    # where unknown: the configured score, the same for every unknown position
    got = likelihood(fill, -0.5, particles, b, sigma=sigma, device=device)
    p32 = particles.astype(np.float32).astype(np.float64)
    for run in range(2):
        m = np.array([ref.bilinear(fill[run], (x - ORIGIN[0]) / CELL, (y - ORIGIN[1]) / CELL) for x, y, _ in p32[run]])
        known = ~np.isnan(m)
        assert 20 < known.sum() < 180
        np.testing.assert_allclose(got[run, known], -0.5 * ((b - m[known]) / sigma) ** 2, rtol=1e-4, atol=1e-5)
        assert np.ptp(got[run, ~known]) == 0
        assert np.all(got[run, ~known] == np.float32(-0.5))


def test_missing_reading_inactive_slots_and_non_scoring_runs_score_zero():
    fill = np.full((2, HM, WM), 30.0)
    particles = np.zeros((2, 64, 3))
    particles[..., 0] = ORIGIN[0] + 1.0
    particles[..., 1] = ORIGIN[1] + 1.0
    assert np.all(likelihood(fill, -0.5, particles, np.nan) == 0)
    got = likelihood(fill, -0.5, particles, 33.0, scoring=[1, 0], n_active=[10, 64])
    np.testing.assert_allclose(got[0, :10], -0.5 * (3.0 / 1.5) ** 2, rtol=1e-6)
    assert np.all(got[0, 10:] == 0) and np.all(got[1] == 0)


def test_relocalising_runs_divide_both_scores_by_the_temperature_scale(device):
    rng = np.random.default_rng(9)
    fill = rng.uniform(25, 35, (3, HM, WM))
    fill[:, :, 9:] = np.nan
    particles = np.stack([rng.uniform(ORIGIN[0], ORIGIN[0] + WM * CELL, (3, 150)),
                          rng.uniform(ORIGIN[1], ORIGIN[1] + HM * CELL, (3, 150)), np.zeros((3, 150))], -1)
    plain = likelihood(fill, -0.5, particles, 30.0, device=device)
    got = likelihood(fill, -0.5, particles, 30.0, device=device, relocalizing=[0, 7, 1], reloc_temperature_scale=4.0)
    assert np.any(plain[1] == np.float32(-0.5)) and np.any(plain[1] < -1.0)   # both kinds of score occur
    np.testing.assert_array_equal(got[0], plain[0])              # a run that tracks is untempered
    np.testing.assert_allclose(got[1:], plain[1:] / 4.0, rtol=1e-6)
    # scale 1 leaves relocalising runs as they were
    same = likelihood(fill, -0.5, particles, 30.0, device=device, relocalizing=[1, 1, 1], reloc_temperature_scale=1.0)
    np.testing.assert_array_equal(same, plain)
