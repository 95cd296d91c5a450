"""How often the reference path leaves the odometry motion model's k-sigma support, per processed scan.

The scan-matched proposal's motion bound (``FilterConfig.match_motion_bound``) keeps each climb within
k standard deviations (Mahalanobis) of the particle's odometry prediction since its last processed
scan. That is only right when the true motion lies within that support: this script measures it on
a CARMEN log with reference poses, by replaying the log's odometry through the engine's own
kernels: the update gate (``kernels/entry.py``: a scan after ``linear_update`` m or ``angular_update``
rad of odometry travel, and every odometry-gap step) and the motion prior
(``kernels/motion_prior.py``: the odometry increments composed and the odometry model's covariance
propagated between two processed scans); the reference's own relative motion between the two scans
is compared with it (gap steps, where the bound is off, are left out). Prints, per log, the share of
processed steps whose squared Mahalanobis distance exceeds k^2 (all three axes, and the heading
alone against its own sigma), and the largest.

Usage::

    python benchmarks/motion_support.py ../shared/datasets/carmen/*_raw.log.gz
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import warp as wp

from magslam_warp.engine.config import PARTICLE_DESIGN, FilterConfig
from magslam_warp.io import load_recording
from magslam_warp.kernels.entry import launch_process_gate
from magslam_warp.kernels.motion import MOTION_MODELS
from magslam_warp.kernels.motion_prior import launch_prior_accumulate, launch_prior_anchor


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def relative(a, b):
    """``a^-1 ⊕ b``: pose b in the frame of pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])])


def steps(log: Path, cfg: FilterConfig):
    """Per processed scan with reference poses at both ends: (squared Mahalanobis distance of the
    reference's motion, the heading's alone, heading error [deg], heading sigma [deg], x's, y's)."""
    rec = load_recording(log)
    table = np.loadtxt(Path(str(log).replace("_raw.log.gz", "_ref.txt")), ndmin=2)
    truth = {int(r[0]): r[2:5] for r in table}
    d = "cpu"

    def i32(v):
        return wp.array(np.asarray(v, np.int32), dtype=wp.int32, device=d)

    n = rec.control.shape[0]
    schedule = i32(np.arange(n)[None])
    control = wp.array(rec.control, dtype=wp.float32, device=d)
    unobserved = wp.array(rec.unobserved_motion, dtype=wp.vec2, device=d)
    one, zero = i32([1]), i32([0])
    travel = wp.zeros(1, dtype=wp.vec2, device=d)
    laser_on, mag_on, process, search, on = (wp.zeros(1, dtype=wp.int32, device=d) for _ in range(5))
    delta = wp.zeros(1, dtype=wp.vec3, device=d)
    cov = wp.zeros(1, dtype=wp.mat33, device=d)
    anchor = wp.zeros((1, 1), dtype=wp.vec3, device=d)
    out, last = [], 0
    for k in range(n):
        entry = i32([k])
        laser_on.fill_(1)
        launch_process_gate(entry, one, zero, zero, schedule, control, travel, laser_on, mag_on, process, unobserved,
                            search, linear_update=cfg.linear_update, angular_update=cfg.angular_update,
                            gap_linear=cfg.match_linear_step, gap_angular=cfg.match_angular_step, device=d)
        launch_prior_accumulate(entry, one, zero, search, schedule, control, delta, cov, on,
                                model=MOTION_MODELS[cfg.motion_model], speed_error=cfg.speed_error,
                                speed_error_ratio=cfg.speed_error_ratio, turn_rate_error=cfg.turn_rate_error,
                                turn_rate_error_ratio=cfg.turn_rate_error_ratio,
                                reloc_noise_scale=cfg.reloc_noise_scale, srr=cfg.odom_srr, srt=cfg.odom_srt,
                                str_=cfg.odom_str, stt=cfg.odom_stt, device=d)
        if not process.numpy()[0]:
            continue
        if k > 0 and on.numpy()[0] and last in truth and k in truth:
            dl = delta.numpy()[0].astype(np.float64)
            c = cov.numpy()[0].astype(np.float64)
            true = relative(truth[last], truth[k])
            e = np.array([true[0] - dl[0], true[1] - dl[1], wrap(true[2] - dl[2])])
            full = float(e @ np.linalg.inv(c + np.eye(3) * 1e-12) @ e)
            out.append((full, e[2] ** 2 / c[2, 2], math.degrees(e[2]), math.degrees(math.sqrt(c[2, 2])),
                        e[0] ** 2 / c[0, 0], e[1] ** 2 / c[1, 1]))
        launch_prior_anchor(one, anchor, one, anchor, delta, cov, device=d)
        last = k
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--k", type=float, default=3.0)
    args = ap.parse_args()
    cfg = FilterConfig(**PARTICLE_DESIGN)
    k2 = args.k ** 2
    print(f"| log | processed steps | beyond {args.k:g} sigma (x, y, yaw) | x alone | y alone | heading alone | "
          "largest Mahalanobis | median heading sigma [deg] | largest heading error [deg] |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for log in args.logs:
        s = steps(log, cfg)
        name = log.name.replace("_raw.log.gz", "")
        print(f"| {name} | {len(s)} | {np.mean(s[:, 0] > k2):.1%} | {np.mean(s[:, 4] > k2):.1%} | "
              f"{np.mean(s[:, 5] > k2):.1%} | {np.mean(s[:, 1] > k2):.1%} | "
              f"{math.sqrt(s[:, 0].max()):.1f} | {np.median(s[:, 3]):.2f} | {np.abs(s[:, 2]).max():.1f} |")


if __name__ == "__main__":
    main()
