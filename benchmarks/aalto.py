"""The magnetic half of the method on a real magnetometer (magnetic-aalto, Solin et al. 2018).

Two measurements, both from the three Invensense sequences (``S-time.csv``, ``S-loc.csv``,
``S-mag.csv``: 50 Hz field in the floor frame with Vicon positions, no laser):

1. **Map quality**: the planar-magnitude map sqrt(Bx^2 + By^2) built from sequence 1 at its
   reference positions (mean per cell, unknown cells filled within ``mag_fill_radius`` as the
   filter does, bilinear lookup: the engine's own kernels) predicts the field along sequences 2
   and 3. RMSE [uT] of predicted against measured, over the samples the map covers, as a
   function of the cell size, against the field's own spread (standard deviation of the measured
   value) and against predicting sequence 1's mean everywhere.
2. **Localization on the saved magnetic map** (``--mode mag``, map from sequence 1 at 0.2 m):
   odometry simulated from the reference poses of sequences 2 and 3 (heading from the path
   tangent) with the simulator's noise model (``magslam_warp.sim.sensors.odometry``, SimConfig
   defaults: speed x (1 + N(0, 2 %) per run + N(0, 3 %) per step), turn rate x (1 + N(0, 3 %)) +
   N(0, 0.002) rad/s + N(0, 0.01) rad/s), a different noise draw per seed. Tracking (start at the
   true start pose) against dead reckoning of the same noisy odometry; and global localization
   (uniform reset over the mapped area) counted as relocalized when the error stays <= 0.5 m for
   50 consecutive entries.

Usage::

    python benchmarks/aalto.py /work/shared/datasets/magnetic-aalto/invensense --seeds 100 --out docs/figures
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import warp as wp

from magslam_warp.engine import FilterConfig
from magslam_warp.engine.fixed_map import fixed_maps
from magslam_warp.io import load_recording
from magslam_warp.io._common import motion_from_poses
from magslam_warp.io.magmap import magnetic_map_from_samples
from magslam_warp.kernels.grid import grid_geometry
from magslam_warp.kernels.magnetic import launch_mag_fill, launch_mag_lookup
from magslam_warp.run.localization import localize, maps_config
from magslam_warp.recording import Recording
from magslam_warp.sim.sensors import odometry
from magslam_warp.sim.simulator import SimConfig
from magslam_warp.evaluation.metrics import relocalization_iteration
from magslam_warp.warp_setup import init_warp

CELL_SIZES = (0.05, 0.1, 0.2, 0.3, 0.5)


def predict(mag_map, fill_radius: float, xy: np.ndarray) -> np.ndarray:
    """The filled map's bilinear value at points (N, 2), NaN where unknown (engine kernels, CPU)."""
    h, w = mag_map.mean.shape
    have = np.isfinite(mag_map.mean)
    s = wp.array(np.where(have, mag_map.mean, 0)[None].astype(np.float32), dtype=wp.float32, device="cpu")
    c = wp.array(have[None].astype(np.int32), dtype=wp.int32, device="cpu")
    f = wp.array(np.full((1, h, w), np.nan, np.float32), dtype=wp.float32, device="cpu")
    launch_mag_fill(s, c, f, fill_radius_cells=fill_radius / mag_map.cell_size, device="cpu")
    pts = wp.array(np.asarray(xy, np.float32)[None], dtype=wp.vec2, device="cpu")
    out = wp.zeros((1, len(xy)), dtype=wp.float32, device="cpu")
    launch_mag_lookup(f, pts, out, geometry=grid_geometry(w, h, mag_map.origin_x, mag_map.origin_y, mag_map.cell_size),
                      device="cpu")
    return out.numpy()[0].astype(np.float64)


def map_quality(seqs: dict[str, Recording], fill_radius: float) -> dict:
    base = seqs["1"]
    rows = []
    for cell in CELL_SIZES:
        m = magnetic_map_from_samples(base.pose[:, :2], base.mag_planar, cell)
        for name in ("2", "3"):
            rec = seqs[name]
            pred = predict(m, fill_radius, rec.pose[:, :2])
            meas = rec.mag_planar.astype(np.float64)
            ok = np.isfinite(pred)
            rows.append({"cell_m": cell, "sequence": name, "covered": float(ok.mean()),
                         "rmse_uT": float(np.sqrt(np.mean((pred[ok] - meas[ok]) ** 2))),
                         "field_sd_uT": float(np.std(meas[ok])),
                         "mean_predictor_rmse_uT": float(np.sqrt(np.mean((meas[ok] - np.nanmean(base.mag_planar)) ** 2)))})
    return {"fill_radius_m": fill_radius, "rows": rows}


