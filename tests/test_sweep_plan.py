"""Sweep plan: configuration checks, recording discovery, hijack points, schedules, run ids, batches."""

from __future__ import annotations

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.sweep.tasks import make_tasks
from magslam_warp.sweep.plan import (RecordingSource, SweepConfig, discover_recordings,
                                     injected_hijack_steps, plan_recording)
from test_sweep_fakes import FakeFilterConfig, hallway


def cfg(**kw) -> SweepConfig:
    kw.setdefault("filter", FakeFilterConfig())
    kw.setdefault("hijack_rule", "even")
    return SweepConfig(**kw)


def src(name="rec-txt") -> RecordingSource:
    return RecordingSource(name, f"{name}.txt", "text", "0" * 64)


def test_injected_run_counts_ids_and_schedules():
    rec = hallway(300)
    config = cfg(seeds=(0, 1, 2), hijacks=4, hijack_gap=20, modes=("laser", "laser+mag"))
    plan = plan_recording(src(), rec, config)
    assert plan.hijack_kind == "injected"
    ids = plan.run_ids
    assert len(ids) == 3 * 4 * 2 and len(set(ids)) == len(ids)
    assert "rec-txt:s2:h3:laser+mag" in ids
    assert ids == plan_recording(src(), rec, config).run_ids        # stable
    hs = [round((k + 1) * 280 / 5) for k in range(4)]
    assert [p.entry for p in plan.points] == hs == [56, 112, 168, 224]
    assert [p.step for p in plan.points] == [h + 20 for h in hs]
    fam = plan.families[0]
    parent, forks = fam.runs[0], fam.runs[1:]
    np.testing.assert_array_equal(parent.schedule, np.arange(300))
    assert not parent.hijack.any() and parent.points == ()
    for fork, h in zip(forks, hs):
        want = np.concatenate([np.arange(h), np.arange(h + 20, 300)])
        np.testing.assert_array_equal(fork.schedule, want)
        assert fork.schedule.size == 280
        assert np.flatnonzero(fork.hijack).tolist() == [h]
        assert fork.schedule[h] == h + 20 and fork.schedule[h - 1] == h - 1
        assert fork.parent == parent.key and fork.fork_at == h
        # the dropped steps are exactly [h, h + G)
        assert set(range(300)) - set(fork.schedule.tolist()) == set(range(h, h + 20))


def test_marked_hijacks_one_run_per_seed_and_mode():
    rec = hallway(200, hijack_at=(0, 80, 150))
    plan = plan_recording(src(), rec, cfg(seeds=(0, 1), hijacks="auto"))
    assert plan.hijack_kind == "marked"
    assert [(p.index, p.step, p.entry, p.gap) for p in plan.points] == [(0, 80, 80, 0), (1, 150, 150, 0)]
    assert len(plan.families) == 2 * 2 and all(len(f.runs) == 1 for f in plan.families)
    run = plan.families[0].runs[0]
    np.testing.assert_array_equal(run.schedule, np.arange(200))
    assert np.flatnonzero(run.hijack).tolist() == [80, 150]       # the step-0 flag means nothing
    assert len(plan.run_ids) == 2 * 2 * 2


def test_auto_injects_three_and_marked_without_hijacks_plans_nothing():
    rec = hallway(300)
    assert len(plan_recording(src(), rec, cfg(hijacks="auto", hijack_gap=10)).points) == 3
    empty = plan_recording(src(), rec, cfg(hijacks="marked"))
    assert empty.run_ids == [] and empty.note


def test_injected_into_marked_recording_uses_first_segment():
    rec = hallway(300, hijack_at=(200,))
    plan = plan_recording(src(), rec, cfg(hijacks=1, hijack_gap=10))
    assert plan.points[0].entry == 95 and plan.families[0].runs[0].schedule.size == 200


def test_injected_points_that_do_not_fit_are_refused():
    with pytest.raises(MagslamError, match="do not fit"):
        injected_hijack_steps(50, 3, 48)
    with pytest.raises(MagslamError, match="rec-txt.txt"):
        plan_recording(src(), hallway(30), cfg(hijacks=3, hijack_gap=40))


