"""kernels/mapping.py: log-odds occupancy update along every beam, cell for cell against NumPy."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

import kernel_refs as ref
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.mapping import launch_scan_update, mark_words
from magslam_warp.writers.replay import OccupancyReplay, ReplayConfig
from magslam_warp.engine.grid import GridSpec

ORIGIN = (-2.0, -1.5)
CELL = 0.1
W, H = 40, 30
ODDS = dict(log_odds_occupied=0.85, log_odds_free=-0.4, log_odds_min=-1.0, log_odds_max=1.5)
SENSOR = dict(range_min=0.05, range_max=3.0, free_clear_limit=1.2)


class Maps:
    """Occupancy state of a few runs, flat as the engine holds it."""

    def __init__(self, runs, device="cpu", cast=True):
        self.runs, self.device = runs, device
        self.occupancy = wp.zeros((runs, H * W), dtype=wp.float32, device=device)
        self.cast = wp.zeros((runs, H * W) if cast else (1, 1), dtype=wp.uint8, device=device)
        self.mark = wp.zeros((runs, mark_words(H * W)), dtype=wp.int32, device=device)
        self.bbox = wp.array(np.tile([[2**30, 2**30, -1, -1]], (runs, 1)).astype(np.int32), dtype=wp.int32,
                             device=device)

    def update(self, poses, scan, angles, mapping=None, beam_stride=1, threshold=0.0, since=None, clock=None):
        """Map one scan per run: ``scan`` is one row for every run, or one row per run (runs, beams);
        with ``since`` (flat uint16) and ``clock`` (per run) the walls' ages are stamped."""
        d = self.device
        ages = {} if since is None else dict(since=since, clock=wp.array(np.asarray(clock, np.int32), dtype=wp.int32,
                                                                           device=d))
        rows = np.atleast_2d(np.asarray(scan, np.float32))
        schedule = np.arange(self.runs) if rows.shape[0] == self.runs else np.zeros(self.runs)
        launch_scan_update(wp.array(np.asarray(poses, np.float32), dtype=wp.vec3, device=d),
                           wp.array(np.asarray(np.ones(self.runs) if mapping is None else mapping, np.int32),
                                    dtype=wp.int32, device=d),
                           wp.array(schedule.astype(np.int32).reshape(-1, 1), dtype=wp.int32, device=d),
                           wp.zeros(1, dtype=wp.int32, device=d), wp.array(rows, dtype=wp.float32, device=d),
                           wp.array(np.asarray(angles, np.float32), dtype=wp.float32, device=d), self.mark,
                           self.occupancy, self.cast, self.bbox, beam_stride=beam_stride,
                           geometry=grid_geometry(W, H, ORIGIN[0], ORIGIN[1], CELL), threshold=threshold, device=d,
                           **SENSOR, **ODDS, **ages)

    def log_odds(self):
        return self.occupancy.numpy().reshape(self.runs, H, W).astype(np.float64)


def marks_ref(pose, scan, angles, beam_stride=1, log_odds=None, threshold=0.0):
    """Reference marks of one scan on the map ``log_odds`` (H, W) as it was before it (default empty)."""
    return ref.scan_marks(W, H, ORIGIN, CELL, np.asarray(pose, np.float32).astype(np.float64),
                          np.asarray(scan, np.float32), angles, beam_stride=beam_stride,
                          log_odds=np.zeros((H, W)) if log_odds is None else log_odds,
                          occupied_threshold=threshold, **SENSOR)


def clear_of_grid_lines(pose, angles, scan, margin=2e-3):
    """Nudge returns whose end point lies within ``margin`` cells of a grid line (float32 vs float64)."""
    scan = scan.copy()
    p = np.asarray(pose, np.float32).astype(np.float64)
    for b, z in enumerate(scan):
        for _ in range(20):
            if not (SENSOR["range_min"] <= z < SENSOR["range_max"]):
                break
            a = float(np.float32(p[2]) + np.float32(angles[b]))
            ex, ey = (p[0] - ORIGIN[0] + z * math.cos(a)) / CELL, (p[1] - ORIGIN[1] + z * math.sin(a)) / CELL
            if min(abs(ex - round(ex)), abs(ey - round(ey))) > margin:
                break
            z += 0.0037
        scan[b] = z
    return scan


