"""Reference poses in a run's SLAM frame, for drawing them over the run's map.

The estimate lives in the SLAM frame (the robot starts at (0, 0, 0)); ground truth lives in the
world frame. As in the evaluation (:mod:`magslam_warp.evaluation.metrics`), the two are related by
the rigid 2-D fit of the estimate onto the reference on the run's pre-hijack segment; here the
inverse of that fit moves the reference into the SLAM frame.
"""

from __future__ import annotations

import math

import numpy as np

from magslam_warp.evaluation.metrics import rigid_fit
from magslam_warp.recording import Recording, wrap_angle


def run_hijack_entries(recording: Recording, result) -> list[int]:
    """Schedule entries of a run that follow a hijack (from its spec, else the recording)."""
    flags = getattr(getattr(result, "spec", None), "hijack", None)
    if flags is None:
        flags = recording.hijack[np.asarray(result.steps)]
    return [int(i) for i in np.flatnonzero(np.asarray(flags, bool))]


def reference_in_slam_frame(recording: Recording, result) -> np.ndarray | None:
    """Reference poses of every recording step, (steps, 3), moved into ``result``'s SLAM frame.

    Returns None when the recording has no poses or the pre-hijack segment has no pose.
    """
    if recording.pose is None:
        return None
    ref = recording.pose.astype(np.float64)
    steps = np.asarray(result.steps)
    est = np.asarray(result.trajectory, dtype=np.float64)
    hijacks = run_hijack_entries(recording, result)
    pre = np.arange(len(steps)) < (hijacks[0] if hijacks else len(steps))
    ok = pre & np.all(np.isfinite(ref[steps]), axis=1) & np.all(np.isfinite(est), axis=1)
    if not ok.any():
        return None
    to_ref = rigid_fit(est[ok, :2], ref[steps][ok, :2], est[ok, 2], ref[steps][ok, 2])
    c, s = math.cos(-to_ref.theta), math.sin(-to_ref.theta)
    xy = ref[:, :2] - np.array([to_ref.tx, to_ref.ty])
    out = np.empty_like(ref)
    out[:, 0] = c * xy[:, 0] - s * xy[:, 1]
    out[:, 1] = s * xy[:, 0] + c * xy[:, 1]
    out[:, 2] = wrap_angle(ref[:, 2] - to_ref.theta)
    return out
