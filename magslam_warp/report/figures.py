"""The report's figures: built from a store and its summary with :mod:`plots`, saved as PNG + PDF.

Each figure is drawn at the size it will have in a two-column paper (:mod:`style`: 3.5 in for
one column, 7.16 in across both) with 8 pt text, and written twice through
:func:`atomic_savefig`: ``figures/<name>.pdf`` (vector, TrueType fonts embedded, particle clouds
rasterized to keep it small) and ``figures/<name>.png`` (300 dpi). Figures carry no titles (the
caption says what they show); panels are lettered (a), (b), ... A figure whose data the store
lacks (no curves, no figure data, no recording with poses and a magnetometer) is skipped with a
note saying why, never drawn empty.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import multiprocessing.connection
import os
import string
import threading
from collections import defaultdict
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from magslam_warp.atomic import atomic_savefig
from magslam_warp.errors import MagslamError, MagslamRuntimeError
from magslam_warp.modes import PAPER_MODES
from magslam_warp.report import plots, stats
from magslam_warp.report.load import FigData, Store, load_curve, load_figdata, load_store_recordings
from magslam_warp.recording import path_distance
from magslam_warp.report.passes import find_repeat_passes
from magslam_warp.report.style import COLUMN_WIDTH_IN, PNG_DPI, TEXT_WIDTH_IN, paper_style
from magslam_warp.report.tables import ALL, Summary, _mode_key

PARTICLE_PANELS = 4
"""Most snapshot iterations shown in the particle figure (Fig. 6)."""
MIN_CURVE_FRACTION = 0.5
"""An iteration of the error figure is drawn when at least this fraction of a mode's runs has a sample."""


@dataclass(frozen=True)
class FigureInfo:
    """One written figure.

    Attributes:
        name: File stem (``success_by_hijack``).
        title: Short title.
        caption: Caption text for the report.
        png: The PNG file.
        pdf: The PDF file.
        wide: Drawn across both columns of a two-column paper.
    """

    name: str
    title: str
    caption: str
    png: Path
    pdf: Path
    wide: bool = False


SAVE_FORMATS = ("png", "pdf")
"""The files written of every figure, in this order."""


def _layout_as_after_png(fig: Figure) -> None:
    """Lay ``fig`` out as the PNG's draw leaves it, without drawing it.

    Constrained layout starts from the positions of the figure's previous draw, so a PDF written
    right after the PNG differs (by fractions of a point) from one written first. One layout pass
    on an Agg canvas at the PNG's resolution puts the figure in the state the PNG's draw leaves,
    and the PDF written then is the same file (but its creation date) as the one written after
    the PNG: tested against it for every figure.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg   # deferred: matplotlib is heavy

    engine = fig.get_layout_engine()
    if engine is None:
        return
    canvas, dpi = fig.canvas, fig.dpi
    try:
        FigureCanvasAgg(fig)                         # sets fig.canvas
        fig.dpi = PNG_DPI
        engine.execute(fig)
    finally:
        fig.dpi = dpi
        fig.set_canvas(canvas)


def _save(fig: Figure, folder: Path, formats: tuple[str, ...], name: str, title: str, caption: str) -> FigureInfo:
    """Write ``fig`` as ``<name>.png`` and ``<name>.pdf`` (only those of ``formats``: two
    processes may write one each; the files are the same as when one process writes both)."""
    png, pdf = folder / f"{name}.png", folder / f"{name}.pdf"
    # No bbox_inches="tight": the figure keeps the exact width it was drawn for.
    if "png" in formats:
        atomic_savefig(fig, png, dpi=PNG_DPI)
    if "pdf" in formats:
        if "png" not in formats:
            _layout_as_after_png(fig)
        atomic_savefig(fig, pdf)
    wide = float(fig.get_figwidth()) > COLUMN_WIDTH_IN + 0.01
    return FigureInfo(name=name, title=title, caption=caption, png=png, pdf=pdf, wide=wide)


def panel_letter(i: int) -> str:
    """(a), (b), ... for panel ``i``."""
    return f"({string.ascii_lowercase[i % 26]})"


def _n_text(counts: list[int]) -> str:
    counts = sorted(set(counts))
    if not counts:
        return "no runs"
    return f"{counts[0]} runs" if len(counts) == 1 else f"{counts[0]}-{counts[-1]} runs"


def _figure_legend(fig: Figure, axes, ncol: int | None = None) -> None:
    """One legend above all panels, from the first panel's handles."""
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper center", ncol=ncol or len(handles), frameon=False)


