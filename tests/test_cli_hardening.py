"""Hostile inputs and options through the CLI: one line, exit 2, nothing blocked, nothing overwritten."""

from __future__ import annotations

import errno
import json
import os
import threading

import pytest
from typer.testing import CliRunner

from io_fixtures import make_recording
from magslam_warp.cli.main import app
from magslam_warp.io import save_recording

runner = CliRunner()


def one_error_line(result, message: str) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("magslam-warp: error: "), result.stderr
    assert message in lines[0], lines[0]
    return lines[0]


class _Unblocker:
    """Opens a FIFO's writing end whenever a reader waits on it, so a reader that wrongly opened the
    FIFO gets an empty file instead of blocking the test forever."""

    def __init__(self, path):
        self.path, self.stop = path, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.wait(0.05):
            try:
                os.close(os.open(self.path, os.O_WRONLY | os.O_NONBLOCK))
            except OSError as exc:
                if exc.errno != errno.ENXIO:  # ENXIO: no reader yet
                    raise

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()


@pytest.mark.parametrize("name", ["in.fifo", "in.txt", "in.mcap"])
@pytest.mark.parametrize("command", ["info", "convert"])
def test_a_fifo_as_input_is_refused_without_opening_it(tmp_path, name, command):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    args = [command, str(fifo)] + ([str(tmp_path / "out.txt")] if command == "convert" else [])
    with _Unblocker(fifo):
        result = runner.invoke(app, args)
    one_error_line(result, f"{fifo}: not a regular file (a FIFO)")
    assert not (tmp_path / "out.txt").exists()


def test_a_folder_as_input_is_named_as_one(tmp_path):
    (tmp_path / "d.txt").mkdir()
    one_error_line(runner.invoke(app, ["info", str(tmp_path / "d.txt")]), "d.txt: not a regular file (a folder)")


@pytest.mark.parametrize("link", ["same", "symlink", "hardlink", "dotted"])
@pytest.mark.parametrize("extra", [[], ["--format", "mcap"], ["--foxglove"]])
def test_convert_refuses_to_write_over_its_input(tmp_path, link, extra):
    src = tmp_path / "in.txt"
    save_recording(make_recording(), src)
    before = src.read_bytes()
    dst = {"same": src, "dotted": tmp_path / "." / "in.txt", "symlink": tmp_path / "ln.txt",
           "hardlink": tmp_path / "hl.mcap"}[link]
    if link == "symlink":
        dst.symlink_to(src)
    elif link == "hardlink":
        os.link(src, dst)
    one_error_line(runner.invoke(app, ["convert", str(src), str(dst), *extra]),
                   f"{dst}: is the input {src}; write the output to another file")
    assert src.read_bytes() == before


# --- options that would materialise without bound ----------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["--length", "1e9"], "simulate: option length must be <= 2000 m, got 1000000000.0"),
    (["--dt", "1e-9"], "simulate: option dt must be >= 0.001 s, got 1e-09"),
    (["--speed", "1e-7"], "76 m of route at 1e-07 m/s every 0.08 s is about 9.55e+09 scans, over the limit of 1000000"),
])
def test_simulate_refuses_options_that_would_need_unbounded_memory(tmp_path, args, message):
    import tracemalloc

    out = tmp_path / "sim.txt"
    tracemalloc.start()
    try:
        result = runner.invoke(app, ["simulate", str(out), "--world", "hallway", *args])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_error_line(result, message)
    assert peak < 64 << 20 and not out.exists()


@pytest.mark.parametrize("args", [["--speed", "1e20"], ["--speed", "1e300"], ["--dt", "1e300"], ["--speed", "8", "--dt", "0.08"]])
def test_simulate_refuses_steps_longer_than_the_robot_steers_ahead(tmp_path, args):
    # --speed 1e20 wrote a hallway recording "7.9e20 m driven"; 1e300 printed overflow warnings and a
    # placeless "Recording: control ... not finite at step 0".
    out = tmp_path / "sim.txt"
    result = runner.invoke(app, ["simulate", str(out), "--world", "hallway", "--length", "12", *args])
    one_error_line(result, "simulate: speed x dt must keep a step within the 0.6 m the robot steers ahead")
    assert "warning" not in result.stderr and not out.exists()


def test_the_step_limit_is_checked_before_driving(monkeypatch):
    from magslam_warp.errors import MagslamError
    from magslam_warp.sim import simulator

    monkeypatch.setattr(simulator, "MAX_STEPS", 100)
    monkeypatch.setattr(simulator, "drive", lambda *a, **k: pytest.fail("drove past the limit"))
    with pytest.raises(MagslamError, match=r"simulate hallway: \d+ m of route .* over the limit of 100"):
        simulator.run_simulation("hallway", 0)


