"""Foxglove MCAP files for a chosen few runs of a sweep (``sweep --viz-runs SELECTOR``).

A sweep stores records, not particles or maps over time. Because a run's random numbers depend
only on its seed and schedule, a chosen run is simply run again, alone, with the sweep's filter
configuration, and written with :func:`magslam_warp.writers.foxglove.write_viz_mcap` (the same
channels as ``run --viz``; topics under the run's mode: ``/laser_mag/map``, ...). An injected
hijack run is replayed from step 0 on its own schedule rather than forked from its parent,
which the engine guarantees gives the same run.

Selector: comma-separated items, each one of

* a run id (``hallway-elevator-mcap:s0:h0:laser+mag``);
* a glob pattern over run ids (``*:s0:h0:*``);
* ``first:N``: the first N run ids in plan order (recordings, then seeds, modes, hijacks).

A marked-hijack engine run yields one record per hijack; choosing any of its ids writes that one
run once. Files go to ``<sweep>/viz/<run id>.mcap`` (characters outside ``[A-Za-z0-9._+-]``
as ``_``, as the curve files), named after the first chosen id of the run.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from magslam_warp.engine import RunSpec
from magslam_warp.errors import MagslamError, os_failure
from magslam_warp.run.particles import run_with_particles
from magslam_warp.sweep.runner import default_loader
from magslam_warp.writers.foxglove import write_viz_mcap
from magslam_warp.writers.replay import ReplayConfig

_FIRST = re.compile(r"^first:(\d+)$")


@dataclass(frozen=True)
class VizRun:
    """One engine run to visualise: the plan it comes from and the chosen record ids it covers."""

    plan: object          # RecordingPlan
    run: object           # PlannedRun
    run_ids: tuple[str, ...]

    @property
    def file_name(self) -> str:
        return re.sub(r"[^A-Za-z0-9._+-]", "_", self.run_ids[0]) + ".mcap"


def parse_selector(selector: str) -> list[str]:
    """The items of a selector, checked for syntax (before the sweep runs)."""
    items = [s.strip() for s in str(selector).split(",") if s.strip()]
    if not items:
        raise MagslamError("sweep --viz-runs: empty selector; give run ids, glob patterns or first:N")
    for item in items:
        if item.startswith("first:"):
            m = _FIRST.match(item)
            if not m or int(m.group(1)) < 1:
                raise MagslamError(f"sweep --viz-runs: {item!r}: expected first:N with N >= 1")
    return items


def select_runs(plans, selector: str) -> list[VizRun]:
    """The engine runs that the selector picks from the plans, in plan order.

    Raises:
        MagslamError: an item matches no run id of the sweep.
    """
    items = parse_selector(selector)
    owner: dict[str, tuple[object, object]] = {}
    order: list[str] = []
    for plan in plans:
        for family in plan.families:
            for run in family.runs:
                for rid in run.run_ids(family.recording):
                    owner[rid] = (plan, run)
                    order.append(rid)
    chosen: set[str] = set()
    for item in items:
        m = _FIRST.match(item)
        if m:
            hits = order[:int(m.group(1))]
        elif any(ch in item for ch in "*?["):
            hits = fnmatch.filter(order, item)
        else:
            hits = [item] if item in owner else []
        if not hits:
            example = f" (ids look like {order[0]!r})" if order else ""
            raise MagslamError(f"sweep --viz-runs: {item!r} matches no run of this sweep{example}")
        chosen.update(hits)
    picked: dict[int, list[str]] = {}
    runs: dict[int, tuple[object, object]] = {}
    for rid in order:
        if rid in chosen:
            plan, run = owner[rid]
            picked.setdefault(id(run), []).append(rid)
            runs[id(run)] = (plan, run)
    return [VizRun(runs[k][0], runs[k][1], tuple(ids)) for k, ids in picked.items()]


def write_sweep_viz(result, config, selector: str, *, load: Callable | None = None,
                    progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """Run the selected runs again and write one Foxglove MCAP each into ``<out_dir>/viz/``.

    Args:
        result: The ``SweepResult`` (its ``plans`` and ``out_dir``).
        config: The ``SweepConfig`` the sweep ran with (filter configuration, device).
        selector: Which runs (see the module docstring).
        load: Reads a recording from its ``RecordingSource`` (default: the sweep's loader).
        progress: Called with (files written, files to write).

    Returns:
        The files written, in plan order.
    """
    chosen = select_runs(result.plans, selector)
    load = load or default_loader
    folder = Path(result.out_dir) / "viz"
    replay = ReplayConfig.from_filter_config(config.filter)
    written: list[Path] = []
    by_recording: dict[str, list[VizRun]] = {}
    for v in chosen:
        by_recording.setdefault(v.plan.source.name, []).append(v)
    for runs in by_recording.values():
        recording = load(runs[0].plan.source)
        specs = [RunSpec(seed=v.run.seed, mode=v.run.mode, schedule=v.run.schedule, hijack=v.run.hijack,
                         label=v.run.mode) for v in runs]
        results, clouds = run_with_particles(recording, config.filter, specs, device=config.device)
        for v, res, cloud in zip(runs, results, clouds):
            path = folder / v.file_name
            try:
                write_viz_mcap(path, recording, res, clouds=cloud, replay_config=replay, metadata_extra={
                    "sweep": str(result.out_dir), "recording": v.plan.source.path, "run_ids": ",".join(v.run_ids),
                    "seed": str(v.run.seed)})
            except OSError as exc:
                raise os_failure(path, exc) from None
            written.append(path)
            if progress is not None:
                progress(len(written), len(chosen))
    return written
