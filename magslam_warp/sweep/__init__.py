"""Sweeps, the many-runs application: the experiment plan, its tasks, their executors and the store.

``run_sweep(config, paths)`` runs every recording x seed x hijack point x mode, evaluates each
run against its reference (:mod:`magslam_warp.evaluation`) and appends one record per run to the
store in ``config.out_dir`` (layout in docs/CONTRACTS.md). See :mod:`.plan` for hijack points and
run ids, :mod:`.tasks` for the engine batches and their evaluation, :mod:`.executors` for running
them (in this process, :mod:`.process_executor`, :mod:`.ray_executor`), :mod:`.store` for the
store and :mod:`.runner` for the sweep itself.
"""

from magslam_warp.sweep.plan import SweepConfig, discover_recordings, plan_recording, run_id
from magslam_warp.sweep.runner import SummaryRow, SweepResult, run_sources, run_sweep
from magslam_warp.sweep.store import ResultsStore, load_store

__all__ = ["ResultsStore", "SummaryRow", "SweepConfig", "SweepResult", "discover_recordings", "load_store",
           "plan_recording", "run_id", "run_sources", "run_sweep"]
