"""Start-up: the CLI and the sweep's modules import without Matplotlib (it is imported once a
report, a run's figures or a Foxglove magnetic layer is drawn), and the report package's names
still resolve. Imports run in a fresh interpreter, so that this process's modules do not count."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def _modules_after(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code + "\nimport json, sys\n"
                          "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
                          "('matplotlib', 'magslam_warp'))))"],
                         check=True, capture_output=True, text=True)
    names = json.loads(out.stdout.strip().splitlines()[-1])
    return {"matplotlib": [m for m in names if m.startswith("matplotlib")], "all": names}


def test_cli_and_sweep_import_without_matplotlib():
    got = _modules_after("import magslam_warp.cli.main, magslam_warp.sweep.runner, magslam_warp.report.tables")
    assert got["matplotlib"] == []
    assert "magslam_warp.cli.cmd_sweep" in got["all"] and "magslam_warp.report.tables" in got["all"]
    assert "magslam_warp.report.figures" not in got["all"]


def test_report_names_resolve_on_first_use():
    got = _modules_after("from magslam_warp.report import write_report, FORMATS, plot_particles, stats\n"
                         "assert callable(write_report) and FORMATS[0] == 'md' and callable(plot_particles)\n"
                         "assert stats.__name__ == 'magslam_warp.report.stats'")
    assert "matplotlib.figure" in got["matplotlib"] and "magslam_warp.report.writers" in got["all"]
    import magslam_warp.report as report

    assert set(report.__all__) <= set(dir(report))
    assert report.summarize is report.tables.summarize
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        report.nope                                          # noqa: B018