@pytest.mark.parametrize("args, message", [
    (["--seeds", "1000000000"], "sweep: --seeds must be between 1 and 10000, got 1000000000"),
    (["--seeds", "0"], "sweep: --seeds must be between 1 and 10000, got 0"),
    (["--hijacks", "1000000000"], "1000000000 hijacks with a gap of 100 steps do not fit in 30 steps"),
    (["--set", "no_such_field=1"], "--set no_such_field: not a FilterConfig field"),
    (["--set", "reloc_scan_match=maybe"], "--set reloc_scan_match='maybe': expected a bool"),
    (["--set", "particle_count=0"], "FilterConfig: particle_count"),
])
def test_sweep_refuses_counts_before_making_them(tmp_path, args, message):
    import tracemalloc

    save_recording(make_recording(steps=30, hijack_at=()), tmp_path / "r.txt")
    tracemalloc.start()
    try:
        result = runner.invoke(app, ["sweep", str(tmp_path / "r.txt"), "--out", str(tmp_path / "o"),
                                     "--device", "cpu", *args])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_error_line(result, message)
    assert peak < 64 << 20 and not (tmp_path / "o").exists()


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_documented_shortest_hallway_elevator_works_for_every_seed(seed):
    from magslam_warp.sim.simulator import make_world

    world = make_world("hallway-elevator", seed, length=30.0)
    start_x = float(world.routes[1].waypoints[0][0])
    assert 1.0 <= start_x <= 7.5
    default = make_world("hallway-elevator", seed)  # the default corridor keeps its seeded [8, 14] m draw
    assert 8.0 <= float(default.routes[1].waypoints[0][0]) <= 14.0


def test_simulate_the_shortest_hallway_elevator_through_the_cli(tmp_path):
    out = tmp_path / "he.txt"
    result = runner.invoke(app, ["simulate", str(out), "--world", "hallway-elevator", "--length", "30", "--seed", "0"])
    assert result.exit_code == 0, result.output
    assert "1 hijack(s)" in result.stdout and out.exists()


# --- places in messages, and nothing left behind -------------------------------------------------
def test_a_map_too_large_names_the_file_and_leaves_no_output_folder(tmp_path):
    import dataclasses

    rec = make_recording(steps=12, hijack_at=())
    control = rec.control.copy()
    control[:, 1] = 1e4                            # 10 km/s: a map of billions of cells
    save_recording(dataclasses.replace(rec, control=control), tmp_path / "fast.txt")
    out = tmp_path / "deep" / "o"
    result = runner.invoke(app, ["run", str(tmp_path / "fast.txt"), "--device", "cpu", "--mode", "laser",
                                 "--out", str(out), "--viz", str(tmp_path / "v" / "viz.mcap")])
    one_error_line(result, f"{tmp_path / 'fast.txt'}: the map would need ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fast.txt"]


# --- the results store through the CLI -----------------------------------------------------------
def _sweep_args(tmp_path, *extra):
    save_recording(make_recording(steps=30, hijack_at=()), tmp_path / "r.txt")
    return ["sweep", str(tmp_path / "r.txt"), "--out", str(tmp_path / "o"), "--device", "cpu", "--seeds", "1",
            "--hijacks", "1", "--hijack-gap", "2", "--hijack-rule", "even", "--no-report", *extra]


def test_a_second_sweep_on_the_same_out_is_one_line_naming_the_holder(tmp_path):
    from magslam_warp.sweep.store import STORE_FORMAT, ResultsStore

    args = _sweep_args(tmp_path)
    held = ResultsStore.open(tmp_path / "o", {"format": STORE_FORMAT}, resume=False)
    try:
        line = one_error_line(runner.invoke(app, args), f"{tmp_path / 'o'}: in use by another sweep (pid {os.getpid()} on ")
    finally:
        held.close()
    assert "wait for it to finish or choose another --out folder" in line


@pytest.mark.parametrize("config, runs, message", [
    ("[]", "", "config.json: not a sweep configuration"),
    (None, '{"x": 1}\n', "runs.jsonl:1: record has no str 'run_id'"),
])
def test_resume_on_a_damaged_store_is_one_line_and_rewrites_nothing(tmp_path, config, runs, message):
    args = _sweep_args(tmp_path, "--resume", "--particles", "10", "--hijack-particles", "20",
                       "--reloc-iterations", "2", "--hold-steps", "2", "--modes", "laser")
    out = tmp_path / "o"
    if config is None:   # a real store of this very sweep, so only the record is wrong
        first = runner.invoke(app, [a for a in args if a != "--resume"])
        assert first.exit_code == 0, first.output
    else:
        out.mkdir()
        (out / "config.json").write_text(config)
    (out / "runs.jsonl").write_text(runs)
    files = lambda: {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != "sweep.lock"}  # noqa: E731
    before = files()
    line = one_error_line(runner.invoke(app, args), message)
    assert files() == before, line


def test_run_refuses_a_foxglove_file_that_is_its_input(tmp_path):
    from magslam_warp.io.mcap_ros2 import write_mcap

    src = tmp_path / "in.mcap"
    write_mcap(make_recording(ns_time=True, dt_from_time=True), src)
    before = src.read_bytes()
    one_error_line(runner.invoke(app, ["run", str(src), "--device", "cpu", "--viz", str(src), "--out",
                                       str(tmp_path / "o")]), f"{src}: is the input {src}")
    assert src.read_bytes() == before and not (tmp_path / "o").exists()


def test_sweep_names_a_fifo_as_one(tmp_path):
    fifo = tmp_path / "r.txt"
    os.mkfifo(fifo)
    with _Unblocker(fifo):
        result = runner.invoke(app, ["sweep", str(fifo), "--out", str(tmp_path / "o"), "--device", "cpu"])
    one_error_line(result, f"{fifo}: not a regular file or folder")
