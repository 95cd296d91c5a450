"""The report's figures: built from a store and its summary with :mod:`plots`, saved as PNG + PDF.

Each figure is written twice, ``figures/<name>.png`` (200 dpi) and ``figures/<name>.pdf``
(vector; particle clouds rasterized to keep it small), through :func:`atomic_savefig`. A figure
whose data the store lacks (no curves, no figure data, no recording with poses and a
magnetometer) is skipped with a note saying why, never drawn empty.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from magslam_warp.atomic import atomic_savefig
from magslam_warp.errors import MagslamError
from magslam_warp.report import plots, stats
from magslam_warp.report.load import FigData, Store, load_curve, load_figdata
from magslam_warp.report.passes import find_repeat_passes
from magslam_warp.report.tables import ALL, Summary, _mode_key

PNG_DPI = 200
PAPER_MODES = ("laser", "laser+mag")


@dataclass(frozen=True)
class FigureInfo:
    """One written figure.

    Attributes:
        name: File stem (``success_by_hijack``).
        title: Short title.
        caption: Caption text for the report.
        png: The PNG file.
        pdf: The PDF file.
    """

    name: str
    title: str
    caption: str
    png: Path
    pdf: Path


def _save(fig: Figure, folder: Path, name: str, title: str, caption: str) -> FigureInfo:
    png, pdf = folder / f"{name}.png", folder / f"{name}.pdf"
    atomic_savefig(fig, png, dpi=PNG_DPI, bbox_inches="tight")
    atomic_savefig(fig, pdf, bbox_inches="tight")
    return FigureInfo(name=name, title=title, caption=caption, png=png, pdf=pdf)


def _map_panel_size(shape: tuple[int, int], width: float = 5.0) -> tuple[float, float]:
    h, w = shape
    return width, float(np.clip(width * h / max(w, 1) + 0.9, 1.8, 6.0))


def fig_success_by_hijack(summary: Summary, folder: Path) -> FigureInfo | None:
    """Success rate per hijack point along the path, one panel per recording."""
    recs = sorted({h.recording for h in summary.hijacks})
    if not recs:
        return None
    fig = Figure(figsize=(6.4, 3.6 * len(recs)), layout="constrained")
    for i, rec in enumerate(recs):
        ax = fig.add_subplot(len(recs), 1, i + 1)
        plots.plot_success_by_hijack(ax, [h for h in summary.hijacks if h.recording == rec], title=rec)
    return _save(fig, folder, "success_by_hijack", "Success by hijack location",
                 "Loop-closure success rate per hijack point, placed at the distance along the reference "
                 "path where the robot reappears, per mode, with 95% Wilson intervals.")


def fig_error_curves(store: Store, summary: Summary, folder: Path) -> tuple[FigureInfo | None, str | None]:
    """Median and IQR of the position error against iterations after the hijack, per mode."""
    by_mode: dict[str, list] = defaultdict(list)
    missing = 0
    for rec in store.records:
        curve = load_curve(store, rec)
        if curve is None:
            missing += 1
            continue
        by_mode[rec["mode"]].append((curve["iteration"], curve["position_error_m"]))
    note = f"{missing} run(s) have no readable curve file" if missing else None
    if not by_mode:
        return None, "error-curve figure skipped: no curve files (curves/*.npz)"
    bands = {m: stats.pointwise_band(by_mode[m], min_count=max(1, math.ceil(0.1 * len(by_mode[m]))))
             for m in sorted(by_mode, key=_mode_key)}
    d = summary.setup.get("thresholds", {}).get("position_m")
    k = summary.setup.get("reloc_iterations")
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    plots.plot_error_curves(fig.add_subplot(), bands, threshold_m=d, reloc_iterations=k,
                            title="Position error after the hijack (all runs)")
    caption = ("Position error of the aligned estimate against the reference, by iteration after the hijack: "
               "median over runs (line) and interquartile range (band), per mode; iterations where fewer "
               "than 10% of a mode's runs have a sample are not drawn.")
    return _save(fig, folder, "error_curves", "Error after the hijack", caption), note


def fig_survival(summary: Summary, folder: Path) -> FigureInfo | None:
    """Kaplan-Meier curves of iterations to relocalize, pooled over recordings."""
    scope = ALL if any(r.recording == ALL for r in summary.modes) else (summary.modes[0].recording if summary.modes else None)
    curves = {m: km for (rec, m), km in summary.survival.items() if rec == scope and km.n > 0}
    if not curves:
        return None
    budget = summary.setup.get("reloc_budget")
    budget = budget if isinstance(budget, (int, float)) else None
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    plots.plot_survival(fig.add_subplot(), dict(sorted(curves.items(), key=lambda kv: _mode_key(kv[0]))),
                        budget=budget, title="Time to relocalization" + ("" if scope == ALL else f" ({scope})"))
    return _save(fig, folder, "survival", "Time to relocalization",
                 "Kaplan-Meier estimate of the fraction of runs not yet relocalized against iterations after the "
                 "hijack, per mode, with 95% Greenwood (log-log) bands; runs that never relocalized are censored "
                 "at the relocalization budget (tick marks), not dropped.")


def _figdata_pair(items: list[FigData]) -> tuple[tuple, dict[str, FigData]] | None:
    groups: dict[tuple, dict[str, FigData]] = defaultdict(dict)
    for fd in items:
        groups[(fd.recording, fd.seed, fd.hijack_index)][fd.mode] = fd
    best = None
    for key, modes in sorted(groups.items(), key=lambda kv: str(kv[0])):
        if all(m in modes for m in PAPER_MODES):
            return key, {m: modes[m] for m in PAPER_MODES}
        if best is None and modes:
            best = (key, dict(sorted(modes.items(), key=lambda kv: _mode_key(kv[0]))))
    return best


def _pick_iterations(common: list[int], most: int = 5) -> list[int]:
    if len(common) <= most:
        return common
    picks = np.unique(np.round(np.linspace(0, len(common) - 1, most)).astype(int))
    return [common[i] for i in picks]


def fig_particles(pair, folder: Path) -> FigureInfo | None:
    """The paper's Fig. 6: particles after the hijack, rows iterations, columns modes."""
    key, modes = pair
    with_snaps = {m: fd for m, fd in modes.items() if fd.snapshots}
    if not with_snaps:
        return None
    common = sorted(set.intersection(*(set(fd.snapshots) for fd in with_snaps.values())))
    iters = _pick_iterations(common)
    if not iters:
        return None
    first = next(iter(with_snaps.values()))
    bg0 = first.occupancy_at_hijack if first.occupancy_at_hijack is not None else first.occupancy
    w, h = _map_panel_size(bg0.shape, 4.6)
    fig = Figure(figsize=(w * len(with_snaps), h * len(iters)), layout="constrained")
    for r, it in enumerate(iters):
        for c, (mode, fd) in enumerate(with_snaps.items()):
            ax = fig.add_subplot(len(iters), len(with_snaps), r * len(with_snaps) + c + 1)
            bg = fd.occupancy_at_hijack if fd.occupancy_at_hijack is not None else fd.occupancy
            plots.plot_particles(ax, bg, fd.grid, fd.snapshots[it], truth_pose=fd.truth_poses.get(it),
                                 estimate=fd.estimates.get(it), title=f"{plots.mode_label(mode)}: iteration {it}",
                                 color="#d62728", seed=r)
    rec, seed, hidx = key
    return _save(fig, folder, "particles", "Particles after the hijack",
                 f"Particles (red) over the map after the hijack ({rec}, seed {seed}, hijack {hidx}); rows are "
                 "iterations after the hijack, columns the filter modes (the paper's Fig. 6); the star is the "
                 "ground-truth pose.")


