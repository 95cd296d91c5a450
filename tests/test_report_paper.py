"""The report as a paper needs it: figure sizes and fonts, LaTeX that compiles, the log-rank test,
the same recording in two formats pooled once, and one-line errors on a corrupt store.

The fake store (tests/report_fixtures.py) lays out every outcome by hand; expected numbers are
derived from that design.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess

import numpy as np
import pytest

from magslam_warp.recording import Recording
from magslam_warp.report import load_store, summarize, write_report
from magslam_warp.report import stats
from magslam_warp.report.document import Figure, Table, render_tex_figure, render_tex_table, tex_escape
from magslam_warp.report.load import same_data
from magslam_warp.report.style import COLUMN_WIDTH_IN, PNG_DPI, TEXT_WIDTH_IN
from report_fixtures import BUDGET, DESIGN, write_fake_store


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    return write_report(write_fake_store(tmp_path_factory.mktemp("paper")))


# --- log-rank ------------------------------------------------------------------------------------
def _design_times(recording: str, mode: str) -> tuple[list[float], list[bool]]:
    """Times to relocalize of the design: 10 + j (laser+mag) or 30 + j (laser), else censored."""
    times, events = [], []
    for seed in range(DESIGN[recording]["seeds"]):
        for hidx in (0, 1):
            j = seed * 2 + hidx
            ok = j in DESIGN[recording][mode]
            times.append(float((10 + j if mode == "laser+mag" else 30 + j) if ok else BUDGET))
            events.append(ok)
    return times, events


def test_paired_rows_carry_the_logrank_test_of_the_same_pairs(report):
    by = {p.recording: p for p in report.summary.paired}
    for rec in DESIGN:
        chi2, p = stats.logrank_test(*_design_times(rec, "laser"), *_design_times(rec, "laser+mag"))
        assert by[rec].logrank_chi2 == pytest.approx(chi2) and by[rec].logrank_p == pytest.approx(p)
    # hall-a: 17/20 relocalize after 11..27 iterations against 6/20 after 30..35: clearly different
    assert by["hall-a"].logrank_p < 1e-4
    data = json.loads((report.out_dir / "summary.json").read_text())
    paired = {r["recording"]: r for r in data["paired"]}
    assert paired["hall-a"]["logrank_p"] == pytest.approx(by["hall-a"].logrank_p)
    md = (report.out_dir / "report.md").read_text()
    assert "Log-rank p" in md and f"log-rank p = {by['all'].logrank_p:.4g}" in md


# --- the same recording in two formats -----------------------------------------------------------
def _recording(n: int = 40, *, mag_offset: float = 0.0, dt: float = 0.1) -> Recording:
    rng = np.random.default_rng(3)
    return Recording(time=np.arange(n) * dt, ranges=rng.uniform(0.5, 5.0, (n, 3)), beam_angles=[-0.5, 0.0, 0.5],
                     range_min=0.0, range_max=10.0, no_return=10.0, control=np.c_[np.full(n, dt), np.zeros((n, 2))],
                     mag=rng.normal(20.0, 2.0, (n, 3)) + mag_offset, metadata={"mag_unit": "uT"})


def test_same_data_groups_recordings_by_sensor_data():
    a, b = _recording(), _recording(dt=0.1000001)          # same scans and field, time stamps differ
    other = _recording(mag_offset=0.5)
    assert same_data({"r-mcap": a, "r-txt": b, "s": other}) == {"r-txt": "r-mcap"}
    assert same_data({"x": a, "y": other}) == {}


def test_pooled_rows_count_a_duplicated_recording_once(tmp_path):
    store = load_store(write_fake_store(tmp_path, curves=False, figdata=False))
    plain = summarize(store)
    dedup = summarize(store, same_as={"hall-b": "hall-a"})
    # per-recording rows are unchanged
    assert dedup.mode_row("hall-b", "laser").successes == plain.mode_row("hall-b", "laser").successes == 2
    # only two recordings, one a copy: no pooled rows at all
    assert dedup.mode_row("all", "laser") is None and plain.mode_row("all", "laser").runs == 30
    assert not any(p.recording == "all" for p in dedup.paired)
    assert dedup.setup["same_data"] == {"hall-b": "hall-a"} and dedup.setup["pooled_recordings"] == ["hall-a"]
    assert any("hall-b holds the same magnetometer stream as hall-a" in n for n in dedup.notes)
    # unknown names are ignored
    assert summarize(store, same_as={"nope": "hall-a"}).mode_row("all", "laser").runs == 30


def test_write_report_detects_the_duplicate_from_the_recordings(tmp_path):
    root = write_fake_store(tmp_path, curves=False, figdata=False)
    paths = write_report(root, formats="json", recordings={"hall-a": _recording(), "hall-b": _recording()})
    data = json.loads(paths.json.read_text())
    assert data["setup"]["same_data"] == {"hall-b": "hall-a"}
    assert not any(r["recording"] == "all" for r in data["modes"])


# --- figures -------------------------------------------------------------------------------------
def _pdf_width_in(pdf: bytes) -> float:
    box = re.search(rb"/MediaBox\s*\[\s*([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*\]", pdf)
    return (float(box.group(3)) - float(box.group(1))) / 72.0


def _png_size(png: bytes) -> tuple[int, int]:
    assert png[12:16] == b"IHDR"
    return struct.unpack(">II", png[16:24])


def test_figures_have_paper_widths_and_embedded_truetype_fonts(report):
    widths = {}
    for path in report.figures:
        data = path.read_bytes()
        if path.suffix == ".pdf":
            width = _pdf_width_in(data)
            widths[path.stem] = width
            assert b"/FontFile2" in data, f"{path.name}: fonts not embedded as TrueType"
            assert b"/Type3" not in data, f"{path.name}: Type 3 fonts"
        else:
            w, h = _png_size(data)
            assert h > 0
            widths.setdefault(path.stem + ".png", w)
    for stem, width in widths.items():
        if stem.endswith(".png"):
            pdf_width = widths[stem[:-4]]
            assert widths[stem] == pytest.approx(pdf_width * PNG_DPI, abs=2), stem
        else:
            assert min(abs(width - COLUMN_WIDTH_IN), abs(width - TEXT_WIDTH_IN)) < 0.01, (stem, width)
    assert widths["error_curves"] == pytest.approx(COLUMN_WIDTH_IN, abs=0.01)
    assert widths["particles"] == pytest.approx(TEXT_WIDTH_IN, abs=0.01)


def test_html_embeds_every_figure_and_markdown_links_them(report):
    html = (report.out_dir / "report.html").read_text()
    pngs = [p for p in report.figures if p.suffix == ".png"]
    assert html.count('src="data:image/png;base64,') == len(pngs) >= 5
    assert "figures/" not in re.sub(r"<figcaption>.*?</figcaption>", "", html)   # no file references
    md = (report.out_dir / "report.md").read_text()
    for p in pngs:
        assert f"(figures/{p.name})" in md


# --- LaTeX ---------------------------------------------------------------------------------------
def test_tex_escape_typesets_numbers():
    assert tex_escape("-65.8 to +65.8 pp") == "$-$65.8 to $+$65.8 pp"
    assert tex_escape("p = 7.629e-05") == r"p = $7.629\times10^{-5}$"
    assert tex_escape("-3.2e-10, 1e+03") == r"$-3.2\times10^{-10}$, $1\times10^{3}$"
    assert tex_escape("hallway-elevator 6/20 steps 468-1304") == "hallway-elevator 6/20 steps 468-1304"
    assert tex_escape("a_b 50% #1 ~") == r"a\_b 50\% \#1 \textasciitilde{}"
    assert tex_escape("/data/x") == r"/\allowbreak{}data/\allowbreak{}x"


def test_tex_table_groups_rows_and_spans_both_columns():
    t = Table(caption="c", header=("Rec", "Mode", "n"), rows=(("a", "x", "1"), ("a", "y", "2"), ("b", "x", "3")),
              align="llr", label="tab:t", group_first=True)
    tex = render_tex_table(t)
    assert tex.startswith(r"\begin{table*}") and tex.rstrip().endswith(r"\end{table*}")
    body = tex.split(r"\midrule")[1].split(r"\bottomrule")[0].strip().splitlines()
    assert body == [r"a & x & 1 \\", r" & y & 2 \\", r"\addlinespace", r"b & x & 3 \\"]
    assert r"\resizebox" not in tex and r"\label{tab:t}" in tex
    assert render_tex_table(t, star=False).startswith(r"\begin{table}[!htbp]")
    narrow = render_tex_figure(Figure("t", "cap 5%", "f.png", "f.pdf"), label="fig:f")
    wide = render_tex_figure(Figure("t", "cap", "g.png", "g.pdf", wide=True))
    assert narrow.startswith(r"\begin{figure}") and r"\includegraphics{f.pdf}" in narrow and "cap 5\\%" in narrow
    assert wide.startswith(r"\begin{figure*}")


def test_table_tex_and_figures_tex(report):
    table = (report.out_dir / "table.tex").read_text()
    assert table.count(r"\begin{table*}") == 3 and table.count(r"\begin{tabular}") == 3
    assert r"\toprule" in table and r"\addlinespace" in table
    assert r"hall-a & laser only & 20 & 6/20 & 30.0\% & 14.5--51.9\%" in table
    assert r" & laser + magnetic & 20 & 17/20 & 85.0\%" in table          # recording printed once
    assert "D = 0.5 m, A = 15 deg, held for H = 50 iterations, starting within 60 iterations" in table
    figs = (report.out_dir / "figures.tex").read_text()
    assert r"\begin{figure*}[tbp]" in figs and r"\includegraphics{figures/particles.pdf}" in figs
    assert r"\begin{figure}[tbp]" in figs and r"\includegraphics{figures/survival.pdf}" in figs


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_latex_outputs_compile(report, tmp_path):
    out = report.out_dir
    (out / "paper.tex").write_text("\n".join([
        r"\documentclass[twocolumn]{article}", r"\usepackage{booktabs}", r"\usepackage{graphicx}",
        r"\begin{document}", r"\input{table.tex}", r"\input{figures.tex}", r"\end{document}"]))
    for name in ("report.tex", "paper.tex"):
        res = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "-output-directory",
                              str(tmp_path), name], cwd=out, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout[-2000:]
        assert (tmp_path / name.replace(".tex", ".pdf")).stat().st_size > 10000


# --- JSON and bad stores -------------------------------------------------------------------------
def test_summary_json_is_strict_json(report):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    data = json.loads((report.out_dir / "summary.json").read_text(), parse_constant=refuse)
    captions = {f["name"]: f["caption"] for f in data["figures"]}
    # the fixture stores the map at the hijack: the particles are drawn over it, and the caption says so
    assert "over the map built before the hijack (hall-a, seed 0, hijack 0" in captions["particles"]
    # design: j = 0 is a laser-only success (30 + j iterations) and a laser+mag failure
    assert "laser only: closed after 30 iterations; laser + magnetic: not closed" in captions["particles"]
    assert data["setup"]["device"] == {"requested": "cpu", "name": "cpu (CPU)"}
    assert data["setup"]["reloc_grace_steps"] == 50


@pytest.mark.parametrize("damage, message", [
    (lambda root: (root / "config.json").write_text("{not json"), r"config.json:.*malformed JSON"),
    (lambda root: (root / "runs.jsonl").write_text(
        json.dumps({"run_id": "r", "recording": "r", "seed": "one", "mode": "laser", "hijack_index": 0}) + "\n"),
     r"runs.jsonl:1:.*seed must be an integer"),
    (lambda root: (root / "runs.jsonl").write_text(
        json.dumps({"run_id": "r", "recording": "", "seed": 0, "mode": "laser", "hijack_index": 0}) + "\n"),
     r"runs.jsonl:1:.*recording must be a non-empty string"),
])
def test_cli_report_on_a_corrupt_store_exits_2_with_one_line(tmp_path, damage, message):
    from typer.testing import CliRunner

    from magslam_warp.cli.main import app

    root = write_fake_store(tmp_path / "s", curves=False, figdata=False)
    damage(root)
    res = CliRunner().invoke(app, ["report", str(root), "--formats", "json"])
    assert res.exit_code == 2
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and re.search(message, lines[0]) and "Traceback" not in res.output
    assert not (root / "report" / "summary.json").exists()


# --- a store whose recordings are elsewhere ------------------------------------------------------
def _write_profile(root, name: str, mag: np.ndarray, xy: np.ndarray) -> None:
    from magslam_warp.recording import path_distance as along_path

    folder = root / "figdata" / "mag_profile"
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / f"{name}.npz", step=np.arange(len(xy)), s_m=along_path(xy), mag_planar=mag, xy=xy,
             hijack=np.zeros(len(xy), bool))
    index = root / "figdata" / "index.json"
    data = json.loads(index.read_text()) if index.exists() else {}
    data[f"mag_profile/{name}.npz"] = {"kind": "mag_profile", "mag_unit": "uT", "recording": name}
    index.write_text(json.dumps(data))


def test_report_uses_the_sweeps_profiles_when_recordings_are_missing(tmp_path):
    root = write_fake_store(tmp_path, curves=False, figdata=False)
    # out along y = 0 to x = 20, across, and back along y = 0.2: the place is passed twice
    xy = np.concatenate([np.c_[np.linspace(0, 20, 201), np.zeros(201)],
                         np.c_[np.full(5, 20.0), np.linspace(0.0, 0.2, 5)],
                         np.c_[np.linspace(20, 0, 201), np.full(201, 0.2)]])
    field = 20 + 3 * np.sin(xy[:, 0])
    _write_profile(root, "hall-a", field, xy)
    _write_profile(root, "hall-b", field.copy(), xy)          # the same data: one recording, two files
    paths = write_report(root, formats="md,json")
    names = {p.stem for p in paths.figures}
    assert "mag_two_passes" in names
    data = json.loads(paths.json.read_text())
    assert data["setup"]["same_data"] == {"hall-b": "hall-a"}
    assert data["setup"]["path_length_m"]["hall-a"] == pytest.approx(40.2, abs=1e-6)
    md = paths.markdown.read_text()
    assert "come from the sweep's figdata/mag_profile" in md and "datasets/hall-a.txt not found" not in md


def test_trajectories_are_not_drawn_across_the_hijack():
    from magslam_warp.report.figures import _break_at

    poses = np.arange(12.0).reshape(4, 3)
    broken = _break_at(poses, 2)
    assert broken.shape == (5, 3) and np.all(np.isnan(broken[2]))
    np.testing.assert_array_equal(broken[[0, 1, 3, 4]], poses)
    assert _break_at(poses, None) is poses and _break_at(poses, 0) is poses and _break_at(None, 2) is None