def fig_success_by_hijack(summary: Summary, folder: Path, path_lengths: dict[str, float] | None = None,
                          formats: tuple[str, ...] = SAVE_FORMATS) -> FigureInfo | None:
    """Success rate per hijack point along the path, one panel per recording."""
    dup = summary.setup.get("same_data") or {}
    recs = [r for r in sorted({h.recording for h in summary.hijacks}) if r not in dup]
    if not recs:
        return None
    path_lengths = path_lengths or {}
    ncol = 1 if len(recs) == 1 else 2
    nrow = math.ceil(len(recs) / ncol)
    width = COLUMN_WIDTH_IN if ncol == 1 else TEXT_WIDTH_IN
    fig = Figure(figsize=(width, 0.45 + 1.75 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False, sharey=True).ravel()
    for i, rec in enumerate(recs):
        plots.plot_success_by_hijack(axes[i], [h for h in summary.hijacks if h.recording == rec],
                                     title=f"{panel_letter(i)} {rec}", path_length_m=path_lengths.get(rec),
                                     legend=False)
        if i % ncol:
            axes[i].set_ylabel("")
    for ax in axes[len(recs):]:
        ax.set_axis_off()
    _figure_legend(fig, axes)
    counts = [h.evaluated for h in summary.hijacks if h.recording in recs]
    skipped = f" {', '.join(sorted(dup))} (same data as {', '.join(sorted(set(dup.values())))}) not shown." if dup else ""
    return _save(fig, folder, formats, "success_by_hijack", "Success by hijack location",
                 "Loop-closure success rate at each hijack point, placed at the distance along the reference "
                 "path where the robot reappears (the x axis spans the whole path), per mode: markers are the "
                 f"observed rates, bars 95% Wilson intervals ({_n_text(counts)} per point and mode)." + skipped)


def fig_error_curves(store: Store, summary: Summary, folder: Path, formats: tuple[str, ...] = SAVE_FORMATS
                     ) -> tuple[FigureInfo | None, str | None]:
    """Median and IQR of the position error against iterations after the hijack, per mode."""
    dup = summary.setup.get("same_data") or {}
    by_mode: dict[str, list] = defaultdict(list)
    missing = 0
    for rec in store.records:
        if rec["recording"] in dup:
            continue
        curve = load_curve(store, rec)
        if curve is None:
            missing += 1
            continue
        by_mode[rec["mode"]].append((curve["iteration"], curve["position_error_m"]))
    note = f"{missing} run(s) have no readable curve file" if missing else None
    if not by_mode:
        return None, "error-curve figure skipped: no curve files (curves/*.npz)"
    th = summary.setup.get("thresholds") or {}
    d, hold = th.get("position_m"), th.get("hold_steps")
    k = summary.setup.get("reloc_iterations")
    budget = summary.setup.get("reloc_budget")
    budget = budget if isinstance(budget, (int, float)) else None
    # The verdict window: a hold must start by the budget and last H iterations.
    horizon = budget + hold if budget is not None and isinstance(hold, (int, float)) else None
    bands = {}
    for m in sorted(by_mode, key=_mode_key):
        it, med, q25, q75, count = stats.pointwise_band(
            by_mode[m], min_count=max(1, math.ceil(MIN_CURVE_FRACTION * len(by_mode[m]))))
        keep = it <= horizon if horizon is not None else np.ones(it.shape, bool)
        bands[m] = (it[keep], med[keep], q25[keep], q75[keep], count[keep])
    fig = Figure(figsize=(COLUMN_WIDTH_IN, 2.6), layout="constrained")
    ax = fig.add_subplot()
    plots.plot_error_curves(ax, bands, threshold_m=d, reloc_iterations=k, budget=budget, legend=False)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncol=3, frameon=False)
    # in mode order, not store order: parallel sweeps write records in completion order
    n = {m: len(by_mode[m]) for m in sorted(by_mode, key=_mode_key)}
    window = (f" up to {horizon:g} iterations (budget {budget:g} + hold H = {hold:g}, the window in which the "
              "verdict is made)" if horizon is not None else "")
    caption = ("Position error of the aligned estimate against the reference after the hijack: median over runs "
               f"(line) and interquartile range (band) per mode ({', '.join(f'{plots.mode_label(m)}: {c} runs' for m, c in n.items())}), "
               f"drawn{window} where at least {MIN_CURVE_FRACTION:.0%} of a mode's runs have a sample. "
               f"Dashed: threshold D; dotted: map updates resume (K); dash-dot: relocalization budget.")
    return _save(fig, folder, formats, "error_curves", "Error after the hijack", caption), note


