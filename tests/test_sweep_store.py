"""Results store: appends, torn lines, curves, refusal without --resume, config checks on resume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.sweep.store import ResultsStore, load_store, read_runs, safe_name

CONFIG = {"format": "magslam-warp-sweep/1", "sweep": {"seeds": [0, 1], "out_dir": "x", "filter": {"particle_count": 30}},
          "recordings": [{"name": "a-txt", "path": "a.txt", "sha256": "ab"}], "software": {"numpy": "1"}}


def config(**changes):
    c = json.loads(json.dumps(CONFIG))
    for dotted, value in changes.items():
        node = c
        *head, last = dotted.split(".")
        for k in head:
            node = node[int(k)] if k.isdigit() else node[k]
        node[last] = value
    return c


def test_append_curve_and_reload(tmp_path):
    store = ResultsStore.open(tmp_path / "out", config(), resume=False)
    rel = store.write_curve("a-txt:s0:h0:laser+mag", {"iteration": np.arange(3), "position_error_m": np.ones(3)})
    assert rel == "curves/a-txt_s0_h0_laser+mag.npz"
    with np.load(tmp_path / "out" / rel) as z:
        np.testing.assert_array_equal(z["iteration"], np.arange(3))
    store.append({"run_id": "r1", "x": 1.5})
    store.append({"run_id": "r2", "x": None})
    with pytest.raises(MagslamError, match="already recorded"):
        store.append({"run_id": "r1"})
    cfg, recs = load_store(tmp_path / "out")
    assert recs == [{"run_id": "r1", "x": 1.5}, {"run_id": "r2", "x": None}]
    assert cfg["sweep"]["seeds"] == [0, 1]
    assert not list((tmp_path / "out").rglob("*.tmp"))


def test_torn_last_line_is_ignored_and_truncated_on_resume(tmp_path):
    store = ResultsStore.open(tmp_path, config(), resume=False)
    store.append({"run_id": "r1"})
    store.append({"run_id": "r2"})
    runs = tmp_path / "runs.jsonl"
    good = runs.stat().st_size
    with open(runs, "ab") as fh:
        fh.write(b'{"run_id": "r3", "lo')               # a write cut short
    recs, length = read_runs(runs)
    assert [r["run_id"] for r in recs] == ["r1", "r2"] and length == good
    store.close()
    store = ResultsStore.open(tmp_path, config(), resume=True, record_fields={"run_id": str})
    assert runs.stat().st_size == good and store.done == {"r1", "r2"}
    store.append({"run_id": "r3"})
    assert [r["run_id"] for r in read_runs(runs)[0]] == ["r1", "r2", "r3"]


def test_damaged_middle_line_is_an_error(tmp_path):
    (tmp_path / "runs.jsonl").write_text('{"run_id": "a"}\nnot json\n{"run_id": "b"}\n')
    with pytest.raises(MagslamError, match=r"runs.jsonl:2: not a JSON object"):
        read_runs(tmp_path / "runs.jsonl")
    (tmp_path / "runs.jsonl").write_text('{"run_id": "a"}\n{"run_id": "b", "x\n')
    assert [r["run_id"] for r in read_runs(tmp_path / "runs.jsonl")[0]] == ["a"]


def test_existing_runs_need_resume(tmp_path):
    ResultsStore.open(tmp_path, config(), resume=False).append({"run_id": "r1"})
    with pytest.raises(MagslamError, match=r"already holds 1 finished runs; pass --resume .* new --out"):
        ResultsStore.open(tmp_path, config(), resume=False)
    ResultsStore.open(tmp_path / "fresh", config(), resume=True)   # resume into nothing: a new store


@pytest.mark.parametrize("field, value, where", [
    ("sweep.seeds", [0, 1, 2], "sweep.seeds: [0, 1] vs [0, 1, 2]"),
    ("sweep.filter.particle_count", 31, "sweep.filter.particle_count: 30 vs 31"),
    ("recordings.0.sha256", "cd", 'recordings[0].sha256: "ab" vs "cd"'),
])
def test_resume_with_a_different_config_is_refused(tmp_path, field, value, where):
    ResultsStore.open(tmp_path, config(), resume=False).append({"run_id": "r1"})
    with pytest.raises(MagslamError) as info:
        ResultsStore.open(tmp_path, config(**{field: value}), resume=True)
    assert where in str(info.value) and "cannot resume" in str(info.value)


def test_resume_ignores_informational_fields(tmp_path):
    ResultsStore.open(tmp_path, config(), resume=False).append({"run_id": "r1"})
    other = config(**{"sweep.out_dir": "elsewhere", "software.numpy": "2", "recordings.0.path": "../a.txt"})
    assert ResultsStore.open(tmp_path, other, resume=True, record_fields={"run_id": str}).done == {"r1"}


def test_safe_name():
    assert safe_name("hallway-elevator-mcap:s3:h0:laser+mag") == "hallway-elevator-mcap_s3_h0_laser+mag"
    assert safe_name("a/b c") == "a_b_c"


def test_resume_refusal_names_the_option_not_the_value_derived_from_it(tmp_path):
    from magslam_warp.sweep.store import _diff

    stored = {"sweep": {"reloc_budget": 20, "reloc_grace_steps": 10, "thresholds": {"hold_steps": 10}}}
    asked = {"sweep": {"reloc_budget": 21, "reloc_grace_steps": 11, "thresholds": {"hold_steps": 11}}}
    assert _diff(stored, asked) == "sweep.thresholds.hold_steps: 10 vs 11"
    grace = {"sweep": {"reloc_budget": 25, "reloc_grace_steps": 15, "thresholds": {"hold_steps": 10}}}
    assert _diff(stored, grace) == "sweep.reloc_grace_steps: 10 vs 15"
    assert _diff(stored, stored) is None


def test_resume_keeps_the_store_creation_time_and_adds_the_resume_time(tmp_path):
    first = ResultsStore.open(tmp_path, {**config(), "created_utc": "2026-12-01T10:00:00+00:00"}, resume=False)
    first.append({"run_id": "r1"})
    first.close()
    again = ResultsStore.open(tmp_path, {**config(), "created_utc": "2026-12-02T11:00:00+00:00"}, resume=True,
                              record_fields={"run_id": str})
    again.close()
    stored, _ = load_store(tmp_path)
    assert stored["created_utc"] == "2026-12-01T10:00:00+00:00"
    assert stored["resumed_utc"] == "2026-12-02T11:00:00+00:00"