def test_three_scans_of_two_runs_match_the_reference_cell_for_cell(device):
    """Random poses (one partly outside the grid) and scans mixing returns, no-returns, NaN and
    short readings; three scans so the clamps at -1 and 1.5 are reached. Log-odds, the cast grid
    (log-odds > 0) and the known-cell box match NumPy exactly; the marks are cleared again. Some
    no-return beams of the later scans run into cells mapped occupied by the earlier ones (the
    reference marks differ from those on an empty map), so the stop is exercised too."""
    rng = np.random.default_rng(0)
    angles = np.linspace(-np.pi, np.pi, 73, endpoint=False).astype(np.float32)
    maps = Maps(2, device)
    want = np.zeros((2, H, W))
    touched = np.zeros((2, H, W), bool)
    stopped = 0
    for scan_no in range(3):
        poses = np.array([[rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)],
                          [1.6, 1.2, rng.uniform(-np.pi, np.pi)]])
        scans = []
        for r in range(2):
            scan = rng.uniform(0.2, 2.5, angles.size)
            scan[rng.random(angles.size) < 0.15] = 3.5          # no return
            scan[rng.random(angles.size) < 0.05] = np.nan
            scan[rng.random(angles.size) < 0.05] = 0.01         # under range_min
            scans.append(clear_of_grid_lines(poses[r], angles, scan))
        maps.update(poses, np.stack(scans), angles)
        for r in range(2):
            marks = marks_ref(poses[r], scans[r], angles, log_odds=want[r])
            stopped += np.count_nonzero(marks != marks_ref(poses[r], scans[r], angles))
            want[r] = ref.apply_marks(want[r], marks, occupied=0.85, free=-0.4, lo=-1.0, hi=1.5)
            touched[r] |= marks > 0
        np.testing.assert_allclose(maps.log_odds(), want, atol=1e-6, err_msg=f"scan {scan_no}")
    assert np.any(want == 1.5) and np.any(want == -1.0) and stopped > 0
    np.testing.assert_array_equal(maps.cast.numpy().reshape(2, H, W), (want > 0).astype(np.uint8))
    assert np.all(maps.mark.numpy() == 0)
    for r in range(2):
        iy, ix = np.nonzero(touched[r])
        np.testing.assert_array_equal(maps.bbox.numpy()[r], [ix.min(), iy.min(), ix.max(), iy.max()])


def test_a_return_frees_the_cells_up_to_the_hit_and_occupies_the_hit_cell():
    """One beam along +x from the centre of cell (5, 10), return at 1.23 m: cells 5..17 free, 17
    holds the end point (x = 5.5 + 12.3 = 17.8 cells) and is occupied; nothing beyond."""
    maps = Maps(1)
    pose = (ORIGIN[0] + 5.5 * CELL, ORIGIN[1] + 10.5 * CELL, 0.0)
    maps.update([pose], [1.23], [0.0])
    l = maps.log_odds()[0]
    np.testing.assert_allclose(l[10, 5:17], -0.4, rtol=1e-6)
    np.testing.assert_allclose(l[10, 17], 0.85, rtol=1e-6)
    assert np.count_nonzero(l) == 13


def test_a_no_return_clears_only_up_to_the_limit():
    """No return (3.5 m >= range_max): cells whose entry distance is below 1.2 m are freed, i.e.
    cells 5..17 from x = 5.5 cells (cell 17 is entered at 11.5 cells, cell 18 at 12.5); nothing is
    occupied."""
    maps = Maps(1)
    pose = (ORIGIN[0] + 5.5 * CELL, ORIGIN[1] + 10.5 * CELL, 0.0)
    maps.update([pose], [3.5], [0.0])
    l = maps.log_odds()[0]
    np.testing.assert_allclose(l[10, 5:18], -0.4, rtol=1e-6)
    assert np.count_nonzero(l) == 13 and l.max() == 0


def test_a_no_return_does_not_clear_behind_a_mapped_wall():
    """A return at 0.73 m along +x from x = 5.5 cells maps cell 12 occupied (0.85 > 0). A no-return
    along the same line then frees cells 5..11 again but stops at the wall: cell 12 keeps 0.85 and
    cells 13..17, which the no-return would clear on an empty map, stay unknown."""
    maps = Maps(1)
    pose = (ORIGIN[0] + 5.5 * CELL, ORIGIN[1] + 10.5 * CELL, 0.0)
    maps.update([pose], [0.73], [0.0])
    maps.update([pose], [3.5], [0.0])
    l = maps.log_odds()[0]
    np.testing.assert_allclose(l[10, 5:12], -0.8, rtol=1e-6)
    np.testing.assert_allclose(l[10, 12], 0.85, rtol=1e-6)
    assert np.count_nonzero(l) == 8
    assert maps.cast.numpy().reshape(H, W)[10, 12] == 1


