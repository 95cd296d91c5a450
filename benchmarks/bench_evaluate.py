"""Host-side evaluation cost of the sweep per record, without the engine (CPU time).

Runs :func:`magslam_warp.sweep.tasks.run_task` on every task of ``sweep DATASETS --seeds N``
with a stand-in engine (the ground truth in a SLAM frame plus seeded noise, a log-odds map of its
laser endpoints on the engine's grid), and times the CPU time (``time.process_time``) that
``run_task`` spends outside the engine call, per record. ``--fresh`` recomputes every reference
map as the executor did before it memoised them (laser_endpoints + endpoint_map + map_consistency
per run); the records of both paths are compared field by field.

Run as ``python benchmarks/bench_evaluate.py [DATASETS] --seeds 4 [--fresh]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from magslam_warp.evaluation import metrics as ev
from magslam_warp.sweep import tasks as ex
from magslam_warp.sweep.runner import default_loader
from magslam_warp.sweep.plan import SweepConfig, discover_recordings, plan_recording

DEFAULT_DATASETS = Path(__file__).resolve().parents[1] / "datasets"


class StandIn:
    """RunSpec / run_batch of the engine contract; accumulates its own CPU time."""

    def __init__(self):
        self.cpu_s = 0.0

    @staticmethod
    def RunSpec(**kw):
        return SimpleNamespace(**kw)

    def run_batch(self, recording, config, specs, **kw):
        t0 = time.process_time()
        try:
            return [self._one(recording, s) for s in specs]
        finally:
            self.cpu_s += time.process_time() - t0

    @staticmethod
    def _one(recording, spec):
        sched = np.asarray(spec.schedule, np.int64)
        pose = recording.pose[sched].astype(float)
        first = pose[0]
        to_slam = ev.Rigid2D(-first[2], 0.0, 0.0)
        traj = to_slam.apply_poses(pose - np.array([first[0], first[1], 0.0]))
        rng = np.random.default_rng([spec.seed, len(sched)])
        traj += rng.normal(0, [0.03, 0.03, 0.005], traj.shape)
        pts = ev.laser_endpoints(recording, sched, traj)
        lo = np.floor(pts.min(axis=0)) - 5.0
        hi = np.ceil(pts.max(axis=0)) + 5.0
        grid = SimpleNamespace(origin_x=float(lo[0]), origin_y=float(lo[1]), cell_size=0.1,
                               width=int((hi[0] - lo[0]) / 0.1), height=int((hi[1] - lo[1]) / 0.1))
        g = ev.Grid.of(grid)
        occ = np.zeros((g.height, g.width), np.float32)
        row, col, inside = g.cell_of(pts)
        occ[row[inside], col[inside]] = 3.0
        return SimpleNamespace(steps=sched, trajectory=traj, occupancy=occ, grid=grid, snapshots={},
                               mag_map=None, mag_grid=None)


def fresh_reference_map(recording, steps, poses, cell_size, radius_cells=ev.CONSISTENCY_RADIUS_CELLS):
    """The executor's computation before memoisation: every run from scratch."""
    occ, grid = ev.endpoint_map(ev.laser_endpoints(recording, steps, poses), float(cell_size))
    return ev.ReferenceMap(occ, ev.dilate(occ, radius_cells), grid, int(radius_cells))


def run(datasets: Path, seeds: int, fresh: bool) -> tuple[list[dict], float, int]:
    engine = StandIn()
    config = SweepConfig(seeds=tuple(range(seeds)), device="cpu")
    records, cpu = [], 0.0
    saved = ev.reference_map
    if fresh:
        ev.reference_map = fresh_reference_map
    try:
        for source in discover_recordings([datasets]):
            recording = default_loader(source)
            plan = plan_recording(source, recording, config)
            for task in ex.make_tasks(plan, config, set()):
                e0, t0 = engine.cpu_s, time.process_time()
                out = ex.run_task(task, recording, engine=engine)
                cpu += (time.process_time() - t0) - (engine.cpu_s - e0)
                records += out.records
    finally:
        ev.reference_map = saved
    return records, cpu, len(records)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("datasets", nargs="?", type=Path, default=DEFAULT_DATASETS)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--fresh", action="store_true", help="only the old path (no memoised reference maps)")
    ap.add_argument("--both", action="store_true", help="both paths, records compared")
    args = ap.parse_args(argv)
    paths = [True, False] if args.both else [args.fresh]
    results = {}
    for fresh in paths:
        recs, cpu, n = run(args.datasets, args.seeds, fresh)
        results[fresh] = recs
        print(f"{'fresh' if fresh else 'memoised'}: {n} records, evaluation CPU {cpu:.2f} s, "
              f"{cpu / max(n, 1) * 1e3:.1f} ms a record; reference maps {ev.reference_map_stats()}")
    if args.both:
        a, b = results[True], results[False]
        strip = lambda r: {k: v for k, v in r.items() if k != "elapsed_s"}   # noqa: E731
        same = len(a) == len(b) and all(strip(x) == strip(y) for x, y in zip(a, b))
        print(f"records identical: {same}")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