def noisy_copies(rec: Recording, seeds, every: int) -> tuple[Recording, list[np.ndarray], np.ndarray]:
    """One recording holding a noisy-odometry copy of ``rec`` (decimated) per seed, back to back."""
    idx = np.arange(0, rec.step_count, every)
    sub = rec.select(idx)
    true_pose = sub.pose.astype(np.float64)
    dt = np.concatenate([[0.0], np.diff(sub.time)])
    true = np.column_stack([dt, motion_from_poses(sub.time, true_pose)])
    cfg = SimConfig()
    blocks, schedules = [], []
    for k, seed in enumerate(seeds):
        rng = np.random.default_rng([20261215, int(seed)])
        ctl = odometry(true, rng, speed_noise=cfg.speed_noise, speed_bias=cfg.speed_bias, turn_noise=cfg.turn_noise,
                       turn_scale=cfg.turn_scale, turn_bias=cfg.turn_bias)
        blocks.append(ctl)
        schedules.append(np.arange(k * sub.step_count, (k + 1) * sub.step_count))
    n = len(seeds)
    stacked = Recording(time=np.concatenate([sub.time + k * (sub.time[-1] + 1.0) for k in range(n)]),
                        ranges=np.zeros((n * sub.step_count, 0), np.float32), beam_angles=np.zeros(0, np.float32),
                        range_min=0.0, range_max=1.0, no_return=1.0, control=np.concatenate(blocks),
                        mag=np.tile(sub.mag, (n, 1)), pose=np.tile(sub.pose, (n, 1)), pose_kind="ground_truth",
                        metadata=dict(rec.metadata))
    return stacked, schedules, true_pose


def dead_reckoning(control: np.ndarray, start: np.ndarray) -> np.ndarray:
    rec_like = Recording(time=np.cumsum(control[:, 0]), ranges=np.zeros((len(control), 0), np.float32),
                         beam_angles=np.zeros(0, np.float32), range_min=0, range_max=1, no_return=1,
                         control=control)
    return rec_like.dead_reckoning(start=start, restart_at_hijack=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--every", type=int, default=7,
                    help="keep every n-th sample: 7 (50 Hz -> 7.1 Hz, ~2.4 cm a step at the robot's 0.17 m/s, the "
                         "spacing of the simulated recordings, 0.3 m/s x 0.08 s, at which the filter defaults were set)")
    ap.add_argument("--particles", type=int, default=300)
    ap.add_argument("--hijack-particles", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--json", type=Path, default=Path("benchmarks/aalto.json"))
    ap.add_argument("--skip-localization", action="store_true")
    args = ap.parse_args()
    init_warp()
    seqs = {s: load_recording(args.folder / f"{s}-mag.csv") for s in ("1", "2", "3")}
    base_cfg = FilterConfig()
    result = {"map_quality": map_quality(seqs, base_cfg.mag_fill_radius)}
    for r in result["map_quality"]["rows"]:
        print("cell %.2f m seq %s: covered %.0f%%, RMSE %.2f uT (field sd %.2f, mean predictor %.2f)" % (
            r["cell_m"], r["sequence"], 100 * r["covered"], r["rmse_uT"], r["field_sd_uT"], r["mean_predictor_rmse_uT"]),
            flush=True)
    make_field_figure(seqs, base_cfg, args.out)
    if not args.skip_localization:
        result["localization"] = localization(seqs, base_cfg, args, result["map_quality"])
        make_localization_figure(result["localization"], args.out)
    args.json.write_text(json.dumps(_summary_only(result), indent=1) + "\n")


def _summary_only(result: dict) -> dict:
    """The result without the per-entry curves (they are in the figure)."""
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items()
                    if k not in ("median_error_m", "p90_error_m", "time_s", "relocalize_iterations")}
        return v
    out = strip(result)
    for name, e in result.get("localization", {}).get("sequences", {}).items():
        its = e.get("global", {}).get("relocalize_iterations")
        if its:
            out["localization"]["sequences"][name]["global"]["relocalize_iterations_median"] = float(np.median(its))
    return out


