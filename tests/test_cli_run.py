"""The `run` command end to end on a short simulated recording with one marked hijack.

One real CLI process (few particles, CPU) writes maps, trajectories, figures, summary.json and the
Foxglove MCAP; the tests read every output back in the convention its consumers use: the MCAP
with mcap's ROS 2 decoder, the maps as map_server reads them, the trajectories as evo reads TUM.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from magslam_warp.engine import FilterConfig, RunSpec, run_batch
from magslam_warp.writers.rosmap import logodds_to_trinary, read_ros_map
from magslam_warp.writers.tum import read_tum
from run_fixtures import hijacked_recording

PARTICLES, HIJACK_PARTICLES, RELOC = 20, 150, 10
FILTER = ["--map", "shared", "--particles", str(PARTICLES), "--hijack-particles", str(HIJACK_PARTICLES),
          "--reloc-iterations", str(RELOC), "--device", "cpu", "--seed", "5"]
CONFIG = FilterConfig().replace(particle_count=PARTICLES, hijack_particle_count=HIJACK_PARTICLES,
                                reloc_iterations=RELOC)
STEPS, HIJACK = 200, 150


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    from magslam_warp.io import save_recording

    folder = tmp_path_factory.mktemp("run")
    save_recording(hijacked_recording(), folder / "short.txt")
    return folder


@pytest.fixture(scope="module")
def recording(folder):
    """The recording as the command reads it back from the text log."""
    from magslam_warp.io import load_recording

    return load_recording(folder / "short.txt")


@pytest.fixture(scope="module")
def done(folder):
    """One `magslam-warp run --viz` in its own process (so Warp's start-up output is its own)."""
    out = folder / "out"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "magslam_warp.cli.main", "run", str(folder / "short.txt"),
                           *FILTER, "--out", str(out), "--viz", str(out / "viz.mcap"),
                           "--viz-map-every", "1"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return folder, out, proc


@pytest.fixture(scope="module")
def reference_runs(recording):
    """The same two runs straight from the engine (the CLI must write exactly these)."""
    specs = [RunSpec(seed=5, mode="laser"), RunSpec(seed=5, mode="laser+mag")]
    return run_batch(recording, CONFIG, specs, device="cpu", keep_maps=True)


def test_files_summary_and_console(done):
    _, out, proc = done
    names = {p.name for p in out.iterdir()}
    expect = {"map_laser.pgm", "map_laser.yaml", "map_laser.png", "map_laser_mag.pgm", "map_laser_mag.yaml",
              "map_laser_mag.png", "trajectory_laser.tum", "trajectory_laser_mag.tum", "reference.tum",
              "fig5_segments.png", "fig6_particles.png", "fig7_final_maps.png", "summary.json", "viz.mcap"}
    assert names == expect                      # and no temporary file left behind
    for name in expect:
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["files"]) == expect
    assert summary["viz"]["messages"]["/laser/particles"] == STEPS and len(summary["viz"]["messages"]) == 22
    assert [m["mode"] for m in summary["modes"]] == ["laser", "laser+mag"]
    for m in summary["modes"]:
        assert m["steps"] == STEPS and 0 <= m["ate_m"] < 50
        [h] = m["hijacks"]
        assert (h["entry"], h["step"]) == (HIJACK, HIJACK)
        assert h["post_hijack_iterations"] == STEPS - HIJACK and isinstance(h["loop_closed"], bool)
        assert 0 <= h["error_after_reloc_m"] < 50 and 0 <= h["yaw_error_after_reloc_deg"] <= 180
    assert summary["segments"] == [{"label": "segment 1", "steps": [0, HIJACK]},
                                   {"label": "segment 2", "steps": [HIJACK, STEPS]}]
    assert "laser+mag: ATE" in proc.stdout and f"hijack at step {HIJACK}" in proc.stdout
    # Warp's start-up and module-load chatter stays off the console
    for text in (proc.stdout, proc.stderr):
        assert "Module " not in text and "initialized" not in text and "Traceback" not in text


