"""CARMEN odometry gaps: a scan whose newest ODOM message is stale leaves its move and the next unseen."""

from __future__ import annotations

import numpy as np
import pytest

from io_fixtures import make_recording
from magslam_warp.errors import MagslamError
from magslam_warp.io import dropped_fields, summarize
from magslam_warp.io.carmen import read_carmen, write_carmen
from magslam_warp.io.carmen_repairs import STALE_FACTOR, odometry_staleness, unobserved_motion, usual_period
from magslam_warp.recording import Recording
from test_io_carmen import flaser, odom, write


def test_staleness_is_the_age_of_the_newest_odom_message_at_or_before_each_scan():
    scans = np.array([0.0, 1.0, 2.0, 5.0, 5.05])
    odoms = np.array([0.9, 0.0, 2.0, 1.95, 4.0, 5.1])       # any order; one exactly at a scan; one after the last
    np.testing.assert_allclose(odometry_staleness(scans, odoms), [0.0, 0.1, 0.0, 1.0, 1.05])
    np.testing.assert_array_equal(odometry_staleness(scans, []), np.zeros(5))
    np.testing.assert_allclose(odometry_staleness([0.5, 1.5], [1.0]), [0.0, 0.5])   # none before: 0
    assert usual_period([0.0, 0.1, 0.1, 0.2, 0.4]) == pytest.approx(0.1)            # repeats ignored
    assert usual_period([3.0]) == 0.0


def test_unobserved_motion_bounds_the_stale_time_at_the_velocity_limits():
    """Stale beyond STALE_FACTOR periods at scans 0 (0.5 s), 2 (1.0 s) and 4 (0.5 s): step 1 (scan
    0's late motion), steps 2-3 and 4-5 may be off by the stale time(s) x the limits; ordinary
    latency (scan 1, at two periods) counts nothing; step 0 never (no move)."""
    period = 0.1
    staleness = np.array([0.5, STALE_FACTOR * period, 1.0, 0.0, 0.5, 0.0])
    got = unobserved_motion(staleness, period, 0.5, 0.8)
    unseen = np.array([0.0, 0.5, 1.0, 1.0, 0.5, 0.5])
    np.testing.assert_allclose(got, np.column_stack([0.5 * unseen, 0.8 * unseen]), rtol=1e-6)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(unobserved_motion(staleness, 0.0, 0.5, 0.8), np.zeros((6, 2)))


def stalled_log(tmp_path, params=()):
    """ODOM every 0.1 s and a scan every 0.5 s, except that the ODOM stream stops from 1.0 s to 2.4 s
    (the scans at 1.5 s and 2.0 s see the odometry of 1.0 s)."""
    r = [2.0] * 181
    lines = ["# CARMEN Logfile", *params]
    t_odom = [round(0.1 * k, 3) for k in range(31) if not 1.0 < 0.1 * k < 2.4]
    scans = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    events = sorted([(t, "o") for t in t_odom] + [(t + 1e-3, "s") for t in scans])
    x = 0.0
    for t, kind in events:
        if kind == "o":
            x = 0.1 * t
            lines.append(odom(t, x, 0, 0, 0, 0))
        else:
            lines.append(flaser(t, r, (x, 0, 0), (x, 0, 0)))
    return write(tmp_path, lines)


def test_a_log_whose_odometry_stops_flags_the_stale_scans_and_says_so(tmp_path):
    rec = read_carmen(stalled_log(tmp_path))
    stale = np.array([0, 0, 0, 0.501, 1.001, 0, 0])           # scans at 1.5 and 2.0 s: odometry of 1.0 s
    unseen = stale.copy()
    unseen[1:] += stale[:-1]
    np.testing.assert_allclose(rec.unobserved_motion, np.column_stack([0.5 * unseen, 0.8 * unseen]), atol=1e-5)
    note = rec.metadata["odometry_gaps"]
    assert "2 scan(s) (first 3)" in note and "1 s at scan 4" in note and "default" in note
    limits = ["PARAM robot_max_t_vel 0.3 host 0", "PARAM robot_max_r_vel 1.2 host 0"]
    rec = read_carmen(stalled_log(tmp_path, limits))
    np.testing.assert_allclose(rec.unobserved_motion, np.column_stack([0.3 * unseen, 1.2 * unseen]), atol=1e-5)
    assert "PARAM robot_max_r_vel" in rec.metadata["odometry_gaps"]


def test_odometry_at_every_scan_is_no_gap_and_a_written_log_reads_back_exactly(tmp_path):
    """The writer puts one ODOM at each scan's stamp: however uneven the scans, none is stale, so a
    recording without gaps reads back equal (its unobserved motion all 0)."""
    rec = make_recording(steps=12, seed=4)
    rec.control[5, 0] = 3.0                                   # one long step: still not a gap
    rec = Recording(**{**rec.__dict__, "time": np.concatenate([[0.0], np.cumsum(rec.control[1:, 0].astype(float))])})
    write_carmen(rec, tmp_path / "w.log")
    back = read_carmen(tmp_path / "w.log")
    assert not back.unobserved_motion.any() and "odometry_gaps" not in back.metadata


def test_recording_keeps_unobserved_motion_through_select_and_refuses_bad_values():
    rec = make_recording(steps=6, seed=1)
    bound = np.zeros((6, 2), np.float32)
    bound[3] = (0.4, 1.0)
    rec = Recording(**{**rec.__dict__, "unobserved_motion": bound})
    np.testing.assert_array_equal(rec.select(np.array([1, 3, 5])).unobserved_motion, bound[[1, 3, 5]])
    assert not rec.equals(Recording(**{**rec.__dict__, "unobserved_motion": None}))
    for bad in (-0.1, np.nan):
        worse = bound.copy()
        worse[2, 1] = bad
        with pytest.raises(MagslamError, match="unobserved_motion .* at step 2"):
            Recording(**{**rec.__dict__, "unobserved_motion": worse})


def test_info_reports_the_gaps_and_no_writer_claims_to_keep_them(tmp_path):
    rec = read_carmen(stalled_log(tmp_path))
    assert summarize(rec, format="carmen")["odometry_gaps"] == rec.metadata["odometry_gaps"]
    for fmt in ("text", "mcap", "carmen"):
        assert "odometry gaps" in dropped_fields(rec, fmt)
    plain = Recording(**{**rec.__dict__, "unobserved_motion": None})
    assert "odometry gaps" not in dropped_fields(plain, "carmen")
