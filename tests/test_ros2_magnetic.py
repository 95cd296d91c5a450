"""ros2/magnetic.py: the one tesla scaling of MagneticField, in the MCAP writer, its reader and Foxglove."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from io_fixtures import make_recording
from magslam_warp.io import load_recording, save_recording
from magslam_warp.ros2.magnetic import is_tesla_unit, tesla_per_unit, unit_per_tesla
from magslam_warp.writers.foxglove import write_raw_mcap


def _decoded(path, topic):
    with open(path, "rb") as fh:
        return [m for _, ch, _, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
                if ch.topic == topic]


def _mcap_copy(rec, unit):
    control = rec.control.copy()
    control[0, 0] = 0
    return dataclasses.replace(rec, compass=None, control=control, metadata={**rec.metadata, "mag_unit": unit})


@pytest.mark.parametrize("unit, factor", [("T", 1.0), ("mT", 1e-3), ("uT", 1e-6), ("nT", 1e-9), ("G", 1e-4),
                                          ("mG", 1e-7)])
def test_known_units(unit, factor):
    assert is_tesla_unit(unit)
    assert tesla_per_unit(unit) == pytest.approx(factor, rel=1e-15)
    assert tesla_per_unit(unit) * unit_per_tesla(unit) == pytest.approx(1.0, rel=1e-15)


def test_unknown_unit_counts_as_microtesla():
    assert not is_tesla_unit("sensor units") and not is_tesla_unit(None)
    assert tesla_per_unit("sensor units") == 1e-6 and unit_per_tesla("sensor units") == 1e6


@pytest.mark.parametrize("unit", ["nT", "uT", "sensor units"])
def test_mcap_writes_tesla_and_reads_the_unit_back(tmp_path, unit):
    rec = _mcap_copy(make_recording(steps=6, beams=5, ns_time=True), unit)
    path = tmp_path / "m.mcap"
    save_recording(rec, path)
    step = int(np.flatnonzero(np.isfinite(rec.mag[:, 0]))[0])
    field = _decoded(path, "/imu/mag")[step].magnetic_field
    assert field.x == pytest.approx(float(rec.mag[step, 0]) * tesla_per_unit(unit), rel=1e-12)
    back = load_recording(path)
    assert back.metadata["mag_unit"] == unit
    np.testing.assert_allclose(back.mag, rec.mag, rtol=1e-6)


def test_foxglove_raw_file_scales_as_the_recording_writer(tmp_path):
    rec = dataclasses.replace(make_recording(steps=6, beams=5), metadata={"mag_unit": "nT"})
    summary = write_raw_mcap(tmp_path / "raw.mcap", rec)
    step = int(np.flatnonzero(np.isfinite(rec.mag[:, 1]))[0])
    field = _decoded(tmp_path / "raw.mcap", "/magnetic_field")[step].magnetic_field
    assert field.y == pytest.approx(float(rec.mag[step, 1]) * 1e-9, rel=1e-12)
    assert summary.metadata["magnetic_field"] == "tesla"