def test_tum_files_are_the_runs_in_evo_format(done, recording, reference_runs):
    _, out, _ = done
    for mode, run in zip(("laser", "laser_mag"), reference_runs):
        path = out / f"trajectory_{mode}.tum"
        lines = [l for l in path.read_text().splitlines() if not l.startswith("#")]
        assert len(lines) == STEPS                                  # one pose per step
        rows = np.array([[float(v) for v in l.split(" ")] for l in lines])
        assert rows.shape == (STEPS, 8)                             # t x y z qx qy qz qw
        np.testing.assert_allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0, atol=1e-12)
        assert np.all(rows[:, 3] == 0) and np.all(rows[:, 4:6] == 0)
        t, poses = read_tum(path)
        np.testing.assert_array_equal(t, recording.time)
        np.testing.assert_array_equal(poses[:, :2], run.trajectory[:, :2])   # the engine's run, same seed
        dyaw = (poses[:, 2] - run.trajectory[:, 2] + math.pi) % (2 * math.pi) - math.pi
        assert np.max(np.abs(dyaw)) < 1e-9
    t, ref = read_tum(out / "reference.tum")
    np.testing.assert_array_equal(t, recording.time)
    np.testing.assert_allclose(ref[:, :2], recording.pose[:, :2].astype(np.float64))


def test_ros_maps_round_trip(done, reference_runs):
    _, out, _ = done
    for mode, run in zip(("laser", "laser_mag"), reference_runs):
        occupancy, resolution, origin = read_ros_map(out / f"map_{mode}.yaml")
        np.testing.assert_array_equal(occupancy, logodds_to_trinary(run.occupancy))
        assert resolution == pytest.approx(run.grid.cell_size)
        assert origin == (pytest.approx(run.grid.origin_x), pytest.approx(run.grid.origin_y), 0.0)
        assert {-1, 0, 100} <= set(np.unique(occupancy))
        yaml = (out / f"map_{mode}.yaml").read_text()
        for line in (f"image: map_{mode}.pgm", "negate: 0", "occupied_thresh: 0.65", "free_thresh: 0.196"):
            assert line in yaml.splitlines()


class _Mcap:
    """Every message of an MCAP, raw per topic; decoded on demand with mcap_ros2's standard decoder
    (decoding all of them is slow: the decoder reads an occupancy grid one cell at a time)."""

    def __init__(self, path):
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            self.summary = reader.get_summary()
            self.raw: dict[str, list] = {}
            for schema, channel, message in reader.iter_messages():
                self.raw.setdefault(channel.topic, []).append((schema, message.log_time, message.data))
        self._factory, self._decoders = DecoderFactory(), {}

    def decoded(self, topic, index):
        schema, _, data = self.raw[topic][index]
        if schema.id not in self._decoders:
            self._decoders[schema.id] = self._factory.decoder_for("cdr", schema)
        return self._decoders[schema.id](data)


