"""Shared test set-up: a headless matplotlib, a quiet Warp, and the devices to test kernels on."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest


def _devices() -> list[str]:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # Warp 1.19 dropped config.quiet
    wp.init()
    # An array or launch that names no device is on the CPU here on a GPU machine too: a CPU test's
    # index arrays on cuda:0 handed to a CPU launch read device memory (a segfault on the H200, session 10).
    wp.set_device("cpu")
    return ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


DEVICES = _devices()


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    """Every Warp device present: the CPU always, CUDA when there is one."""
    return request.param
