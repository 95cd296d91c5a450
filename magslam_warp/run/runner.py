"""The `run` command's library side: run the filter on one recording and write what it produced.

:func:`run_recording` runs every requested mode (``both`` = laser and laser+mag) in one engine
batch with the same seed, and, for a recording with marked hijacks, one more run per segment
between hijacks (the paper's Fig. 5: each segment mapped on its own; a run whose schedule is
the segment's steps and that has no hijack flag, which is what running the engine on
``Recording.slice(a, b)`` with its first hijack flag cleared would do, but in the same batch).
It then writes into the output folder (all files atomically):

==============================  =============================================================
``map_<mode>.png``              the final occupancy map with the estimated trajectory (and
                                the reference, aligned into the map frame, when present)
``map_<mode>.pgm`` + ``.yaml``  the final map for ROS ``map_server`` (:mod:`.rosmap`)
``trajectory_<mode>.tum``       the estimated trajectory (SLAM frame), TUM format
``reference.tum``               the recording's poses (world frame), when it has them;
                                ``evo_ape tum reference.tum trajectory_<mode>.tum -a``
``fig5_segments.png``           each segment between hijacks mapped on its own
``fig6_particles.png``          particles over the map at several iterations after the first
                                hijack, one column per mode (snapshots kept by the engine)
``fig7_final_maps.png``         the final maps of the modes side by side (two or more modes)
``summary.json``                per mode: pose errors after the hijacks, ATE, files written (by
                                name in this folder, else by absolute path: a ``--viz`` file)
==============================  =============================================================

``<mode>`` is the mode with ``+`` written ``_`` (``laser_mag``). With poses in the recording,
each run is evaluated as the sweep evaluates it (:func:`magslam_warp.evaluation.metrics.evaluate_hijacks`:
rigid 2-D fit on the pre-hijack segment, error curve after each hijack, loop closed when the
error holds under D = 0.5 m and A = 15 deg for H = 50 steps within the relocalization budget: the
defaults of :mod:`magslam_warp.evaluation.metrics`, which the sweep uses too).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from magslam_warp.atomic import atomic_savefig, atomic_write_text
from magslam_warp.engine import RunSpec, run_batch
from magslam_warp.engine.runs import resolve_runs
from magslam_warp.errors import MagslamError, in_file, os_failure
from magslam_warp.evaluation.frames import reference_in_slam_frame, run_hijack_entries
from magslam_warp.evaluation.metrics import (HOLD_STEPS, POSITION_THRESHOLD_M, YAW_THRESHOLD_DEG, Thresholds,
                                             evaluate_hijacks)
from magslam_warp.modes import PAPER_MODES, RUN_CHOICES, missing_sensor, mode_tag
from magslam_warp.recording import Recording
from magslam_warp.report.plots import mode_label
from magslam_warp.run.figures import MapPanel, ParticlePanel, figure_maps, figure_particles
from magslam_warp.run.particles import run_with_particles
from magslam_warp.writers.foxglove import write_viz_mcap
from magslam_warp.writers.replay import ReplayConfig, map_before
from magslam_warp.writers.rosmap import write_ros_map
from magslam_warp.writers.tum import write_tum

FIG6_ITERATIONS = 5

Progress = Callable[[str, int, int], None]


def resolve_modes(choice: str) -> tuple[str, ...]:
    """The modes that a ``--mode`` value runs."""
    if choice not in RUN_CHOICES:
        raise MagslamError(f"unknown mode {choice!r}; expected one of {', '.join(RUN_CHOICES)}")
    return RUN_CHOICES[choice]


@dataclass(frozen=True)
class RunRequest:
    """What to run and write.

    Attributes:
        modes: Filter modes, each one run (``"laser"``, ``"laser+mag"``, ``"mag"``).
        seed: Seed of every run.
        device: Engine device (``"auto"``, ``"cpu"``, ``"cuda:N"``).
        segments: Also map each segment between marked hijacks on its own (Fig. 5).
        figures: Write the PNG figures.
        viz: Foxglove MCAP to write (None: none).
        viz_map_every: Map and path topics of the MCAP every this many steps (None: about one
            per second of recording time, :func:`~magslam_warp.writers.foxglove.default_map_every`).
    """

    modes: tuple[str, ...] = PAPER_MODES
    seed: int = 0
    device: str = "auto"
    segments: bool = True
    figures: bool = True
    viz: Path | None = None
    viz_map_every: int | None = None


@dataclass
class ModeReport:
    """One mode's run and its evaluation against the recording's poses (None without poses)."""

    mode: str
    result: object
    hijacks: list[dict] = field(default_factory=list)
    ate_m: float | None = None


@dataclass
class RunReport:
    """What :func:`run_recording` did."""

    out_dir: Path
    modes: list[ModeReport]
    segments: list[object]
    files: list[Path]
    filter_s: float
    device: str = ""
    viz: object = None          # McapSummary of the Foxglove file, when written

    def summary(self) -> dict:
        """What summary.json holds (JSON-safe: NaN/inf as null)."""
        return _clean(self.to_json())

    def to_json(self) -> dict:
        return {
            "out_dir": str(Path(self.out_dir).resolve()),
            "device": self.device,
            "filter_s": round(self.filter_s, 3),
            "modes": [{"mode": m.mode, "ate_m": m.ate_m, "hijacks": m.hijacks,
                       "steps": int(len(m.result.steps))} for m in self.modes],
            "segments": [{"label": s.spec.label, "steps": [int(s.steps[0]), int(s.steps[-1]) + 1]}
                         for s in self.segments],
            "files": [_listed(p, self.out_dir) for p in self.files],
            **({"viz": {"path": str(Path(self.viz.path).resolve()), "messages": self.viz.messages,
                        "map_every": int(self.viz.metadata.get("map_every", 0))}}
               if self.viz is not None else {}),
        }


def _listed(path: Path, out_dir: Path) -> str:
    """How summary.json lists a file: its name inside the run folder, else its absolute path (a
    path relative to the working directory would read as one inside the run folder)."""
    path = Path(path).resolve()
    return path.name if path.parent == Path(out_dir).resolve() else str(path)


def _specs(recording: Recording, request: RunRequest, RunSpec) -> tuple[list, list]:
    specs = [RunSpec(seed=request.seed, mode=m, label=m) for m in request.modes]
    segment_specs = []
    cuts = recording.segments()
    if request.segments and len(cuts) > 1:
        seg_mode = "laser+mag" if "laser+mag" in request.modes else request.modes[0]
        for k, (a, b) in enumerate(cuts):
            segment_specs.append(RunSpec(seed=request.seed, mode=seg_mode, schedule=np.arange(a, b),
                                         hijack=np.zeros(b - a, bool), label=f"segment {k + 1}"))
    return specs, segment_specs


def _evaluate(recording: Recording, result, reloc_iterations: int) -> tuple[list[dict], float | None]:
    """Per-hijack metrics of a run against the recording's poses, and its ATE [m]."""
    if recording.pose is None:
        return [], None
    steps = np.asarray(result.steps)
    entries = run_hijack_entries(recording, result)
    thresholds = Thresholds(POSITION_THRESHOLD_M, YAW_THRESHOLD_DEG, HOLD_STEPS, reloc_iterations + HOLD_STEPS)
    _, evals, ate = evaluate_hijacks(result.trajectory, steps, entries, recording.pose[steps], thresholds)
    out = []
    for entry, ev in zip(entries, evals):
        curve = ev.curve
        at_end = np.flatnonzero(curve["iteration"] >= reloc_iterations)
        row = {"entry": int(entry), "step": int(steps[entry]), **ev.metrics}
        row["error_after_reloc_m"] = float(curve["position_error_m"][at_end[0]]) if at_end.size else None
        row["yaw_error_after_reloc_deg"] = float(curve["yaw_error_deg"][at_end[0]]) if at_end.size else None
        out.append(row)
    return out, ate


