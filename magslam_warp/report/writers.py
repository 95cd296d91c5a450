"""Writing the report of a results store: Markdown, HTML, LaTeX, JSON, CSV and figures.

:func:`write_report` reads the store, aggregates it (:mod:`tables`), draws the figures
(:mod:`figures`) and writes, into ``DIR/report/`` unless told otherwise::

    report.md  report.html  report.tex  table.tex  figures.tex  summary.json
    runs.csv  summary.csv  paired.csv  hijacks.csv  figures/<name>.png + .pdf

Every file is written atomically (temp file + rename). Numbers in the text: rates as percentages
with one decimal, p-values with 4 significant digits (:func:`fmt_p`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import matplotlib

from magslam_warp.atomic import atomic_write_text
from magslam_warp.errors import MagslamError
from magslam_warp.report import document as doc
from magslam_warp.report.figures import FigureInfo, make_figures, path_lengths
from magslam_warp.report.load import Store, load_profiles, load_store, load_store_recordings, same_data
from magslam_warp.report.plots import mode_label
from magslam_warp.report.tables import ALL, Summary, summarize

FORMATS = ("md", "html", "tex", "json", "csv")
RECORD_COLUMNS = (
    "run_id", "recording", "recording_path", "seed", "mode", "hijack_index", "hijack_kind", "hijack_step",
    "hijack_gap", "hijack_s_m", "hijack_x", "hijack_y", "loop_closed", "iterations_to_relocalize",
    "reloc_budget", "post_hijack_median_error_m", "final_position_error_m", "final_yaw_error_deg", "ate_m",
    "map_consistency", "reference", "curve", "thresholds.position_m", "thresholds.yaw_deg",
    "thresholds.hold_steps", "particles", "hijack_particles", "elapsed_s",
)


@dataclass
class ReportPaths:
    """The files :func:`write_report` wrote (None for a format not asked for).

    Attributes:
        out_dir: The report directory.
        markdown: ``report.md``.
        html: ``report.html``.
        tex: ``report.tex`` (whole report).
        table_tex: ``table.tex`` (the booktabs tables alone, ``table*`` for a two-column paper).
        figures_tex: ``figures.tex`` (the figures as ``figure`` / ``figure*`` with their captions).
        json: ``summary.json``.
        runs_csv: ``runs.csv``.
        summary_csv: ``summary.csv`` (per recording and mode).
        paired_csv: ``paired.csv``.
        hijacks_csv: ``hijacks.csv``.
        figures: PNG and PDF files of the figures.
        notes: Things that were tolerated or skipped.
        summary: The aggregated numbers.
    """

    out_dir: Path
    markdown: Path | None = None
    html: Path | None = None
    tex: Path | None = None
    table_tex: Path | None = None
    figures_tex: Path | None = None
    json: Path | None = None
    runs_csv: Path | None = None
    summary_csv: Path | None = None
    paired_csv: Path | None = None
    hijacks_csv: Path | None = None
    figures: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    summary: Summary | None = None

    def written(self) -> list[Path]:
        """Every file written, in a stable order."""
        single = [self.markdown, self.html, self.tex, self.table_tex, self.figures_tex, self.json, self.runs_csv,
                  self.summary_csv, self.paired_csv, self.hijacks_csv]
        return [p for p in single if p is not None] + list(self.figures)


# --- number formatting -------------------------------------------------------------------------
def fmt_pct(x: float) -> str:
    """0.3 -> '30.0%'; NaN -> '–'."""
    return "–" if x is None or not math.isfinite(x) else f"{100 * x:.1f}%"


def fmt_ci(low: float, high: float) -> str:
    """Interval of proportions in percent: '14.5–51.9%'."""
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return "–"
    return f"{100 * low:.1f}–{100 * high:.1f}%"


def fmt_diff_ci(low: float, high: float) -> str:
    """Interval of a difference in percentage points: '+24.2 to +73.5 pp'."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "–"
    return f"{100 * low:+.1f} to {100 * high:+.1f} pp"


def fmt_p(p: float) -> str:
    """p-value with 4 significant digits: 0.00341796875 -> '0.003418', 1 -> '1'."""
    return "–" if p is None or not math.isfinite(p) else f"{p:.4g}"


