"""A stand-in engine and a synthetic hallway recording for the sweep tests (plus checks of both).

The fake engine follows the engine contract (RunSpec, run_batch, RunResult) closely enough for
the sweep: a run's estimate is the ground truth moved into a SLAM frame that starts at (0, 0, 0),
plus noise that depends only on (seed, recording step), so forks and batch splits give the same
numbers as a replay. After a hijack, "laser+mag" is off by 2 m for ``CONVERGE`` iterations and
then back on track; "laser" stays displaced 2 m sideways (a place mapped twice).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from magslam_warp.recording import Recording
from magslam_warp.evaluation import metrics as ev

CONVERGE = 5
WORLD = ev.Rigid2D(0.3, 2.0, -1.0)      # SLAM frame -> world frame of the synthetic hallway


@dataclass(frozen=True)
class FakeFilterConfig:
    particle_count: int = 30
    hijack_particle_count: int = 200
    reloc_iterations: int = 20
    reloc_min_iterations: int = 10
    cell_size: float = 0.1
    max_range: float = 8.0
    mag_cell_size: float = 0.2
    mag_fill_radius: float = 0.6
    # the map update that the figure data's replayed map (occupancy_at_hijack) uses
    log_odds_occupied: float = 0.85
    log_odds_free: float = -0.4
    log_odds_min: float = -4.0
    log_odds_max: float = 4.0
    free_clear_limit: float = 4.0
    occupied_threshold: float = 0.0
    map_beam_stride: int = 1


@dataclass(frozen=True)
class FakeRunSpec:
    seed: int
    mode: str
    schedule: np.ndarray | None
    hijack: np.ndarray | None
    fork_of: int | None = None
    fork_at: int = 0
    label: str = ""
    occupied_above: float | None = None   # the fake returns the whole map either way


@dataclass
class FakeResult:
    spec: FakeRunSpec
    steps: np.ndarray
    trajectory: np.ndarray
    ess: np.ndarray
    spread: np.ndarray
    relocalizing: np.ndarray
    snapshots: dict
    occupancy: np.ndarray | None
    mag_map: np.ndarray | None
    grid: SimpleNamespace
    mag_grid: SimpleNamespace
    calls: list = field(default_factory=list)


def hallway(steps: int = 300, with_pose: bool = True, hijack_at: tuple[int, ...] = ()) -> Recording:
    """A straight 3 m wide hallway walked at 0.1 m per step, seen by 19 beams."""
    angles = np.linspace(-np.pi / 2, np.pi / 2, 19).astype(np.float32)
    s = np.sin(angles.astype(float))
    r = np.where(np.abs(s) > 1e-6, 1.5 / np.maximum(np.abs(s), 1e-6), 20.0)
    ranges = np.tile(np.minimum(r, 20.0), (steps, 1)).astype(np.float32)
    control = np.tile([0.1, 1.0, 0.0], (steps, 1)).astype(np.float32)
    slam = np.stack([np.arange(steps) * 0.1 + 0.1, np.zeros(steps), np.zeros(steps)], axis=1)
    pose = WORLD.apply_poses(slam)
    hijack = np.zeros(steps, bool)
    hijack[list(hijack_at)] = True
    mag = np.stack([30 + 5 * np.sin(np.arange(steps) / 7.0), 10 * np.ones(steps), np.zeros(steps)], axis=1)
    return Recording(time=np.arange(steps) * 0.1, ranges=ranges, beam_angles=angles, range_min=0.05,
                     range_max=8.0, no_return=8.0, control=control, mag=mag, hijack=hijack,
                     pose=pose if with_pose else None, pose_kind="ground_truth" if with_pose else None,
                     metadata={"mag_unit": "uT"})


def _noise(seed: int, steps: np.ndarray) -> np.ndarray:
    out = np.empty((steps.size, 3))
    for i, s in enumerate(steps):
        out[i] = np.random.default_rng([seed, int(s)]).normal(0, [0.02, 0.02, 0.005])
    return out


def fake_run_batch(recording, config, runs, *, device="auto", max_bytes=None, progress=None,
                   keep_maps=False, snapshot_iterations=(0, 1, 2, 5, 10, 20, 40)):
    truth = np.stack([np.arange(recording.step_count) * 0.1 + 0.1, np.zeros(recording.step_count),
                      np.zeros(recording.step_count)], axis=1)      # SLAM-frame truth of hallway()
    results = []
    for spec in runs:
        sched = np.arange(recording.step_count) if spec.schedule is None else np.asarray(spec.schedule)
        flags = recording.hijack[sched] if spec.hijack is None else np.asarray(spec.hijack, bool)
        if spec.fork_of is not None:
            parent = runs[spec.fork_of]
            assert np.array_equal(np.asarray(parent.schedule)[:spec.fork_at], sched[:spec.fork_at])
        traj = truth[sched] + _noise(spec.seed, sched)
        reloc = np.zeros(sched.size, bool)
        snaps = {}
        for h in np.flatnonzero(flags):
            if h == 0:
                continue
            off = np.zeros((sched.size - h, 3))
            if spec.mode == "laser":
                off[:, 1] = 2.0
            else:
                off[:CONVERGE, 1] = 2.0
            traj[h:] += off
            reloc[h:h + config.reloc_iterations] = True
            rng = np.random.default_rng([spec.seed, int(sched[h]), 7])
            snaps[int(h)] = {it: traj[min(h + it, sched.size - 1)] + rng.normal(0, 1.0 / (1 + it), (50, 3))
                             for it in snapshot_iterations if h + it < sched.size}
        grid = SimpleNamespace(origin_x=-10.0, origin_y=-10.0, cell_size=0.1, width=500, height=200)
        occ = None
        if keep_maps:
            pts = ev.laser_endpoints(recording, sched, traj)
            g = ev.Grid.of(grid)
            occ = np.zeros((g.height, g.width), np.float32)
            row, col, inside = g.cell_of(pts)
            occ[row[inside], col[inside]] = 3.0
        results.append(FakeResult(spec, sched, traj, np.full(sched.size, 10.0), np.full(sched.size, 0.1),
                                  reloc, snaps, occ, np.full((20, 50), np.nan) if keep_maps else None, grid,
                                  SimpleNamespace(origin_x=-10.0, origin_y=-10.0, cell_size=1.0, width=50, height=20)))
    fake_run_batch.calls.append(len(runs))
    return results


fake_run_batch.calls = []
FAKE_ENGINE = SimpleNamespace(RunSpec=FakeRunSpec, run_batch=fake_run_batch, FilterConfig=FakeFilterConfig)


def test_fake_forks_match_a_replay():
    rec = hallway(100)
    sched = np.concatenate([np.arange(40), np.arange(60, 100)])
    flags = np.zeros(sched.size, bool)
    flags[40] = True
    parent = FakeRunSpec(0, "laser+mag", np.arange(100), np.zeros(100, bool))
    fork = FakeRunSpec(0, "laser+mag", sched, flags, fork_of=0, fork_at=40)
    replay = FakeRunSpec(0, "laser+mag", sched, flags)
    a = fake_run_batch(rec, FakeFilterConfig(), [parent, fork])[1]
    b = fake_run_batch(rec, FakeFilterConfig(), [replay])[0]
    np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_fake_world_matches_hallway_poses():
    rec = hallway(50)
    truth = np.stack([np.arange(50) * 0.1 + 0.1, np.zeros(50), np.zeros(50)], axis=1)
    np.testing.assert_allclose(WORLD.apply_poses(truth), rec.pose, atol=1e-5)


def short_run_batch(recording, config, runs, **kw):
    """An engine that loses a result: the sweep's deterministic error (never worth a retry)."""
    return fake_run_batch(recording, config, runs, **kw)[:-1]


BROKEN_ENGINE = SimpleNamespace(RunSpec=FakeRunSpec, run_batch=short_run_batch, FilterConfig=FakeFilterConfig)
