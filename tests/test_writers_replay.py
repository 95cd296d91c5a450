"""The host replay of the occupancy map (writers/replay.py) against a plain beam-by-beam reference.

The reference walks each beam sample by sample in Python, with the module docstring's rules: free
samples every cell/3 strictly before the end of the free length, a no-return beam clears up to
``free_clear_limit`` and stops at its first sample in a cell occupied before this scan, NaN and
too-short beams change nothing, a hit wins over a free crossing, each cell changes once a scan.
Every coordinate is the same float64 expression, so the maps must be equal bit for bit.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from magslam_warp.writers.replay import OccupancyReplay, ReplayConfig, map_before


def _reference(grid, angles, range_min, range_max, cfg, poses, scans):
    h, w = grid.height, grid.width
    flat = np.zeros(h * w, np.float32)
    beams = np.arange(0, len(angles), max(cfg.beam_stride, 1))
    step = grid.cell_size / 3.0

    def cell(px, py):
        col = math.floor((px - grid.origin_x) / grid.cell_size)
        row = math.floor((py - grid.origin_y) / grid.cell_size)
        return row * w + col if 0 <= col < w and 0 <= row < h else None

    for pose, ranges in zip(poses, scans):
        x, y, yaw = (float(v) for v in pose)
        if not all(map(math.isfinite, (x, y, yaw))):
            continue
        before = flat.copy()
        angle = yaw + np.asarray(angles, np.float64)[beams]
        cos, sin = np.cos(angle), np.sin(angle)
        free, hits = set(), set()
        for b, r in enumerate(np.asarray(ranges, np.float64)[beams]):
            if not math.isfinite(r) or r < range_min:
                continue
            hit = r < range_max
            length = r if hit else min(cfg.free_clear_limit, range_max)
            for k in range(math.ceil(length / step)):
                d = k * step
                c = cell(x + d * cos[b], y + d * sin[b])
                if c is None:
                    continue
                if not hit and before[c] > cfg.occupied_threshold:
                    break
                free.add(c)
            if hit and (c := cell(x + r * cos[b], y + r * sin[b])) is not None:
                hits.add(c)
        for c in free - hits:
            flat[c] = np.clip(flat[c] + cfg.logodds_free, cfg.logodds_min, cfg.logodds_max)
        for c in hits:
            flat[c] = np.clip(flat[c] + cfg.logodds_occupied, cfg.logodds_min, cfg.logodds_max)
    return flat.reshape(h, w)


def _scene(seed):
    """A room 4 m x 3 m with a wall at x = 2.5 m the scans keep hitting (so no-return beams later stop
    there), beams leaving the grid, NaN, too-short and no-return beams, and a NaN pose."""
    rng = np.random.default_rng(seed)
    grid = SimpleNamespace(origin_x=-0.5, origin_y=-1.0, cell_size=0.1, width=40, height=30)
    angles = np.linspace(-np.pi / 2, np.pi / 2, 19)
    poses, scans = [], []
    for i in range(40):
        pose = np.array([rng.uniform(0.0, 1.5), rng.uniform(-0.5, 1.5), rng.uniform(-0.4, 0.4)])
        ranges = (2.5 - pose[0]) / np.maximum(np.cos(pose[2] + angles), 1e-3)   # the wall
        ranges = np.where(rng.random(19) < 0.15, np.inf, ranges)                # no-returns
        ranges[rng.random(19) < 0.1] = np.nan
        ranges[rng.random(19) < 0.05] = 0.01                                     # below range_min
        if i > 25:                                                               # through the wall
            ranges[rng.random(19) < 0.5] = 9.0
        poses.append(pose)
        scans.append(ranges)
    poses[7] = np.array([np.nan, 0.0, 0.0])
    return grid, angles, np.array(poses), np.array(scans)


def test_the_replay_equals_a_beam_by_beam_reference():
    for seed in range(3):
        grid, angles, poses, scans = _scene(seed)
        for cfg in (ReplayConfig(free_clear_limit=1.5, beam_stride=1), ReplayConfig(free_clear_limit=4.0, beam_stride=2)):
            replay = OccupancyReplay(grid, angles, 0.05, 8.0, cfg)
            for pose, ranges in zip(poses, scans):
                replay.insert(pose, ranges)
            expected = _reference(grid, angles, 0.05, 8.0, cfg, poses, scans)
            assert np.array_equal(replay.logodds, expected), (seed, cfg)
            assert (expected > cfg.occupied_threshold).sum() > 5 and (expected < 0).sum() > 50
            l = expected.astype(np.float64)
            percent = np.where(l == 0, -1, np.rint(100 - 100 / (1 + np.exp(l)))).astype(np.int8)
            assert np.array_equal(replay.percent(), percent)


def test_no_return_beams_stop_at_the_wall_mapped_before():
    """The scene's late no-return beams cross the wall; without the stop they would clear behind it."""
    grid, angles, poses, scans = _scene(0)
    cfg = ReplayConfig(free_clear_limit=4.0, beam_stride=1)
    got = _reference(grid, angles, 0.05, 8.0, cfg, poses, scans)
    replay = OccupancyReplay(grid, angles, 0.05, 8.0, cfg)
    for pose, ranges in zip(poses, scans):
        replay.insert(pose, ranges)
    behind = slice(int((2.7 - grid.origin_x) / grid.cell_size), None)
    assert np.array_equal(replay.logodds, got)
    assert (got[:, behind] < 0).sum() < (replay.logodds[:, behind] <= 0).size  # some cells behind stay unknown
    open_cfg = ReplayConfig(free_clear_limit=4.0, beam_stride=1, occupied_threshold=1e9)  # never stops
    cleared = _reference(grid, angles, 0.05, 8.0, open_cfg, poses, scans)
    assert (cleared[:, behind] < 0).sum() > (got[:, behind] < 0).sum()


def test_map_before_replays_the_mapped_entries_before_the_entry():
    grid, angles, poses, scans = _scene(1)
    rec = SimpleNamespace(beam_angles=angles, range_min=0.05, range_max=8.0, ranges=scans[::-1])
    relocalizing = np.zeros(40, bool)
    relocalizing[10:14] = True
    res = SimpleNamespace(grid=grid, steps=np.arange(40)[::-1], trajectory=poses, relocalizing=relocalizing)
    cfg = ReplayConfig(free_clear_limit=1.5, beam_stride=1)
    keep = [i for i in range(30) if not relocalizing[i]]
    assert np.array_equal(map_before(rec, res, 30, cfg),
                          _reference(grid, angles, 0.05, 8.0, cfg, poses[keep], scans[::-1][np.arange(40)[::-1][keep]]))
