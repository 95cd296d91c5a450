"""Counter-based random streams: every draw is a pure function of (seed, entry, purpose, index).

A run's random numbers depend only on its seed, the schedule entry being processed, the purpose
of the draw (motion, hijack reset, resampling) and the particle (or output slot) index. No random
state is carried between steps, so a fork reproduces a replay exactly, a run never depends on the
batch it is in, and a captured CUDA graph draws fresh numbers on every replay (the entry index is
read from a device counter).
"""

from __future__ import annotations

import warp as wp

PURPOSE_MOTION = wp.constant(1)
PURPOSE_HIJACK = wp.constant(2)
PURPOSE_RESAMPLE = wp.constant(3)
PURPOSE_GLOBAL_SEED = wp.constant(4)   # the global search's seeding jitter (kernels.globalsearch)

# PCG multiplier and increment as typed uint32 constants: a bare literal above 2**31 - 1 would be
# emitted as a wp::int32 constant (and draw a clang -Wconstant-conversion warning)
PCG_MULTIPLIER = wp.constant(wp.uint32(747796405))
PCG_INCREMENT = wp.constant(wp.uint32(2891336453))
PCG_OUTPUT_MULTIPLIER = wp.constant(wp.uint32(277803737))


@wp.func
def pcg_hash(v: wp.uint32) -> wp.uint32:
    """PCG-RXS-M-XS hash (Jarzynski & Olano 2020), the one Warp's own ``rand_init`` uses."""
    b = v * PCG_MULTIPLIER + PCG_INCREMENT
    c = ((b >> ((b >> wp.uint32(28)) + wp.uint32(4))) ^ b) * PCG_OUTPUT_MULTIPLIER
    return (c >> wp.uint32(22)) ^ c


@wp.func
def stream(seed: int, entry: int, purpose: int, index: int) -> wp.uint32:
    """Random state for draw ``index`` of ``purpose`` at schedule ``entry`` of the run ``seed``."""
    h = pcg_hash(wp.uint32(seed))
    h = pcg_hash(h + wp.uint32(entry))
    h = pcg_hash(h + wp.uint32(purpose))
    return wp.rand_init(wp.int32(h), index)