def _fig6(recording: Recording, reports: list[ModeReport], replay_config: ReplayConfig):
    """Particles after the first hijack, one column per mode, at iterations all modes kept."""
    columns, common = [], None
    for rep in reports:
        entries = run_hijack_entries(recording, rep.result)
        snaps = (rep.result.snapshots or {}).get(entries[0]) if entries else None
        if not snaps:
            return None
        common = set(snaps) if common is None else common & set(snaps)
    if not common:
        return None
    iters = sorted(common)
    if len(iters) > FIG6_ITERATIONS:
        picks = np.unique(np.round(np.linspace(0, len(iters) - 1, FIG6_ITERATIONS)).astype(int))
        iters = [iters[i] for i in picks]
    for rep in reports:
        r = rep.result
        entry = run_hijack_entries(recording, r)[0]
        background = map_before(recording, r, entry, replay_config)
        reference = reference_in_slam_frame(recording, r)
        column = []
        for it in iters:
            at = min(entry + max(it - 1, 0), len(r.steps) - 1)
            truth = None if reference is None else reference[int(r.steps[at])]
            column.append(ParticlePanel(f"{mode_label(rep.mode)}: iteration {it} after the hijack", background,
                                        r.grid, np.asarray(r.snapshots[entry][it]), truth=truth,
                                        estimate=r.trajectory[at] if it > 0 else None))
        columns.append(column)
    return figure_particles(columns, title="Particles after the hijack (paper Fig. 6)")


