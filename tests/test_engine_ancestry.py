"""engine.best_ancestry (the particle design's trajectory of the final best particle, back through
its ancestors) against a plain per-run loop over the entries."""

from __future__ import annotations

import numpy as np

from magslam_warp.engine.engine import best_ancestry


def ancestry_loop(estimates, hist_pose, hist_parent, best_log, lengths):
    """Run by run, entry by entry backwards: follow the parent pointers; a relocalising entry
    (best -1) takes the estimate and restarts the chase from the best particle before it."""
    out = estimates.astype(np.float64).copy()
    for r in range(estimates.shape[0]):
        j = -1
        for e in range(int(lengths[r]) - 1, -1, -1):
            b = int(best_log[r, e])
            if b < 0:
                j = -1
                continue
            if j < 0:
                j = b
            out[r, e] = hist_pose[r, e, j]
            if e > 0:
                j = int(hist_parent[r, e - 1, j]) if best_log[r, e - 1] >= 0 else -1
    return out


def test_best_ancestry_equals_the_per_run_chase_with_relocalisations_and_short_runs():
    rng = np.random.default_rng(3)
    runs, entries, maps = 7, 90, 5
    estimates = rng.normal(size=(runs, entries, 3)).astype(np.float32)
    hist_pose = rng.normal(size=(runs, entries, maps, 3)).astype(np.float32)
    hist_parent = rng.integers(0, maps, size=(runs, entries, maps)).astype(np.int32)
    best_log = rng.integers(0, maps, size=(runs, entries)).astype(np.int32)
    for r in range(runs):                  # relocalisation stretches (-1) of random length
        for _ in range(2):
            a = int(rng.integers(0, entries))
            best_log[r, a:a + int(rng.integers(1, 15))] = -1
    best_log[2] = -1                        # a run that relocalised throughout
    lengths = np.array([90, 1, 45, 90, 0, 60, 89])
    got = best_ancestry(estimates, hist_pose, hist_parent, best_log, lengths)
    want = ancestry_loop(estimates, hist_pose, hist_parent, best_log, lengths)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.float64 and got.shape == (runs, entries, 3)
    # the chase really follows parents: the last entry is the best particle's own pose, and an
    # entry before it is a parent's pose, not the same slot's
    assert np.array_equal(got[0, 89], hist_pose[0, 89, best_log[0, 89]].astype(np.float64))
    assert not np.array_equal(got[:, :, :], estimates.astype(np.float64))
