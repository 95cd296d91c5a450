"""The one magnetometer scaling of every ROS 2 file: ``sensor_msgs/MagneticField`` carries tesla.

A recording's magnetometer is in the unit its ``metadata["mag_unit"]`` names (``"uT"`` for the
simulator and MCAP input, ``"sensor units"`` for the paper's text log). Writers multiply by
:func:`tesla_per_unit`, the MCAP reader by :func:`unit_per_tesla` of the unit that the file's
``magslam`` metadata names (``uT`` for a file without it, e.g. a real ROS 2 bag). A unit that is
not a known magnetic unit is written as if it were microtesla: the metadata record names it, so
reading the file back gives the values unchanged (:func:`is_tesla_unit` tells the two apart).
"""

from __future__ import annotations

_EXPONENT = {"T": 0, "mT": -3, "uT": -6, "nT": -9, "G": -4, "mG": -7}
_UNKNOWN_EXPONENT = -6


def is_tesla_unit(unit: str | None) -> bool:
    """Whether ``unit`` is a magnetic unit with a known factor to tesla."""
    return unit in _EXPONENT


def tesla_per_unit(unit: str | None) -> float:
    """Tesla per recording unit (an unknown unit counts as microtesla)."""
    return 10.0 ** _EXPONENT.get(unit, _UNKNOWN_EXPONENT)


def unit_per_tesla(unit: str | None) -> float:
    """Recording units per tesla, the inverse of :func:`tesla_per_unit`."""
    return 10.0 ** -_EXPONENT.get(unit, _UNKNOWN_EXPONENT)