def run_recording(recording: Recording, config, out_dir: str | os.PathLike, request: RunRequest, *,
                  source: str = "recording", progress: Progress | None = None) -> RunReport:
    """Run the filter on a recording in every requested mode and write maps, trajectories, figures.

    Args:
        recording: The recording.
        config: The engine's ``FilterConfig``.
        out_dir: Output folder (created).
        request: Modes, seed, device and which outputs to write.
        source: Name of the recording's file, for error messages.
        progress: Called with (phase, done, total); phases ``"filter"`` (engine steps) and
            ``"viz"`` (MCAP steps).

    Returns:
        The runs, their evaluation and the files written.
    """
    if not request.modes:
        raise MagslamError("run: no mode given")
    for mode in request.modes:
        missing = missing_sensor(mode, has_laser=recording.has_laser, has_mag=recording.has_mag)
        if missing is not None:
            raise MagslamError(f"{source}: mode {mode} needs {missing}; the recording has none")
    if request.viz is not None and Path(request.viz).suffix.lower() != ".mcap":
        raise MagslamError(f"{request.viz}: the Foxglove file must end in .mcap")
    if request.viz_map_every is not None and request.viz_map_every < 1:
        raise MagslamError(f"run: the map interval of the Foxglove file must be >= 1 step, got {request.viz_map_every}")
    out = Path(out_dir)
    made = [p for p in (out, *out.parents) if not p.exists()]   # innermost first
    _writing(out, lambda: out.mkdir(parents=True, exist_ok=True))   # fail before the filter runs
    try:
        specs, segment_specs = _specs(recording, request, RunSpec)
        t0 = time.perf_counter()
        mode_results, segment_results, clouds = _run_filter(recording, config, specs, segment_specs, request,
                                                            progress)
        filter_s = time.perf_counter() - t0
    except BaseException as exc:
        for folder in made:            # a failed run leaves no empty output folder behind
            with contextlib.suppress(OSError):
                folder.rmdir()
        if isinstance(exc, MagslamError):
            raise in_file(source, exc) from None   # "run.txt: the map would need ..."
        raise
    reloc_iterations = int(getattr(config, "reloc_iterations", 0))
    replay_config = ReplayConfig.from_filter_config(config)
    files: list[Path] = []
    reports = []
    for mode, result in zip(request.modes, mode_results):
        hijacks, ate = _evaluate(recording, result, reloc_iterations)
        reports.append(ModeReport(mode, result, hijacks, ate))
        tag = mode_tag(mode)
        files += write_ros_map(out / f"map_{tag}", result.occupancy, result.grid)
        times = recording.time[np.asarray(result.steps)]
        write_tum(out / f"trajectory_{tag}.tum", times, result.trajectory,
                  comment=f"magslam-warp run: {source}, mode {mode}, seed {request.seed}, SLAM frame")
        files.append(out / f"trajectory_{tag}.tum")
    if recording.pose is not None:
        write_tum(out / "reference.tum", recording.time, recording.pose,
                  comment=f"{source}: {recording.pose_kind} poses, world frame")
        files.append(out / "reference.tum")
    if request.figures:
        files += _write_figures(recording, out, reports, segment_results, replay_config)
    viz = None
    if request.viz is not None:
        viz_progress = None if progress is None else (lambda d, t: progress("viz", d, t))
        viz = _writing(request.viz, lambda: write_viz_mcap(
            request.viz, recording, [r.result for r in reports], clouds=clouds, map_every=request.viz_map_every,
            replay_config=replay_config, progress=viz_progress))
        files.append(Path(request.viz))
    report = RunReport(out, reports, segment_results, files, filter_s, device=str(request.device),
                       viz=viz)
    report.files.append(out / "summary.json")          # listed in itself, so that it is what --json prints
    atomic_write_text(out / "summary.json", json.dumps(report.summary(), indent=2) + "\n")
    return report


