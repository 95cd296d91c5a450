"""`info` and `convert` through typer's CliRunner: output, formats, and bad input (exit 2, one line)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from io_fixtures import PAPER_FIG3, make_recording, write_ros2_bag
from magslam_warp.cli.main import app
from magslam_warp.io import load_recording, save_recording, summarize

runner = CliRunner()


def one_error_line(result, message: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("magslam-warp: error: "), result.stderr
    assert message in lines[0], lines[0]


@pytest.fixture
def text_log(tmp_path):
    path = tmp_path / "run.txt"
    save_recording(make_recording(steps=12, beams=9, hijack_at=(5,)), path)
    return path


def test_info_table(text_log):
    result = runner.invoke(app, ["info", str(text_log)])
    assert result.exit_code == 0, result.output
    rows = dict(line.split(None, 1) if not line.startswith(("path length", "no return"))
                else line.split("  ", 1) for line in result.stdout.splitlines())
    rec = load_recording(text_log)
    assert rows["steps"].strip() == "12"
    assert rows["format"].strip() == "text"
    assert rows["beams"].strip() == f"9 over [{np.degrees(rec.beam_angles[0]):.2f}, {np.degrees(rec.beam_angles[-1]):.2f}] deg"
    assert rows["hijacks"].strip() == "1 (before steps 5)"
    assert rows["segments"].strip() == "2"
    assert rows["duration"].strip() == f"{rec.time[-1] - rec.time[0]:.3f} s"
    assert rows["sensors"].strip() == "laser, odometry, magnetometer, compass, ground truth (magnetometer in uT)"
    assert rows["path length"].strip() == f"{rec.path_length():.2f} m (poses)"


def test_info_json_is_the_library_summary(text_log):
    result = runner.invoke(app, ["info", str(text_log), "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    want = json.loads(json.dumps(summarize(load_recording(text_log), format="text")))
    assert got.pop("file") == str(text_log)
    # the filter's verdict on the odometry's sign (engine.odometry_sign), beside the reader's summary
    assert got.pop("odometry_sign").startswith("the odometry ")
    assert got == want
    assert got["steps"] == 12 and got["hijack_steps"] == [5] and got["sensors"]["magnetometer"] is True


def test_info_on_a_rosbag2_file_and_a_laser_only_carmen_log(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap", hijack_before=3)
    got = json.loads(runner.invoke(app, ["info", str(tmp_path / "bag.mcap"), "--json"]).stdout)
    assert (got["format"], got["steps"], got["beams"], got["hijacks"]) == ("mcap", 20, 11, 1)
    assert got["sensors"]["magnetometer"] and got["sensors"]["ground_truth"] and got["mag_unit"] == "uT"
    save_recording(make_recording(mag="", compass=False, pose_kind="reference", dt_from_time=True),
                   tmp_path / "c.clf")
    got = json.loads(runner.invoke(app, ["info", str(tmp_path / "c.clf"), "--json"]).stdout)
    assert got["format"] == "carmen" and not got["sensors"]["magnetometer"] and got["sensors"]["reference"]
    assert got["mag_unit"] is None


def test_info_format_option_and_sniffing(tmp_path, text_log):
    odd = tmp_path / "recording.dat"
    odd.write_bytes(text_log.read_bytes())
    assert json.loads(runner.invoke(app, ["info", str(odd), "--json"]).stdout)["format"] == "text"
    result = runner.invoke(app, ["info", str(odd), "--format", "carmen"])
    one_error_line(result, "recording.dat:")


def test_info_warns_on_a_truncated_mcap(tmp_path):
    write_ros2_bag(tmp_path / "full.mcap", chunk_size=4096)
    data = (tmp_path / "full.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])
    result = runner.invoke(app, ["info", str(tmp_path / "cut.mcap")])
    assert result.exit_code == 0, result.output
    assert "magslam-warp: warning: " in result.stderr and "without a footer" in result.stderr


@pytest.mark.parametrize("chain", [("txt", "mcap", "clf", "txt"), ("mcap", "log", "mslog", "mcap"),
                                   ("clf", "txt", "mcap", "clf")])
def test_convert_between_all_formats(tmp_path, chain):
    rec = make_recording(steps=10, beams=7, ns_time=True, hijack_at=(4,))
    paths = [tmp_path / f"step{k}.{ext}" for k, ext in enumerate(chain)]
    save_recording(rec, paths[0])
    for src, dst in zip(paths[:-1], paths[1:]):
        result = runner.invoke(app, ["convert", str(src), str(dst)])
        assert result.exit_code == 0, result.output
        assert f"{src} -> {dst}: 10 steps, 7 beams" in result.stdout
    first, last = load_recording(paths[0]), load_recording(paths[-1])
    # what every format carries comes through the whole chain unchanged
    np.testing.assert_array_equal(last.ranges, first.ranges)
    np.testing.assert_array_equal(last.beam_angles, first.beam_angles)
    np.testing.assert_array_equal(last.hijack, first.hijack)
    np.testing.assert_array_equal(last.control[1:, 1:], first.control[1:, 1:])
    np.testing.assert_allclose(last.time, first.time, rtol=0, atol=1e-6)
    np.testing.assert_allclose(last.pose[:, :2], first.pose[:, :2], rtol=0, atol=0)
    assert (last.range_min, last.range_max, last.no_return) == (first.range_min, first.range_max, first.no_return)
    assert not last.has_mag  # CARMEN carries no magnetometer and every chain passes through it


def _warnings(result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("magslam-warp: warning: ")]


def test_convert_warns_once_about_what_the_output_format_cannot_hold(tmp_path):
    rec = make_recording(steps=8, beams=5)  # magnetometer, compass, dt[0] > 0
    assert rec.has_mag and rec.has_compass and rec.control[0, 0] > 0
    src = tmp_path / "a.txt"
    save_recording(rec, src)
    expected = {"b.mcap": "MCAP does not hold compass, dt[0]; dropped",
                "b.log": "CARMEN does not hold magnetometer, compass, dt[0]; dropped"}
    for name, message in expected.items():
        dst = tmp_path / name
        result = runner.invoke(app, ["convert", str(src), str(dst)])
        assert result.exit_code == 0, result.output
        assert _warnings(result) == [f"magslam-warp: warning: {dst}: {message}"], result.stderr
    # what is really lost: read back, the compass is NaN and dt[0] is 0 (and CARMEN has no magnetometer)
    back = load_recording(tmp_path / "b.mcap")
    assert not back.has_compass and back.control[0, 0] == 0 and back.has_mag
    assert not load_recording(tmp_path / "b.log").has_mag
    # nothing is lost into the text log, or out of an MCAP into another MCAP: no warning
    for src_name, dst_name in [("a.txt", "c.txt"), ("b.mcap", "c.mcap"), ("b.log", "c.clf")]:
        result = runner.invoke(app, ["convert", str(tmp_path / src_name), str(tmp_path / dst_name)])
        assert result.exit_code == 0, result.output
        assert _warnings(result) == [], result.stderr
    # the MCAP -> CARMEN step still loses the magnetometer, and says only that
    result = runner.invoke(app, ["convert", str(tmp_path / "b.mcap"), str(tmp_path / "d.log")])
    assert _warnings(result) == [f"magslam-warp: warning: {tmp_path / 'd.log'}: CARMEN does not hold "
                                 f"magnetometer; dropped"], result.stderr


def test_convert_file_warning_uses_the_named_format(tmp_path):
    from magslam_warp.io import convert_file, dropped_fields

    rec = make_recording(steps=6, beams=5, mag="", compass=True)
    save_recording(rec, tmp_path / "a.txt")
    with pytest.warns(UserWarning, match=r"out\.bin: CARMEN does not hold compass, dt\[0\]; dropped$"):
        convert_file(tmp_path / "a.txt", tmp_path / "out.bin", format="carmen")
    assert dropped_fields(rec, "text") == [] and dropped_fields(rec, "mcap") == ["compass", "dt[0]"]


def test_convert_format_option_and_src_format(tmp_path, text_log):
    out = tmp_path / "out.bin"
    result = runner.invoke(app, ["convert", str(text_log), str(out), "--format", "mcap"])
    assert result.exit_code == 0, result.output
    assert out.read_bytes().startswith(b"\x89MCAP0\r\n")
    assert load_recording(out, format="mcap").step_count == 12
    odd = tmp_path / "in.dat"
    odd.write_bytes(text_log.read_bytes())
    result = runner.invoke(app, ["convert", str(odd), str(tmp_path / "o.clf"), "--src-format", "text"])
    assert result.exit_code == 0, result.output


def _bad_text(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 0 0\nODOMETRY 1 2 3\n")
    return path


def test_bad_input_exits_2_with_one_line_and_leaves_no_output(tmp_path):
    bad = _bad_text(tmp_path)
    one_error_line(runner.invoke(app, ["info", str(bad)]),
                   f"{bad}:3: unknown keyword 'ODOMETRY'; expected Laser, CTRMAG, GTPOSE or HIJACK")
    for ext in ("mcap", "txt", "log"):
        out = tmp_path / f"out.{ext}"
        one_error_line(runner.invoke(app, ["convert", str(bad), str(out)]), f"{bad}:3: unknown keyword")
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.txt"]


def test_failed_convert_keeps_an_existing_output(tmp_path):
    bad = _bad_text(tmp_path)
    out = tmp_path / "keep.mcap"
    out.write_bytes(b"previous")
    one_error_line(runner.invoke(app, ["convert", str(bad), str(out)]), "unknown keyword")
    assert out.read_bytes() == b"previous"


@pytest.mark.parametrize("make, args, message", [
    (None, ["info", "{d}/missing.txt"], "missing.txt: no such file"),
    (None, ["info", "{d}/missing.bin"], "missing.bin: no such file"),
    ("unknown", ["info", "{d}/x.bin"], "x.bin: unknown format (expected MCAP magic, CARMEN messages or "
                                       "Laser/CTRMAG lines)"),
    ("text", ["info", "{d}/run.txt", "--format", "rosbag"], "unknown format 'rosbag'; expected one of text, mcap, "
                                                            "carmen"),
    ("text", ["convert", "{d}/run.txt", "{d}/out.bag"], "out.bag: cannot tell the output format from the extension"),
    ("text", ["convert", "{d}/run.txt", "{d}/out.txt", "--format", "csv"], "unknown format 'csv'"),
    ("fig3", ["info", "{d}/fig3.txt"], "fig3.txt:16: Laser at line 1 declares 181 readings but only 178 came "
                                       "before 'CTRMAG'"),
    ("nolaser", ["info", "{d}/nolaser.mcap"], "nolaser.mcap: no LaserScan messages"),
    ("truncated", ["info", "{d}/cut.mcap"], "cut.mcap: MCAP ends at byte"),
    ("negrange", ["convert", "{d}/neg.log", "{d}/neg.mcap"], "neg.log:1: FLASER ranges must be >= 0 [m]"),
    ("beams", ["info", "{d}/beams.txt"], "beams.txt:3: Laser has 4 readings, expected 3 like the first scan"),
])
def test_cli_bad_input_table(tmp_path, make, args, message):
    d = tmp_path
    if make == "unknown":
        (d / "x.bin").write_bytes(b"hello world\n")
    elif make == "text":
        save_recording(make_recording(), d / "run.txt")
    elif make == "fig3":
        (d / "fig3.txt").write_text(PAPER_FIG3)
    elif make == "nolaser":
        write_ros2_bag(d / "nolaser.mcap", scan_topic=None)
    elif make == "truncated":
        write_ros2_bag(d / "full.mcap")
        (d / "cut.mcap").write_bytes((d / "full.mcap").read_bytes()[:200])
    elif make == "negrange":
        (d / "neg.log").write_text("FLASER 3 1 -2 3 0 0 0 0 0 0 1.0 h 1.0\n")
    elif make == "beams":
        (d / "beams.txt").write_text("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 0 0\nLaser 4 1 2 3 4\nCTRMAG 0.1 0 0 0 0 0\n")
    before = sorted(p.name for p in d.iterdir())
    result = runner.invoke(app, [a.format(d=d) for a in args])
    one_error_line(result, message)
    assert sorted(p.name for p in d.iterdir()) == before  # nothing written, no temp file left


def test_info_reader_options_read_the_paper_example_and_pick_topics(tmp_path):
    (tmp_path / "fig3.txt").write_text(PAPER_FIG3)
    result = runner.invoke(app, ["info", str(tmp_path / "fig3.txt"), "-o", "short_scans=pad", "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    assert (got["steps"], got["beams"], got["no_return_m"]) == (1, 181, 81.87)
    assert got["no_return_fraction"] == pytest.approx((13 + 1 + 3) / 181)  # 81.87 x13, 81.91, 3 padded
    assert "Laser declares 181 readings but has 178" in result.stderr
    write_ros2_bag(tmp_path / "bag.mcap", extra_scan_topic="/rear/scan")
    result = runner.invoke(app, ["info", str(tmp_path / "bag.mcap"), "--option", "scan-topic=/rear/scan",
                                 "-o", "mag_max_gap=0.001", "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    assert got["beams"] == 5 and got["sensors"]["magnetometer"] is False  # 10 ms samples, 1 ms max gap


@pytest.mark.parametrize("args, message", [
    (["-o", "short_scans"], "reader option 'short_scans': expected KEY=VALUE"),
    (["-o", "scan_topic=/scan"], "unknown text reader option 'scan_topic'; expected short_scans"),
])
def test_info_bad_reader_options(text_log, args, message):
    one_error_line(runner.invoke(app, ["info", str(text_log), *args]), message)


def test_info_bad_mcap_option_value(tmp_path):
    write_ros2_bag(tmp_path / "bag.mcap")
    one_error_line(runner.invoke(app, ["info", str(tmp_path / "bag.mcap"), "-o", "mag_max_gap=wide"]),
                   "reader option mag_max_gap: 'wide' is not a number")


def test_load_recording_refuses_unknown_options_for_every_format(tmp_path, text_log):
    from magslam_warp.errors import MagslamError

    write_ros2_bag(tmp_path / "bag.mcap")
    with pytest.raises(MagslamError, match=r"bag\.mcap: unknown mcap reader option\(s\) laser; expected scan_topic, "):
        load_recording(tmp_path / "bag.mcap", laser="rear")
    with pytest.raises(MagslamError, match=r"run\.txt: unknown text reader option\(s\) motion; expected short_scans"):
        load_recording(text_log, motion="poses")


def test_dash_reads_stdin_and_writes_stdout(tmp_path, text_log):
    """`-` for the one file a command reads or writes: the format is sniffed from the bytes on input
    and must be named on output; messages name <stdin>."""
    mcap = runner.invoke(app, ["convert", str(text_log), "-", "--format", "mcap"])
    assert mcap.exit_code == 0, mcap.output
    assert mcap.stdout_bytes.startswith(b"\x89MCAP0\r\n") and "<stdout>" in mcap.stderr
    info = runner.invoke(app, ["info", "-", "--json"], input=mcap.stdout_bytes)
    assert info.exit_code == 0, info.output
    got = json.loads(info.stdout)
    assert got["file"] == "<stdin>" and got["format"] == "mcap" and got["steps"] == 12
    back = runner.invoke(app, ["convert", "-", str(tmp_path / "back.txt")], input=mcap.stdout_bytes)
    assert back.exit_code == 0, back.output
    assert back.stdout.startswith("<stdin> -> ")
    np.testing.assert_array_equal(load_recording(tmp_path / "back.txt").ranges, load_recording(text_log).ranges)
    text = runner.invoke(app, ["convert", "-", "-", "--format", "text"], input=text_log.read_bytes())
    assert text.exit_code == 0 and text.stdout_bytes.splitlines()[0] == text_log.read_bytes().splitlines()[0]
    one_error_line(runner.invoke(app, ["convert", str(text_log), "-"]), "writing to standard output needs --format")
    one_error_line(runner.invoke(app, ["info", "-"], input=b"Laser 3 1 2\nnot a log\n"), "<stdin>:")
    one_error_line(runner.invoke(app, ["info", "-"], input=b"\x00\x01 nothing known"), "<stdin>: unknown format")
    sim = runner.invoke(app, ["simulate", "-", "--format", "carmen", "--world", "hallway", "--length", "12",
                              "--set", "return_trip=false"])
    assert sim.exit_code == 0 and b"FLASER" in sim.stdout_bytes and sim.stderr.startswith("wrote <stdout>")


@pytest.mark.parametrize("value", ["nan", "-1", "inf", "1e400"])
def test_info_refuses_a_mag_max_gap_that_is_not_a_finite_number_ge_0(tmp_path, value):
    # nan or -1 silently dropped every magnetometer reading (no gap compares <= them).
    write_ros2_bag(tmp_path / "bag.mcap")
    one_error_line(runner.invoke(app, ["info", str(tmp_path / "bag.mcap"), "-o", f"mag_max_gap={value}"]),
                   "bag.mcap: mag_max_gap must be a finite number >= 0 [s], got")
