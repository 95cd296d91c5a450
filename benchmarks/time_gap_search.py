"""CPU time of the odometry gap search on seattle: the stage timings of its two flagged steps (27, 28).

Usage: ``python benchmarks/time_gap_search.py [LOG]`` (default
``../shared/datasets/carmen/seattle_raw.log.gz``). Prints, per scan-matched design, the run's process
CPU time (one Warp thread, seed 4) and the stages over 10 ms at the flagged steps.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

from magslam_warp.engine import Engine, RunSpec
from magslam_warp.engine.config import design_config
from magslam_warp.io.carmen import read_carmen


def main() -> None:
    warnings.simplefilter("ignore")
    rec = read_carmen(sys.argv[1] if len(sys.argv) > 1 else "../shared/datasets/carmen/seattle_raw.log.gz")
    flagged = set(int(i) for i in np.flatnonzero(rec.unobserved_motion.any(axis=1)))
    for design in ("particle", "shared"):
        engine = Engine(rec, design_config("particle").replace(map_design=design), [RunSpec(seed=4, mode="laser")],
                        device="cpu")
        stages = {}
        t0 = time.process_time()
        for e in range(rec.step_count):
            timings = {} if e in flagged else None
            engine.step(timings)
            if timings:
                stages[e] = {k: round(v, 3) for k, v in timings.items() if v > 0.01}
        print(f"{design}: {time.process_time() - t0:.1f} s of CPU; flagged steps: {stages}")


if __name__ == "__main__":
    main()
