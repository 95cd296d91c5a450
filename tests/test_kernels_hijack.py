"""kernels/hijack.py (through launch_hijack_reset): the uniform reset over the mapped free space."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.hijack import launch_hijack_reset

ORIGIN = (-1.0, -2.0)
CELL = 0.1
W, H = 24, 18
BOX = (3, 2, 20, 15)          # known cells (min_ix, min_iy, max_ix, max_iy)


def reset(occupancy: np.ndarray, *, runs_reset=(1,), bbox=None, seeds=None, entry=5, hijack_count=2048,
          particle_count=64, reloc_iterations=7, tries=16, free_threshold=0.0, yaw_half_width=0.0,
          compass=np.nan, compass_offset=None, device="cpu"):
    runs = len(runs_reset)
    slots = max(hijack_count, particle_count)
    bbox = np.tile(BOX, (runs, 1)) if bbox is None else np.asarray(bbox)
    before = np.full((runs, slots, 3), 9.0, np.float32)
    particles = wp.array(before, dtype=wp.vec3, device=device)
    carry = wp.array(np.full((runs, slots), 3.0, np.float32), device=device)
    n_active = wp.array(np.full(runs, particle_count, np.int32), device=device)
    reloc_left = wp.zeros(runs, dtype=wp.int32, device=device)

    def i32(v):
        return wp.array(np.asarray(v, np.int32), dtype=wp.int32, device=device)

    launch_hijack_reset(i32(runs_reset), i32(bbox), i32(np.arange(runs) + 40 if seeds is None else seeds), i32([entry]),
                        wp.array(np.tile(occupancy.astype(np.float32).reshape(1, -1), (runs, 1)), device=device),
                        i32(np.zeros((runs, entry + 1))), wp.array(np.array([compass], np.float32), device=device),
                        wp.array(np.full(runs, np.nan, np.float32) if compass_offset is None
                                 else np.asarray(compass_offset, np.float32), device=device),
                        particles, carry, n_active, reloc_left,
                        geometry=grid_geometry(W, H, ORIGIN[0], ORIGIN[1], CELL), free_threshold=free_threshold, tries=tries,
                        yaw_half_width=yaw_half_width, hijack_count=hijack_count, particle_count=particle_count,
                        reloc_iterations=reloc_iterations, device=device)
    return particles.numpy().astype(np.float64), carry.numpy(), n_active.numpy(), reloc_left.numpy()


def box_bounds(bbox=BOX):
    f = np.float32
    x0, y0 = f(ORIGIN[0]) + f(bbox[0]) * f(CELL), f(ORIGIN[1]) + f(bbox[1]) * f(CELL)
    x1, y1 = f(ORIGIN[0]) + f(bbox[2] + 1) * f(CELL), f(ORIGIN[1]) + f(bbox[3] + 1) * f(CELL)
    return float(x0), float(y0), float(x1), float(y1)


def reference(occupancy, seed, entry, count, tries, free_threshold=0.0):
    """Rejection draws from the same uniforms: (x, y) redrawn until the cell is free, then the yaw."""
    x0, y0, x1, y1 = box_bounds()
    u = ref.uniforms(seed, entry, ref.PURPOSE_HIJACK, np.arange(count), 2 * tries + 1)
    out = np.zeros((count, 3))
    for p in range(count):
        k = 0
        for _ in range(tries):
            x = float(np.float32(x0) + np.float32(x1 - x0) * np.float32(u[p, k]))
            y = float(np.float32(y0) + np.float32(y1 - y0) * np.float32(u[p, k + 1]))
            k += 2
            ix = min(max(math.floor((x - ORIGIN[0]) / CELL), 0), W - 1)
            iy = min(max(math.floor((y - ORIGIN[1]) / CELL), 0), H - 1)
            if occupancy[iy, ix] < free_threshold:
                break
        out[p] = (x, y, min(-np.pi + 2 * np.pi * u[p, k], np.pi - 1e-6))
    return out


def walls(seed=0) -> np.ndarray:
    """Log-odds: the known box mostly free (-2), 35 % of its cells occupied (+2), unknown (0) outside."""
    rng = np.random.default_rng(seed)
    occ = np.zeros((H, W))
    box = occ[BOX[1]:BOX[3] + 1, BOX[0]:BOX[2] + 1]
    box[:] = np.where(rng.random(box.shape) < 0.35, 2.0, -2.0)
    return occ


def test_reset_matches_the_rejection_reference_for_the_same_uniforms(device):
    occ = walls()
    got, carry, n_active, reloc_left = reset(occ, runs_reset=(1, 1), hijack_count=512, device=device)
    for run in range(2):
        want = reference(occ, 40 + run, 5, 512, 16)
        np.testing.assert_allclose(got[run, :512, :2], want[:, :2], atol=1e-5)
        np.testing.assert_allclose(got[run, :512, 2], want[:, 2], atol=1e-5)
    assert not np.allclose(got[0, :512], got[1, :512])


def test_positions_and_yaw_are_uniform_over_a_free_box():
    """8192 particles over an all-free box: KS tests of x, y and yaw against their uniform ranges,
    alpha = 1e-3 each; every particle inside the box."""
    occ = np.zeros((H, W))
    occ[BOX[1]:BOX[3] + 1, BOX[0]:BOX[2] + 1] = -1.0
    n = 8192
    got = reset(occ, hijack_count=n)[0][0]
    x0, y0, x1, y1 = box_bounds()
    assert np.all((got[:, 0] >= x0) & (got[:, 0] < x1) & (got[:, 1] >= y0) & (got[:, 1] < y1))
    crit = ref.ks_critical(n, 1e-3)
    assert ref.ks_uniform(got[:, 0], x0, x1) < crit
    assert ref.ks_uniform(got[:, 1], y0, y1) < crit
    assert ref.ks_uniform(got[:, 2], -np.pi, np.pi) < crit


def test_particles_land_uniformly_on_the_free_cells_only():
    """With 35 % of the box occupied, every particle is in a free cell and the counts per free cell
    pass a chi-square test of uniformity (alpha = 1e-3, two-sided)."""
    occ = walls(1)
    n = 16384
    got = reset(occ, hijack_count=n)[0][0]
    ix = np.floor((got[:, 0] - ORIGIN[0]) / CELL).astype(int)
    iy = np.floor((got[:, 1] - ORIGIN[1]) / CELL).astype(int)
    assert np.all(occ[iy, ix] < 0)
    free = np.argwhere(occ < 0)
    counts = np.zeros((H, W))
    np.add.at(counts, (iy, ix), 1)
    c = counts[free[:, 0], free[:, 1]]
    e = n / len(free)
    chi2 = float(np.sum((c - e) ** 2 / e))
    assert ref.chi2_lower(len(free) - 1, 1e-3) < chi2 < ref.chi2_upper(len(free) - 1, 1e-3)


def test_the_larger_count_and_relocalisation_are_set_and_other_runs_untouched():
    occ = walls(2)
    got, carry, n_active, reloc_left = reset(occ, runs_reset=(1, 0), hijack_count=1024, particle_count=64,
                                             reloc_iterations=7)
    np.testing.assert_array_equal(n_active, [1024, 64])
    np.testing.assert_array_equal(reloc_left, [7, 0])
    assert np.all(carry[0] == 0) and np.all(carry[1] == 3.0)
    assert np.all(got[1] == 9.0)
    assert len({tuple(p) for p in got[0, :1024]}) == 1024


def test_nothing_mapped_restarts_at_the_origin_with_the_normal_count():
    got, carry, n_active, reloc_left = reset(np.zeros((H, W)), bbox=[[2**30, 2**30, -1, -1]], hijack_count=256,
                                             particle_count=64)
    assert np.all(got[0, :64] == 0) and n_active[0] == 64 and reloc_left[0] == 0


def test_with_a_compass_the_yaw_is_uniform_in_the_band_around_it():
    """Compass 1.0 rad, SLAM offset 0.4: yaw uniform in 0.6 +- 0.2 (KS, alpha = 1e-3)."""
    occ = np.zeros((H, W))
    occ[BOX[1]:BOX[3] + 1, BOX[0]:BOX[2] + 1] = -1.0
    n = 4096
    got = reset(occ, hijack_count=n, yaw_half_width=0.2, compass=1.0, compass_offset=[0.4])[0][0]
    assert np.all(np.abs(got[:, 2] - 0.6) <= 0.2 + 1e-6)
    assert ref.ks_uniform(got[:, 2], 0.4, 0.8) < ref.ks_critical(n, 1e-3)
