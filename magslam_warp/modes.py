"""The filter's weighting modes: one definition, below every floor (kernels included).

A mode says which sensors weight the particles: ``laser`` (the laser scan only), ``mag`` (the
magnetic map only) or ``laser+mag`` (both, the paper's method). In the kernels a mode is a bit
code: bit 1 = laser scored, bit 2 = magnetic field scored.
"""

from __future__ import annotations

from magslam_warp.errors import MagslamError

LASER = "laser"
LASER_MAG = "laser+mag"
MAG = "mag"

MODES = (LASER, LASER_MAG, MAG)
"""Every weighting mode, in the order reports list them."""

PAPER_MODES = (LASER, LASER_MAG)
"""The two modes the paper compares: the default of ``run`` and ``sweep``, and the figure modes."""

MODE_BITS = {LASER: 1, MAG: 2, LASER_MAG: 3}
"""Bit code of each mode in the kernels (bit 1 laser, bit 2 magnetic)."""

RUN_CHOICES = {LASER: (LASER,), LASER_MAG: (LASER_MAG,), MAG: (MAG,), "both": PAPER_MODES}
"""What the ``run`` command's ``--mode`` values run."""


def check_mode(mode: str) -> str:
    """Return ``mode`` if it is a weighting mode name, else raise MagslamError."""
    if mode not in MODES:
        raise MagslamError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
    return mode


def mode_tag(mode: str) -> str:
    """File-name and topic form of a mode: ``laser+mag`` -> ``laser_mag``."""
    return mode.replace("+", "_")


def missing_sensor(mode: str, *, has_laser: bool, has_mag: bool) -> str | None:
    """What a recording lacks to be weighted in ``mode``: ``"laser scans"``, ``"magnetometer readings"``
    or None when it has both sensors the mode scores (bit 1 of its code: laser, bit 2: magnetic)."""
    bits = MODE_BITS[check_mode(mode)]
    if bits & 1 and not has_laser:
        return "laser scans"
    if bits & 2 and not has_mag:
        return "magnetometer readings"
    return None
