"""The `simulate` command through typer's CliRunner: it writes a recording that reads back equal."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from magslam_warp.recording import wrap_angle
from magslam_warp.sim import simulate

from magslam_warp import io

runner = CliRunner()


@pytest.mark.parametrize("suffix", [".txt", ".mcap"])
def test_simulate_writes_the_library_recording(tmp_path, suffix):
    out = tmp_path / f"loop{suffix}"
    result = runner.invoke(app, ["simulate", str(out), "--world", "office-loop", "--seed", "3",
                                 "--speed", "0.6", "--set", "mag_noise=0.5"])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output and "office-loop seed 3" in result.output
    back = io.load_recording(out)
    want = simulate("office-loop", 3, speed=0.6, mag_noise=0.5)
    assert back.step_count == want.step_count
    if suffix == ".txt":
        assert back.equals(want)
    else:
        # MCAP keeps everything but the compass and dt[0] (io/mcap_ros2.py); stamps are whole ns.
        for name in ("ranges", "mag", "hijack", "beam_angles"):
            np.testing.assert_array_equal(getattr(back, name), getattr(want, name), err_msg=name)
        np.testing.assert_array_equal(back.control[1:], want.control[1:])
        np.testing.assert_array_equal(back.pose[:, :2], want.pose[:, :2])
        np.testing.assert_allclose(wrap_angle(back.pose[:, 2] - want.pose[:, 2]), 0.0, atol=1e-6)
        np.testing.assert_allclose(back.time, want.time, rtol=0, atol=1e-9)
        assert back.pose_kind == "ground_truth"
    assert back.metadata["world"] == "office-loop" and back.metadata["mag_unit"] == "uT"


def test_simulate_hijack_survives_text_format(tmp_path):
    out = tmp_path / "he.log"
    result = runner.invoke(app, ["simulate", str(out), "--world", "hallway-elevator", "--seed", "1",
                                 "--length", "32", "--start-x", "5", "--format", "text"])
    assert result.exit_code == 0, result.output
    assert "1 hijack(s) at step" in result.output
    back = io.load_recording(out, format="text")
    want = simulate("hallway-elevator", 1, length=32, start_x=5)
    assert list(back.hijack_steps) == list(want.hijack_steps) and back.equals(want)


@pytest.mark.parametrize("args, message", [
    (["--world", "mall"], "unknown world 'mall'"),
    (["--set", "noise"], "--set expects KEY=VALUE"),
    (["--set", "bogus=1"], "unknown option(s) bogus"),
    (["--set", "mag_noise=loud"], "is not a number"),
    (["--seed", "-2"], "seed must be an integer >= 0"),
])
def test_simulate_bad_options_exit_2_with_one_line(tmp_path, args, message):
    out = tmp_path / "x.mcap"
    result = runner.invoke(app, ["simulate", str(out), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_simulate_unknown_extension(tmp_path):
    result = runner.invoke(app, ["simulate", str(tmp_path / "x.bin"), "--world", "office-loop"])
    assert result.exit_code == 2 and "output format" in result.output
