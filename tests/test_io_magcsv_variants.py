"""Magnetic CSV sequences written by spreadsheets and sensor apps (docs/FORMATS.md "Magnetic CSV").

Accepted: a header line (quoted or not) whose units are converted, ``;`` or tab separators with a
decimal comma, a byte-order mark, CRLF, scientific notation. Refused with one line naming the file
(and line): unknown or mixed units, a header of the wrong width, and values whose unit nothing
states and that cannot be microtesla / seconds / metres (tesla from ROS, gauss, nanoseconds, mm).
"""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.io.magcsv import read_magnetic_csv

N = 40


def sequence(n=N):
    t = 5.0 + 0.02 * np.arange(n)
    a = np.linspace(0, np.pi, n)
    xy = np.column_stack([np.cos(a), np.sin(a)])
    b = np.column_stack([3 + np.sin(a), 4 + np.cos(a), -40 + a])
    return tuple(np.round(v, 6) for v in (t, xy, b))       # every variant below prints them exactly


def write(folder, t_rows, loc_rows, mag_rows, name="1", newline="\n", encoding="utf-8"):
    for suffix, rows in (("time", t_rows), ("loc", loc_rows), ("mag", mag_rows)):
        (folder / f"{name}-{suffix}.csv").write_bytes((newline.join(rows) + newline).encode(encoding))
    return folder / f"{name}-mag.csv"


def plain(t, xy, b, sep=",", fmt="{:.6f}", comma=False):
    def cell(v):
        text = fmt.format(v)
        return text.replace(".", ",") if comma else text
    return ([cell(v) for v in t], [sep.join(map(cell, r)) for r in xy], [sep.join(map(cell, r)) for r in b])


@pytest.fixture
def want(tmp_path):
    t, xy, b = sequence()
    (tmp_path / "want").mkdir()
    return read_magnetic_csv(write(tmp_path / "want", *plain(t, xy, b)))


def same(rec, want):
    for name in ("time", "pose", "control", "mag"):
        np.testing.assert_allclose(getattr(rec, name), getattr(want, name), rtol=1e-6, atol=1e-5, err_msg=name)


@pytest.mark.parametrize("variant", ["header", "quoted-header", "semicolon-decimal-comma", "tab-decimal-comma",
                                     "tab-point", "bom-crlf", "scientific"])
def test_export_variants_read_like_the_plain_layout(tmp_path, want, variant):
    t, xy, b = sequence()
    if variant == "semicolon-decimal-comma":
        rows = plain(t, xy, b, sep=";", comma=True)
    elif variant == "tab-decimal-comma":
        rows = plain(t, xy, b, sep="\t", comma=True)
    elif variant == "tab-point":
        rows = plain(t, xy, b, sep="\t")
    elif variant == "scientific":                      # phyphox writes 0.000000000E0
        rows = plain(t, xy, b, fmt="{:.9E}")
    else:
        rows = plain(t, xy, b)
    if variant == "header":
        rows = (["t"] + rows[0], ["x,y"] + rows[1], ["Bx,By,Bz"] + rows[2])
    if variant == "quoted-header":
        rows = (['"Time (s)"'] + rows[0], ['"x (m)","y (m)"'] + rows[1],
                ['"Magnetic field x (\u00b5T)","Magnetic field y (\u00b5T)","Magnetic field z (\u00b5T)"'] + rows[2])
    if variant in ("semicolon-decimal-comma", "tab-decimal-comma"):    # a one-column file has no separator
        rows = (["Time (s)"] + rows[0], rows[1], rows[2])
    newline = "\r\n" if variant == "bom-crlf" else "\n"
    encoding = "utf-8-sig" if variant == "bom-crlf" else "utf-8"
    same(read_magnetic_csv(write(tmp_path, *rows, newline=newline, encoding=encoding)), want)


@pytest.mark.parametrize("mag_header, factor", [("Bx (T),By (T),Bz (T)", 1e-6), ("Bx [nT],By [nT],Bz [nT]", 1e3),
                                                ("bx (G),by (G),bz (G)", 1e-2), ("Bx (uT),By (uT),Bz (uT)", 1.0),
                                                ("Bx (mG),By (mG),Bz (mG)", 10.0)])
def test_a_field_unit_in_the_header_is_converted_to_microtesla(tmp_path, want, mag_header, factor):
    t, xy, b = sequence()
    rows = plain(t, xy, b * factor, fmt="{:.9e}")
    same(read_magnetic_csv(write(tmp_path, rows[0], rows[1], [mag_header] + rows[2])), want)


