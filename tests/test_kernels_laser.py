"""kernels/laser.py (through launch_laser_score): the paper's beam count and the beam mixture vs NumPy."""

from __future__ import annotations

import numpy as np
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.laser import LASER_MODELS, launch_laser_score

ORIGIN = (-2.0, -1.5)
CELL = 0.1
W, H = 40, 30
BEAMS = 37
MAX_RANGE = 3.0
RANGE_MAX = 5.0
MIXTURE = dict(sigma_hit=0.1, lambda_short=0.5, z_hit=0.8, z_short=0.05, z_max=0.05, z_rand=0.1)


def world(seed=0):
    """Two runs' grids (walls of a box plus random clutter), particles near a true pose, a scan."""
    rng = np.random.default_rng(seed)
    grids = []
    for _ in range(2):
        g = rng.random((H, W)) < 0.04
        g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
        grids.append(g)
    angles = np.linspace(-np.pi / 2, np.pi / 2, BEAMS).astype(np.float32)
    truth = np.array([0.3, 0.2, 0.5])
    _, expected = ref.laser_terms(grids[0], ORIGIN, CELL, truth, np.full(BEAMS, 1.0), angles, beam_stride=1,
                                  max_range=RANGE_MAX, range_max=RANGE_MAX + 1)
    scan = expected + rng.normal(0, 0.05, BEAMS)
    scan[3] = np.nan                      # dropout
    scan[5] = RANGE_MAX + 0.5             # no return (>= the sensor's range_max)
    scan[8] = 4.0                         # a real return beyond the cast range: counts as R
    particles = np.stack([truth + np.concatenate([rng.normal(0, 0.15, (64, 2)), rng.normal(0, 0.1, (64, 1))], 1)
                          for _ in range(2)]).astype(np.float32)
    return grids, angles, scan, particles


def score(grids, angles, scan, particles, *, model, temperature, beam_stride=1, tolerance=0.15, n_active=(64, 64),
          scoring=(1, 1), relocalizing=(0, 0), reloc_temperature_scale=3.0, reloc_tolerance=None, origin=ORIGIN,
          device="cpu"):
    runs, n = particles.shape[:2]
    height, width = grids[0].shape
    logw = wp.zeros((runs, n), dtype=wp.float32, device=device)

    def i32(v):
        return wp.array(np.asarray(v, np.int32), dtype=wp.int32, device=device)

    grid = np.stack([g.ravel() for g in grids]).astype(np.uint8)          # a map a row
    ranges = np.stack([np.zeros(BEAMS), scan]).astype(np.float32)
    launch_laser_score(wp.array(particles, dtype=wp.vec3, device=device), i32(n_active), i32(scoring),
                       wp.array(grid, dtype=wp.uint8, device=device), wp.zeros((runs, n), dtype=wp.int32, device=device),
                       wp.array(ranges, dtype=wp.float32, device=device),
                       wp.array(angles, dtype=wp.float32, device=device), i32(np.ones((runs, 1))), i32([0]),
                       i32(relocalizing), logw, reloc_temperature_scale=reloc_temperature_scale,
                       reloc_tolerance=tolerance if reloc_tolerance is None else reloc_tolerance,
                       geometry=grid_geometry(width, height, origin[0], origin[1], CELL), beam_stride=beam_stride,
                       max_range=MAX_RANGE, range_max=RANGE_MAX, model=LASER_MODELS[model], tolerance=tolerance,
                       temperature=temperature, device=device, **MIXTURE)
    return logw.numpy().astype(np.float64)


def reference(grids, angles, scan, particles, *, model, temperature, beam_stride=1, tolerance=0.15):
    """Reference log-weights and a mask of particles with no beam within 1e-4 of a decision edge."""
    out = np.zeros(particles.shape[:2])
    clear = np.ones(particles.shape[:2], bool)
    for run in range(particles.shape[0]):
        for p, pose in enumerate(particles[run].astype(np.float64)):
            z, e = ref.laser_terms(grids[run], ORIGIN, CELL, pose, scan.astype(np.float32), angles,
                                   beam_stride=beam_stride, max_range=MAX_RANGE, range_max=RANGE_MAX)
            if model == "count":
                out[run, p] = ref.count_score(z, e, tolerance, temperature)
                clear[run, p] = not np.any(np.abs(np.abs(e - z) - tolerance) < 1e-4)
            else:
                out[run, p] = ref.beam_score(z, e, max_range=MAX_RANGE, temperature=temperature, **MIXTURE)
                clear[run, p] = not np.any(np.abs(e - z) < 1e-4)
    return out, clear


