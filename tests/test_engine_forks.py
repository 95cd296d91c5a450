"""The forks and snapshots of an entry copied together (Engine._copy_forks and _take_snapshots over
kernels.slab_copy): the state after a fork entry's copies equals copying each fork's slabs in turn,
parents first, with NumPy, in three designs and with a fork of a fork at the same entry; a snapshot
entry's slots hold their runs' clouds and counts; and the launches an entry issues do not grow with
its forks or snapshots (tiny recordings, CPU)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp

from magslam_warp.engine import Engine, RunSpec
from magslam_warp.engine.state import FilterState
from test_engine import SNAPS
from test_engine_support import make_recording
from test_engine_widths import CONFIG, DESIGNS

FORK_AT = 20


@pytest.fixture(scope="module")
def hijacked():
    return make_recording(40, seed=1, hijack_at=30)


def specs(recording, forks: int):
    """Run 0 and ``forks`` forks of it at FORK_AT (each with a hijack there), then a fork of the
    first fork at the same entry (listed before its parent) and a run of its own."""
    flags = recording.hijack.copy()
    flags[FORK_AT] = True
    out = [RunSpec(seed=3, mode="laser+mag"), RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=3,
                                                      fork_at=FORK_AT), RunSpec(seed=5, mode="laser")]
    out += [RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=0, fork_at=FORK_AT) for _ in range(forks)]
    return out


def arrays(state):
    return {f.name: getattr(state, f.name) for f in dataclasses.fields(state)
            if isinstance(getattr(state, f.name), wp.array)}


@pytest.mark.parametrize("design", DESIGNS[:3])
def test_an_entrys_forks_leave_the_state_of_copying_each_in_turn(hijacked, design):
    engine = Engine(hijacked, CONFIG.replace(**design), specs(hijacked, 3), device="cpu", snapshot_iterations=SNAPS)
    assert engine.forks_at[FORK_AT][-1] == (3, 1)          # the fork of a fork goes last
    while engine.entry_index < FORK_AT:
        engine.step()
    before = {k: a.numpy().copy() for k, a in arrays(engine.state).items()}
    assert before["bbox"].reshape(engine.run_count, -1, 4)[0, :, 0].max() < 2**30    # the parent has mapped
    engine._copy_forks(FORK_AT)
    want = {k: v.copy() for k, v in before.items()}
    for name in FilterState.FORKED:
        v = want[name]
        rows = v.shape[0] // engine.run_count
        for parent, child in engine.forks_at[FORK_AT]:
            v[child * rows:(child + 1) * rows] = v[parent * rows:(parent + 1) * rows]
    for k, a in arrays(engine.state).items():
        np.testing.assert_array_equal(a.numpy(), want[k], err_msg=k)
    changed = {k for k in before if not np.array_equal(before[k], want[k])}
    assert {"particles", "trajectory", "occupancy", "mag_sum", "bbox"} <= changed


@pytest.mark.parametrize("design", DESIGNS[:2])
def test_an_entry_issues_the_same_launches_for_one_fork_as_for_many(hijacked, design, monkeypatch):
    counts = []
    for forks in (1, 6):
        engine = Engine(hijacked, CONFIG.replace(**design), specs(hijacked, forks), device="cpu",
                        snapshot_iterations=SNAPS)
        while engine.entry_index < FORK_AT:
            engine.step()
        calls = []
        with monkeypatch.context() as m:
            for name in ("launch", "copy"):
                m.setattr(wp, name, lambda *a, _f=getattr(wp, name), _n=name, **kw: (calls.append(_n), _f(*a, **kw))[1])
            engine._copy_forks(FORK_AT)
        counts.append(len(calls))
    assert counts[0] == counts[1] <= 8


def test_an_entrys_snapshots_are_the_runs_clouds_and_counts_in_their_slots(hijacked, monkeypatch):
    """At the marked hijack's entry every run (the forks, their parent, the chain, a run of its own)
    takes its phase-0 snapshot: each slot then holds its run's cloud and count (NumPy), in the same
    launches whatever the number of runs (as for the forks)."""
    counts = []
    for forks in (1, 4):
        engine = Engine(hijacked, CONFIG, specs(hijacked, forks), device="cpu", snapshot_iterations=SNAPS)
        e = 30
        todo = engine.snapshots_at[(e, 0)]
        assert len(todo) == engine.run_count
        while engine.entry_index < e:
            engine.step()
        s = engine.state
        particles, n_active = s.particles.numpy(), s.n_active.numpy()
        before, before_counts = s.snapshots.numpy(), s.snapshot_counts.numpy()
        calls = []
        with monkeypatch.context() as m:
            for name in ("launch", "copy"):
                m.setattr(wp, name, lambda *a, _f=getattr(wp, name), _n=name, **kw: (calls.append(_n), _f(*a, **kw))[1])
            engine._take_snapshots(e, 0, None)
        counts.append(len(calls))
        want, want_counts = before.copy(), before_counts.copy()
        for run, slot in todo:
            want[slot], want_counts[slot] = particles[run], n_active[run]
        np.testing.assert_array_equal(s.snapshots.numpy(), want)
        np.testing.assert_array_equal(s.snapshot_counts.numpy(), want_counts)
        assert len({slot for _, slot in todo}) == len(todo) and want_counts[[k for _, k in todo]].min() > 0
    assert counts[0] == counts[1] <= 2


def same_result(a, b) -> bool:
    return (np.array_equal(a.trajectory, b.trajectory) and a.snapshots.keys() == b.snapshots.keys()
            and all(a.snapshots[h].keys() == b.snapshots[h].keys()
                    and all(np.array_equal(a.snapshots[h][k], b.snapshots[h][k]) for k in a.snapshots[h])
                    for h in a.snapshots))


@pytest.mark.parametrize("design", [DESIGNS[0], DESIGNS[2]])
def test_a_fork_of_a_fork_at_the_same_entry_does_not_depend_on_its_batch(hijacked, design):
    """A fork of a fork at the parent's own fork entry is its grandparent's state there (the fork
    took it that entry): the same trajectory and snapshots as a direct fork in a batch of two,
    whatever else the batch holds and in whichever order the chain is listed (child first, a
    chain of four, a run of another mode between). The CPU runs a launch's copies in order, so
    the launch's own order-freedom is checked on the plan: no destination of the entry's copies is
    also one of its sources (on a GPU they run at once)."""
    from magslam_warp.engine import run_batch

    cfg = CONFIG.replace(**design)
    flags = hijacked.hijack.copy()
    flags[FORK_AT] = True
    root = RunSpec(seed=3, mode="laser+mag")

    def fork(parent):
        return RunSpec(seed=3, mode="laser+mag", hijack=flags, fork_of=parent, fork_at=FORK_AT)

    alone = run_batch(hijacked, cfg, [root, fork(0)], device="cpu", snapshot_iterations=SNAPS)
    mixed = run_batch(hijacked, cfg, [fork(2), RunSpec(seed=9, mode="mag"), fork(3), root, fork(0)],
                      device="cpu", snapshot_iterations=SNAPS)
    specs = [fork(2), RunSpec(seed=9, mode="mag"), fork(3), root, fork(0)]
    sources, children = (a.numpy().tolist() for a in Engine(hijacked, cfg, specs, device="cpu")._fork_runs[FORK_AT])
    assert sorted(children) == [0, 2, 4] and sources == [3, 3, 3]
    assert same_result(mixed[3], alone[0])
    for i in (0, 2, 4):                     # run 0 forks run 2, which forks run 3, the root
        assert same_result(mixed[i], alone[1]), i
