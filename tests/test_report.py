"""The report: loading a store, the tables' numbers, the written files, figures and the CLI.

The store comes from tests/report_fixtures.py, whose docstring lays out the outcomes by hand; the
expected numbers below are derived from that design, not from running the report.
"""

from __future__ import annotations

import csv
import json
import math
import os
import threading
from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from magslam_warp.errors import MagslamError, MagslamRuntimeError
from magslam_warp.recording import Recording
from magslam_warp.report import load_store, summarize, write_report
from magslam_warp.report.figures import fig_mag_passes, make_figures
from magslam_warp.recording import path_distance as along_path
from magslam_warp.report.passes import find_repeat_passes
from magslam_warp.report.plots import plot_occupancy, plot_particles, plot_mag_along_path
from magslam_warp.report.stats import wilson_interval
from report_fixtures import BUDGET, hallway_map, write_fake_store

P_HALL_A = float(Fraction(2 * (1 + 13), 2 ** 13))        # McNemar b=1, c=12
P_POOLED = float(Fraction(2 * (1 + 19), 2 ** 19))        # McNemar b=1, c=18


@pytest.fixture(scope="module")
def store_dir(tmp_path_factory):
    return write_fake_store(tmp_path_factory.mktemp("store"), torn_tail=True)


@pytest.fixture(scope="module")
def report(store_dir):
    return write_report(store_dir)


# --- loading -----------------------------------------------------------------------------------
def test_load_store_ignores_torn_last_line(store_dir):
    store = load_store(store_dir)
    assert len(store.records) == 60
    assert any("torn last line" in n and ":61:" in n for n in store.notes)
    assert store.config["reloc_budget"] == BUDGET


def test_load_store_errors(tmp_path):
    with pytest.raises(MagslamError, match="no such results store"):
        load_store(tmp_path / "missing")
    with pytest.raises(MagslamError, match="no runs.jsonl"):
        load_store(tmp_path)
    (tmp_path / "runs.jsonl").write_text("")
    with pytest.raises(MagslamError, match="no run records"):
        load_store(tmp_path)
    good = json.dumps({"run_id": "r:s0:h0:laser", "recording": "r", "seed": 0, "mode": "laser",
                       "hijack_index": 0, "loop_closed": True})
    (tmp_path / "runs.jsonl").write_text(good + "\n{not json\n" + good + "\n")
    with pytest.raises(MagslamError, match=r"runs.jsonl:2: not a JSON object"):
        load_store(tmp_path)
    (tmp_path / "runs.jsonl").write_text(good + "\n" + json.dumps({"run_id": "x"}) + "\n")
    with pytest.raises(MagslamError, match=r"runs.jsonl:2: run record lacks recording, seed, mode, hijack_index"):
        load_store(tmp_path)


def test_duplicate_run_id_keeps_the_later_record(tmp_path):
    rec = {"run_id": "r:s0:h0:laser", "recording": "r", "seed": 0, "mode": "laser", "hijack_index": 0}
    (tmp_path / "runs.jsonl").write_text(json.dumps(dict(rec, loop_closed=False)) + "\n"
                                         + json.dumps(dict(rec, loop_closed=True)) + "\n")
    store = load_store(tmp_path)
    assert [r["loop_closed"] for r in store.records] == [True]
    assert any("recorded again" in n for n in store.notes)
    assert any("config.json: missing" in n for n in store.notes)



@pytest.mark.parametrize("key, value, message", [
    ("loop_closed", "x", r"loop_closed must be true, false or null, got 'x'"),
    ("loop_closed", 1, r"loop_closed must be true, false or null, got 1"),
    ("iterations_to_relocalize", {"w": 1}, r"iterations_to_relocalize must be an integer >= 0 or null"),
    ("iterations_to_relocalize", "x", r"iterations_to_relocalize must be an integer >= 0 or null"),
    ("iterations_to_relocalize", -3, r"iterations_to_relocalize must be an integer >= 0 or null"),
    ("reloc_budget", "x", r"reloc_budget must be a number or null"),
    ("ate_m", [1], r"ate_m must be a number or null"),
    ("hijack_s_m", True, r"hijack_s_m must be a number or null"),
])
def test_a_record_value_of_the_wrong_type_is_an_error_at_its_line(tmp_path, key, value, message):
    # A string verdict was counted as a success (bool('x')), a dict iteration count a traceback.
    rec = {"run_id": "r:s0:h0:laser", "recording": "r", "seed": 0, "mode": "laser", "hijack_index": 0,
           "loop_closed": True, "iterations_to_relocalize": 3, "reloc_budget": 10, "ate_m": 0.1}
    (tmp_path / "runs.jsonl").write_text(json.dumps(dict(rec, run_id="r:s1:h0:laser", seed=1)) + "\n"
                                         + json.dumps(dict(rec, **{key: value})) + "\n")
    with pytest.raises(MagslamError, match="runs.jsonl:2: run record " + message):
        load_store(tmp_path)