def test_count_score_matches_the_reference_per_run_grid(device):
    grids, angles, scan, particles = world()
    for stride in (1, 3):
        got = score(grids, angles, scan, particles, model="count", temperature=1.5, beam_stride=stride, device=device)
        want, clear = reference(grids, angles, scan, particles, model="count", temperature=1.5, beam_stride=stride)
        assert clear.mean() > 0.9
        np.testing.assert_allclose(got[clear], want[clear], rtol=1e-6)
        # the counts are integers over the temperature and vary between particles
        counts = got * 1.5
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-4)
        assert np.ptp(counts) >= 3
    # the two runs see different grids
    assert not np.array_equal(got[0], got[1])


def test_beam_stride_scores_every_nth_beam_only():
    grids, angles, scan, particles = world(1)
    full = score(grids, angles, scan, particles, model="count", temperature=1.0)
    sub = score(grids, angles, scan, particles, model="count", temperature=1.0, beam_stride=4)
    scored = len(range(0, BEAMS, 4)) - sum(np.isnan(scan[b]) for b in range(0, BEAMS, 4))
    assert np.all(sub <= scored) and np.all(sub <= full)
    # with a 100 m tolerance every scored beam matches: counts equal the scored-beam counts
    assert np.all(score(grids, angles, scan, particles, model="count", temperature=1.0, beam_stride=4,
                        tolerance=100.0) == scored)
    assert np.all(score(grids, angles, scan, particles, model="count", temperature=1.0,
                        tolerance=100.0) == BEAMS - 1)


def test_beam_mixture_matches_the_reference(device):
    grids, angles, scan, particles = world(2)
    got = score(grids, angles, scan, particles, model="beam", temperature=4.0, device=device)
    want, clear = reference(grids, angles, scan, particles, model="beam", temperature=4.0)
    assert clear.mean() > 0.9
    np.testing.assert_allclose(got[clear], want[clear], rtol=2e-4, atol=2e-3)
    # the particle nearest the truth scores among the best under both models
    d = np.hypot(particles[0, :, 0] - 0.3, particles[0, :, 1] - 0.2) + np.abs(particles[0, :, 2] - 0.5)
    assert np.argsort(-got[0]).tolist().index(int(np.argmin(d))) < 16


def test_temperature_divides_the_log_weight():
    grids, angles, scan, particles = world(3)
    for model, t in (("count", 1.5), ("beam", 4.0)):
        one = score(grids, angles, scan, particles, model=model, temperature=1.0)
        np.testing.assert_allclose(score(grids, angles, scan, particles, model=model, temperature=t), one / t,
                                   rtol=1e-6, atol=1e-6)


def test_relocalizing_runs_score_at_the_scaled_temperature_and_tolerance():
    grids, angles, scan, particles = world(5)
    mapping = score(grids, angles, scan, particles, model="count", temperature=1.5)
    got = score(grids, angles, scan, particles, model="count", temperature=1.5, relocalizing=(0, 1),
                reloc_temperature_scale=3.0)
    np.testing.assert_array_equal(got[0], mapping[0])
    np.testing.assert_allclose(got[1], mapping[1] / 3.0, rtol=1e-6)
    # and match within the relocalisation tolerance: 100 m lets every scored beam match
    wide = score(grids, angles, scan, particles, model="count", temperature=1.0, relocalizing=(0, 1),
                 reloc_temperature_scale=1.0, reloc_tolerance=100.0)
    np.testing.assert_array_equal(wide[0], score(grids, angles, scan, particles, model="count", temperature=1.0)[0])
    assert np.all(wide[1] == BEAMS - 1)


def test_inactive_slots_and_runs_not_scoring_get_zero():
    grids, angles, scan, particles = world(4)
    got = score(grids, angles, scan, particles, model="count", temperature=1.0, n_active=(10, 64), scoring=(1, 0))
    assert np.all(got[0, 10:] == 0) and np.all(got[1] == 0) and np.all(got[0, :10] > 0)


