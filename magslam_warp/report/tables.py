"""Aggregation of a results store into the report's tables (pure: records in, numbers out).

Definitions used throughout:

- A run **succeeds** when its record's ``loop_closed`` is true; runs whose ``loop_closed`` is null
  (no reference to judge them) are counted in ``runs`` but not ``evaluated``, and left out of
  every rate.
- **Iterations to relocalize** are summarised over the relocalized runs (median, IQR) and, with
  the never-relocalized runs censored at their ``reloc_budget``, by the Kaplan-Meier median.
- The **paired comparison** matches runs of the baseline mode (laser) and another mode on
  identical (recording, seed, hijack_index): same data, same seed, same hijack. The log-rank test
  compares the two modes' times to relocalization over the same pairs.
- **Pooled** rows (``recording == "all"``) count a recording once: a file that holds the same
  sensor data as another one (the same recording in another format, see
  :func:`magslam_warp.report.load.same_data`) is reported on its own but left out of the pool.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import asdict, dataclass, field

import numpy as np

from magslam_warp.modes import MODES
from magslam_warp.report import stats
from magslam_warp.report.load import Store

ALL = "all"
BASELINE = "laser"
MODE_ORDER = MODES


def _mode_key(mode: str) -> tuple[int, str]:
    return (MODE_ORDER.index(mode) if mode in MODE_ORDER else len(MODE_ORDER), mode)


@dataclass(frozen=True)
class ModeRow:
    """Outcome of one mode on one recording (``recording == "all"``: pooled over recordings).

    Attributes:
        recording: Recording name or ``"all"``.
        mode: Filter mode.
        runs: Run records.
        evaluated: Runs with a success verdict.
        successes: Runs that closed the loop.
        success_rate: successes / evaluated (NaN when none evaluated).
        ci_low: Wilson 95% interval, lower end.
        ci_high: Wilson 95% interval, upper end.
        relocalized: Runs with an ``iterations_to_relocalize``.
        reloc_median: Median iterations to relocalize over the relocalized runs.
        reloc_q25: Its first quartile.
        reloc_q75: Its third quartile.
        km_median: Kaplan-Meier median iterations to relocalize (censored runs kept); NaN when
            fewer than half of the runs relocalized.
        post_hijack_error_median_m: Median of the runs' median post-hijack position error [m].
        final_error_median_m: Median final position error [m].
        ate_median_m: Median absolute trajectory error [m].
        map_consistency_median: Median map consistency (fraction, 1 = consistent).
    """

    recording: str
    mode: str
    runs: int
    evaluated: int
    successes: int
    success_rate: float
    ci_low: float
    ci_high: float
    relocalized: int
    reloc_median: float
    reloc_q25: float
    reloc_q75: float
    km_median: float
    post_hijack_error_median_m: float
    final_error_median_m: float
    ate_median_m: float
    map_consistency_median: float


@dataclass(frozen=True)
class PairRow:
    """Paired comparison of the baseline mode against another mode.

    Attributes:
        recording: Recording name or ``"all"``.
        baseline: Baseline mode (laser).
        mode: Compared mode (laser+mag).
        baseline_rate: Baseline success rate over the pairs.
        mode_rate: Compared mode's success rate over the pairs.
        comparison: Counts, exact McNemar p-value and the difference mode - baseline with its
            Newcombe (method 10) and Wald 95% intervals.
        logrank_chi2: Log-rank statistic (1 degree of freedom) of the times to relocalization
            over the same pairs, never-relocalized runs censored at the budget.
        logrank_p: Its p-value (NaN when no pair has a time).
    """

    recording: str
    baseline: str
    mode: str
    baseline_rate: float
    mode_rate: float
    comparison: stats.PairedComparison
    logrank_chi2: float = math.nan
    logrank_p: float = math.nan


@dataclass(frozen=True)
class HijackRow:
    """Outcome of one mode at one hijack point of one recording.

    Attributes:
        recording: Recording name.
        hijack_index: Hijack point index.
        hijack_s_m: Distance along the reference path of the place where the robot reappears
            [m] (NaN when unknown).
        mode: Filter mode.
        evaluated: Runs with a verdict.
        successes: Runs that closed the loop.
        success_rate: successes / evaluated.
        ci_low: Wilson 95% lower end.
        ci_high: Wilson 95% upper end.
        reloc_median: Median iterations to relocalize over the relocalized runs.
    """

    recording: str
    hijack_index: int
    hijack_s_m: float
    mode: str
    evaluated: int
    successes: int
    success_rate: float
    ci_low: float
    ci_high: float
    reloc_median: float


@dataclass
class Summary:
    """Everything the report states, computed from a store.

    Attributes:
        setup: Configuration facts (thresholds, budget, particles, seeds, versions, device, ...).
        modes: One row per (recording, mode), then pooled rows when there are several recordings.
        paired: Paired comparisons (baseline laser vs each other mode), per recording and pooled.
        hijacks: Breakdown by hijack point.
        survival: (recording, mode) -> Kaplan-Meier curve of iterations to relocalize.
        notes: Things the reader or aggregation tolerated.
    """

    setup: dict
    modes: list[ModeRow]
    paired: list[PairRow]
    hijacks: list[HijackRow]
    survival: dict[tuple[str, str], stats.KaplanMeier]
    notes: list[str] = field(default_factory=list)

    def mode_row(self, recording: str, mode: str) -> ModeRow | None:
        """The row of a (recording, mode), or None."""
        return next((r for r in self.modes if r.recording == recording and r.mode == mode), None)

    def to_json(self) -> dict:
        """Every number as plain JSON (NaN written as null)."""
        def pair(p: PairRow) -> dict:
            out = {k: v for k, v in asdict(p).items() if k != "comparison"}
            out.update(asdict(p.comparison))
            return out

        km = []
        for (rec, mode), curve in self.survival.items():
            km.append({"recording": rec, "mode": mode, "n": curve.n, "events": curve.event_count,
                       "median": curve.median, "confidence": curve.confidence, "band": curve.band,
                       "time": curve.time.tolist(), "survival": curve.survival.tolist(),
                       "low": curve.low.tolist(), "high": curve.high.tolist(),
                       "at_risk": curve.at_risk.tolist()})
        return _clean({"setup": self.setup, "modes": [asdict(r) for r in self.modes],
                       "paired": [pair(p) for p in self.paired], "hijacks": [asdict(h) for h in self.hijacks],
                       "survival": km, "notes": list(self.notes)})


def _clean(value):
    """NaN/inf -> None, numpy scalars -> Python, recursively (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _num(record: dict, key: str) -> float:
    value = record.get(key)
    try:
        return math.nan if value is None else float(value)
    except (TypeError, ValueError):
        return math.nan


def success_of(record: dict) -> bool | None:
    """The record's verdict: True / False, or None when it has none."""
    value = record.get("loop_closed")
    return None if value is None else bool(value)


def censored_time(record: dict, default_budget: float | None) -> tuple[float, bool] | None:
    """(time, relocalized) for the survival analysis: a run that never relocalized is censored
    at its ``reloc_budget``; None when the run has no verdict or no budget is known."""
    if success_of(record) is None and record.get("iterations_to_relocalize") is None:
        return None
    it = record.get("iterations_to_relocalize")
    if it is not None:
        return (float(it), True)
    budget = record.get("reloc_budget", default_budget)
    return None if budget is None else (float(budget), False)


def relocalization_curve(records: list[dict], budget: float | None = None) -> stats.KaplanMeier:
    """Kaplan-Meier curve of the iterations to relocalize, never-relocalized runs censored at
    their ``reloc_budget`` (:func:`censored_time`). Its ``median`` is *the* median iterations to
    relocalize of these runs, printed by ``sweep`` and by the report alike."""
    tc = [t for t in (censored_time(r, budget) for r in records) if t is not None]
    return stats.kaplan_meier([t for t, _ in tc], [e for _, e in tc])


def _mode_row(recording: str, mode: str, recs: list[dict], budget: float | None) -> tuple[ModeRow, stats.KaplanMeier]:
    verdicts = [success_of(r) for r in recs]
    evaluated = [v for v in verdicts if v is not None]
    k, n = sum(evaluated), len(evaluated)
    low, high = stats.wilson_interval(k, n)
    reloc = [r.get("iterations_to_relocalize") for r in recs if r.get("iterations_to_relocalize") is not None]
    med, q25, q75 = stats.median_iqr(reloc)
    km = relocalization_curve(recs, budget)
    row = ModeRow(
        recording=recording, mode=mode, runs=len(recs), evaluated=n, successes=int(k),
        success_rate=k / n if n else math.nan, ci_low=low if n else math.nan, ci_high=high if n else math.nan,
        relocalized=len(reloc), reloc_median=med, reloc_q25=q25, reloc_q75=q75, km_median=km.median,
        post_hijack_error_median_m=stats.median_iqr([_num(r, "post_hijack_median_error_m") for r in recs])[0],
        final_error_median_m=stats.median_iqr([_num(r, "final_position_error_m") for r in recs])[0],
        ate_median_m=stats.median_iqr([_num(r, "ate_m") for r in recs])[0],
        map_consistency_median=stats.median_iqr([_num(r, "map_consistency") for r in recs])[0],
    )
    return row, km


def _pairs(recs: list[dict], baseline: str, mode: str) -> tuple[list[dict], list[dict]]:
    """Records of the two modes on identical (recording, seed, hijack_index), both with a verdict."""
    key = lambda r: (r["recording"], int(r["seed"]), int(r["hijack_index"]))  # noqa: E731
    base = {key(r): r for r in recs if r["mode"] == baseline and success_of(r) is not None}
    other = {key(r): r for r in recs if r["mode"] == mode and success_of(r) is not None}
    common = sorted(base.keys() & other.keys())
    return [base[k] for k in common], [other[k] for k in common]


def _logrank(base: list[dict], new: list[dict], budget: float | None) -> tuple[float, float]:
    tb = [t for t in (censored_time(r, budget) for r in base) if t is not None]
    tn = [t for t in (censored_time(r, budget) for r in new) if t is not None]
    if not tb or not tn:
        return (math.nan, math.nan)
    return stats.logrank_test([t for t, _ in tb], [e for _, e in tb], [t for t, _ in tn], [e for _, e in tn])


def _setup(store: Store) -> tuple[dict, list[str]]:
    cfg, recs = store.config, store.records
    notes: list[str] = []

    def distinct(key):
        vals = []
        for r in recs:
            v = r.get(key)
            v = tuple(sorted(v.items())) if isinstance(v, dict) else v
            if v is not None and v not in vals:
                vals.append(v)
        return vals

    thresholds = cfg.get("thresholds")
    seen = distinct("thresholds")
    if thresholds is None and seen:
        thresholds = dict(seen[0])
    if len(seen) > 1:
        notes.append(f"records disagree on the thresholds: {[dict(s) for s in seen]}")
    budgets = distinct("reloc_budget")
    flt = cfg.get("filter") if isinstance(cfg.get("filter"), dict) else {}
    particles = distinct("particles") or [v for v in [flt.get("particle_count")] if v is not None]
    hijack_particles = distinct("hijack_particles") or [v for v in [flt.get("hijack_particle_count")] if v is not None]
    recordings = cfg.get("recordings")
    if not recordings:
        recordings = [{"name": n} for n in sorted({r["recording"] for r in recs})]
    versions = {k: v for k, v in cfg.items() if "version" in k.lower() or k.lower() in ("software", "packages")}
    setup = {
        "store": str(store.path),
        "runs": len(recs),
        "recordings": recordings,
        "modes": sorted({r["mode"] for r in recs}, key=_mode_key),
        "seeds": sorted({int(r["seed"]) for r in recs}),
        "hijack_points": len({(r["recording"], int(r["hijack_index"])) for r in recs}),
        "hijack_kinds": sorted({str(r.get("hijack_kind")) for r in recs if r.get("hijack_kind") is not None}),
        "hijack_gap": cfg.get("hijack_gap", (distinct("hijack_gap") or [None])[0]),
        "thresholds": thresholds or {},
        "reloc_budget": cfg.get("reloc_budget", budgets[0] if len(budgets) == 1 else budgets or None),
        "reloc_iterations": flt.get("reloc_iterations"),
        "reloc_grace_steps": cfg.get("reloc_grace_steps", (cfg.get("sweep") or {}).get("reloc_grace_steps")
                                     if isinstance(cfg.get("sweep"), dict) else None),
        "particles": particles[0] if len(particles) == 1 else particles,
        "hijack_particles": hijack_particles[0] if len(hijack_particles) == 1 else hijack_particles,
        "references": sorted({str(r.get("reference")) for r in recs if r.get("reference") is not None}),
        "device": cfg.get("device"),
        "versions": versions,
        "filter": flt,
    }
    return setup, notes


def summarize(store: Store, *, baseline: str = BASELINE, same_as: dict[str, str] | None = None) -> Summary:
    """Aggregate a store into the report's tables.

    Args:
        store: The loaded results store.
        baseline: Mode every other mode is paired against.
        same_as: Recording -> the recording whose sensor data it duplicates
            (:func:`magslam_warp.report.load.same_data`); those are left out of the pooled rows.

    Returns:
        The summary (see :class:`Summary`).
    """
    setup, notes = _setup(store)
    recs = store.records
    budget = setup["reloc_budget"] if isinstance(setup["reloc_budget"], (int, float)) else None
    recordings = sorted({r["recording"] for r in recs})
    same_as = {k: v for k, v in (same_as or {}).items() if k in recordings and v in recordings}
    pooled = [n for n in recordings if n not in same_as]
    setup["same_data"] = dict(sorted(same_as.items()))
    setup["pooled_recordings"] = pooled
    for dup, kept in sorted(same_as.items()):
        notes.append(f"{dup} holds the same magnetometer stream as {kept} "
                     "(the same recording in another format); "
                     "it is reported on its own but counted once in the pooled rows")
    modes = sorted({r["mode"] for r in recs}, key=_mode_key)
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in recs:
        groups[(r["recording"], r["mode"])].append(r)
        if len(pooled) > 1 and r["recording"] in pooled:
            groups[(ALL, r["mode"])].append(r)
    scopes = recordings + ([ALL] if len(pooled) > 1 else [])
    mode_rows, survival = [], {}
    for rec in scopes:
        for mode in modes:
            if (rec, mode) in groups:
                row, km = _mode_row(rec, mode, groups[(rec, mode)], budget)
                mode_rows.append(row)
                survival[(rec, mode)] = km
    paired = []
    if baseline in modes:
        for mode in (m for m in modes if m != baseline):
            for rec in scopes:
                scope = [r for r in recs if (r["recording"] in pooled if rec == ALL else r["recording"] == rec)]
                base_recs, new_recs = _pairs(scope, baseline, mode)
                base = [bool(success_of(r)) for r in base_recs]
                new = [bool(success_of(r)) for r in new_recs]
                cmp = stats.paired_comparison(base, new)
                chi2, p_lr = _logrank(base_recs, new_recs, budget)
                paired.append(PairRow(recording=rec, baseline=baseline, mode=mode,
                                      baseline_rate=float(np.mean(base)) if base else math.nan,
                                      mode_rate=float(np.mean(new)) if new else math.nan, comparison=cmp,
                                      logrank_chi2=chi2, logrank_p=p_lr))
    hijacks = []
    by_point: dict[tuple[str, int, str], list[dict]] = defaultdict(list)
    for r in recs:
        by_point[(r["recording"], int(r["hijack_index"]), r["mode"])].append(r)
    for (rec, hidx, mode) in sorted(by_point, key=lambda k: (k[0], k[1], _mode_key(k[2]))):
        rs = by_point[(rec, hidx, mode)]
        verdicts = [v for v in (success_of(r) for r in rs) if v is not None]
        k, n = sum(verdicts), len(verdicts)
        low, high = stats.wilson_interval(k, n)
        hijacks.append(HijackRow(
            recording=rec, hijack_index=hidx,
            hijack_s_m=stats.median_iqr([_num(r, "hijack_s_m") for r in rs])[0], mode=mode,
            evaluated=n, successes=int(k), success_rate=k / n if n else math.nan,
            ci_low=low if n else math.nan, ci_high=high if n else math.nan,
            reloc_median=stats.median_iqr([r.get("iterations_to_relocalize") for r in rs])[0]))
    unjudged = sum(1 for r in recs if success_of(r) is None)
    if unjudged:
        notes.append(f"{unjudged} run(s) have no verdict (no reference) and are left out of the rates")
    return Summary(setup=setup, modes=mode_rows, paired=paired, hijacks=hijacks, survival=survival,
                   notes=list(store.notes) + notes)