# --- tables ------------------------------------------------------------------------------------
def test_mode_rows_match_the_design(store_dir):
    s = summarize(load_store(store_dir))
    a_laser, a_mag = s.mode_row("hall-a", "laser"), s.mode_row("hall-a", "laser+mag")
    assert (a_laser.runs, a_laser.successes, a_laser.success_rate) == (20, 6, 0.3)
    assert (a_mag.successes, a_mag.success_rate) == (17, 0.85)
    assert (a_laser.ci_low, a_laser.ci_high) == pytest.approx(wilson_interval(6, 20))
    # laser+mag successes are j = 1..17, relocalizing after 10 + j = 11..27 iterations
    assert (a_mag.reloc_median, a_mag.reloc_q25, a_mag.reloc_q75) == (19.0, 15.0, 23.0)
    # KM: one event in 20 at each of 11..27; S first reaches 0.5 after the 10th, at 20
    assert a_mag.km_median == 20.0
    assert math.isnan(a_laser.km_median)          # only 6 of 20 relocalize
    assert a_mag.map_consistency_median == 0.95 and a_laser.map_consistency_median == 0.6
    pooled = s.mode_row("all", "laser+mag")
    assert (pooled.runs, pooled.successes) == (30, 25)
    km = s.survival[("hall-a", "laser")]
    assert km.n == 20 and km.event_count == 6 and np.all(km.censored_times == BUDGET)


def test_paired_rows_match_the_design(store_dir):
    s = summarize(load_store(store_dir))
    by = {p.recording: p for p in s.paired}
    a = by["hall-a"].comparison
    assert (a.n, a.both, a.b, a.c, a.neither) == (20, 5, 1, 12, 2)
    assert a.p_value == pytest.approx(P_HALL_A) and P_HALL_A == pytest.approx(0.00341796875)
    assert a.difference == pytest.approx(0.55) and a.low < 0.55 < a.high
    b = by["hall-b"].comparison
    assert (b.b, b.c, b.p_value) == (0, 6, pytest.approx(2 / 64))
    pooled = by["all"].comparison
    assert (pooled.n, pooled.b, pooled.c) == (30, 1, 18)
    assert pooled.p_value == pytest.approx(P_POOLED)


def test_hijack_breakdown(store_dir):
    s = summarize(load_store(store_dir))
    rows = {(h.recording, h.hijack_index, h.mode): h for h in s.hijacks}
    assert len(rows) == 8
    h = rows[("hall-a", 0, "laser")]
    assert (h.hijack_s_m, h.successes, h.evaluated) == (12.5, 3, 10)      # j = 0, 2, 4
    assert rows[("hall-a", 0, "laser+mag")].successes == 8                 # even j in 1..17
    assert rows[("hall-a", 1, "laser+mag")].successes == 9                 # odd j in 1..17
    assert rows[("hall-a", 1, "laser")].hijack_s_m == 31.0