def fmt_num(x, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; NaN/None -> '–'."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def fmt_fixed(x, decimals: int = 2) -> str:
    """A number with a fixed number of decimals (one column, one precision); NaN/None -> '–'."""
    if x is None or not math.isfinite(float(x)):
        return "–"
    return f"{float(x):.{decimals}f}"


def _med_iqr(med: float, q25: float, q75: float) -> str:
    return "–" if not math.isfinite(med) else f"{med:g} [{q25:g}, {q75:g}]"


# --- content -----------------------------------------------------------------------------------
def _seeds_text(seeds: list[int]) -> str:
    if not seeds:
        return "–"
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}–{seeds[-1]} ({len(seeds)} seeds)"
    return ", ".join(map(str, seeds))


SOFTWARE_NAMES = {"magslam_warp": "magslam-warp", "magslam-warp": "magslam-warp", "warp": "Warp",
                  "warp-lang": "Warp", "numpy": "NumPy", "python": "Python", "matplotlib": "Matplotlib"}


def software_text(versions: dict) -> str:
    """'magslam-warp 0.1.0, Warp 1.19.0, NumPy 2.4.6, Python 3.11.7, Matplotlib 3.11.2 (Linux-...)'.

    ``versions`` is the store's ``software`` section (or a legacy ``versions`` section, possibly
    nested one level); the report's own Matplotlib version is added when the store lacks it.
    """
    flat: dict[str, str] = {}
    for k, v in versions.items():
        if isinstance(v, dict):
            flat.update({str(kk): str(vv) for kk, vv in v.items() if vv is not None})
        elif v is not None:
            flat[str(k)] = str(v)
    platform_text = flat.pop("platform", None)
    if not any(k.lower() == "matplotlib" for k in flat):
        flat["matplotlib"] = f"{matplotlib.__version__} (report)"
    order = ["magslam_warp", "magslam-warp", "warp", "warp-lang", "numpy", "python", "matplotlib"]
    keys = sorted(flat, key=lambda k: (order.index(k.lower()) if k.lower() in order else len(order), k))
    text = ", ".join(f"{SOFTWARE_NAMES.get(k.lower(), k)} {flat[k]}" for k in keys)
    return (text or "–") + (f" on {platform_text}" if platform_text else "")


def device_text(device) -> str:
    """The store's ``device`` section as text: 'cuda:0 (NVIDIA H100 80GB HBM3), requested auto'."""
    if isinstance(device, dict):
        name, req = device.get("name"), device.get("requested")
        if name and req and str(req) not in str(name).split()[0:1]:
            return f"{name}, requested {req}"
        return str(name or req or "–")
    return str(device) if device else "–"


def _hijack_text(setup: dict) -> str:
    recs = [r for r in setup.get("recordings") or [] if isinstance(r, dict)]
    kinds = setup.get("hijack_kinds") or []
    gap = setup.get("hijack_gap")
    parts = []
    if "marked" in kinds:
        marked = [r.get("name", "?") for r in recs if r.get("hijack_kind") == "marked"]
        parts.append("marked in the recording" + (f" ({', '.join(marked)})" if marked else ""))
    if "injected" in kinds:
        injected = [r.get("name", "?") for r in recs if r.get("hijack_kind") == "injected"]
        parts.append("injected into a continuous recording" + (f" ({', '.join(injected)})" if injected else "")
                     + f", dropping the {fmt_num(gap)} steps after each injected hijack")
    parts += [k for k in kinds if k not in ("marked", "injected")]
    return "; ".join(parts) or "–"


REFERENCE_TEXT = {
    "ground_truth": "the recording's ground-truth poses",
    "reference": "the recording's reference poses",
    "parent_run": "the un-hijacked run of the same seed and mode (recordings without poses)",
    "none": "none for marked hijacks in recordings without poses (those runs have no verdict)",
}


