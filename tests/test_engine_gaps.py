"""The engine through an odometry gap: a turn the odometry missed, recovered by the gap search."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.engine import FilterConfig, RunSpec, run_batch
from magslam_warp.engine.engine import bytes_per_run, gap_search_for
from magslam_warp.recording import Recording, integrate_arc, wrap_angle
from test_engine_support import laser, room_world

TURN = 1.2          # rad, turned in place while the odometry was silent
GAP_AT = 10
CONFIG = FilterConfig(particle_count=8, hijack_particle_count=8, map_design="particle", proposal="scanmatch",
                      motion_model="odometry", resample_ess_ratio=0.5)


def stalled_turn(steps: int = 24, beams: int = 91) -> Recording:
    """Drive +x at 0.4 m/s from (0, -1, 0), 0.25 s a step; before step GAP_AT the robot turns in place
    by TURN over 1.6 s while its odometry reports nothing (the reader's bound: 1.6 s at 0.5 m/s and
    0.8 rad/s, on that step and the next), then drives on along the new heading."""
    rng = np.random.default_rng(2)
    angles = np.linspace(-np.pi / 2, np.pi / 2, beams).astype(np.float32)
    segs = room_world()
    pose = np.array([0.0, -1.0, 0.0])
    poses, ranges, control = [], [], []
    bound = np.zeros((steps, 2), np.float32)
    for i in range(steps):
        if i == GAP_AT:
            pose = np.array([pose[0], pose[1], wrap_angle(pose[2] + TURN)])
            control.append((1.6, 0.0, 0.0))
            bound[i] = bound[i + 1] = (0.5 * 1.6, 0.8 * 1.6)
        else:
            pose = np.array(integrate_arc(*pose, 0.4, 0.0, 0.25))
            control.append((0.0 if i == 0 else 0.25, 0.4, 0.0))
        poses.append(pose)
        ranges.append(laser(segs, pose, angles.astype(float), 8.0) + rng.normal(0, 0.01, beams))
    return Recording(time=np.cumsum([c[0] for c in control]), ranges=np.array(ranges), beam_angles=angles,
                     range_min=0.05, range_max=8.0, no_return=9.0, control=np.array(control), pose=np.array(poses),
                     pose_kind="ground_truth", unobserved_motion=bound, metadata={"source": "test-gap"})


@pytest.fixture(scope="module")
def recording():
    return stalled_turn()


def final_heading_error(recording, config, seed=0):
    result, = run_batch(recording, config, [RunSpec(seed=seed, mode="laser")], device="cpu")
    truth = recording.pose[:, 2] - recording.pose[0, 2]
    est = result.trajectory[:, 2] - result.trajectory[0, 2]
    return np.abs(wrap_angle(est - truth)), result


@pytest.mark.parametrize("map_design", ["particle", "shared"])
def test_the_gap_search_recovers_a_turn_the_odometry_missed(recording, map_design):
    """Without the search the filter keeps the odometry's heading through the gap and ends about
    TURN off (the climb cannot bridge 69 deg); with it, every entry after the gap is within 3 deg
    of the true heading, in both map designs, and the path stays within 0.25 m of the truth (it
    measured 0.14 m; driving on 69 deg off would put it over a metre off)."""
    config = CONFIG.replace(map_design=map_design)
    off, _ = final_heading_error(recording, config.replace(gap_search=False))
    assert off[-1] > TURN - 0.2
    off, result = final_heading_error(recording, config)
    assert off[GAP_AT:].max() < np.radians(3.0)
    rel = result.trajectory[:, :2] - result.trajectory[0, :2]
    truth = recording.pose[:, :2] - recording.pose[0, :2]
    assert np.hypot(*(rel - truth).T).max() < 0.25


def test_the_search_runs_only_where_a_step_exceeds_one_climb_step(recording):
    """The grid is sized for the largest window; a recording without gaps, the motion-model proposal
    and gap_search off allocate no search, and bytes_per_run counts the search's scratch."""
    gap = gap_search_for(recording, CONFIG)
    assert gap.yaw_slots == 2 * int(np.ceil(1.28 / CONFIG.match_angular_step)) + 1
    assert gap.row_slots == 2 * int(np.ceil(0.8 / (2 * CONFIG.match_linear_step))) + 1
    small = Recording(**{**recording.__dict__, "unobserved_motion": np.full((recording.step_count, 2), 0.04)})
    assert gap_search_for(small, CONFIG) is None
    assert gap_search_for(recording, CONFIG.replace(proposal="none")) is None
    assert gap_search_for(recording, CONFIG.replace(gap_search=False)) is None
    assert bytes_per_run(recording, CONFIG) - bytes_per_run(recording, CONFIG.replace(gap_search=False)) \
        == 16 * (gap.yaw_slots * gap.row_slots - 1)
