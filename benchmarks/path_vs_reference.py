"""Plot a run's trajectory over a CARMEN log's reference path, after the ATE's rigid fit.

A map can look clean and still hold the building twice (a corridor mapped again at another
heading): the estimate drawn over the reference, both in the reference frame after the same
least-squares rigid fit the ATE uses (:func:`magslam_warp.evaluation.metrics.rigid_fit`), shows
where. Also prints the ATE and, every ``--every`` scans, the heading error (estimate minus
reference after the fit).

Usage::

    magslam-warp run ../shared/datasets/carmen/freiburg-079_raw.log.gz --map particle --mode laser \\
        --no-segments --out run-freiburg
    python benchmarks/path_vs_reference.py run-freiburg/trajectory_laser.tum \\
        ../shared/datasets/carmen/freiburg-079_ref.txt docs/figures/freiburg-079_path_vs_reference.png
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from magslam_warp.evaluation.metrics import rigid_fit  # noqa: E402
from magslam_warp.recording import wrap_angle  # noqa: E402
from magslam_warp.writers.tum import read_tum  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trajectory", help="TUM trajectory of the run (one pose per scan)")
    ap.add_argument("reference", help="NAME_ref.txt: 'index timestamp x y theta' per scan")
    ap.add_argument("out", help="PNG to write")
    ap.add_argument("--every", type=int, default=500, help="print the heading error every N scans")
    args = ap.parse_args()
    _, est = read_tum(args.trajectory)
    ref = np.loadtxt(args.reference, ndmin=2)[:, 2:5]
    n = min(len(est), len(ref))
    est, ref = est[:n], ref[:n]
    fit = rigid_fit(est[:, :2], ref[:, :2])
    moved = fit.apply_poses(est)
    err = np.hypot(*(moved[:, :2] - ref[:, :2]).T)
    print(f"ATE RMSE {np.sqrt(np.mean(err ** 2)):.3f} m, max {err.max():.3f} m at scan {int(err.argmax())}")
    heading = np.degrees(wrap_angle(moved[:, 2] - ref[:, 2]))
    print("heading error [deg] at scans:", ", ".join(f"{i}: {heading[i]:.1f}" for i in range(0, n, args.every)))
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(ref[:, 0], ref[:, 1], "k-", lw=0.8, label="reference")
    ax.plot(moved[:, 0], moved[:, 1], "r-", lw=0.8, label="estimate (rigid fit)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right")
    fig.savefig(args.out, dpi=80, bbox_inches="tight")


if __name__ == "__main__":
    main()
