"""The odometry-gap bounds' velocity limits on CARMEN logs: what each log declares, what its odometry shows.

For each ``*_raw.log.gz`` (or given log): the PARAM limits, the fastest speed and turn rate the ODOM
stream itself sustains (:func:`magslam_warp.io.carmen_repairs.odometry_rate_limits`, the reader's
statistic), whether the ODOM lines carry velocities (the stop rule of ``frozen_silences`` needs
them), the steps the reader flags with their windows, and a SHA-256 of every array of the read
recording (run it on two checkouts to show two readers give bit-identical recordings).

Usage::

    python benchmarks/carmen_limits.py ../shared/datasets/carmen
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import pathlib
import warnings

import numpy as np

from magslam_warp.io.carmen import read_carmen
from magslam_warp.io.carmen_repairs import odometry_rate_limits, usual_period


def odom_stream(path: pathlib.Path) -> tuple[np.ndarray, dict[str, str]]:
    """The log's ODOM lines (stamp, x, y, theta, tv, rv), stably sorted by stamp, and its PARAMs."""
    rows, params = [], {}
    with gzip.open(path, "rt", errors="replace") if path.suffix == ".gz" else open(path) as f:
        for line in f:
            tok = line.split()
            if tok[:1] == ["ODOM"] and len(tok) >= 8:
                rows.append((float(tok[7]), *map(float, tok[1:6])))
            elif tok[:1] == ["PARAM"] and len(tok) >= 3:
                params[tok[1]] = tok[2]
    rows.sort(key=lambda r: r[0])
    return np.array(rows, np.float64).reshape(-1, 6), params


def recording_digest(rec) -> str:
    """SHA-256 of every array and scalar of a Recording (metadata, the reader's notes, left out)."""
    h = hashlib.sha256()
    for key, value in sorted(rec.__dict__.items()):
        if key == "metadata":
            continue
        h.update(key.encode())
        h.update(np.ascontiguousarray(value).tobytes() if isinstance(value, np.ndarray) else repr(value).encode())
    return h.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=pathlib.Path, help="logs, or folders of *_raw.log.gz")
    args = parser.parse_args()
    logs = [q for p in args.paths for q in (sorted(p.glob("*_raw.log.gz")) if p.is_dir() else [p])]
    for path in logs:
        odom, params = odom_stream(path)
        period = usual_period(odom[:, 0]) if odom.size else 0.0
        speed, turn = odometry_rate_limits(odom[:, 0], odom[:, 1:4], period) if odom.size else (0.0, 0.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rec = read_carmen(path)
        bound = rec.unobserved_motion
        flagged = [] if bound is None else np.flatnonzero(bound.any(axis=1)).tolist()
        windows = ", ".join(f"{i}: {bound[i, 0]:.3g} m {bound[i, 1]:.3g} rad" for i in flagged) or "none"
        print(f"{path.name}: PARAM {params.get('robot_max_t_vel', '-')} m/s {params.get('robot_max_r_vel', '-')} "
              f"rad/s; ODOM period {period:.3g} s, own {speed:.3f} m/s {turn:.3f} rad/s; velocities "
              f"{'yes' if odom.size and np.any(odom[:, 4:6] != 0) else 'no'}; flagged {windows}; "
              f"sha256 {recording_digest(rec)[:16]}")


if __name__ == "__main__":
    main()
