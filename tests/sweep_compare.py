"""Comparing two results stores: what must be equal whichever executor filled them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

# wall-time fields of a record: the only ones that may differ between executors (CONTRACTS.md)
TIMING_KEYS = ("elapsed_s",)


def records(out: Path) -> list[dict]:
    """The store's records without timing fields, sorted by run id."""
    lines = (Path(out) / "runs.jsonl").read_text().splitlines()
    recs = [{k: v for k, v in json.loads(line).items() if k not in TIMING_KEYS} for line in lines]
    return sorted(recs, key=lambda r: r["run_id"])


def npz_folder(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    """Every .npz under ``folder`` (relative name -> arrays)."""
    out = {}
    for path in sorted(Path(folder).rglob("*.npz")):
        with np.load(path) as z:
            out[str(path.relative_to(folder))] = {k: z[k] for k in z.files}
    return out


def assert_same_store(a: Path, b: Path) -> None:
    """Records (but timing), curves, figure data and its index are equal; config.json equal but
    for the parts that describe where and when it ran."""
    ra, rb = records(a), records(b)
    assert [r["run_id"] for r in ra] == [r["run_id"] for r in rb]
    assert ra == rb
    for sub in ("curves", "figdata"):
        fa, fb = npz_folder(Path(a) / sub), npz_folder(Path(b) / sub)
        assert sorted(fa) == sorted(fb), sub
        for name in fa:
            assert sorted(fa[name]) == sorted(fb[name]), name
            for key in fa[name]:
                np.testing.assert_array_equal(fa[name][key], fb[name][key], err_msg=f"{name}:{key}")
    ia = json.loads((Path(a) / "figdata" / "index.json").read_text())
    ib = json.loads((Path(b) / "figdata" / "index.json").read_text())
    assert ia == ib
    ca = json.loads((Path(a) / "config.json").read_text())
    cb = json.loads((Path(b) / "config.json").read_text())
    for c in (ca, cb):
        for key in ("created_utc", "executor", "device"):
            c.pop(key)
        c.pop("resumed_utc", None)                 # written by a resume only
        for key in ("out_dir", "batch_runs", "max_bytes"):
            c["sweep"].pop(key)
        c.pop("software")
    assert ca == cb


def report_of(out: Path):
    """The report's files with the store's own path taken out; runs.csv rows sorted (they follow the
    store, which is in completion order) and without the timing column."""
    out = Path(out)
    folder = out / "report"
    files = {name: (folder / name).read_text().replace(str(out), "STORE")
             for name in ("report.md", "table.tex", "summary.csv", "paired.csv", "hijacks.csv")}
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["setup"].pop("store") == str(out)
    rows = (folder / "runs.csv").read_text().splitlines()
    col = rows[0].split(",").index("elapsed_s")
    runs = sorted(",".join(c for i, c in enumerate(r.split(",")) if i != col) for r in rows[1:])
    return files, summary, rows[0], runs
