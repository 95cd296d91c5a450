"""Publication style of the report's figures: paper column widths, fonts, embedded PDF fonts.

Figure widths follow the common two-column robotics layouts (IEEE conference / RA-L):
:data:`COLUMN_WIDTH_IN` for a one-column figure, :data:`TEXT_WIDTH_IN` for one spanning both
columns, so that a figure is included at 100 % and its 8 pt text stays 8 pt in print.
:func:`paper_style` is an ``rc_context``: figures created and saved inside it get those font
sizes, TrueType (Type 42) fonts embedded in the PDF (no Type 3 bitmap fonts, which publishers
reject) and DejaVu Sans, which matplotlib ships, so every glyph (µ, √, ²) is embeddable.
Colours are the Okabe-Ito palette (:mod:`magslam_warp.report.plots`), safe for the common
colour-vision deficiencies, and every series also differs by marker or line style so that a
greyscale print still tells them apart.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import matplotlib

COLUMN_WIDTH_IN = 3.5
"""Width of a one-column figure [in] (IEEE: 3.5 in = 88.9 mm)."""
TEXT_WIDTH_IN = 7.16
"""Width of a figure spanning both columns [in] (IEEE: 7.16 in = 181.9 mm)."""
PNG_DPI = 300
"""Resolution of the PNG copies [dots per inch] (print quality at the figure's own size)."""

RC = {
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 6.5,
    "legend.title_fontsize": 6.5,
    "figure.titlesize": 9.0,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 3.0,
    "ytick.major.size": 3.0,
    "lines.linewidth": 1.2,
    "lines.markersize": 4.0,
    "grid.linewidth": 0.4,
    "legend.frameon": True,
    "legend.framealpha": 0.85,
    "legend.handlelength": 1.8,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "svg.fonttype": "none",
    "mathtext.fontset": "dejavusans",
    "savefig.dpi": PNG_DPI,
    "savefig.pad_inches": 0.02,
    "figure.constrained_layout.h_pad": 0.02,
    "figure.constrained_layout.w_pad": 0.02,
}


@contextlib.contextmanager
def paper_style() -> Iterator[None]:
    """Matplotlib settings for paper figures (create and save figures inside the block)."""
    with matplotlib.rc_context(RC):
        yield
