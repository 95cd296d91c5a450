"""A plain-data summary of a recording (what ``magslam-warp info`` shows)."""

from __future__ import annotations

import numpy as np

from magslam_warp.recording import Recording


def summarize(recording: Recording, *, format: str | None = None) -> dict:
    """Facts about a recording as JSON-ready values.

    Keys: ``format``, ``steps``, ``duration_s``, ``beams``, ``angle_min_deg``, ``angle_max_deg``,
    ``range_min_m``, ``range_max_m``, ``no_return_m``, ``no_return_fraction``, ``sensors`` (dict of
    bool: laser, odometry, magnetometer, compass, ground_truth, reference), ``mag_unit``,
    ``hijacks`` (count), ``hijack_steps`` (list), ``segments``, ``path_length_m``, ``path_source``
    ("poses" or "dead reckoning"), ``extent_m`` ({x_min, x_max, y_min, y_max}), ``metadata``, and
    what the reader found or repaired: ``repairs`` (list of lines), ``time_source``,
    ``no_return_source``, ``pose_source``, ``odometry_gaps`` (None where the reader says nothing)
    and ``laser_offset_m``.
    """
    rec = recording
    if rec.pose is not None and np.any(np.isfinite(rec.pose[:, :2]).all(axis=1)):
        xy = rec.pose[:, :2].astype(np.float64)
        xy = xy[np.isfinite(xy).all(axis=1)]
        source = "poses"
    else:
        xy = rec.dead_reckoning()[:, :2]
        source = "dead reckoning"
    odometry = bool(np.any(rec.control[:, 1] != 0) or np.any(rec.control[:, 2] != 0))
    return {
        "format": format or rec.metadata.get("format"),
        "steps": rec.step_count,
        "duration_s": float(rec.time[-1] - rec.time[0]),
        "beams": rec.beam_count,
        "angle_min_deg": float(np.degrees(rec.beam_angles[0])) if rec.has_laser else None,
        "angle_max_deg": float(np.degrees(rec.beam_angles[-1])) if rec.has_laser else None,
        "range_min_m": rec.range_min,
        "range_max_m": rec.range_max,
        "no_return_m": rec.no_return,
        "no_return_fraction": float(rec.no_return_mask().mean()) if rec.has_laser else None,
        "sensors": {
            "laser": rec.has_laser,
            "odometry": odometry,
            "magnetometer": rec.has_mag,
            "compass": rec.has_compass,
            "ground_truth": rec.pose is not None and rec.pose_kind == "ground_truth",
            "reference": rec.pose is not None and rec.pose_kind == "reference",
        },
        "mag_unit": rec.metadata.get("mag_unit") if rec.has_mag else None,
        "hijacks": int(rec.hijack.sum()),
        "hijack_steps": [int(s) for s in rec.hijack_steps],
        "segments": len(rec.segments()),
        "path_length_m": rec.path_length(),
        "path_source": source,
        "extent_m": {"x_min": float(xy[:, 0].min()), "x_max": float(xy[:, 0].max()),
                     "y_min": float(xy[:, 1].min()), "y_max": float(xy[:, 1].max())},
        "metadata": dict(rec.metadata),
        "repairs": [line for line in rec.metadata.get("repairs", "").split("\n") if line],
        "time_source": _TIME_SOURCES.get(rec.metadata.get("time_repair", ""), None),
        "no_return_source": rec.metadata.get("no_return_source"),
        "pose_source": rec.metadata.get("pose_source"),
        "odometry_gaps": rec.metadata.get("odometry_gaps"),
        "laser_offset_m": rec.laser_offset,
    }


_TIME_SOURCES = {"as logged": "the logged stamps", "stamps": "the logged stamps, repaired",
                 "clock": "a derived clock (the logged stamps are unusable)",
                 "logger": "the logger_timestamps (the ipc_timestamps are unusable)"}
