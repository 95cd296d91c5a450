"""Paper-style text log: the paper's Fig. 3 example, the grammar, headers and exact round trips."""

from __future__ import annotations

import numpy as np
import pytest

from io_fixtures import PAPER_FIG3, describe_difference, make_recording
from magslam_warp.errors import MagslamError
from magslam_warp.io import load_recording, save_recording
from magslam_warp.io.text import read_text, write_text

FIG3_VALUES = [float(t) for line in PAPER_FIG3.splitlines()[:-1] for t in line.split()
               if t not in ("Laser",)][1:]


def write(tmp_path, text: str, name: str = "log.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_fixture_is_the_paper_verbatim():
    paper = open("/work/shared/paper/zhang-martin-magnetic-anomaly-slam.md", encoding="utf-8").read()
    start = paper.index("Laser\t181")
    end = paper.index("\n", paper.index("CTRMAG\t", start)) + 1
    assert paper[start:end] == PAPER_FIG3


def test_paper_example_declares_181_but_prints_178_readings(tmp_path):
    # The figure as printed holds 178 numbers after "Laser 181": strict reading refuses it.
    assert len(FIG3_VALUES) == 178
    path = write(tmp_path, PAPER_FIG3, "fig3.txt")
    with pytest.raises(MagslamError, match=r"fig3\.txt:16: Laser at line 1 declares 181 readings but only 178 came "
                                           r"before 'CTRMAG'"):
        read_text(path)


def test_paper_example_parses_with_padding(tmp_path):
    path = write(tmp_path, PAPER_FIG3, "fig3.txt")
    with pytest.warns(UserWarning, match=r"fig3\.txt:1: Laser declares 181 readings but has 178"):
        rec = read_text(path, short_scans="pad")
    assert rec.step_count == 1 and rec.beam_count == 181
    np.testing.assert_array_equal(rec.ranges[0, :178], np.array(FIG3_VALUES, np.float32))
    assert np.isnan(rec.ranges[0, 178:]).all()
    assert rec.ranges[0, 0] == np.float32(7.54) and rec.ranges[0, 11] == np.float32(6.9)
    # Fig. 3 prints 81.87 thirteen times (1 + 5 on its 7th line, 6 on the 8th, 1 on the 9th) and 81.91 once
    assert np.sum(rec.ranges[0] == np.float32(81.87)) == 13
    assert np.sum(rec.ranges[0] == np.float32(81.91)) == 1
    # every 81.87 / 81.91 status code counts as a no-return (range_max = 81.83)
    big = rec.ranges[0] >= 81.0
    assert np.array_equal(rec.no_return_mask()[0] & ~np.isnan(rec.ranges[0]), big)
    np.testing.assert_array_equal(rec.control[0], np.array([0.080029, 0.295245, 0.0], np.float32))
    assert rec.compass[0] == np.float32(np.radians(255.34))
    np.testing.assert_array_equal(rec.mag[0, :2], np.array([-0.337986, -1.29203], np.float32))
    assert np.isnan(rec.mag[0, 2])
    assert rec.mag_planar[0] == pytest.approx(np.hypot(0.337986, 1.29203), rel=1e-6)
    assert rec.time[0] == np.float64(np.float32(0.080029))
    assert rec.metadata["mag_unit"] == "sensor units"
    np.testing.assert_allclose(rec.beam_angles[[0, 90, 180]], [-np.pi / 2, 0, np.pi / 2], atol=1e-7)
    assert rec.range_max == 81.83 and rec.no_return == 81.87


def test_two_segments_with_hijack_wrapping_and_mixed_whitespace(tmp_path):
    text = ("# a plain comment\n"
            "Laser 3 1.5\t2.5\n   3.5\n"
            "CTRMAG 0.1 0.5 0.01 90 10 20\n"
            "GTPOSE 1 2 0.5\n"
            "\n"
            "HIJACK\n"
            "Laser\t3\t4 5 6\n"
            "CTRMAG\t0.2\t-0.5\t0\tnan\tnan\tnan\t7\n"
            "GTPOSE 3 4 -1\n")
    rec = read_text(write(tmp_path, text))
    assert rec.step_count == 2
    np.testing.assert_array_equal(rec.ranges, [[1.5, 2.5, 3.5], [4, 5, 6]])
    np.testing.assert_array_equal(rec.hijack, [False, True])
    assert rec.segments() == [(0, 1), (1, 2)]
    np.testing.assert_allclose(rec.time, [0.1, np.float64(np.float32(0.1)) + np.float64(np.float32(0.2))])
    assert rec.compass[0] == np.float32(np.pi / 2) and np.isnan(rec.compass[1])
    assert np.isnan(rec.mag[1, :2]).all() and rec.mag[1, 2] == 7
    assert rec.pose_kind == "ground_truth"
    np.testing.assert_array_equal(rec.pose, np.array([[1, 2, 0.5], [3, 4, -1]], np.float32))


def test_headers_set_geometry_units_and_metadata(tmp_path):
    text = ("# beams: 5 90\n# range_max: 8\n# no_return: 8.191\n# mag_unit: uT\n# time0: 100\n"
            "# pose_kind: reference\n# robot: stark\n"
            "Laser 5 1 2 3 4 5\nCTRMAG 0.5 0 0 0 1 1\nGTPOSE 0 0 0\n"
            "Laser 5 1 2 3 4 5\nCTRMAG 0.25 0 0 0 1 1\n")
    rec = read_text(write(tmp_path, text))
    np.testing.assert_allclose(rec.beam_angles, np.radians([-45, -22.5, 0, 22.5, 45]), atol=1e-7)
    assert (rec.range_max, rec.no_return) == (8.0, 8.191)
    np.testing.assert_array_equal(rec.time, [100.0, 100.25])
    assert rec.metadata["mag_unit"] == "uT" and rec.metadata["robot"] == "stark"
    assert rec.pose_kind == "reference" and np.isnan(rec.pose[1]).all()


def test_angle_min_max_and_explicit_beam_angles(tmp_path):
    rec = read_text(write(tmp_path, "# angle_min: -1\n# angle_max: 1\nLaser 3 1 1 1\nCTRMAG 0 0 0 0 0 0\n"))
    np.testing.assert_array_equal(rec.beam_angles, np.array([-1, 0, 1], np.float32))
    rec = read_text(write(tmp_path, "# beam_angles: -0.5 0.1 0.7\nLaser 3 1 1 1\nCTRMAG 0 0 0 0 0 0\n"))
    np.testing.assert_array_equal(rec.beam_angles, np.array([-0.5, 0.1, 0.7], np.float32))


@pytest.mark.parametrize("options", [
    {}, {"pose_kind": "reference"}, {"pose_kind": None}, {"mag": "xy"}, {"mag": ""}, {"compass": False},
    {"even_angles": False}, {"nan_pose_rows": (0, 4)}, {"hijack_at": (0, 3, 11)}, {"seed": 7, "steps": 40, "beams": 181},
])
def test_round_trip_is_exact(tmp_path, options):
    rec = make_recording(**options)
    path = tmp_path / "rt.mslog"
    save_recording(rec, path)
    back = load_recording(path)
    assert rec.equals(back), describe_difference(rec, back)
    assert back.metadata["sensor"] == "test scanner" and back.metadata["mag_unit"] == "uT"
    assert back.metadata["format"] == "text"


def test_round_trip_of_a_parsed_paper_log_is_stable(tmp_path):
    # complete the scan to 181 readings on its last line (which starts with a tab, then 1.87 1.87)
    text = PAPER_FIG3.replace("\n\t1.87\t1.87\t", "\n\t1.87\t1.87\t1\t2\t3\t")
    assert text.count("\t1\t2\t3\t") == 1
    first = read_text(write(tmp_path, text))
    assert first.beam_count == 181
    write_text(first, tmp_path / "again.txt")
    assert first.equals(read_text(tmp_path / "again.txt"))


def test_dropouts_are_written_as_no_return(tmp_path):
    rec = make_recording(dropouts=True)
    write_text(rec, tmp_path / "d.txt")
    back = read_text(tmp_path / "d.txt")
    assert back.ranges[0, 1] == np.float32(rec.no_return)
    mask = ~np.isnan(rec.ranges)
    np.testing.assert_array_equal(back.ranges[mask], rec.ranges[mask])


def test_writer_refuses_an_inconsistent_recording(tmp_path):
    rec = make_recording()
    target = tmp_path / "out.txt"
    target.write_text("old")
    rec.ranges = rec.ranges[:, :3]  # inconsistent on purpose: beam_angles still has 9 entries
    with pytest.raises(MagslamError, match=r"out\.txt: cannot write: Recording: beam_angles has shape \(9,\), "
                                           r"expected \(3\)"):
        write_text(rec, target)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_writer_failing_half_way_leaves_the_old_file(tmp_path, monkeypatch):
    import magslam_warp.io.text as text_module

    rec = make_recording(steps=12)
    target = tmp_path / "out.txt"
    target.write_text("old")
    calls = []
    real = text_module.format_float64

    def failing(value):
        calls.append(value)
        if len(calls) > 12:  # past the header: step lines have been written already
            raise OSError(28, "No space left on device")
        return real(value)

    monkeypatch.setattr(text_module, "format_float64", failing)
    with pytest.raises(OSError, match="No space left"):
        write_text(rec, target)
    assert len(calls) > 12
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


GOOD = "Laser 3 1 2 3\nCTRMAG 0.1 0.2 0.3 10 1 2\n"


@pytest.mark.parametrize("text, message", [
    (GOOD + "FOO 1 2\n", r"log\.txt:3: unknown keyword 'FOO'; expected Laser, CTRMAG, GTPOSE or HIJACK"),
    (GOOD + "1.5 2.5\n", r"log\.txt:3: numbers outside a Laser scan; expected a keyword"),
    ("Laser\n", r"log\.txt:1: Laser needs a reading count N \(expected 'Laser N r1 \.\.\. rN'\)"),
    ("Laser three 1 2 3\n", r"log\.txt:1: Laser reading count must be an integer, got 'three'"),
    ("Laser 1 5\n", r"log\.txt:1: Laser reading count must be >= 2, got 1"),
    (GOOD + "Laser 4 1 2 3 4\n", r"log\.txt:3: Laser has 4 readings, expected 3 like the first scan"),
    ("Laser 3 1 2\n3 4\n", r"log\.txt:2: Laser at line 1 declares 3 readings but more follow"),
    ("Laser 3 1 2\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:2: Laser at line 1 declares 3 readings but only 2 came "
                                            r"before 'CTRMAG'"),
    ("Laser 3 1 x 3\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: Laser reading 'x' is not a number"),
    ("Laser 3 1 nan 3\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: Laser reading 2 is 'nan'; expected a finite range"),
    ("Laser 3 1 inf 3\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: Laser reading 2 is 'inf'; expected a finite range"),
    ("Laser 3 1 -2 3\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: Laser reading 2 is negative \(-2\)"),
    ("Laser 3 1 1_0 3\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: Laser reading '1_0' is not a number"),
    ("CTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: CTRMAG before any Laser scan"),
    (GOOD + "CTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:3: CTRMAG without a Laser before it \(the previous scan already "
                                      r"has its CTRMAG at line 2\)"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 0\n", r"log\.txt:2: CTRMAG needs 6 fields \(dt speed turn_rate compass_deg "
                                            r"Bx By\) or 7 \(\+ Bz\), got 5"),
    ("Laser 3 1 2 3\nCTRMAG fast 0 0 0 0 0\n", r"log\.txt:2: CTRMAG dt 'fast' is not a number"),
    ("Laser 3 1 2 3\nCTRMAG nan 0 0 0 0 0\n", r"log\.txt:2: CTRMAG dt must be finite, got nan"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 inf 0 0 0\n", r"log\.txt:2: CTRMAG turn_rate must be finite, got inf"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 -inf 0\n", r"log\.txt:2: CTRMAG Bx must be finite or nan, got -inf"),
    ("Laser 3 1 2 3\nCTRMAG -0.1 0 0 0 0 0\n", r"log\.txt:2: CTRMAG dt must be >= 0 \[s\], got -0.1"),
    (GOOD + "HIJACK now\n" + GOOD, r"log\.txt:3: HIJACK takes no fields"),
    ("Laser 3 1 2 3\nHIJACK\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:2: HIJACK between a Laser \(line 1\) and its CTRMAG"),
    (GOOD + "HIJACK\n", r"log\.txt:3: HIJACK must be followed by a step \(Laser \+ CTRMAG\)"),
    (GOOD + "HIJACK\n\nHIJACK\n" + GOOD, r"log\.txt:5: second HIJACK in a row \(the first at line 3\); a step "
                                        r"follows at most one hijack"),
    ("Laser 3 1 1e39 3\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:1: Laser reading 2 '1e39' does not fit float32"),
    ("Laser 3 1 2\n 3e38 4e38\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:2: Laser at line 1 declares 3 readings but more"),
    ("Laser 4 1 2\n 3e38 4e38\nCTRMAG 0.1 0 0 0 0 0\n", r"log\.txt:2: Laser reading 4 '4e38' does not fit float32"),
    ("Laser 3 1 2 3\nCTRMAG 1e39 0 0 0 0 0\n", r"log\.txt:2: CTRMAG dt '1e39' does not fit float32"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 0 1e39 0 0\n", r"log\.txt:2: CTRMAG compass_deg '1e39' does not fit float32"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 -1e39 0\n", r"log\.txt:2: CTRMAG Bx '-1e39' does not fit float32"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 0 0 1 2\n", r"log\.txt:2: CTRMAG needs 6 fields .* got more than 7"),
    (GOOD + "GTPOSE 1 1e39 3\n", r"log\.txt:3: GTPOSE fields must fit float32"),
    ("Laser 3 1 " + "7" * 100_000 + "x 3\n", r"log\.txt:1: Laser reading '7{40}'\.\.\. \(100001 characters\) "
                                          r"is not a number$"),
    ("L" * 100_000 + " 1\n", r"log\.txt:1: unknown keyword 'L{40}'\.\.\. \(100000 characters\); expected"),
    ("GTPOSE 1 2 3\n" + GOOD, r"log\.txt:1: GTPOSE must follow the CTRMAG line of a step"),
    (GOOD + "GTPOSE 1 2 3\nGTPOSE 1 2 3\n", r"log\.txt:4: second GTPOSE for step 0"),
    (GOOD + "GTPOSE 1 2\n", r"log\.txt:3: GTPOSE needs 3 fields \(x y yaw\), got 2"),
    (GOOD + "GTPOSE 1 two 3\n", r"log\.txt:3: GTPOSE fields must be numbers \(x \[m\] y \[m\] yaw \[rad\]\)"),
    (GOOD + "GTPOSE 1 inf 3\n", r"log\.txt:3: GTPOSE fields must be finite or nan"),
    ("Laser 3 1 2\n", r"log\.txt:2: end of file: Laser at line 1 declares 3 readings, found 2"),
    ("Laser 3 1 2 3\n", r"log\.txt:2: end of file: expected CTRMAG after the Laser at line 1"),
    ("Laser 3 1 2 3\nLaser 3 1 2 3\n", r"log\.txt:2: expected CTRMAG after the Laser at line 1, got another Laser"),
    ("# only a comment\n\n", r"log\.txt:1: no Laser scans found \(expected 'Laser N r1 \.\.\. rN' lines\)"),
    ("# range_max: far\n" + GOOD, r"log\.txt:1: header range_max must be a number, got 'far'"),
    ("# range_max: inf\n" + GOOD, r"log\.txt:1: header range_max must be finite, got 'inf'"),
    ("# beams: 5 180\n" + GOOD, r"log\.txt:1: header beams says 5 beams, the scans have 3 readings"),
    ("# beams: 3\n" + GOOD, r"log\.txt:1: header beams must be 'N fov_deg', got '3'"),
    ("# beam_angles: 0 1\n" + GOOD, r"log\.txt:1: header beam_angles lists 2 angles, the scans have 3 readings"),
    ("# beam_angles: 0 1 1\n" + GOOD, r"log\.txt:1: beam angles must be finite and increasing"),
    ("# angle_min: 0\n" + GOOD, r"log\.txt:1: header needs both angle_min and angle_max \[rad\]"),
    ("# pose_kind: mocap\n" + GOOD + "GTPOSE 0 0 0\n", r"log\.txt:1: header pose_kind must be ground_truth or "
                                                        r"reference, got 'mocap'"),
    ("# range_max: 90\n# no_return: 81.87\n" + GOOD, r"log\.txt:2: header no_return \(81.87\) must be >= "
                                                     r"range_max \(90\)"),
    ("# range_min: 5\n# range_max: 4\n" + GOOD, r"log\.txt:1: header range_min / range_max: need 0 <= "
                                                r"range_min < range_max \[m\], got 5, 4"),
    ("# range_max: 0\n" + GOOD, r"log\.txt:1: header range_min / range_max: need 0 <= range_min < range_max"),
    ("Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 0 0\nLaser 3 1 2 3\nCTRMAG 0.1 0 0 0 0 0\n# time0: x\n", None),
])
def test_malformed_text_names_file_line_and_expectation(tmp_path, text, message):
    path = write(tmp_path, text)
    if message is None:  # '#' lines after the first scan are comments, not headers
        assert read_text(path).step_count == 2
        return
    with pytest.raises(MagslamError, match=message):
        read_text(path)


def test_declared_count_is_not_allocated(tmp_path):
    # a crafted count must not allocate: the parser keeps only the readings really there
    path = write(tmp_path, "Laser 999999999999 1 2\n")
    with pytest.raises(MagslamError, match=r"log\.txt:2: end of file: Laser at line 1 declares 999999999999 "
                                           r"readings, found 2"):
        read_text(path)
    with pytest.raises(MagslamError, match=r"log\.txt:2: end of file: Laser at line 1 declares 999999999999 "
                                           r"readings, found 2 \(too few to pad"):
        read_text(path, short_scans="pad")  # padding fills at most half a scan
    path = write(tmp_path, "Laser 9 1 2 3 4\nCTRMAG 0 0 0 0 0 0\n")
    with pytest.raises(MagslamError, match=r"log\.txt:2: Laser at line 1 declares 9 readings but only 4 came "
                                           r"before 'CTRMAG' \(too few to pad"):
        read_text(path, short_scans="pad")
    path = write(tmp_path, "Laser 8 1 2 3 4\nCTRMAG 0 0 0 0 0 0\n")
    with pytest.warns(UserWarning, match=r"log\.txt:1: Laser declares 8 readings but has 4"):
        assert np.isnan(read_text(path, short_scans="pad").ranges[0, 4:]).all()


def test_not_utf8_and_bad_options(tmp_path):
    path = tmp_path / "log.txt"
    path.write_bytes(b"Laser 3 1 2 3\nCTRMAG 0.1 0 0 0 0 0\n# caf\xe9\n")
    with pytest.raises(MagslamError, match=r"log\.txt:3: not UTF-8 text \(expected a Laser/CTRMAG log\)"):
        read_text(path)
    path.write_text(GOOD)
    with pytest.raises(MagslamError, match=r"log\.txt: short_scans must be 'error' or 'pad', got 'drop'"):
        read_text(path, short_scans="drop")
    with pytest.raises(MagslamError, match=r"log\.txt: unknown text reader options \['scan_topic'\]"):
        read_text(path, scan_topic="/scan")


def test_readings_wrap_across_any_number_of_lines(tmp_path):
    values = [round(0.5 + 0.01 * k, 2) for k in range(181)]
    body = "".join(("\n\t" if k % 7 == 0 else "  ") + str(v) for k, v in enumerate(values))
    rec = read_text(write(tmp_path, f"LASER\t181{body}\nctrmag 0.08 0.3 0 0 1 2\n"))
    np.testing.assert_array_equal(rec.ranges[0], np.array(values, np.float32))


def test_keywords_are_case_insensitive_but_unknown_ones_name_the_line(tmp_path):
    rec = read_text(write(tmp_path, "laser 3 1 2 3\nCtrMag 0.1 0 0 0 0 0\nhijack\nLASER 3 1 2 3\nCTRMAG 0 0 0 0 0 0\n"))
    assert rec.hijack.tolist() == [False, True]
    with pytest.raises(MagslamError, match=r"log\.txt:4: unknown keyword 'ODOM'"):
        read_text(write(tmp_path, "# header: 1\n" + GOOD + "ODOM 1 2 3\n"))


@pytest.mark.parametrize("header", ["magslam-text 2", "magslam-text", "magslam-text 1 extra"])
def test_a_format_version_this_reader_does_not_know_is_an_error_at_its_line(tmp_path, header):
    # "# format: magslam-text 99" was read as version 1 without a word.
    path = tmp_path / "log.txt"
    path.write_text(f"# note: x\n# format: {header}\nLaser 3 1 1 1\nCTRMAG 0.1 0 0 0 1 2\n")
    with pytest.raises(MagslamError, match=r"log\.txt:2: header format 'magslam-text.*this reader reads magslam-text 1"):
        read_text(path)


def test_the_format_header_of_this_version_and_other_format_comments_read(tmp_path):
    path = tmp_path / "log.txt"
    path.write_text("# format: magslam-text 1\nLaser 3 1 1 1\nCTRMAG 0.1 0 0 0 1 2\n")
    assert read_text(path).ranges.shape == (1, 3)
    path.write_text("# format: paper Fig. 3\nLaser 3 1 1 1\nCTRMAG 0.1 0 0 0 1 2\n")
    assert read_text(path).ranges.shape == (1, 3)


def test_a_byte_order_mark_and_crlf_line_ends_read_like_the_plain_log(tmp_path):
    # Windows editors save UTF-8 with a byte-order mark (Notepad did by default) and CRLF line ends
    plain = "Laser 3 1.0 2.0 3.0\nCTRMAG 0.1 0.2 0 255.3 -0.3 -1.2\nLaser 3 1.5 2.0 3.0\nCTRMAG 0.1 0.2 0 255 -0.3 -1\n"
    want = read_text(write(tmp_path, plain))
    path = tmp_path / "bom.txt"
    path.write_bytes(b"\xef\xbb\xbf" + plain.replace("\n", "\r\n").encode())
    assert read_text(path).equals(want)


def test_a_reading_of_zero_is_a_dropout_not_a_hit_at_the_laser(tmp_path):
    # with range_min 0 a 0 m reading was kept: the mapping kernel marked the laser's own cell occupied
    path = write(tmp_path, "Laser 3 1.0 0 3.0\nCTRMAG 0.1 0.2 0 255.3 -0.3 -1.2\nLaser 3 1.5 2.0 0.0\nCTRMAG 0.1 0 0 0 0 0\n")
    with pytest.warns(UserWarning, match=r"log\.txt: 2 laser readings of 0 m became dropouts \(no echo"):
        rec = read_text(path)
    np.testing.assert_array_equal(np.isnan(rec.ranges), [[False, True, False], [False, False, True]])
    kept = write(tmp_path, "# range_min: 0.05\nLaser 3 1.0 0 3.0\nCTRMAG 0.1 0.2 0 255.3 -0.3 -1.2\n", "min.txt")
    assert read_text(kept).ranges[0, 1] == 0.0     # below range_min: skipped by the engine as it is
