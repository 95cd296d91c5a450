"""Scan-matcher benchmark: time per call of kernels/scanmatch.py on a real building's scans.

The scans and the reference poses of a CARMEN log (default: the shared MIT CSAIL log, 361 beams)
give a realistic map and realistic scans. The map is drawn from the scans at their reference poses
into a ``--size`` x ``--size`` grid of ``--cell`` cells as the engine's log-odds map is, in
aggregate: +0.85 per scan that ends in a cell, -0.4 per scan that passes through it (up to
``--free-range`` m), clamped to [-4, 4] at the end (the engine clamps after every scan, so its
maps differ where a cell was both hit and passed often). ``--local N`` draws each timed scan's map
from the 2N + 1 scans around it only (a long log's published poses do not all agree, so a map of
the whole log has doubled walls in places; a filter's map is built from its own poses); 0 draws
one map from the whole log. For ``--scans`` scans spread over the log, ``--particles`` particles
are drawn around the scan's reference pose (``--sigma-xy`` [m], ``--sigma-yaw`` [rad], seeded) in
each of ``--runs`` runs, and one ``launch_scan_match`` (the hill climb of GMapping's optimize) and
one ``launch_scan_likelihood`` (terms at the given poses) are timed per scan: the process's CPU
time on the CPU (Warp runs CPU kernels on one thread), CUDA events on a GPU, after a warm-up
launch that compiles the kernels. The table gives the median and the mean time per call, and, as
a check that the climb does its job, the median distance of the particles to the reference pose
before and after the climb. ``--maps particle`` (the default) gives every particle its own copy
of the map, as a Rao-Blackwellized filter has, so the particles' reads do not share a cache;
``--maps shared`` is the paper's one map per run. ``--facing 0`` turns the facing test off.

Run as ``python benchmarks/bench_scanmatch.py [LOG] [options]``; ``--append BENCHMARKS.md`` adds
the table there.
"""

from __future__ import annotations

import argparse
import gzip
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

from magslam_warp.io.carmen import carmen_guess_angles  # noqa: E402
from magslam_warp.kernels.grid import grid_geometry  # noqa: E402
from magslam_warp.kernels.scanmatch import launch_scan_likelihood, launch_scan_match, scan_match_params  # noqa: E402

DEFAULT_LOG = Path(__file__).resolve().parents[1] / ".." / "shared" / "datasets" / "carmen" / "csail_raw.log.gz"


def read_flaser(path: Path) -> np.ndarray:
    """Ranges [m] of every FLASER line of a (gzipped) CARMEN log, shape (scans, beams), float32."""
    opener = gzip.open if path.suffix == ".gz" else open
    rows = []
    with opener(path, "rt", encoding="latin-1") as f:
        for line in f:
            if line.startswith("FLASER "):
                tok = line.split()
                n = int(tok[1])
                rows.append(np.array(tok[2:2 + n], np.float32))
    return np.stack(rows)


def read_reference(path: Path) -> np.ndarray:
    """Reference laser poses (x, y, theta) of a ``NAME_ref.txt`` (``index time x y theta`` lines)."""
    return np.loadtxt(path, usecols=(2, 3, 4), ndmin=2)


def carved_map(ranges, angles, poses, range_max, size: int, cell: float, center, free_range: float):
    """Log-odds (size * size,) float32 of the scans at ``poses`` (see the module docstring); and the origin.

    Each beam is sampled every half cell up to one cell short of its end (or ``free_range``);
    a scan counts once per cell it passes and once per cell it ends in.
    """
    origin = (center[0] - size * cell / 2, center[1] - size * cell / 2)
    hits = np.zeros(size * size)
    passes = np.zeros(size * size)
    samples = (np.arange(int(np.ceil(free_range / (cell / 2)))) + 0.5) * (cell / 2)

    def cells(x, y):
        ix = np.floor((x - origin[0]) / cell).astype(np.int64)
        iy = np.floor((y - origin[1]) / cell).astype(np.int64)
        inside = (ix >= 0) & (ix < size) & (iy >= 0) & (iy < size)
        return np.unique(iy[inside] * size + ix[inside])

    for z, (x, y, t) in zip(ranges, poses):
        seen = np.isfinite(z) & (z > 0)
        ret = seen & (z < range_max)
        a = t + angles
        reach = np.minimum(np.where(ret, z - cell, free_range), free_range)
        keep = seen[:, None] & (samples[None, :] < reach[:, None])
        passes[cells((x + samples[None, :] * np.cos(a)[:, None])[keep],
                     (y + samples[None, :] * np.sin(a)[:, None])[keep])] += 1
        hits[cells(x + z[ret] * np.cos(a[ret]), y + z[ret] * np.sin(a[ret]))] += 1
    return np.clip(0.85 * hits - 0.4 * passes, -4.0, 4.0).astype(np.float32), origin