def test_only_cells_above_the_threshold_stop_a_no_return_and_returns_still_cross_walls():
    """The same wall (cell 12 at 0.85). With threshold 1.0 it is not occupied, so a no-return
    clears through it (0.45) and on to cell 17. A return at 1.03 m (cell 15) crosses the wall
    cell with the paper's update whatever its log-odds: 12 is freed, 15 occupied."""
    pose = (ORIGIN[0] + 5.5 * CELL, ORIGIN[1] + 10.5 * CELL, 0.0)
    maps = Maps(1)
    maps.update([pose], [0.73], [0.0], threshold=1.0)
    maps.update([pose], [3.5], [0.0], threshold=1.0)
    l = maps.log_odds()[0]
    np.testing.assert_allclose(l[10, 12], 0.45, rtol=1e-6)
    np.testing.assert_allclose(l[10, 13:18], -0.4, rtol=1e-6)
    assert np.count_nonzero(l) == 13
    maps = Maps(1)
    maps.update([pose], [0.73], [0.0])
    maps.update([pose], [1.03], [0.0])
    l = maps.log_odds()[0]
    np.testing.assert_allclose(l[10, 12], 0.45, rtol=1e-6)
    np.testing.assert_allclose(l[10, 13:15], -0.4, rtol=1e-6)
    np.testing.assert_allclose(l[10, 15], 0.85, rtol=1e-6)


def test_the_foxglove_replay_applies_the_same_no_return_stop_as_the_kernel():
    """Beams along the four axes from a cell centre (no corner clipping, where the replay's
    sampling may differ): a scan of returns maps walls, then scans mixing no-returns and returns
    follow. The replay's log-odds equal the kernel's cell for cell, and cells behind the walls
    that an empty map's no-returns would clear stay unknown in both."""
    angles = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2], np.float32)
    pose = (ORIGIN[0] + 20.5 * CELL, ORIGIN[1] + 15.5 * CELL, 0.0)
    scans = [[0.62, 0.47, 0.83, 0.36], [3.5, 3.5, 0.83, 3.5], [3.5, 0.47, 3.5, 3.5], [3.5, 3.5, 1.0, 0.36]]
    maps = Maps(1)
    config = ReplayConfig(logodds_occupied=0.85, logodds_free=-0.4, logodds_min=-1.0, logodds_max=1.5,
                          free_clear_limit=SENSOR["free_clear_limit"], occupied_threshold=0.0)
    replay = OccupancyReplay(GridSpec(ORIGIN[0], ORIGIN[1], CELL, W, H), angles, SENSOR["range_min"],
                             SENSOR["range_max"], config)
    for scan in scans:
        maps.update([pose], scan, angles)
        replay.insert(pose, np.array(scan))
        np.testing.assert_allclose(replay.logodds, maps.log_odds()[0], atol=1e-6)
    l = replay.logodds
    assert l[15, 26] > 0 and np.all(l[15, 27:33] == 0)      # +x wall at 0.62 m: nothing cleared behind it
    assert l[20, 20] > 0 and np.all(l[21:28, 20] == 0)      # +y wall at 0.47 m


def test_each_cell_is_updated_once_per_scan_and_occupied_beats_free():
    """A fan of 30 beams crosses the cells next to the robot many times: they are freed once
    (-0.4, not -12); a beam ending in a cell that other beams pass through occupies it."""
    maps = Maps(1)
    pose = (ORIGIN[0] + 20.5 * CELL, ORIGIN[1] + 15.5 * CELL, 0.0)
    angles = np.linspace(-0.05, 0.05, 30).astype(np.float32)
    scan = np.full(30, 1.0)
    scan[0] = 0.33                         # ends in cell 23 (x = 20.5 + 3.3 cells), which others cross
    scan = clear_of_grid_lines(pose, angles, scan)
    maps.update([pose], scan, angles)
    l = maps.log_odds()[0]
    assert l.min() >= -0.4 - 1e-6
    np.testing.assert_allclose(l[15, 20:23], -0.4, rtol=1e-6)
    np.testing.assert_allclose(l[15, 23], 0.85, rtol=1e-6)
    np.testing.assert_allclose(l, ref.apply_marks(np.zeros((H, W)), marks_ref(pose, scan, angles), occupied=0.85,
                                                  free=-0.4, lo=-1.0, hi=1.5), atol=1e-6)


