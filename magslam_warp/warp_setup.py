"""Process-wide Warp settings shared by the CLI, the worker processes and the Ray tasks."""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp


def quiet_warp() -> None:
    """Keep Warp's banner and per-module load lines off the terminal.

    MAGSLAM_WARP_VERBOSE=1 keeps them (useful when reporting a kernel-compilation problem). Warp
    1.19 reads ``config.log_level`` (it dropped ``config.quiet``, still set for older versions).
    """
    if os.environ.get("MAGSLAM_WARP_VERBOSE"):
        return
    wp.config.quiet = True
    if hasattr(wp.config, "log_level"):
        wp.config.log_level = getattr(wp, "LOG_WARNING", 30)


_NO_DRIVER = b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"


def init_warp() -> None:
    """``wp.init()``, without the native "could not load the CUDA driver" line on CPU-only machines.

    Warp's native library prints that line straight to file descriptor 2 when the machine has no
    NVIDIA driver, which is the normal case for a CPU run; every other line Warp prints while it
    starts (errors included) is passed on to stderr unchanged.
    """
    if getattr(wp._src.context, "runtime", None) is not None:     # already initialised: nothing printed
        return
    sys.stderr.flush()
    with tempfile.TemporaryFile() as captured:
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        rest = [line for line in captured.read().splitlines(keepends=True) if not line.startswith(_NO_DRIVER)]
    if rest:
        sys.stderr.write(b"".join(rest).decode(errors="replace"))
        sys.stderr.flush()
