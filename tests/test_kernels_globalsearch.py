"""kernels/globalsearch.py through engine.reloc_search.GlobalSearch: the global search at a hijack's
reappearance on tiny synthetic maps (CPU): the distance field and the level 1 bounds against NumPy,
a known pose found in a room with a distinctive feature, a look-alike ranked equal, the magnetic
term breaking the tie in laser + magnetic mode, and a deterministic, batch-independent seeding."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.grid import GridSpec
from magslam_warp.engine.reloc_search import GlobalSearch
from magslam_warp.kernels.globalsearch import FAR
from magslam_warp.kernels.scanmatch import scan_match_params

CELL = 0.1
ROOM_W, ROOM_H = 60, 40            # cells of one room, walls included
BEAMS = np.linspace(-np.pi / 2, np.pi / 2, 91).astype(np.float32)
RANGE_MAX = 20.0
HIJACK = 256


def room(twins: int = 1) -> np.ndarray:
    """Log-odds of ``twins`` identical rooms side by side: walls +4, inside -4, with a block in one
    corner and a pillar (the room looks different from every side and turned)."""
    occ = np.zeros((ROOM_H, ROOM_W * twins), np.float32)
    for t in range(twins):
        r = occ[:, t * ROOM_W:(t + 1) * ROOM_W]
        r[1:-1, 1:-1] = -4.0
        r[0, :] = r[-1, :] = r[:, 0] = r[:, -1] = 4.0
        r[1:12, 1:18] = 4.0          # the block
        r[28:31, 40:43] = 4.0        # the pillar
    return occ


def scan_from(occ: np.ndarray, pose, origin=(0.0, 0.0)) -> np.ndarray:
    """Ranges [m] of BEAMS from ``pose`` by marching 1 cm steps to the first occupied cell."""
    out = np.full(BEAMS.size, RANGE_MAX, np.float32)
    for b, a in enumerate(BEAMS):
        ca, sa = np.cos(pose[2] + a), np.sin(pose[2] + a)
        for r in np.arange(0.0, 8.0, 0.01):
            ix = int(np.floor((pose[0] + r * ca - origin[0]) / CELL))
            iy = int(np.floor((pose[1] + r * sa - origin[1]) / CELL))
            if not (0 <= ix < occ.shape[1] and 0 <= iy < occ.shape[0]) or occ[iy, ix] > 0:
                out[b] = r
                break
    return out


def config(scan_match: bool, **kw) -> FilterConfig:
    base = dict(particle_count=8, hijack_particle_count=HIJACK, reloc_global_search=True, reloc_search_candidates=16,
                compass_error=0.0)
    if scan_match:
        base.update(proposal="scanmatch", map_design="particle")
    base.update(kw)
    return FilterConfig(**base)


def search(occ: np.ndarray, ranges: np.ndarray, *, scan_match: bool, runs: int = 1, seeds=None, mag=None,
           reading=np.nan, mag_on=0, device="cpu", **kw):
    """Run the search over ``runs`` copies of one map and scan; returns (search, particles)."""
    c = config(scan_match, **kw)
    h, w = occ.shape
    grid = GridSpec(0.0, 0.0, CELL, w, h)
    mag_grid = GridSpec(0.0, 0.0, 2 * CELL, (w + 1) // 2, (h + 1) // 2)
    mag = np.full((mag_grid.height, mag_grid.width), np.nan, np.float32) if mag is None else mag
    occupied = np.argwhere(occ != 0)
    box = [occupied[:, 1].min(), occupied[:, 0].min(), occupied[:, 1].max(), occupied[:, 0].max()]
    match = scan_match_params(occupied_threshold=0.0, usable_range=RANGE_MAX, range_min=0.05, range_max=RANGE_MAX)
    gs = GlobalSearch(c, grid, mag_grid, runs, scan_match=scan_match, match_params=match, cast_range=8.0,
                      beams=BEAMS.size, range_min=0.05, range_max=RANGE_MAX, laser_offset=0.0, device=device)

    def arr(a, dtype=None):
        return wp.array(np.asarray(a), dtype=dtype, device=device)

    seeds = np.arange(runs) + 7 if seeds is None else np.asarray(seeds)
    state = SimpleNamespace(
        occupancy=arr(np.tile(occ.reshape(1, -1), (runs, 1)), wp.float32), bbox=arr(np.tile(box, (runs, 1)), wp.int32),
        map_slot=arr(np.zeros(runs, np.int32), wp.int32), laser_on=arr(np.ones(runs, np.int32), wp.int32),
        mag_on=arr(np.full(runs, mag_on, np.int32), wp.int32),
        mag_fill=arr(np.tile(mag[None], (runs, 1, 1)), wp.float32),
        cast=arr(np.tile((occ > 0).astype(np.uint8).reshape(1, -1), (runs, 1)), wp.uint8),
        n_active=arr(np.full(runs, HIJACK, np.int32), wp.int32),
        particles=arr(np.full((runs, HIJACK, 3), 99.0, np.float32), wp.vec3), entry=arr([0], wp.int32))
    static = SimpleNamespace(schedule=arr(np.zeros((runs, 1), np.int32), wp.int32),
                             seeds=arr(seeds.astype(np.int32), wp.int32),
                             compass_offset=arr(np.full(runs, np.nan, np.float32), wp.float32))
    data = SimpleNamespace(ranges=arr(ranges[None].astype(np.float32), wp.float32), beam_angles=arr(BEAMS, wp.float32),
                           mag_planar=arr(np.array([reading], np.float32), wp.float32),
                           compass=arr(np.array([np.nan], np.float32), wp.float32))
    gs.run(arr(np.ones(runs, np.int32), wp.int32), state, static, data, maps_per_run=1)
    return gs, state.particles.numpy().astype(np.float64)


def off(a, b):
    return np.hypot(a[0] - b[0], a[1] - b[1]), abs((a[2] - b[2] + np.pi) % (2 * np.pi) - np.pi)


TRUE = (4.02, 2.47, 2.2)           # inside the room, facing the block and the near walls


def test_the_distance_field_is_the_nearest_occupied_cell_within_the_radius():
    occ = room()
    gs, _ = search(occ, scan_from(occ, TRUE), scan_match=False)
    radius = gs.params.field_radius
    field = gs.field.numpy()[0].reshape(occ.shape)
    iy, ix = np.mgrid[0:occ.shape[0], 0:occ.shape[1]]
    hits = np.argwhere(occ > 0)
    d2 = ((iy.ravel()[:, None] - hits[None, :, 0]) ** 2 + (ix.ravel()[:, None] - hits[None, :, 1]) ** 2).min(1)
    want = np.where(d2 <= radius * radius, d2, int(FAR)).reshape(occ.shape)
    np.testing.assert_array_equal(field, want)


def bounds_reference(gs, occ, ranges):
    """Level 1 in NumPy: each free position's best yaw box bound (count model, no magnetic term)."""
    p = gs.params
    field = gs.field.numpy()[0].reshape(occ.shape).astype(np.float64)
    cols = gs.columns
    out = np.full(gs.bound.shape[1], -1e30)
    slack0 = 0.5 * np.sqrt(2.0) * (p.stride + 1) * CELL
    yaws = -np.pi + (np.arange(int(np.ceil(2 * np.pi / p.yaw_step - 1e-6))) + 0.5) * p.yaw_step
    beams = np.arange(0, BEAMS.size, p.level1_stride)
    z = ranges[beams].astype(np.float64)
    used = (z >= p.range_min) & (z < p.max_range) & (z < p.range_max)
    for q in range(out.size):
        ix, iy = (q % cols) * p.stride + p.stride // 2, (q // cols) * p.stride + p.stride // 2
        if ix >= occ.shape[1] or iy >= occ.shape[0] or not occ[iy, ix] < p.free_threshold:
            continue
        x, y = (ix + 0.5) * CELL, (iy + 0.5) * CELL
        a = yaws[:, None] + BEAMS[beams][None, :]
        ex = np.floor((x + z * np.cos(a)) / CELL).astype(int)
        ey = np.floor((y + z * np.sin(a)) / CELL).astype(int)
        inside = (ex >= 0) & (ey >= 0) & (ex < occ.shape[1]) & (ey < occ.shape[0])
        v = np.where(inside, field[np.clip(ey, 0, occ.shape[0] - 1), np.clip(ex, 0, occ.shape[1] - 1)], FAR)
        d = np.where(v == FAR, 1e30, np.sqrt(v) * CELL)
        e = np.maximum(0.0, d - (slack0 + z * np.sin(0.5 * p.yaw_step)))
        hit = (e < p.match_radius) & used
        out[q] = (hit.sum(1) * p.level1_weight / p.laser_temperature).max()
    return out


