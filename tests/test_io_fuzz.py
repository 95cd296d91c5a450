"""Property-based fuzzing of the text and CARMEN parsers: any input gives a Recording or a MagslamError.

The inputs are built from the formats' own vocabulary (keywords, counts, numbers, nan/inf, junk,
line breaks and comments) so that the parsers' deeper states are reached, plus raw bytes.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magslam_warp.errors import MagslamError
from magslam_warp.io.carmen import read_carmen
from magslam_warp.io.text import read_text
from magslam_warp.recording import Recording

NUMBERS = st.one_of(st.integers(-3, 400).map(str), st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
                    st.sampled_from(["nan", "inf", "-inf", "1e309", "0x10", "1_0", "81.87", "-0", "", "1e-45"]))
JUNK = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=6)
TEXT_TOKENS = st.one_of(NUMBERS, NUMBERS, NUMBERS, st.sampled_from(
    ["Laser", "LASER", "CTRMAG", "GTPOSE", "HIJACK", "#", "# range_max:", "# beams:", "# beam_angles:",
     "# angle_min:", "# angle_max:", "# no_return:", "# pose_kind:", "reference", "# time0:", "\n", "\n", "\t"]),
    JUNK)
CARMEN_TOKENS = st.one_of(NUMBERS, NUMBERS, NUMBERS, st.sampled_from(
    ["FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2", "RAWLASER1", "RAWLASER2", "ODOM", "TRUEPOS", "PARAM",
     "robot_front_laser_max", "laser_front_laser_fov", "magslam_beam_angles", "magslam_no_return",
     "robot_frontlaser_offset", "robot_rearlaser_offset", "inf", "-inf", "nan", "0", "\ufeff",
     "# HIJACK", "HIJACK", "SONAR", "host", "\n", "\n", "#"]), JUNK)

FUZZ = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _check(reader, data: bytes, **options) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.log"
        path.write_bytes(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                rec = reader(path, **options)
            except MagslamError as exc:
                message = str(exc)
                assert "\n" not in message and message.startswith(str(path)), message
                return
    assert isinstance(rec, Recording)
    assert rec.ranges.shape[0] == rec.time.shape[0] >= 1
    assert np.all(np.diff(rec.time) >= 0)


def _join(tokens: list[str]) -> bytes:
    return " ".join(tokens).encode("utf-8")


@FUZZ
@given(st.lists(TEXT_TOKENS, max_size=60), st.booleans())
def test_text_parser_gives_a_recording_or_one_clear_error(tokens, pad):
    _check(read_text, _join(tokens), short_scans="pad" if pad else "error")


@FUZZ
@given(st.lists(st.sampled_from([3, 4]), min_size=1, max_size=4), st.lists(TEXT_TOKENS, max_size=12),
       st.integers(0, 30))
def test_text_parser_near_valid_logs(counts, noise, at):
    # valid steps with noise spliced in somewhere
    lines = []
    for n in counts:
        lines += [f"Laser {n} " + " ".join(["1.5"] * n), "CTRMAG 0.1 0.2 0 90 1 2", "GTPOSE 0 0 0"]
    text = "\n".join(lines)
    cut = min(at * 7, len(text))
    _check(read_text, (text[:cut] + " ".join(noise) + text[cut:]).encode())


@FUZZ
@given(st.lists(CARMEN_TOKENS, max_size=60), st.sampled_from(["front", "rear"]))
def test_carmen_parser_gives_a_recording_or_one_clear_error(tokens, laser):
    _check(read_carmen, _join(tokens), laser=laser)


@FUZZ
@given(st.lists(CARMEN_TOKENS, max_size=14), st.integers(0, 40))
def test_carmen_parser_near_valid_logs(noise, at):
    lines = ["PARAM robot_front_laser_max 20 host 0", "ODOM 0 0 0 0.2 0 0 1.0 host 1.0",
             "FLASER 3 1 2 3 0 0 0 0 0 0 1.0 host 1.0", "TRUEPOS 0 0 0 0 0 0 1.0 host 1.0",
             "FLASER 3 1 2 3 0.1 0 0 0.1 0 0 1.1 host 1.1",
             "ROBOTLASER1 0 -1 2 1 8 0.01 0 3 1 2 3 0 0 0 0 0 0 0 0 0 0.5 0.3 1e6 1.2 host 1.2",
             "RAWLASER1 0 -1 2 1 8 0.01 0 3 1 inf 3 0 1.3 host 1.3", "RLASER 3 1 nan 0 0 0 3.14 0 0 0 1.4 host 1.4"]
    text = "\n".join(lines)
    cut = min(at * 9, len(text))
    _check(read_carmen, (text[:cut] + " ".join(noise) + text[cut:]).encode())


@FUZZ
@given(st.binary(max_size=300))
def test_raw_bytes(data):
    _check(read_text, data)
    _check(read_carmen, data)
