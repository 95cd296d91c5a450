"""benchmarks/bench_scanmatch.py on a tiny synthetic CARMEN log: it reads the log, times both kernels
and its climb brings the particles closer to the poses the scans were cast from."""

from __future__ import annotations

import math

import numpy as np

import scanmatch_refs as ref
from bench_support import load_benchmark

def test_bench_scanmatch_runs_and_the_climb_helps(tmp_path):
    """Whole-log map and per-scan local maps (``--local``): both kernels timed, the climb helps."""
    bench = load_benchmark("bench_scanmatch")
    segments = ref.box(-3.013, -2.017, 3.021, 2.033) + ref.box(-0.987, -0.511, -0.402, 0.213)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    poses = np.array([[1.0, 0.5, 0.2], [1.5, 1.0, 2.0], [-1.8, 1.2, -1.0], [2.0, -1.2, 3.0]])
    log, lines, refs = tmp_path / "room_raw.log", [], []
    for i, p in enumerate(poses):
        z = ref.segment_scan(segments, p, angles, 50.0)
        lines.append("FLASER 181 " + " ".join(f"{r:.4f}" for r in z) + f" {p[0]} {p[1]} {p[2]} 0 0 0 {i} host {i}")
        refs.append(f"{i} {float(i)} {p[0]} {p[1]} {p[2]}")
    log.write_text("\n".join(lines) + "\n")
    (tmp_path / "room_ref.txt").write_text("\n".join(refs) + "\n")
    out = bench.main([str(log), "--scans", "4", "--size", "160", "--particles", "6", "--sigma-xy", "0.08"])
    local = bench.main([str(log), "--scans", "2", "--size", "160", "--particles", "6", "--local", "1",
                        "--maps", "shared"])
    assert np.median(local["after_m"]) < np.median(local["before_m"])
    assert len(out["match_s"]) == 4 and all(t > 0 for t in out["match_s"] + out["likelihood_s"])
    assert np.median(out["after_m"]) < 0.5 * np.median(out["before_m"])
