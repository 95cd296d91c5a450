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

MODE_COLORS: dict[str, str] = {
    "laser": "#d62728",        # red: laser only, the paper's failing case
    "laser+mag": "#1f77b4",    # blue: laser + magnetic anomalies
    "mag": "#2ca02c",          # green: magnetic only
}
MODE_LABELS: dict[str, str] = {"laser": "laser only", "laser+mag": "laser + magnetic", "mag": "magnetic only"}
_FALLBACK_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def mode_color(mode: str) -> str:
    """The color used for a filter mode in every figure (a stable fallback for unknown modes)."""
    if mode in MODE_COLORS:
        return MODE_COLORS[mode]
    return _FALLBACK_COLORS[sum(map(ord, mode)) % len(_FALLBACK_COLORS)]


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


def _xy(points) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise ValueError(f"expected points of shape (n, 2) or (n, 3), got {arr.shape}")
    return arr


def plot_occupancy(ax, logodds: np.ndarray, grid, *, trajectory: np.ndarray | None = None,
                   reference: np.ndarray | None = None, title: str | None = None):
    """Draw a log-odds occupancy map with optional estimated and reference trajectories.

    Args:
        ax: The matplotlib Axes to draw into.
        logodds: Occupancy log-odds, shape (H, W); positive is occupied.
        grid: Object with ``origin_x``, ``origin_y`` [m] (corner of cell (0, 0)) and
            ``cell_size`` [m].
        trajectory: Estimated poses (x [m], y [m][, yaw]) in the map frame, shape (n, 2|3).
        reference: Reference / ground-truth poses in the same frame, shape (n, 2|3).
        title: Axes title.

    Returns:
        The Axes.
    """
    lo = np.asarray(logodds)
    if lo.ndim != 2:
        raise ValueError(f"logodds must be (H, W), got shape {lo.shape}")
    ax.imshow(occupancy_image(lo), cmap="gray", vmin=0.0, vmax=1.0, origin="lower",
              extent=grid_extent(lo.shape, grid), interpolation="nearest")
    handles = False
    if reference is not None and len(reference):
        ref = _xy(reference)
        ax.plot(ref[:, 0], ref[:, 1], color="#2ca02c", lw=1.0, ls="--", label="reference")
        handles = True
    if trajectory is not None and len(trajectory):
        tr = _xy(trajectory)
        ax.plot(tr[:, 0], tr[:, 1], color="#ff7f0e", lw=1.0, label="estimate")
        handles = True
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    if handles:
        ax.legend(loc="best", fontsize="small", framealpha=0.8)
    return ax