def _setup_items(setup: dict) -> list[str]:
    th = setup.get("thresholds") or {}
    recs = setup.get("recordings") or []
    rec_text = "; ".join(
        (f"{r.get('name', '?')} ({r.get('path', '?')}, {fmt_num(r.get('steps'))} steps, "
         f"sha256 {str(r.get('sha256', '?'))[:12]}…)"
         if isinstance(r, dict) else str(r)) for r in recs) or "–"
    budget = setup.get("reloc_budget")
    same = setup.get("same_data") or {}
    same_text = ("" if not same else " " + "; ".join(
        f"{d} holds the same magnetometer stream as {k} (the same recording in another format): it has its own rows but is counted once "
        "in the pooled rows" for d, k in same.items()) + ".")
    return [
        f"Recordings: {rec_text}.{same_text}",
        f"Modes: {', '.join(setup.get('modes', [])) or '–'}; seeds: {_seeds_text(setup.get('seeds', []))}; "
        f"hijack points: {setup.get('hijack_points', '–')} ({_hijack_text(setup)}); runs: {setup.get('runs', 0)}.",
        f"Relocalization thresholds: position D = {fmt_num(th.get('position_m'))} m, yaw A = "
        f"{fmt_num(th.get('yaw_deg'))} deg, held for H = {fmt_num(th.get('hold_steps'))} consecutive iterations.",
        f"Relocalization budget: a hold must start within {fmt_num(budget)} iterations after the hijack (K = "
        f"{fmt_num(setup.get('reloc_iterations'))} iterations without map updates plus a grace of "
        f"{fmt_num(setup.get('reloc_grace_steps'))}); runs that do not relocalize within it are failures and are "
        "censored there in the survival analysis.",
        f"Particles: {fmt_num(setup.get('particles'))} per run, {fmt_num(setup.get('hijack_particles'))} after a "
        "hijack (uniform reset over the map).",
        f"Reference: {'; '.join(REFERENCE_TEXT.get(r, r) for r in setup.get('references', [])) or '–'}; the "
        "estimate is compared in the frame of a rigid 2-D fit on the pre-hijack segment.",
        "Map consistency: fraction of the final map's occupied cells (log-odds > log(0.65/0.35)), moved into "
        "the reference frame by the pre-hijack alignment, that lie within 2 cells of a cell hit by a laser "
        "endpoint seen from the reference poses; a place mapped twice lowers it.",
        "Filter: every FilterConfig value of the sweep is listed in summary.json (setup.filter).",
        f"Device: {device_text(setup.get('device'))}; software: {software_text(setup.get('versions') or {})}.",
    ]


def _scope(rec: str) -> str:
    return "all recordings" if rec == ALL else rec


def _thresholds_text(setup: dict) -> str:
    th = setup.get("thresholds") or {}
    return (f"D = {fmt_num(th.get('position_m'))} m, A = {fmt_num(th.get('yaw_deg'))} deg, held for "
            f"H = {fmt_num(th.get('hold_steps'))} iterations, starting within {fmt_num(setup.get('reloc_budget'))} "
            "iterations of the hijack")


def mode_table(summary: Summary) -> doc.Table:
    """Per recording and mode: success with Wilson CI, relocalization time, errors."""
    rows = tuple(
        (_scope(r.recording), mode_label(r.mode), str(r.evaluated), f"{r.successes}/{r.evaluated}",
         fmt_pct(r.success_rate), fmt_ci(r.ci_low, r.ci_high),
         _med_iqr(r.reloc_median, r.reloc_q25, r.reloc_q75), fmt_num(r.km_median),
         fmt_fixed(r.post_hijack_error_median_m, 2), fmt_fixed(r.map_consistency_median, 3))
        for r in summary.modes)
    return doc.Table(
        caption=f"Loop closure after the hijack, per recording and mode ({summary.setup.get('runs', 0)} runs; "
                f"closed: error within {_thresholds_text(summary.setup)})",
        header=("Recording", "Mode", "Runs", "Closed", "Success", "95% CI", "Iter. median [IQR]", "KM median",
                "Error [m]", "Map cons."),
        rows=rows, align="llrrrrrrrr", label="tab:magslam-success", group_first=True,
        notes=("95% CI: Wilson score interval of the success rate. Iter.: iterations from the hijack to "
               "relocalization, median and interquartile range over the relocalized runs. KM median: "
               "Kaplan-Meier median with never-relocalized runs censored at the budget (– when fewer than half "
               "relocalize). Error: median over runs of each run's median position error after the hijack. "
               "Map cons.: median map consistency (1 = every occupied cell on a reference wall).",))


