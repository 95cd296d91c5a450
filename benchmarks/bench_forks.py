"""Fork- and snapshot-copy benchmark: the host and device time of one entry's forks and snapshots.

A sweep's forks cluster at the injected hijacks' entries: every seed of every recording forks at
the same entry (about 200 forks at one entry of an 800-run batch). This script builds an engine
with ``parents`` runs and one fork of each at entry ``--entry`` (the sweep's injected fork:
:func:`magslam_warp.sweep.plan.injected_fork`), steps it to that entry, and then times the entry's
copies in two ways, alternating, ``--repeat`` times each (a copy only assigns: repeating it
leaves the same state):

- ``batched``: the engine's own ``_copy_forks`` (one launch per unit group of the forked arrays,
  kernels.slab_copy, and with a map per particle one maps launch for every fork);
- ``former``: the former implementation, kept here for the comparison: for every fork one maps
  launch (a map per particle) and one ``wp.copy`` of the run's rows per forked array.

and then, the same way, the entry and phase of the engine's plan with the most particle snapshots
(``Engine._take_snapshots``: one launch per unit group; formerly two ``wp.copy`` calls a snapshot).

``host`` is the time until the call returns (what a GPU's host spends: launches are
asynchronous there), ``total`` adds the device synchronisation after it; on the CPU both are the
same. The state after both ways is compared byte for byte (they must be identical).

Run as ``python benchmarks/bench_forks.py RECORDING [--parents 1,25,200] [--map shared] [--device cpu]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table, stamp  # noqa: E402

from magslam_warp.cli.common import parse_config_overrides  # noqa: E402
from magslam_warp.engine import Engine, RunSpec  # noqa: E402
from magslam_warp.engine.config import design_config  # noqa: E402
from magslam_warp.engine.state import FilterState  # noqa: E402
from magslam_warp.io import load_recording  # noqa: E402
from magslam_warp.kernels.particle_maps import launch_fork_maps  # noqa: E402
from magslam_warp.sweep.plan import injected_fork  # noqa: E402
from magslam_warp.warp_setup import init_warp, quiet_warp  # noqa: E402


def per_fork_copies(engine: Engine, pairs) -> None:
    """The former fork copy: one maps launch (a map per particle) and one copy per array and fork.
    ``pairs``: (parent, child, parent as a 1-element device array, child as one), per fork."""
    s, g, mg, c = engine.state, engine.grid, engine.mag_grid, engine.config
    skip = FilterState.MAPS if engine.per_particle else ()
    for parent, child, parent_index, child_index in pairs:
        if engine.per_particle:
            launch_fork_maps(parent_index, child_index, s.occupancy, s.cast, s.bbox, s.mag_sum, s.mag_count, s.mag_fill,
                             maps_per_run=engine.maps_per_run, width=g.width, height=g.height,
                             mag_ratio=engine.mag_ratio, mag_reach=int(c.mag_fill_radius / mg.cell_size) + 1,
                             since=s.loop_since, device=engine.device)
        for name in FilterState.FORKED:
            if name in skip:
                continue
            a = getattr(s, name)
            rows = a.shape[0] // engine.run_count
            if rows:
                wp.copy(a[child * rows:(child + 1) * rows], a[parent * rows:(parent + 1) * rows])


def engine_for(recording, config, parents: int, entry: int, device: str) -> tuple[Engine, list]:
    """``parents`` laser+mag runs (seeds 0..) and one injected-hijack fork of each at ``entry``."""
    schedule, flags = injected_fork(np.arange(recording.step_count), entry, 1)
    specs = [RunSpec(seed=i, mode="laser+mag") for i in range(parents)]
    specs += [RunSpec(seed=i, mode="laser+mag", schedule=schedule, hijack=flags, fork_of=i, fork_at=entry)
              for i in range(parents)]
    engine = Engine(recording, config, specs, device=device)
    while engine.entry_index < entry:
        engine.step()
    wp.synchronize_device(engine.device)
    one = lambda i: wp.array([i], dtype=wp.int32, device=engine.device)   # noqa: E731
    pairs = [(i, parents + i, one(i), one(parents + i)) for i in range(parents)]
    return engine, pairs


def timed(fn, device) -> tuple[float, float]:
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    t1 = time.perf_counter()
    wp.synchronize_device(device)
    return t1 - t0, time.perf_counter() - t0


def calls(fn) -> int:
    """Warp launches and copies ``fn`` issues (each a Python call of tens of microseconds)."""
    count = [0]
    real = {name: getattr(wp, name) for name in ("launch", "copy")}

    def counting(name):
        def call(*a, **kw):
            count[0] += 1
            return real[name](*a, **kw)
        return call

    try:
        for name in real:
            setattr(wp, name, counting(name))
        fn()
    finally:
        for name, f in real.items():
            setattr(wp, name, f)
    return count[0]


def per_snapshot_copies(engine: Engine, todo) -> None:
    """The former snapshot copy: two ``wp.copy`` calls (the cloud, its count) per (run, slot)."""
    s, n = engine.state, engine.slots
    for run, slot in todo:
        wp.copy(s.snapshots.flatten(), s.particles.flatten(), dest_offset=slot * n, src_offset=run * n, count=n)
        wp.copy(s.snapshot_counts, s.n_active, dest_offset=slot, src_offset=run, count=1)


def ab_rows(engine: Engine, what: str, copies: int, batched, former, names, repeat: int) -> list[list]:
    """Table rows of ``batched`` (the engine's) against ``former``, alternating, best of ``repeat``;
    the state arrays ``names`` after both compared byte for byte with those after ``batched``."""
    batched()             # kernels loaded, the state copied once
    after = {n: getattr(engine.state, n).numpy().copy() for n in names}
    issued = {"batched": calls(batched), "former": calls(former)}
    times = {"batched": [], "former": []}
    for _ in range(repeat):
        times["batched"].append(timed(batched, engine.device))
        times["former"].append(timed(former, engine.device))
    same = all(getattr(engine.state, n).numpy().tobytes() == after[n].tobytes() for n in names)
    rows = []
    for way, t in times.items():
        host, total = min(h for h, _ in t), min(w for _, w in t)
        rows.append([what, copies, way, issued[way], f"{host * 1e3:.2f}", f"{total * 1e3:.2f}",
                     f"{host / max(1, copies) * 1e6:.0f}", "yes" if same else "NO"])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--parents", default="1,25", help="comma-separated fork counts (one fork per parent)")
    ap.add_argument("--map", default="particle", choices=("shared", "particle"),
                    help="map design, as the sweep's --map (a map per particle: ~112 MB a run on office-loop)")
    ap.add_argument("--set", action="append", default=[], help="FilterConfig overrides NAME=VALUE, as `run --set`")
    ap.add_argument("--entry", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--append", type=Path, help="append the table to this Markdown file")
    args = ap.parse_args(argv)
    quiet_warp()
    init_warp()
    recording = load_recording(args.recording)
    config = design_config(args.map).replace(**parse_config_overrides(args.set))
    rows = []
    for parents in (int(p) for p in args.parents.split(",")):
        engine, pairs = engine_for(recording, config, parents, args.entry, args.device)
        e = args.entry
        rows.append(ab_rows(engine, "forks", parents, lambda: engine._copy_forks(e),
                            lambda: per_fork_copies(engine, pairs), FilterState.FORKED, args.repeat))
        key = max(engine.snapshots_at, key=lambda k: len(engine.snapshots_at[k]))
        todo = engine.snapshots_at[key]
        rows.append(ab_rows(engine, "snapshots", len(todo), lambda: engine._take_snapshots(*key, None),
                            lambda: per_snapshot_copies(engine, todo), ("snapshots", "snapshot_counts"), args.repeat))
        del engine
    rows = [[args.map, *r] for pair in rows for r in pair]
    table = format_table(["map", "copies of", "at the entry", "way", "launches + copies", "host [ms]", "total [ms]",
                          "host per copy [us]", "same state"], rows)
    print(stamp(args.device))
    print(f"{args.recording}, entry {args.entry}, best of {args.repeat}")
    print(table)
    if args.append:
        append_markdown(args.append, "Fork and snapshot copies at one entry", args.device, table,
                        f"`benchmarks/bench_forks.py {args.recording} --parents {args.parents} --map {args.map}`")
    return 0 if all(r[-1] == "yes" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