def fig_final_maps(pair, folder: Path) -> FigureInfo | None:
    """The paper's Fig. 7: final maps without and with magnetic data, side by side."""
    key, modes = pair
    w, h = _map_panel_size(next(iter(modes.values())).occupancy.shape, 5.0)
    fig = Figure(figsize=(w * len(modes), h), layout="constrained")
    for c, (mode, fd) in enumerate(modes.items()):
        plots.plot_occupancy(fig.add_subplot(1, len(modes), c + 1), fd.occupancy, fd.grid,
                             trajectory=fd.trajectory, reference=fd.reference, title=plots.mode_label(mode))
    rec, seed, hidx = key
    return _save(fig, folder, "final_maps", "Final maps",
                 f"Final occupancy maps ({rec}, seed {seed}, hijack {hidx}) per mode (the paper's Fig. 7): a "
                 "failed loop closure maps the same place twice.")


def _store_recordings(store: Store) -> tuple[dict, list[str]]:
    """Load the store's recordings that have poses (for Fig. 2); notes say why others were not."""
    entries = store.config.get("recordings") or []
    if isinstance(entries, dict):
        entries = [dict(v, name=k) if isinstance(v, dict) else {"name": k, "path": v} for k, v in entries.items()]
    if not entries:
        seen = {}
        for r in store.records:
            if r.get("recording_path"):
                seen.setdefault(r["recording"], {"name": r["recording"], "path": r["recording_path"]})
        entries = list(seen.values())
    try:
        from magslam_warp.io import load_recording
    except ImportError:
        return {}, ["magnetic-profile figure skipped: magslam_warp.io.load_recording is not available"]
    out, notes = {}, []
    for entry in entries:
        if not isinstance(entry, dict) or not entry.get("path"):
            continue
        rel = Path(entry["path"])
        candidates = [rel] if rel.is_absolute() else [rel, store.path / rel, store.path.parent / rel]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            notes.append(f"recording {entry['path']} not found (for the magnetic-profile figure)")
            continue
        try:
            kwargs = {"format": entry["format"]} if entry.get("format") else {}
            out[str(entry.get("name", path.stem))] = load_recording(path, **kwargs)
        except (MagslamError, OSError, TypeError) as exc:
            notes.append(f"recording {path} not loaded for the magnetic-profile figure: {exc}")
    return out, notes


