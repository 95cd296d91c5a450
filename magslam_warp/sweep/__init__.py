"""Sweeps: the experiment plan, its execution on the engine, evaluation and the results store.

``run_sweep(config, paths)`` runs every recording x seed x hijack point x mode, evaluates each
run against its reference and appends one record per run to the store in ``config.out_dir``
(layout in docs/CONTRACTS.md). See :mod:`.plan` for hijack points and run ids, :mod:`.evaluate`
for the metrics, :mod:`.store` for the store and :mod:`.executor` for batching.
"""

from magslam_warp.sweep.api import SummaryRow, SweepResult, run_sources, run_sweep
from magslam_warp.sweep.plan import SweepConfig, discover_recordings, plan_recording, run_id
from magslam_warp.sweep.store import ResultsStore, load_store

__all__ = ["ResultsStore", "SummaryRow", "SweepConfig", "SweepResult", "discover_recordings", "load_store",
           "plan_recording", "run_id", "run_sources", "run_sweep"]