def test_beam_stride_and_non_mapping_runs():
    rng = np.random.default_rng(1)
    angles = np.linspace(-np.pi / 2, np.pi / 2, 31).astype(np.float32)
    pose = (0.1, 0.2, 0.3)
    scan = clear_of_grid_lines(pose, angles, rng.uniform(0.5, 2.0, 31))
    maps = Maps(2)
    maps.update([pose, pose], scan, angles, mapping=[1, 0], beam_stride=3)
    want = ref.apply_marks(np.zeros((H, W)), marks_ref(pose, scan, angles, beam_stride=3), occupied=0.85, free=-0.4,
                           lo=-1.0, hi=1.5)
    np.testing.assert_allclose(maps.log_odds()[0], want, atol=1e-6)
    full = ref.apply_marks(np.zeros((H, W)), marks_ref(pose, scan, angles), occupied=0.85, free=-0.4, lo=-1.0, hi=1.5)
    assert np.count_nonzero(want) < np.count_nonzero(full)
    assert np.all(maps.log_odds()[1] == 0)
    np.testing.assert_array_equal(maps.bbox.numpy()[1], [2**30, 2**30, -1, -1])


def test_without_cast_bytes_the_update_is_the_same_and_the_placeholder_is_not_written(device):
    """Where nothing ray-casts (the scan-matched proposal) the engine passes a one-element cast
    array: log-odds, marks and known boxes equal those of an update with the byte grid."""
    rng = np.random.default_rng(7)
    angles = np.linspace(-np.pi, np.pi, 91, endpoint=False).astype(np.float32)
    full, bare = Maps(3, device), Maps(3, device, cast=False)
    for _ in range(4):
        poses = np.stack([rng.uniform(-1.5, 1.5, 3), rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3)], -1)
        scans = rng.uniform(0.2, 3.5, (3, angles.size))
        full.update(poses, scans, angles)
        bare.update(poses, scans, angles)
    np.testing.assert_array_equal(bare.occupancy.numpy(), full.occupancy.numpy())
    np.testing.assert_array_equal(bare.bbox.numpy(), full.bbox.numpy())
    assert full.cast.numpy().any() and not bare.cast.numpy().any() and not bare.mark.numpy().any()


def test_a_wall_is_stamped_with_its_runs_clock_when_it_becomes_one_and_keeps_it(device):
    """Two runs, clocks 5 and 70000: the first scan's hit cells become walls and take their run's
    clock (modulo 2^16: 70000 -> 4464); the same scan again at clocks 9 and 70003 leaves the stamps
    (the walls were walls); every other cell, free or unknown, keeps 0. A wall freed below the
    threshold by returns through it and hit again takes the clock of that scan (12). The stamps
    are where the reference's log-odds cross 0 upwards."""
    angles = np.linspace(-np.pi, np.pi, 61, endpoint=False).astype(np.float32)
    maps = Maps(2, device)
    since = wp.zeros((2, H * W), dtype=wp.uint16, device=device)
    poses = [(0.1, 0.2, 0.3), (-0.4, 0.1, -0.2)]
    scan = clear_of_grid_lines(np.asarray(poses[0]), angles, np.full(angles.size, 1.05, np.float32))
    maps.update(poses, scan, angles, since=since, clock=[5, 70000])
    first = maps.log_odds() > 0
    stamps = since.numpy().reshape(2, H, W)
    assert first[0].sum() > 20 and first[1].sum() > 20
    np.testing.assert_array_equal(stamps[0], np.where(first[0], 5, 0))
    np.testing.assert_array_equal(stamps[1], np.where(first[1], 70000 % 65536, 0))
    maps.update(poses, scan, angles, since=since, clock=[9, 70003])
    np.testing.assert_array_equal(since.numpy().reshape(2, H, W), stamps)
    # a beam straight through one wall cell of run 0, ending 0.5 m beyond it, frees it (4 scans from
    # the clamp at 1.5 to -0.1); then one return ending in it makes it a wall again (0.75)
    wall = np.argwhere(first[0])[0]
    cx, cy = ORIGIN[0] + (wall[1] + 0.5) * CELL, ORIGIN[1] + (wall[0] + 0.5) * CELL
    px, py = poses[0][0], poses[0][1]
    a = math.atan2(cy - py, cx - px)
    through = math.hypot(cx - px, cy - py)
    for clock in (10, 11, 12, 13):
        maps.update([(px, py, a), poses[1]], [[through + 0.5], [0.1]], [0.0], since=since, clock=[clock, 70010])
    assert maps.log_odds()[0, wall[0], wall[1]] <= 0
    assert int(since.numpy().reshape(2, H, W)[0, wall[0], wall[1]]) == 5
    maps.update([(px, py, a), poses[1]], [[through], [0.1]], [0.0], since=since, clock=[20, 70010])
    assert maps.log_odds()[0, wall[0], wall[1]] > 0
    assert int(since.numpy().reshape(2, H, W)[0, wall[0], wall[1]]) == 20
