"""The one magnetometer scaling of every ROS 2 file: ``sensor_msgs/MagneticField`` carries tesla.

A recording's magnetometer is in the unit its ``metadata["mag_unit"]`` names (``"uT"`` for the
simulator and MCAP input, ``"sensor units"`` for the paper's text log). Writers multiply by
:func:`tesla_per_unit`, the MCAP reader by :func:`unit_per_tesla` of the unit that the file's
``magslam`` metadata names (``uT`` for a file without it, e.g. a real ROS 2 bag). A unit that is
not a known magnetic unit is written as if it were microtesla: the metadata record names it, so
reading the file back gives the values unchanged (:func:`is_tesla_unit` tells the two apart).
"""

from __future__ import annotations

import math

FIELD_RANGE_UT = (1.0, 5000.0)
"""Plausible median field magnitude [uT]: the Earth's 25-65 uT, indoor anomalies and a phone's
uncalibrated offsets stay inside; tesla (5e-5), gauss (0.5) and nT (5e4) fall far outside."""
EARTH_FIELD_UT = 48.0
"""A typical magnitude of the Earth's field [uT], to tell which unit a magnitude looks like."""
_LOOKS = (("microtesla", 1.0), ("tesla", 1e6), ("gauss", 100.0), ("nanotesla", 1e-3), ("millitesla", 1e3))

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


def unit_it_looks_like(magnitude: float) -> str:
    """The unit in which ``magnitude`` (a median field magnitude) is closest to the Earth's field,
    or ``"no field at all"`` for 0."""
    if not magnitude > 0:
        return "no field at all"
    return min(_LOOKS, key=lambda unit: abs(math.log10(magnitude * unit[1] / EARTH_FIELD_UT)))[0]