def fig_mag_passes(recordings: dict, folder: Path) -> tuple[FigureInfo | None, str | None]:
    """The paper's Fig. 2: planar magnitude along the hallway for two passes through one place."""
    for name, rec in sorted(recordings.items()):
        if rec.pose is None or not rec.has_mag:
            continue
        passes = find_repeat_passes(rec.pose, rec.hijack)
        if passes is None:
            continue
        mag = rec.mag_planar.astype(np.float64)
        unit = rec.metadata.get("mag_unit", "sensor units")
        fig = Figure(figsize=(6.4, 5.0), layout="constrained")
        ax1 = fig.add_subplot(2, 1, 1)
        ax2 = fig.add_subplot(2, 1, 2, sharex=ax1, sharey=ax1)
        xlabel = "position along the hallway axis [m]"
        plots.plot_mag_along_path(ax1, passes.position_first, mag[passes.first],
                                  f"(a) pass 1: steps {passes.first[0]}-{passes.first[-1]}",
                                  color="#1f77b4", unit=unit, xlabel=xlabel)
        plots.plot_mag_along_path(ax2, passes.position_second, mag[passes.second],
                                  f"(b) pass 2: steps {passes.second[0]}-{passes.second[-1]}",
                                  color="#ff7f0e", unit=unit, xlabel=xlabel)
        ax1.set_title(f"Magnetic anomaly profile, two passes ({name}, {rec.pose_kind} poses)")
        info = _save(fig, folder, "mag_two_passes", "Magnetic profile of two passes",
                     f"Planar magnetic magnitude sqrt(Bx^2 + By^2) against position along the hallway axis for two "
                     f"traversals of the same place in {name}, found from the {rec.pose_kind} poses (the paper's "
                     "Fig. 2): the anomaly pattern repeats between passes.")
        return info, None
    return None, "magnetic-profile figure skipped: no recording with poses and magnetometer revisits a place"


def make_figures(store: Store, summary: Summary, folder, *, recordings: dict | None = None
                 ) -> tuple[list[FigureInfo], list[str]]:
    """Draw and write every figure the store has data for.

    Args:
        store: The loaded store.
        summary: Its summary (:func:`magslam_warp.report.tables.summarize`).
        folder: Output folder for ``<name>.png`` / ``<name>.pdf``.
        recordings: name -> Recording for the magnetic-profile figure; None loads the store's
            recordings from ``config.json`` (paths as given, or relative to the store).

    Returns:
        (written figures in report order, notes on skipped figures).
    """
    folder = Path(folder)
    figs: list[FigureInfo] = []
    notes: list[str] = []
    if (f := fig_success_by_hijack(summary, folder)) is not None:
        figs.append(f)
    f, note = fig_error_curves(store, summary, folder)
    figs += [f] if f else []
    notes += [note] if note else []
    if (f := fig_survival(summary, folder)) is not None:
        figs.append(f)
    items, fd_notes = load_figdata(store)
    notes += fd_notes
    pair = _figdata_pair(items)
    if pair is None:
        notes.append("particle and final-map figures skipped: no figure data (figdata/*.npz)")
    else:
        if (f := fig_particles(pair, folder)) is not None:
            figs.append(f)
        else:
            notes.append("particle figure skipped: the figure data holds no particle snapshots")
        figs.append(fig_final_maps(pair, folder))
    rec_notes: list[str] = []
    if recordings is None:
        recordings, rec_notes = _store_recordings(store)
        notes += rec_notes
    f, note = fig_mag_passes(recordings, folder)
    figs += [f] if f else []
    if note and not any("figure skipped" in n for n in rec_notes):
        notes.append(note)
    return figs, notes
