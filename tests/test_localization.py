"""Localization on a saved map: a synthetic magnetic field, a map from one pass, another pass localized."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.engine import FilterConfig
from magslam_warp.engine.fixed_map import fixed_maps, occupancy_logodds
from magslam_warp.errors import MagslamError
from magslam_warp.io.magmap import magnetic_map_from_samples, write_magnetic_map
from magslam_warp.run.localization import load_maps, localize, maps_config
from magslam_warp.writers.rosmap import write_ros_map
from magslam_warp.recording import Recording


def field(xy):
    """A smooth anomaly field [uT]: features of ~1 m, spread ~4 uT."""
    x, y = xy[:, 0], xy[:, 1]
    return 20 + 4 * np.sin(2.1 * x) * np.cos(1.7 * y) + 2 * np.sin(0.9 * x + 1.3 * y)


def loop(n=240, radius=1.5, phase=0.0, centre=(2.0, 2.0)):
    """A closed circle driven counter-clockwise, poses and exact controls."""
    a = phase + np.linspace(0, 2 * np.pi, n, endpoint=False)
    pose = np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), a + np.pi / 2])
    dt = 0.1
    step = 2 * np.pi / n
    control = np.column_stack([np.full(n, dt), np.full(n, radius * step / dt), np.full(n, step / dt)])
    control[0] = (0.0, 0.0, 0.0)
    return pose, control


def recording(pose, control, rng, turn_bias=0.0):
    planar = field(pose[:, :2]) + rng.normal(0, 0.2, len(pose))
    ctl = control.copy()
    ctl[1:, 2] += turn_bias           # a gyro bias [rad/s]: dead reckoning drifts
    mag = np.column_stack([planar, np.zeros(len(pose)), np.zeros(len(pose))])
    return Recording(time=np.cumsum(control[:, 0]), ranges=np.zeros((len(pose), 0), np.float32),
                     beam_angles=np.zeros(0, np.float32), range_min=0.0, range_max=1.0, no_return=1.0,
                     control=ctl, mag=mag, pose=pose, pose_kind="ground_truth", metadata={"mag_frame": "world"})


def mag_map_of_passes(rng, cell=0.1):
    samples = []
    for r in (1.2, 1.35, 1.5, 1.65, 1.8):              # a few passes around the ring: a 2-D map
        p, _ = loop(radius=r)
        samples.append(p[:, :2])
    xy = np.concatenate(samples)
    return magnetic_map_from_samples(xy, field(xy) + rng.normal(0, 0.2, len(xy)), cell)


def test_tracking_on_a_saved_magnetic_map_beats_dead_reckoning():
    rng = np.random.default_rng(3)
    m = mag_map_of_passes(rng)
    pose, control = loop(radius=1.5, phase=0.3)
    rec = recording(pose, control, rng, turn_bias=0.02)
    cfg = maps_config(FilterConfig(particle_count=100, hijack_particle_count=100, mag_sigma=0.5), resolution=None,
                      mag_cell=m.cell_size)
    maps = fixed_maps(cfg, mag_mean=m.mean, mag_origin=(m.origin_x, m.origin_y), mag_cell_size=m.cell_size,
                      start=tuple(pose[0]))
    loc = localize(rec, maps, cfg, seeds=range(4), mode="mag", device="cpu")
    dr = rec.dead_reckoning(start=pose[0], restart_at_hijack=False)
    dr_err = np.hypot(*(dr[:, :2] - pose[:, :2]).T)
    # dead reckoning with a 0.02 rad/s gyro bias ends ~0.66 m off after one lap of 9.4 m (inside
    # the filter's turn-rate noise band, so the particles can follow); the magnetic map keeps
    # every seed within 0.45 m at the end (about twice the median seen: 0.24 m)
    assert dr_err[-1] > 0.5
    assert np.all(loc.position_error_m[:, -1] < 0.45)
    assert np.median(loc.position_error_m[:, -60:]) < 0.5 * np.median(dr_err[-60:])


def test_global_localization_on_a_saved_magnetic_map_converges():
    rng = np.random.default_rng(4)
    m = mag_map_of_passes(rng)
    pose, control = loop(radius=1.5, phase=1.0)
    rec = recording(pose, control, rng)
    cfg = maps_config(FilterConfig(particle_count=150, hijack_particle_count=1500, mag_sigma=0.5,
                                   reloc_iterations=60, reloc_min_iterations=30), resolution=None,
                      mag_cell=m.cell_size)
    maps = fixed_maps(cfg, mag_mean=m.mean, mag_origin=(m.origin_x, m.origin_y), mag_cell_size=m.cell_size)
    loc = localize(rec, maps, cfg, seeds=range(4), mode="mag", device="cpu")
    assert loc.relocalizing[:, 0].all()                 # starts from the uniform reset
    # the start is unknown (uniform over the 2-D ring of ~7 m^2); after a lap most seeds are on the pose
    final = loc.position_error_m[:, -1]
    assert np.mean(final < 0.3) >= 0.75, final


def test_maps_from_files_and_their_errors(tmp_path):
    rng = np.random.default_rng(5)
    m = mag_map_of_passes(rng, cell=0.2)
    write_magnetic_map(tmp_path / "m.npz", m)
    occ = np.zeros((40, 50), np.float32)
    occ[0, :] = 4.0                                      # a wall along the bottom
    occ[5:30, 5:40] = -4.0                               # free space
    write_ros_map(tmp_path / "map", occ, type("G", (), {"origin_x": -0.5, "origin_y": -0.5, "cell_size": 0.1})())
    maps, cfg = load_maps(FilterConfig(), occupancy_yaml=tmp_path / "map.yaml", mag_map=tmp_path / "m.npz")
    assert cfg.cell_size == pytest.approx(0.1) and cfg.mag_cell_size == pytest.approx(0.2)
    assert maps.grid.origin_x == pytest.approx(-0.5) and maps.occupancy.shape[0] >= 40
    assert np.all(maps.occupancy[0, :50] == cfg.log_odds_max) and np.all(maps.occupancy[10, 10:30] == cfg.log_odds_min)
    # the magnetic map lands where it was: its value at a known cell centre is kept
    iy, ix = np.argwhere(np.isfinite(m.mean))[0]
    x = m.origin_x + (ix + 0.5) * m.cell_size
    y = m.origin_y + (iy + 0.5) * m.cell_size
    j, i = maps.mag_grid.cell_of(x, y)[1], maps.mag_grid.cell_of(x, y)[0]
    assert np.isfinite(maps.mag_mean[j, i])
    with pytest.raises(MagslamError, match="give --map"):
        load_maps(FilterConfig())
    with pytest.raises(MagslamError, match="no such file"):
        load_maps(FilterConfig(), mag_map=tmp_path / "none.npz")
    assert occupancy_logodds(np.array([-1, 0, 50, 100]), cfg).tolist() == [0.0, cfg.log_odds_min, 0.0, cfg.log_odds_max]


def test_magmap_and_localize_commands(tmp_path):
    import json

    from typer.testing import CliRunner

    from magslam_warp.cli.main import app

    rng = np.random.default_rng(6)
    for name, phase in (("1", 0.0), ("2", 0.5)):
        pose, _ = loop(n=200, phase=phase)
        b = field(pose[:, :2]) + rng.normal(0, 0.2, len(pose))
        (tmp_path / f"{name}-time.csv").write_text("".join(f"{0.1 * k:.2f}\n" for k in range(len(pose))))
        (tmp_path / f"{name}-loc.csv").write_text("".join(f"{x:.5f},{y:.5f}\n" for x, y, _ in pose))
        (tmp_path / f"{name}-mag.csv").write_text("".join(f"{v:.4f},0,-40\n" for v in b))
    runner = CliRunner()
    res = runner.invoke(app, ["magmap", str(tmp_path / "1-mag.csv"), str(tmp_path / "m.npz"), "--cell-size", "0.1"])
    assert res.exit_code == 0, res.output
    start = "2.0,3.5,3.6"                                 # not the true start: the known-pose option is parsed
    res = runner.invoke(app, ["localize", str(tmp_path / "2-mag.csv"), "--mag-map", str(tmp_path / "m.npz"),
                              "--mode", "mag", "--seeds", "2", "--particles", "50", "--device", "cpu",
                              "--start", start, "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [r["seed"] for r in summary["runs"]] == [0, 1] and summary["mode"] == "mag"
    lines = (tmp_path / "out" / "trajectory_s1.tum").read_text().splitlines()
    assert len([ln for ln in lines if not ln.startswith("#")]) == 200 and lines[1].startswith("0.0 2.0 3.5 ")
    bad = runner.invoke(app, ["localize", str(tmp_path / "2-mag.csv"), "--mag-map", str(tmp_path / "m.npz"),
                              "--mode", "laser", "--device", "cpu", "--out", str(tmp_path / "o2")])
    assert bad.exit_code == 2 and "needs laser scans; this recording has none (use --mode mag)" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    bad = runner.invoke(app, ["localize", str(tmp_path / "2-mag.csv"), "--mode", "mag", "--start", "1,2",
                              "--mag-map", str(tmp_path / "m.npz"), "--device", "cpu", "--out", str(tmp_path / "o3")])
    assert bad.exit_code == 2 and "x,y,yaw" in bad.stderr