def paired_table(summary: Summary) -> doc.Table:
    """Paired comparison (same recording, seed and hijack point)."""
    single = len({(p.baseline, p.mode) for p in summary.paired}) == 1
    rows = tuple(
        (_scope(p.recording),) + (() if single else (f"{mode_label(p.mode)} vs {mode_label(p.baseline)}",))
        + (str(p.comparison.n), fmt_pct(p.baseline_rate), fmt_pct(p.mode_rate), str(p.comparison.b),
           str(p.comparison.c), fmt_p(p.comparison.p_value),
           "–" if not math.isfinite(p.comparison.difference) else f"{100 * p.comparison.difference:+.1f} pp",
           fmt_diff_ci(p.comparison.low, p.comparison.high), fmt_p(p.logrank_p))
        for p in summary.paired)
    first = summary.paired[0] if summary.paired else None
    if single and first is not None:
        what = f"{mode_label(first.mode)} against {mode_label(first.baseline)}"
        rates = (mode_label(first.baseline).capitalize(), mode_label(first.mode).capitalize())
    else:
        what, rates = "each mode against laser only", ("Baseline", "Compared")
    return doc.Table(
        caption=f"Paired comparison of {what} on identical (recording, seed, hijack point)",
        header=("Recording",) + (() if single else ("Comparison",))
        + ("Pairs",) + rates + ("b", "c", "McNemar p", "Difference", "95% CI", "Log-rank p"),
        rows=rows, align="l" + ("" if single else "l") + "rrrrrrrrr", label="tab:magslam-paired",
        notes=("b: pairs where only the baseline closed the loop; c: pairs where only the compared mode did. "
               "McNemar p: exact two-sided (binomial) test on b and c. Difference: compared minus baseline "
               "success rate in percentage points; 95% CI by Newcombe's method 10 (Wilson margins with the phi "
               "correlation; the Wald interval is in paired.csv and summary.json). Log-rank p: two-sided test of "
               "equal times to relocalization over the same pairs, never-relocalized runs censored at the "
               "budget.",))


def _point_scores(summary: Summary) -> dict:
    """(recording, hijack index) -> the plan's solvability score of the point (config.json)."""
    out = {}
    for rec in summary.setup.get("recordings") or []:
        if isinstance(rec, dict):
            for p in rec.get("hijack_points") or []:
                if isinstance(p, dict) and isinstance(p.get("score"), dict):
                    out[(rec.get("name"), p.get("index"))] = p["score"]
    return out


def _score_cells(score: dict | None) -> tuple[str, str, str]:
    if not score:
        return "–", "–", "–"
    amb = score.get("ambiguous")
    period = score.get("period_m")
    amb_text = "–" if amb is None else ("yes" if amb else "no") + (f" ({fmt_fixed(period, 1)} m)" if period is not None else "")
    return fmt_pct(score.get("mapped_fraction")), fmt_pct(score.get("mag_coverage")), amb_text


def hijack_table(summary: Summary) -> doc.Table:
    """Success per hijack point and mode, with how solvable the point is."""
    scores = _point_scores(summary)
    rows = tuple(
        (h.recording, str(h.hijack_index), fmt_fixed(h.hijack_s_m, 1),
         *_score_cells(scores.get((h.recording, h.hijack_index))), mode_label(h.mode),
         f"{h.successes}/{h.evaluated}", fmt_pct(h.success_rate), fmt_ci(h.ci_low, h.ci_high), fmt_num(h.reloc_median))
        for h in summary.hijacks)
    return doc.Table(caption="Success by hijack point",
                     header=("Recording", "Hijack", "Along path [m]", "Scan mapped", "Mag. coverage",
                             "Ambiguous (period)", "Mode", "Closed", "Success", "95% CI", "Iter. median"),
                     rows=rows, align="lrrrrllrrrr", label="tab:magslam-hijacks", group_first=True,
                     notes=("Along path: distance along the reference path of the place where the robot "
                            "reappears. Scan mapped: fraction of the reappearance scan's end points on cells "
                            "mapped (from the reference poses) before the hijack. Mag. coverage: fraction of "
                            "the relocalization window's positions within the magnetic fill radius of a place "
                            "driven before the hijack. Ambiguous: the scan shifted along the heading matches "
                            "the map almost as well (>= the rule's ratio) at the given distance (the repeating "
                            "period). 95% CI: Wilson score interval. Iter. median: iterations to relocalize, "
                            "median over the relocalized runs.",))