def main(argv=None) -> dict:
    """Run the benchmark; returns the per-call times [s] and the distances [m] before and after."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", nargs="?", type=Path, default=DEFAULT_LOG)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--scans", type=int, default=40)
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--cell", type=float, default=0.05)
    ap.add_argument("--range-max", type=float, default=50.0, help="the sensor's no-return range [m]")
    ap.add_argument("--sigma-xy", type=float, default=0.1)
    ap.add_argument("--sigma-yaw", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--maps", choices=("shared", "particle"), default="particle",
                    help="one map per run, or a copy of it per particle (map_index r * P + p)")
    ap.add_argument("--free-range", type=float, default=15.0, help="free space marked along a beam up to [m]")
    ap.add_argument("--facing", type=int, choices=(0, 1), default=1, help="the matcher's facing test")
    ap.add_argument("--local", type=int, default=0,
                    help="build each timed scan's map from the scans within this many of it (0: the whole log)")
    ap.add_argument("--append", type=Path, default=None)
    args = ap.parse_args(argv)

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = args.device
    ref_path = Path(str(args.log).replace("_raw.log.gz", "_ref.txt").replace("_raw.log", "_ref.txt"))
    ranges = read_flaser(args.log)
    poses = read_reference(ref_path)
    angles = carmen_guess_angles(ranges.shape[1])

    def draw(near, center):
        return carved_map(ranges[near], angles.astype(np.float64), poses[near], args.range_max, args.size,
                          args.cell, center, args.free_range)
    params = scan_match_params(occupied_threshold=0.0, usable_range=args.range_max, range_min=0.0,
                               range_max=args.range_max, facing_test=bool(args.facing))
    R, P = args.runs, args.particles
    rng = np.random.default_rng(args.seed)
    steps = np.linspace(0, len(poses) - 1, args.scans).round().astype(int)

    map_count = R * P if args.maps == "particle" else R
    cells = args.size * args.size
    flat = wp.zeros(map_count * cells, dtype=wp.float32, device=device)
    occ = flat.reshape((map_count, cells))

    def upload(occupancy):
        one = wp.array(occupancy, dtype=wp.float32, device=device)
        for m in range(map_count):
            wp.copy(flat, one, dest_offset=m * cells, count=cells)

    if args.local <= 0:
        occupancy, origin = draw(slice(None), poses[:, :2].mean(axis=0))
        upload(occupancy)
        grid = grid_geometry(args.size, args.size, origin[0], origin[1], args.cell)
    map_rows = np.arange(R * P).reshape(R, P) if args.maps == "particle" else np.repeat(np.arange(R), P).reshape(R, P)
    d_ranges = wp.array(ranges, dtype=wp.float32, device=device)
    d_angles = wp.array(angles, dtype=wp.float32, device=device)
    ones = wp.array(np.ones(R, np.int32), dtype=wp.int32, device=device)
    n_active = wp.array(np.full(R, P, np.int32), dtype=wp.int32, device=device)
    map_index = wp.array(map_rows.astype(np.int32), dtype=wp.int32, device=device)
    entry = wp.zeros(1, dtype=wp.int32, device=device)
    out = wp.zeros((R, P), dtype=wp.vec3, device=device)
    score = wp.zeros((R, P), dtype=wp.float32, device=device)
    like = wp.zeros_like(score)
    matched = wp.zeros((R, P), dtype=wp.int32, device=device)
    on_gpu = wp.get_device(device).is_cuda

    def timed(fn) -> float:
        if on_gpu:
            start, end = wp.Event(enable_timing=True), wp.Event(enable_timing=True)
            wp.record_event(start)
            fn()
            wp.record_event(end)
            wp.synchronize_device(device)
            return wp.get_event_elapsed_time(start, end) / 1000.0
        t0 = time.process_time()
        fn()
        wp.synchronize_device(device)
        return time.process_time() - t0

    t_match, t_like, before, after = [], [], [], []
    for i, k in enumerate([steps[0]] + list(steps)):
        if args.local > 0:
            near = slice(max(0, k - args.local), k + args.local + 1)
            local, origin = draw(near, poses[k, :2])
            upload(local)
            grid = grid_geometry(args.size, args.size, origin[0], origin[1], args.cell)
        start = poses[k] + np.concatenate([rng.normal(0, args.sigma_xy, (R, P, 2)),
                                           rng.normal(0, args.sigma_yaw, (R, P, 1))], -1)
        d_poses = wp.array(start.astype(np.float32), dtype=wp.vec3, device=device)
        schedule = wp.array(np.full((R, 1), k, np.int32), dtype=wp.int32, device=device)
        common = (d_poses, n_active, ones, map_index, occ, d_ranges, d_angles, schedule, entry)
        tm = timed(lambda: launch_scan_match(*common, out, score, like, matched, grid=grid, params=params,
                                             device=device))
        tl = timed(lambda: launch_scan_likelihood(*common, score, like, matched, grid=grid, params=params,
                                                  device=device))
        if i == 0:
            continue  # the warm-up (compiles the kernels)
        t_match.append(tm)
        t_like.append(tl)
        before.append(np.hypot(*(start[..., :2] - poses[k, :2]).reshape(-1, 2).T))
        after.append(np.hypot(*(out.numpy()[..., :2].astype(np.float64) - poses[k, :2]).reshape(-1, 2).T))

    b, a = np.concatenate(before), np.concatenate(after)
    rows = [[f"scan_match (hill climb), {args.maps} maps", f"{R} x {P}", ranges.shape[1], *per_call(t_match, R * P)],
            [f"scan_likelihood, {args.maps} maps", f"{R} x {P}", ranges.shape[1], *per_call(t_like, R * P)]]
    table = format_table(["kernel", "runs x particles", "beams", "median ms/call", "mean ms/call",
                          "ms per particle"], rows)
    where = f"the {2 * args.local + 1} scans around each" if args.local > 0 else "all scans"
    notes = (f"`python benchmarks/bench_scanmatch.py {args.log.name} --device {device} --runs {R} "
             f"--particles {P} --scans {args.scans} --size {args.size} --cell {args.cell} --maps {args.maps} "
             f"--local {args.local} --facing {args.facing}`: {args.scans} scans of {args.log.name}, log-odds map "
             f"{args.size} x {args.size} cells of {args.cell} m from {where} at the reference poses, particles "
             f"N(0, {args.sigma_xy} m) / N(0, {args.sigma_yaw} rad) around the reference pose. Distance to the "
             f"reference pose: median {np.median(b):.3f} m before the climb, {np.median(a):.3f} m after "
             f"(90th percentile {np.percentile(b, 90):.3f} -> {np.percentile(a, 90):.3f} m).")
    print(table)
    print(notes)
    if args.append:
        append_markdown(args.append, "Scan matcher (kernels/scanmatch.py)", device, table, notes)
    return {"match_s": t_match, "likelihood_s": t_like, "before_m": b, "after_m": a}


def per_call(seconds: list[float], threads: int) -> list[str]:
    """Median and mean ms per call, and the median ms per particle."""
    med = statistics.median(seconds)
    return [f"{1e3 * med:.2f}", f"{1e3 * statistics.fmean(seconds):.2f}", f"{1e3 * med / threads:.3f}"]


if __name__ == "__main__":
    main()
    sys.exit(0)