def test_viz_mcap_channels_counts_and_samples(done, recording, reference_runs):
    _, out, _ = done
    mcap = _Mcap(out / "viz.mcap")
    summary = mcap.summary
    want = {"/tf": "tf2_msgs/msg/TFMessage", "/reference/pose": "geometry_msgs/msg/PoseStamped"}
    for ns in ("/laser", "/laser_mag", "/reference"):
        want |= {f"{ns}/path/segment_{k}": "nav_msgs/msg/Path" for k in (1, 2)}
    for ns in ("laser", "laser_mag"):
        want |= {f"/{ns}/map": "nav_msgs/msg/OccupancyGrid", f"/{ns}/mag_map": "nav_msgs/msg/OccupancyGrid",
                 f"/{ns}/mag_grid": "foxglove_msgs/msg/Grid", f"/{ns}/particles": "geometry_msgs/msg/PoseArray",
                 f"/{ns}/pose": "geometry_msgs/msg/PoseStamped", f"/{ns}/odometry": "nav_msgs/msg/Odometry",
                 f"/{ns}/scan": "sensor_msgs/msg/LaserScan"}
    assert {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()} == want
    # one message per step (--viz-map-every 1); each path segment over the steps on its side of the hijack
    segments = {"segment_1": range(HIJACK), "segment_2": range(HIJACK, STEPS)}
    steps_of = {t: segments[t.rsplit("/", 1)[1]] if "/segment_" in t else range(STEPS) for t in want}
    assert {t: len(m) for t, m in mcap.raw.items()} == {t: len(r) for t, r in steps_of.items()}
    assert all(sc.encoding == "ros2msg" for sc in summary.schemas.values())
    assert all(ch.message_encoding == "cdr" for ch in summary.channels.values())
    stamps = [int(round(float(t) * 1e9)) for t in recording.time]
    for topic, messages in mcap.raw.items():
        assert [t for _, t, _ in messages] == [stamps[i] for i in steps_of[topic]], topic
    for ns, run in zip(("laser", "laser_mag"), reference_runs):
        clouds = [len(mcap.decoded(f"/{ns}/particles", i).poses) for i in range(STEPS)]
        assert clouds[:HIJACK] == [PARTICLES] * HIJACK
        assert clouds[HIJACK] == HIJACK_PARTICLES                  # the uniform spread after the hijack ...
        assert clouds[-1] == PARTICLES                             # ... and back to the mapping set
        spread = np.array([[p.position.x, p.position.y] for p in mcap.decoded(f"/{ns}/particles", HIJACK).poses])
        assert np.ptp(spread[:, 0]) > 4.0                          # over the mapped hallway, not at one spot
        grid = mcap.decoded(f"/{ns}/map", STEPS - 1)
        assert (grid.info.width, grid.info.height) == (run.grid.width, run.grid.height)
        assert grid.info.resolution == pytest.approx(run.grid.cell_size)
        assert grid.info.origin.position.x == pytest.approx(run.grid.origin_x)
        assert grid.info.origin.position.y == pytest.approx(run.grid.origin_y)
        assert grid.header.frame_id == "map"
        cells = run.grid.width * run.grid.height
        final = np.array(grid.data, np.int8)
        # the grid's data is the message's last field: the raw tail of each message is its map
        tails = [np.frombuffer(data[-cells:], np.int8) for _, _, data in mcap.raw[f"/{ns}/map"]]
        np.testing.assert_array_equal(tails[-1], final)
        # the map grows (a cell whose evidence sums back to log-odds 0 shows unknown again, so the
        # count need not rise every step) and stands still while the run relocalizes; since
        # no-return beams stop at mapped walls it grows by ~1.3x from step 0 to the hijack here
        # (1978 -> 2642 known cells measured), no longer by the 2x the fans through walls gave
        known = [int(np.sum(t >= 0)) for t in tails]
        assert 0 < known[0] and 1.15 * known[0] < known[HIJACK - 1] < known[-1], known[::25]
        frozen = np.flatnonzero(run.relocalizing)
        assert frozen[0] == HIJACK and frozen.size == RELOC
        for e in frozen:
            np.testing.assert_array_equal(tails[e], tails[HIJACK - 1])
        assert not np.array_equal(tails[frozen[-1] + 1], tails[HIJACK - 1])
        # the replayed map agrees with the engine's final map on most cells both call occupied
        engine_occ = run.occupancy.ravel() > 0.5
        replay_occ = final > 65
        assert np.sum(engine_occ & replay_occ) > 0.8 * min(engine_occ.sum(), replay_occ.sum())
        paths = [mcap.decoded(f"/{ns}/path/segment_1", HIJACK - 1), mcap.decoded(f"/{ns}/path/segment_2", STEPS - HIJACK - 1)]
        assert [len(p.poses) for p in paths] == [HIJACK, STEPS - HIJACK] and paths[1].header.frame_id == "map"
        np.testing.assert_allclose([[p.pose.position.x, p.pose.position.y] for path in paths for p in path.poses],
                                   run.trajectory[:, :2], atol=1e-9)
        # the estimate as evo reads it: a PoseStamped and an Odometry per step
        for topic, pose_of in ((f"/{ns}/pose", lambda m: m.pose), (f"/{ns}/odometry", lambda m: m.pose.pose)):
            for i in (0, HIJACK, STEPS - 1):
                p = pose_of(mcap.decoded(topic, i))
                np.testing.assert_allclose([p.position.x, p.position.y, 2 * math.atan2(p.orientation.z, p.orientation.w)],
                                           run.trajectory[i], atol=1e-6)
        scan = mcap.decoded(f"/{ns}/scan", 7)
        assert scan.header.frame_id == f"{ns}/base_link" and len(scan.ranges) == recording.beam_count
        np.testing.assert_array_equal(np.float32(scan.ranges), recording.ranges[7])
        mag = np.array(mcap.decoded(f"/{ns}/mag_map", STEPS - 1).data)
        assert set(np.unique(mag)) <= set(range(-1, 101)) and np.sum(mag >= 0) > 10
    assert len(mcap.decoded("/reference/path/segment_1", HIJACK - 1).poses) == HIJACK
    assert len(mcap.decoded("/reference/path/segment_2", STEPS - HIJACK - 1).poses) == STEPS - HIJACK
    tf = mcap.decoded("/tf", HIJACK + 20)
    pairs = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
    assert pairs == [("map", "laser/odom"), ("laser/odom", "laser/base_link"), ("map", "laser_mag/odom"),
                     ("laser_mag/odom", "laser_mag/base_link"), ("map", "ground_truth")]
    # map -> odom -> base_link composes to the estimate of the step
    est = reference_runs[0].trajectory[HIJACK + 20]
    a, b = tf.transforms[0].transform, tf.transforms[1].transform
    yaw_a = 2 * math.atan2(a.rotation.z, a.rotation.w)
    x = a.translation.x + math.cos(yaw_a) * b.translation.x - math.sin(yaw_a) * b.translation.y
    y = a.translation.y + math.sin(yaw_a) * b.translation.x + math.cos(yaw_a) * b.translation.y
    assert (x, y) == (pytest.approx(est[0], abs=1e-6), pytest.approx(est[1], abs=1e-6))