def _headline(summary: Summary) -> str:
    scope = ALL if any(p.recording == ALL for p in summary.paired) else None
    pairs = [p for p in summary.paired if (scope is None or p.recording == scope) and p.mode == "laser+mag"]
    if not pairs:
        return "No paired laser vs laser+mag runs in this store."
    texts = []
    for p in pairs:
        c = p.comparison
        if c.n == 0:
            continue
        texts.append(f"On {_scope(p.recording)} ({c.n} pairs), laser + magnetic closed the loop in "
                     f"{fmt_pct(p.mode_rate)} of the runs against {fmt_pct(p.baseline_rate)} for laser only: a "
                     f"difference of {100 * c.difference:+.1f} percentage points (95% CI "
                     f"{fmt_diff_ci(c.low, c.high)}); exact McNemar p = {fmt_p(c.p_value)} (b = {c.b}, c = {c.c}); "
                     f"log-rank p = {fmt_p(p.logrank_p)} for the time to relocalization.")
    return " ".join(texts) or "No paired laser vs laser+mag runs in this store."


METHODS = (
    "A run closes the loop when its aligned position error stays within D and its yaw error within A for H "
    "consecutive iterations, starting no later than the relocalization budget after the hijack.",
    "Success rates carry 95% Wilson score intervals.",
    "Modes are compared on identical (recording, seed, hijack point) pairs with the exact McNemar test "
    "(two-sided binomial test on the discordant pairs) and the difference in paired success rates with "
    "Newcombe's (1998) method 10 interval; the Wald interval is given as a check.",
    "Time to relocalization is summarised by Kaplan-Meier curves in which runs that never relocalize are "
    "censored at the budget, not dropped; bands are pointwise 95% Greenwood (log-log) intervals; the two "
    "modes' curves are compared with the log-rank test over the same pairs.",
    "Pooled rows (all recordings) count each distinct recording once; the same recording in two file formats "
    "is reported per file but pooled once, since its runs are not independent trials.",
)


def build_blocks(summary: Summary, figures: list[FigureInfo], out_dir: Path, notes: list[str]) -> list:
    """The report's content as document blocks (figure paths relative to ``out_dir``)."""
    blocks: list = [doc.Heading(1, "Magnetic-anomaly-assisted SLAM: loop closure after a hijack"),
                    doc.Para(f"Results store: {summary.setup.get('store')}. {_headline(summary)}"),
                    doc.Heading(2, "Setup"), doc.Bullets(tuple(_setup_items(summary.setup))),
                    doc.Heading(2, "Results"), mode_table(summary)]
    if summary.paired:
        blocks.append(paired_table(summary))
    blocks += [doc.Heading(2, "By hijack point"), hijack_table(summary)]
    if figures:
        blocks.append(doc.Heading(2, "Figures"))
        for f in figures:
            blocks.append(doc.Figure(title=f.title, caption=f.caption, wide=f.wide,
                                     png=os.path.relpath(f.png, out_dir).replace(os.sep, "/"),
                                     pdf=os.path.relpath(f.pdf, out_dir).replace(os.sep, "/")))
    blocks += [doc.Heading(2, "Methods"), doc.Bullets(METHODS)]
    if notes:
        blocks += [doc.Heading(2, "Notes"), doc.Bullets(tuple(notes))]
    return blocks


# --- CSV ---------------------------------------------------------------------------------------
def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def _flat_record(record: dict) -> dict:
    out = {}
    for key, value in record.items():
        if key == "hijack_xy" and isinstance(value, (list, tuple)) and len(value) >= 2:
            out["hijack_x"], out["hijack_y"] = value[0], value[1]
        elif isinstance(value, dict):
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[key] = value
    return out


def csv_text(rows: list[dict], columns: list[str] | None = None) -> str:
    """CSV with a header; columns default to the keys in first-seen order."""
    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for r in rows:
        writer.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def runs_csv_text(store: Store) -> str:
    """One row per run record; nested values flattened (``thresholds.position_m``, ``hijack_x``)."""
    flat = [_flat_record(r) for r in store.records]
    extra = sorted({k for r in flat for k in r} - set(RECORD_COLUMNS))
    return csv_text(flat, list(RECORD_COLUMNS) + extra)


def _paired_rows(summary: Summary) -> list[dict]:
    rows = []
    for p in summary.paired:
        row = {k: v for k, v in asdict(p).items() if k != "comparison"}
        row.update(asdict(p.comparison))
        rows.append(row)
    return rows


# --- entry point -------------------------------------------------------------------------------
def _parse_formats(formats) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = [f for f in formats.split(",")]
    wanted = tuple(dict.fromkeys(f.strip().lower() for f in formats if f.strip()))
    bad = [f for f in wanted if f not in FORMATS]
    if bad or not wanted:
        raise MagslamError(f"report: unknown format(s) {', '.join(bad) or '(none given)'}; choose from "
                           f"{', '.join(FORMATS)}")
    return wanted


