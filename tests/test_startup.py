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


def test_the_sweep_prefetches_the_report_modules_after_the_first_batch_only(monkeypatch):
    """ReportPrefetch (the sweep's progress callback): nothing before a batch is written (the
    planner may still fork), then the report's modules once, in another thread; never when disabled;
    an import error is left for the report to raise."""
    import threading

    from magslam_warp.cli import cmd_sweep

    calls = []
    monkeypatch.setattr(cmd_sweep.importlib, "import_module",
                        lambda name: calls.append((name, threading.current_thread().name)))
    off = cmd_sweep.ReportPrefetch(False)
    off(5, 10, tasks=(2, 3))
    off.join()
    assert off.thread is None and calls == []
    on = cmd_sweep.ReportPrefetch(True)
    on(0, 10, tasks=(0, 3))
    on(0, 10)
    assert on.thread is None
    on(4, 10, tasks=(1, 3))
    on(8, 10, tasks=(2, 3))
    on.join()
    assert [c[0] for c in calls] == list(cmd_sweep.REPORT_MODULES)
    assert {c[1] for c in calls} == {"magslam-report-imports"}

    def broken(name):
        calls.append(name)
        raise ImportError(name)

    calls.clear()
    monkeypatch.setattr(cmd_sweep.importlib, "import_module", broken)
    bad = cmd_sweep.ReportPrefetch(True)
    bad(1, 2, tasks=(1, 2))
    bad.join()
    assert calls == [cmd_sweep.REPORT_MODULES[0]]
