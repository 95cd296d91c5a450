"""Why a hijacked fork settles on a look-alike place: the filter's own likelihoods there and at the true place.

For each reappearance step S (an injected hijack with a gap of G steps, as the sweep makes it) and
seed, runs the un-hijacked parent and the fork of both weightings (``laser``, ``laser+mag``) on the
recording cut shortly after the relocalization window, and keeps, at every relocalization entry of
each fork, the particles as they were scored (before resampling) and the engine's per-particle
log-weights of each term. The fork's maps are frozen while it relocalizes (the parent's at the
hijack), so afterwards every number below is computed with the engine's own kernels on those maps:

* **reference path**: the reference poses moved into the parent's SLAM frame (the rigid fit of the
  pre-hijack segment, as the sweep's verdict uses them); **parent path**: the un-hijacked parent's
  estimate at each window step (same seed and mode, same frame); **look-alike path**: the reference
  path moved by the rigid offset between it and the fork's pose at the end of the fork's
  relocalization (only for forks that end more than ``--near`` m from both);
* laser log-likelihood along each path (the count model as the filter scores it while
  relocalizing: tolerance ``reloc_laser_tolerance``, temperature ``laser_temperature x
  reloc_temperature_scale``; and the matched beams), magnetic log-likelihood (bilinear lookup,
  ``mag_sigma``, ``mag_unknown_score``, ``reloc_mag_temperature_scale``), summed over the window
  and over its first 1, 3, 10, 30 entries;
* the field: RMS of (reading - the run's map) along each path, of (reading - the map built from
  the reference poses of steps [0, h)), of (map at reference - map at look-alike) [uT], against
  ``mag_sigma``; and the median error of the parent poses that wrote the run's map cells along
  each path (drift when the map was written);
* the cloud: per entry, the weight mass and the particle count within ``--near`` m of each path,
  the spread across particles (standard deviation and p95 - p5) of each term's log-weight (for a
  laser fork the magnetic term it would have had), the mean advantage [nats] of each term for the
  particles near the reference over the cloud's weighted mean, and the last entry at which any
  particle was near the reference.

"relocalized" here is the fork's pose at the end of its relocalization within ``--near`` of the
reference (not the sweep's hold test); "on the parent": within ``--near`` of the parent only.

Usage::

    python benchmarks/lookalike.py office-loop-2laps.mcap --steps 2692,4108 --seeds 0,1,2 [--set FIELD=VALUE]

The numbers are printed per fork, then pooled per weighting; ``--json FILE`` writes them.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import warp as wp

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine import FilterConfig, RunSpec
from magslam_warp.engine.engine import Engine
from magslam_warp.evaluation.frames import reference_in_slam_frame
from magslam_warp.io import load_recording
from magslam_warp.kernels.laser import launch_laser_score
from magslam_warp.kernels.magnetic import launch_mag_fill, launch_mag_likelihood, launch_mag_lookup
from magslam_warp.modes import PAPER_MODES
from magslam_warp.recording import wrap_angle
from magslam_warp.sweep.plan import injected_fork
from magslam_warp.warp_setup import init_warp

EARLY = (1, 3, 10, 30)
"""Entries after the reset over which the early sums are also reported."""


class ProbeEngine(Engine):
    """An Engine that keeps, for watched runs, what the weighting saw at chosen entries (CPU, no graphs).

    Args:
        watch: run index -> (first entry, stop entry) to record.
    """

    def __init__(self, recording, config: FilterConfig, runs, *, watch: dict[int, tuple[int, int]], **kwargs):
        # no captured step: _main_rest must run at every entry to see the weights
        super().__init__(recording, config.replace(graph=False), runs, **kwargs)
        self.watch = watch
        self.records: dict[int, list[dict]] = {r: [] for r in watch}
        self.maps: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _main_rest(self, timings, slots: int | None = None) -> None:
        e = self.entry_index
        s = self.state
        live = [r for r, (a, b) in self.watch.items() if a <= e < b]
        # copies: on the CPU numpy() is a view, and _main_rest resamples the particles in place
        pre = s.particles.numpy().copy() if live else None
        n = s.n_active.numpy().copy() if live else None
        super()._main_rest(timings, slots)
        if not live:
            return
        laser, mag = s.logw_laser.numpy(), s.logw_mag.numpy()
        reloc, ess = s.relocalizing.numpy(), s.ess.numpy()
        for r in live:
            if r not in self.maps:   # maps are frozen while relocalizing: the parent's at the hijack
                # the run's map row (the map arrays hold a map a row); the shared design's one map a run
                row = r * self.maps_per_run
                self.maps[r] = (s.cast.numpy()[row].copy(), s.mag_fill.numpy()[row].copy())
            k = int(n[r])
            self.records[r].append({"entry": e, "poses": pre[r, :k].astype(np.float64), "laser": laser[r, :k].copy(),
                                    "mag": mag[r, :k].copy(), "reloc": bool(reloc[r]), "ess": float(ess[r])})


def score_poses(engine: Engine, maps: tuple[np.ndarray, np.ndarray], steps: np.ndarray,
                poses: np.ndarray) -> dict[str, np.ndarray]:
    """The filter's scores of ``poses`` (W, P, 3) at recording ``steps`` (W,) on one frozen map pair.

    Returns laser log-weights while relocalizing (``laser``) and their matched beams (``matches``),
    the matched beams at the mapping tolerance (``matches_map``), the magnetic log-likelihood
    (``mag``) and the map value (``map``, NaN unknown), each (W, P).
    """
    c, d = engine.config, engine.device
    cast, fill = maps
    w, p = poses.shape[:2]
    parts = wp.array(poses.astype(np.float32), dtype=wp.vec3, device=d)
    ones = wp.array(np.full(w, 1, np.int32), device=d)
    zeros = wp.zeros(w, dtype=wp.int32, device=d)
    n_active = wp.array(np.full(w, p, np.int32), device=d)
    schedule = wp.array(np.asarray(steps, np.int32).reshape(w, 1), device=d)
    entry = wp.zeros(1, dtype=wp.int32, device=d)
    index = wp.zeros((w, p), dtype=wp.int32, device=d)
    grid = wp.array(cast[None], dtype=wp.uint8, device=d)      # one map row: map_index 0, maps_per_run 0
    mag_fill = wp.array(fill[None], dtype=wp.float32, device=d)
    out = {}
    for key, reloc in (("laser", ones), ("laser_map", zeros)):
        logw = wp.zeros((w, p), dtype=wp.float32, device=d)
        launch_laser_score(parts, n_active, ones, grid, index, engine.data.ranges, engine.data.beam_angles, schedule,
                           entry, reloc, logw, reloc_temperature_scale=c.reloc_temperature_scale,
                           reloc_tolerance=c.reloc_laser_tolerance, geometry=engine.geometry,
                           beam_stride=c.beam_stride, max_range=engine.max_range,
                           range_max=engine.recording.range_max, model=engine.laser_model, tolerance=c.laser_tolerance,
                           temperature=c.laser_temperature, sigma_hit=c.beam_sigma, lambda_short=c.beam_lambda_short,
                           z_hit=c.beam_z_hit, z_short=c.beam_z_short, z_max=c.beam_z_max, z_rand=c.beam_z_rand,
                           maps_per_run=0, device=d)
        out[key] = logw.numpy().astype(np.float64)
    out["matches"] = out["laser"] * c.laser_temperature * c.reloc_temperature_scale
    out["matches_map"] = out.pop("laser_map") * c.laser_temperature
    logw = wp.zeros((w, p), dtype=wp.float32, device=d)
    launch_mag_likelihood(parts, n_active, ones, schedule, entry, engine.data.mag_planar, mag_fill, logw,
                          geometry=engine.mag_geometry, sigma=c.mag_sigma, unknown_score=c.mag_unknown_score,
                          map_index=index, maps_per_run=0, relocalizing=ones,
                          reloc_temperature_scale=c.reloc_mag_temperature_scale, device=d)
    out["mag"] = logw.numpy().astype(np.float64)
    out["map"] = lookup(engine, fill, poses[..., :2].reshape(-1, 2)).reshape(w, p)
    return out


def lookup(engine: Engine, fill: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear magnetic map values at positions ``xy`` (N, 2) [m] (NaN unknown)."""
    d = engine.device
    pts = wp.array(xy.astype(np.float32)[None], dtype=wp.vec2, device=d)
    out = wp.zeros((1, xy.shape[0]), dtype=wp.float32, device=d)
    launch_mag_lookup(wp.array(fill[None], dtype=wp.float32, device=d), pts, out, geometry=engine.mag_geometry,
                      device=d)
    return out.numpy()[0].astype(np.float64)