def write_report(store_dir, out_dir=None, formats=FORMATS, *, recordings: dict | None = None) -> ReportPaths:
    """Write the report of a results store.

    Args:
        store_dir: The sweep's results store.
        out_dir: Output directory; default ``store_dir/report``.
        formats: Any of "md", "html", "tex", "json", "csv" (a sequence or a comma-separated
            string). Figures are drawn when md, html or tex is asked for.
        recordings: name -> Recording for the duplicate check, the path lengths and the
            magnetic-profile figure; None loads the store's recordings from the paths in
            ``config.json`` when they can be found.

    Returns:
        The paths written, the notes and the summary.

    Raises:
        MagslamError: The store is missing, empty or malformed, or a format is unknown.
    """
    wanted = _parse_formats(formats)
    store = load_store(store_dir)
    rec_notes: list[str] = []
    if recordings is None:
        recordings, rec_notes = load_store_recordings(store)
        profiles, profile_notes = load_profiles(store)
        fallback = {n: p for n, p in profiles.items() if n not in recordings}
        if fallback:
            recordings = {**recordings, **fallback}
            paths = [str(e.get("path")) for e in store.config.get("recordings") or []
                     if isinstance(e, dict) and e.get("name") in fallback and e.get("path")]
            rec_notes = [n for n in rec_notes if not any(p in n for p in paths)]
            rec_notes.append(f"recording file(s) of {', '.join(sorted(fallback))} not found or not readable: "
                             "path lengths and the magnetic profile come from the sweep's figdata/mag_profile")
        rec_notes += profile_notes
    summary = summarize(store, same_as=same_data(recordings))
    summary.setup["path_length_m"] = path_lengths(recordings)
    out = Path(out_dir) if out_dir is not None else store.path / "report"
    out.mkdir(parents=True, exist_ok=True)
    paths = ReportPaths(out_dir=out, summary=summary)
    notes = list(summary.notes) + rec_notes
    figures: list[FigureInfo] = []
    if {"md", "html", "tex"} & set(wanted):
        figures, fig_notes = make_figures(store, summary, out / "figures", recordings=recordings)
        notes += fig_notes
        paths.figures = [p for f in figures for p in (f.png, f.pdf)]
    paths.notes = notes
    blocks = build_blocks(summary, figures, out, notes)
    title = "magslam-warp report"

    def put(attr: str, name: str, text: str) -> None:
        target = out / name
        atomic_write_text(target, text)
        setattr(paths, attr, target)

    if "md" in wanted:
        put("markdown", "report.md", doc.render_markdown(blocks))
    if "html" in wanted:
        put("html", "report.html", doc.render_html(blocks, title=title, base_dir=out))
    if "tex" in wanted:
        tables = [mode_table(summary)] + ([paired_table(summary)] if summary.paired else []) + [hijack_table(summary)]
        put("table_tex", "table.tex", "% requires \\usepackage{booktabs} and \\usepackage{graphicx}\n" +
            "\n".join(doc.render_tex_table(t) for t in tables))
        put("tex", "report.tex", doc.render_tex(blocks, title=title))
        if figures:
            put("figures_tex", "figures.tex", "% requires \\usepackage{graphicx}; paths relative to the report folder\n" +
                "\n".join(doc.render_tex_figure(b, label=f"fig:magslam-{b.png.rsplit('/', 1)[-1].rsplit('.', 1)[0]}")
                          for b in blocks if isinstance(b, doc.Figure)))
    if "json" in wanted:
        data = summary.to_json()
        data["figures"] = [{"name": f.name, "title": f.title, "caption": f.caption,
                            "png": os.path.relpath(f.png, out), "pdf": os.path.relpath(f.pdf, out)} for f in figures]
        data["notes"] = notes
        put("json", "summary.json", json.dumps(data, indent=2, allow_nan=False) + "\n")
    if "csv" in wanted:
        put("runs_csv", "runs.csv", runs_csv_text(store))
        put("summary_csv", "summary.csv", csv_text([asdict(r) for r in summary.modes]))
        put("paired_csv", "paired.csv", csv_text(_paired_rows(summary)))
        put("hijacks_csv", "hijacks.csv", csv_text([asdict(h) for h in summary.hijacks]))
    return paths
