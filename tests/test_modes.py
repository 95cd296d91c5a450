"""The weighting modes' one definition: which sensors each mode needs."""

from __future__ import annotations

import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.modes import LASER, LASER_MAG, MAG, MODES, check_mode, missing_sensor, mode_tag


@pytest.mark.parametrize("has_laser,has_mag,expected", [
    (True, True, {LASER: None, LASER_MAG: None, MAG: None}),
    (True, False, {LASER: None, LASER_MAG: "magnetometer readings", MAG: "magnetometer readings"}),
    (False, True, {LASER: "laser scans", LASER_MAG: "laser scans", MAG: None}),
    (False, False, {LASER: "laser scans", LASER_MAG: "laser scans", MAG: "magnetometer readings"}),
])
def test_missing_sensor_follows_the_mode_bits(has_laser, has_mag, expected):
    assert {m: missing_sensor(m, has_laser=has_laser, has_mag=has_mag) for m in MODES} == expected


def test_unknown_modes_are_refused_by_name():
    with pytest.raises(MagslamError, match="unknown mode 'lidar'"):
        check_mode("lidar")
    with pytest.raises(MagslamError, match="unknown mode"):
        missing_sensor("magnetic", has_laser=True, has_mag=True)
    assert mode_tag(LASER_MAG) == "laser_mag"