def _pooled_scope(summary: Summary) -> str | None:
    if any(r.recording == ALL for r in summary.modes):
        return ALL
    return summary.modes[0].recording if summary.modes else None


def fig_survival(summary: Summary, folder: Path, formats: tuple[str, ...] = SAVE_FORMATS) -> FigureInfo | None:
    """Kaplan-Meier curves of iterations to relocalize, pooled over recordings."""
    scope = _pooled_scope(summary)
    curves = {m: km for (rec, m), km in summary.survival.items() if rec == scope and km.n > 0}
    if not curves:
        return None
    budget = summary.setup.get("reloc_budget")
    budget = budget if isinstance(budget, (int, float)) else None
    fig = Figure(figsize=(COLUMN_WIDTH_IN, 2.6), layout="constrained")
    ax = fig.add_subplot()
    plots.plot_survival(ax, dict(sorted(curves.items(), key=lambda kv: _mode_key(kv[0]))), budget=budget,
                        legend=False)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncol=1, frameon=False)
    pair = next((p for p in summary.paired if p.recording == scope and p.mode == "laser+mag"), None)
    test = (f" Log-rank test laser + magnetic vs laser only over {pair.comparison.n} pairs: chi2 = "
            f"{pair.logrank_chi2:.3g}, p = {pair.logrank_p:.4g}."
            if pair is not None and math.isfinite(pair.logrank_p) else "")
    where = "all recordings" if scope == ALL else scope
    return _save(fig, folder, formats, "survival", "Time to relocalization",
                 f"Kaplan-Meier estimate of the fraction of runs not yet relocalized against iterations after the "
                 f"hijack ({where}), per mode, with pointwise 95% Greenwood (log-log) bands; runs that never "
                 "relocalized are censored at the relocalization budget (tick marks), not dropped." + test)


def _figdata_pair(items: list[FigData], skip: set[str] = frozenset()) -> tuple[tuple, dict[str, FigData]] | None:
    groups: dict[tuple, dict[str, FigData]] = defaultdict(dict)
    for fd in items:
        if fd.recording not in skip:
            groups[(fd.recording, fd.seed, fd.hijack_index)][fd.mode] = fd
    best = None
    for key, modes in sorted(groups.items(), key=lambda kv: str(kv[0])):
        if all(m in modes for m in PAPER_MODES):
            return key, {m: modes[m] for m in PAPER_MODES}
        if best is None and modes:
            best = (key, dict(sorted(modes.items(), key=lambda kv: _mode_key(kv[0]))))
    return best


def _pick_iterations(common: list[int], most: int = PARTICLE_PANELS) -> list[int]:
    if len(common) <= most:
        return common
    picks = np.unique(np.round(np.linspace(0, len(common) - 1, most)).astype(int))
    return [common[i] for i in picks]


def _map_view(fds, margin_m: float = 1.0) -> tuple[float, float, float, float] | None:
    boxes = [plots.known_extent(fd.occupancy, fd.grid, margin_m=margin_m,
                                points=[p for p in (fd.trajectory, fd.reference) if p is not None]) for fd in fds]
    boxes = [b for b in boxes if b is not None]
    if not boxes:
        return None
    b = np.array(boxes)
    return (b[:, 0].min(), b[:, 1].max(), b[:, 2].min(), b[:, 3].max())


def _outcome(store: Store, fd: FigData) -> str:
    rec = next((r for r in store.records if r["recording"] == fd.recording and r["mode"] == fd.mode
                and r.get("seed") == fd.seed and r.get("hijack_index") == fd.hijack_index), None)
    if rec is None or rec.get("loop_closed") is None:
        return ""
    if rec["loop_closed"]:
        return f"closed after {rec.get('iterations_to_relocalize')} iterations"
    return "not closed"


