"""Report of a sweep: statistics, tables, figures and the md / html / tex / json / csv writers.

``write_report(store_dir)`` is the entry point; :mod:`stats` holds the pure statistics,
:mod:`tables` the aggregation of a results store, :mod:`plots` the Axes-taking plot functions
(also used by the ``run`` command), :mod:`figures` the report's figures, drawn at paper column
widths in the style of :mod:`style`, and :mod:`document` the one text rendered as Markdown, HTML
and LaTeX.

The names below are imported on first use (PEP 562), so that importing a submodule without
figures (:mod:`tables`, which the sweep's evaluation uses) does not import Matplotlib, which
takes ~0.5 s and is needed only once the report is drawn.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "FORMATS": "writers", "ReportPaths": "writers", "write_report": "writers",
    "Store": "load", "load_store": "load",
    "plot_mag_along_path": "plots", "plot_occupancy": "plots", "plot_particles": "plots",
    "Summary": "tables", "summarize": "tables",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import the submodule that defines ``name`` (first use only: it is then a module global)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