def plot_particles(ax, logodds: np.ndarray, grid, particles: np.ndarray, *,
                   truth_pose: np.ndarray | None = None, estimate: np.ndarray | None = None,
                   title: str | None = None, color: str = "#d62728", max_points: int = 5000,
                   seed: int = 0):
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

    Returns:
        The Axes.
    """
    plot_occupancy(ax, logodds, grid, title=title)
    pts = _xy(particles) if len(particles) else np.zeros((0, 2))
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
    ax.scatter(pts[:, 0], pts[:, 1], s=1.5, c=color, marker=".", linewidths=0, alpha=0.6,
               label=f"particles ({len(particles)})", rasterized=True)
    span = grid_extent(np.shape(logodds), grid)
    arrow = 0.04 * max(span[1] - span[0], span[3] - span[2])
    if truth_pose is not None:
        t = np.asarray(truth_pose, dtype=np.float64).ravel()
        ax.plot(t[0], t[1], marker="*", ms=11, color="#ffd700", mec="black", mew=0.8, ls="none",
                label="ground truth")
        if t.size >= 3 and np.isfinite(t[2]):
            ax.annotate("", xy=(t[0] + arrow * np.cos(t[2]), t[1] + arrow * np.sin(t[2])),
                        xytext=(t[0], t[1]), arrowprops=dict(arrowstyle="->", color="black", lw=1.0))
    if estimate is not None:
        e = np.asarray(estimate, dtype=np.float64).ravel()
        ax.plot(e[0], e[1], marker="x", ms=8, mew=2, color="#00bcd4", ls="none", label="estimate")
    ax.set_xlim(span[0], span[1])
    ax.set_ylim(span[2], span[3])
    ax.legend(loc="upper right", fontsize="x-small", framealpha=0.8, markerscale=1.0)
    return ax


def plot_mag_along_path(ax, s_or_x: np.ndarray, magnitude: np.ndarray, label: str, *,
                        color: str | None = None, unit: str = "uT",
                        xlabel: str = "position along the hallway [m]"):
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

    Returns:
        The Axes.
    """
    x = np.asarray(s_or_x, dtype=np.float64).ravel()
    m = np.asarray(magnitude, dtype=np.float64).ravel()
    if x.shape != m.shape:
        raise ValueError(f"position and magnitude differ in length: {x.shape} vs {m.shape}")
    order = np.argsort(x, kind="stable")
    ax.plot(x[order], m[order], lw=1.2, label=label, **({"color": color} if color else {}))
    ax.set_xlabel(xlabel)
    shown = "µT" if unit == "uT" else unit
    ax.set_ylabel(f"planar magnitude √(Bx² + By²) [{shown}]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return ax


def _offsets(count: int, spread: float) -> np.ndarray:
    return (np.arange(count) - (count - 1) / 2.0) * spread if count > 1 else np.zeros(1)


def plot_success_by_hijack(ax, rows: Sequence, *, title: str | None = None):
    """Success rate per hijack point along the path, with Wilson 95% intervals, one series per mode.

    Args:
        ax: The matplotlib Axes.
        rows: :class:`magslam_warp.report.tables.HijackRow` of one recording (any objects with
            ``mode``, ``hijack_index``, ``hijack_s_m``, ``success_rate``, ``ci_low``, ``ci_high``).
            Points are placed at ``hijack_s_m`` [m], or at the hijack index when it is unknown.
        title: Axes title.

    Returns:
        The Axes.
    """
    rows = [r for r in rows if np.isfinite(r.success_rate)]
    modes = list(dict.fromkeys(r.mode for r in rows))
    use_s = bool(rows) and all(np.isfinite(r.hijack_s_m) for r in rows)
    xs = np.array([r.hijack_s_m if use_s else r.hijack_index for r in rows], dtype=np.float64)
    span = float(np.ptp(xs)) if xs.size > 1 else 1.0
    for mode, dx in zip(modes, _offsets(len(modes), 0.012 * max(span, 1.0))):
        sel = [r for r in rows if r.mode == mode]
        x = np.array([r.hijack_s_m if use_s else r.hijack_index for r in sel], dtype=np.float64) + dx
        y = np.array([r.success_rate for r in sel])
        err = np.array([[r.success_rate - r.ci_low for r in sel], [r.ci_high - r.success_rate for r in sel]])
        ax.errorbar(x, y, yerr=np.clip(err, 0, None), fmt="o-", ms=5, lw=1.2, capsize=3,
                    color=mode_color(mode), label=mode_label(mode))
    ax.set_xlabel("hijack location: distance along the reference path [m]" if use_s else "hijack point index")
    ax.set_ylabel("loop-closure success rate")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if modes:
        ax.legend(loc="best", fontsize="small", title="95% Wilson interval", title_fontsize="x-small")
    return ax


def plot_error_curves(ax, bands: Mapping[str, tuple], *, threshold_m: float | None = None,
                      reloc_iterations: int | None = None, title: str | None = None, log_y: bool = True):
    """Position error against iterations after the hijack: median line and IQR band per mode.

    Args:
        ax: The matplotlib Axes.
        bands: mode -> (iteration, median, q25, q75[, count]) as from
            :func:`magslam_warp.report.stats.pointwise_band`.
        threshold_m: Relocalization threshold D [m], drawn as a dashed line.
        reloc_iterations: Iterations without map updates (K), drawn as a dotted vertical line.
        title: Axes title.
        log_y: Logarithmic error axis (errors span centimetres to tens of metres).

    Returns:
        The Axes.
    """
    for mode, band in bands.items():
        it, med, q25, q75 = (np.asarray(a, dtype=np.float64) for a in band[:4])
        if it.size == 0:
            continue
        color = mode_color(mode)
        ax.fill_between(it, q25, q75, color=color, alpha=0.2, lw=0, step=None)
        ax.plot(it, med, color=color, lw=1.6, label=f"{mode_label(mode)} (median, IQR band)")
    if threshold_m is not None:
        ax.axhline(threshold_m, color="black", ls="--", lw=0.9, label=f"threshold D = {threshold_m:g} m")
    if reloc_iterations is not None:
        ax.axvline(reloc_iterations, color="gray", ls=":", lw=1.0, label=f"map updates resume (K = {reloc_iterations})")
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel("iterations after the hijack")
    ax.set_ylabel("position error [m]")
    ax.grid(True, which="both", alpha=0.25)
    if title:
        ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_survival(ax, curves: Mapping[str, object], *, budget: float | None = None, title: str | None = None):
    """Kaplan-Meier curves of the time to relocalization per mode, with Greenwood bands.

    Args:
        ax: The matplotlib Axes.
        curves: mode -> :class:`magslam_warp.report.stats.KaplanMeier`.
        budget: Relocalization budget [iterations], where never-relocalized runs are censored.
        title: Axes title.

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
        ax.fill_between(t, np.where(ok, lo, s), np.where(ok, hi, s), step="post", color=color, alpha=0.18, lw=0)
        med = "" if not np.isfinite(km.median) else f", median {km.median:g}"
        ax.step(t, s, where="post", color=color, lw=1.6, label=f"{mode_label(mode)} (n = {km.n}{med})")
        if km.censored_times.size:
            cs = np.unique(km.censored_times)
            ax.plot(cs, km.at(cs), ls="none", marker="|", ms=9, mew=1.5, color=color)
    if budget is not None:
        ax.axvline(budget, color="gray", ls=":", lw=1.0, label=f"budget ({budget:g}, censored: |)")
    ax.set_xlim(0, end * 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("iterations after the hijack")
    ax.set_ylabel("fraction of runs not yet relocalized")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    return ax
