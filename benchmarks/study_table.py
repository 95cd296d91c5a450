"""The study's table: laser vs laser + magnetic per world kind, from one or more sweep stores.

Reads each store's ``runs.jsonl`` and ``config.json`` and pools the runs by world kind (the
recording's ``world`` metadata is not in the store, so the kind is taken from the recording name:
the study names its files ``<kind>-s<seed>.mcap``; shipped files keep their names). Per kind:
runs with a verdict, successes per mode with the Wilson 95 % interval, and the exact McNemar test
on the (recording, seed, hijack point) pairs. Points are also split by their magnetic coverage
(from the plan's score in config.json): ``covered`` (>= 0.8 of the relocalization window within
the magnetic fill radius of a place driven before the hijack) and ``uncovered``. Two verdicts:
``loop_closed`` (against the reference poses, after the pre-hijack alignment) and, where the
store has it, ``loop_closed_on_map`` (against the un-hijacked parent run of the same seed and
mode: did the fork rejoin its own map; marked hijacks have no parent and keep the first verdict).

Usage::

    python benchmarks/study_table.py STORE [STORE ...] > table.md
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

from magslam_warp.report.stats import mcnemar_exact, wilson_interval

KINDS = (("hallway-elevator", "hallway-elevator"), ("office-loop-2laps", "office-loop-2laps"),
         ("office-loop", "office-loop"), ("hallway", "hallway"))


def kind_of(name: str) -> str:
    for prefix, kind in KINDS:
        if name.startswith(prefix):
            return kind
    return re.sub(r"-(txt|mcap|log|clf)$", "", name)


def load(store: Path):
    cfg = json.loads((store / "config.json").read_text())
    cover = {}
    for rec in cfg.get("recordings", []):
        for p in rec.get("hijack_points", []):
            score = p.get("score") or {}
            cov = score.get("mag_coverage")
            cover[(rec["name"], p["index"])] = None if cov is None else cov >= 0.8
    runs = [json.loads(line) for line in (store / "runs.jsonl").read_text().splitlines() if line.strip()]
    return runs, cover


def pct(k: int, n: int) -> str:
    if n == 0:
        return "–"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.0f}% [{100 * lo:.0f}–{100 * hi:.0f}%]"


def main(stores: list[str]) -> None:
    pairs: dict[tuple, dict] = defaultdict(dict)
    for s in stores:
        runs, cover = load(Path(s))
        label = Path(s).name
        for r in runs:
            if r.get("loop_closed") is None:
                continue
            key = (label, r["recording"], r["seed"], r["hijack_index"])
            pairs[key][r["mode"]] = bool(r["loop_closed"])
            on_map = r.get("loop_closed_on_map")
            if on_map is not None or r.get("hijack_kind") == "marked":
                pairs[key][r["mode"] + "@map"] = bool(r["loop_closed"] if on_map is None else on_map)
            marked = r.get("hijack_kind") == "marked"
            pairs[key]["_cover"] = True if marked else cover.get((r["recording"], r["hijack_index"]))
            pairs[key]["_kind"] = kind_of(r["recording"])
            pairs[key]["_set"] = label
    groups: dict[tuple, list] = defaultdict(list)
    for key, v in pairs.items():
        if "laser" in v and "laser+mag" in v:
            cov = {True: "covered", False: "uncovered", None: "?"}[v["_cover"]]
            groups[(v["_set"], v["_kind"], cov, "reference")].append((v["laser"], v["laser+mag"]))
            if "laser@map" in v and "laser+mag@map" in v:
                groups[(v["_set"], v["_kind"], cov, "own map")].append((v["laser@map"], v["laser+mag@map"]))
    print("| set | world kind | magnetic coverage | verdict against | pairs | laser | laser + mag | b | c | McNemar p |")
    print("| --- | --- | --- | --- | ---: | --- | --- | ---: | ---: | ---: |")
    for (label, kind, cov, against), items in sorted(groups.items()):
        n = len(items)
        a = sum(x for x, _ in items)
        m = sum(y for _, y in items)
        b = sum(x and not y for x, y in items)
        c = sum(y and not x for x, y in items)
        print(f"| {label} | {kind} | {cov} | {against} | {n} | {pct(a, n)} | {pct(m, n)} | {b} | {c} | "
              f"{mcnemar_exact(b, c):.2g} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit("usage: study_table.py STORE [STORE ...]")
    main(sys.argv[1:])
