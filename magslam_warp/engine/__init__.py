"""The batched particle-filter SLAM engine (see docs/CONTRACTS.md, Engine).

``run_batch(recording, config, runs)`` is the entry point; :class:`Engine` runs one chunk of runs
on one device; :class:`FilterConfig` holds every tunable with its default and unit.
"""

from magslam_warp.engine.batch import resolve_device, run_batch
from magslam_warp.engine.config import FilterConfig
from magslam_warp.engine.engine import Engine, bytes_per_run
from magslam_warp.engine.grid import GridSpec, grids_for
from magslam_warp.engine.runs import RunResult, RunSpec

__all__ = ["Engine", "FilterConfig", "GridSpec", "RunResult", "RunSpec", "bytes_per_run", "grids_for",
           "resolve_device", "run_batch"]
