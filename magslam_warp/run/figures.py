"""Figures of one `run`, like the paper's: maps per segment (Fig. 5), particles after the hijack
(Fig. 6) and the final maps side by side (Fig. 7).

Each figure has one legend, below its panels, so that no legend hides part of a map, and is sized
from its maps' extent plus the room the titles and axis labels take, so that none is clipped.
Trajectories are drawn broken at each hijack (``MapPanel.breaks``): the robot was carried, and a
line from where it was taken to where it was put down would cross the map.

Each function returns a matplotlib ``Figure`` (no pyplot, no window); the caller saves it with
:func:`magslam_warp.atomic.atomic_savefig`. Panels are drawn with :mod:`magslam_warp.report.plots`
and cropped to the mapped part of the grid (the engine's grid carries a margin of a max range
around the dead-reckoned path, mostly unknown).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure

from magslam_warp.report import plots


@dataclass(frozen=True)
class MapPanel:
    """One map panel: a log-odds grid with optional trajectories (x, y[, yaw]) in its frame."""

    title: str
    logodds: np.ndarray
    grid: object
    trajectory: np.ndarray | None = None
    reference: np.ndarray | None = None
    breaks: tuple[int, ...] = ()
    """Indices into the trajectories where a new piece starts (the entries after a hijack)."""


@dataclass(frozen=True)
class ParticlePanel:
    """One Fig. 6 panel: particles (n, 3) over a map, with the true pose and the estimate."""

    title: str
    logodds: np.ndarray
    grid: object
    particles: np.ndarray
    truth: np.ndarray | None = None
    estimate: np.ndarray | None = None


def known_bounds(logodds: np.ndarray, grid, *, margin_m: float = 1.0,
                 points: Sequence[np.ndarray] = ()) -> tuple[float, float, float, float] | None:
    """(x0, x1, y0, y1) [m] around the known cells (log-odds != 0) and the given points."""
    rows, cols = np.nonzero(np.nan_to_num(np.asarray(logodds)) != 0)
    xs, ys = [], []
    if rows.size:
        cs, ox, oy = float(grid.cell_size), float(grid.origin_x), float(grid.origin_y)
        xs += [ox + cols.min() * cs, ox + (cols.max() + 1) * cs]
        ys += [oy + rows.min() * cs, oy + (rows.max() + 1) * cs]
    for p in points:
        p = np.asarray(p, dtype=np.float64).reshape(-1, np.shape(p)[-1] if np.ndim(p) else 1)
        ok = np.all(np.isfinite(p[:, :2]), axis=1)
        if ok.any():
            xs += [p[ok, 0].min(), p[ok, 0].max()]
            ys += [p[ok, 1].min(), p[ok, 1].max()]
    if not xs:
        return None
    return (min(xs) - margin_m, max(xs) + margin_m, min(ys) - margin_m, max(ys) + margin_m)


def _crop(ax, bounds) -> None:
    if bounds is not None:
        ax.set_xlim(bounds[0], bounds[1])
        ax.set_ylim(bounds[2], bounds[3])


# Room [in] around a map panel's axes for its title above and the x tick labels and label below
# (height), and for the y tick labels and label on the left (width), at matplotlib's default
# font sizes; and for a figure's suptitle. A figure sized without them clips its x-axis labels.
_PANEL_DECOR_H_IN = 1.0
_PANEL_DECOR_W_IN = 0.9
_SUPTITLE_H_IN = 0.45
_LEGEND_H_IN = 0.4


def _broken(points: np.ndarray | None, breaks: Sequence[int]) -> np.ndarray | None:
    """Poses with a NaN row before each break, so that a line plot leaves a gap there."""
    if points is None or not len(breaks):
        return points
    points = np.asarray(points, dtype=np.float64)
    cuts = sorted(int(b) for b in breaks if 0 < int(b) < len(points))
    return np.insert(points, cuts, np.nan, axis=0) if cuts else points


def _figure_legend(fig: Figure, axes) -> None:
    """One legend of every labelled artist of the axes, below the panels (outside every map)."""
    by_label, labels = {}, {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            key = label.split(" (")[0]         # "particles (3000)": one entry, with the count if all agree
            by_label.setdefault(key, handle)
            labels.setdefault(key, set()).add(label)
    names = [next(iter(labels[k])) if len(labels[k]) == 1 else k for k in by_label]
    if by_label:
        legend = fig.legend(list(by_label.values()), names, loc="outside lower center",
                            ncols=len(by_label), fontsize="small", frameon=False)
        for handle in legend.legend_handles:
            if isinstance(handle, PathCollection):       # a particle dot of 2 pt^2 is invisible there
                handle.set_sizes([16.0])


def _panel_size(bounds, width: float = 6.0) -> tuple[float, float]:
    """(width, height) [in] of one map panel: equal-aspect axes of the bounds plus its decorations."""
    if bounds is None:
        return width, width * 0.6
    aspect = (bounds[3] - bounds[2]) / max(bounds[1] - bounds[0], 1e-9)
    axes_w = width - _PANEL_DECOR_W_IN
    return width, float(np.clip(axes_w * aspect, 1.0, 2.0 * width)) + _PANEL_DECOR_H_IN


def _union(bounds: list) -> tuple | None:
    bounds = [b for b in bounds if b is not None]
    if not bounds:
        return None
    return (min(b[0] for b in bounds), max(b[1] for b in bounds),
            min(b[2] for b in bounds), max(b[3] for b in bounds))


def figure_maps(panels: Sequence[MapPanel], *, title: str | None = None, columns: int | None = None) -> Figure:
    """Map panels in a row (Fig. 5: one per segment; Fig. 7: one per mode; or a single map).

    Panels share one view (the union of their mapped areas) so that a displaced duplicate of a
    place is visible at the same scale.
    """
    columns = columns or len(panels)
    rows = -(-len(panels) // columns)
    bounds = _union([known_bounds(p.logodds, p.grid, points=[x for x in (p.trajectory, p.reference)
                                                              if x is not None]) for p in panels])
    w, h = _panel_size(bounds)
    fig = Figure(figsize=(w * columns, h * rows + _LEGEND_H_IN + (_SUPTITLE_H_IN if title else 0.0)),
                 layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    for ax, panel in zip(axes.ravel(), panels):
        plots.plot_occupancy(ax, panel.logodds, panel.grid, trajectory=_broken(panel.trajectory, panel.breaks),
                             reference=_broken(panel.reference, panel.breaks), title=panel.title, legend=False)
        _crop(ax, bounds)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax in axes.ravel()[len(panels):]:
        ax.set_axis_off()
    _figure_legend(fig, axes.ravel()[:len(panels)])
    if title:
        fig.suptitle(title)
    return fig


def figure_particles(columns: Sequence[Sequence[ParticlePanel]], *, title: str | None = None) -> Figure:
    """Fig. 6: one column per mode, one row per iteration after the hijack.

    Args:
        columns: ``columns[c][r]`` is the panel of mode ``c`` at the ``r``-th iteration shown.
        title: Figure title.
    """
    ncol = len(columns)
    nrow = max(len(c) for c in columns)
    bounds = _union([known_bounds(p.logodds, p.grid, margin_m=0.5) for c in columns for p in c])
    w, h = _panel_size(bounds, width=5.5)
    fig = Figure(figsize=(w * ncol, h * nrow + _LEGEND_H_IN + (_SUPTITLE_H_IN if title else 0.0)),
                 layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    for c, column in enumerate(columns):
        for r in range(nrow):
            ax = axes[r, c]
            if r >= len(column):
                ax.set_axis_off()
                continue
            p = column[r]
            plots.plot_particles(ax, p.logodds, p.grid, p.particles, truth_pose=p.truth,
                                 estimate=p.estimate, title=p.title, legend=False)
            _crop(ax, bounds)
    _figure_legend(fig, [ax for ax in axes.ravel() if ax.axison])
    if title:
        fig.suptitle(title)
    return fig