def test_time_and_position_units_in_the_header_are_converted(tmp_path, want):
    t, xy, b = sequence()
    rows = plain(t * 1e9, xy * 1000.0, b, fmt="{:.3f}")
    mag = plain(t, xy, b)[2]
    same(read_magnetic_csv(write(tmp_path, ["t (ns)"] + rows[0], ["x (mm),y (mm)"] + rows[1], mag)), want)


@pytest.mark.parametrize("scale, file, message", [
    # ROS sensor_msgs/MagneticField is in tesla: 48 uT = 4.8e-5 T
    ((1, 1, 1e-6), "1-mag.csv", r"1-mag\.csv: median field magnitude \d\.\d+e-05 is not microtesla \(the Earth's field "
                                r"is 25-65 uT; plausible 1-5000\); it looks like tesla"),
    ((1, 1, 1e-2), "1-mag.csv", r"median field magnitude 0\.\d+ is not microtesla .* it looks like gauss"),
    ((1, 1, 1e3), "1-mag.csv", r"median field magnitude \d\.\d+e\+04 is not microtesla .* it looks like nanotesla"),
    ((1e9, 1, 1), "1-time.csv", r"1-time\.csv: median sample interval 2e\+07 is not seconds"),
    ((1e3, 1, 1), "1-time.csv", r"1-time\.csv: median sample interval 20 is not seconds"),
    ((1, 1000, 1), "1-loc.csv", r"1-loc\.csv: median speed \S+ m/s if the positions are metres \(plausible under 10 m/s\)"),
])
def test_values_without_a_unit_that_cannot_be_si_are_refused(tmp_path, scale, file, message):
    t, xy, b = sequence()
    rows = plain(t * scale[0], xy * scale[1], b * scale[2], fmt="{:.9e}")
    with pytest.raises(MagslamError, match=message) as exc:
        read_magnetic_csv(write(tmp_path, *rows))
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("which, header, message", [
    ("mag", "Bx (A/m),By (A/m),Bz (A/m)", r"1-mag\.csv:1: unknown field unit 'a/m' in the header \(known: "),
    ("mag", "Bx (T),By (uT),Bz (T)", r"1-mag\.csv:1: the header states mixed units"),
    ("mag", "Bx (T),By,Bz", r"1-mag\.csv:1: the header states a unit for some columns only"),
    ("mag", '"Time (s)","Magnetic field x (\u00b5T)","Magnetic field y (\u00b5T)","Magnetic field z (\u00b5T)",'
            '"Absolute field (\u00b5T)"', r"1-mag\.csv:1: a header of 5 column\(s\) \('Time \(s\)', 'Magnetic field x "),
    ("time", "t (h)", r"1-time\.csv:1: unknown time unit 'h' in the header"),
    # `rostopic echo -p /imu/mag > S-mag.csv`: stamps, frame and covariance beside the field (in tesla)
    ("mag", "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.magnetic_field.x,"
            "field.magnetic_field.y,field.magnetic_field.z," + ",".join(f"field.magnetic_field_covariance{k}"
                                                                      for k in range(9)),
     r"1-mag\.csv:1: a header of 16 column\(s\) \('%time', 'field\.header\.seq', .*\); this file holds 3"),
])
def test_bad_headers_name_the_file_and_line(tmp_path, which, header, message):
    t, xy, b = sequence()
    rows = dict(zip(("time", "loc", "mag"), plain(t, xy, b)))
    rows[which] = [header] + rows[which]
    with pytest.raises(MagslamError, match=message):
        read_magnetic_csv(write(tmp_path, rows["time"], rows["loc"], rows["mag"]))


def test_a_decimal_comma_with_comma_separators_is_named(tmp_path):
    t, xy, b = sequence()
    rows = plain(t, xy, b)
    rows = (rows[0], rows[1], [",".join(v.replace(".", ",") for v in r.split(",")) for r in rows[2]])
    with pytest.raises(MagslamError, match=r"1-mag\.csv:1: expected 3 comma-separated number\(s\), got 6 \(a decimal "
                                           r"comma needs ';' or tab separators\)"):
        read_magnetic_csv(write(tmp_path, *rows))


def test_time_going_backwards_is_named_at_its_line_after_a_header(tmp_path):
    t, xy, b = sequence()
    t[7] = t[5]
    rows = plain(t, xy, b)
    with pytest.raises(MagslamError, match=r"1-time\.csv:9: time goes backwards"):   # header + 8th row
        read_magnetic_csv(write(tmp_path, ["t (s)"] + rows[0], rows[1], rows[2]))