def test_level_one_bounds_match_a_numpy_reference():
    occ = room()
    ranges = scan_from(occ, TRUE)
    gs, _ = search(occ, ranges, scan_match=False)
    got, want = gs.bound.numpy()[0].astype(np.float64), bounds_reference(gs, occ, ranges)
    np.testing.assert_array_equal(got <= -1e29, want <= -1e29)
    scored = want > -1e29
    assert scored.sum() > 100
    # float32 trig can move an end point across a cell edge: one beam in a count
    beam = gs.params.level1_weight / gs.params.laser_temperature
    assert np.abs(got[scored] - want[scored]).max() <= beam + 1e-4
    assert np.mean(np.abs(got[scored] - want[scored]) < 1e-4) > 0.95


@pytest.mark.parametrize("scan_match", [False, True])
def test_the_search_finds_a_known_pose_in_a_room_with_a_distinctive_feature(scan_match):
    occ = room()
    gs, particles = search(occ, scan_from(occ, TRUE), scan_match=scan_match)
    best = gs.candidates()[0][0]
    d, dyaw = off(best, TRUE)
    assert d < 0.1 and dyaw < 0.04
    # the cloud: (1 - 0.1) of it on the candidates, the rest left as the uniform reset put it
    seeded = HIJACK - int(np.floor(0.1 * HIJACK))
    assert np.all(particles[0, seeded:] == 99.0)
    near = [off(q, TRUE) for q in particles[0, :seeded:gs.candidate_count.numpy()[0]]]
    assert all(a < 0.15 and b < 0.04 for a, b in near)


