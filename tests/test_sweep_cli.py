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
    res = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--set", "max_range=7.5", "--out", str(out)])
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
    assert config["sweep"]["filter"]["max_range"] == 7.5                       # --set reaches the filter
    assert (out / "figdata" / "short-txt_s0_h0_laser+mag.npz").exists()

    again = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--set", "max_range=7.5", "--out", str(out)])
    assert again.exit_code == 2 and "--resume" in again.stderr and "Traceback" not in again.output
    resumed = runner.invoke(app, ["sweep", str(recording_dir), *ARGS, "--set", "max_range=7.5", "--out", str(out), "--resume"])
    assert resumed.exit_code == 0 and "0 runs done, 4 already" in resumed.stdout
    assert (out / "runs.jsonl").read_text().splitlines() == lines
    other = runner.invoke(app, ["sweep", str(recording_dir), *ARGS[:-1], "--hold-steps", "11", "--no-report", "--set", "max_range=7.5",
                                "--out", str(out), "--resume"])
    assert other.exit_code == 2 and "hold_steps" in other.stderr


@pytest.mark.parametrize("args, message", [
    (["--hijacks", "many"], "--hijacks"), (["--modes", "sonar"], "unknown mode"), (["--seeds", "0"], "--seeds"),
    (["--overlap", "maybe"], "--overlap must be one of auto, on, off"),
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
    bar = ProgressBar(tty, min_interval_s=0.0)
    bar(0, 4, (0, 2))
    bar(2, 4, (1, 2))
    drawn = tty.getvalue()
    assert "sweep" in drawn and "2/4" in drawn and "1/2 tasks" in drawn and "\u2501" in drawn   # rich's bar
    bar(4, 4, (2, 2))
    assert "4/4" in tty.getvalue() and "2/2 tasks" in tty.getvalue()
    assert tty.getvalue().endswith("\n\x1b[?25h")    # the line ended and the cursor shown again
    assert bar._bar is None                  # stopped at the end: no live display left behind


def test_sweep_json_summary_on_stdout(recording_dir, tmp_path):
    out = tmp_path / "out"
    args = [a if a != "2" else "1" for a in ARGS]            # one seed: two runs
    res = CliRunner().invoke(app, ["sweep", str(recording_dir), *args, "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)                        # nothing but the JSON object on stdout
    assert summary["out_dir"] == str(out.resolve()) and summary["new_runs"] == 2 and summary["skipped_runs"] == 0
    assert [(r["recording"], r["mode"], r["runs"]) for r in summary["summary"]] == [
        ("short-txt", "laser", 1), ("short-txt", "laser+mag", 1)]
    for row in summary["summary"]:
        assert row["evaluated"] == 1 and row["closed"] in (0, 1) and row["closure_rate"] == row["closed"]
    assert summary["viz"] == [] and summary["report"] is None
    assert "2/2 runs" in res.stderr                         # progress stays on stderr


def test_the_sweeps_report_from_its_recordings_in_memory_is_the_report_command_s(recording_dir, tmp_path):
    """The sweep hands the recordings it read to the report (no second read): the report it
    writes is the one `magslam-warp report` writes from the files."""
    out = tmp_path / "out"
    args = [a if a != "2" else "1" for a in ARGS if a != "--no-report"]
    res = CliRunner().invoke(app, ["sweep", str(recording_dir), *args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    again = CliRunner().invoke(app, ["report", str(out), "--out", str(tmp_path / "again")])
    assert again.exit_code == 0, again.output
    files = sorted(p.relative_to(out / "report") for p in (out / "report").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "again") for p in (tmp_path / "again").rglob("*") if p.is_file())
    assert {"summary.json", "report.md", "runs.csv"} <= {str(f) for f in files}
    for name in files:
        if name.suffix != ".pdf":                           # a PDF carries its creation time
            assert (out / "report" / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name
