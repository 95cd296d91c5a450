"""Along-corridor drift of the scan-matched proposal: a bare simulated corridor, and real logs.

Along a corridor the walls fit anywhere along its axis, so the scan likelihood is flat in that
direction and only the odometry knows how far the robot went. This script measures how far the
filter's estimate strays along the direction of travel, against the truth and beside raw odometry.

The measure is frame-free: for consecutive windows of the reference path of at least ``--window``
metres, the forward component of the relative motion over the window (``inv(pose_i) ⊕ pose_j``,
its x) of the estimate, of the odometry and of the reference; the along-track error of a window is
the estimate's (or odometry's) forward motion minus the reference's, over the windows where the
reference turns 10 deg at most (straight driving: the corridors). Reported per run: the ATE
(:mod:`magslam_warp.evaluation.accuracy`, SE(2)-aligned), the RMS and the mean (a bias: a negative
mean shortens the corridor) of the along-track window errors, and the share of windows whose error
exceeds odometry's by more than 5 cm.

Usage::

    # (a) a bare 80 m corridor from the simulator, driven there and back, the particle design
    python benchmarks/corridor_drift.py sim --seeds 0,1,2 [--set FIELD=VALUE ...]
    # (b) real logs: eval's TUM trajectories against the reference and the odometry
    magslam-warp eval ../shared/datasets/carmen/freiburg-079_raw.log.gz --seeds 2 --map particle \\
        --device cpu --no-isolate --out ev
    python benchmarks/corridor_drift.py log ev/freiburg-079_laser_seed0.tum \\
        ../shared/datasets/carmen/freiburg-079_ref.txt ../shared/datasets/carmen/freiburg-079_odom.tum \\
        --scans 1300:1450
"""

from __future__ import annotations

import argparse

import numpy as np

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine.config import design_config
from magslam_warp.evaluation.accuracy import AccuracyCase, evaluate_accuracy
from magslam_warp.recording import wrap_angle
from magslam_warp.sim import simulate
from magslam_warp.writers.tum import read_tum

CORRIDOR = {"length": 80.0, "furniture": False, "return_trip": True, "speed": 0.4, "dt": 0.25}
"""The simulated case: a bare 80 m x 2.5 m corridor (the laser reaches 20 m, so the middle 40 m
show no end wall), driven there and back at 0.4 m/s with a scan every 0.25 s (0.1 m), the
simulator's default odometry noise (3 % per step, a 2 % scale error per recording) and laser noise."""


def windows(reference: np.ndarray, length: float) -> list[tuple[int, int]]:
    """Consecutive (i, j) scan pairs whose reference path between them is at least ``length`` [m]."""
    step = np.hypot(*np.diff(reference[:, :2], axis=0).T)
    out, start, run = [], 0, 0.0
    for k, d in enumerate(step, start=1):
        run += d
        if run >= length:
            out.append((start, k))
            start, run = k, 0.0
    return out


