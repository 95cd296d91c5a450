"""run_with_particles: every entry's particle cloud, and results identical to run_batch's."""

import numpy as np
import pytest

from magslam_warp.engine import FilterConfig, RunSpec, run_batch
from magslam_warp.errors import MagslamError
from magslam_warp.run.particles import run_with_particles
from run_fixtures import hijacked_recording

CONFIG = FilterConfig().replace(particle_count=20, hijack_particle_count=150, reloc_iterations=10)


@pytest.fixture(scope="module")
def recording():
    return hijacked_recording()


def test_same_results_as_run_batch_and_a_cloud_per_entry(recording, device):
    specs = [RunSpec(seed=3, mode="laser", label="laser"), RunSpec(seed=3, mode="laser+mag", label="laser+mag"),
             RunSpec(seed=4, mode="laser", schedule=np.arange(120), label="short")]
    seen = []
    got, clouds = run_with_particles(recording, CONFIG, specs, device=device, progress=lambda d, t: seen.append((d, t)))
    want = run_batch(recording, CONFIG, specs, device=device, keep_maps=True)
    assert seen[-1] == (200 + 200 + 120, 520)
    for g, w, spec in zip(got, want, specs):
        assert g.spec is spec
        np.testing.assert_array_equal(g.trajectory, w.trajectory)
        np.testing.assert_array_equal(g.occupancy, w.occupancy)
        np.testing.assert_array_equal(g.relocalizing, w.relocalizing)
    assert [len(c) for c in clouds] == [200, 200, 120]
    h = int(recording.hijack_steps[-1])
    for run, cloud in zip(got[:2], clouds[:2]):
        sizes = [c.shape[0] for c in cloud]
        # particle_count while mapping, hijack_particle_count for the relocalization entries
        # (the last of them resamples down to particle_count already)
        assert sizes[:h] == [20] * h
        assert sizes[h:h + 9] == [150] * 9 and sizes[h + 9:] == [20] * (200 - h - 9)
        assert cloud[h].dtype == np.float32 and cloud[h].shape[1] == 3
        # the snapshots the engine keeps after the hijack are the clouds at their entries
        for k, snap in run.snapshots[h].items():
            if k >= 1:
                np.testing.assert_array_equal(snap, cloud[h + k - 1])
        # before the hijack the cloud is tight around the estimate; right after it is spread over the map
        near = np.hypot(*(cloud[h - 1][:, :2] - run.trajectory[h - 1, :2]).T)
        assert np.median(near) < 0.5
        assert np.ptp(cloud[h][:, 0]) > 4.0


def test_refuses_forks(recording):
    with pytest.raises(MagslamError, match="forks"):
        run_with_particles(recording, CONFIG, [RunSpec(0, "laser"), RunSpec(0, "laser", fork_of=0, fork_at=5)],
                           device="cpu")
