"""Where a hijacked run settles, against its un-hijacked parent (same seed and mode, same SLAM frame).

For each reappearance step S (an injected hijack with a gap of G steps, as the sweep makes it), runs
the parent over the whole recording and the fork that drops steps [S - G, S), and prints the fork's
offset from the parent's estimate at the same recording step, its yaw difference and its particle
spread at a few post-hijack iterations. A fork that relocalized sits on the parent; one that settled
on a look-alike place sits there with a small spread.

Usage::

    python benchmarks/fork_offsets.py office-loop-2laps.mcap --steps 4108,2942 --seeds 0,1
"""

from __future__ import annotations

import argparse

import numpy as np

from magslam_warp.engine import FilterConfig, RunSpec, run_batch
from magslam_warp.io import load_recording
from magslam_warp.modes import PAPER_MODES
from magslam_warp.recording import wrap_angle
from magslam_warp.sweep.plan import injected_fork
from magslam_warp.warp_setup import init_warp

ITERATIONS = (0, 30, 60, 100, 150, 250)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording")
    ap.add_argument("--steps", required=True, help="reappearance steps, comma-separated")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--gap", type=int, default=100)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    init_warp()
    rec = load_recording(args.recording)
    seeds = [int(s) for s in args.seeds.split(",")]
    for step in (int(s) for s in args.steps.split(",")):
        h = step - args.gap
        schedule, flags = injected_fork(np.arange(rec.step_count), h, args.gap)
        specs = []
        for seed in seeds:
            for mode in PAPER_MODES:
                specs += [RunSpec(seed=seed, mode=mode),
                          RunSpec(seed=seed, mode=mode, schedule=schedule, hijack=flags, fork_of=len(specs), fork_at=h)]
        res = run_batch(rec, FilterConfig(), specs, device=args.device)
        for parent, fork in zip(res[::2], res[1::2]):
            for k in ITERATIONS:
                e = h + k
                if e >= fork.steps.size:
                    break
                s = int(fork.steps[e])
                d = fork.trajectory[e, :2] - parent.trajectory[s, :2]
                dyaw = np.degrees(wrap_angle(fork.trajectory[e, 2] - parent.trajectory[s, 2]))
                print(f"step {step} seed {parent.spec.seed} {parent.spec.mode:9s} iteration {k:3d}: fork - parent "
                      f"({d[0]:+.2f}, {d[1]:+.2f}) m, {dyaw:+.0f} deg, spread {fork.spread[e]:.2f} m")


if __name__ == "__main__":
    main()
