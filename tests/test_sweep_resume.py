"""run_sweep end to end on the stand-in engine: records, curves, figure data, interruption + resume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.sweep import SweepConfig, load_store, run_sources
from magslam_warp.sweep.executors import LocalExecutor
from magslam_warp.sweep.plan import RecordingSource
from test_sweep_fakes import CONVERGE, FAKE_ENGINE, FakeFilterConfig, hallway

RECS = {"hall-txt": hallway(300), "nopose-txt": hallway(300, with_pose=False),
        "marked-txt": hallway(300, hijack_at=(150, 240))}
SOURCES = [RecordingSource(n, f"{n}.txt", "text", f"{i:064d}") for i, n in enumerate(RECS)]


def sweep(out, *, resume=False, progress=None, **kw):
    kw = {"seeds": (0, 1, 2), "hijacks": "auto", "hijack_rule": "even", "hijack_gap": 20, "hold_steps": 10, "batch_runs": 4,
          "filter": FakeFilterConfig(), **kw}
    return run_sources(SweepConfig(out_dir=out, **kw), SOURCES, resume=resume, progress=progress,
                       executor=LocalExecutor(FAKE_ENGINE), load=lambda s: RECS[s.name])


def strip(records):
    return sorted(({k: v for k, v in r.items() if k != "elapsed_s"} for r in records), key=lambda r: r["run_id"])


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    return out, sweep(out)


def test_records_and_metrics(full):
    out, result = full
    recs = {r["run_id"]: r for r in result.records}
    # 2 injected recordings x 3 points + 1 marked recording x 2 points; x 3 seeds x 2 modes
    assert len(recs) == (3 + 3 + 2) * 3 * 2 == result.new_runs and result.skipped_runs == 0
    r = recs["hall-txt:s1:h0:laser+mag"]
    assert r["loop_closed"] and r["iterations_to_relocalize"] == CONVERGE
    assert r["reference"] == "ground_truth" and r["hijack_kind"] == "injected" and r["hijack_gap"] == 20
    assert r["hijack_step"] == round(280 / 4) + 20 and r["reloc_budget"] == 20 + 10
    assert r["hijack_s_m"] == pytest.approx(0.1 * r["hijack_step"], abs=1e-4)
    assert r["map_consistency"] > 0.9 and r["ate_m"] < 0.5
    assert r["particles"] == 30 and r["hijack_particles"] == 200
    bad = recs["hall-txt:s1:h0:laser"]
    assert not bad["loop_closed"] and bad["iterations_to_relocalize"] is None
    assert bad["post_hijack_median_error_m"] == pytest.approx(2.0, abs=0.1)
    assert bad["map_consistency"] < r["map_consistency"] - 0.2
    p = recs["nopose-txt:s0:h2:laser+mag"]
    assert p["reference"] == "parent_run" and p["iterations_to_relocalize"] == CONVERGE
    m = recs["marked-txt:s2:h1:laser+mag"]
    assert m["hijack_kind"] == "marked" and m["hijack_step"] == 240 and m["post_hijack_iterations"] == 60
    for rec in recs.values():
        with np.load(out / rec["curve"]) as z:
            assert z["iteration"][0] == 0 and z["position_error_m"].size == z["yaw_error_deg"].size
    rows = {(row.recording, row.mode): row for row in result.summary()}
    assert rows[("hall-txt", "laser+mag")].closure_rate == 1.0
    assert rows[("hall-txt", "laser+mag")].median_iterations == CONVERGE
    assert rows[("hall-txt", "laser")].closure_rate == 0.0 and rows[("hall-txt", "laser")].median_iterations is None


def test_config_and_figdata(full):
    out, _ = full
    config, _ = load_store(out)
    assert config["sweep"]["seeds"] == [0, 1, 2] and config["sweep"]["filter"]["particle_count"] == 30
    assert [r["sha256"] for r in config["recordings"]] == [s.sha256 for s in SOURCES]
    assert set(config["software"]) >= {"magslam_warp", "warp", "numpy", "python", "platform"}
    index = json.loads((out / "figdata" / "index.json").read_text())
    for name in RECS:
        for mode in ("laser", "laser+mag"):
            assert f"{name}_s0_h0_{mode}.npz" in index          # seed 0, first hijack, both modes
        assert f"mag_profile/{name}.npz" in index
    assert len(index) == 3 * 2 + 3
    with np.load(out / "figdata" / "hall-txt_s0_h0_laser+mag.npz") as z:
        assert str(z["run_id"]) == "hall-txt:s0:h0:laser+mag" and int(z["hijack_index"]) == 0
        assert list(z["snapshot_iterations"]) == [0, 1, 2, 5, 10, 20, 40] and z["snapshots"].shape == (7, 50, 3)
        assert z["grid"].tolist() == [-10.0, -10.0, 0.1, 500, 200] and z["occupancy"].shape == (200, 500)
        # reference poses brought into the map frame coincide with the estimate before the hijack
        h = int(z["hijack_entry"])
        np.testing.assert_allclose(z["reference"][:h, :2], z["trajectory"][:h, :2], atol=0.1)
        np.testing.assert_allclose(z["truth_poses"][-1], z["reference"][h + 40], atol=1e-9)
    with np.load(out / "figdata" / "mag_profile" / "hall-txt.npz") as z:
        np.testing.assert_allclose(z["mag_planar"], RECS["hall-txt"].mag_planar, rtol=1e-6)


def test_interrupted_and_resumed_sweep_equals_uninterrupted(full, tmp_path):
    _, result = full
    calls = []

    def stop_after_three(done, total, **_):
        calls.append(done)
        if len(calls) == 4:                       # the initial call + three batches
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, progress=stop_after_three)
    part = load_store(tmp_path)[1]
    assert 0 < len(part) < len(result.records)
    with pytest.raises(MagslamError, match="--resume"):
        sweep(tmp_path)
    seen = []
    resumed = sweep(tmp_path, resume=True, progress=lambda d, t, **_: seen.append((d, t)))
    assert resumed.skipped_runs == len(part) and resumed.new_runs == len(result.records) - len(part)
    assert seen[0] == (len(part), len(result.records)) and seen[-1] == (len(result.records),) * 2
    assert strip(load_store(tmp_path)[1]) == strip(result.records)
    # a torn last line: cut the file mid-record, resume, and the lost run is redone exactly once
    runs = tmp_path / "runs.jsonl"
    data = runs.read_bytes()
    runs.write_bytes(data[:len(data) - 40])
    again = sweep(tmp_path, resume=True)
    assert again.new_runs == 1
    final = load_store(tmp_path)[1]
    assert len({r["run_id"] for r in final}) == len(final) and strip(final) == strip(result.records)
    # nothing left: resuming again runs nothing
    assert sweep(tmp_path, resume=True).new_runs == 0


def test_resume_with_other_options_is_refused(full, tmp_path):
    sweep(tmp_path, seeds=(0,))
    with pytest.raises(MagslamError, match=r"sweep\.seeds: \[0\] vs \[0, 1\]"):
        sweep(tmp_path, resume=True, seeds=(0, 1))
    with pytest.raises(MagslamError, match=r"sweep\.thresholds\.position_m"):
        sweep(tmp_path, resume=True, seeds=(0,), position_threshold_m=0.3)
