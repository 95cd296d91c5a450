"""Figures of one `run`, like the paper's: maps per segment (Fig. 5), particles after the hijack
(Fig. 6) and the final maps side by side (Fig. 7).

Each function returns a matplotlib ``Figure`` (no pyplot, no window); the caller saves it with
:func:`magslam_warp.atomic.atomic_savefig`. Panels are drawn with :mod:`magslam_warp.report.plots`
and cropped to the mapped part of the grid (the engine's grid carries a margin of a max range
around the dead-reckoned path, mostly unknown).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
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


def _panel_size(bounds, width: float = 6.0) -> tuple[float, float]:
    if bounds is None:
        return width, width * 0.6
    aspect = (bounds[3] - bounds[2]) / max(bounds[1] - bounds[0], 1e-9)
    return width, float(np.clip(width * aspect, 1.6, 2.0 * width)) + 0.6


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
    fig = Figure(figsize=(w * columns, h * rows), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    for ax, panel in zip(axes.ravel(), panels):
        plots.plot_occupancy(ax, panel.logodds, panel.grid, trajectory=panel.trajectory,
                             reference=panel.reference, title=panel.title)
        _crop(ax, bounds)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax in axes.ravel()[len(panels):]:
        ax.set_axis_off()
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
    fig = Figure(figsize=(w * ncol, h * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    for c, column in enumerate(columns):
        for r in range(nrow):
            ax = axes[r, c]
            if r >= len(column):
                ax.set_axis_off()
                continue
            p = column[r]
            plots.plot_particles(ax, p.logodds, p.grid, p.particles, truth_pose=p.truth,
                                 estimate=p.estimate, title=p.title)
            _crop(ax, bounds)
    if title:
        fig.suptitle(title)
    return fig
