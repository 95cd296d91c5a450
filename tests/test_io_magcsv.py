"""Magnetic CSV sequences (S-time.csv, S-loc.csv, S-mag.csv) and magnetic map files."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io import detect_format, load_recording
from magslam_warp.io.magcsv import read_magnetic_csv, tangent_heading
from magslam_warp.io.magmap import (MagneticMap, magnetic_map_from_samples, read_magnetic_map,
                                    write_magnetic_map)


def write_sequence(folder, name="1", n=50, time=None, loc=None, mag=None):
    t = np.arange(n) * 0.02 + 5.0 if time is None else time
    a = np.linspace(0, np.pi, n)
    xy = np.column_stack([np.cos(a), np.sin(a)]) if loc is None else loc
    b = np.column_stack([3 + np.sin(a), 4 + np.cos(a), -40 + a]) if mag is None else mag
    (folder / f"{name}-time.csv").write_text("".join(f"{v:.2f}\n" for v in t))
    (folder / f"{name}-loc.csv").write_text("".join(f"{x:.5f},{y:.5f}\n" for x, y in xy))
    (folder / f"{name}-mag.csv").write_text("".join(f"{x:.4f},{y:.4f},{z:.4f}\n" for x, y, z in b))
    return folder / f"{name}-mag.csv", t, xy, b


def test_reads_a_sequence_without_laser(tmp_path):
    path, t, xy, b = write_sequence(tmp_path)
    assert detect_format(path) == "magcsv"
    rec = load_recording(path)
    assert rec.step_count == 50 and rec.beam_count == 0 and not rec.has_laser and rec.has_mag
    np.testing.assert_allclose(rec.time, t - t[0], atol=1e-9)
    np.testing.assert_allclose(rec.pose[:, :2], np.round(xy, 5), atol=1e-6)
    np.testing.assert_allclose(rec.mag_planar, np.hypot(np.round(b[:, 0], 4), np.round(b[:, 1], 4)), rtol=1e-6)
    assert rec.metadata["mag_frame"] == "world" and rec.metadata["mag_unit"] == "uT"
    # a counter-clockwise half circle: heading = position angle + 90 deg, speed = arc length / time
    a = np.arctan2(xy[:, 1], xy[:, 0])
    inner = slice(12, 38)
    np.testing.assert_allclose(np.unwrap(rec.pose[inner, 2]), a[inner] + np.pi / 2, atol=0.02)
    speed = np.pi / 49 / 0.02
    np.testing.assert_allclose(rec.control[inner, 1], speed, rtol=0.02)
    # the exact odometry integrates back to the reference path
    dr = rec.dead_reckoning(start=rec.pose[0], restart_at_hijack=False)
    assert np.max(np.hypot(*(dr[:, :2] - rec.pose[:, :2]).T)) < 0.05


def test_engine_does_not_take_a_world_frame_field_for_a_compass(tmp_path):
    from magslam_warp.engine.engine import compass_headings

    rec = load_recording(write_sequence(tmp_path)[0])
    assert np.all(np.isnan(compass_headings(rec)))


@pytest.mark.parametrize("which,text,where", [
    ("mag", "1.0,2.0\n", "1-mag.csv:1: expected 3 comma-separated number(s), got 2"),
    ("loc", "0.1,abc\n", "1-loc.csv:1: not a number"),
    ("time", "0.0\nnan\n", "1-time.csv:2: non-finite value"),
    ("time", "0.0\n0.5\n0.4\n", "1-time.csv:3: time goes backwards"),
])
def test_bad_rows_name_the_file_and_line(tmp_path, which, text, where):
    path, *_ = write_sequence(tmp_path, n=3)
    (tmp_path / f"1-{which}.csv").write_text(text)
    with pytest.raises(MagslamError) as exc:
        read_magnetic_csv(path)
    assert where in str(exc.value) and "\n" not in str(exc.value)


def test_files_of_different_lengths_and_missing_companions(tmp_path):
    path, *_ = write_sequence(tmp_path, n=5)
    (tmp_path / "1-loc.csv").write_text("0,0\n1,1\n")
    with pytest.raises(MagslamError, match="5 times, 2 positions and 5 field rows"):
        read_magnetic_csv(path)
    (tmp_path / "1-time.csv").unlink()
    with pytest.raises(MagslamError, match="1-time.csv: no such file"):
        read_magnetic_csv(path)
    with pytest.raises(MagslamError, match="named by its S-mag.csv"):
        read_magnetic_csv(tmp_path / "1-loc.csv")
    (tmp_path / "2-mag.csv").write_text("")
    (tmp_path / "2-loc.csv").write_text("")
    (tmp_path / "2-time.csv").write_text("")
    with pytest.raises(MagslamError, match="2-time.csv: no rows"):
        read_magnetic_csv(tmp_path / "2-mag.csv")


def test_tangent_heading_holds_while_standing():
    xy = np.array([[0, 0]] * 5 + [[0.1 * k, 0] for k in range(1, 20)] + [[1.9, 0]] * 5, float)
    yaw = tangent_heading(xy, 2)
    assert np.allclose(yaw, 0.0)


def test_magnetic_map_means_round_trip_and_errors(tmp_path):
    xy = np.array([[0.05, 0.05], [0.15, 0.05], [0.06, 0.04], [1.0, 1.0]])
    m = magnetic_map_from_samples(xy, [1.0, 2.0, 3.0, np.nan], 0.1, margin=0.0)
    assert m.mean.shape == (1, 2) and m.count.tolist() == [[2, 1]]
    np.testing.assert_allclose(m.mean, [[2.0, 2.0]])
    path = write_magnetic_map(tmp_path / "m.npz", m)
    back = read_magnetic_map(path)
    assert isinstance(back, MagneticMap) and np.array_equal(back.mean, m.mean, equal_nan=True)
    assert (back.origin_x, back.origin_y, back.cell_size, back.unit) == (m.origin_x, m.origin_y, 0.1, "uT")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MagslamError, match="junk.npz: not a magnetic map"):
        read_magnetic_map(tmp_path / "junk.npz")
    with zipfile.ZipFile(tmp_path / "packed.npz", "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("mean.npy", b"\0" * 1000)
    with pytest.raises(MagslamError, match="compressed"):
        read_magnetic_map(tmp_path / "packed.npz")
    np.savez(tmp_path / "other.npz", mean=np.zeros((2, 2), np.float32))
    with pytest.raises(MagslamError, match="missing"):
        read_magnetic_map(tmp_path / "other.npz")


def test_summary_of_a_recording_without_laser(tmp_path):
    from magslam_warp.io import summarize

    s = summarize(load_recording(write_sequence(tmp_path)[0]))
    assert s["beams"] == 0 and s["angle_min_deg"] is None and not s["sensors"]["laser"]
    assert s["sensors"]["magnetometer"] and s["format"] == "magcsv"


def test_a_move_beyond_float32_is_one_error_at_its_step(tmp_path):
    """Each position fits float32, the move between two of them does not (3e38 m then -3e38 m): the
    speed overflowed the float32 cast with NumPy's warning, then 'not finite at step 25'; now one
    error naming the file, the step and the value, and no warning."""
    import warnings

    loc = np.column_stack([np.linspace(0.0, 1.0, 50), np.zeros(50)])
    loc[25], loc[26] = (3e38, 0.0), (-3e38, 0.0)
    write_sequence(tmp_path, loc=loc)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(MagslamError, match=r"1-mag\.csv: control \(dt, speed, turn rate\) of step 25 \[.*\] is "
                                               r"beyond float32$"):
            read_magnetic_csv(tmp_path / "1-mag.csv")
