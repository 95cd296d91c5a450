"""How often the reference path leaves the odometry motion model's k-sigma support, per processed scan.

The scan-matched proposal's motion bound (``FilterConfig.match_motion_bound``) keeps each climb within
k standard deviations (Mahalanobis) of the particle's odometry prediction since its last processed
scan. That is only right when the true motion lies within that support: this script measures it on
a CARMEN log with reference poses. Scans are processed as the engine's gate does (after
``linear_update`` m or ``angular_update`` rad of odometry travel); between two processed scans the
odometry increments are composed and the odometry model's covariance propagated exactly as
``kernels/motion_prior.py`` does (its NumPy reference in tests/scanmatch_refs.py); the reference's
own relative motion between the two scans is compared with it. Prints, per log, the share of
processed steps whose squared Mahalanobis distance exceeds k^2 (all three axes, and the heading
alone against its own sigma), and the largest.

Usage::

    python benchmarks/motion_support.py ../shared/datasets/carmen/*_raw.log.gz
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import scanmatch_refs as ref  # noqa: E402

from magslam_warp.engine.config import PARTICLE_DESIGN, FilterConfig  # noqa: E402
from magslam_warp.io import load_recording  # noqa: E402


def relative(a, b):
    """``a^-1 ⊕ b``: pose b in the frame of pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(ref.wrap_angle(b[2] - a[2]))])


def steps(log: Path, cfg: FilterConfig):
    rec = load_recording(log)
    ref_path = Path(str(log).replace("_raw.log.gz", "_ref.txt"))
    table = np.loadtxt(ref_path, ndmin=2)
    truth = {int(r[0]): r[2:5] for r in table}
    out = []
    anchor, delta, cov, lin, ang = 0, np.zeros(3), np.zeros((3, 3)), 0.0, 0.0
    for k in range(1, rec.control.shape[0]):
        dt, v, w = (float(x) for x in rec.control[k])
        inc = ref.arc(v, w, dt)
        noise = ref.odometry_noise(inc, cfg.odom_srr, cfg.odom_srt, cfg.odom_str, cfg.odom_stt)
        cov = ref.propagate(delta, cov, inc, noise)
        delta = ref.compose(delta, inc)
        lin += abs(v * dt)
        ang += abs(w * dt)
        if lin >= cfg.linear_update or ang >= cfg.angular_update:
            if anchor in truth and k in truth and not np.any(rec.unobserved_motion[anchor + 1:k + 1] > 0):
                true = relative(truth[anchor], truth[k])
                e = np.array([true[0] - delta[0], true[1] - delta[1], float(ref.wrap_angle(true[2] - delta[2]))])
                full = float(e @ np.linalg.inv(cov + np.diag([1e-12, 1e-12, 1e-12])) @ e)
                out.append((full, e[2] ** 2 / cov[2, 2], math.degrees(e[2]), math.degrees(math.sqrt(cov[2, 2])),
                            e[0] ** 2 / cov[0, 0], e[1] ** 2 / cov[1, 1]))
            anchor, delta, cov, lin, ang = k, np.zeros(3), np.zeros((3, 3)), 0.0, 0.0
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
