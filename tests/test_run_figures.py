"""The `run` figures (Fig. 5-7) as drawn at the saved resolution: nothing clipped, no legend over a map,
trajectories broken at a hijack."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from magslam_warp.run.figures import MapPanel, ParticlePanel, _broken, figure_maps, figure_particles

DPI = 120          # what outputs.run saves the figures at


@dataclass(frozen=True)
class Grid:
    origin_x: float
    origin_y: float
    cell_size: float
    width: int
    height: int


def _corridor(length_m: float = 44.0, width_m: float = 2.5):
    """A long corridor like hallway-elevator's (46 m x 11 m mapped: the shape that clipped the labels)."""
    grid = Grid(-5.0, -5.0, 0.1, int((length_m + 10) / 0.1), int((width_m + 14) / 0.1))
    logodds = np.zeros((grid.height, grid.width))
    r0, c0 = 35, 40
    logodds[r0:r0 + int(width_m / 0.1), c0:c0 + int(length_m / 0.1)] = -2.0
    logodds[r0 - 1, c0:c0 + int(length_m / 0.1)] = 3.0
    logodds[r0 + 20:r0 + 100, c0 + 300:c0 + 330] = -2.0          # an elevator lobby up to y ~ 7.5 m
    traj = np.column_stack([np.linspace(0.0, length_m - 1, 80), np.zeros(80), np.zeros(80)])
    return grid, logodds, traj


def _drawn(fig):
    FigureCanvasAgg(fig)
    fig.set_dpi(DPI)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _assert_nothing_clipped_and_no_legend_on_a_map(fig):
    renderer = _drawn(fig)
    box = fig.bbox
    axes = [ax for ax in fig.axes if ax.axison]
    assert axes
    for ax in axes:
        for text in (ax.xaxis.label, ax.yaxis.label, ax.title):
            if text.get_text():
                ext = text.get_window_extent(renderer)
                assert box.x0 <= ext.x0 and ext.x1 <= box.x1 and box.y0 <= ext.y0 and ext.y1 <= box.y1, \
                    (text.get_text(), ext, box)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    assert legends, "the figure has a legend"
    for legend in legends:
        ext = legend.get_window_extent(renderer)
        assert box.y0 <= ext.y0 and ext.y1 <= box.y1
        for ax in axes:
            assert not ext.overlaps(ax.get_window_extent(renderer)), "a legend covers a map"


@pytest.mark.parametrize("count", [1, 2])
def test_map_figures_show_their_axis_labels_and_keep_the_legend_off_the_maps(count):
    grid, logodds, traj = _corridor()
    panels = [MapPanel(f"segment {k + 1} (steps 0-1784)", logodds, grid, trajectory=traj, reference=traj + 0.2)
              for k in range(count)]
    _assert_nothing_clipped_and_no_legend_on_a_map(
        figure_maps(panels, title="Each segment mapped on its own (paper Fig. 5)"))


def test_particle_figure_keeps_the_legend_off_the_maps():
    grid, logodds, _ = _corridor()
    rng = np.random.default_rng(0)
    particles = np.column_stack([rng.uniform(0, 43, 3000), rng.uniform(0, 2.4, 3000), rng.uniform(-3, 3, 3000)])
    particles[:300, 0], particles[:300, 1] = rng.uniform(30, 33, 300), rng.uniform(2, 7, 300)   # in the lobby
    columns = [[ParticlePanel(f"{mode}: iteration {it} after the hijack", logodds, grid, particles,
                              truth=np.array([11.0, 0.5, 0.0]), estimate=None if it == 0 else np.array([12.0, 0.6, 0.1]))
                for it in (0, 10, 40)] for mode in ("laser only", "laser + magnetic")]
    fig = figure_particles(columns, title="Particles after the hijack (paper Fig. 6)")
    _assert_nothing_clipped_and_no_legend_on_a_map(fig)
    [legend] = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["particles (3000)", "ground truth", "estimate"]


def test_trajectories_are_broken_at_a_hijack():
    traj = np.column_stack([np.arange(6.0), np.zeros(6), np.zeros(6)])
    traj[3:, 0] += 30.0
    out = _broken(traj, (3,))
    assert out.shape == (7, 3) and np.isnan(out[3]).all()
    np.testing.assert_array_equal(np.delete(out, 3, axis=0), traj)
    assert _broken(traj, ()) is traj and _broken(None, (3,)) is None
    grid, logodds, _ = _corridor()
    fig = figure_maps([MapPanel("final map", logodds, grid, trajectory=traj, reference=traj, breaks=(3,))])
    for line in fig.axes[0].get_lines():
        x = line.get_xdata()
        pieces = [p for p in np.split(x, np.flatnonzero(np.isnan(x))) if len(p)]
        assert len(pieces) == 2
        assert max(np.max(np.abs(np.diff(p[np.isfinite(p)]))) for p in pieces) == pytest.approx(1.0)
