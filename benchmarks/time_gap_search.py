"""CPU time of the odometry gap search on seattle: the stage timings of its two flagged steps (27, 28).

Usage: ``python benchmarks/time_gap_search.py`` (reads ``../shared/datasets/carmen/seattle_raw.log.gz``
or the path given as the first argument). Prints, per design, the run's process CPU time and the
stages over 10 ms at steps 27 and 28.
"""
import sys
import time, warnings, numpy as np
warnings.simplefilter("ignore")
from magslam_warp.io.carmen import read_carmen
from magslam_warp.engine import Engine, RunSpec
from magslam_warp.engine.config import design_config
rec = read_carmen(sys.argv[1] if len(sys.argv) > 1 else "../shared/datasets/carmen/seattle_raw.log.gz")
for design in ("particle", "shared"):
    cfg = design_config("particle").replace(map_design=design)
    eng = Engine(rec, cfg, [RunSpec(seed=4, mode="laser")], device="cpu")
    tot = {}
    t0 = time.process_time()
    for e in range(rec.step_count):
        t = {} if e in (27, 28) else None
        eng.step(t)
        if t:
            tot[e] = {k: round(v, 3) for k, v in t.items() if v > 0.01}
    print(design, "cpu s", round(time.process_time() - t0, 1), tot)
