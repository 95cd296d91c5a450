"""The `sweep` command end to end: simulator -> text recording -> real engine -> results store."""

from __future__ import annotations

import io
import json

import pytest
from typer.testing import CliRunner

from magslam_warp.cli.main import app


@pytest.fixture(scope="module")
def recording_dir(tmp_path_factory):
    from magslam_warp.io import save_recording
    from magslam_warp.sim import simulate

    folder = tmp_path_factory.mktemp("recs")
    save_recording(simulate("hallway", 0, length=12.0, return_trip=False), folder / "short.txt")
    return folder


ARGS = ["--seeds", "2", "--hijacks", "1", "--hijack-gap", "30", "--particles", "20",
        "--hijack-particles", "150", "--reloc-iterations", "10", "--hold-steps", "10",
        "--device", "cpu", "--no-report"]


def test_sweep_resume_and_refusals(recording_dir, tmp_path):
    out = tmp_path / "out"
    runner = CliRunner()
    res = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "4/4 runs" in res.stderr
    assert "recording" in res.stdout and "short-txt" in res.stdout and "laser+mag" in res.stdout
    lines = (out / "runs.jsonl").read_text().splitlines()
    recs = [json.loads(line) for line in lines]
    assert sorted(r["run_id"] for r in recs) == sorted(
        f"short-txt:s{s}:h0:{m}" for s in (0, 1) for m in ("laser", "laser+mag"))
    for r in recs:
        assert r["reference"] == "ground_truth" and r["hijack_gap"] == 30 and r["particles"] == 20
        assert isinstance(r["loop_closed"], bool) and r["reloc_budget"] == 10 + 10
        assert 0 <= r["map_consistency"] <= 1 and r["ate_m"] >= 0
        assert (out / r["curve"]).exists()
    config = json.loads((out / "config.json").read_text())
    assert config["sweep"]["filter"]["hijack_particle_count"] == 150
    assert (out / "figdata" / "short-txt_s0_h0_laser+mag.npz").exists()

    again = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--out", str(out)])
    assert again.exit_code == 2 and "--resume" in again.stderr and "Traceback" not in again.output
    resumed = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--out", str(out), "--resume"])
    assert resumed.exit_code == 0 and "0 runs done, 4 already" in resumed.stdout
    assert (out / "runs.jsonl").read_text().splitlines() == lines
    other = runner.invoke(app, ["sweep", str(recording_dir), *ARGS[:-1], "--hold-steps", "11", "--no-report",
                                "--out", str(out), "--resume"])
    assert other.exit_code == 2 and "hold_steps" in other.stderr


@pytest.mark.parametrize("args, message", [
    (["--hijacks", "many"], "--hijacks"), (["--modes", "sonar"], "unknown mode"), (["--seeds", "0"], "--seeds"),
])
def test_bad_options_are_one_line_errors(recording_dir, tmp_path, args, message):
    res = CliRunner().invoke(app, ["sweep", str(recording_dir), "--out", str(tmp_path / "o"), *args])
    assert res.exit_code == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_missing_path_is_an_error(tmp_path):
    res = CliRunner().invoke(app, ["sweep", str(tmp_path / "nothing.txt"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no such file" in res.stderr


def test_progress_bar_plain_lines_and_tty():
    from magslam_warp.cli.cmd_sweep import ProgressBar

    plain = io.StringIO()
    bar = ProgressBar(plain)
    bar(0, 4)
    bar(4, 4)
    assert plain.getvalue().splitlines()[0] == "sweep: 0/4 runs" and "4/4 runs" in plain.getvalue()

    class Tty(io.StringIO):
        def isatty(self):
            return True
    tty = Tty()
    bar = ProgressBar(tty, width=10)
    bar(0, 4)
    bar(4, 4)
    assert "\r[..........] 0/4 runs" in tty.getvalue() and "[##########] 4/4 runs" in tty.getvalue()
    assert tty.getvalue().endswith("\n")
