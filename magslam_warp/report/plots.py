"""Plotting functions for maps, particles, magnetic profiles and sweep statistics.

Every function draws into a matplotlib ``Axes`` that the caller owns and returns it; none of them
creates a figure, shows a window or writes a file (see :mod:`magslam_warp.report.figures` for
that). Colors are fixed per filter mode (:data:`MODE_COLORS`) so that every figure of a report
uses the same color for the same mode.

Map conventions: a log-odds occupancy grid has shape (H, W); row ``r`` covers
y in [origin_y + r * cell_size, origin_y + (r + 1) * cell_size) [m] and column ``c`` covers x the
same way from ``origin_x`` (the engine's ``GridSpec``: origin is the corner of cell (0, 0)).
Positive log-odds means occupied. Occupied cells are drawn dark, free cells light, unknown
cells (log-odds 0) mid grey.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

# Okabe & Ito's colour-blind-safe palette (Okabe, Ito 2008; Wong, Nature Methods 8, 441, 2011).
OKABE_ITO = {"black": "#000000", "orange": "#E69F00", "sky_blue": "#56B4E9", "green": "#009E73",
             "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00", "purple": "#CC79A7"}
MODE_COLORS: dict[str, str] = {
    "laser": OKABE_ITO["vermillion"],       # laser only, the paper's failing case
    "laser+mag": OKABE_ITO["blue"],         # laser + magnetic anomalies
    "mag": OKABE_ITO["green"],              # magnetic only
}
# Marker and line style per mode as well, so that a greyscale print tells the modes apart.
MODE_MARKERS: dict[str, str] = {"laser": "s", "laser+mag": "o", "mag": "^"}
MODE_LINESTYLES: dict[str, str] = {"laser": "--", "laser+mag": "-", "mag": "-."}
MODE_LABELS: dict[str, str] = {"laser": "laser only", "laser+mag": "laser + magnetic", "mag": "magnetic only"}
PARTICLE_COLOR = OKABE_ITO["vermillion"]    # the paper's red dots
ESTIMATE_COLOR = OKABE_ITO["blue"]
REFERENCE_COLOR = OKABE_ITO["black"]
_FALLBACK_COLORS = (OKABE_ITO["orange"], OKABE_ITO["sky_blue"], OKABE_ITO["purple"], OKABE_ITO["yellow"])


def mode_color(mode: str) -> str:
    """The color used for a filter mode in every figure (a stable fallback for unknown modes)."""
    if mode in MODE_COLORS:
        return MODE_COLORS[mode]
    return _FALLBACK_COLORS[sum(map(ord, mode)) % len(_FALLBACK_COLORS)]


def mode_marker(mode: str) -> str:
    """The marker used for a filter mode."""
    return MODE_MARKERS.get(mode, "D")


def mode_linestyle(mode: str) -> str:
    """The line style used for a filter mode."""
    return MODE_LINESTYLES.get(mode, ":")


def mode_label(mode: str) -> str:
    """Legend text for a filter mode."""
    return MODE_LABELS.get(mode, mode)


def grid_extent(shape: tuple[int, int], grid) -> tuple[float, float, float, float]:
    """``imshow`` extent (left, right, bottom, top) [m] of an (H, W) grid with ``origin="lower"``.

    Args:
        shape: (H, W) of the grid.
        grid: Any object with ``origin_x``, ``origin_y`` and ``cell_size`` attributes [m].
    """
    h, w = int(shape[0]), int(shape[1])
    ox, oy, cs = float(grid.origin_x), float(grid.origin_y), float(grid.cell_size)
    return (ox, ox + w * cs, oy, oy + h * cs)


def occupancy_image(logodds: np.ndarray) -> np.ndarray:
    """Grey level per cell in [0, 1]: 1 - p(occupied), so free is white and occupied black."""
    lo = np.asarray(logodds, dtype=np.float64)
    img = 1.0 - 1.0 / (1.0 + np.exp(-np.clip(np.nan_to_num(lo), -30.0, 30.0)))
    return img


def crop_to_view(shape: tuple[int, int], grid, view) -> tuple[slice, slice, tuple[float, float, float, float]]:
    """The rows and columns of an (H, W) grid that a view (xmin, xmax, ymin, ymax) [m] shows, and
    their ``imshow`` extent.

    One more cell is kept on every side, so the cut image covers the view as the whole one does;
    an Axes limited to the view draws the same picture from far fewer cells (a 1568 x 1568 grid
    of which a hallway shows 2 %).

    Args:
        shape: (H, W) of the grid.
        grid: Object with ``origin_x``, ``origin_y``, ``cell_size`` [m].
        view: (xmin, xmax, ymin, ymax) [m], or None for the whole grid.

    Returns:
        (row slice, column slice, extent of those cells).
    """
    h, w = int(shape[0]), int(shape[1])
    ox, oy, cs = float(grid.origin_x), float(grid.origin_y), float(grid.cell_size)
    rows, cols = slice(0, h), slice(0, w)
    if view is not None and all(np.isfinite(v) for v in view):
        c0 = min(w, max(0, int(np.floor((view[0] - ox) / cs)) - 1))
        c1 = max(c0, min(w, int(np.ceil((view[1] - ox) / cs)) + 1))
        r0 = min(h, max(0, int(np.floor((view[2] - oy) / cs)) - 1))
        r1 = max(r0, min(h, int(np.ceil((view[3] - oy) / cs)) + 1))
        if c1 > c0 and r1 > r0:
            rows, cols = slice(r0, r1), slice(c0, c1)
    extent = (ox + cols.start * cs, ox + cols.stop * cs, oy + rows.start * cs, oy + rows.stop * cs)
    return rows, cols, extent


def _xy(points) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise ValueError(f"expected points of shape (n, 2) or (n, 3), got {arr.shape}")
    return arr


def known_extent(logodds: np.ndarray, grid, *, margin_m: float = 1.0, points: Sequence | None = None
                 ) -> tuple[float, float, float, float] | None:
    """Bounding box (xmin, xmax, ymin, ymax) [m] of the mapped cells (log-odds != 0) and ``points``.

    Args:
        logodds: Occupancy log-odds, shape (H, W).
        grid: Object with ``origin_x``, ``origin_y``, ``cell_size`` [m].
        margin_m: Added on every side [m].
        points: Extra (n, 2|3) arrays of positions to include (trajectories), NaN rows ignored.

    Returns:
        The box, or None when nothing is mapped and no point is given.
    """
    lo = np.asarray(logodds)
    cs = float(grid.cell_size)
    boxes = []
    rows, cols = np.nonzero(np.abs(np.nan_to_num(lo)) > 1e-6)
    if rows.size:
        boxes.append((grid.origin_x + cols.min() * cs, grid.origin_x + (cols.max() + 1) * cs,
                      grid.origin_y + rows.min() * cs, grid.origin_y + (rows.max() + 1) * cs))
    for pts in points or ():
        arr = np.asarray(pts, dtype=np.float64)
        if arr.ndim == 2 and arr.shape[1] >= 2:
            arr = arr[np.all(np.isfinite(arr[:, :2]), axis=1)]
            if len(arr):
                boxes.append((arr[:, 0].min(), arr[:, 0].max(), arr[:, 1].min(), arr[:, 1].max()))
    if not boxes:
        return None
    b = np.array(boxes, dtype=np.float64)
    return (float(b[:, 0].min() - margin_m), float(b[:, 1].max() + margin_m),
            float(b[:, 2].min() - margin_m), float(b[:, 3].max() + margin_m))


def plot_occupancy(ax, logodds: np.ndarray, grid, *, trajectory: np.ndarray | None = None,
                   reference: np.ndarray | None = None, title: str | None = None, legend: bool = True,
                   view: tuple[float, float, float, float] | None = None):
    """Draw a log-odds occupancy map with optional estimated and reference trajectories.

    Args:
        ax: The matplotlib Axes to draw into.
        logodds: Occupancy log-odds, shape (H, W); positive is occupied.
        grid: Object with ``origin_x``, ``origin_y`` [m] (corner of cell (0, 0)) and
            ``cell_size`` [m].
        trajectory: Estimated poses (x [m], y [m][, yaw]) in the map frame, shape (n, 2|3).
        reference: Reference / ground-truth poses in the same frame, shape (n, 2|3).
        title: Axes title.
        legend: Draw a legend of the trajectories.
        view: (xmin, xmax, ymin, ymax) [m] the caller limits the Axes to: only the cells it
            shows are drawn (:func:`crop_to_view`); None draws the whole grid.

    Returns:
        The Axes.
    """
    lo = np.asarray(logodds)
    if lo.ndim != 2:
        raise ValueError(f"logodds must be (H, W), got shape {lo.shape}")
    rows, cols, extent = crop_to_view(lo.shape, grid, view)
    ax.imshow(occupancy_image(lo[rows, cols]), cmap="gray", vmin=0.0, vmax=1.0, origin="lower",
              extent=extent, interpolation="nearest")
    handles = False
    if reference is not None and len(reference):
        ref = _xy(reference)
        ax.plot(ref[:, 0], ref[:, 1], color=REFERENCE_COLOR, lw=0.9, ls=(0, (3, 2)), label="reference")
        handles = True
    if trajectory is not None and len(trajectory):
        tr = _xy(trajectory)
        ax.plot(tr[:, 0], tr[:, 1], color=ESTIMATE_COLOR, lw=0.9, alpha=0.9, label="estimate")
        handles = True
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    if handles and legend:
        ax.legend(loc="best", fontsize="small", framealpha=0.8)
    return ax


def plot_particles(ax, logodds: np.ndarray, grid, particles: np.ndarray, *,
                   truth_pose: np.ndarray | None = None, estimate: np.ndarray | None = None,
                   title: str | None = None, color: str = PARTICLE_COLOR, max_points: int = 5000,
                   seed: int = 0, legend: bool = True, marker_size: float = 2.0, show_spread: bool = False,
                   view: tuple[float, float, float, float] | None = None):
    """Draw particles over the occupancy map (the paper's Fig. 6 panel).

    Args:
        ax: The matplotlib Axes to draw into.
        logodds: Occupancy log-odds, shape (H, W).
        grid: Object with ``origin_x``, ``origin_y``, ``cell_size`` [m].
        particles: Particle poses (x [m], y [m], yaw [rad]), shape (n, 3) (or (n, 2)).
        truth_pose: Ground-truth pose (x, y[, yaw]) in the map frame, marked with a star and,
            when yaw is given, a heading arrow.
        estimate: Filter estimate (x, y[, yaw]), marked with a cross.
        title: Axes title.
        color: Particle color (red, as in the paper).
        max_points: At most this many particles are drawn (a seeded random subset).
        seed: Seed of the subset choice.
        legend: Draw a legend.
        marker_size: Particle marker area [pt^2].
        show_spread: Write the RMS distance of the drawn particles from their mean [m] in a corner
            (a cloud collapsed to one spot is otherwise a single dot).
        view: The part of the map the caller will show (see :func:`plot_occupancy`).

    Returns:
        The Axes.
    """
    plot_occupancy(ax, logodds, grid, title=title, legend=False, view=view)
    pts = _xy(particles) if len(particles) else np.zeros((0, 2))
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
    ax.scatter(pts[:, 0], pts[:, 1], s=marker_size, c=color, marker="o", linewidths=0, alpha=0.55,
               label=f"particles ({len(particles)})", rasterized=True, zorder=4)
    span = grid_extent(np.shape(logodds), grid)
    arrow = 0.04 * max(span[1] - span[0], span[3] - span[2])
    if truth_pose is not None:
        t = np.asarray(truth_pose, dtype=np.float64).ravel()
        ax.plot(t[0], t[1], marker="*", ms=8, color=OKABE_ITO["yellow"], mec="black", mew=0.6, ls="none",
                label="ground truth", zorder=3)
        if t.size >= 3 and np.isfinite(t[2]):
            ax.annotate("", xy=(t[0] + arrow * np.cos(t[2]), t[1] + arrow * np.sin(t[2])),
                        xytext=(t[0], t[1]), arrowprops=dict(arrowstyle="->", color="black", lw=1.0))
    if estimate is not None:
        e = np.asarray(estimate, dtype=np.float64).ravel()
        # hollow, so that a collapsed particle cloud under it stays visible
        ax.plot(e[0], e[1], marker="o", ms=7, mew=1.0, mfc="none", mec=OKABE_ITO["sky_blue"], ls="none",
                label="estimate", zorder=5)
    if len(pts) and show_spread:
        centre = pts[:, :2].mean(axis=0)
        rms = float(np.sqrt(np.mean(np.sum((pts[:, :2] - centre) ** 2, axis=1))))
        ax.text(0.01, 0.03, f"spread {rms:.2g} m", transform=ax.transAxes, fontsize="x-small", ha="left",
                va="bottom", bbox=dict(boxstyle="square,pad=0.15", fc="white", ec="none", alpha=0.8), zorder=6)
    ax.set_xlim(span[0], span[1])
    ax.set_ylim(span[2], span[3])
    if legend:
        ax.legend(loc="upper right", fontsize="x-small", framealpha=0.8, markerscale=1.0)
    return ax


def plot_mag_along_path(ax, s_or_x: np.ndarray, magnitude: np.ndarray, label: str, *,
                        color: str | None = None, unit: str = "uT",
                        xlabel: str = "position along the hallway [m]", ylabel: bool = True):
    """Draw the planar magnetic magnitude sqrt(Bx^2 + By^2) against position (the paper's Fig. 2).

    Call once per pass; NaN readings are left as gaps.

    Args:
        ax: The matplotlib Axes to draw into.
        s_or_x: Position of each reading [m]: along-path distance or coordinate along the
            hallway axis, shape (n,).
        magnitude: Planar magnitude per reading in sensor units, shape (n,).
        label: Legend label of this pass (e.g. "pass 1").
        color: Line color (matplotlib cycle when None).
        unit: Magnetometer unit for the y label (``Recording.metadata["mag_unit"]``).
        xlabel: X axis label.
        ylabel: Label the y axis (False when the figure carries one shared label).

    Returns:
        The Axes.
    """
    x = np.asarray(s_or_x, dtype=np.float64).ravel()
    m = np.asarray(magnitude, dtype=np.float64).ravel()
    if x.shape != m.shape:
        raise ValueError(f"position and magnitude differ in length: {x.shape} vs {m.shape}")
    order = np.argsort(x, kind="stable")
    ax.plot(x[order], m[order], lw=0.9, label=label, **({"color": color} if color else {}))
    ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(mag_axis_label(unit))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return ax


def mag_axis_label(unit: str = "uT") -> str:
    """Axis label of the planar magnetic magnitude with its unit ("uT" is shown as µT)."""
    shown = "µT" if unit == "uT" else unit
    return f"planar magnitude √(Bx² + By²) [{shown}]"


def _offsets(count: int, spread: float) -> np.ndarray:
    return (np.arange(count) - (count - 1) / 2.0) * spread if count > 1 else np.zeros(1)


def plot_success_by_hijack(ax, rows: Sequence, *, title: str | None = None,
                           path_length_m: float | None = None, legend: bool = True):
    """Success rate per hijack point along the path, with Wilson 95% intervals, one series per mode.

    Points are not joined by lines: hijack points are separate experiments, not a curve. Modes
    at one point are dodged sideways by a small fixed fraction of the axis so that their
    intervals do not hide each other.

    Args:
        ax: The matplotlib Axes.
        rows: :class:`magslam_warp.report.tables.HijackRow` of one recording (any objects with
            ``mode``, ``hijack_index``, ``hijack_s_m``, ``success_rate``, ``ci_low``, ``ci_high``).
            Points are placed at ``hijack_s_m`` [m], or at the hijack index when it is unknown.
        title: Axes title.
        path_length_m: Length of the reference path [m]: the x axis then spans the whole path.
        legend: Draw a legend.

    Returns:
        The Axes.
    """
    rows = [r for r in rows if np.isfinite(r.success_rate)]
    modes = list(dict.fromkeys(r.mode for r in rows))
    use_s = bool(rows) and all(np.isfinite(r.hijack_s_m) for r in rows)
    xs = np.array([r.hijack_s_m if use_s else r.hijack_index for r in rows], dtype=np.float64)
    if use_s:
        hi = max(float(path_length_m or 0.0), float(xs.max()) if xs.size else 0.0)
        lo_x, hi_x = 0.0, hi if hi > 0 else 1.0
        pad = 0.03 * (hi_x - lo_x)
        lo_x, hi_x = lo_x - pad, hi_x + pad
    else:
        lo_x = float(xs.min()) - 0.5 if xs.size else -0.5
        hi_x = float(xs.max()) + 0.5 if xs.size else 0.5
    dodge = 0.012 * (hi_x - lo_x)
    for mode, dx in zip(modes, _offsets(len(modes), dodge)):
        sel = [r for r in rows if r.mode == mode]
        x = np.array([r.hijack_s_m if use_s else r.hijack_index for r in sel], dtype=np.float64) + dx
        y = np.array([r.success_rate for r in sel])
        err = np.array([[r.success_rate - r.ci_low for r in sel], [r.ci_high - r.success_rate for r in sel]])
        ax.errorbar(x, y, yerr=np.clip(err, 0, None), fmt=mode_marker(mode), ls="none", ms=4, elinewidth=0.9,
                    capsize=2.0, capthick=0.9, color=mode_color(mode), mec="black", mew=0.4,
                    label=mode_label(mode))
    ax.set_xlim(lo_x, hi_x)
    if not use_s:
        ax.set_xticks(sorted({int(r.hijack_index) for r in rows}))
    ax.set_xlabel("hijack location along the reference path [m]" if use_s else "hijack point index")
    ax.set_ylabel("loop-closure success rate")
    ax.set_ylim(-0.04, 1.04)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if modes and legend:
        ax.legend(loc="best", title="mean, 95% Wilson interval")
    return ax


def plot_error_curves(ax, bands: Mapping[str, tuple], *, threshold_m: float | None = None,
                      reloc_iterations: int | None = None, budget: float | None = None,
                      title: str | None = None, log_y: bool = True, legend: bool = True):
    """Position error against iterations after the hijack: median line and IQR band per mode.

    Args:
        ax: The matplotlib Axes.
        bands: mode -> (iteration, median, q25, q75[, count]) as from
            :func:`magslam_warp.report.stats.pointwise_band`.
        threshold_m: Relocalization threshold D [m], drawn as a dashed line.
        reloc_iterations: Iterations without map updates (K), drawn as a dotted vertical line.
        budget: Relocalization budget [iterations] (a hold must start by then), a dash-dot line.
        title: Axes title.
        log_y: Logarithmic error axis (errors span centimetres to tens of metres).
        legend: Draw a legend.

    Returns:
        The Axes.
    """
    for mode, band in bands.items():
        it, med, q25, q75 = (np.asarray(a, dtype=np.float64) for a in band[:4])
        if it.size == 0:
            continue
        color = mode_color(mode)
        ax.fill_between(it, q25, q75, color=color, alpha=0.22, lw=0)
        ax.plot(it, med, color=color, ls=mode_linestyle(mode), lw=1.3, label=f"{mode_label(mode)}",
                zorder=3 if mode_linestyle(mode) != "-" else 2)
    if threshold_m is not None:
        ax.axhline(threshold_m, color="black", ls="--", lw=0.7, label=f"D = {threshold_m:g} m")
    if reloc_iterations is not None:
        ax.axvline(reloc_iterations, color="0.4", ls=":", lw=0.9, label=f"K = {reloc_iterations:g}")
    if budget is not None:
        ax.axvline(budget, color="0.4", ls="-.", lw=0.8, label=f"budget = {budget:g}")
    if log_y:
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("iterations after the hijack")
    ax.set_ylabel("position error [m]")
    ax.grid(True, which="major", alpha=0.3)
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(loc="best")
    return ax


def plot_survival(ax, curves: Mapping[str, object], *, budget: float | None = None, title: str | None = None,
                  legend: bool = True):
    """Kaplan-Meier curves of the time to relocalization per mode, with Greenwood bands.

    Args:
        ax: The matplotlib Axes.
        curves: mode -> :class:`magslam_warp.report.stats.KaplanMeier`.
        budget: Relocalization budget [iterations], where never-relocalized runs are censored.
        title: Axes title.
        legend: Draw a legend.

    Returns:
        The Axes.
    """
    end = float(budget) if budget is not None else 0.0
    for km in curves.values():
        if km.time.size:
            end = max(end, float(km.time.max()))
        if km.censored_times.size:
            end = max(end, float(km.censored_times.max()))
    end = end or 1.0
    for mode, km in curves.items():
        color = mode_color(mode)
        t = np.concatenate([[0.0], km.time, [end]])
        s = np.concatenate([[1.0], km.survival, [km.survival[-1] if km.survival.size else 1.0]])
        lo = np.concatenate([[1.0], km.low, [km.low[-1] if km.low.size else 1.0]])
        hi = np.concatenate([[1.0], km.high, [km.high[-1] if km.high.size else 1.0]])
        ok = np.isfinite(lo) & np.isfinite(hi)
        ax.fill_between(t, np.where(ok, lo, s), np.where(ok, hi, s), step="post", color=color, alpha=0.2, lw=0)
        med = "" if not np.isfinite(km.median) else f", median {km.median:g}"
        # dashed series above solid ones, so that identical curves still show both
        ax.step(t, s, where="post", color=color, ls=mode_linestyle(mode), lw=1.3,
                zorder=3 if mode_linestyle(mode) != "-" else 2,
                label=f"{mode_label(mode)} (n = {km.n}, {km.event_count} relocalized{med})")
        if km.censored_times.size:
            cs = np.unique(km.censored_times)
            ax.plot(cs, km.at(cs), ls="none", marker="|", ms=7, mew=1.2, color=color)
    if budget is not None:
        ax.axvline(budget, color="0.4", ls="-.", lw=0.8, label=f"budget = {budget:g} (| censored)")
    ax.set_xlim(0, end * 1.02)
    ax.set_ylim(-0.02, 1.04)
    ax.set_xlabel("iterations after the hijack")
    ax.set_ylabel("fraction not yet relocalized")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(loc="best")
    return ax
