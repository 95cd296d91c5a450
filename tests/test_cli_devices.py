"""A device the machine lacks, or an unwritable Foxglove path, fails before any output is made."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from magslam_warp.cli.main import app

runner = CliRunner()
DATASET = Path(__file__).resolve().parents[1] / "datasets" / "hallway-elevator.txt"


def test_run_with_a_missing_device_writes_nothing(tmp_path):
    out = tmp_path / "run-out"
    result = runner.invoke(app, ["run", str(DATASET), "--device", "cuda:99", "--out", str(out)])
    assert result.exit_code == 2 and "cuda:99" in result.stderr and "Traceback" not in result.output
    assert not out.exists()


def test_sweep_with_a_missing_device_makes_no_store(tmp_path):
    out = tmp_path / "sweep-out"
    result = runner.invoke(app, ["sweep", str(DATASET), "--seeds", "1", "--device", "cuda:99", "--out", str(out)])
    assert result.exit_code == 2 and "cuda:99" in result.stderr
    assert not out.exists()


def test_run_refuses_an_unwritable_viz_path_before_filtering(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    out = tmp_path / "run-out"
    result = runner.invoke(app, ["run", str(DATASET), "--viz", str(blocker / "v.mcap"), "--out", str(out),
                                 "--device", "cpu"])
    assert result.exit_code == 2 and "v.mcap" in result.stderr and "run:" not in result.stderr
    assert not out.exists()