def fig_particles(store: Store, pair, folder: Path, formats: tuple[str, ...] = SAVE_FORMATS) -> FigureInfo | None:
    """The paper's Fig. 6: particles after the hijack, rows iterations, columns modes."""
    key, modes = pair
    with_snaps = {m: fd for m, fd in modes.items() if fd.snapshots}
    if not with_snaps:
        return None
    common = sorted(set.intersection(*(set(fd.snapshots) for fd in with_snaps.values())))
    iters = _pick_iterations(common)
    if not iters:
        return None
    view = _map_view(with_snaps.values())
    ncol = len(with_snaps)
    panel_w = (TEXT_WIDTH_IN if ncol > 1 else COLUMN_WIDTH_IN) / ncol
    aspect = (view[3] - view[2]) / max(view[1] - view[0], 1e-9) if view else 0.5
    panel_h = float(np.clip(panel_w * aspect, 0.6, 3.0)) + 0.35
    fig = Figure(figsize=(panel_w * ncol, 0.3 + panel_h * len(iters)), layout="constrained")
    axes = fig.subplots(len(iters), ncol, squeeze=False, sharex=True, sharey=True)
    for r, it in enumerate(iters):
        for c, (mode, fd) in enumerate(with_snaps.items()):
            ax = axes[r, c]
            bg = fd.occupancy_at_hijack if fd.occupancy_at_hijack is not None else fd.occupancy
            plots.plot_particles(ax, bg, fd.grid, fd.snapshots[it], truth_pose=fd.truth_poses.get(it),
                                 estimate=fd.estimates.get(it), seed=r, legend=False, show_spread=True, view=view,
                                 title=f"{panel_letter(r * ncol + c)} {plots.mode_label(mode)}, iteration {it}")
            if view:
                ax.set_xlim(view[0], view[1])
                ax.set_ylim(view[2], view[3])
            if r < len(iters) - 1:
                ax.set_xlabel("")
            if c:
                ax.set_ylabel("")
    handles = [Line2D([], [], ls="none", marker="o", ms=3, color=plots.PARTICLE_COLOR, mew=0, label="particles"),
               Line2D([], [], ls="none", marker="*", ms=8, color=plots.OKABE_ITO["yellow"], mec="black", mew=0.6,
                      label="ground truth"),
               Line2D([], [], ls="none", marker="o", ms=7, mfc="none", mec=plots.OKABE_ITO["sky_blue"], mew=1.0,
                      label="estimate")]
    fig.legend(handles=handles, loc="outside upper center", ncol=len(handles), frameon=False)
    rec, seed, hidx = key
    at_hijack = all(fd.occupancy_at_hijack is not None for fd in with_snaps.values())
    background = "map built before the hijack" if at_hijack else "run's final map (the store has no map at the hijack)"
    outcomes = "; ".join(f"{plots.mode_label(m)}: {o}" for m, fd in with_snaps.items() if (o := _outcome(store, fd)))
    counts = sorted({len(fd.snapshots[it]) for fd in with_snaps.values() for it in iters})
    return _save(fig, folder, formats, "particles", "Particles after the hijack",
                 f"Particles over the {background} ({rec}, seed {seed}, hijack {hidx}; "
                 f"{' to '.join(map(str, counts))} particles, at most 5000 drawn), at several iterations after "
                 "the hijack (rows) for each mode (columns), as in the paper's Fig. 6. Star: ground-truth "
                 "pose (arrow: heading); circle: filter estimate; spread: RMS distance of the particles from "
                 "their mean. White: free, black: occupied, grey: unknown."
                 + (f" Outcome: {outcomes}." if outcomes else ""))


def _break_at(poses: np.ndarray | None, entry: int | None) -> np.ndarray | None:
    """The poses with a NaN row before ``entry``: no line is drawn across the hijack's jump."""
    if poses is None or entry is None or not 0 < entry < len(poses):
        return poses
    return np.insert(np.asarray(poses, dtype=np.float64), entry, np.nan, axis=0)


