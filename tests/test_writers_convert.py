"""`convert --foxglove`: a recording's raw sensors as a Foxglove MCAP, read back with mcap_ros2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from run_fixtures import hijacked_recording


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    from magslam_warp.io import save_recording

    path = tmp_path_factory.mktemp("conv") / "short.txt"
    save_recording(hijacked_recording(), path)
    return path


def test_convert_foxglove(log, tmp_path):
    from magslam_warp.io import load_recording

    rec = load_recording(log)
    res = CliRunner().invoke(app, ["convert", str(log), str(tmp_path / "raw.mcap"), "--foxglove"])
    assert res.exit_code == 0, res.output
    assert "200 steps" in res.stdout and "/magnetic_field" in res.stdout
    with open(tmp_path / "raw.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs: dict[str, list] = {}
        for _, channel, message, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert types == {"/scan": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry",
                     "/magnetic_field": "sensor_msgs/msg/MagneticField", "/ground_truth/pose": "geometry_msgs/msg/PoseStamped",
                     "/ground_truth/path/segment_1": "nav_msgs/msg/Path",
                     "/ground_truth/path/segment_2": "nav_msgs/msg/Path", "/tf": "tf2_msgs/msg/TFMessage"}
    per_step = {t for t in types if "/segment_" not in t}
    assert {t: len(m) for t, m in msgs.items() if t in per_step} == {t: rec.step_count for t in per_step}
    stamps = [int(round(float(t) * 1e9)) for t in rec.time]
    assert [t for t, _ in msgs["/scan"]] == stamps
    for i in (0, 99, 150, 199):
        np.testing.assert_array_equal(np.float32(msgs["/scan"][i][1].ranges), rec.ranges[i])
        field = msgs["/magnetic_field"][i][1].magnetic_field
        assert field.x == pytest.approx(float(rec.mag[i, 0]) * 1e-6) and field.y == pytest.approx(float(rec.mag[i, 1]) * 1e-6)
        assert msgs["/odom"][i][1].twist.twist.linear.x == pytest.approx(float(rec.control[i, 1]))
    # odometry restarts at the hijack; ground truth is anchored there again
    assert msgs["/odom"][150][1].pose.pose.position.x == pytest.approx(
        float(rec.control[150, 0] * rec.control[150, 1]), rel=1e-3)
    # the truth path: one per segment (the hijack at step 150 carries the robot away), together every pose
    truth = msgs["/ground_truth/path/segment_1"][-1][1].poses + msgs["/ground_truth/path/segment_2"][-1][1].poses
    np.testing.assert_allclose([[p.pose.position.x, p.pose.position.y] for p in truth], rec.pose[:, :2], atol=1e-5)
    assert len(msgs["/ground_truth/path/segment_1"][-1][1].poses) == 150
    tf = msgs["/tf"][160][1].transforms
    assert [(t.header.frame_id, t.child_frame_id) for t in tf] == [("odom", "base_link"), ("world", "odom"),
                                                                  ("world", "ground_truth")]
    yaw = 2 * math.atan2(tf[2].transform.rotation.z, tf[2].transform.rotation.w)
    assert math.remainder(yaw - float(rec.pose[160, 2]), 2 * math.pi) == pytest.approx(0, abs=1e-5)


@pytest.mark.parametrize("dst, extra, needle", [
    ("raw.txt", [], "raw.txt: a Foxglove file must end in .mcap"),
    ("raw.mcap", ["--format", "text"], "--format text does not go with it"),
])
def test_convert_foxglove_refusals(log, tmp_path, dst, extra, needle):
    res = CliRunner().invoke(app, ["convert", str(log), str(tmp_path / dst), "--foxglove", *extra])
    assert res.exit_code == 2 and needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_convert_foxglove_missing_input(tmp_path):
    res = CliRunner().invoke(app, ["convert", str(tmp_path / "none.txt"), str(tmp_path / "raw.mcap"), "--foxglove"])
    assert res.exit_code == 2 and "none.txt" in res.stderr and "Traceback" not in res.output
    assert not (tmp_path / "raw.mcap").exists()
