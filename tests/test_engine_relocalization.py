"""Regression: after a hijack, laser+mag relocalises into the true place more often than laser alone.

The scenario is a crop of the shipped ``datasets/hallway-elevator.txt`` (the paper's Fig. 4):
the first 750 scans of segment 1 map x = 1..19 m of the corridor (furniture every 5 m), then the
marked hijack puts the robot back at x = 12.2 m heading +x and 150 scans of segment 2 follow.
One laser+mag parent builds the map; forks at the hijack relocalise with seeds 0..7 in each
mode, so both modes see the same map and only the weighting differs. A seed relocalised when
the median position error of its last 30 entries (after the rigid alignment of segment 1 onto
the ground truth, as the sweep does) is under 0.5 m and the final yaw error under 15 deg.

Measured when written (default FilterConfig but hijack_particle_count=1000, reloc_iterations=80):
laser+mag 7/8, laser 2/8; laser's failures sit 5 or 10 m off (the furniture period); with the magnetic
term switched off (mag_sigma = 1000, mag_unknown_score = 0) both modes relocalise the same seed
(1/8) and the test fails.
Tolerance: laser+mag >= 6/8 (one seed of slack) and at least 2 seeds more than laser (the
measured gap is 5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from magslam_warp.engine import FilterConfig, RunSpec, run_batch
from magslam_warp.io import load_recording
from magslam_warp.evaluation.metrics import rigid_fit
from magslam_warp.recording import wrap_angle as wrap

DATASET = Path(__file__).resolve().parents[1] / "datasets" / "hallway-elevator.txt"
SEGMENT1_STEPS = 750
SEGMENT2_STEPS = 150
SEEDS = range(8)
CONFIG = FilterConfig(hijack_particle_count=1000, reloc_iterations=80)


def relocalised_seeds(recording, results, schedule, n1: int) -> dict[str, list[int]]:
    """Seeds per mode whose post-hijack estimate ends within 0.5 m and 15 deg of the truth."""
    truth = recording.pose
    parent = results[0].trajectory
    align = rigid_fit(parent[:, :2], truth[:n1, :2], parent[:, 2], truth[:n1, 2])
    good: dict[str, list[int]] = {"laser+mag": [], "laser": []}
    for r in results[1:]:
        est = align.apply_poses(r.trajectory[n1:])
        ref = truth[schedule[n1:]]
        position = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
        yaw = np.degrees(np.abs(wrap(est[-1, 2] - ref[-1, 2])))
        if np.median(position[-30:]) < 0.5 and yaw < 15.0:
            good[r.spec.mode].append(r.spec.seed)
    return good


@pytest.mark.slow
def test_magnetic_term_beats_laser_alone_after_a_hijack():
    recording = load_recording(DATASET)
    hijack_step = int(np.flatnonzero(recording.hijack)[-1])
    n1 = SEGMENT1_STEPS
    schedule = np.concatenate([np.arange(n1), np.arange(hijack_step, hijack_step + SEGMENT2_STEPS)])
    hijack = np.zeros(schedule.size, bool)
    hijack[n1] = True
    runs = [RunSpec(seed=99, mode="laser+mag", schedule=schedule[:n1], hijack=hijack[:n1])]
    runs += [RunSpec(seed=s, mode=mode, schedule=schedule, hijack=hijack, fork_of=0, fork_at=n1)
             for mode in ("laser+mag", "laser") for s in SEEDS]
    results = run_batch(recording, CONFIG, runs, device="cpu")
    # every fork relocalised (no map updates) right after the hijack, then mapped again
    for r in results[1:]:
        assert r.relocalizing[n1] and not r.relocalizing[-1]
    good = relocalised_seeds(recording, results, schedule, n1)
    with_mag, laser = len(good["laser+mag"]), len(good["laser"])
    assert with_mag >= 6, good
    assert with_mag >= laser + 2, good