def forward(poses: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Forward component [m] of the relative motion from pose i to pose j, per pair."""
    i = np.array([a for a, _ in pairs])
    j = np.array([b for _, b in pairs])
    d = poses[j, :2] - poses[i, :2]
    return np.cos(poses[i, 2]) * d[:, 0] + np.sin(poses[i, 2]) * d[:, 1]


def lateral_turn(poses: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Heading change [rad] from pose i to pose j, per pair."""
    i = np.array([a for a, _ in pairs])
    j = np.array([b for _, b in pairs])
    return wrap_angle(poses[j, 2] - poses[i, 2])


STRAIGHT = np.radians(10.0)
"""Windows where the reference turns more than this are left out: along-track is the driving
direction only where the robot drives straight (a corridor), not across a turn."""


def drift_row(estimate: np.ndarray, odometry: np.ndarray, reference: np.ndarray, length: float,
              scans: tuple[int, int] | None = None) -> dict:
    """The along-track statistics of one estimate (see the module docstring)."""
    pairs = windows(reference, length)
    pairs = [w for w, turn in zip(pairs, lateral_turn(reference, pairs)) if abs(turn) <= STRAIGHT]
    if scans is not None:
        pairs = [(a, b) for a, b in pairs if a >= scans[0] and b <= scans[1]]
    pairs = [(a, b) for a, b in pairs if np.all(np.isfinite(estimate[[a, b]]))]
    ref = forward(reference, pairs)
    est = forward(estimate, pairs) - ref
    odo = forward(odometry, pairs) - ref
    return {"windows": len(pairs), "est_rms": float(np.sqrt(np.mean(est ** 2))), "est_mean": float(est.mean()),
            "odo_rms": float(np.sqrt(np.mean(odo ** 2))), "odo_mean": float(odo.mean()),
            "worse": float(np.mean(np.abs(est) > np.abs(odo) + 0.05)),
            "est_total": float(est.sum()), "odo_total": float(odo.sum())}


def show(name: str, row: dict, ate: float | None = None, odo_ate: float | None = None) -> None:
    head = f"{name}: " + (f"ATE {ate:.3f} m (odometry {odo_ate:.3f}), " if ate is not None else "")
    print(head + f"{row['windows']} windows: along-track error per window RMS {row['est_rms']:.3f} m, "
          f"mean {row['est_mean']:+.4f} (odometry {row['odo_rms']:.3f}, {row['odo_mean']:+.4f}); summed "
          f"{row['est_total']:+.2f} m (odometry {row['odo_total']:+.2f}); worse than odometry by > 5 cm in "
          f"{100 * row['worse']:.0f} %")


def run_sim(args) -> None:
    options = dict(CORRIDOR, length=args.length)
    config = design_config("particle").replace(**parse_config_overrides(args.set or []))
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    for seed in seeds:
        rec = simulate("hallway", seed, **options)
        truth = rec.pose.astype(np.float64)
        case = AccuracyCase(f"corridor-{seed}", rec, truth, source="simulated bare corridor")
        result = evaluate_accuracy([case], config, [seed], device=args.device, isolate=False)
        run = result.runs[0]
        odometry = rec.dead_reckoning(restart_at_hijack=False)
        row = drift_row(run.trajectory, odometry, truth, args.window)
        rows.append((run.ate.rmse_m, result.odometry[case.name].rmse_m, row))
        show(f"seed {seed} ({rec.step_count} scans)", row, run.ate.rmse_m, result.odometry[case.name].rmse_m)
    ates = np.array([r[0] for r in rows])
    odos = np.array([r[1] for r in rows])
    print(f"median ATE {np.median(ates):.3f} m (odometry {np.median(odos):.3f}); seeds worse than odometry: "
          f"{int(np.sum(ates > odos))} of {len(rows)}; median along-track RMS "
          f"{np.median([r[2]['est_rms'] for r in rows]):.3f} m (odometry "
          f"{np.median([r[2]['odo_rms'] for r in rows]):.3f})")


def run_log(args) -> None:
    ref = np.loadtxt(args.reference, ndmin=2)[:, 2:5]
    _, odo = read_tum(args.odometry)
    scans = None
    if args.scans:
        a, b = (int(v) for v in args.scans.split(":"))
        scans = (a, b)
    for path in args.trajectories:
        _, est = read_tum(path)
        n = min(len(est), len(ref), len(odo))
        show(path, drift_row(est[:n], odo[:n], ref[:n], args.window, scans))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    s = sub.add_parser("sim", help="a bare simulated corridor, the particle design")
    s.add_argument("--seeds", default="0,1,2")
    s.add_argument("--length", type=float, default=CORRIDOR["length"], help="corridor length [m]")
    s.add_argument("--window", type=float, default=1.0, help="window of reference travel [m]")
    s.add_argument("--device", default="cpu")
    s.add_argument("--set", action="append", help="FilterConfig FIELD=VALUE over the particle design")
    g = sub.add_parser("log", help="eval's TUM trajectories of a real log")
    g.add_argument("trajectories", nargs="+")
    g.add_argument("reference", help="NAME_ref.txt ('index timestamp x y theta' per scan)")
    g.add_argument("odometry", help="NAME_odom.tum")
    g.add_argument("--window", type=float, default=1.0)
    g.add_argument("--scans", help="only windows within FIRST:LAST scans")
    args = ap.parse_args()
    if args.what == "sim":
        run_sim(args)
    else:
        run_log(args)


if __name__ == "__main__":
    main()
