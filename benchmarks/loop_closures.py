"""Every loop closure of one particle-design run, checked against the reference (issue 11).

    python benchmarks/loop_closures.py ../shared/datasets/carmen/freiburg-079_raw.log.gz --seed 1
    python benchmarks/loop_closures.py ../shared/datasets/carmen/fhw_raw.log.gz --seed 6 --probe --scans 100-120

Runs the default particle design (`--map particle`) step by step on one CPU thread and, after each
entry where a run searched (`kernels/loopsearch.py`), reads the search's state. For each move taken
at scan k it takes the old scan j < k - 200 nearest to scan k in the reference and compares the
estimate's pose of k relative to j (the online estimate at j; the centre before, the window's best
pose after the move) with the reference's: "better" where the move cuts the relative position error
and does not add more than about 1 deg of heading error. ``--probe`` searches at every processed
scan and takes nothing (``loop_trigger`` 0, ``loop_margin`` 1e6): it prints each scan's fit
(1 - misfit) at the climbed pose and at the window's best, and where that best lies. The window's
best is scored against the walls older than ``loop_settle`` scans (the search's own map; "fit a ->
b" prints the climbed pose's fit against the whole map, then the best pose's against those walls);
``--set loop_settle=0`` scores against every wall.
``--set FIELD=VALUE`` changes the configuration as `eval --set` does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine.config import design_config
from magslam_warp.engine.engine import Engine
from magslam_warp.engine.runs import RunSpec
from magslam_warp.evaluation.accuracy import absolute_trajectory_error
from magslam_warp.io import load_recording
from magslam_warp.io.reference import find_reference, read_reference
from magslam_warp.warp_setup import quiet_warp


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def relative(a, b):
    """Pose ``b`` in the frame of pose ``a`` (x, y, yaw)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    d = b[:2] - a[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap(b[2] - a[2])])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--probe", action="store_true")
    ap.add_argument("--scans", default=None, help="with --probe: print only scans A-B")
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    quiet_warp()
    rec = load_recording(args.log)
    ref = read_reference(find_reference(args.log), rec).pose
    changes = parse_config_overrides(args.set)
    if args.probe:
        changes.update(loop_search=True, loop_trigger=0.0, loop_margin=1e6)
    config = design_config("particle").replace(**changes)
    t0 = time.time()
    engine = Engine(rec, config, [RunSpec(seed=args.seed, mode="laser")], device="cpu")
    rows, taken = [], 0
    for e in range(engine.entries):
        engine.step()
        s = engine.state
        if not s.loop_search.numpy()[0]:
            continue
        near = s.loop_near.numpy()[0]
        count = int(s.loop_closures.numpy()[0])
        rows.append((int(engine.runs[0].schedule[e]), count > taken, s.gap_center.numpy()[0].astype(float),
                     s.loop_found.numpy()[0].astype(float), near[0] / near[1],
                     float(s.loop_score.numpy()[0].max()) / near[1]))
        taken = count
    result = engine.results()[0]
    traj = np.full((rec.step_count, 3), np.nan)
    traj[result.steps] = result.trajectory
    online = np.full((rec.step_count, 3), np.nan)
    online[result.steps] = result.online_trajectory
    ate = absolute_trajectory_error(traj, ref)
    moves = [r for r in rows if r[1]]
    print(f"{Path(args.log).name} seed {args.seed}: ATE {ate.rmse_m:.3f} m in {time.time() - t0:.0f} s; "
          f"{len(rows)} searches, {len(moves)} moves")
    if args.probe:
        lo, hi = (int(v) for v in args.scans.split("-")) if args.scans else (0, rec.step_count)
        for k, _, center, found, fit, best in rows:
            if lo <= k <= hi:
                d = found - center
                print(f"  scan {k}: fit {fit:.3f}, window best {best:.3f} ({best / max(fit, 1e-9):.2f}x) "
                      f"{np.hypot(d[0], d[1]):.2f} m {np.degrees(wrap(d[2])):.1f} deg away")
        return
    for k, _, center, found, fit, best in moves:
        old = np.arange(max(0, k - 200))
        if old.size == 0:
            print(f"  scan {k}: no old scan")
            continue
        j = int(old[np.argmin(np.hypot(*(ref[old, :2] - ref[k, :2]).T))])
        truth = relative(ref[j], ref[k])
        before, after = relative(online[j], center) - truth, relative(online[j], found) - truth
        before[2], after[2] = wrap(before[2]), wrap(after[2])
        better = np.hypot(*after[:2]) < np.hypot(*before[:2]) and abs(after[2]) < abs(before[2]) + 0.02
        d = found - center
        print(f"  scan {k} (old scan {j}, {np.hypot(*(ref[j, :2] - ref[k, :2])):.1f} m away): fit {fit:.2f} -> "
              f"{best:.2f}, moved {np.hypot(d[0], d[1]):.2f} m {np.degrees(wrap(d[2])):.1f} deg; relative error "
              f"{np.hypot(*before[:2]):.2f} m {np.degrees(before[2]):.1f} deg -> {np.hypot(*after[:2]):.2f} m "
              f"{np.degrees(after[2]):.1f} deg: {'better' if better else 'worse'}")


if __name__ == "__main__":
    main()