def test_same_seed_same_files_without_viz(done, tmp_path):
    """The --viz path steps the engine itself; a plain run must give byte-identical trajectories."""
    folder, out, _ = done
    res = CliRunner().invoke(app, ["run", str(folder / "short.txt"), *FILTER, "--out", str(tmp_path),
                                   "--no-figures", "--no-segments", "--mode", "laser"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "trajectory_laser.tum").read_bytes() == (out / "trajectory_laser.tum").read_bytes()
    assert (tmp_path / "map_laser.pgm").read_bytes() == (out / "map_laser.pgm").read_bytes()
    assert not (tmp_path / "fig5_segments.png").exists()


def test_map_particle_runs_gmappings_filter_with_the_other_options_on_top(folder, recording, tmp_path):
    """--map particle --proposal none: the trajectory written is the engine's for design_config's
    particle design with the command's particle counts; an unknown design is a one-line error."""
    from magslam_warp.engine.config import design_config

    res = CliRunner().invoke(app, ["run", str(folder / "short.txt"), *FILTER, "--out", str(tmp_path), "--map",
                                   "particle", "--proposal", "none", "--no-figures", "--no-segments",
                                   "--mode", "laser"])
    assert res.exit_code == 0, res.output
    config = design_config("particle", "none").replace(particle_count=PARTICLES,
                                                       hijack_particle_count=HIJACK_PARTICLES, reloc_iterations=RELOC)
    want, = run_batch(recording, config, [RunSpec(seed=5, mode="laser")], device="cpu")
    _, poses = read_tum(tmp_path / "trajectory_laser.tum")
    np.testing.assert_allclose(poses[:, :2], want.trajectory[:, :2], atol=1e-5)
    bad = CliRunner().invoke(app, ["run", str(folder / "short.txt"), "--map", "tree", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "unknown map design 'tree'" in bad.output


@pytest.mark.parametrize("args, needle", [
    (["--viz", "OUT/viz.txt"], "viz.txt: the Foxglove file must end in .mcap"),
    (["--mode", "sonar"], "unknown mode 'sonar'"),
    (["--viz-map-every", "0", "--viz", "OUT/v.mcap"], "map interval"),
])
def test_bad_options(done, tmp_path, args, needle):
    folder, _, _ = done
    args = [a.replace("OUT", str(tmp_path)) for a in args]
    res = CliRunner().invoke(app, ["run", str(folder / "short.txt"), *FILTER, "--out", str(tmp_path / "o"), *args])
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.output
    assert not (tmp_path / "o" / "summary.json").exists()


def test_missing_and_broken_recordings(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["run", str(tmp_path / "nope.txt"), "--device", "cpu", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "nope.txt" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    (tmp_path / "bad.mcap").write_bytes(b"not an mcap file")
    res = runner.invoke(app, ["run", str(tmp_path / "bad.mcap"), "--device", "cpu", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "bad.mcap" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.output


def test_recording_without_poses_or_magnetometer(tmp_path):
    """A bare laser log (like a CARMEN file without truth): laser mode works, the mag modes are refused."""
    import dataclasses

    from magslam_warp.io import save_recording

    rec = hijacked_recording().slice(0, 60)
    bare = dataclasses.replace(rec, pose=None, pose_kind=None, mag=np.full_like(rec.mag, np.nan),
                               compass=np.full_like(rec.compass, np.nan))
    save_recording(bare, tmp_path / "bare.txt")
    runner = CliRunner()
    res = runner.invoke(app, ["run", str(tmp_path / "bare.txt"), *FILTER, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "mode laser+mag needs magnetometer readings" in res.stderr
    res = runner.invoke(app, ["run", str(tmp_path / "bare.txt"), *FILTER, "--mode", "laser", "--out", str(tmp_path / "o"),
                              "--viz", str(tmp_path / "o" / "v.mcap")])
    assert res.exit_code == 0, res.output
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert names == {"map_laser.pgm", "map_laser.yaml", "map_laser.png", "trajectory_laser.tum", "summary.json", "v.mcap"}
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["modes"][0]["ate_m"] is None and summary["modes"][0]["hijacks"] == [] and summary["segments"] == []
    from magslam_warp.io import load_recording
    from magslam_warp.writers.foxglove import default_map_every

    messages = summary["viz"]["messages"]
    assert set(messages) == {"/tf", "/laser/map", "/laser/mag_map", "/laser/mag_grid", "/laser/particles",
                             "/laser/pose", "/laser/odometry", "/laser/path/segment_1", "/laser/scan"}
    every = default_map_every(load_recording(tmp_path / "bare.txt"))    # about one map per second
    assert 1 < every < 60
    maps = len(range(0, 60, every)) + (59 % every != 0)
    assert {t: n for t, n in messages.items() if n != 60} == {
        "/laser/map": maps, "/laser/mag_map": maps, "/laser/mag_grid": maps, "/laser/path/segment_1": maps}


def test_summary_lists_a_viz_file_outside_the_run_folder_where_it_is(tmp_path, monkeypatch):
    """`--viz v.mcap` is relative to the working directory, not to --out: summary.json must not list
    it as a file of the run folder."""
    from magslam_warp.io import save_recording

    save_recording(hijacked_recording().slice(0, 40), tmp_path / "short.txt")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    res = CliRunner().invoke(app, ["run", str(tmp_path / "short.txt"), *FILTER, "--mode", "laser", "--no-figures",
                                   "--out", str(tmp_path / "o"), "--viz", "v.mcap", "--json"])
    assert res.exit_code == 0, res.output
    assert (work / "v.mcap").is_file() and not (tmp_path / "o" / "v.mcap").exists()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert json.loads(res.stdout) == summary                # --json: the summary on stdout, nothing else
    assert summary["out_dir"] == str(tmp_path / "o")
    assert str(work / "v.mcap") in summary["files"] and "v.mcap" not in summary["files"]
    assert summary["viz"]["path"] == str(work / "v.mcap") and summary["viz"]["map_every"] >= 1
    assert "trajectory_laser.tum" in summary["files"]       # the run folder's own files by name


def test_progress_is_a_rich_bar_on_a_terminal_and_plain_lines_in_a_log():
    import io

    from magslam_warp.cli.cmd_run import PhaseProgress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    bar = PhaseProgress(tty, min_interval_s=0.0)
    for done in (0, 50, 100):
        bar("filter", done, 100)
    bar("viz", 3, 10)
    bar.close()
    drawn = tty.getvalue()
    assert "filter steps" in drawn and "100/100" in drawn and "foxglove steps" in drawn and "3/10" in drawn
    assert "\u2501" in drawn and "[#" not in drawn              # rich's bar, not a hand-drawn one
    assert drawn.endswith("\x1b[?25h")                          # closed: the cursor is shown again
    plain = io.StringIO()
    bar = PhaseProgress(plain)
    for done in range(0, 101, 5):
        bar("filter", done, 100)
    lines = plain.getvalue().splitlines()
    assert lines[0] == "run: filter steps 0/100" and lines[-1].startswith("run: filter steps 100/100")
    assert len(lines) == 11 and "\x1b" not in plain.getvalue()     # a line per tenth, no escape codes


def test_the_default_design_is_the_particle_design(folder, recording, tmp_path):
    """Without --map the command runs cli.common.DEFAULT_MAP_DESIGN, GMapping's filter (the design that
    measures best on real logs), not FilterConfig()'s paper filter: the trajectory is the engine's for
    design_config('particle') with the command's other options on top."""
    from magslam_warp.cli.common import DEFAULT_MAP_DESIGN
    from magslam_warp.engine.config import design_config

    assert DEFAULT_MAP_DESIGN == "particle"
    args = [a for a in FILTER if a not in ("--map", "shared")]
    res = CliRunner().invoke(app, ["run", str(folder / "short.txt"), *args, "--out", str(tmp_path), "--no-figures",
                                   "--no-segments", "--mode", "laser"])
    assert res.exit_code == 0, res.output
    config = design_config("particle").replace(particle_count=PARTICLES, hijack_particle_count=HIJACK_PARTICLES,
                                               reloc_iterations=RELOC)
    assert config.map_design == "particle" and config.proposal == "scanmatch"
    want, = run_batch(recording, config, [RunSpec(seed=5, mode="laser")], device="cpu")
    _, poses = read_tum(tmp_path / "trajectory_laser.tum")
    np.testing.assert_allclose(poses, want.trajectory, atol=1e-4)
