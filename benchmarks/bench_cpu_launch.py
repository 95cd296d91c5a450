"""Host cost of one engine step on the CPU, uncaptured against captured (Warp's CPU graph).

One run of a recording with two particles and beam strides of 1000, so the kernels do almost nothing and
what is left of a step is the host's: packing ~22 launches' arguments in Python (``graph=False``) or one
replay of the recorded launches in C++ (``graph=True``, the default). Prints the process CPU time per step
of each, ``--repeat`` times.

Run as ``python benchmarks/bench_cpu_launch.py datasets/office-loop.mcap --repeat 2``.
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    from magslam_warp.engine import Engine, FilterConfig, RunSpec
    from magslam_warp.io import load_recording
    from magslam_warp.warp_setup import init_warp, quiet_warp

    quiet_warp()
    init_warp()
    rec = load_recording(args.recording)
    for _ in range(args.repeat):
        for graph in (False, True):
            flt = FilterConfig(particle_count=2, hijack_particle_count=2, graph=graph, beam_stride=1000,
                               map_beam_stride=1000)
            engine = Engine(rec, flt, [RunSpec(seed=1, mode="laser+mag")], device="cpu")
            cpu = time.process_time()
            while engine.entry_index < engine.entries:
                engine.step()
            cpu = time.process_time() - cpu
            print(f"graph={graph}: {engine.entries} steps, {cpu:.2f} s of CPU, {1e6 * cpu / engine.entries:.1f} us a step",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