def fig_final_maps(store: Store, pair, folder: Path, formats: tuple[str, ...] = SAVE_FORMATS) -> FigureInfo:
    """The paper's Fig. 7: final maps without and with magnetic data."""
    key, modes = pair
    view = _map_view(modes.values())
    aspect = (view[3] - view[2]) / max(view[1] - view[0], 1e-9) if view else 0.5
    stacked = aspect < 0.5 or len(modes) == 1          # wide maps: one above the other, full width
    ncol, nrow = (1, len(modes)) if stacked else (len(modes), 1)
    panel_w = TEXT_WIDTH_IN / ncol
    panel_h = float(np.clip(panel_w * aspect, 0.8, 4.0)) + 0.4
    fig = Figure(figsize=(TEXT_WIDTH_IN, 0.3 + panel_h * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False, sharex=True, sharey=True).ravel()
    for i, (mode, fd) in enumerate(modes.items()):
        ax = axes[i]
        outcome = _outcome(store, fd)
        plots.plot_occupancy(ax, fd.occupancy, fd.grid, trajectory=_break_at(fd.trajectory, fd.hijack_entry),
                             reference=_break_at(fd.reference, fd.hijack_entry),
                             title=f"{panel_letter(i)} {plots.mode_label(mode)}" + (f" ({outcome})" if outcome else ""),
                             legend=False, view=view)
        if fd.reference is not None and fd.hijack_entry is not None and 0 <= fd.hijack_entry < len(fd.reference):
            p = fd.reference[fd.hijack_entry]
            ax.plot(p[0], p[1], marker="v", ms=6, color=plots.OKABE_ITO["orange"], mec="black", mew=0.6,
                    ls="none", label="robot reappears (hijack)")
        if view:
            ax.set_xlim(view[0], view[1])
            ax.set_ylim(view[2], view[3])
        if stacked and i < len(modes) - 1:
            ax.set_xlabel("")
        if not stacked and i:
            ax.set_ylabel("")
    _figure_legend(fig, axes)
    rec, seed, hidx = key
    return _save(fig, folder, formats, "final_maps", "Final maps",
                 f"Final occupancy maps ({rec}, seed {seed}, hijack {hidx}) without and with magnetic data, as in "
                 "the paper's Fig. 7, with the estimated and reference trajectories in the map frame (broken at the "
                 "hijack; the triangle is where the robot reappears); a failed loop closure maps the same place "
                 "twice.")


def fig_mag_passes(recordings: dict, folder: Path, skip: set[str] = frozenset(),
                   formats: tuple[str, ...] = SAVE_FORMATS) -> tuple[FigureInfo | None, str | None]:
    """The paper's Fig. 2: planar magnitude along the hallway for two passes through one place."""
    for name, rec in sorted(recordings.items()):
        if name in skip or rec.pose is None or not rec.has_mag:
            continue
        passes = find_repeat_passes(rec.pose, rec.hijack)
        if passes is None:
            continue
        mag = rec.mag_planar.astype(np.float64)
        unit = rec.metadata.get("mag_unit", "sensor units")
        fig = Figure(figsize=(COLUMN_WIDTH_IN, 3.2), layout="constrained")
        ax1, ax2 = fig.subplots(2, 1, sharex=True, sharey=True)
        xlabel = "position along the hallway axis [m]"
        plots.plot_mag_along_path(ax1, passes.position_first, mag[passes.first], "first pass",
                                  color=plots.OKABE_ITO["blue"], unit=unit, xlabel="", ylabel=False)
        plots.plot_mag_along_path(ax2, passes.position_second, mag[passes.second], "second pass",
                                  color=plots.OKABE_ITO["vermillion"], unit=unit, xlabel=xlabel, ylabel=False)
        for ax, label, steps in ((ax1, "(a) first pass", passes.first), (ax2, "(b) second pass", passes.second)):
            ax.set_title(f"{label}: steps {steps[0]}-{steps[-1]}", loc="left")
            if ax.get_legend() is not None:
                ax.get_legend().remove()
        fig.supylabel(plots.mag_axis_label(unit), fontsize=8)
        kind = "ground-truth" if rec.pose_kind == "ground_truth" else str(rec.pose_kind)
        info = _save(fig, folder, formats, "mag_two_passes", "Magnetic profile of two passes",
                     f"Planar magnetic magnitude sqrt(Bx^2 + By^2) against position along the hallway axis for two "
                     f"traversals of the same place in {name} ({kind} poses; as in the paper's Fig. 2): the anomaly "
                     "pattern repeats between passes.")
        return info, None
    return None, "magnetic-profile figure skipped: no recording with poses and magnetometer revisits a place"


def path_lengths(recordings: dict) -> dict[str, float]:
    """Length of each recording's pose path [m] (hijacks add nothing); recordings without poses left out."""
    out = {}
    for name, rec in recordings.items():
        s_m = getattr(rec, "s_m", None)          # a sweep profile carries its path already
        if s_m is not None and len(s_m) and np.isfinite(s_m[-1]):
            out[name] = float(s_m[-1])
        elif rec.pose is not None:
            s = path_distance(rec.pose[:, :2], rec.hijack)
            if s.size and np.isfinite(s[-1]):
                out[name] = float(s[-1])
    return out


FIGURE_WORKERS_ENV = "MAGSLAM_REPORT_WORKERS"
"""Environment variable: most processes that draw the report's figures (default: one per CPU core
this process may use, at most one per figure; 1 draws them in this process)."""


def _forked_job(job, conn) -> None:
    """Run one figure job in a forked child and send ``("ok", result)`` or ``("error", exception)``."""
    try:
        conn.send(("ok", job()))
    except BaseException as exc:                     # sent back whole: the parent raises it
        conn.send(("error", exc))
    finally:
        conn.close()


def figure_workers(jobs: int) -> int:
    """Processes for ``jobs`` figure jobs: :data:`FIGURE_WORKERS_ENV`, else the usable CPU cores,
    at most ``jobs``; 1 where processes cannot be forked or another thread of this process runs
    (a fork copies only this thread, and with it any lock another one holds: a child could wait
    on it for ever, and this process on the child); the figures are then drawn in turn."""
    if "fork" not in mp.get_all_start_methods() or threading.active_count() > 1:
        return 1
    text = os.environ.get(FIGURE_WORKERS_ENV, "").strip()
    if text:
        try:
            wanted = int(text)
        except ValueError:
            raise MagslamError(f"{FIGURE_WORKERS_ENV}={text!r}: expected a whole number of processes") from None
    else:
        try:
            wanted = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            wanted = os.cpu_count() or 1
    return max(1, min(int(wanted), jobs))


def _run_jobs(jobs: list, workers: int, order: list[int]) -> list:
    """Results of ``jobs`` (callables), in job order; with ``workers`` > 1 each in a forked child
    process, at most ``workers`` at a time, started in ``order`` (the dearest first, so that no
    process is left with two big ones at the end).

    A forked child inherits the loaded store, the figure data and the rc settings (nothing is
    imported again or pickled on the way in) and never touches a device: it only draws and writes
    its files, and sends back the small result. A job's exception is raised here.
    """
    if workers <= 1 or len(jobs) <= 1:
        return [job() for job in jobs]
    ctx = mp.get_context("fork")
    results: dict[int, tuple] = {}
    running: dict = {}                               # receiving end -> (job index, process)
    waiting = list(order)
    try:
        while waiting or running:
            while waiting and len(running) < workers:
                i = waiting.pop(0)
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_forked_job, args=(jobs[i], send), daemon=True)
                proc.start()
                send.close()
                running[recv] = (i, proc)
            for recv in mp.connection.wait(list(running)):
                i, proc = running.pop(recv)
                try:
                    results[i] = recv.recv()
                except EOFError:                     # the child died before it could answer
                    recv.close()
                    proc.join()                      # its exit code (a kill for memory: -9)
                    name = getattr(getattr(jobs[i], "func", jobs[i]), "__name__", str(i))   # partial(figure, ...)
                    results[i] = ("error", MagslamRuntimeError(
                        f"report: the process drawing figure {name!r} died (exit code {proc.exitcode}); run "
                        f"`magslam-warp report` again, with {FIGURE_WORKERS_ENV}=1 to draw in this process"))
                    continue
                recv.close()
                proc.join()
    finally:
        for recv, (_, proc) in running.items():
            proc.terminate()
            proc.join()
            recv.close()
    out = []
    for i in range(len(jobs)):
        status, value = results[i]
        if status == "error":
            raise value
        out.append(value)
    return out