def test_a_map_rotated_with_the_robot_gives_the_same_scores():
    """A square 36 x 36 grid centred on the origin, rotated by 90 degrees together with every
    particle ((x, y, yaw) -> (-y, x, yaw + pi/2)): the count scores agree for at least 97 % of the
    particles and by one beam elsewhere (a beam within float32 rounding of the tolerance edge);
    the beam-mixture scores agree to 1e-3 for at least 97 % (measured: all 128 counts equal, every
    mixture score within 7e-4; without rotating the grid 5 % and 0 % agree)."""
    n, origin = 36, (-1.8, -1.8)
    rng = np.random.default_rng(9)
    g = rng.random((n, n)) < 0.05
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = True
    grids = [g, np.rot90(g, -1)]
    angles = np.linspace(-np.pi / 2, np.pi / 2, BEAMS).astype(np.float32)
    truth = np.array([0.2, -0.3, 0.4])
    _, expected = ref.laser_terms(g, origin, CELL, truth, np.full(BEAMS, 1.0), angles, beam_stride=1,
                                  max_range=MAX_RANGE, range_max=RANGE_MAX + 1)
    scan = expected + rng.normal(0, 0.05, BEAMS)
    p = truth + np.concatenate([rng.normal(0, 0.2, (128, 2)), rng.normal(0, 0.1, (128, 1))], 1)
    rotated = np.stack([-p[:, 1], p[:, 0], p[:, 2] + np.pi / 2], -1)
    particles = np.stack([p, rotated]).astype(np.float32)
    for model, temperature in (("count", 1.0), ("beam", 1.0)):
        got = score(grids, angles, scan, particles, model=model, temperature=temperature, n_active=(128, 128),
                    origin=origin)
        d = np.abs(got[0] - got[1])
        if model == "count":
            assert np.mean(d == 0) >= 0.97 and d.max() <= 1
        else:
            assert np.mean(d < 1e-3) >= 0.97
        assert np.ptp(got[0]) > 1


def test_count_with_the_cast_stopped_past_the_reading_equals_the_full_cast_bit_for_bit():
    """The count model stops each cast one cell past ``measured + tolerance``: on a cloud spread over
    the whole grid (a relocalising cloud, whose rays mostly pass where the scan saw a wall) the
    counts equal those of full casts to the maximum range (``launch_cast_rays``, the same
    :func:`cast_ray`), with the kernel's float32 decision ``|min(cast, R) - z| < tolerance``
    redone in NumPy; for scans of the whole range of readings, no-returns included."""
    from magslam_warp.kernels.raycast import launch_cast_rays
    grids, angles, _, _ = world(6)
    rng = np.random.default_rng(6)
    n = 64
    particles = np.stack([np.column_stack([rng.uniform(ORIGIN[0], ORIGIN[0] + W * CELL, n),
                                           rng.uniform(ORIGIN[1], ORIGIN[1] + H * CELL, n),
                                           rng.uniform(-np.pi, np.pi, n)]) for _ in range(2)]).astype(np.float32)
    scan = rng.uniform(0.05, MAX_RANGE + 0.3, BEAMS).astype(np.float32)
    scan[[2, 9]] = RANGE_MAX + 0.5         # no returns: counted as R, never stopped early
    tol = np.float32(0.15)
    got = score(grids, angles, scan, particles, model="count", temperature=1.0, tolerance=float(tol))
    z = np.where(scan >= RANGE_MAX, np.float32(MAX_RANGE), np.minimum(scan, np.float32(MAX_RANGE)))
    stopped = 0
    for run in range(2):
        yaw = particles[run, :, 2:3] + angles[None, :]                     # float32, as the kernel adds them
        queries = np.stack([np.repeat(particles[run, :, 0], BEAMS), np.repeat(particles[run, :, 1], BEAMS),
                            yaw.ravel()], 1).astype(np.float32)
        out = wp.zeros(len(queries), dtype=wp.float32, device="cpu")
        launch_cast_rays(wp.array(grids[run].ravel().astype(np.uint8), dtype=wp.uint8, device="cpu"),
                         wp.array(queries, dtype=wp.vec3, device="cpu"), out, width=W, height=H,
                         origin_x=ORIGIN[0], origin_y=ORIGIN[1], cell_size=CELL, max_range=MAX_RANGE, device="cpu")
        expected = np.minimum(out.numpy().reshape(n, BEAMS), np.float32(MAX_RANGE))
        want = (np.abs(expected - z[None, :]) < tol).sum(axis=1)
        np.testing.assert_array_equal(got[run], want)
        stopped += int(np.sum(expected > z[None, :] + tol + np.float32(CELL)))
    assert stopped > 0.1 * 2 * n * BEAMS            # casts that end early: the case under test
