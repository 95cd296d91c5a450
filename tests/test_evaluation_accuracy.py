"""ATE against a NumPy reference, reference-pose files, and the `eval` command end to end (CPU, tiny)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from magslam_warp.errors import MagslamError
from magslam_warp.evaluation.accuracy import absolute_trajectory_error, odometry_error, poses_outside
from magslam_warp.engine import GridSpec
from magslam_warp.io import load_recording
from magslam_warp.io.reference import find_reference, read_reference

runner = CliRunner()


def kabsch_rmse(est: np.ndarray, ref: np.ndarray) -> float:
    """Independent reference: SVD Kabsch (no scale, proper rotation), then the RMSE."""
    mu_e, mu_r = est.mean(0), ref.mean(0)
    u, _, vt = np.linalg.svd((est - mu_e).T @ (ref - mu_r))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, d]) @ u.T
    res = (est - mu_e) @ rot.T + mu_r - ref
    return float(np.sqrt(np.mean(np.sum(res * res, axis=1))))


def test_ate_matches_an_svd_kabsch_and_ignores_a_rigid_motion():
    rng = np.random.default_rng(0)
    ref = np.cumsum(rng.normal(0, 1, (200, 2)), axis=0)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    est = (ref + rng.normal(0, 0.2, ref.shape)) @ rot.T + [5.0, -3.0]
    ate = absolute_trajectory_error(est, ref)
    assert ate.rmse_m == pytest.approx(kabsch_rmse(est, ref), rel=1e-9)
    assert 0.25 < ate.rmse_m < 0.32 and ate.poses == 200 and ate.median_m < ate.rmse_m < ate.max_m  # 0.2 m per axis
    assert absolute_trajectory_error(ref @ rot.T + 1.0, ref).rmse_m == pytest.approx(0.0, abs=1e-9)
    # rows without a reference are left out
    ref_nan = ref.copy()
    ref_nan[::2] = np.nan
    assert absolute_trajectory_error(est, ref_nan).poses == 100
    with pytest.raises(MagslamError, match="ATE: need at least 2 poses with a reference, got 1"):
        absolute_trajectory_error(est[:1], ref[:1])


def test_poses_outside_the_grid():
    grid = GridSpec(-1.0, -1.0, 0.5, 4, 4)            # covers [-1, 1) x [-1, 1)
    assert poses_outside(np.array([[0, 0, 0], [0.99, -1.0, 0], [1.0, 0, 0], [0, -1.01, 0]]), grid) == 2


def flaser(ts, x, y, th, beams=9):
    r = " ".join(["2.5"] * beams)
    return f"FLASER {beams} {r} {x} {y} {th} {x} {y} {th} {ts} nohost {ts}"


@pytest.fixture
def small_log(tmp_path):
    """A robot driving a 2 m arc in a small room: NAME_raw.log with NAME_ref.txt beside it."""
    lines, ref = [], []
    for k in range(12):
        th = 0.05 * k
        x, y = round(0.15 * k, 6), round(0.01 * k * k, 6)
        lines.append(flaser(10.0 + 0.5 * k, x, y, th))
        ref.append(f"{k} {10.0 + 0.5 * k} {x + 0.02 * k} {y} {th}")
    log = tmp_path / "room_raw.log"
    log.write_text("\n".join(lines) + "\n")
    (tmp_path / "room_ref.txt").write_text("\n".join(ref) + "\n")
    return log


def test_reference_files_by_index_and_by_time(small_log, tmp_path):
    rec = load_recording(small_log)
    assert find_reference(small_log) == tmp_path / "room_ref.txt"
    ref = read_reference(tmp_path / "room_ref.txt", rec)
    assert ref.association == "index" and ref.matched == 12
    np.testing.assert_allclose(ref.pose[3], [0.15 * 3 + 0.06, 0.09, 0.15])
    # TUM, by time: a stamp half-way between two reference stamps takes the interpolated pose
    tum = tmp_path / "room.tum"
    tum.write_text("# t x y z qx qy qz qw\n" + "\n".join(
        f"{10.0 + 0.5 * k - 0.25} {k} 0 0 0 0 {np.sin(0.05 * k):.12f} {np.cos(0.05 * k):.12f}" for k in range(13)))
    ref = read_reference(tum, rec)
    assert ref.association == "time" and ref.matched == 12
    np.testing.assert_allclose(ref.pose[:, 0], np.arange(12) + 0.5)
    np.testing.assert_allclose(ref.pose[:, 2], 0.1 * (np.arange(12) + 0.5), atol=1e-9)
    (tmp_path / "bad.txt").write_text("0 1 2 3\n")
    with pytest.raises(MagslamError, match=r"bad\.txt:1: expected 5 numbers \(index timestamp x y theta\) or 8"):
        read_reference(tmp_path / "bad.txt", rec)
    (tmp_path / "late.txt").write_text("0 1 0 0 0\n12 1 0 0 0\n")
    with pytest.raises(MagslamError, match=r"late\.txt:2: scan index 12 must be an integer in \(0, 12\)"):
        read_reference(tmp_path / "late.txt", rec)


def test_a_log_takes_the_reference_beside_it_and_a_folder_sweep_skips_the_reference(small_log, tmp_path):
    import gzip

    from magslam_warp.io.reference import is_reference_file, with_reference
    from magslam_warp.sweep.plan import discover_recordings

    rec = load_recording(small_log)
    assert rec.pose is None
    got = with_reference(rec, small_log)
    assert got.pose_kind == "reference" and got.pose.shape == (12, 3)
    np.testing.assert_allclose(got.pose[3], [0.15 * 3 + 0.06, 0.09, 0.15], rtol=1e-6)
    assert got.metadata["reference"] == "room_ref.txt (index, 12 of 12 scans)" and "reference" not in rec.metadata
    assert with_reference(got, small_log) is got                      # poses of its own are kept
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "x.log").write_bytes(small_log.read_bytes())
    assert with_reference(load_recording(lone / "x.log"), lone / "x.log").pose is None
    # a folder of real logs: gzipped CARMEN logs are found, their reference files are not recordings,
    # a *_ref.txt without a log beside it is still a recording
    site = tmp_path / "site"
    site.mkdir()
    with gzip.open(site / "hall_raw.log.gz", "wb") as fh:
        fh.write(small_log.read_bytes())
    (site / "hall_ref.txt").write_bytes((tmp_path / "room_ref.txt").read_bytes())
    (site / "solo_ref.txt").write_text("Laser 0 0 1 1 1\n")
    (site / "notes.gz").write_bytes(b"")
    assert is_reference_file(site / "hall_ref.txt") and not is_reference_file(site / "solo_ref.txt")
    found = discover_recordings([site])
    assert [(s.name, s.format) for s in found] == [("hall_raw-log", "carmen"), ("solo_ref-txt", "text")]
    from magslam_warp.sweep.runner import default_loader

    assert default_loader(found[0]).pose_kind == "reference"          # the sweep evaluates against it


def test_tum_reference_is_matched_by_index_where_the_clock_was_derived(tmp_path):
    lines = [f"ODOM {0.1 * k} 0 0 0 0 0 1.13486e+09 nohost 1.13486e+09\n" + flaser("1.13486e+09", 0.1 * k, 0, 0)
             for k in range(6)]
    (tmp_path / "q.log").write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(tmp_path / "q.log")
    assert rec.metadata["time_repair"] == "clock"
    tum = tmp_path / "q.tum"
    tum.write_text("\n".join(f"1.13486e+09 {0.1 * k} 0 0 0 0 0 1" for k in range(6)))
    with pytest.warns(UserWarning, match="time stamps are unusable; TUM poses matched by scan index"):
        ref = read_reference(tum, rec)
    assert ref.association == "index" and ref.matched == 6


def test_eval_command_writes_the_table_and_is_repeatable(small_log, tmp_path):
    args = ["eval", str(small_log), "--seeds", "2", "--particles", "8", "--device", "cpu", "--no-isolate",
            "--set", "hijack_particle_count=8", "--set", "max_range=4"]
    result = runner.invoke(app, args + ["--out", str(tmp_path / "a")])
    assert result.exit_code == 0, result.output
    assert "| room | 0 | laser | 12 |" in result.output and "index: room_ref.txt (12 poses)" in result.output
    data = json.loads((tmp_path / "a" / "accuracy.json").read_text())
    assert [r["seed"] for r in data["runs"]] == [0, 1]
    assert data["config"]["max_range"] == 4.0 and data["config"]["particle_count"] == 8
    rec = load_recording(small_log)
    ref = read_reference(tmp_path / "room_ref.txt", rec).pose
    assert data["odometry"]["room"]["rmse_m"] == pytest.approx(odometry_error(rec, ref).rmse_m)
    assert all(r["outside_grid"] == 0 for r in data["runs"])
    for name in ("accuracy.md", "accuracy.csv", "room_laser_seed0.tum", "room_laser_seed1.tum"):
        assert (tmp_path / "a" / name).is_file()
    again = runner.invoke(app, args + ["--seeds", "1", "--out", str(tmp_path / "b")])
    assert again.exit_code == 0, again.output
    first = json.loads((tmp_path / "b" / "accuracy.json").read_text())["runs"][0]
    assert first["ate_rmse_m"] == data["runs"][0]["ate_rmse_m"]       # same seed, same result


def test_eval_runs_each_seed_in_its_own_process(small_log, tmp_path):
    result = runner.invoke(app, ["eval", str(small_log), "--seeds", "1", "--particles", "4", "--device", "cpu",
                                 "--set", "hijack_particle_count=4", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    run = json.loads((tmp_path / "o" / "accuracy.json").read_text())["runs"][0]
    assert run["peak_rss_mb"] > 0 and run["wall_s"] > 0 and run["device"] == "cpu"


@pytest.mark.parametrize("extra, message", [
    (["--set", "no_such_field=1"], "--set no_such_field: not a FilterConfig field"),
    (["--set", "max_range=far"], "--set max_range='far': expected a float"),
    (["--seeds", "0,0"], "--seeds '0,0': seeds must be distinct integers"),
    (["--reference", "a.txt", "--reference", "b.txt"], "--reference given 2 times for 1 recordings"),
])
def test_eval_bad_options_are_one_line(small_log, extra, message):
    result = runner.invoke(app, ["eval", str(small_log), "--device", "cpu"] + extra)
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [f"magslam-warp: error: {message}" + result.output.strip()
                                                  .split(message, 1)[1]]


def test_eval_failure_inside_a_run_names_the_file(small_log):
    result = runner.invoke(app, ["eval", str(small_log), "--seeds", "1", "--device", "cpu", "--set",
                                 "grid_max_cells=100"])
    assert result.exit_code == 2
    assert result.output.strip().startswith(f"magslam-warp: error: {small_log}: the map would need ")
    assert len(result.output.strip().splitlines()) == 1


def test_eval_without_reference_names_what_it_looked_for(tmp_path):
    log = tmp_path / "lone.log"
    log.write_text(flaser(1.0, 0, 0, 0) + "\n" + flaser(2.0, 0.1, 0, 0) + "\n")
    result = runner.invoke(app, ["eval", str(log), "--device", "cpu"])
    assert result.exit_code == 2
    assert "no reference poses (none in the file, no lone_ref.txt or lone_ref.tum beside it)" in result.output