def reference_mag_map(engine: Engine, ref_slam: np.ndarray, stop: int) -> np.ndarray:
    """The magnetic map the engine would hold had it written steps [0, stop) at the reference poses."""
    g, c, d = engine.mag_grid, engine.config, engine.device
    b = engine.recording.mag_planar[:stop].astype(np.float64)
    xy = ref_slam[:stop, :2]
    ok = np.isfinite(b) & np.all(np.isfinite(xy), axis=1)
    ix = np.floor((xy[ok, 0] - g.origin_x) / g.cell_size).astype(np.int64)
    iy = np.floor((xy[ok, 1] - g.origin_y) / g.cell_size).astype(np.int64)
    ins = (ix >= 0) & (iy >= 0) & (ix < g.width) & (iy < g.height)
    total = np.zeros((1, g.height, g.width), np.float32)
    count = np.zeros((1, g.height, g.width), np.int32)
    np.add.at(total[0], (iy[ins], ix[ins]), b[ok][ins])
    np.add.at(count[0], (iy[ins], ix[ins]), 1)
    fill = wp.zeros((1, g.height, g.width), dtype=wp.float32, device=d)
    launch_mag_fill(wp.array(total, dtype=wp.float32, device=d), wp.array(count, dtype=wp.int32, device=d), fill,
                    fill_radius_cells=c.mag_fill_radius / g.cell_size, device=d)
    return fill.numpy()[0]