def localization(seqs, base_cfg: FilterConfig, args, quality: dict) -> dict:
    """Tracking and global localization on sequences 2 and 3 (see the module doc).

    The magnetic likelihood's sigma is the map's prediction RMSE at the map's cell size measured
    on the *other* sequence (map quality, part 1): how far the real field departs from the map,
    never fitted to the sequence it localizes.
    """
    m = magnetic_map_from_samples(seqs["1"].pose[:, :2], seqs["1"].mag_planar, base_cfg.mag_cell_size)
    rmse = {r["sequence"]: r["rmse_uT"] for r in quality["rows"] if abs(r["cell_m"] - m.cell_size) < 1e-9}
    out = {"particles": args.particles, "hijack_particles": args.hijack_particles, "seeds": args.seeds,
           "every": args.every, "sequences": {}}
    seeds = list(range(args.seeds))
    for name in ("2", "3"):
        stacked, schedules, true_pose = noisy_copies(seqs[name], seeds, args.every)
        entry = {}
        for kind in ("tracking", "global"):
            sigma = rmse["3" if name == "2" else "2"]
            entry["mag_sigma_uT"] = sigma
            cfg = maps_config(base_cfg, resolution=None, mag_cell=m.cell_size).replace(
                particle_count=args.particles, mag_sigma=sigma,
                hijack_particle_count=args.particles if kind == "tracking" else args.hijack_particles)
            maps = fixed_maps(cfg, mag_mean=m.mean, mag_origin=(m.origin_x, m.origin_y), mag_cell_size=m.cell_size,
                              start=tuple(true_pose[0]) if kind == "tracking" else None)
            t0 = time.perf_counter()
            loc = localize(stacked, maps, cfg, seeds=seeds, mode="mag", schedules=schedules, device="cpu")
            wall = time.perf_counter() - t0
            err = loc.position_error_m
            e = {"wall_s": wall, "median_error_m": np.median(err, axis=0).tolist(),
                 "p90_error_m": np.percentile(err, 90, axis=0).tolist(),
                 "final_median_m": float(np.median(err[:, -1])), "overall_median_m": float(np.median(err))}
            if kind == "global":
                its = [relocalization_iteration(np.arange(err.shape[1]), err[k], np.zeros(err.shape[1]),
                                                position_threshold_m=0.5, yaw_threshold_deg=1.0, hold_steps=50,
                                                budget=err.shape[1]) for k in range(len(seeds))]
                e["relocalized"] = int(sum(i is not None for i in its))
                e["relocalize_iterations"] = [i for i in its if i is not None]
            entry[kind] = e
            print(f"seq {name} {kind}: median error {e['overall_median_m']:.2f} m, final {e['final_median_m']:.2f} m"
                  + (f", relocalized {e['relocalized']}/{len(seeds)}" if kind == "global" else "")
                  + f" ({wall:.0f} s)", flush=True)
        dr = []
        for k in range(len(seeds)):
            ctl = stacked.control[schedules[k]].astype(np.float64)
            p = dead_reckoning(ctl, true_pose[0])
            dr.append(np.hypot(p[:, 0] - true_pose[:, 0], p[:, 1] - true_pose[:, 1]))
        dr = np.array(dr)
        entry["dead_reckoning"] = {"median_error_m": np.median(dr, axis=0).tolist(),
                                   "p90_error_m": np.percentile(dr, 90, axis=0).tolist(),
                                   "final_median_m": float(np.median(dr[:, -1])),
                                   "overall_median_m": float(np.median(dr))}
        print(f"seq {name} dead reckoning: median error {entry['dead_reckoning']['overall_median_m']:.2f} m, "
              f"final {entry['dead_reckoning']['final_median_m']:.2f} m", flush=True)
        entry["time_s"] = (seqs[name].time[::args.every][:len(true_pose)]).tolist()
        out["sequences"][name] = entry
    return out


def make_field_figure(seqs, cfg: FilterConfig, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = magnetic_map_from_samples(seqs["1"].pose[:, :2], seqs["1"].mag_planar, cfg.mag_cell_size)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=False)
    for ax, name in zip(axes, ("2", "3")):
        rec = seqs[name]
        pred = predict(m, cfg.mag_fill_radius, rec.pose[:, :2])
        ax.plot(rec.time, rec.mag_planar, lw=0.8, label="measured")
        ax.plot(rec.time, pred, lw=0.8, label=f"predicted by the map of sequence 1 ({cfg.mag_cell_size:g} m cells)")
        ax.set_ylabel("sqrt(Bx² + By²) [uT]")
        ax.set_title(f"sequence {name}", fontsize=9)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    folder.mkdir(parents=True, exist_ok=True)
    fig.savefig(folder / "aalto_field_predicted.png", dpi=120)
    plt.close(fig)


def make_localization_figure(loc: dict, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, (name, e) in zip(axes, loc["sequences"].items()):
        t = np.asarray(e["time_s"])
        for key, label in (("dead_reckoning", "dead reckoning"), ("tracking", "mag map, known start"),
                           ("global", "mag map, uniform start")):
            med = np.asarray(e[key]["median_error_m"])
            p90 = np.asarray(e[key]["p90_error_m"])
            line, = ax.plot(t[:med.size], med, lw=1.2, label=f"{label} (median)")
            ax.plot(t[:p90.size], p90, lw=0.7, ls="--", color=line.get_color())
        ax.set_title(f"sequence {name}, {loc['seeds']} seeds (dashed: 90th percentile)", fontsize=9)
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel("position error [m]")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "aalto_localization_error.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
