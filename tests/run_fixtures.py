"""A short simulated recording with one marked hijack, shared by the run/viz tests."""

from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=1)
def _base():
    from magslam_warp.sim import simulate

    return simulate("hallway", 0, length=12.0, return_trip=False)


def hijacked_recording(hijack_at: int = 150, gap: int = 40, steps: int = 240):
    """Steps [0, hijack_at) and [hijack_at + gap, steps) of a short hallway drive: 200 steps with a
    marked hijack at step 150 (the robot reappears 40 scans, ~1 m, further along)."""
    base = _base()
    keep = np.concatenate([np.arange(hijack_at), np.arange(hijack_at + gap, steps)])
    flags = np.zeros(keep.size, bool)
    flags[hijack_at] = True
    return base.select(keep, hijack_at=flags)