def _run_filter(recording: Recording, config, specs: list, segment_specs: list, request: RunRequest,
                progress: Progress | None) -> tuple[list, list, list | None]:
    """The mode runs (with every step's particles when a Foxglove file is wanted) and the segment runs."""
    total = sum(r.schedule.size for r in resolve_runs(recording, specs + segment_specs))

    def reporter(base: int):
        if progress is None:
            return None
        return lambda done, _total: progress("filter", base + int(done), total)

    if request.viz is None:
        results = run_batch(recording, config, specs + segment_specs, device=request.device,
                            progress=reporter(0), keep_maps=True)
        return results[:len(specs)], results[len(specs):], None
    mode_results, clouds = run_with_particles(recording, config, specs, device=request.device,
                                              progress=reporter(0))
    done = sum(len(r.steps) for r in mode_results)
    segment_results = run_batch(recording, config, segment_specs, device=request.device,
                                progress=reporter(done), keep_maps=True) if segment_specs else []
    return mode_results, segment_results, clouds


def _writing(path, write):
    """Call ``write()``; an OS error -> one line naming the file (no such folder, no permission: bad
    input; disk full: a runtime failure)."""
    try:
        return write()
    except OSError as exc:
        raise os_failure(path, exc) from None


def _write_figures(recording: Recording, out: Path, reports: list[ModeReport], segments: list,
                   replay_config: ReplayConfig) -> list[Path]:
    files = []
    panels = []
    for rep in reports:
        r = rep.result
        reference = reference_in_slam_frame(recording, r)
        panel = MapPanel(f"{mode_label(rep.mode)}: final map", r.occupancy, r.grid, trajectory=r.trajectory,
                         reference=None if reference is None else reference[np.asarray(r.steps)],
                         breaks=tuple(run_hijack_entries(recording, r)))
        panels.append(panel)
        path = out / f"map_{mode_tag(rep.mode)}.png"
        _save(figure_maps([panel]), path)
        files.append(path)
    if len(panels) > 1:
        path = out / "fig7_final_maps.png"
        _save(figure_maps(panels, title="Final maps (paper Fig. 7)"), path)
        files.append(path)
    if segments:
        seg_panels = []
        for s in segments:
            seg_panels.append(MapPanel(f"{s.spec.label} (steps {int(s.steps[0])}-{int(s.steps[-1])})",
                                       s.occupancy, s.grid, trajectory=s.trajectory))
        path = out / "fig5_segments.png"
        _save(figure_maps(seg_panels, title="Each segment mapped on its own (paper Fig. 5)"), path)
        files.append(path)
    fig6 = _fig6(recording, reports, replay_config)
    if fig6 is not None:
        path = out / "fig6_particles.png"
        _save(fig6, path)
        files.append(path)
    return files


def _save(fig, path: Path) -> None:
    atomic_savefig(fig, path, dpi=120)


def _clean(value):
    """JSON-safe copy: NaN/inf -> None, NumPy scalars -> Python numbers."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
