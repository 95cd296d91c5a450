"""Reference poses in the layouts published beside public logs (docs/FORMATS.md "Reference poses").

Read: ``index timestamp x y theta``, TUM, and a corrected CARMEN log (``NAME.gfs.log``,
``NAME-corrected.log``). Refused with a line naming the file: the SLAM benchmark's relations
files (Kuemmerle et al. 2009), a raw CARMEN log, comma-separated and other layouts.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io.carmen import read_carmen
from magslam_warp.io.reference import read_reference


def carmen_log(path, stamps, laser, odom):
    lines = [f"FLASER 3 1 2 3 {lx} {ly} {lt} {ox} {oy} {ot} {t} nohost {t}"
             for t, (lx, ly, lt), (ox, oy, ot) in zip(stamps, laser, odom)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def raw(tmp_path):
    stamps = 1000.0 + np.arange(6) * 0.5
    odom = [(0.1 * i, 0.0, 0.0) for i in range(6)]
    path = carmen_log(tmp_path / "intel.log", stamps, odom, odom)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_carmen(path), stamps, odom


def corrected_poses(n):
    return [(0.1 * i, 0.01 * i * i, 0.02 * i) for i in range(n)]


def test_a_corrected_carmen_log_is_a_reference_by_index(tmp_path, raw):
    rec, stamps, odom = raw
    path = carmen_log(tmp_path / "intel.gfs.log", stamps, corrected_poses(6), odom)
    ref = read_reference(path, rec)
    assert ref.association == "index" and ref.matched == 6
    np.testing.assert_allclose(ref.pose, corrected_poses(6), atol=1e-6)


def test_a_corrected_log_of_other_scans_is_matched_by_time(tmp_path, raw):
    rec, stamps, odom = raw
    # every other scan (a corrected log of the scans GMapping processed), stamps as logged
    path = carmen_log(tmp_path / "intel.gfs.log", stamps[::2], corrected_poses(6)[::2], odom[::2])
    ref = read_reference(path, rec)
    assert ref.association == "time"
    np.testing.assert_allclose(ref.pose[:5, :2], np.array(corrected_poses(6))[:5, :2]
                               + [[0, 0], [0, 0.01], [0, 0], [0, 0.01], [0, 0]], atol=1e-6)  # linear between
    assert np.isnan(ref.pose[5]).all()                        # after the last corrected scan


def test_a_corrected_log_with_other_stamps_is_not_taken_by_index(tmp_path, raw):
    rec, stamps, odom = raw
    path = carmen_log(tmp_path / "other.gfs.log", stamps + 30.0, corrected_poses(6), odom)
    with pytest.raises(MagslamError, match=r"other\.gfs\.log: 6 scans like the recording, but scan 0 is at "
                                           r"1030\.000 s against the recording's 1000\.000 s: not the same scans"):
        read_reference(path, rec)


def test_a_raw_carmen_log_is_no_reference(tmp_path, raw):
    rec, stamps, odom = raw
    path = carmen_log(tmp_path / "copy.log", stamps, odom, odom)
    with pytest.raises(MagslamError, match=r"copy\.log: a CARMEN log of raw odometry \(raw odometry: .*\); a reference "
                                           r"needs a corrected log"):
        read_reference(path, rec)


def test_a_relations_file_is_refused_by_name(tmp_path, raw):
    path = tmp_path / "intel.relations"
    path.write_text("1000.0 1000.5 0.1 0.0 0.000000 0.000000 0.000000 1.0\n")   # would pass as a TUM pose
    with pytest.raises(MagslamError, match=r"intel\.relations: a SLAM-benchmark relations file \(Kuemmerle et al\. "
                                           r"2009: 'timestamp1 timestamp2 x y z roll pitch yaw' per line\) holds "
                                           r"displacements between pairs of scans, not poses"):
        read_reference(path, raw[0])


def test_a_relations_line_in_a_file_of_another_name_says_what_it_looks_like(tmp_path, raw):
    path = tmp_path / "intel_ref.tum"
    path.write_text("1000.0 1000.5 0.1 0.0 0.000000 0.000000 0.000000 -0.037451\n")
    with pytest.raises(MagslamError, match=r"intel_ref\.tum:1: quaternion must be unit length and about z \(planar "
                                           r"poses expected\) \(it looks like a SLAM-benchmark relations line"):
        read_reference(path, raw[0])


@pytest.mark.parametrize("text, message", [
    ("1000.0,0,0,0,0,0,0,1\n", r"ref\.txt:1: expected 5 numbers \(index timestamp x y theta\) or 8 \(TUM: timestamp tx "
                               r"ty tz qx qy qz qw\), got 1 \(fields separated by commas"),
    ("VERTEX_SE2 0 0 0 0\n", r"ref\.txt:1: expected numbers, got 'VERTEX_SE2'"),
    (" ".join(["1"] * 12) + "\n", r"ref\.txt:1: expected 5 numbers .* got 12$"),
    ("1000.0 0.1 0.2 0.3\n", r"ref\.txt:1: expected 5 numbers .* got 4 \('timestamp x y theta'\? give the scan "
                              r"index first, or write it as TUM\)"),
    ("0.1 0.2 0.3\n", r"ref\.txt:1: expected 5 numbers .* got 3 \(x y theta without a stamp or scan index"),
])
def test_other_layouts_are_refused_at_their_line(tmp_path, raw, text, message):
    path = tmp_path / "ref.txt"
    path.write_text(text)
    with pytest.raises(MagslamError, match=message):
        read_reference(path, raw[0])


def test_a_tum_file_with_a_header_and_crlf_reads(tmp_path, raw):
    rec, stamps, _ = raw
    path = tmp_path / "ref.tum"
    path.write_bytes(("# timestamp tx ty tz qx qy qz qw\r\n"
                      + "".join(f"{t} {0.2 * i} 0 0 0 0 0 1\r\n" for i, t in enumerate(stamps))).encode())
    ref = read_reference(path, rec)
    assert ref.association == "time" and ref.matched == 6
    np.testing.assert_allclose(ref.pose[:, 0], 0.2 * np.arange(6), atol=1e-9)
