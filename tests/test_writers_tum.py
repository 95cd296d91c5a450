"""TUM trajectory files: hand-made poses, round trip, evo's format, malformed input."""

import math

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.writers.tum import quaternion_to_yaw, read_tum, write_tum, yaw_to_quaternion


def test_quaternion_of_hand_made_yaws():
    q = yaw_to_quaternion(np.array([0.0, math.pi / 2, -math.pi / 2, math.pi]))
    np.testing.assert_allclose(q[0], [0, 0, 0, 1])
    np.testing.assert_allclose(q[1], [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    np.testing.assert_allclose(q[2], [0, 0, -math.sin(math.pi / 4), math.cos(math.pi / 4)])
    np.testing.assert_allclose(q[3], [0, 0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(quaternion_to_yaw(q[:3]), [0, math.pi / 2, -math.pi / 2])


def test_file_lines(tmp_path):
    n = write_tum(tmp_path / "t.tum", np.array([0.0, 0.5]), np.array([[1.0, 2.0, 0.0], [3.0, -4.0, math.pi / 2]]),
                  comment="estimate")
    assert n == 2
    lines = (tmp_path / "t.tum").read_text().splitlines()
    data = [l for l in lines if not l.startswith("#")]
    assert lines[0] == "# estimate"
    assert data[0] == "0.0 1.0 2.0 0.0 0.0 0.0 0.0 1.0"
    values = [float(v) for v in data[1].split(" ")]
    assert len(values) == 8
    np.testing.assert_allclose(values, [0.5, 3, -4, 0, 0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    # evo reads with numpy-like parsing: space-delimited, '#' comments, 8 columns
    mat = np.loadtxt(tmp_path / "t.tum", comments="#", delimiter=" ")
    assert mat.shape == (2, 8)


def test_round_trip_and_nan_rows(tmp_path):
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.01, 0.2, 50))
    p = np.column_stack([rng.normal(0, 10, 50), rng.normal(0, 10, 50), rng.uniform(-math.pi, math.pi, 50)])
    p[7] = np.nan
    assert write_tum(tmp_path / "r.tum", t, p) == 49
    t2, p2 = read_tum(tmp_path / "r.tum")
    keep = np.arange(50) != 7
    np.testing.assert_array_equal(t2, t[keep])
    np.testing.assert_array_equal(p2[:, :2], p[keep, :2])
    d = (p2[:, 2] - p[keep, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(d)) < 1e-12


@pytest.mark.parametrize("text, needle", [
    ("0 1 2 3 0 0 0\n", "t.tum:1: expected 8 numbers"),
    ("# c\n0 1 2 0 0 0 0 x\n", "t.tum:2: expected 8 numbers .* non-numeric"),
    ("0 1 2 0 0 0 0 2\n", "t.tum:1: quaternion has norm 2"),
    ("0 1 2 0 1 0 0 0\n", "t.tum:1: rotation is not about z"),
    ("1 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n", "t.tum:2: timestamp goes backwards"),
    ("0 nan 0 0 0 0 0 1\n", "t.tum:1: non-finite"),
])
def test_bad_files(tmp_path, text, needle):
    (tmp_path / "t.tum").write_text(text)
    with pytest.raises(MagslamError, match=needle):
        read_tum(tmp_path / "t.tum")
