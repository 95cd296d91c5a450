"""Where the global search's candidates lie at a hijack's reappearance, against the un-hijacked parent.

For each reappearance step S (an injected hijack with a gap of G steps, as the sweep makes it), runs
the parent over the whole recording and the fork that drops steps [S - G, S) with the global search
on (``FilterConfig.reloc_global_search``), and prints: the rank of the first candidate within 0.5 m
and 15 deg of the parent's estimate at step S (the true place, since the parents sit within
0.01-0.38 m of the reference there), its exact score against the best's, the best candidate's
offset, and the fork's offset from the parent at a few iterations after the hijack.

Usage::

    python benchmarks/reloc_candidates.py ../shared/datasets/carmen/csail_raw.log.gz --steps 295,304 --seeds 0
"""

from __future__ import annotations

import argparse

import numpy as np

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine.config import design_config
from magslam_warp.engine.engine import Engine
from magslam_warp.io import load_recording
from magslam_warp.recording import wrap_angle
from magslam_warp.warp_setup import init_warp

from bench_common import injected_specs

ITERATIONS = (0, 1, 5, 10, 30, 60, 100)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording")
    ap.add_argument("--steps", required=True, help="reappearance steps, comma-separated")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--gap", type=int, default=100)
    ap.add_argument("--map", default="particle")
    ap.add_argument("--mode", default="laser")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE (numbers, true/false)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--timings", action="store_true", help="step uncaptured and print the search's seconds")
    args = ap.parse_args()
    init_warp()
    rec = load_recording(args.recording)
    config = design_config(args.map).replace(**{"reloc_global_search": True, **parse_config_overrides(args.set)})
    specs, forks = injected_specs(rec.step_count, [int(s) for s in args.seeds.split(",")],
                                  [int(s) for s in args.steps.split(",")], args.gap, args.mode)
    engine = Engine(rec, config, specs, device=args.device)
    if args.timings:
        timings: dict = {}
        while engine.entry_index < engine.entries:
            engine.step(timings)
        res = engine.results()
        print(f"global search: {timings.get('global_search', 0.0):.2f} s for {len(forks)} hijacks "
              f"({timings.get('global_search', 0.0) / max(1, len(forks)):.2f} s each); stages: "
              + ", ".join(f"{k} {v:.1f}" for k, v in sorted(timings.items(), key=lambda kv: -kv[1])[:8]))
    else:
        res = engine.run()
    cands = engine.global_search.candidates()
    scores = engine.global_search.candidate_scores()
    for i, parent, h, step in forks:
        truth = res[parent].online_trajectory[step] if res[parent].online_trajectory is not None \
            else res[parent].trajectory[step]
        c, sc = cands[i], scores[i]
        d = np.hypot(c[:, 0] - truth[0], c[:, 1] - truth[1]) if c.size else np.zeros(0)
        dyaw = np.degrees(np.abs(wrap_angle(c[:, 2] - truth[2]))) if c.size else np.zeros(0)
        near = np.flatnonzero((d < 0.5) & (dyaw < 15))
        rank = f"rank {near[0]} of {c.shape[0]} ({d[near[0]]:.2f} m, {dyaw[near[0]]:.1f} deg, score " \
               f"{sc[near[0]]:.2f} vs best {sc[0]:.2f})" if near.size else f"none of {c.shape[0]} near"
        best = f"best at {d[0]:.2f} m, {dyaw[0]:.0f} deg" if c.size else "no candidate"
        print(f"seed {specs[i].seed} step {step}: {rank}; {best}; top scores {np.round(sc[:6], 2).tolist()}")
        fork = res[i]
        for k in ITERATIONS:
            e = h + k
            if e >= fork.steps.size:
                break
            s = int(fork.steps[e])
            est = fork.online_trajectory[e] if fork.online_trajectory is not None else fork.trajectory[e]
            ref = res[parent].online_trajectory[s] if res[parent].online_trajectory is not None \
                else res[parent].trajectory[s]
            off = est[:2] - ref[:2]
            print(f"   iteration {k:3d}: fork - parent ({off[0]:+.2f}, {off[1]:+.2f}) m, "
                  f"{np.degrees(wrap_angle(est[2] - ref[2])):+.0f} deg, spread {fork.spread[e]:.2f} m")


if __name__ == "__main__":
    main()
