"""Report of a sweep: statistics, tables, figures and the md / html / tex / json / csv writers.

``write_report(store_dir)`` is the entry point; :mod:`stats` holds the pure statistics,
:mod:`tables` the aggregation of a results store, :mod:`plots` the Axes-taking plot functions
(also used by the ``run`` command), :mod:`figures` the report's figures, drawn at paper column
widths in the style of :mod:`style`, and :mod:`document` the one text rendered as Markdown, HTML
and LaTeX.
"""

from magslam_warp.report.load import Store, load_store
from magslam_warp.report.plots import plot_mag_along_path, plot_occupancy, plot_particles
from magslam_warp.report.tables import Summary, summarize
from magslam_warp.report.writers import FORMATS, ReportPaths, write_report

__all__ = ["FORMATS", "ReportPaths", "Store", "Summary", "load_store", "plot_mag_along_path",
           "plot_occupancy", "plot_particles", "summarize", "write_report"]