@pytest.mark.parametrize("kw, match", [
    ({"seeds": ()}, "seed"), ({"seeds": (1, 1)}, "distinct"), ({"hijacks": 0}, "hijacks"),
    ({"hijacks": "some"}, "hijacks"), ({"modes": ("lidar",)}, "unknown mode"),
    ({"hold_steps": 0}, "hold"), ({"position_threshold_m": 0}, "threshold"), ({"hijack_gap": -1}, "gap"),
])
def test_config_validation(kw, match):
    with pytest.raises(MagslamError, match=match):
        cfg(**kw)


def test_reloc_budget_is_iterations_plus_grace():
    assert cfg(hold_steps=50).reloc_budget == 20 + 50
    assert cfg(hold_steps=50, reloc_grace_steps=5).reloc_budget == 25


def test_a_recording_without_magnetometer_plans_only_the_laser_modes():
    import dataclasses

    rec = hallway(300)
    nomag = dataclasses.replace(rec, mag=np.full_like(rec.mag, np.nan))
    assert rec.has_mag and not nomag.has_mag
    config = cfg(seeds=(0, 1), hijacks=2, hijack_gap=20, modes=("laser", "laser+mag"))
    full, laser = plan_recording(src(), rec, config), plan_recording(src(), nomag, config)
    assert {f.mode for f in full.families} == {"laser", "laser+mag"} and not full.note
    assert {f.mode for f in laser.families} == {"laser"} and len(laser.families) == len(full.families) // 2
    assert laser.note == "no magnetometer readings: mode(s) laser+mag left out"
    assert [r.run_ids for r in laser.families] == [r.run_ids for r in full.families if r.mode == "laser"]
    none = plan_recording(src(), nomag, cfg(seeds=(0,), hijacks=2, hijack_gap=20, modes=("mag",)))
    assert not none.families and "mode(s) mag left out" in none.note


def test_discovery_by_suffix_unique_names_and_errors(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for rel in ("a/run.mcap", "b/run.mcap", "a/run.txt", "a/notes.md", "b/x.clf", "b/y.log", "b/z.mslog"):
        (tmp_path / rel).write_bytes(rel.encode())
    found = discover_recordings([tmp_path, tmp_path / "a" / "run.txt"])
    names = [s.name for s in found]
    assert len(found) == 6 and len(set(names)) == 6
    assert "run-txt" in names and "a-run-mcap" in names and "b-run-mcap" in names
    assert all(len(s.sha256) == 64 for s in found)
    with pytest.raises(MagslamError, match="no such file"):
        discover_recordings([tmp_path / "missing.txt"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(MagslamError, match="no recordings"):
        discover_recordings([tmp_path / "empty"])


def test_batches_keep_families_and_skip_done_runs():
    rec = hallway(300)
    config = cfg(seeds=tuple(range(5)), hijacks=3, hijack_gap=10, batch_runs=9)
    plan = plan_recording(src(), rec, config)
    tasks = make_tasks(plan, config, set())
    assert all(t.engine_runs <= 9 for t in tasks)
    assert sorted(i for t in tasks for i in t.wanted) == sorted(plan.run_ids)
    for t in tasks:
        assert t.modes == tuple(dict.fromkeys(f.mode for f in t.families))
        for fam in t.families:
            assert fam.runs[0].points == () and all(r.parent == fam.runs[0].key for r in fam.runs[1:])
    assert sum(t.figures for t in tasks) == 2                      # first seed, both modes
    done = {i for i in plan.run_ids if ":h1:" in i or ":s0:" in i}
    left = make_tasks(plan, config, done)
    assert sorted(i for t in left for i in t.wanted) == sorted(set(plan.run_ids) - done)
    assert all(len(f.runs) == 3 for t in left for f in t.families)  # parent + h0 + h2
    one = cfg(seeds=(0,), hijacks=3, hijack_gap=10, batch_runs=2)
    small = make_tasks(plan_recording(src(), rec, one), one, set())
    assert all(t.engine_runs == 2 for t in small) and len(small) == 3 * 2