def test_a_look_alike_place_ranks_equal():
    occ = room(2)
    twin = (TRUE[0] + ROOM_W * CELL, TRUE[1], TRUE[2])
    gs, _ = search(occ, scan_from(occ, TRUE), scan_match=False)
    poses, scores = gs.candidates()[0], gs.candidate_scores()[0]
    assert off(poses[0], TRUE)[0] < 0.1 or off(poses[0], twin)[0] < 0.1
    both = sorted([off(poses[0], TRUE)[0], off(poses[1], TRUE)[0]])
    assert both[0] < 0.1 and abs(both[1] - ROOM_W * CELL) < 0.1
    assert scores[0] == scores[1]


def test_the_magnetic_term_breaks_the_tie_in_laser_and_magnetic_mode():
    occ = room(2)
    twin = (TRUE[0] + ROOM_W * CELL, TRUE[1], TRUE[2])
    mag = np.full(((ROOM_H + 1) // 2, ROOM_W), 41.0, np.float32)
    mag[:, :ROOM_W // 2] = 40.0                 # the first room's field: the reading's
    laser, _ = search(occ, scan_from(occ, TRUE), scan_match=False, mag=mag, reading=40.0, mag_on=0)
    both, _ = search(occ, scan_from(occ, TRUE), scan_match=False, mag=mag, reading=40.0, mag_on=1)
    lposes, lscores = laser.candidates()[0], laser.candidate_scores()[0]
    assert lscores[0] == lscores[1] and {off(lposes[0], TRUE)[0] < 0.1, off(lposes[1], twin)[0] < 0.1} == {True}
    poses, scores = both.candidates()[0], both.candidate_scores()[0]
    assert off(poses[0], TRUE)[0] < 0.1
    # the magnetic term is the filter's, -0.5 ((41 - 40) / sigma)^2 = -0.5 in the second room and 0 in
    # the first: the best score is the laser's, and the look-alike room's best is 0.5 below it
    np.testing.assert_allclose(scores[0], lscores[0], rtol=1e-6)
    in_twin = poses[:, 0] > ROOM_W * CELL
    assert in_twin.any()
    assert scores[in_twin].max() <= lscores[0] - 0.5 + 1e-5


def test_the_seeded_cloud_is_deterministic_and_independent_of_the_batch():
    occ = room()
    ranges = scan_from(occ, TRUE)
    _, a = search(occ, ranges, scan_match=True, seeds=[5])
    _, b = search(occ, ranges, scan_match=True, seeds=[5])
    np.testing.assert_array_equal(a, b)
    _, batch = search(occ, ranges, scan_match=True, runs=3, seeds=[9, 5, 11])
    np.testing.assert_array_equal(batch[1], a[0])
    assert not np.array_equal(batch[0], batch[1])


def test_bad_search_settings_are_refused():
    from magslam_warp.errors import MagslamError
    with pytest.raises(MagslamError, match="reloc_search_uniform"):
        FilterConfig(reloc_search_uniform=1.5)
    with pytest.raises(MagslamError, match="reloc_global_search"):
        FilterConfig(reloc_global_search=True, laser_model="beam")