def test_runs_without_a_verdict_are_left_out_of_rates(tmp_path):
    base = {"recording": "r", "seed": 0, "hijack_index": 0, "reloc_budget": 10}
    lines = [dict(base, run_id="r:s0:h0:laser", mode="laser", loop_closed=None, iterations_to_relocalize=None),
             dict(base, run_id="r:s1:h0:laser", mode="laser", seed=1, loop_closed=True, iterations_to_relocalize=4)]
    (tmp_path / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    s = summarize(load_store(tmp_path))
    row = s.mode_row("r", "laser")
    assert (row.runs, row.evaluated, row.successes, row.success_rate) == (2, 1, 1, 1.0)
    assert s.survival[("r", "laser")].n == 1
    assert any("no verdict" in n for n in s.notes)


# --- written report ----------------------------------------------------------------------------
def test_report_files_exist(report):
    out = report.out_dir
    for name in ("report.md", "report.html", "report.tex", "table.tex", "summary.json", "runs.csv",
                 "summary.csv", "paired.csv", "hijacks.csv"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    names = {p.name for p in report.figures}
    for fig in ("success_by_hijack", "error_curves", "survival", "particles", "final_maps"):
        assert {f"{fig}.png", f"{fig}.pdf"} <= names
    for p in report.figures:
        head = p.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if p.suffix == ".png" else head.startswith(b"%PDF")
        assert p.stat().st_size > 2000
    assert not list(out.rglob(".*.tmp"))


def test_summary_json_holds_the_numbers(report):
    data = json.loads((report.out_dir / "summary.json").read_text())
    rows = {(r["recording"], r["mode"]): r for r in data["modes"]}
    assert rows[("hall-a", "laser")]["success_rate"] == 0.3
    assert rows[("hall-a", "laser")]["km_median"] is None
    assert rows[("all", "laser+mag")]["successes"] == 25
    paired = {p["recording"]: p for p in data["paired"]}
    assert paired["hall-a"]["p_value"] == pytest.approx(P_HALL_A)
    assert (paired["all"]["b"], paired["all"]["c"]) == (1, 18)
    assert data["setup"]["thresholds"] == {"position_m": 0.5, "yaw_deg": 15.0, "hold_steps": 50}
    assert data["setup"]["reloc_budget"] == BUDGET and data["setup"]["runs"] == 60
    assert {f["name"] for f in data["figures"]} >= {"survival", "particles"}


def test_csv_files(report):
    with open(report.out_dir / "runs.csv", newline="") as fh:
        runs = list(csv.DictReader(fh))
    assert len(runs) == 60
    first = next(r for r in runs if r["run_id"] == "hall-a:s0:h0:laser")
    assert (first["loop_closed"], first["iterations_to_relocalize"], first["thresholds.position_m"]) == ("true", "30", "0.5")
    assert (first["hijack_x"], first["hijack_y"]) == ("12.5", "0.0")
    failed = next(r for r in runs if r["run_id"] == "hall-a:s0:h0:laser+mag")
    assert (failed["loop_closed"], failed["iterations_to_relocalize"]) == ("false", "")
    with open(report.out_dir / "summary.csv", newline="") as fh:
        summary = {(r["recording"], r["mode"]): r for r in csv.DictReader(fh)}
    assert float(summary[("hall-b", "laser+mag")]["success_rate"]) == 0.8
    assert summary[("hall-a", "laser")]["km_median"] == ""
    with open(report.out_dir / "paired.csv", newline="") as fh:
        paired = {r["recording"]: r for r in csv.DictReader(fh)}
    assert float(paired["hall-a"]["p_value"]) == pytest.approx(P_HALL_A)


def test_markdown_states_setup_and_results(report):
    md = (report.out_dir / "report.md").read_text()
    for text in ("D = 0.5 m", "A = 15 deg", "H = 50", "budget: a hold must start within 60 iterations", "K = 10", "plus a grace of 50",
                 "300 per run, 4000 after a hijack", "runs: 60", "seeds: 0–9 (10 seeds)", "Device: cpu (CPU);",
                 "software: magslam-warp 0.1.0, Warp 1.19.0, NumPy 2.4.6, Python 3.11.7, Matplotlib ",
                 "on Linux-test", "sha256 abababababab", "dropping the 100 steps after each injected hijack", "| hall-a | laser only | 20 | 6/20 | 30.0% | 14.5–51.9% |",
                 "| 85.0% |", "| 1 | 12 | 0.003418 |", "7.629e-05", "torn last line ignored",
                 "![Time to relocalization](figures/survival.png)"):
        assert text in md, text


def test_tex_and_html(report):
    tex = (report.out_dir / "report.tex").read_text()
    table = (report.out_dir / "table.tex").read_text()
    for t in (tex, table):
        assert r"\toprule" in t and r"\bottomrule" in t
        assert r"hall-a & laser only & 20 & 6/20 & 30.0\% & 14.5--51.9\%" in t
        assert "0.003418" in t
    assert tex.startswith(r"\documentclass") and tex.rstrip().endswith(r"\end{document}")
    assert r"\includegraphics" in tex and "figures/survival.pdf" in tex
    assert r"\documentclass" not in table
    assert all(ord(ch) < 128 for ch in tex), "LaTeX output must be ASCII after escaping"
    html = (report.out_dir / "report.html").read_text()
    assert "<style>" in html and html.count('src="data:image/png;base64,') == 5
    assert 'src="http' not in html and 'href="http' not in html and "<link" not in html
    assert "0.003418" in html and "30.0%" in html


def test_formats_subset_and_out_dir(store_dir, tmp_path):
    paths = write_report(store_dir, tmp_path / "r", formats="json,csv")
    assert paths.markdown is None and paths.figures == []
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [
        "hijacks.csv", "paired.csv", "runs.csv", "summary.csv", "summary.json"]
    with pytest.raises(MagslamError, match="unknown format"):
        write_report(store_dir, tmp_path / "r", formats="md,docx")


def test_store_without_curves_figdata_or_config(tmp_path):
    root = write_fake_store(tmp_path / "bare", curves=False, figdata=False, config=False)
    paths = write_report(root, formats="md")
    md = paths.markdown.read_text()
    assert "error-curve figure skipped" in md and "no figure data" in md and "config.json: missing" in md
    assert {p.stem for p in paths.figures} == {"success_by_hijack", "survival"}
    assert "| 30.0% |" in md


# --- figures -----------------------------------------------------------------------------------
def _revisiting_recording(n_leg: int = 101) -> tuple[Recording, np.ndarray]:
    """x 0 -> 20 at y = 0, up to y = 4, back to x = 0, down, then x 0 -> 10 at y = 0 again."""
    legs = [np.c_[np.linspace(0, 20, n_leg), np.zeros(n_leg)],
            np.c_[np.full(21, 20.0), np.linspace(0, 4, 21)],
            np.c_[np.linspace(20, 0, n_leg), np.full(n_leg, 4.0)],
            np.c_[np.zeros(21), np.linspace(4, 0, 21)],
            np.c_[np.linspace(0, 10, 51), np.zeros(51)]]
    xy = np.concatenate(legs)
    n = len(xy)
    field = 30 + 8 * np.sin(xy[:, 0] * 1.3) + 3 * np.cos(xy[:, 1] * 2.0)   # depends on place only
    rec = Recording(time=np.arange(n) * 0.1, ranges=np.ones((n, 2)), beam_angles=[-0.1, 0.1], range_min=0.0,
                    range_max=10.0, no_return=10.0, control=np.c_[np.full(n, 0.1), np.zeros((n, 2))],
                    mag=np.c_[field, np.zeros(n), np.zeros(n)], pose=np.c_[xy, np.zeros(n)],
                    pose_kind="ground_truth", metadata={"mag_unit": "uT"})
    return rec, xy


def test_find_repeat_passes_on_a_revisit():
    rec, xy = _revisiting_recording()
    passes = find_repeat_passes(rec.pose, rec.hijack)
    assert passes is not None
    second_start = 101 + 21 + 101 + 21
    # the corner of the last turn comes within 0.5 m of the start: up to 3 steps early
    assert second_start - 3 <= passes.second[0] <= second_start and passes.second[-1] == len(xy) - 1
    assert np.all(passes.first < 101)                        # on the first leg
    assert xy[passes.first, 0].max() == pytest.approx(10.0, abs=0.5)
    # the shared axis is the hallway (x) axis: positions differ from x by one constant offset
    # (up to 1 cm: the three corner steps tilt the fitted axis very slightly)
    assert np.ptp(passes.position_first - xy[passes.first, 0]) < 0.01
    assert np.ptp(passes.position_second - xy[passes.second, 0]) < 0.01
    # the field depends on place only, so the two profiles agree at equal positions
    mag = rec.mag_planar
    on_leg = passes.second >= second_start                   # the corner steps are off the hallway line
    interp = np.interp(passes.position_second[on_leg], passes.position_first, mag[passes.first])
    np.testing.assert_allclose(interp, mag[passes.second[on_leg]], atol=0.05)


def test_find_repeat_passes_none_without_revisit():
    xy = np.c_[np.linspace(0, 30, 300), np.zeros(300)]
    assert find_repeat_passes(np.c_[xy, np.zeros(300)]) is None
    np.testing.assert_allclose(along_path(xy)[-1], 30.0)
    hij = np.zeros(300, bool)
    hij[150] = True
    assert along_path(xy, hij)[-1] == pytest.approx(30.0 - 30.0 / 299)


def test_mag_two_passes_figure(tmp_path):
    rec, _ = _revisiting_recording()
    info, note = fig_mag_passes({"loop": rec}, tmp_path)
    assert note is None and info.png.stat().st_size > 2000 and info.pdf.read_bytes().startswith(b"%PDF")
    info, note = fig_mag_passes({"loop": rec.select(np.arange(101))}, tmp_path)
    assert info is None and "no recording" in note


def test_make_figures_with_given_recordings(tmp_path):
    store = load_store(write_fake_store(tmp_path / "s", figdata=False))
    rec, _ = _revisiting_recording()
    figs, notes = make_figures(store, summarize(store), tmp_path / "f", recordings={"loop": rec})
    assert [f.name for f in figs] == ["success_by_hijack", "error_curves", "survival", "mag_two_passes"]
    assert notes == ["particle and final-map figures skipped: no figure data (figdata/*.npz)"]


def test_figures_drawn_in_parallel_processes_are_the_files_drawn_in_turn(tmp_path, monkeypatch):
    """make_figures forks one process per figure job: the same figures, notes and PNG bytes as in
    this process; a bad MAGSLAM_REPORT_WORKERS is a clear error."""
    from magslam_warp.report.figures import FIGURE_WORKERS_ENV, figure_workers

    store = load_store(write_fake_store(tmp_path / "s"))
    rec, _ = _revisiting_recording()
    out = {}
    for workers in (1, 3):
        out[workers] = make_figures(store, summarize(store), tmp_path / f"f{workers}", recordings={"loop": rec},
                                    workers=workers)
    (figs1, notes1), (figs3, notes3) = out[1], out[3]
    assert [f.name for f in figs1] == [f.name for f in figs3] and notes1 == notes3
    assert len(figs1) == 6
    for a, b in zip(figs1, figs3):
        assert a.png.read_bytes() == b.png.read_bytes()
        assert a.png.parent == tmp_path / "f1" and b.png.parent == tmp_path / "f3"
    from magslam_warp.report.figures import _run_jobs

    assert _run_jobs([lambda k=k: k * k for k in range(5)], 2, [4, 3, 2, 1, 0]) == [0, 1, 4, 9, 16]

    def broken():
        raise MagslamError("figure data: bad")

    with pytest.raises(MagslamError, match="figure data: bad"):
        _run_jobs([lambda: 1, broken, lambda: 3], 2, [0, 1, 2])

    def killed():
        os._exit(9)                                   # as the OOM killer leaves a figure process

    with pytest.raises(MagslamRuntimeError, match=r"figure 'killed' died \(exit code 9\)"):
        _run_jobs([lambda: 1, killed, lambda: 3], 2, [0, 1, 2])
    monkeypatch.setenv(FIGURE_WORKERS_ENV, "2")
    assert figure_workers(6) == 2 and figure_workers(1) == 1
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)          # e.g. a cluster client's thread
    other.start()
    try:
        assert figure_workers(6) == 1                   # no fork beside another thread
    finally:
        stop.set()
        other.join()
    assert figure_workers(6) == 2
    monkeypatch.setenv(FIGURE_WORKERS_ENV, "two")
    with pytest.raises(MagslamError, match=FIGURE_WORKERS_ENV):
        figure_workers(6)


def _pdf_without_date(path) -> bytes:
    import re

    return re.sub(rb"/CreationDate \(D:[^)]*\)", b"", path.read_bytes())


def test_figures_split_into_png_and_pdf_processes_are_the_files_drawn_in_turn(tmp_path):
    """With more workers than figures, the dearest figures' PNG and PDF are written by two forked
    processes: every PNG byte for byte and every PDF but its creation date equal to the files one
    process writes (the PDF's layout is first put where the PNG's draw leaves it)."""
    from magslam_warp.report.figures import SPLIT_BY_FORMAT, split_jobs

    assert split_jobs(2, 6, [3, 4, 0]) == set() and split_jobs(6, 6, [3, 4, 0]) == set()
    assert split_jobs(8, 6, [3, 4, 0]) == {3, 4} and split_jobs(16, 6, [3, 4, 0]) == {3, 4, 0}
    store = load_store(write_fake_store(tmp_path / "s"))
    rec, _ = _revisiting_recording()
    out = {w: make_figures(store, summarize(store), tmp_path / f"f{w}", recordings={"loop": rec}, workers=w)
           for w in (1, 6 + len(SPLIT_BY_FORMAT))}
    (figs1, notes1), (figs_n, notes_n) = out.values()
    assert [f.name for f in figs1] == [f.name for f in figs_n] and notes1 == notes_n and len(figs1) == 6
    for a, b in zip(figs1, figs_n):
        assert (a.title, a.caption, a.wide) == (b.title, b.caption, b.wide)
        assert a.png.read_bytes() == b.png.read_bytes(), a.name
        assert _pdf_without_date(a.pdf) == _pdf_without_date(b.pdf), a.name
        assert b.pdf.parent == tmp_path / f"f{6 + len(SPLIT_BY_FORMAT)}"


def test_a_pdf_written_alone_needs_the_png_layout_first(tmp_path):
    """The reason for the layout pass: without it, a PDF written first is not the PDF written after
    the PNG (constrained layout starts from the last draw's positions); with it, it is."""
    from magslam_warp.report import figures as F
    from magslam_warp.report.style import paper_style

    store = load_store(write_fake_store(tmp_path / "s"))
    items, _ = F.load_figdata(store)
    pair = F._figdata_pair(items)
    with paper_style():
        both = F.fig_particles(store, pair, tmp_path / "both")
        alone = F.fig_particles(store, pair, tmp_path / "alone", formats=("pdf",))
        assert not alone.png.exists()
        assert _pdf_without_date(both.pdf) == _pdf_without_date(alone.pdf)
        original = F._layout_as_after_png
        try:
            F._layout_as_after_png = lambda fig: None
            bare = F.fig_particles(store, pair, tmp_path / "bare", formats=("pdf",))
        finally:
            F._layout_as_after_png = original
    assert _pdf_without_date(bare.pdf) != _pdf_without_date(both.pdf)


def test_shared_plot_functions():
    grid = SimpleNamespace(origin_x=-1.0, origin_y=-2.0, cell_size=0.1)
    lo = hallway_map()
    fig = Figure()
    ax = fig.add_subplot()
    plot_occupancy(ax, lo, grid, trajectory=np.c_[np.arange(5.0), np.zeros(5)], reference=np.zeros((3, 3)))
    assert ax.images[0].get_extent() == pytest.approx([-1.0, 19.0, -2.0, 2.0])
    img = ax.images[0].get_array()
    assert img[0, 50] < 0.1 and img[20, 50] > 0.8          # wall dark, free space light
    assert len(ax.lines) == 2
    ax2 = fig.add_subplot()
    pts = np.random.default_rng(0).uniform([-1, -2, 0], [19, 2, 1], (7000, 3))
    plot_particles(ax2, lo, grid, pts, truth_pose=(3.0, 0.0, 0.5), max_points=5000)
    assert ax2.collections[0].get_offsets().shape == (5000, 2)
    ax3 = fig.add_subplot()
    plot_mag_along_path(ax3, np.array([3.0, 1.0, 2.0]), np.array([30.0, 10.0, 20.0]), "pass 1")
    np.testing.assert_array_equal(ax3.lines[0].get_xdata(), [1, 2, 3])
    np.testing.assert_array_equal(ax3.lines[0].get_ydata(), [10, 20, 30])
    assert "µT" in ax3.get_ylabel()
    with pytest.raises(ValueError):
        plot_mag_along_path(ax3, np.arange(3), np.arange(4), "bad")


def _rendered(logodds, grid, view, *, cut: bool) -> np.ndarray:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(3.0, 2.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plot_occupancy(ax, logodds, grid, view=view if cut else None)
    ax.set_xlim(view[0], view[1])
    ax.set_ylim(view[2], view[3])
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


@pytest.mark.parametrize("view", [(2.05, 9.3, -1.4, 1.55), (-3.0, 25.0, -5.0, 5.0), (0.0, 0.35, -0.2, 0.1)])
def test_a_map_drawn_for_a_view_shows_the_same_pixels_from_the_cells_in_view(view):
    """plot_occupancy(view=...) cuts the image to the cells the view shows (plus one on every
    side): the picture inside Axes limited to that view is the same, pixel for pixel."""
    from magslam_warp.report.plots import crop_to_view

    grid = SimpleNamespace(origin_x=-1.0, origin_y=-2.0, cell_size=0.1)
    lo = hallway_map() + np.random.default_rng(1).normal(0.0, 2.0, hallway_map().shape)
    np.testing.assert_array_equal(_rendered(lo, grid, view, cut=True), _rendered(lo, grid, view, cut=False))
    rows, cols, extent = crop_to_view(lo.shape, grid, view)
    assert extent[0] <= view[0] or cols.start == 0
    assert extent[1] >= view[1] or cols.stop == lo.shape[1]
    assert extent[2] <= view[2] or rows.start == 0
    assert extent[3] >= view[3] or rows.stop == lo.shape[0]
    assert (rows.stop - rows.start) * 0.1 <= view[3] - view[2] + 0.4 + 1e-9
    assert crop_to_view(lo.shape, grid, None)[:2] == (slice(0, lo.shape[0]), slice(0, lo.shape[1]))


# --- CLI ---------------------------------------------------------------------------------------
def test_cli_report(store_dir, tmp_path):
    from typer.testing import CliRunner

    from magslam_warp.cli.main import app

    runner = CliRunner()
    res = runner.invoke(app, ["report", str(store_dir), "--formats", "json,csv", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "McNemar p = 0.003418" in res.output and "log-rank p = " in res.output
    assert (tmp_path / "o" / "summary.json").is_file() and (tmp_path / "o" / "runs.csv").is_file()
    assert not (tmp_path / "o" / "report.md").exists() and not (tmp_path / "o" / "figures").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["report", str(empty)])
    assert res.exit_code == 2
    assert "not a results store" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["report", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "no such results store" in res.output
    res = runner.invoke(app, ["report", str(store_dir), "--formats", "docx"])
    assert res.exit_code == 2 and "unknown format" in res.output


def test_a_huge_record_value_is_cut_short_in_the_message(tmp_path):
    rec = {"run_id": "r:s0:h0:laser", "recording": "r", "seed": "9" * 100_000, "mode": "laser", "hijack_index": 0}
    (tmp_path / "runs.jsonl").write_text(json.dumps(rec) + "\n")
    with pytest.raises(MagslamError, match=r"runs.jsonl:1: run record seed must be an integer") as caught:
        load_store(tmp_path)
    assert len(str(caught.value)) < 200


def test_hijack_table_shows_how_solvable_each_point_is(tmp_path):
    from magslam_warp.report.writers import hijack_table

    root = write_fake_store(tmp_path / "s")
    cfg = json.loads((root / "config.json").read_text())
    first = cfg["recordings"][0]
    first["hijack_points"] = [{"index": 0, "kind": "injected", "step": 300, "entry": 200, "gap": 100,
                               "score": {"mapped_fraction": 0.97, "mag_coverage": 0.0, "ambiguous": True,
                                         "period_m": 4.9}}]
    (root / "config.json").write_text(json.dumps(cfg))
    table = hijack_table(summarize(load_store(root)))
    assert "Scan mapped" in table.header and "Ambiguous (period)" in table.header
    rows = [r for r in table.rows if r[0] == first["name"] and r[1] == "0"]
    assert rows and all(r[3:6] == ("97.0%", "0.0%", "yes (4.9 m)") for r in rows)
    others = [r for r in table.rows if r[0] != first["name"]]
    assert others and all(r[3:6] == ("–", "–", "–") for r in others)


def test_a_curve_path_outside_the_store_is_never_read(tmp_path):
    import os

    from magslam_warp.report.load import Store, load_curve

    root = tmp_path / "store"
    (root / "curves").mkdir(parents=True)
    arrays = {"iteration": np.arange(3), "position_error_m": np.ones(3)}
    np.savez(root / "curves" / "a.npz", **arrays)
    np.savez(tmp_path / "outside.npz", **arrays)
    os.mkfifo(root / "curves" / "fifo.npz")
    store = Store(path=root, config={}, records=[], notes=[])
    assert load_curve(store, {"curve": "curves/a.npz"})["position_error_m"].tolist() == [1.0, 1.0, 1.0]
    for bad in ("../outside.npz", str(tmp_path / "outside.npz"), "curves/../../outside.npz", "curves/fifo.npz",
                "curves", 7, ["curves/a.npz"]):
        assert load_curve(store, {"curve": bad}) is None
