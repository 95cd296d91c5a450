"""Small hand-built recordings with random values for the format round-trip tests."""

from __future__ import annotations

import numpy as np

from magslam_warp.recording import Recording

PAPER_FIG3 = """\
Laser\t181\t7.54\t7.54\t7.54\t7.55\t7.54\t7.48\t7.49\t7.5\t7.53\t7.55\t7.56\t6.9
\t6.38\t6.14\t5.73\t5.37\t5.25\t4.95\t4.67\t2.34\t2.33\t2.31\t2.29\t2.27\t2.25
\t2.22\t2.21\t2.2\t2.19\t2.18\t2.17\t2.16\t2.15\t2.15\t2.13\t2.13\t2.13\t2.12
\t2.12\t2.12\t2.11\t2.11\t2.11\t2.12\t2.12\t2.12\t2.12\t2.12\t2.14\t2.79\t2.75
\t2.71\t2.67\t2.65\t2.62\t2.6\t2.56\t2.56\t2.64\t2.74\t2.9\t3.98\t3.97\t3.98
\t4.04\t4.07\t4.14\t4.22\t4.37\t4.65\t4.96\t5.3\t5.72\t6.17\t6.72\t7.37\t8.22
\t9.24\t10.54\t12.2\t81.87\t14.7\t24.95\t81.87\t81.87\t81.87\t81.87\t81.87\t15.24\t14.74
\t14.69\t10.51\t9.52\t4.77\t4.47\t81.91\t3.52\t81.87\t81.87\t81.87\t81.87\t81.87\t81.87
\t81.87\t3.67\t3.49\t3.33\t3.17\t3.03\t2.91\t2.79\t2.7\t2.61\t2.51\t2.44\t2.36
\t2.29\t2.22\t2.16\t2.1\t2.04\t1.9\t1.86\t1.82\t1.77\t1.73\t1.7\t1.69\t1.72
\t1.74\t1.8\t1.84\t1.86\t1.9\t1.94\t1.97\t2.02\t2.07\t2.11\t2.16\t2.21\t2.26
\t2.32\t2.39\t2.46\t2.53\t2.62\t2.57\t2.55\t2.53\t2.51\t2.5\t2.48\t2.47\t2.44
\t2.43\t2.41\t2.4\t2.38\t2.38\t2.36\t2.35\t2.34\t2.33\t2.33\t2.31\t2.32\t2.32
\t2.3\t2.24\t2.23\t1.86\t1.87\t1.87\t1.87\t1.87\t\t\t\t\t
\t1.87\t1.87\t\t\t\t\t\t\t\t\t\t\t
CTRMAG\t0.080029\t0.295245\t0\t255.34\t-0.337986\t-1.29203\t\t\t\t\t\t\t
"""
"""Fig. 3 of the paper, verbatim (tabs and trailing empty cells included)."""


def make_recording(steps: int = 12, beams: int = 9, *, seed: int = 0, pose_kind: str | None = "ground_truth",
                   hijack_at: tuple[int, ...] = (5,), mag: str = "xyz", compass: bool = True,
                   nan_pose_rows: tuple[int, ...] = (), even_angles: bool = True, dt_from_time: bool = False,
                   ns_time: bool = False, dropouts: bool = False) -> Recording:
    """A recording with random values in every field.

    Args:
        steps: Number of scans.
        beams: Beams per scan.
        seed: Seed of the random values.
        pose_kind: None for no poses.
        hijack_at: Steps flagged as following a hijack.
        mag: ``"xyz"`` all three components, ``"xy"`` Bz NaN, ``""`` no magnetometer.
        compass: False for an all-NaN compass.
        nan_pose_rows: Pose rows set to NaN.
        even_angles: Beam angles evenly spaced (else random increasing).
        dt_from_time: Time stamps first, dt = float32 differences, dt[0] = 0 (stamp-based formats).
        ns_time: Time stamps on whole nanoseconds as ``sec + nsec * 1e-9`` (MCAP stamps).
        dropouts: Put NaN readings into the ranges.
    """
    rng = np.random.default_rng(seed)
    range_max = 30.0
    ranges = rng.uniform(0.05, range_max * 1.1, (steps, beams)).astype(np.float32)
    ranges[rng.random((steps, beams)) < 0.1] = np.float32(range_max + 1.5)
    if dropouts:
        ranges[0, 1] = np.nan
    if even_angles:
        angles = np.linspace(-2.0, 2.1, beams).astype(np.float32)
    else:
        angles = np.sort(rng.uniform(-3, 3, beams)).astype(np.float32)
    speed = rng.normal(0.4, 0.3, steps).astype(np.float32)
    turn = rng.normal(0, 0.5, steps).astype(np.float32)
    if dt_from_time or ns_time:
        t_ns = 1_700_000_000 * 10**9 + np.cumsum(rng.integers(20_000_000, 120_000_000, steps))
        if ns_time:
            time = (t_ns // 10**9).astype(np.float64) + (t_ns % 10**9).astype(np.float64) * 1e-9
        else:
            time = 12.5 + np.cumsum(rng.uniform(0.02, 0.12, steps))
        dt = np.zeros(steps, np.float32)
        dt[1:] = np.diff(time).astype(np.float32)
    else:
        dt = rng.uniform(0.02, 0.12, steps).astype(np.float32)
        time = dt.astype(np.float64)
        time[0] = 3.25
        time = np.cumsum(time)
    control = np.stack([dt, speed, turn], axis=1)
    mag_values = None
    if mag:
        mag_values = rng.normal(0, 40, (steps, 3)).astype(np.float32)
        if mag == "xy":
            mag_values[:, 2] = np.nan
        mag_values[2] = np.nan
    compass_values = rng.uniform(-np.pi, np.pi, steps).astype(np.float32) if compass else None
    if compass_values is not None:
        compass_values[3] = np.nan
    hijack = np.zeros(steps, bool)
    hijack[list(hijack_at)] = True
    pose = None
    if pose_kind is not None:
        pose = np.column_stack([rng.uniform(-20, 20, (steps, 2)), rng.uniform(-np.pi, np.pi, steps)]).astype(np.float32)
        pose[list(nan_pose_rows)] = np.nan
    return Recording(time=time, ranges=ranges, beam_angles=angles, range_min=0.05, range_max=range_max,
                     no_return=range_max + 1.5, control=control, compass=compass_values, mag=mag_values,
                     hijack=hijack, pose=pose, pose_kind=pose_kind,
                     metadata={"mag_unit": "uT", "sensor": "test scanner", "world": "unit-test"})


def describe_difference(a: Recording, b: Recording) -> str:
    """Names of the fields where two recordings differ (for assertion messages)."""
    out = []
    for name in ("time", "ranges", "beam_angles", "control", "compass", "mag", "hijack", "pose"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            if (x is None) != (y is None):
                out.append(f"{name}: one is None")
            continue
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            out.append(name)
    for name in ("pose_kind", "range_min", "range_max", "no_return"):
        if getattr(a, name) != getattr(b, name):
            out.append(f"{name}: {getattr(a, name)!r} != {getattr(b, name)!r}")
    return ", ".join(out) or "none"
