"""Iteration by iteration after an injected hijack: where the relocalising cloud is against its parent.

For each reappearance step S (an injected hijack dropping G steps, as the sweep makes it) runs the
un-hijacked parent and the fork, steps the engine one entry at a time and prints, per fork, one
character per post-hijack iteration: upper case while relocalising, lower case once mapping again;
``O``/``o`` where the fork's estimate (the weighted mean: what the filter knew then) is within the
sweep's thresholds (0.5 m, 15 deg) of its parent's at the same step, ``X``/``x`` where it is not.
Then the iterations where the cloud first came on the parent's pose and last left it, where the
relocalisation ended, the odometry driven [m] and turned [rad] from the reappearance to then, the
run's learned heading-noise factor (``odom_noise_prior``) at the hijack and at the end, and the
verdict of the sweep's on-map test (the best particle's ancestry against the parent's).

Usage::

    python benchmarks/reloc_trace.py ../shared/datasets/carmen/csail_raw.log.gz --steps 295,304,309 --seeds 0,1
    python benchmarks/reloc_trace.py LOG --steps 304 --seeds 1 --set odom_noise_prior=0 --rows
"""

from __future__ import annotations

import argparse

import numpy as np

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine.config import design_config
from magslam_warp.engine.engine import Engine
from magslam_warp.evaluation.metrics import (HOLD_STEPS, POSITION_THRESHOLD_M, YAW_THRESHOLD_DEG,
                                             relocalization_iteration, rigid_fit)
from magslam_warp.io import load_recording
from magslam_warp.io.reference import with_reference
from magslam_warp.recording import wrap_angle
from magslam_warp.warp_setup import init_warp