def compose(offset: tuple[float, float, float], poses: np.ndarray) -> np.ndarray:
    """Apply the rigid motion ``offset`` (tx, ty, theta) to poses (N, 3)."""
    tx, ty, th = offset
    c, s = math.cos(th), math.sin(th)
    out = np.empty_like(poses)
    out[:, 0] = c * poses[:, 0] - s * poses[:, 1] + tx
    out[:, 1] = s * poses[:, 0] + c * poses[:, 1] + ty
    out[:, 2] = wrap_angle(poses[:, 2] + th)
    return out


def rigid_between(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """The rigid motion that takes pose ``a`` (3,) onto pose ``b`` (3,)."""
    th = float(wrap_angle(b[2] - a[2]))
    c, s = math.cos(th), math.sin(th)
    return float(b[0] - (c * a[0] - s * a[1])), float(b[1] - (s * a[0] + c * a[1])), th


def rms(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def near_mass(poses: np.ndarray, weights: np.ndarray, centre: np.ndarray, radius: float) -> tuple[float, int]:
    """(normalised weight mass, particle count) within ``radius`` [m] of ``centre`` (x, y)."""
    inside = np.hypot(poses[:, 0] - centre[0], poses[:, 1] - centre[1]) <= radius
    return float(weights[inside].sum()), int(inside.sum())


def normalised(logw: np.ndarray) -> np.ndarray:
    w = np.exp(logw - logw.max())
    return w / w.sum()


def spread(v: np.ndarray) -> tuple[float, float]:
    """(standard deviation, p95 - p5) of a log-weight across particles."""
    return float(np.std(v)), float(np.percentile(v, 95) - np.percentile(v, 5))


def analyse(engine: ProbeEngine, parent, fork, run: int, near: float, ref_slam: np.ndarray, h: int) -> dict:
    """The per-fork numbers of the module doc."""
    rec = [r for r in engine.records[run] if r["reloc"]]
    maps = engine.maps[run]
    entries = np.array([r["entry"] for r in rec])
    steps = fork.steps[entries]
    last = entries[-1]
    end = fork.trajectory[last]
    paths = {"ref": ref_slam[steps], "parent": parent.trajectory[steps]}

    def off(path):
        return float(np.hypot(*(end[:2] - path[-1, :2])))

    out = {"mode": fork.spec.mode, "seed": int(fork.spec.seed), "reloc_entries": int(entries.size),
           "end_from_ref_m": off(paths["ref"]), "end_from_parent_m": off(paths["parent"]),
           "parent_from_ref_m": float(np.hypot(*(paths["parent"][-1, :2] - paths["ref"][-1, :2]))),
           "end_spread_m": float(fork.spread[last])}
    out["relocalized"] = out["end_from_ref_m"] <= near
    if out["end_from_ref_m"] > near and out["end_from_parent_m"] > near:
        offset = rigid_between(paths["ref"][-1], end)
        paths["look"] = compose(offset, paths["ref"])
        out["look_offset"] = [round(offset[0], 2), round(offset[1], 2), round(math.degrees(offset[2]), 1)]
    refmap = reference_mag_map(engine, ref_slam, h)
    reading = engine.recording.mag_planar[steps].astype(np.float64)
    out["field_sd_window_uT"] = float(np.nanstd(reading))
    scores = {k: score_poses(engine, maps, steps, v[:, None, :]) for k, v in paths.items()}
    for k, sc in scores.items():
        run_map = sc["map"][:, 0]
        out[f"resid_{k}_uT"] = rms(reading - run_map)
        out[f"refmap_resid_{k}_uT"] = rms(reading - lookup(engine, refmap, paths[k][:, :2]))
        out[f"laser_sum_{k}"] = float(sc["laser"].sum())
        out[f"matches_mean_{k}"] = float(sc["matches"].mean())
        out[f"matches_map_mean_{k}"] = float(sc["matches_map"].mean())
        out[f"mag_sum_{k}"] = float(sc["mag"].sum())
        out[f"unknown_{k}"] = float(np.mean(~np.isfinite(run_map)))
        for n in EARLY:
            out[f"laser_sum{n}_{k}"] = float(sc["laser"][:n].sum())
            out[f"mag_sum{n}_{k}"] = float(sc["mag"][:n].sum())
    if "look" in paths:
        out["field_ref_minus_look_uT"] = rms(scores["ref"]["map"][:, 0] - scores["look"]["map"][:, 0])
        out["refmap_ref_minus_look_uT"] = rms(lookup(engine, refmap, paths["ref"][:, :2])
                                              - lookup(engine, refmap, paths["look"][:, :2]))
    # the error of the parent poses that wrote the run's map cells along each path
    est = parent.trajectory[:h, :2]
    err = np.hypot(*(est - ref_slam[:h, :2]).T)
    for k, v in paths.items():
        dd = np.hypot(est[None, :, 0] - v[:, None, 0], est[None, :, 1] - v[:, None, 1])
        writers = np.any(dd <= engine.mag_grid.cell_size, axis=0)
        out[f"writer_error_{k}_m"] = float(np.median(err[writers])) if writers.any() else float("nan")
    # the cloud, per entry
    cloud = []
    mag_offline = None
    if fork.spec.mode == "laser":   # what the magnetic term would have said about the laser fork's particles
        mag_offline = [score_poses(engine, maps, steps[i:i + 1], r["poses"][None])["mag"][0] for i, r in enumerate(rec)]
    for i, r in enumerate(rec):
        logw = r["laser"] + r["mag"]
        w = normalised(logw)
        mag = r["mag"] if mag_offline is None else mag_offline[i]
        row = {"k": int(r["entry"] - entries[0]), "n": int(logw.size), "ess": r["ess"],
               "laser_sd": spread(r["laser"])[0], "laser_p": spread(r["laser"])[1],
               "mag_sd": spread(mag)[0], "mag_p": spread(mag)[1]}
        for k, v in paths.items():
            row[f"mass_{k}"], row[f"count_{k}"] = near_mass(r["poses"], w, v[i], near)
        # advantage of the particles near the reference over the cloud, per term [nats]: which term
        # pushes the true place's cluster down
        inside = np.hypot(r["poses"][:, 0] - paths["ref"][i, 0], r["poses"][:, 1] - paths["ref"][i, 1]) <= near
        for term, v in (("laser", r["laser"]), ("mag", mag)):
            row[f"adv_{term}"] = float(v[inside].mean() - np.sum(w * v)) if inside.any() else float("nan")
        cloud.append(row)
    out["cloud"] = cloud
    alive = [row["k"] for row in cloud if row["count_ref"] > 0]
    out["last_near_ref"] = int(max(alive)) if alive else -1
    for term in ("laser", "mag"):
        adv = np.array([row[f"adv_{term}"] for row in cloud[:10]])
        out[f"adv10_{term}"] = float(np.nansum(adv))
    out["parent_from_ref_at_hijack_m"] = float(np.hypot(*(parent.trajectory[h - 1, :2] - ref_slam[h - 1, :2])))
    return out


def run_point(rec, config: FilterConfig, step: int, gap: int, seeds: list[int], near: float,
              modes=PAPER_MODES) -> list[dict]:
    """Parents and forks of every seed and weighting at one reappearance step, analysed."""
    h = step - gap
    stop = min(rec.step_count, step + config.reloc_iterations + 2)
    piece = rec.slice(0, stop)
    schedule, flags = injected_fork(np.arange(stop), h, gap)
    specs, watch = [], {}
    for seed in seeds:
        for mode in modes:
            specs.append(RunSpec(seed=seed, mode=mode))
            specs.append(RunSpec(seed=seed, mode=mode, schedule=schedule, hijack=flags, fork_of=len(specs) - 1,
                                 fork_at=h))
            watch[len(specs) - 1] = (h, h + config.reloc_iterations)
    engine = ProbeEngine(piece, config, specs, device="cpu", watch=watch)
    res = engine.run()
    out = []
    for run in watch:
        parent, fork = res[run - 1], res[run]
        ref_slam = reference_in_slam_frame(piece, parent)
        row = analyse(engine, parent, fork, run, near, ref_slam, h)
        row["step"] = step
        out.append(row)
    return out


def fmt(v, spec=".2f") -> str:
    return "nan" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def print_row(name: str, row: dict, quiet: bool = False) -> None:
    r = row
    verdict = ("relocalized" if r["relocalized"] else
               ("on the parent" if "look_offset" not in r else f"settled on a look-alike (offset {r['look_offset']})"))
    print(f"{name} step {r['step']} seed {r['seed']} {r['mode']:9s}: {verdict}; end {r['end_from_ref_m']:.2f} m from the"
          f" reference, {r['end_from_parent_m']:.2f} m from the parent (parent {r['parent_from_ref_m']:.2f} m from the"
          f" reference), spread {r['end_spread_m']:.2f} m, {r['reloc_entries']} entries, last particle near the"
          f" reference at k={r['last_near_ref']}")
    if quiet:
        return
    keys = [k for k in ("ref", "parent", "look") if f"laser_sum_{k}" in r]
    for k in keys:
        print(f"    {k:6s}: reading - run map {fmt(r[f'resid_{k}_uT'])} uT (unknown {r[f'unknown_{k}']:.0%}),"
              f" - reference-pose map {fmt(r[f'refmap_resid_{k}_uT'])} uT; writer pose error"
              f" {fmt(r[f'writer_error_{k}_m'])} m; matched beams {r[f'matches_mean_{k}']:.1f}"
              f" ({r[f'matches_map_mean_{k}']:.1f} at the mapping tolerance); window laser {r[f'laser_sum_{k}']:+.1f},"
              f" mag {r[f'mag_sum_{k}']:+.1f} nats")
    print(f"    window field sd {fmt(r['field_sd_window_uT'])} uT; parent {r['parent_from_ref_at_hijack_m']:.2f} m from the"
          f" reference at the hijack; first 10 entries, advantage of the particles near the reference over the"
          f" cloud: laser {r['adv10_laser']:+.1f}, mag {r['adv10_mag']:+.1f} nats")
    if "look_offset" in r:
        print(f"    map(ref) - map(look) {fmt(r['field_ref_minus_look_uT'])} uT RMS (reference-pose map "
              f"{fmt(r['refmap_ref_minus_look_uT'])})")
        for n in (*EARLY, None):
            suf = "" if n is None else str(n)
            lab = "window   " if n is None else f"first {n:3d}"
            dl = r[f"laser_sum{suf}_ref"] - r[f"laser_sum{suf}_look"]
            dm = r[f"mag_sum{suf}_ref"] - r[f"mag_sum{suf}_look"]
            print(f"    {lab}: log-lik ref - look: laser {dl:+8.1f} nats, mag {dm:+8.1f} nats (sum {dl + dm:+8.1f})")
    show = [c for c in r["cloud"] if c["k"] in (0, 1, 2, 3, 5, 10, 20, 40, 60)]
    for c in show:
        extra = "".join(f" {k} {c[f'mass_{k}']:.2f} ({c[f'count_{k}']})" for k in keys)
        print(f"      k={c['k']:3d} n={c['n']:4d} ess={c['ess']:7.1f}  sd laser {c['laser_sd']:.2f} mag {c['mag_sd']:.2f}"
              f"  p95-p5 laser {c['laser_p']:.2f} mag {c['mag_p']:.2f}  mass (count):{extra}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording")
    ap.add_argument("--steps", required=True, help="reappearance steps, comma-separated")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--gap", type=int, default=100)
    ap.add_argument("--modes", default=",".join(PAPER_MODES), help="comma-separated weightings")
    ap.add_argument("--quiet", action="store_true", help="one line per fork")
    ap.add_argument("--near", type=float, default=0.5, help="radius [m] of 'at the place' (the sweep's D)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="FilterConfig field override (repeatable)")
    ap.add_argument("--json", default=None, help="write every number to this file")
    args = ap.parse_args()
    init_warp()
    rec = load_recording(args.recording)
    config = FilterConfig(graph=False).replace(**parse_config_overrides(args.set))
    seeds = [int(s) for s in args.seeds.split(",")]
    modes = tuple(args.modes.split(","))
    rows = []
    for step in (int(s) for s in args.steps.split(",")):
        for row in run_point(rec, config, step, args.gap, seeds, args.near, modes):
            print_row(args.recording.rsplit("/", 1)[-1], row, args.quiet)
            rows.append(row)
    for mode in modes:
        mine = [r for r in rows if r["mode"] == mode]
        fails = [r for r in mine if not r["relocalized"]]
        line = f"{mode:9s}: relocalized {len(mine) - len(fails)}/{len(mine)}"
        if fails:
            looks = [r for r in fails if "look_offset" in r]
            dm = np.array([r["mag_sum_ref"] - r["mag_sum_look"] for r in looks])
            dl = np.array([r["laser_sum_ref"] - r["laser_sum_look"] for r in looks])
            line += f"; {len(fails) - len(looks)} on the parent, {len(looks)} on a look-alike"
            if looks:
                line += (f" (window sums ref - look: mag median {np.median(dm):+.1f} nats, laser median "
                         f"{np.median(dl):+.1f} nats)")
        print(line)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"recording": args.recording, "config": changes, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
