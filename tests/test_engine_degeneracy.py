"""The degeneracy remap (``FilterConfig.match_degeneracy``) in the whole filter: a bare corridor.

Along a bare corridor the walls fit anywhere along its axis, so the scan does not say how far the
robot went; GMapping's climb, which takes any gain, moves each particle along the axis by whatever
the map's unevenness offers (the map behind the robot is denser than ahead). The remap keeps the
motion draw along the scan's weakest direction (kernels/scanmatch.py ``degeneracy_remap``; the
kernel itself is tested against its NumPy reference in test_kernels_scanmatch.py). Here the
particle design runs a short simulated bare corridor, and the along-track error of the estimate
over 1 m windows of the true path is measured as ``benchmarks/corridor_drift.py`` measures it.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench_support import load_benchmark
from magslam_warp.engine.config import PARTICLE_DESIGN, design_config
from magslam_warp.evaluation.accuracy import AccuracyCase, evaluate_accuracy
from magslam_warp.sim import simulate

corridor = load_benchmark("corridor_drift")

BARE = {"length": 40.0, "furniture": False, "return_trip": False, "speed": 0.4, "dt": 0.25, "max_range": 8.0}
"""A bare 40 m corridor driven once (a scan every 0.1 m, 370-380 scans), the laser reaching 8 m, so
that the middle 24 m show no end wall; the simulator's odometry noise (3 % a step, a 2 % scale error)."""

WINDOW_RMS = 0.07
"""Along-track error per 1 m window, RMS [m]. Measured (seeds 0-3): with the remap 0.028-0.040 m,
without it 0.111-0.116 m; the odometry's own 0.01-0.03 m. The particles carry GMapping's motion noise
(10 % a metre, over five draws between processed scans: about 4.5 cm a processed scan), so the
remap's windows cannot be as good as the odometry's; 7 cm lies between the two with margin either way."""


def along_track_rms(changes: dict, seed: int = 0) -> tuple[float, float]:
    """(estimate's, odometry's) along-track RMS error per 1 m window of the bare corridor, the
    particle design (``design_config("particle")``) with ``changes``."""
    rec = simulate("hallway", seed, **BARE)
    truth = rec.pose.astype(np.float64)
    config = design_config("particle").replace(**changes)
    result = evaluate_accuracy([AccuracyCase("bare", rec, truth, source="simulated bare corridor")], config, [seed],
                               device="cpu", isolate=False)
    row = corridor.drift_row(result.runs[0].trajectory, rec.dead_reckoning(restart_at_hijack=False), truth, 1.0)
    assert row["windows"] >= 30      # the corridor is straight: its windows are kept
    return row["est_rms"], row["odo_rms"]


@pytest.mark.slow
def test_in_a_bare_corridor_the_particle_design_keeps_the_odometry_along_the_axis():
    """The particle design remaps (since session 10): its estimate's along-track error per metre stays
    within WINDOW_RMS; with the remap off the climb moves the particles along the axis by more (the
    degeneracy the remap is for)."""
    assert PARTICLE_DESIGN["match_degeneracy"] is True
    design, odometry = along_track_rms({})
    without, _ = along_track_rms({"match_degeneracy": False})
    assert odometry < 0.03
    assert design < WINDOW_RMS < without