from bench_common import injected_specs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording")
    ap.add_argument("--steps", required=True, help="reappearance steps, comma-separated")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--gap", type=int, default=100)
    ap.add_argument("--map", default="particle")
    ap.add_argument("--mode", default="laser")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE")
    ap.add_argument("--rows", action="store_true", help="also print every iteration's offset and spread")
    ap.add_argument("--prior-noise-after-hijack", action="store_true",
                    help="forks restart the learned heading noise from its prior (factor 1, nothing seen) at the "
                         "hijack: does the noise state carried over from the parent decide?")
    ap.add_argument("--online", action="store_true",
                    help="print each parent's online error against the reference every 25 entries: the pose of "
                         "its best particle of that entry (what the map the robot would be kidnapped from was "
                         "built along), after the rigid fit of its final path")
    ap.add_argument("--npz", help="save each fork's per-iteration arrays here (NAME_seed_step.npz prefix)")
    args = ap.parse_args()
    init_warp()
    rec = with_reference(load_recording(args.recording), args.recording)
    config = design_config(args.map).replace(**parse_config_overrides(args.set))
    specs, forks = injected_specs(rec.step_count, [int(s) for s in args.seeds.split(",")],
                                  [int(s) for s in args.steps.split(",")], args.gap, args.mode)
    engine = Engine(rec, config, specs, device="cpu")
    if args.prior_noise_after_hijack:
        copy_forks = engine._copy_forks

        def copy_then_forget(e: int) -> None:
            copy_forks(e)
            st = engine.state
            for name, value in (("odom_scale", 1.0), ("odom_error", 0.0), ("odom_count", 0)):
                a = getattr(st, name).numpy()
                for _, child in engine.forks_at[e]:
                    a[child] = value
                getattr(st, name).assign(a)

        engine._copy_forks = copy_then_forget
    scale = np.ones((engine.entries, len(specs)), np.float32)
    while engine.entry_index < engine.entries:
        e = engine.entry_index
        engine.step()
        scale[e] = engine.state.odom_scale.numpy()
    res = engine.results()
    control = np.asarray(rec.control, float)
    if args.online and rec.pose is not None:
        hist, best = engine.state.hist_pose.numpy(), engine.state.best_log.numpy()
        ref = np.asarray(rec.pose, float)
        for p in sorted({parent for _, parent, _, _ in forks}):
            r = res[p]
            t = r.steps.size
            have = np.all(np.isfinite(ref[r.steps]), axis=1)
            a = rigid_fit(r.trajectory[have, :2], ref[r.steps[have], :2], r.trajectory[have, 2], ref[r.steps[have], 2])
            cur = np.array([hist[p, e, best[p, e]] if best[p, e] >= 0 else r.online_trajectory[e] for e in range(t)])
            err = np.hypot(*(a.apply_xy(cur[:, :2]) - ref[r.steps, :2]).T)
            fin = np.hypot(*(a.apply_xy(r.trajectory[:, :2]) - ref[r.steps, :2]).T)
            print(f"seed {specs[p].seed} parent: online best-particle error [m] / final path's, every 25 entries: "
                  + " ".join(f"{e}:{err[e]:.2f}/{fin[e]:.2f}" for e in range(0, t, 25)))
            off = np.flatnonzero(err > POSITION_THRESHOLD_M)
            print(f"   entries whose best particle is over {POSITION_THRESHOLD_M} m off: "
                  + " ".join(f"{e}:{err[e]:.1f}" for e in off))
    for i, parent, h, step in forks:
        fork, par = res[i], res[parent]
        online, ponline = fork.online_trajectory, par.online_trajectory
        prow = {int(s): k for k, s in enumerate(par.steps)}
        rows = [e for e in range(h, fork.steps.size) if int(fork.steps[e]) in prow]
        q = np.array([prow[int(fork.steps[e])] for e in rows])
        off = online[rows, :2] - ponline[q, :2]
        dist = np.hypot(off[:, 0], off[:, 1])
        dyaw = np.degrees(np.abs(wrap_angle(online[rows, 2] - ponline[q, 2])))
        on = (dist <= POSITION_THRESHOLD_M) & (dyaw <= YAW_THRESHOLD_DEG)
        reloc = fork.relocalizing[rows].astype(bool)
        marks = "".join(("O" if o else "X") if r else ("o" if o else "x") for o, r in zip(on, reloc))
        ended = int(np.flatnonzero(~reloc)[0]) if (~reloc).any() else None
        it = np.arange(len(rows))
        first_on = int(it[on][0]) if on.any() else None
        lost = None
        if first_on is not None:
            after = np.flatnonzero(~on[first_on:])
            lost = first_on + int(after[0]) if after.size else None
        drive = np.abs(control[fork.steps[rows], 0] * control[fork.steps[rows], 1])
        turn = np.abs(control[fork.steps[rows], 0] * control[fork.steps[rows], 2])
        drive[0] = turn[0] = 0.0          # the reappearance step's own motion is the gap's
        end_at = ended if ended is not None else len(rows) - 1
        bpos = np.hypot(*(fork.trajectory[rows, :2] - par.trajectory[q, :2]).T)
        byaw = np.degrees(np.abs(wrap_angle(fork.trajectory[rows, 2] - par.trajectory[q, 2])))
        verdict = relocalization_iteration(it, bpos, byaw, position_threshold_m=POSITION_THRESHOLD_M,
                                           yaw_threshold_deg=YAW_THRESHOLD_DEG, hold_steps=HOLD_STEPS,
                                           budget=config.reloc_iterations + HOLD_STEPS)
        ref_note = ""
        if rec.pose is not None:
            # the sweep's alignment: the fork's pre-hijack path (the ancestry of the best particle at
            # the hijack, i.e. the map the fork relocalises on) fitted onto the reference
            ref = np.asarray(rec.pose, float)
            pre = np.arange(h)
            pre = pre[np.all(np.isfinite(ref[fork.steps[pre]]), axis=1)]
            a = rigid_fit(fork.trajectory[pre, :2], ref[fork.steps[pre], :2], fork.trajectory[pre, 2],
                          ref[fork.steps[pre], 2])
            at = ref[step, :2]
            last = h - 1
            map_err = np.hypot(*(a.apply_xy(fork.trajectory[[last], :2])[0] - ref[fork.steps[last], :2]))
            par_err = np.hypot(*(a.apply_xy(par.trajectory[[prow[step]], :2])[0] - at))
            est = a.apply_poses(fork.trajectory[rows])
            rpos = np.hypot(*(est[:, :2] - ref[fork.steps[rows], :2]).T)
            ryaw = np.degrees(np.abs(wrap_angle(est[:, 2] - ref[fork.steps[rows], 2])))
            ok = np.isfinite(rpos)
            rv = relocalization_iteration(it[ok], rpos[ok], ryaw[ok], position_threshold_m=POSITION_THRESHOLD_M,
                                          yaw_threshold_deg=YAW_THRESHOLD_DEG, hold_steps=HOLD_STEPS,
                                          budget=config.reloc_iterations + HOLD_STEPS)
            # the same verdict with the parent's final path over the same entries as the fit instead
            pa = rigid_fit(par.trajectory[pre, :2], ref[par.steps[pre], :2], par.trajectory[pre, 2],
                           ref[par.steps[pre], 2])
            pest = pa.apply_poses(fork.trajectory[rows])
            ppos = np.hypot(*(pest[:, :2] - ref[fork.steps[rows], :2]).T)
            pyaw = np.degrees(np.abs(wrap_angle(pest[:, 2] - ref[fork.steps[rows], 2])))
            pv = relocalization_iteration(it[ok], ppos[ok], pyaw[ok], position_threshold_m=POSITION_THRESHOLD_M,
                                          yaw_threshold_deg=YAW_THRESHOLD_DEG, hold_steps=HOLD_STEPS,
                                          budget=config.reloc_iterations + HOLD_STEPS)
            ref_note = (f"; against the reference: the map's path {map_err:.2f} m off at the hijack, the parent's "
                        f"final path {par_err:.2f} m off at the reappearance, verdict {rv} (fitted on the "
                        f"parent's path instead: {pv})")
        print(f"seed {specs[i].seed} step {step} (entry {h}): first on {first_on}, off again {lost}, "
              f"relocalisation ended {ended} after {drive[:end_at + 1].sum():.1f} m / "
              f"{turn[:end_at + 1].sum():.2f} rad; heading-noise factor {scale[h - 1, parent]:.3f} at the hijack, "
              f"{scale[-1, i]:.3f} at the end; on-map verdict {verdict}{ref_note}")
        print("   " + marks)
        if args.npz:
            np.savez(f"{args.npz}_s{specs[i].seed}_{step}.npz", on=on, reloc=reloc, spread=fork.spread[rows],
                     dist=dist, dyaw=dyaw, drive=drive, turn=turn, best_pos=bpos, best_yaw=byaw)
        if args.rows:
            for k in range(len(rows)):
                print(f"   {k:3d} {'R' if reloc[k] else 'M'} off ({off[k, 0]:+6.2f}, {off[k, 1]:+6.2f}) m "
                      f"{np.degrees(wrap_angle(online[rows[k], 2] - ponline[q[k], 2])):+5.0f} deg  "
                      f"spread {fork.spread[rows[k]]:5.2f} m  best {bpos[k]:5.2f} m {byaw[k]:4.0f} deg  "
                      f"driven {drive[:k + 1].sum():6.1f} m")


if __name__ == "__main__":
    main()
