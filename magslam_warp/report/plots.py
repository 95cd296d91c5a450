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
