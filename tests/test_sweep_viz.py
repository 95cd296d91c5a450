"""`sweep --viz-runs`: run selection, and one Foxglove MCAP per chosen run that replays the sweep's run."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from magslam_warp.cli.main import app
from magslam_warp.errors import MagslamError
from magslam_warp.sweep.plan import RecordingSource, SweepConfig, plan_recording
from magslam_warp.sweep.viz import parse_selector, select_runs
from run_fixtures import hijacked_recording


@pytest.fixture(scope="module")
def recording():
    return hijacked_recording()


def _plans(recording, hijacks):
    config = SweepConfig(seeds=(0, 1), hijacks=hijacks, hijack_gap=10, hijack_rule="even", modes=("laser", "laser+mag"))
    return [plan_recording(RecordingSource("short-txt", "short.txt", "text", "0" * 64), recording, config)]


def test_selection(recording):
    injected = _plans(recording, 2)
    picked = select_runs(injected, "first:3")
    assert [v.run_ids for v in picked] == [("short-txt:s0:h0:laser",), ("short-txt:s0:h1:laser",),
                                           ("short-txt:s0:h0:laser+mag",)]
    assert picked[0].file_name == "short-txt_s0_h0_laser.mcap"
    assert picked[0].run.parent is not None and picked[0].run.hijack.sum() == 1
    assert [v.run_ids[0] for v in select_runs(injected, "*:s1:h1:*")] == ["short-txt:s1:h1:laser",
                                                                          "short-txt:s1:h1:laser+mag"]
    # items combine; duplicates count once; plan order, not selector order
    both = select_runs(injected, "short-txt:s1:h0:laser, first:1,short-txt:s0:h0:laser")
    assert [v.run_ids for v in both] == [("short-txt:s0:h0:laser",), ("short-txt:s1:h0:laser",)]
    # a marked run holds every hijack: choosing it twice is one engine run
    marked = _plans(recording, "marked")
    [one] = select_runs(marked, "short-txt:s0:h0:laser")
    assert one.run_ids == ("short-txt:s0:h0:laser",) and one.run.schedule.size == recording.step_count
    with pytest.raises(MagslamError, match=r"'short-txt:s9:h0:laser' matches no run of this sweep "
                                           r"\(ids look like 'short-txt:s0:h0:laser'\)"):
        select_runs(injected, "short-txt:s9:h0:laser")
    with pytest.raises(MagslamError, match="'nothing\\*' matches no run"):
        select_runs(injected, "nothing*")


@pytest.mark.parametrize("text, needle", [("", "empty selector"), (" , ", "empty selector"),
                                          ("first:0", "first:N with N >= 1"), ("first:x", "first:N")])
def test_selector_syntax(text, needle):
    with pytest.raises(MagslamError, match=needle):
        parse_selector(text)


ARGS = ["--seeds", "1", "--hijacks", "1", "--hijack-gap", "20", "--hijack-rule", "even", "--particles", "20", "--hijack-particles", "150",
        "--reloc-iterations", "10", "--hold-steps", "10", "--modes", "laser", "--device", "cpu", "--no-report"]


def test_sweep_writes_viz_of_the_chosen_run(recording, tmp_path):
    from magslam_warp.io import save_recording

    # the first segment only (no marked hijack): the sweep injects one hijack into it
    save_recording(recording.slice(0, 150), tmp_path / "short.txt")
    out = tmp_path / "out"
    runner = CliRunner()
    bad = runner.invoke(app, ["sweep", str(tmp_path / "short.txt"), *ARGS, "--out", str(out), "--viz-runs", "first:x"])
    assert bad.exit_code == 2 and "first:N" in bad.stderr and not out.exists()   # refused before the sweep
    res = runner.invoke(app, ["sweep", str(tmp_path / "short.txt"), *ARGS, "--out", str(out),
                              "--viz-runs", "short-txt:s0:h0:laser"])
    assert res.exit_code == 0, res.output
    assert "viz: 1 Foxglove file(s)" in res.stdout and "viz: 1/1 files" in res.stderr
    assert sorted(p.name for p in (out / "viz").iterdir()) == ["short-txt_s0_h0_laser.mcap"]
    with open(out / "viz" / "short-txt_s0_h0_laser.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
        msgs: dict[str, list] = {}
        for _, channel, _, decoded in reader.iter_decoded_messages(
                topics=["/laser/particles", "/laser/path/segment_1", "/laser/path/segment_2", "/tf"]):
            msgs.setdefault(channel.topic, []).append(decoded)
        counts = reader.get_summary().statistics.channel_message_counts
        by_topic = {ch.topic: counts[ch.id] for ch in reader.get_summary().channels.values()}
        topics = set(by_topic)
    schedule = 150 - 20                                   # the gap of the injected hijack is skipped
    per_step = {"/laser/particles", "/laser/pose", "/laser/odometry", "/laser/scan", "/reference/pose", "/tf"}
    paths = {f"{ns}/path/segment_{k}" for ns in ("/laser", "/reference") for k in (1, 2)}
    assert topics == per_step | paths | {"/laser/map", "/laser/mag_map", "/laser/mag_grid"}
    assert {by_topic[t] for t in per_step} == {schedule}
    assert 1 < by_topic["/laser/map"] < schedule           # the maps about once per second
    assert meta["magslam"]["run_ids"] == "short-txt:s0:h0:laser" and meta["magslam"]["seed"] == "0"
    # the hijack point splits the 130 usable steps in two: entry 65
    sizes = [len(m.poses) for m in msgs["/laser/particles"]]
    assert sizes[:65] == [20] * 65 and sizes[65] == 150 and sizes[-1] == 20
    # the replayed run is the sweep's (forked) run: same trajectory as the figdata it stored
    fig = np.load(out / "figdata" / "short-txt_s0_h0_laser.npz")
    path = msgs["/laser/path/segment_1"][-1].poses + msgs["/laser/path/segment_2"][-1].poses
    np.testing.assert_allclose([[p.pose.position.x, p.pose.position.y] for p in path], fig["trajectory"][:, :2],
                               atol=1e-9)