SPLIT_BY_FORMAT = ("particles", "final_maps", "success", "mag_passes", "survival")
"""Figure jobs that may be split into a PNG and a PDF process when there are cores to spare, the
dearest first (the error curves are not: each part would read every curve file again)."""


def split_jobs(workers: int, jobs: int, candidates: list[int]) -> set[int]:
    """Which of ``jobs`` figure jobs to split into a PNG and a PDF process: the first of
    ``candidates`` (job indices, dearest first), one for each worker beyond ``jobs``; none when
    there are no more workers than jobs (the split draws the figure twice: more CPU time)."""
    return set(candidates[:max(0, workers - jobs)])


def warm_up_savers() -> None:
    """Write a small figure to PNG and PDF in memory once, before the figure processes are forked:
    the writers' modules, the font and the font-subsetting tables they load on first use are then
    inherited, where each process would otherwise load them again. Changes no output (the figures
    are the same files, tested)."""
    import io

    fig = Figure(figsize=(1.0, 1.0), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], label="a")
    ax.set_title("(a) 0.5 m")
    for fmt in SAVE_FORMATS:
        fig.savefig(io.BytesIO(), format=fmt, dpi=PNG_DPI)


def make_figures(store: Store, summary: Summary, folder, *, recordings: dict | None = None,
                 workers: int | None = None) -> tuple[list[FigureInfo], list[str]]:
    """Draw and write every figure the store has data for.

    The figures are independent, so they are drawn in parallel processes (forked, one per core
    by default, :func:`figure_workers`); each is the same file however it was drawn. With more
    workers than figures, the dearest figures' PNG and PDF are written by two processes
    (:func:`split_jobs`), and the writers are imported before the fork (:func:`warm_up_savers`).

    Args:
        store: The loaded store.
        summary: Its summary (:func:`magslam_warp.report.tables.summarize`).
        folder: Output folder for ``<name>.png`` / ``<name>.pdf``.
        recordings: name -> Recording for the path lengths and the magnetic-profile figure; None
            loads the store's recordings (:func:`magslam_warp.report.load.load_store_recordings`).
        workers: Processes drawing the figures (default :func:`figure_workers`; 1: this process).

    Returns:
        (written figures in report order, notes on skipped figures).
    """
    folder = Path(folder)
    notes: list[str] = []
    rec_notes: list[str] = []
    if recordings is None:
        recordings, rec_notes = load_store_recordings(store)
        notes += rec_notes
    dup = set(summary.setup.get("same_data") or {})
    items, fd_notes = load_figdata(store)
    pair = _figdata_pair(items, dup)

    # each job returns (figures, notes); figures and notes keep the order of the jobs
    def success(formats=SAVE_FORMATS):
        f = fig_success_by_hijack(summary, folder, path_lengths(recordings), formats=formats)
        return [f] if f else [], []

    def errors(formats=SAVE_FORMATS):
        f, note = fig_error_curves(store, summary, folder, formats=formats)
        return [f] if f else [], [note] if note else []

    def survival(formats=SAVE_FORMATS):
        f = fig_survival(summary, folder, formats=formats)
        return [f] if f else [], []

    def particles(formats=SAVE_FORMATS):
        if pair is None:
            return [], fd_notes + ["particle and final-map figures skipped: no figure data (figdata/*.npz)"]
        f = fig_particles(store, pair, folder, formats=formats)
        return ([f], fd_notes) if f else ([], fd_notes + ["particle figure skipped: the figure data holds no "
                                                          "particle snapshots"])

    def final_maps(formats=SAVE_FORMATS):
        return ([fig_final_maps(store, pair, folder, formats=formats)] if pair is not None else []), []

    def mag_passes(formats=SAVE_FORMATS):
        f, note = fig_mag_passes(recordings, folder, dup, formats=formats)
        return [f] if f else [], [note] if note and not rec_notes else []

    jobs = [success, errors, survival, particles, final_maps, mag_passes]
    dearest_first = [3, 1, 4, 0, 5, 2]
    workers = figure_workers(len(jobs) + len(SPLIT_BY_FORMAT)) if workers is None else int(workers)
    split = split_jobs(workers, len(jobs), [i for i in dearest_first if jobs[i].__name__ in SPLIT_BY_FORMAT])
    parts = [(i, fmts) for i in range(len(jobs)) for fmts in
             ([(f,) for f in SAVE_FORMATS] if i in split else [SAVE_FORMATS])]
    order = [k for i in dearest_first for k, (j, _) in enumerate(parts) if j == i]
    with paper_style():
        if workers > 1:
            warm_up_savers()
        done = _run_jobs([partial(jobs[i], fmts) for i, fmts in parts], workers, order)
    # the parts of a split job return the same figure and notes: keep the first
    results = [r for k, r in enumerate(done) if k == 0 or parts[k - 1][0] != parts[k][0]]
    figs = [f for fs, _ in results for f in fs]
    notes += [n for _, ns in results for n in ns]
    return figs, notes
